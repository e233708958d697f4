"""Cost of fitting Theta to one gait cycle (prints figures; not a test).

    .venv/bin/python benchmarks/bench_fit.py [--quick] [--tracemalloc] [--clip 07_01]

Fits the first left gait cycle of a CMU walk (floor levelled, 75 kg) with
:func:`core.physics.fit.fit_motion` and prints the wall time, the number of simulated
trajectories (members of all batches) and batched integrator runs, the time per simulated
trajectory, the objective before and after, and the peak memory: the process's peak resident
set size (``resource.getrusage``) and, with ``--tracemalloc``, the peak of traced Python/numpy
allocations during the fit (tracing slows the fit down a little).  The machine and its load
average are printed too (the machine is shared).
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.physics import BodyModel  # noqa: E402
from core.physics.fit import PAPER_WEIGHTS, fit_motion  # noqa: E402
from core.physics.fit_data import level_floor  # noqa: E402
from core.segmentation import gait_cycles  # noqa: E402
from core.types import Motion3D  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 iterations per phase, no polish")
    ap.add_argument("--tracemalloc", action="store_true")
    ap.add_argument("--clip", default="07_01")
    ap.add_argument("--weights", choices=("paper", "per-kg"), default="per-kg")
    ap.add_argument("--tracking", choices=("joints", "state"), default="joints")
    args = ap.parse_args(argv)
    m, _ = level_floor(Motion3D.load_npz(ROOT / "sample_data" / "mocap" / "walking"
                                         / f"{args.clip}.npz"))
    a, b = gait_cycles(m, "l")[0]
    clip = m.frames(a, b)
    model = BodyModel.from_motion(m, body_mass=75.0)
    w = PAPER_WEIGHTS["walking"]
    if args.weights == "per-kg":
        w = (w[0], w[1] / 75.0 ** 2, w[2])
    kw = (dict(phase_iterations=3, grow_iterations=1, polish_iterations=0) if args.quick
          else dict(phase_iterations=10, grow_iterations=3, polish_iterations=3))
    kw["tracking"] = args.tracking
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f}, numpy {np.__version__}")
    print(f"clip {args.clip} frames {a}-{b} ({b - a} frames, {(b - a) / clip.fps:.2f} s), "
          f"weights {w}, {kw}")
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if args.tracemalloc:
        tracemalloc.start()
    t0 = time.perf_counter()
    fit = fit_motion(model, clip, category="walking", weights=w, **kw)
    wall = time.perf_counter() - t0
    peak_traced = tracemalloc.get_traced_memory()[1] / 2 ** 20 if args.tracemalloc else None
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"phases: {fit.phases.n_phases} ({fit.phases.method}), Theta size "
          f"{fit.theta.size}")
    print(f"wall time: {wall:.1f} s")
    print(f"simulations: {fit.n_simulations} trajectories in {fit.n_batches} batched runs "
          f"({1e3 * wall / max(fit.n_simulations, 1):.1f} ms per trajectory)")
    print(f"objective: {fit.initial_objective:.4g} (ID initialisation) -> {fit.objective:.4g}; "
          f"mean joint error {100 * fit.mean_joint_error:.1f} cm")
    print(f"peak RSS: {rss1:.0f} MiB (before the fit {rss0:.0f} MiB)")
    if peak_traced is not None:
        print(f"peak traced allocations during the fit: {peak_traced:.1f} MiB")
    for h in fit.history:
        print(f"  {h['stage']:>18}: {h['simulations']:5d} simulations, objective "
              f"{h.get('objective_after', float('nan')):.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
