"""Build ``sample_data/tracks/`` from the Pose2Sim demo (real OpenPose BODY_25B detections).

What it writes (all from perfanalytics/pose2sim @a948c205, BSD-3-Clause):

* ``pose2sim_balancing_cam01_json/``, ``pose2sim_balancing_cam02_json/``: unmodified copies of
  ``S00_P00_T01_BalancingTrial/pose-associated/camXX_json`` (100 frames, the tracked participant
  only, 1088 x 1920 portrait, 60 fps);
* ``pose2sim_balancing_cam01_raw_json/``: unmodified copies of frames 33-41 of the raw
  multi-person detections ``pose/cam01_json`` (2 people per frame, 3 in frame 37 where OpenPose
  split the participant into an upper-body and a lower-body detection);
* ``pose2sim_balancing_cam01.csv`` / ``pose2sim_balancing_cam02.csv``: the same tracks as the
  JSON folders in the MonoKinetics track CSV (read with ``min_confidence=0.3``);
* ``LICENSE.pose2sim`` and a section of ``sample_data/SOURCES.md``.

Usage::

    python tools/build_sample_tracks.py [--pose2sim /work/shared/data/pose2sim] [--out DIR]

Re-running is idempotent (the SOURCES.md section is replaced, not duplicated).
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import List, Optional

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from core.io.openpose import read_openpose_folder  # noqa: E402
from core.io.tracks_csv import write_tracks_csv  # noqa: E402

DEFAULT_POSE2SIM = Path("/work/shared/data/pose2sim")
TRIAL = "S00_P00_T01_BalancingTrial"
FPS = 60.0
IMAGE_SIZE = (1088, 1920)
RAW_FRAMES = range(33, 42)
COMMIT = "a948c205"
BEGIN = "<!-- build_sample_tracks.py: begin (generated; edit the script, not this block) -->"
END = "<!-- build_sample_tracks.py: end -->"


def _copy_folder(src: Path, dst: Path, names: Optional[List[str]] = None) -> int:
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    files = sorted(src.glob("*.json")) if names is None else [src / n for n in names]
    for f in files:
        shutil.copyfile(f, dst / f.name)  # copyfile: contents only, not the read-only mode
    return len(files)


def _sources_section(n_cam: dict, n_raw: int) -> str:
    rows = []
    for cam, n in n_cam.items():
        rows.append(f"| `tracks/pose2sim_balancing_{cam}_json/` | `{TRIAL}/pose-associated/"
                    f"{cam}_json/*.json` | OpenPose BODY_25B, tracked participant, {n} frames | "
                    "unmodified copies |")
        rows.append(f"| `tracks/pose2sim_balancing_{cam}.csv` | the folder above | the same "
                    f"tracks as MonoKinetics track CSV, {FPS:g} fps, "
                    f"{IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} | `read_openpose_folder(min_confidence=0.3)`"
                    " + `write_tracks_csv` |")
    rows.append(f"| `tracks/pose2sim_balancing_cam01_raw_json/` | `{TRIAL}/pose/cam01_json/"
                f"cam01.{RAW_FRAMES[0]:04d}..{RAW_FRAMES[-1]:04d}.json` | raw multi-person "
                f"detections, {n_raw} frames (3 people in frame 37: the participant split in "
                "two) | unmodified copies |")
    return "\n".join([
        BEGIN, "",
        "## tracks/ (tools/build_sample_tracks.py)", "",
        "### Pose2Sim demo: real video, OpenPose 2D keypoints",
        f"Source: github perfanalytics/pose2sim @{COMMIT}, "
        f"`Pose2Sim/S00_Demo_Session/S00_P00_SingleParticipant/` (`{TRIAL}`: one real "
        "participant balancing on one leg, synchronised portrait cameras "
        f"{IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} at {FPS:g} fps).  Licence: BSD 3-Clause, "
        "Copyright (c) 2022, perfanalytics; the licence text is in "
        "`tracks/LICENSE.pose2sim` and must stay with these files.  Credit: Pagnon D, "
        "Domalain M, Reveret L. Pose2Sim: an open-source Python package for multiview "
        "markerless kinematics. Journal of Open Source Software 7(77), 4362, 2022.", "",
        "| file | source | description | derivation |",
        "|---|---|---|---|",
        *rows,
        "| `tracks/LICENSE.pose2sim` | `LICENSE` | BSD 3-Clause licence of Pose2Sim | "
        "unmodified copy |",
        "", END, ""])


def _update_sources(path: Path, section: str) -> None:
    text = path.read_text(encoding="utf-8") if path.exists() else "# Sources of sample_data\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1].lstrip("\n")
        text = head + section + ("\n" + tail if tail else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text, encoding="utf-8")


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pose2sim", type=Path, default=DEFAULT_POSE2SIM,
                        help="root of the Pose2Sim demo data (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=REPO / "sample_data" / "tracks",
                        help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    trial = args.pose2sim / TRIAL
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    n_cam = {}
    for cam in ("cam01", "cam02"):
        dst = out / f"pose2sim_balancing_{cam}_json"
        n_cam[cam] = _copy_folder(trial / "pose-associated" / f"{cam}_json", dst)
        tracks = read_openpose_folder(dst, fps=FPS, image_size=IMAGE_SIZE, min_confidence=0.3)
        write_tracks_csv(tracks, out / f"pose2sim_balancing_{cam}.csv",
                         source=f"Pose2Sim demo {TRIAL} pose-associated/{cam}_json "
                                f"(perfanalytics/pose2sim @{COMMIT}, BSD-3-Clause)")
        print(f"{cam}: {tracks.n_frames} frames, {tracks.n_joints} joints, "
              f"{100 * tracks.occlusion_fraction:.1f} % invisible, missing {tracks.missing}")
    raw_names = [f"cam01.{i:04d}.json" for i in RAW_FRAMES]
    n_raw = _copy_folder(trial / "pose" / "cam01_json", out / "pose2sim_balancing_cam01_raw_json",
                         raw_names)
    shutil.copyfile(args.pose2sim / "LICENSE", out / "LICENSE.pose2sim")
    _update_sources(out.parent / "SOURCES.md", _sources_section(n_cam, n_raw))
    print(f"raw multi-person frames: {n_raw}; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
