"""Build a plausible synthetic :class:`core.result.Result` from a real mocap clip, for bake tests.

Joint positions are the real CMU walk ``sample_data/mocap/walking/07_01.npz`` (metres, Z up);
everything the pipeline would compute is synthetic with known, documented values:

* torques: DOF ``k`` (internal) ``A_k sin(2 pi t / T + 0.3 k)``, ``A_k = 5 + 3 k`` N m, root 0;
* contact: a foot is on the ground where its lowest sole point (heel / toe) is within 2.5 cm of
  its own running minimum over 1 s (the clip's floor is not level); there the foot carries
  ``0.6 m g (1 + 0.2 sin)`` N vertically plus small horizontal components, elsewhere 0 N; the
  first loaded frame of every contact carries only 5 N (below the bake's 20 N default threshold);
* centre of pressure: midpoint of heel and toe on the floor (z = 0) where loaded, NaN elsewhere;
* lumbar torque = minus the trunk flexion torque, ``e_lv = sum(lumbar_torque ** 2)``;
* NRSfM positions: the joints plus seeded 2 cm noise, NaN for ``l_wrist`` on frames 10-12;
* camera: orbits the walker at 6 m, 1.5 m high, looking at the pelvis; weak perspective with
  ``scale = 250 (1 + 0.05 sin)`` px/m (principal point: the image centre), or perspective with
  ``focal_px = 1500 + 100 sin`` and the principal point (652, 349); image 1280 x 720.

Usage: ``python tests/addon/make_result.py OUT.npz [--camera perspective] [--frames N]``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from core.result import CameraPath, Result  # noqa: E402
from core.skeleton import BONES, DOF_NAMES, JOINTS  # noqa: E402
from core.types import Motion3D  # noqa: E402

SAMPLE = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"
BODY_MASS = 72.0
BODY_HEIGHT = 1.78
IMAGE_SIZE = (1280, 720)
PRINCIPAL_POINT = (652.0, 349.0)  # px, the perspective camera's (off the image centre)
G = 9.81


def _look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(F, 3, 3) world-to-camera rotations, OpenCV rows (x right, y down, z forward)."""
    fwd = target - position
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd], axis=1)


def _running_min(x: np.ndarray, half: int) -> np.ndarray:
    return np.array([x[max(0, i - half):i + half + 1].min() for i in range(len(x))])


def make_result(mocap: "str | Path" = SAMPLE, *, camera_model: str = "weak_perspective",
                n_frames: "int | None" = None, seed: int = 0) -> Result:
    """The synthetic Result of the module docstring.

    ``n_frames`` longer than the clip plays it forwards and backwards (a benchmark length).
    """
    m = Motion3D.load_npz(mocap)
    assert m.joints == JOINTS, "the sample must hold every canonical joint"
    pos = m.positions
    if n_frames is not None:
        order = np.r_[np.arange(len(pos)), np.arange(len(pos))[::-1]]
        idx = np.resize(order, n_frames)
        pos = pos[idx]
    F = len(pos)
    fps = m.fps
    t = np.arange(F) / fps
    T = F / fps
    rng = np.random.default_rng(seed)

    torques = np.zeros((F, len(DOF_NAMES)))
    for k in range(6, len(DOF_NAMES)):
        torques[:, k] = (5.0 + 3.0 * k) * np.sin(2 * np.pi * t / T + 0.3 * k)
    lumbar = -torques[:, DOF_NAMES.index("trunk.flexion")]

    J = {j: i for i, j in enumerate(JOINTS)}
    foot_forces = np.zeros((F, 2, 3))
    cop = np.full((F, 2, 3), np.nan)
    contact_points = ("l_heel", "l_toe", "r_heel", "r_toe")
    contact_forces = np.zeros((F, 4, 3))
    for foot, side in enumerate("lr"):
        heel, toe = pos[:, J[f"{side}_heel"]], pos[:, J[f"{side}_toe"]]
        low = np.minimum(heel[:, 2], toe[:, 2])
        on = low - _running_min(low, int(fps // 2)) < 0.025
        phase = 2 * np.pi * t / T + foot
        f = np.stack([20.0 * np.sin(phase), 60.0 * np.cos(phase),
                      0.6 * BODY_MASS * G * (1 + 0.2 * np.sin(2 * phase))], axis=1)
        first = on & ~np.r_[False, on[:-1]]
        f[first] *= 5.0 / np.linalg.norm(f[first], axis=1, keepdims=True)
        foot_forces[on, foot] = f[on]
        mid = 0.5 * (heel + toe)
        mid[:, 2] = 0.0
        cop[on, foot] = mid[on]
        contact_forces[:, 2 * foot] = contact_forces[:, 2 * foot + 1] = 0.5 * foot_forces[:, foot]

    q = np.zeros((F, len(DOF_NAMES)))
    q[:, :3] = pos[:, J["pelvis"]]
    qdot = np.gradient(q, 1.0 / fps, axis=0)

    nrsfm = pos + rng.normal(0.0, 0.02, pos.shape)
    nrsfm[10:13, J["l_wrist"]] = np.nan
    bones = np.stack([np.linalg.norm(nrsfm[:, J[c]] - nrsfm[:, J[p]], axis=1)
                      for p, c in BONES], axis=1)

    centre = pos[:, J["pelvis"]]
    mean = centre.mean(axis=0)
    ang = np.deg2rad(-120.0 + 40.0 * t / T)
    cam_pos = np.stack([mean[0] + 6.0 * np.cos(ang), mean[1] + 6.0 * np.sin(ang),
                        np.full(F, 1.5)], axis=1)
    rot = _look_at(cam_pos, centre)
    wiggle = np.sin(2 * np.pi * t / T)
    if camera_model == "weak_perspective":
        scale, focal = 250.0 * (1 + 0.05 * wiggle), np.full(F, np.nan)
    elif camera_model == "perspective":
        scale, focal = np.full(F, np.nan), 1500.0 + 100.0 * wiggle
    else:
        raise ValueError(f"unknown camera model {camera_model!r}")
    camera = CameraPath(position=cam_pos, rotation=rot, model=camera_model, scale=scale,
                        focal_px=focal, image_size=IMAGE_SIZE,
                        residual_px=2.0 + 0.5 * np.abs(wiggle),
                        principal_point=None if camera_model == "weak_perspective"
                        else PRINCIPAL_POINT)

    return Result(
        fps=fps, joints=JOINTS, positions=pos, q=q, qdot=qdot, torques=torques,
        contact_points=contact_points, contact_forces=contact_forces, foot_forces=foot_forces,
        cop=cop, phases=(t > T / 2).astype(int), lumbar_torque=lumbar,
        e_lv=float(np.sum(lumbar ** 2)), body_mass=BODY_MASS, body_height=BODY_HEIGHT,
        nrsfm_positions=nrsfm, bone_lengths_nrsfm=bones, reprojection_px=3.25,
        knn_distance=0.42, camera=camera, category="walking", source=str(Path(mocap)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--camera", default="weak_perspective",
                    choices=("weak_perspective", "perspective"))
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--mocap", type=Path, default=SAMPLE)
    args = ap.parse_args(argv)
    make_result(args.mocap, camera_model=args.camera, n_frames=args.frames).save_npz(args.out)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
