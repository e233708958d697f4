"""Rebuild the marker / C3D sample files of ``sample_data/markers`` and ``sample_data/c3d``.

Run from the repository root with the project's Python::

    .venv/bin/python sample_data/markers/derive.py [/path/to/shared/data]

It copies the small real files unmodified and derives two subsets (documented in
``sample_data/SOURCES.md``):

* ``markers/static_walk_1_first30.trc``: the first 30 of the 287 frames of the Rajagopal static
  trial, rows verbatim, ``NumFrames`` on line 3 set to 30 (everything else unchanged).
* ``c3d/markers_analogs_first50.c3d``: the first 50 of the 580 frames of pyomeca's
  ``markers_analogs.c3d``, markers only (analogs, EMG and force-plate parameters dropped),
  re-written with ezc3d (POINT:LABELS, RATE, UNITS kept; marker values unchanged).

The project never needs this script or the shared data at run or test time.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
COPIES = {
    "opensim/Rajagopal/ExpData/motion_capture_walk.trc": "markers/motion_capture_walk.trc",
    "pose2sim/S00_P00_T00_StaticTrial/pose-3d/S00_P00_T00_StaticTrial_0-12.trc":
        "markers/S00_P00_T00_StaticTrial_0-12.trc",
    "pose2sim/LICENSE": "markers/LICENSE.pose2sim",
    "c3d/Qualisys.c3d": "c3d/Qualisys.c3d",
    "c3d/LICENSE.ezc3d-testFiles": "c3d/LICENSE.ezc3d-testFiles",
    "c3d/BMC_Gait.c3d": "c3d/BMC_Gait.c3d",
    "c3d/LICENSE.BMC.txt": "c3d/LICENSE.BMC.txt",
    "pyomeca/LICENSE.md": "c3d/LICENSE.pyomeca.md",
}


def first_frames_trc(src: Path, dst: Path, n: int) -> None:
    lines = src.read_text().splitlines(keepends=True)
    keys = lines[1].split()
    values = lines[2].split()
    k = [x.lower() for x in keys].index("numframes")
    old = values[k]
    # replace the NumFrames value on line 3 only (first occurrence in its column)
    cells = lines[2].split("\t")
    for i, c in enumerate(cells):
        if c.strip() == old:
            cells[i] = c.replace(old, str(n))
            break
    lines[2] = "\t".join(cells)
    header, body = lines[:5], lines[5:]
    out, rows = [], 0
    for line in body:
        if line.strip():
            if rows == n:
                break
            rows += 1
        out.append(line)
    dst.write_text("".join(header + out))


def first_frames_c3d(src: Path, dst: Path, n: int) -> None:
    import ezc3d

    c = ezc3d.c3d(str(src))
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    rate = float(c["parameters"]["POINT"]["RATE"]["value"][0])
    units = c["parameters"]["POINT"]["UNITS"]["value"][0]
    pts = c["data"]["points"][:, :, :n]
    out = ezc3d.c3d()
    out["parameters"]["POINT"]["RATE"]["value"] = [rate]
    out["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    out.add_parameter("POINT", "UNITS", [units])
    out["data"]["points"] = pts
    out.write(str(dst))


def main(shared: Path) -> None:
    for src, dst in COPIES.items():
        d = ROOT / dst
        d.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shared / src, d)
    first_frames_trc(shared / "opensim/Rajagopal/ExpData/static_walk_1.trc",
                     ROOT / "markers/static_walk_1_first30.trc", 30)
    first_frames_c3d(shared / "pyomeca/markers_analogs.c3d",
                     ROOT / "c3d/markers_analogs_first50.c3d", 50)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("/work/shared/data"))
