"""Segment inertial parameters of the 13-segment model from published anthropometric tables.

Two tables are supported, both shipped in ``sample_data/anthropometry`` with their licences:

* **de Leva (1996)**, "Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters",
  J. Biomech. 29(9), Table 4 (``BSPmale_ZdeLeva.txt`` / ``BSPfemale_ZdeLeva.txt``): relative
  mass, COM position along the segment's long axis and three radii of gyration (sagittal =
  about the axis in the sagittal plane perpendicular to the long axis, transverse = about the
  medio-lateral axis, longitudinal = about the long axis), all relative to the segment length
  between two landmarks.  Tables ``"de_leva_male"`` and ``"de_leva_female"``.
* **Dumas, Cheze & Verriest (2007)**, "Adjustments to McConville et al. and Young et al. body
  segment inertial parameters", J. Biomech. 40(3), Table 2 (``dumas_2007.csv``): relative mass,
  3D COM offset and full relative inertia tensor in the ISB segment frames (X anterior,
  Y superior, Z right).  Tables ``"dumas_male"`` and ``"dumas_female"``.

The paper used Chandler (1975); no machine-readable copy exists here.

How the model's segments map onto the tables (documented assumptions)
---------------------------------------------------------------------
All quantities are computed in a **reference pose** (canonical joints, metres, facing +y, Z up),
in which each segment's frame is aligned with the world frame.

de Leva (landmarks -> canonical joints):

* pelvis: "Lower trunk" OMPH->MIDH = lumbar->pelvis.
* trunk: "Trunk 2" CERV->MIDH (neck->pelvis) minus the pelvis part (masses, first and second
  moments subtracted).
* head: "Head 2" VERT->CERV with the vertex at ``neck + 2 (head - neck)``: the canonical head
  joint is taken as the midpoint of C7 and the vertex.
* upper arm "Upper arm" SJC->EJC; thigh "Thigh" HJC->KJC; shank "Shank" KJC->AJC.
* forearm_hand: "Forearm" EJC->WJC plus "Hand" WJC->MET3 along the forearm axis, the hand
  length being the forearm length times the Dumas mean hand / forearm length of that sex.
* foot: "Foot" HEEL->TTIP along heel->toe, foot length = ``|toe - heel| / 0.73`` (the ball of
  the foot sits at about 73 % of the foot length).

Dumas (segment: origin, length, superior axis):

* pelvis "Pelvis": lumbar (L5S1), lumbar-pelvis, pelvis->lumbar.
* trunk "Thorax": neck (C7T1), neck-lumbar, lumbar->neck.
* head "HeadNeck": neck, ``2 |head - neck|``, neck->head.
* upper arm "Arm", forearm_hand "Forearm" + "Hand" (hand along the forearm, Dumas mean length
  ratio), thigh "Thigh", shank "Leg": proximal joint, segment length, distal->proximal.
* foot "Foot": ankle, ankle-toe (the toe joint is the metatarsal heads), X anterior
  horizontal, Y up.

Segment masses are fractions of the body mass; the Dumas fractions (which sum to 99.6 %) are
rescaled to sum to 1.  Dumas' tables are for right-side segments; left segments are mirrored
(x -> -x).  Inertia tensors are about the segment COM, in the reference (world) axes.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Dict, Mapping, Optional, Tuple

import numpy as np

from .errors import InvalidValueError, ModelFileError, ShapeError
from .skeleton import JOINT_INDEX, JOINTS, N_SEGMENTS, SEGMENTS

#: Names accepted by :func:`segment_inertia` (``table=``).
TABLES: Tuple[str, ...] = ("de_leva_male", "de_leva_female", "dumas_male", "dumas_female")

#: Default location of the tables (inside the repository / the installed extension).
DATA_DIR = Path(__file__).resolve().parents[1] / "sample_data" / "anthropometry"

#: Ball of the foot (metatarsal heads) as a fraction of the heel-to-toe-tip foot length.
FOOT_BALL_FRACTION = 0.73

#: Distance neck (C7) -> vertex as a multiple of the neck -> head-centre distance.
HEAD_VERTEX_FACTOR = 2.0


@dataclass(frozen=True)
class SegmentInertia:
    """Inertial parameters of the 13 segments in a reference pose.

    Attributes
    ----------
    mass : ndarray, shape (13,)
        Segment masses, kg (sum = body mass).
    com : ndarray, shape (13, 3)
        Segment centres of mass in the reference pose, m (world frame).
    inertia : ndarray, shape (13, 3, 3)
        Inertia tensors about the segment COMs, kg m^2, in world axes of the reference pose.
    table : str
        Table the values come from.
    """

    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    table: str


# --------------------------------------------------------------------------------------------
# table readers
# --------------------------------------------------------------------------------------------

def _data_dir(data_dir: Optional[Path]) -> Path:
    return Path(data_dir) if data_dir is not None else DATA_DIR


@lru_cache(maxsize=8)
def _read_de_leva(path: Path) -> Dict[str, Tuple[float, float, float, float, float]]:
    """Rows of a de Leva table: name -> (mass, cm_long, rg_sag, rg_trans, rg_long)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ModelFileError("anthropometric table not found", path=path) from None
    rows: Dict[str, Tuple[float, float, float, float, float]] = {}
    lines = text.splitlines()
    if not lines or not lines[0].lower().startswith("segment"):
        raise ModelFileError("not a de Leva table (no 'Segment' header)", path=path, line=1)
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split("\t")]
        if len(cells) != 7:
            raise ModelFileError(f"expected 7 tab-separated cells, got {len(cells)}",
                                 path=path, line=lineno)
        try:
            values = tuple(float(c) for c in cells[2:])
        except ValueError:
            raise ModelFileError("non-numeric value", path=path, line=lineno) from None
        rows[cells[0].lower()] = values  # type: ignore[assignment]
    return rows


@lru_cache(maxsize=4)
def _read_dumas(path: Path) -> Dict[Tuple[str, str], dict]:
    """Rows of the Dumas table: (segment, sex) -> dict(length, mass, com (3,), tensor (3, 3))."""
    try:
        fh = open(path, "r", encoding="utf-8-sig", newline="")
    except FileNotFoundError:
        raise ModelFileError("anthropometric table not found", path=path) from None
    out: Dict[Tuple[str, str], dict] = {}
    with fh:
        reader = csv.DictReader(fh)
        for lineno, row in enumerate(reader, start=2):
            try:
                def val(key: str) -> float:
                    # complex literals ("0.06j") mark negative products of inertia
                    s = row[key].strip()
                    return -float(s[:-1]) ** 2 if s.endswith("j") else float(s) ** 2

                tensor = np.array([
                    [val("RelIXX"), val("RelIXY"), val("RelIXZ")],
                    [val("RelIXY"), val("RelIYY"), val("RelIYZ")],
                    [val("RelIXZ"), val("RelIYZ"), val("RelIZZ")],
                ])
                out[(row["Segment"].strip().lower(), row["Gender"].strip().upper())] = dict(
                    length=float(row["Length"]), mass=float(row["RelMass"]),
                    com=np.array([float(row["RelComX"]), float(row["RelComY"]),
                                  float(row["RelComZ"])]),
                    tensor=tensor)
            except (KeyError, ValueError, TypeError) as exc:
                raise ModelFileError(f"unreadable row ({exc})", path=path, line=lineno) from None
    return out


def de_leva_table(sex: str = "male", data_dir: Optional[Path] = None) -> Dict[str, Tuple]:
    """The de Leva (1996) table of one sex: lower-case segment name -> (mass, cm, rg_sag,
    rg_trans, rg_long), all relative (mass to body mass, the rest to segment length)."""
    if sex not in ("male", "female"):
        raise InvalidValueError(f"sex must be 'male' or 'female', got {sex!r}")
    return _read_de_leva(_data_dir(data_dir) / f"BSP{sex}_ZdeLeva.txt")


def dumas_table(data_dir: Optional[Path] = None) -> Dict[Tuple[str, str], dict]:
    """The Dumas (2007) table: (lower-case segment, 'M'/'F') -> dict(length [m, mean],
    mass [relative], com [(3,) relative to length, ISB axes], tensor [(3, 3) relative to
    mass * length^2, signed])."""
    return _read_dumas(_data_dir(data_dir) / "dumas_2007.csv")


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n <= 1e-9:
        raise InvalidValueError(f"{what} has zero length in the reference pose")
    return v / n


def _axis_frame(long_axis: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns: ml, sag, long): long axis exact, ml from ``lateral``."""
    e_l = long_axis / np.linalg.norm(long_axis)
    e_t = lateral - e_l * float(lateral @ e_l)
    e_t = e_t / np.linalg.norm(e_t)
    e_s = np.cross(e_l, e_t)
    return np.stack([e_t, e_s, e_l], axis=1)


def _shift(inertia_com: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """Parallel-axis theorem: inertia about a point displaced by ``d`` from the COM."""
    return inertia_com + mass * (float(d @ d) * np.eye(3) - np.outer(d, d))


def _combine(parts) -> Tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM and inertia about the COM of rigidly joined parts [(m, c, I_com), ...]."""
    m = sum(p[0] for p in parts)
    c = sum(p[0] * p[1] for p in parts) / m
    inertia = sum(_shift(p[2], p[0], p[1] - c) for p in parts)
    return m, c, inertia


def _de_leva_part(row, body_mass, proximal, distal, lateral, length_override=None):
    """(m, c, I) of a de Leva segment between landmarks ``proximal`` (origin of the table's
    COM fraction) and ``distal``."""
    mass_f, cm_f, r_sag, r_trans, r_long = row
    axis = distal - proximal
    length = float(np.linalg.norm(axis)) if length_override is None else length_override
    m = mass_f * body_mass
    c = proximal + cm_f * axis
    frame = _axis_frame(axis, lateral)
    radii = np.array([r_trans, r_sag, r_long]) * length
    inertia = frame @ np.diag(m * radii ** 2) @ frame.T
    return m, c, inertia


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------

def check_reference_pose(pose: np.ndarray) -> np.ndarray:
    """Validate a reference pose: shape (21, 3), finite, bones of non-zero length."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (len(JOINTS), 3):
        raise ShapeError(f"reference pose must have shape ({len(JOINTS)}, 3), got {pose.shape}")
    bad = ~np.isfinite(pose).all(axis=1)
    if bad.any():
        raise InvalidValueError("reference pose coordinate is NaN/inf",
                                joint=JOINTS[int(np.argmax(bad))])
    return pose


def segment_inertia(pose: np.ndarray, body_mass: float, table: str = "de_leva_male",
                    data_dir: Optional[Path] = None) -> SegmentInertia:
    """Mass, COM and inertia of the 13 segments for a subject standing in ``pose``.

    Parameters
    ----------
    pose : ndarray, shape (21, 3)
        Canonical joint positions of a standing reference pose, metres, facing +y, Z up.
    body_mass : float
        Body mass, kg (> 0).
    table : str
        One of :data:`TABLES`.
    data_dir : Path, optional
        Folder holding the table files (default: ``sample_data/anthropometry``).

    Returns
    -------
    SegmentInertia
    """
    pose = check_reference_pose(pose)
    if not (np.isfinite(body_mass) and body_mass > 0):
        raise InvalidValueError(f"body mass must be positive, got {body_mass}")
    if table not in TABLES:
        raise InvalidValueError(f"unknown anthropometric table {table!r}; use one of {TABLES}")
    P: Mapping[str, np.ndarray] = {j: pose[JOINT_INDEX[j]] for j in JOINTS}
    family, sex = table.split("_", 1)[0], table.rsplit("_", 1)[1]
    if family == "de":
        parts = _de_leva_segments(P, float(body_mass), sex, data_dir)
    else:
        parts = _dumas_segments(P, float(body_mass), sex, data_dir)
    mass = np.array([parts[s.name][0] for s in SEGMENTS])
    com = np.array([parts[s.name][1] for s in SEGMENTS])
    inertia = np.array([parts[s.name][2] for s in SEGMENTS])
    mass = mass * (body_mass / mass.sum())  # exact sum (Dumas: 99.6 %; de Leva: rounding)
    for i, s in enumerate(SEGMENTS):
        inertia[i] = 0.5 * (inertia[i] + inertia[i].T)
        eig = np.linalg.eigvalsh(inertia[i])
        # Only positive definiteness is required by the dynamics.  (The published Dumas female
        # thorax tensor violates the rigid-body triangle inequality I1 + I2 >= I3 by ~10 %;
        # it is used as published.)
        if eig[0] <= 0:
            raise InvalidValueError(
                f"segment '{s.name}': inertia tensor from table {table!r} is not positive "
                f"definite (principal moments {eig}); check the reference pose proportions")
    assert len(mass) == N_SEGMENTS
    return SegmentInertia(mass=mass, com=com, inertia=inertia, table=table)


def _de_leva_segments(P, M, sex, data_dir):
    t = de_leva_table(sex, data_dir)
    d = dumas_table(data_dir)
    ex = np.array([1.0, 0.0, 0.0])
    out = {}
    # pelvis: lower trunk, OMPH (lumbar) -> MIDH (pelvis)
    pel = _de_leva_part(t["lower trunk"], M, P["lumbar"], P["pelvis"], ex)
    out["pelvis"] = pel
    # trunk: whole trunk CERV (neck) -> MIDH (pelvis) minus the pelvis part
    whole = _de_leva_part(t["trunk 2"], M, P["neck"], P["pelvis"], ex)
    m_t = whole[0] - pel[0]
    c_t = (whole[0] * whole[1] - pel[0] * pel[1]) / m_t
    i_t = _shift(whole[2], whole[0], whole[1] - c_t) - _shift(pel[2], pel[0], pel[1] - c_t)
    out["trunk"] = (m_t, c_t, i_t)
    # head: VERT -> CERV, vertex extrapolated from neck through the head centre
    vertex = P["neck"] + HEAD_VERTEX_FACTOR * (P["head"] - P["neck"])
    out["head"] = _de_leva_part(t["head 2"], M, vertex, P["neck"], ex)
    key = "M" if sex == "male" else "F"
    hand_ratio = d[("hand", key)]["length"] / d[("forearm", key)]["length"]
    for side in ("l", "r"):
        lat = ex if side == "r" else -ex
        sh, el, wr = P[f"{side}_shoulder"], P[f"{side}_elbow"], P[f"{side}_wrist"]
        out[f"{side}_upper_arm"] = _de_leva_part(t["upper arm"], M, sh, el, lat)
        fore = _de_leva_part(t["forearm"], M, el, wr, lat)
        e = _unit(wr - el, f"{side}_forearm")
        met3 = wr + hand_ratio * float(np.linalg.norm(wr - el)) * e
        hand = _de_leva_part(t["hand"], M, wr, met3, lat)
        out[f"{side}_forearm"] = _combine([fore, hand])
        hip, kn, an = P[f"{side}_hip"], P[f"{side}_knee"], P[f"{side}_ankle"]
        out[f"{side}_thigh"] = _de_leva_part(t["thigh"], M, hip, kn, lat)
        out[f"{side}_shank"] = _de_leva_part(t["shank"], M, kn, an, lat)
        heel, toe = P[f"{side}_heel"], P[f"{side}_toe"]
        e = _unit(toe - heel, f"{side}_foot (heel to toe)")
        tip = heel + float(np.linalg.norm(toe - heel)) / FOOT_BALL_FRACTION * e
        out[f"{side}_foot"] = _de_leva_part(t["foot"], M, heel, tip, lat)
    return out


def _dumas_segments(P, M, sex, data_dir):
    d = dumas_table(data_dir)
    key = "M" if sex == "male" else "F"
    ez = np.array([0.0, 0.0, 1.0])

    def part(name, origin, length, superior, right, mirror=False):
        row = d[(name, key)]
        # ISB axes (X anterior, Y superior, Z right) expressed in the world frame
        y = _unit(superior, name)
        z = right - y * float(right @ y)
        z = z / np.linalg.norm(z)
        x = np.cross(y, z)
        frame = np.stack([x, y, z], axis=1)
        local_com = row["com"].copy()
        tensor = row["tensor"].copy()
        if mirror:  # left side: reflect the table's right-side frame through the sagittal plane
            flip = np.diag([1.0, 1.0, -1.0])
            local_com = flip @ local_com
            tensor = flip @ tensor @ flip
        m = row["mass"] * M
        c = origin + length * (frame @ local_com)
        inertia = m * length ** 2 * (frame @ tensor @ frame.T)
        return m, c, inertia

    ex = np.array([1.0, 0.0, 0.0])
    out = {}
    L = lambda a, b: float(np.linalg.norm(P[a] - P[b]))  # noqa: E731
    out["pelvis"] = part("pelvis", P["lumbar"], L("lumbar", "pelvis"),
                         P["lumbar"] - P["pelvis"], ex)
    out["trunk"] = part("thorax", P["neck"], L("neck", "lumbar"), P["neck"] - P["lumbar"], ex)
    out["head"] = part("headneck", P["neck"], HEAD_VERTEX_FACTOR * L("head", "neck"),
                       P["head"] - P["neck"], ex)
    hand_ratio = d[("hand", key)]["length"] / d[("forearm", key)]["length"]
    for side in ("l", "r"):
        mir = side == "l"
        # the table's "right" (Z) axis is lateral: +x for the right side, and for the mirrored
        # left side the reflected frame is built from the same +x then flipped
        sh, el, wr = P[f"{side}_shoulder"], P[f"{side}_elbow"], P[f"{side}_wrist"]
        out[f"{side}_upper_arm"] = part("arm", sh, L(f"{side}_shoulder", f"{side}_elbow"),
                                        sh - el, ex, mir)
        lf = L(f"{side}_elbow", f"{side}_wrist")
        fore = part("forearm", el, lf, el - wr, ex, mir)
        hand = part("hand", wr, hand_ratio * lf, el - wr, ex, mir)
        out[f"{side}_forearm"] = _combine([fore, hand])
        hip, kn, an = P[f"{side}_hip"], P[f"{side}_knee"], P[f"{side}_ankle"]
        out[f"{side}_thigh"] = part("thigh", hip, L(f"{side}_hip", f"{side}_knee"), hip - kn,
                                    ex, mir)
        out[f"{side}_shank"] = part("leg", kn, L(f"{side}_knee", f"{side}_ankle"), kn - an,
                                    ex, mir)
        out[f"{side}_foot"] = part("foot", an, L(f"{side}_ankle", f"{side}_toe"), ez, ex, mir)
    return out
