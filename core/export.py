"""Exports of a :class:`core.result.Result`: CSV, OpenSim ``.mot`` (coordinates) and ``.sto``
(generalised forces, ground reaction forces), and everything at once for the CLI.

* :func:`write_result_csv`   one row per frame, units in the column names.
* :func:`write_opensim_mot`  model coordinates, OpenSim storage format, angles in degrees.
* :func:`write_opensim_sto`  generalised forces (``<coordinate>_moment`` / ``_force``) and the
  ground reaction forces in OpenSim's external-loads naming, Y up.
* :func:`write_external_loads_xml`  the ExternalLoads XML that tells OpenSim which foot each
  force group acts on.
* :func:`export_all`          CSV + .mot + .sto + GRF .mot/.xml + npz + summary JSON.

The files are written through :func:`core.io.opensim.write_opensim_table` and read back by
:func:`core.io.opensim.read_opensim_table` / :func:`core.io.opensim.read_grf_mot`.

Coordinate names
----------------
OpenSim labels are the model's DOF names (:data:`core.skeleton.DOF_NAMES`) with the dot replaced
by an underscore: ``pelvis_tx`` .. ``pelvis_ry``, ``trunk_flexion``, ``l_shank_flexion``, ...
These are MonoKinetics' own coordinates (root translation in the Z-up world frame, the
``Rz Rx Ry`` root rotation, the sign conventions of :mod:`core.skeleton`); they are *not* the
coordinates of an OpenSim model such as gait2354, and the files say so in a header comment.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from .errors import InvalidValueError
from .io.opensim import Y_UP_TO_Z_UP, OpenSimTable, write_opensim_table
from .result import FEET, Result
from .skeleton import DOF_NAMES

__all__ = [
    "csv_columns",
    "opensim_coordinate_names",
    "write_result_csv",
    "write_opensim_mot",
    "write_opensim_sto",
    "write_external_loads_xml",
    "export_all",
    "GRF_PREFIX",
]

PathLike = Union[str, Path]

#: DOF indices that are translations (generalised force in N, coordinate in m).
TRANSLATIONS = tuple(i for i, n in enumerate(DOF_NAMES) if n.split(".")[-1] in ("tx", "ty", "tz"))
#: Column prefix of each foot in the GRF columns (gait2354 style: right foot unprefixed,
#: left foot ``1_``), as in ``sample_data/opensim/Gait2354/subject01_walk1_grf.mot``.
GRF_PREFIX: Dict[str, str] = {"r_foot": "", "l_foot": "1_"}
#: OpenSim body each foot's force acts on (gait models' calcaneus).
FOOT_BODY: Dict[str, str] = {"r_foot": "calcn_r", "l_foot": "calcn_l"}
#: MonoKinetics (Z up) -> OpenSim (Y up): inverse of core.io.opensim.Y_UP_TO_Z_UP (row vectors).
Z_UP_TO_Y_UP = Y_UP_TO_Z_UP.T

_UNITS_COMMENT = "Units are S.I. units (second, meters, Newtons, ...)"


def _check(result: Result) -> Result:
    if not isinstance(result, Result):
        raise InvalidValueError(f"expected a Result, got {type(result).__name__}")
    return result


def opensim_coordinate_names() -> Tuple[str, ...]:
    """OpenSim labels of the 29 model coordinates (``pelvis.tx`` -> ``pelvis_tx``)."""
    return tuple(n.replace(".", "_") for n in DOF_NAMES)


# ------------------------------------------------------------------------------------ CSV
def _side(foot: str) -> str:
    return foot.split("_")[0]  # "l_foot" -> "l"


def csv_columns(result: Result) -> List[str]:
    """Column names of :func:`write_result_csv`, units in the names."""
    cols = ["time_s"]
    cols += [f"{j}_{a}_m" for j in result.joints for a in "xyz"]
    cols += [f"{n}_{'N' if i in TRANSLATIONS else 'Nm'}" for i, n in enumerate(DOF_NAMES)]
    cols += [f"{_side(f)}_grf_{a}_N" for f in FEET for a in "xyz"]
    cols += [f"{_side(f)}_cop_{a}_m" for f in FEET for a in "xyz"]
    cols += ["lumbar_torque_Nm", "phase"]
    return cols


def write_result_csv(result: Result, path: PathLike) -> Path:
    """Write one row per frame: time, joint positions, torques per DOF, GRF per foot, CoP,
    lumbar torque and motion phase.

    Columns (units in the names; world frame Z up, SI units): ``time_s``;
    ``<joint>_{x,y,z}_m`` for every joint of the result; ``<dof>_Nm`` for the rotational DOF
    and ``<dof>_N`` for the three root translations (always 0: the model has no root forces),
    DOF as in :data:`core.skeleton.DOF_NAMES` (e.g. ``r_shank.flexion_Nm``);
    ``{l,r}_grf_{x,y,z}_N``; ``{l,r}_cop_{x,y,z}_m`` (empty where the foot carries no load);
    ``lumbar_torque_Nm`` (positive = extension); ``phase`` (integer label).

    Values are written with Python's shortest round-trip float format; a missing value is an
    empty field.  Returns the path.
    """
    result = _check(result)
    path = Path(path)
    F = result.n_frames
    body = np.column_stack([
        result.time[:, None], result.positions.reshape(F, -1), result.torques,
        result.foot_forces.reshape(F, -1), result.cop.reshape(F, -1),
        result.lumbar_torque[:, None]])
    lines = [",".join(csv_columns(result))]
    for row, ph in zip(body.tolist(), result.phases.tolist()):
        lines.append(",".join("" if v != v else repr(v) for v in row) + f",{int(ph)}")
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


# -------------------------------------------------------------------------------- OpenSim
def write_opensim_mot(result: Result, path: PathLike, *, name: str = "Coordinates",
                      precision: int = 8) -> Path:
    """Write the model coordinates ``q`` as an OpenSim ``.mot`` (``inDegrees=yes``).

    Rotations in degrees, the root translations in metres, the labels of
    :func:`opensim_coordinate_names`; the header follows OpenSim's IK output (see
    ``sample_data/opensim/Gait2354/subject01_walk1_ik.mot``): name, ``version=1``, ``nRows``,
    ``nColumns``, ``inDegrees=yes``, the units comments, ``endheader``.  Returns the path.
    """
    result = _check(result)
    q = result.q.copy()
    rot = [i for i in range(len(DOF_NAMES)) if i not in TRANSLATIONS]
    q[:, rot] = np.degrees(q[:, rot])
    table = OpenSimTable(
        name=name, columns=opensim_coordinate_names(), data=q, time=result.time,
        in_degrees=True,
        comments=("", _UNITS_COMMENT, "Angles are in degrees.",
                  "MonoKinetics model coordinates (core.skeleton.DOF_NAMES); world frame Z up.",
                  ""))
    write_opensim_table(table, path, precision=precision)
    return Path(path)


def _grf_block(result: Result) -> Tuple[List[str], np.ndarray]:
    """GRF columns in OpenSim's naming and Y-up frame (gait2354 column order)."""
    F = result.n_frames
    cols: List[str] = []
    blocks: List[np.ndarray] = []
    order = ("r_foot", "l_foot")
    for foot in order:
        i = FEET.index(foot)
        pre = GRF_PREFIX[foot]
        force = result.foot_forces[:, i] @ Z_UP_TO_Y_UP.T
        cop = result.cop[:, i]
        cop = np.where(np.isfinite(cop), cop, 0.0) @ Z_UP_TO_Y_UP.T  # unloaded: 0, as OpenSim
        cols += [f"{pre}ground_force_v{a}" for a in "xyz"]
        cols += [f"{pre}ground_force_p{a}" for a in "xyz"]
        blocks += [force, cop]
    for foot in order:
        cols += [f"{GRF_PREFIX[foot]}ground_torque_{a}" for a in "xyz"]
        blocks.append(np.zeros((F, 3)))
    return cols, np.column_stack(blocks)


def write_opensim_sto(result: Result, path: PathLike, *, forces: bool = True, grf: bool = True,
                      name: Optional[str] = None, precision: int = 8) -> Path:
    """Write generalised forces and / or ground reaction forces as an OpenSim ``.sto``.

    Parameters
    ----------
    result : Result
    path : str or Path
    forces : bool
        ``<coordinate>_moment`` (N m) for every rotational coordinate and ``<coordinate>_force``
        (N) for the three root translations, as OpenSim's inverse dynamics names them
        (``sample_data/opensim/Gait2354/inverse_dynamics.sto``).
    grf : bool
        Per foot ``ground_force_v{x,y,z}`` (N), ``ground_force_p{x,y,z}`` (CoP, m; 0 where the
        foot carries no load) and ``ground_torque_{x,y,z}`` (N m), right foot unprefixed and
        left foot prefixed ``1_`` (gait2354's external loads), in OpenSim's frame (Y up):
        ``(x, y, z)_ours -> (y, z, x)_opensim``, the inverse of the readers'
        ``(x, y, z)_opensim -> (z, x, y)_ours``.  The torque columns are 0: the contact model's
        forces act at points and their resultant is applied at the CoP, whose free vertical
        moment the result does not keep.
    name : str, optional
        First header line (default ``"Inverse Dynamics Generalized Forces"`` with forces,
        ``"Ground Reaction Forces"`` for GRF only).

    Returns the path.  ``inDegrees=no``.
    """
    result = _check(result)
    if not (forces or grf):
        raise InvalidValueError("nothing to write: forces=False and grf=False")
    cols: List[str] = []
    data: List[np.ndarray] = []
    if forces:
        cols += [f"{c}_{'force' if i in TRANSLATIONS else 'moment'}"
                 for i, c in enumerate(opensim_coordinate_names())]
        data.append(result.torques)
    if grf:
        gc, gd = _grf_block(result)
        cols += gc
        data.append(gd)
    if name is None:
        name = "Inverse Dynamics Generalized Forces" if forces else "Ground Reaction Forces"
    table = OpenSimTable(name=name, columns=tuple(cols), data=np.column_stack(data),
                         time=result.time, in_degrees=False)
    write_opensim_table(table, path, precision=precision)
    return Path(path)


def write_external_loads_xml(path: PathLike, datafile: str) -> Path:
    """OpenSim ExternalLoads XML for the GRF columns of :func:`write_opensim_sto`.

    Names the force groups ``right`` (``ground_force_*`` on ``calcn_r``) and ``left``
    (``1_ground_force_*`` on ``calcn_l``), expressed in ground, with ``datafile`` as the data
    source.  Saved as ``<grf file stem>.xml`` beside the GRF file,
    :func:`core.io.opensim.read_grf_mot` picks it up and names the plates left / right.
    """
    parts = ['<?xml version="1.0" encoding="UTF-8"?>', '<OpenSimDocument Version="30000">',
             '\t<ExternalLoads name="MonoKinetics">', "\t\t<objects>"]
    for foot, side in (("r_foot", "right"), ("l_foot", "left")):
        pre = GRF_PREFIX[foot]
        parts += [f'\t\t\t<ExternalForce name="{side}">',
                  "\t\t\t\t<isDisabled>false</isDisabled>",
                  f"\t\t\t\t<applied_to_body>{FOOT_BODY[foot]}</applied_to_body>",
                  "\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>",
                  "\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>",
                  f"\t\t\t\t<force_identifier>{pre}ground_force_v</force_identifier>",
                  f"\t\t\t\t<point_identifier>{pre}ground_force_p</point_identifier>",
                  f"\t\t\t\t<torque_identifier>{pre}ground_torque_</torque_identifier>",
                  "\t\t\t\t<data_source_name>Unassigned</data_source_name>",
                  "\t\t\t</ExternalForce>"]
    parts += ["\t\t</objects>", "\t\t<groups/>", f"\t\t<datafile>{datafile}</datafile>",
              "\t</ExternalLoads>", "</OpenSimDocument>"]
    path = Path(path)
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- everything
def export_all(result: Result, out_dir: PathLike, stem: str = "result") -> Dict[str, Path]:
    """Write every export of a result into ``out_dir`` (created if needed).

    Files: ``<stem>.csv``, ``<stem>_coordinates.mot``, ``<stem>_forces.sto`` (generalised
    forces), ``<stem>_grf.mot`` + ``<stem>_grf.xml`` (GRF with its ExternalLoads),
    ``<stem>.npz`` (:meth:`Result.save_npz`), ``<stem>_summary.json``
    (:func:`core.analysis.summary` plus :func:`core.analysis.lift_report` for lifting results).

    Returns
    -------
    dict
        ``{"csv", "mot", "sto", "grf", "grf_xml", "npz", "summary"}`` -> path.
    """
    from .analysis import lift_report, summary

    result = _check(result)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": write_result_csv(result, out / f"{stem}.csv"),
        "mot": write_opensim_mot(result, out / f"{stem}_coordinates.mot"),
        "sto": write_opensim_sto(result, out / f"{stem}_forces.sto", grf=False),
        "grf": write_opensim_sto(result, out / f"{stem}_grf.mot", forces=False),
    }
    paths["grf_xml"] = write_external_loads_xml(out / f"{stem}_grf.xml", paths["grf"].name)
    result.save_npz(out / f"{stem}.npz")
    paths["npz"] = out / f"{stem}.npz"
    info = summary(result)
    if result.category == "lifting":
        info["lift_reports"] = [r.as_dict() for r in lift_report(result)]
    paths["summary"] = out / f"{stem}_summary.json"
    paths["summary"].write_text(json.dumps(info, indent=1, allow_nan=False), encoding="utf-8")
    return paths
