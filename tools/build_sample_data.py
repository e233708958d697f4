"""Rebuild ``sample_data/`` (mocap and OpenSim parts) from the public source files.

Usage::

    .venv/bin/python tools/build_sample_data.py [--shared /work/shared/data] [--out sample_data]

What it writes (deterministic: same inputs, same bytes; npz members carry a fixed timestamp):

``mocap/walking/<clip>.npz``
    The 27 CMU straight-line walking clips (02_01, 02_02, 05_01, 06_01, 07_01-07_12,
    08_01-08_11) as :class:`core.types.Motion3D` (canonical joints, metres, Z up, heels derived),
    converter T-pose dropped, **decimated 120 -> 60 Hz** (every 2nd captured frame, no
    interpolation).
``mocap/lifting/<clip>.npz``
    115_02, 115_06, 115_09, 115_10 (30 fps as stored) and 02_06 (120 Hz, every 4th captured
    frame -> **30 Hz**): all lifting clips at 30 Hz.
``mocap/index.json``
    One entry per clip: clip, category, technique (``bent_back`` / ``bent_knees`` / ``mixed``;
    ``null`` for walking), fps, frames, description (``cmu_index.csv``), file, source file,
    source fps and frames, dropped T-pose frames.
``mocap/bvh/``
    Three unmodified BVH files for the reader tests: 07_01 (the main job's clip), 07_12 (the
    clip with a second all-zero frame), 115_06_30fps.
``opensim/``
    Unmodified copies of the small OpenSim example files (Gait2354 GRF .mot + ExternalLoads
    .xml, TRC, IK .mot, ID reference .sto; Gait10dof18musc ID .sto and IK .mot), a row-decimated
    excerpt of Rajagopal's 2000 Hz GRF (every 10th row, 200 Hz; the ``ground_force_r_`` /
    ``_l_`` column style), and ``subject01_walk.npz``: the TRC markers mapped to canonical joints
    by ``core.io.trc.read_trc`` with the Gait2354 force plates attached (built only when
    ``core/io/trc.py`` exists; otherwise reported as a gap).
``SOURCES.md``
    Only the block between the ``build_sample_data`` markers is (re)written; other sections
    are kept.

Finally, when ``tools/build_sample_tracks.py`` exists, its ``main()`` runs so that one command
rebuilds all of ``sample_data``.
"""
from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import shutil
import sys
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Dict, List, Optional

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from core.io.bvh import detect_tpose_frames, load_bvh, read_bvh  # noqa: E402
from core.io.opensim import read_grf_mot  # noqa: E402

WALKING = (["02_01", "02_02", "05_01", "06_01"]
           + [f"07_{i:02d}" for i in range(1, 13)] + [f"08_{i:02d}" for i in range(1, 12)])
#: clip -> (BVH file, technique).  Techniques from the CMU descriptions and checked on the data:
#: bent back = hips stay high (pelvis 0.85-0.92 m), knee angle >= 131 deg, trunk up to 67 deg
#: from vertical; bent knees = pelvis down to 0.51 m, knee angle down to 54-57 deg, trunk <= 27
#: deg; 02_06 "mixed" = knees to 55 deg *and* trunk to 61 deg.
LIFTING = {
    "115_02": ("115_02_30fps.bvh", "bent_back"),
    "115_06": ("115_06_30fps.bvh", "bent_knees"),
    "115_09": ("115_09_30fps.bvh", "bent_knees"),
    "115_10": ("115_10_30fps.bvh", "bent_back"),
    "02_06": ("02_06.bvh", "mixed"),
}
WALKING_FPS = 60.0
LIFTING_FPS = 30.0
RAW_BVH = ("07_01.bvh", "07_12.bvh", "115_06_30fps.bvh")

#: (source path under shared/opensim, destination under sample_data/opensim, description)
OPENSIM_COPIES = (
    ("Gait2354_Simbody/subject01_walk1_grf.mot", "Gait2354/subject01_walk1_grf.mot",
     "ground reaction forces, 2 plates, 600 Hz (unprefixed = right, 1_ = left)"),
    ("Gait2354_Simbody/subject01_walk1_grf.xml", "Gait2354/subject01_walk1_grf.xml",
     "ExternalLoads: which foot each force column group acts on"),
    ("Gait2354_Simbody/subject01_walk1.trc", "Gait2354/subject01_walk1.trc",
     "41 skin markers, mm, 60 Hz, Y up"),
    ("Gait2354_Simbody/subject01_static.trc", "Gait2354/subject01_static.trc",
     "static standing trial, 49 markers (the walking set + knee/ankle epicondyle and malleolus "
     "markers), mm, 60 Hz, Y up: the joint centres the walking markers cannot locate"),
    ("Gait2354_Simbody/subject01_walk1_ik.mot", "Gait2354/subject01_walk1_ik.mot",
     "inverse-kinematics joint angles (deg), 23-DOF model, 0.4-1.6 s"),
    ("Gait2354_Simbody/OutputReference/ResultsInverseDynamics/inverse_dynamics.sto",
     "Gait2354/inverse_dynamics.sto", "reference joint moments (N m), 0.4-1.6 s, 60 Hz"),
    ("Gait10dof18musc/OutputReference/ID/Results/subject01_walk_ID.sto",
     "Gait10dof18musc/subject01_walk_ID.sto", "planar 10-DOF joint moments (N m), 0-2.5 s"),
    ("Gait10dof18musc/OutputReference/IK/subject01_walk_IK.mot",
     "Gait10dof18musc/subject01_walk_IK.mot", "planar 10-DOF joint angles (deg), 0-2.5 s"),
)
RAJAGOPAL_GRF = ("Rajagopal/ExpData/grf_walk.mot", "Rajagopal/grf_walk_200Hz.mot", 10)

CMU_CREDIT = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
              "The database was created with funding from NSF EIA-0196217.")
BEGIN = "<!-- build_sample_data.py: begin (generated; edit the script, not this block) -->"
END = "<!-- build_sample_data.py: end -->"
SOURCES_HEADER = """# Sources of sample_data

Every file in `sample_data/` is public data or derived from it.  Each section names the files,
where they came from, their licence and the credit the source asks for.  Sections are written
by the scripts in `tools/` (or by hand); keep every section when editing.
"""


def normalise_zip(path: Path) -> None:
    """Rewrite an ``.npz`` with fixed member timestamps so that rebuilds are byte-identical."""
    with zipfile.ZipFile(path) as z:
        members = [(info.filename, z.read(info.filename)) for info in z.infolist()]
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in members:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, data)
    tmp.replace(path)


def cmu_descriptions(csv_path: Path) -> Dict[str, str]:
    out: Dict[str, str] = {}
    with open(csv_path, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            try:
                out[f"{int(row['Subject']):02d}_{int(row['Trial #']):02d}"] = \
                    row["Motion Description"].strip()
            except (KeyError, ValueError):
                continue
    return out


def build_clip(bvh_path: Path, clip: str, fps: float, out: Path):
    motion = read_bvh(bvh_path)
    step = int(round(motion.fps / fps))
    if step < 1 or abs(motion.fps / step - fps) > 1e-6:
        raise SystemExit(f"{bvh_path}: {motion.fps} fps cannot be decimated to {fps}")
    motion = replace(motion, positions=motion.positions[::step], fps=motion.fps / step,
                     source=f"mocap.cs.cmu.edu {clip} ({bvh_path.name})")
    out.parent.mkdir(parents=True, exist_ok=True)
    motion.save_npz(out)
    normalise_zip(out)
    return motion, step


def build_mocap(shared: Path, out: Path, log) -> List[dict]:
    cmu = shared / "cmu"
    desc = cmu_descriptions(cmu / "cmu_index.csv")
    index: List[dict] = []
    jobs = [(c, f"{c}.bvh", "walking", None, WALKING_FPS) for c in WALKING]
    jobs += [(c, f, "lifting", tech, LIFTING_FPS) for c, (f, tech) in LIFTING.items()]
    for clip, fname, category, technique, fps in jobs:
        src = cmu / fname
        dest = out / "mocap" / category / f"{clip}.npz"
        motion, step = build_clip(src, clip, fps, dest)
        bvh = load_bvh(src)
        index.append(dict(clip=clip, category=category, technique=technique, fps=motion.fps,
                          frames=motion.n_frames, description=desc.get(clip, ""),
                          file=f"{category}/{clip}.npz", source_file=fname,
                          source_fps=round(bvh.fps, 6), source_frames=bvh.n_frames,
                          dropped_tpose_frames=detect_tpose_frames(bvh), decimation=step))
        log(f"mocap/{category}/{clip}.npz: {motion.n_frames} frames at {motion.fps:g} Hz")
    (out / "mocap" / "index.json").write_text(json.dumps(index, indent=1) + "\n",
                                              encoding="utf-8")
    raw = out / "mocap" / "bvh"
    raw.mkdir(parents=True, exist_ok=True)
    for fname in RAW_BVH:
        shutil.copyfile(cmu / fname, raw / fname)
    return index


def decimate_mot_rows(src: Path, dest: Path, step: int) -> int:
    """Copy an OpenSim table keeping every ``step``-th data row verbatim; fix ``nRows``."""
    lines = src.read_text(encoding="utf-8").splitlines()
    end = next(i for i, l in enumerate(lines) if l.strip().lower() == "endheader")
    rows = [l for l in lines[end + 2:] if l.strip()][::step]
    head = [(f"nRows={len(rows)}" if l.strip().startswith("nRows=") else l)
            for l in lines[:end + 2]]
    dest.write_text("\n".join(head + rows) + "\n", encoding="utf-8")
    return len(rows)


def build_opensim(shared: Path, out: Path, log) -> Optional[str]:
    src_root = shared / "opensim"
    dst_root = out / "opensim"
    for src, dst, _ in OPENSIM_COPIES:
        d = dst_root / dst
        d.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src_root / src, d)
    src, dst, step = RAJAGOPAL_GRF
    (dst_root / dst).parent.mkdir(parents=True, exist_ok=True)
    n = decimate_mot_rows(src_root / src, dst_root / dst, step)
    log(f"opensim/{dst}: {n} rows")
    # subject01_walk.npz: TRC -> canonical joints (another module) + the force plates
    if not (ROOT / "core" / "io" / "trc.py").is_file():
        return "core/io/trc.py does not exist: opensim/subject01_walk.npz not built"
    from core.io.trc import read_trc

    motion = read_trc(dst_root / "Gait2354/subject01_walk1.trc",
                      static=dst_root / "Gait2354/subject01_static.trc")
    plates = read_grf_mot(dst_root / "Gait2354/subject01_walk1_grf.mot")
    motion = replace(motion, force_plates=plates,
                     source="OpenSim Gait2354 subject01_walk1.trc + subject01_walk1_grf.mot")
    dest = dst_root / "subject01_walk.npz"
    motion.save_npz(dest)
    normalise_zip(dest)
    log(f"opensim/subject01_walk.npz: {motion.n_frames} frames, {len(motion.joints)} joints, "
        f"missing {list(motion.missing)}, {len(plates)} plates")
    return None


def _nth(n: int) -> str:
    return f"{n}{'nd' if n == 2 else 'rd' if n == 3 else 'th'}"


def sources_block(index: List[dict], npz_built: bool) -> str:
    walk = [e for e in index if e["category"] == "walking"]
    lift = [e for e in index if e["category"] == "lifting"]
    lines = [BEGIN, "", "## mocap/ and opensim/ (tools/build_sample_data.py)", "",
             "### CMU Graphics Lab Motion Capture Database: `mocap/`",
             f"Credit (as the source requests): \"{CMU_CREDIT}\"",
             "Terms (mocap.cs.cmu.edu): free for all uses, including inside commercially sold "
             "products; the data itself may not be resold.",
             "Source copies: github chrystianosaraujo/motion-viewer @6d7ca60 "
             "`data/<SS>/<SS_TT>.bvh` (BVH, MotionBuilder-friendly conversion); 115_xx from "
             "una-dinosauria/cmu-mocap @f50fdd3, downsampled to 30 fps (T-pose row, then every "
             "4th 120 fps row).",
             "Derived files: canonical joints by `core.io.bvh.read_bvh` (metres, Z up, T-pose "
             "frames dropped, heels derived), saved with `Motion3D.save_npz`.", "",
             "| file | source | description | derivation |", "|---|---|---|---|"]
    for e in walk + lift:
        how = (f"{e['source_fps']:g} Hz -> {e['fps']:g} Hz (every {_nth(e['decimation'])} frame)"
               if e["decimation"] > 1 else f"{e['fps']:g} Hz as stored")
        tech = f", technique {e['technique']}" if e["technique"] else ""
        lines.append(f"| `mocap/{e['file']}` | CMU {e['source_file']} | {e['description']}"
                     f"{tech} | {e['frames']} frames, {how} |")
    lines.append("| `mocap/index.json` | CMU cmu_index.csv | clip list, labels, descriptions "
                 "| generated |")
    for f in RAW_BVH:
        lines.append(f"| `mocap/bvh/{f}` | CMU {f} | reader test file | unmodified copy |")
    lines += ["", "### OpenSim example gait data: `opensim/`",
              "Source: github opensim-org/opensim-models @20a888b, `Pipelines/`.  Credit: Delp SL, "
              "Anderson FC, Arnold AS, Loan P, Habib A, John CT, Guendelman E, Thelen DG. OpenSim: "
              "open-source software to create and analyze dynamic simulations of movement. IEEE "
              "Trans Biomed Eng 54(11), 2007; Seth A et al., OpenSim: simulating musculoskeletal "
              "dynamics and neuromuscular control to study human and animal movement, PLoS Comput "
              "Biol 14(7), 2018.  Licence: the models and example data are CC BY 3.0 (as the "
              "model files state); OpenSim code is Apache-2.0.  Rajagopal model data: Rajagopal A, "
              "Dembia CL, DeMers MS, Delp DD, Hicks JL, Delp SL, IEEE Trans Biomed Eng 63(10), "
              "2016.", "",
              "| file | source (Pipelines/...) | description | derivation |", "|---|---|---|---|"]
    for src, dst, what in OPENSIM_COPIES:
        lines.append(f"| `opensim/{dst}` | `{src}` | {what} | unmodified copy |")
    src, dst, step = RAJAGOPAL_GRF
    lines.append(f"| `opensim/{dst}` | `{src}` | Rajagopal overground walk GRF "
                 f"(`ground_force_r_*` / `_l_*`) | every {step}th row (2000 -> 200 Hz), rows "
                 "verbatim, nRows updated |")
    if npz_built:
        lines.append("| `opensim/subject01_walk.npz` | `Gait2354_Simbody/subject01_walk1.trc` + "
                     "`subject01_walk1_grf.mot` | Motion3D: markers mapped to canonical joints "
                     "(`core.io.trc.read_trc` with the static trial) with the 2 force plates "
                     "| generated |")
    lines += ["", END]
    return "\n".join(lines) + "\n"


def write_sources(path: Path, block: str) -> None:
    text = path.read_text(encoding="utf-8") if path.is_file() else SOURCES_HEADER
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        text = head + block.rstrip("\n") + tail
    else:
        text = text.rstrip("\n") + "\n\n" + block
    path.write_text(text, encoding="utf-8")


def run_build_sample_tracks(shared: Path, out: Path, log) -> Optional[str]:
    script = ROOT / "tools" / "build_sample_tracks.py"
    if not script.is_file():
        return "tools/build_sample_tracks.py does not exist: 2D track samples not rebuilt"
    spec = importlib.util.spec_from_file_location("build_sample_tracks", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    # hand on our folders where that script has the options (it owns its own CLI)
    text = script.read_text(encoding="utf-8")
    argv_tracks: List[str] = []
    if '"--pose2sim"' in text:
        argv_tracks += ["--pose2sim", str(shared / "pose2sim")]
    if '"--out"' in text:
        argv_tracks += ["--out", str(out / "tracks")]
    argv = sys.argv
    sys.argv = [str(script)] + argv_tracks
    try:
        rc = module.main(argv_tracks) if argv_tracks else module.main()
    finally:
        sys.argv = argv
    log(f"tools/build_sample_tracks.py main() -> {rc}")
    return None


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", default="/work/shared/data", type=Path,
                    help="folder of the public source data (default /work/shared/data)")
    ap.add_argument("--out", default=ROOT / "sample_data", type=Path,
                    help="sample_data folder to write (default: the repository's)")
    ap.add_argument("--no-tracks", action="store_true",
                    help="do not run tools/build_sample_tracks.py")
    args = ap.parse_args(argv)
    log = print
    if not (args.shared / "cmu" / "cmu_index.csv").is_file():
        raise SystemExit(f"build_sample_data: {args.shared} does not hold cmu/cmu_index.csv")
    args.out.mkdir(parents=True, exist_ok=True)
    index = build_mocap(args.shared, args.out, log)
    gaps = [g for g in [build_opensim(args.shared, args.out, log)] if g]
    write_sources(args.out / "SOURCES.md",
                  sources_block(index, (args.out / "opensim" / "subject01_walk.npz").is_file()))
    if not args.no_tracks:
        gaps += [g for g in [run_build_sample_tracks(args.shared, args.out, log)] if g]
    for g in gaps:
        log(f"GAP: {g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
