"""Build the monocular 2D inputs of the main job: real CMU mocap seen by a moving camera.

A **synthetic projection of real motion capture**: the 3D joints of a real CMU clip
(``sample_data/mocap/<category>/<clip>.npz``, canonical joints, metres, Z up) are projected
through a pinhole (full perspective) camera that moves on a smooth, deterministic path while it
follows the subject, like a hand-held camera operator walking along.  There is no video: the
2D points are exact projections plus seeded Gaussian pixel noise, written as MonoKinetics track
CSV.  Lumbar and thorax are left out (``# missing:``), as a 2D keypoint detector (OpenPose,
COCO) gives neither.

Camera (OpenCV convention: x right, y down, z forward; ``x_px = f X_c / Z_c + c``):

* walking (``cmu_07_01_moving_cam.csv``): 1280 x 720, focal 1100 px (60 deg horizontal field of
  view), principal point at the image centre; the camera starts 4.8 m to the side and 2 m ahead
  of the walker, dollies along the walking direction at 60 % of the walker's speed (the view
  turns from front-side through side to back-side), with a height of 1.5 m +- 8 cm and a 25 cm
  sideways sway (hand-held wobble), aimed at the pelvis smoothed over 0.25 s;
* lifting (``cmu_115_06_moving_cam.csv``): 1280 x 720, focal 1100 px; the camera orbits the
  lifter from 35 to 80 deg off the facing direction at 3.8-4.4 m, 1.2 m high +- 5 cm.

Noise: 1.0 px standard deviation (seed 7).  The true camera per frame is stored next to each
CSV as ``<name>.camera.npz`` (``position`` (F, 3), ``rotation`` (F, 3, 3) world-to-camera,
``focal_px``, ``principal_point``, ``image_size``) for checking the recovered camera path.

Usage::

    python tools/build_projected_tracks.py [--out sample_data/tracks]

Writes the two CSVs, their camera files and a section of ``sample_data/SOURCES.md`` (replaced,
not duplicated, when re-run).  Deterministic.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from core.io import read_motion  # noqa: E402
from core.io.tracks_csv import write_tracks_csv  # noqa: E402
from core.types import Tracks2D  # noqa: E402

IMAGE_SIZE = (1280, 720)
FOCAL_PX = 1100.0
NOISE_PX = 1.0
SEED = 7
#: Joints a 2D keypoint detector cannot give (OpenPose / COCO have no spine points).
DETECTOR_MISSING = ("lumbar", "thorax")
BEGIN = "<!-- build_projected_tracks.py: begin (generated; edit the script, not this block) -->"
END = "<!-- build_projected_tracks.py: end -->"


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(F, 3, 3) world-to-camera rotations, rows x right, y down, z forward (Z up world)."""
    fwd = target - eye
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    return np.stack([right, np.cross(fwd, right), fwd], axis=1)


def _smooth(x: np.ndarray, fps: float, seconds: float) -> np.ndarray:
    """Gaussian smoothing along time (edge-padded)."""
    sigma = max(seconds * fps / 2.0, 1e-6)
    half = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.pad(x, ((half, half), (0, 0)), mode="edge")
    return np.stack([np.convolve(pad[:, i], k, mode="valid") for i in range(x.shape[1])], axis=1)


def walking_camera(pelvis: np.ndarray, fps: float) -> Tuple[np.ndarray, np.ndarray]:
    """Camera centres and world-to-camera rotations following a walker (module docstring)."""
    t = np.arange(len(pelvis)) / fps
    start, end = pelvis[0], pelvis[-1]
    heading = end - start
    heading[2] = 0.0
    heading /= np.linalg.norm(heading)
    side = np.cross([0.0, 0.0, 1.0], heading)          # left of the walker
    along = (pelvis - start) @ heading                 # metres walked
    dolly = 2.0 + 0.6 * along                          # camera 2 m ahead, moving at 60 %
    sway = 0.25 * np.sin(2 * np.pi * 0.45 * t + 0.4)
    eye = (start[None, :2] + dolly[:, None] * heading[None, :2]
           + (4.8 + sway)[:, None] * side[None, :2])
    height = 1.5 + 0.08 * np.sin(2 * np.pi * 0.7 * t + 1.1)
    eye = np.column_stack([eye, height])
    target = _smooth(pelvis, fps, 0.25)
    return eye, _look_at(eye, target)


def lifting_camera(motion) -> Tuple[np.ndarray, np.ndarray]:
    """Camera centres and rotations orbiting a (nearly) stationary lifter (module docstring)."""
    pel = motion.joint("pelvis")
    lat = motion.joint("r_hip") - motion.joint("l_hip")
    lat = np.nanmean(lat, axis=0)
    lat[2] = 0.0
    lat /= np.linalg.norm(lat)
    facing = np.cross([0.0, 0.0, 1.0], lat)            # forward = up x right
    F = motion.n_frames
    s = np.linspace(0.0, 1.0, F)
    ang = np.deg2rad(35.0 + 45.0 * (0.5 - 0.5 * np.cos(np.pi * s)))   # 35 -> 80 deg, eased
    dist = 3.8 + 0.6 * s
    centre = np.nanmean(pel, axis=0)
    dirs = np.cos(ang)[:, None] * facing + np.sin(ang)[:, None] * lat
    eye = centre[None, :] + dist[:, None] * dirs
    eye[:, 2] = 1.2 + 0.05 * np.sin(2 * np.pi * 1.3 * s)
    target = _smooth(pel, motion.fps, 0.3)
    target[:, 2] = np.maximum(target[:, 2] - 0.1, 0.3)
    return eye, _look_at(eye, target)


def project(positions: np.ndarray, eye: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Pinhole projection (Sec. 5's full-perspective camera), (F, J, 2) pixels."""
    c = np.array(IMAGE_SIZE, dtype=float) / 2.0
    Y = np.einsum("fij,fkj->fki", rot, positions - eye[:, None, :])
    if not (Y[..., 2] > 0.5).all():
        raise RuntimeError("a joint comes within 0.5 m of the camera plane")
    return FOCAL_PX * Y[..., :2] / Y[..., 2:3] + c


def build(clip: Path, category: str, out: Path, name: str) -> dict:
    motion = read_motion(clip)
    if category == "walking":
        eye, rot = walking_camera(motion.joint("pelvis"), motion.fps)
    else:
        eye, rot = lifting_camera(motion)
    xy = project(motion.positions, eye, rot)
    rng = np.random.default_rng(SEED)
    xy = np.round(xy + rng.normal(0.0, NOISE_PX, size=xy.shape), 2)   # 0.01 px is plenty
    keep = [i for i, j in enumerate(motion.joints) if j not in DETECTOR_MISSING]
    joints = tuple(motion.joints[i] for i in keep)
    xy = xy[:, keep]
    visible = np.isfinite(xy).all(axis=2)
    inside = ((xy[..., 0] >= 0) & (xy[..., 0] < IMAGE_SIZE[0]) & (xy[..., 1] >= 0)
              & (xy[..., 1] < IMAGE_SIZE[1]))
    if not inside.all():
        raise RuntimeError(f"{name}: {int((~inside).sum())} points leave the image")
    rel = clip.resolve().relative_to(REPO)
    src = (f"synthetic projection of real CMU mocap {rel} (clip {clip.stem}) by a moving "
           f"perspective camera, focal {FOCAL_PX:g} px, {NOISE_PX:g} px noise; "
           "tools/build_projected_tracks.py")
    tracks = Tracks2D(xy=xy, visible=visible, confidence=visible.astype(float), fps=motion.fps,
                      image_size=IMAGE_SIZE, joints=joints, source=src,
                      missing=DETECTOR_MISSING)
    out.mkdir(parents=True, exist_ok=True)
    write_tracks_csv(tracks, out / f"{name}.csv")
    np.savez_compressed(out / f"{name}.camera.npz", position=eye, rotation=rot,
                        focal_px=np.full(len(eye), FOCAL_PX),
                        principal_point=np.array(IMAGE_SIZE, float) / 2.0,
                        image_size=np.array(IMAGE_SIZE), fps=np.array(motion.fps))
    dist = np.linalg.norm(eye - motion.joint("pelvis"), axis=1)
    height_px = np.ptp(xy[..., 1], axis=1)
    return dict(name=name, clip=str(rel), frames=motion.n_frames, fps=motion.fps,
                distance=(float(dist.min()), float(dist.max())),
                travel=float(np.linalg.norm(eye[-1] - eye[0])),
                height_px=(float(height_px.min()), float(height_px.max())))


def _sources_section(rows: List[dict]) -> str:
    lines = [
        BEGIN, "",
        "## tracks/*_moving_cam.csv (tools/build_projected_tracks.py)", "",
        "**Synthetic 2D input made from real 3D motion capture** (there is no video): the real "
        "CMU joints of the clip named are projected through a moving full-perspective pinhole "
        f"camera, {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} px, focal {FOCAL_PX:g} px (60 deg horizontal "
        "field of view), principal point at the image centre, plus seeded Gaussian noise of "
        f"{NOISE_PX:g} px (seed {SEED}); no occlusions; lumbar and thorax left out, as a 2D "
        "keypoint detector gives neither.  The camera moves on a smooth deterministic path "
        "while it follows the subject (walking: starts 4.8 m to the side and 2 m ahead, dollies "
        "along at 60 % of the walking speed with 25 cm sway and 8 cm bob, so the view turns "
        "from front-side to back-side; lifting: orbits from 35 to 80 deg off the facing "
        "direction at 3.8-4.4 m, 1.2 m high).  The true camera per frame is in "
        "`<name>.camera.npz`.  Licence and credit: those of the CMU clips (see `mocap/` above: "
        "\"The data used in this project was obtained from mocap.cs.cmu.edu. The database was "
        "created with funding from NSF EIA-0196217.\").  **Not held out**: the bundled "
        "joint models are trained on every clip of `mocap/walking/` and `mocap/lifting/`, "
        "these included (the main job, `scripts/main_job.sh`, runs the second gait cycle of "
        "07_01, frames 94-157; the walking model's training sequence of 07_01 is its first "
        "cycle, frames 28-93, and its base poses use every frame).", "",
        "| file | 3D source | frames | camera distance to the pelvis | camera travel | "
        "subject height in the image |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `tracks/{r['name']}.csv` (+ `.camera.npz`) | `{r['clip']}` | {r['frames']} at "
            f"{r['fps']:g} fps | {r['distance'][0]:.1f}-{r['distance'][1]:.1f} m | "
            f"{r['travel']:.1f} m | {r['height_px'][0]:.0f}-{r['height_px'][1]:.0f} px |")
    lines += ["", END, ""]
    return "\n".join(lines)


def _update_sources(path: Path, section: str) -> None:
    text = path.read_text(encoding="utf-8") if path.exists() else "# Sources of sample_data\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1].lstrip("\n")
        text = head + section + ("\n" + tail if tail else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text, encoding="utf-8")


JOBS = (("cmu_07_01_moving_cam", "sample_data/mocap/walking/07_01.npz", "walking"),
        ("cmu_115_06_moving_cam", "sample_data/mocap/lifting/115_06.npz", "lifting"))


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "sample_data" / "tracks")
    ap.add_argument("--no-sources", action="store_true",
                    help="do not update sample_data/SOURCES.md")
    args = ap.parse_args(argv)
    rows = []
    for name, clip, category in JOBS:
        r = build(REPO / clip, category, args.out, name)
        rows.append(r)
        print(f"{name}: {r['frames']} frames from {r['clip']}, camera {r['distance'][0]:.1f}-"
              f"{r['distance'][1]:.1f} m away, travels {r['travel']:.1f} m, subject "
              f"{r['height_px'][0]:.0f}-{r['height_px'][1]:.0f} px tall")
    if not args.no_sources:
        _update_sources(REPO / "sample_data" / "SOURCES.md", _sources_section(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
