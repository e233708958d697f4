"""The result of the full pipeline (tracks -> NRSfM -> joint model -> physics -> camera).

:class:`Result` is the one object the Blender bake, the exporters and the CLI consume.  It is plain
data (numpy arrays + a few scalars) and saves to / loads from ``.npz`` with ``allow_pickle=False``.

Conventions: metres, seconds, newtons, newton-metres, radians; Z up, right-handed world frame
with the ground plane at z = 0; arrays time-first with F frames at ``fps``.
"""
from __future__ import annotations

import json
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np

from .errors import InputFormatError, ShapeError
from .skeleton import DOF_NAMES, JOINTS

RESULT_VERSION = 1

#: Feet in the order of every per-foot array.
FEET: Tuple[str, str] = ("l_foot", "r_foot")


@dataclass(frozen=True)
class CameraPath:
    """Recovered camera per frame (world frame, Z up).

    Attributes
    ----------
    position : (F, 3) camera centre, m.
    rotation : (F, 3, 3) world-to-camera rotation (rows: camera x right, y down, z forward,
        OpenCV convention).
    model : ``"weak_perspective"`` or ``"perspective"``.
    scale : (F,) weak-perspective scale in pixels per metre (``model == "weak_perspective"``).
    focal_px : (F,) focal length in pixels (``model == "perspective"``; NaN otherwise).
    image_size : (width, height) in pixels.
    residual_px : (F,) RMS reprojection error of the visible joints per frame.
    principal_point : (cx, cy) in pixels, optional
        Where the optical axis meets the image; ``None`` = the centre of ``image_size``
        (:func:`core.camera.recover_camera_path` sets it when the tracks give no image size).
    """

    position: np.ndarray
    rotation: np.ndarray
    model: str
    scale: np.ndarray
    focal_px: np.ndarray
    image_size: Tuple[int, int]
    residual_px: np.ndarray
    principal_point: Optional[Tuple[float, float]] = None


@dataclass(frozen=True)
class Result:
    """Everything the pipeline produces for one clip.

    Attributes
    ----------
    fps : float
    joints : tuple of str
        Canonical joints of ``positions`` / ``nrsfm_positions`` (canonical order).
    positions : (F, J, 3)
        Simulated joint positions with global translation, m, world frame.
    q : (F, 29)
        Model coordinates (``core.skeleton.DOF_NAMES``), m and rad.
    qdot : (F, 29)
    torques : (F, 29)
        Generalised joint torques of Eq. 7 per DOF, N m (the 6 root entries are 0: no root forces).
    contact_points : tuple of str
        Names of the contact points (e.g. ``"l_heel"``, ``"l_ball"``, ...).
    contact_forces : (F, P, 3)
        Contact force on the body at each contact point, N.
    foot_forces : (F, 2, 3)
        Total ground reaction force per foot (``FEET`` order), N.
    cop : (F, 2, 3)
        Centre of pressure per foot, m (NaN where the foot carries no load).
    phases : (F,) int
        Motion-phase label per frame (index into the spring-parameter sets).
    lumbar_torque : (F,)
        Lumbar flexion/extension torque, N m (positive = extension moment), used by E_lv.
    e_lv : float
        Lumbar dynamic effort ``sum_t tau_lv,t^2`` (Sec. 6.3), N^2 m^2.
    body_mass, body_height : float
        kg, m.
    nrsfm_positions : (F, J, 3)
        The rough NRSfM reconstruction for comparison, m (aligned to the simulated motion).
    bone_lengths_nrsfm : (F, n_bones)
        Bone lengths of the NRSfM reconstruction per frame (``core.skeleton.BONES`` order
        restricted to ``joints``), m.
    reprojection_px : float
        RMS reprojection error of the NRSfM stage, pixels.
    knn_distance : float
        Distance of the query from its nearest training sample in the joint space (normalised
        units; larger = farther from anything the model has seen).
    camera : CameraPath, optional
    category : str
        Motion category of the model used (``"walking"``, ``"lifting"``, ...).
    source : str
        The tracks file.
    warnings : tuple of str
        What the pipeline wants the user to know (the query is far from the training set, a
        fallback Theta was used, the camera could not be recovered, ...); empty when all went
        as planned.
    """

    fps: float
    joints: Tuple[str, ...]
    positions: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    torques: np.ndarray
    contact_points: Tuple[str, ...]
    contact_forces: np.ndarray
    foot_forces: np.ndarray
    cop: np.ndarray
    phases: np.ndarray
    lumbar_torque: np.ndarray
    e_lv: float
    body_mass: float
    body_height: float
    nrsfm_positions: np.ndarray
    bone_lengths_nrsfm: np.ndarray
    reprojection_px: float
    knn_distance: float
    camera: Optional[CameraPath] = None
    category: str = ""
    source: str = ""
    warnings: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        F = np.asarray(self.positions).shape[0]
        J = len(self.joints)
        P = len(self.contact_points)
        want = {
            "positions": (F, J, 3), "q": (F, len(DOF_NAMES)), "qdot": (F, len(DOF_NAMES)),
            "torques": (F, len(DOF_NAMES)), "contact_forces": (F, P, 3),
            "foot_forces": (F, 2, 3), "cop": (F, 2, 3), "phases": (F,), "lumbar_torque": (F,),
            "nrsfm_positions": (F, J, 3),
        }
        for name, shape in want.items():
            a = np.asarray(getattr(self, name))
            if a.shape != shape:
                raise ShapeError(f"Result.{name} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, name, a.astype(int if name == "phases" else float))
        object.__setattr__(self, "warnings", tuple(str(w) for w in self.warnings))
        if any(j not in JOINTS for j in self.joints):
            raise ShapeError("Result.joints must be canonical joint names")
        if self.camera is not None:
            for name in ("position", "rotation", "scale", "focal_px", "residual_px"):
                a = np.asarray(getattr(self.camera, name))
                if a.shape[0] != F:
                    raise ShapeError(f"CameraPath.{name} has {a.shape[0]} frames, expected {F}")

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def time(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps

    def save_npz(self, path: "str | Path") -> None:
        arrays: Dict[str, np.ndarray] = {}
        meta: dict = {"kind": "Result", "version": RESULT_VERSION}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "camera":
                continue
            if isinstance(v, np.ndarray):
                arrays[f.name] = v
            else:
                meta[f.name] = list(v) if isinstance(v, tuple) else v
        if self.camera is not None:
            for f in fields(CameraPath):
                v = getattr(self.camera, f.name)
                if isinstance(v, np.ndarray):
                    arrays["camera_" + f.name] = v
                else:
                    meta["camera_" + f.name] = list(v) if isinstance(v, tuple) else v
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load_npz(cls, path: "str | Path") -> "Result":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise InputFormatError("file not found", path=path) from None
        except Exception as exc:  # zipfile / ValueError / OSError: not an npz
            raise InputFormatError(f"not a readable .npz file ({exc})", path=path) from None
        meta = json.loads(str(arrays.pop("meta", "{}")))
        if meta.get("kind") != "Result" or meta.get("version") != RESULT_VERSION:
            raise InputFormatError(
                f"not a MonoKinetics Result v{RESULT_VERSION} "
                f"(kind={meta.get('kind')!r}, version={meta.get('version')!r})", path=path)
        camera = None
        if "camera_position" in arrays:
            camera = CameraPath(**{f.name: (arrays.pop("camera_" + f.name)
                                            if "camera_" + f.name in arrays
                                            else meta.pop("camera_" + f.name, f.default))
                                   for f in fields(CameraPath)})
            pp = camera.principal_point
            camera = CameraPath(**{**camera.__dict__,
                                   "image_size": tuple(camera.image_size),
                                   "principal_point": None if pp is None else tuple(pp)})
        kw = {}
        for f in fields(cls):
            if f.name == "camera":
                continue
            if f.name in arrays:
                v = arrays[f.name]
            elif f.name in meta or f.default is MISSING:
                v = meta[f.name]
            else:  # a field added after the file was written: its default
                v = f.default
            kw[f.name] = tuple(v) if isinstance(v, list) else v
        return cls(camera=camera, **kw)
