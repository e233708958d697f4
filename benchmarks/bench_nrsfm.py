"""Speed of the NRSfM solver against the cvxpy formulation (prints figures; not a test).

    .venv/bin/python benchmarks/bench_nrsfm.py [--model sample_data/models/nrsfm_walking.npz]
                                               [--frames 100] [--quick]

A 100-frame clip of a held-out CMU walk (17 tracked joints: the model's minus lumbar, thorax and
the heels), a random static weak-perspective camera, 1 px noise and 10 % occluded points.

1. The weight step (D for fixed cameras): numpy Kronecker normal equations vs the cvxpy matrix
   program (same optimum, relative difference printed).
2. The camera step (cameras for fixed D): numpy warm start (what the alternation does), numpy cold
   start (rotation-grid global search), and the cvxpy SDP relaxation (its lower bound printed).
3. The whole reconstruction: :func:`core.nrsfm.reconstruct` (defaults, and on the paper's
   objective, ``final_camera_prior=0``) vs the paper's scheme with exact cvxpy sub-problems
   (alternation from the same initial cameras), run until it reaches the numpy objective to 1e-6
   relative (or its iteration cap): times and their ratio.

Runs on one core (BLAS threads pinned to 1 before numpy loads).  Timings are minima over repeats
(the machine is shared); the load average is printed.
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import timeit  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.nrsfm.model import MotionModel, fit_motion_model  # noqa: E402
from core.nrsfm.solver import (_camera_cost, _shapes, build_problem, camera_step,  # noqa: E402
                               objective, reconstruct, smooth_initial_cameras, solve_from,
                               weights_step)
from core.nrsfm.synthetic import project, random_camera_path  # noqa: E402
from core.types import Motion3D  # noqa: E402


def best_of(fn, repeat: int, number: int = 1) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=ROOT / "sample_data/models/nrsfm_walking.npz")
    ap.add_argument("--k", type=int, help="fit a model with k base poses here instead")
    ap.add_argument("--b", type=int, default=16, help="DCT bases of the model fitted here")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="fewer repeats, cvxpy capped at 15 it")
    args = ap.parse_args()
    repeat = 3 if args.quick else 7

    walks = sorted((ROOT / "sample_data/mocap/walking").glob("*.npz"))
    test = Motion3D.load_npz(walks[0])
    if args.model.exists() and not args.k:
        model = MotionModel.load(args.model, category="walking")
        note = f"{args.model.relative_to(ROOT)} (trained on all clips; the test clip included)"
    else:
        k = args.k or 12
        model = fit_motion_model([Motion3D.load_npz(p) for p in walks[1:]], "walking",
                                 n_components=k, n_bases=args.b, ridge=1e-3, ridge_noise=0.2)
        note = f"fitted here on the other clips (k={k}, b={args.b})"
    tracked = [j for j in model.joints if j not in ("lumbar", "thorax", "l_heel", "r_heel")]
    idx = [test.joints.index(j) for j in tracked]
    pos = test.positions[: args.frames, idx]
    rng = np.random.default_rng(0)
    tracks, _ = project(pos, tracked, random_camera_path(pos.mean(axis=1), rng), noise_px=1.0,
                        occlusion=0.1, rng=rng, fps=test.fps)

    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"python {platform.python_version()} numpy {np.__version__}, "
          f"load average {os.getloadavg()[0]:.2f}, BLAS threads "
          f"{os.environ['OPENBLAS_NUM_THREADS']}")
    print(f"model: {note}: k={model.n_components}, b={model.n_bases}, J={model.n_joints}, "
          f"ridge={model.ridge:g}")
    print(f"clip: {test.source}, {tracks.n_frames} frames, {len(tracked)} tracked joints, "
          f"{100 * tracks.occlusion_fraction:.0f} % occluded")

    # -- 3 first, so that the sub-problems are timed at the solution's cameras -----------------
    def clip_times(**kw) -> tuple:
        """(process time, wall) per clip, each the minimum over ``repeat`` runs."""
        cpu, wall = [], []
        for _ in range(repeat):
            c0, w0 = time.process_time(), time.perf_counter()
            reconstruct(tracks, model, **kw)
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
        return min(cpu), min(wall)

    rec = reconstruct(tracks, model)
    t_cpu, t_np = clip_times()
    # the paper's objective (Eq. 6 + ridge, no final camera prior) for the cvxpy comparison
    paper = reconstruct(tracks, model, final_camera_prior=0.0)
    t_cpu_paper, t_np_paper = clip_times(final_camera_prior=0.0)
    print(f"\nper clip ({tracks.n_frames} frames, {len(tracked)} joints, min of {repeat}): "
          f"defaults {1e3 * t_cpu:.1f} ms process time / {1e3 * t_np:.1f} ms wall; paper's "
          f"objective {1e3 * t_cpu_paper:.1f} ms process / {1e3 * t_np_paper:.1f} ms wall "
          f"(target <= 50 ms)")
    tight = reconstruct(tracks, model, final_camera_prior=0.0, tol=1e-12, n_iter=500)

    prob, *_ = build_problem(tracks, model)
    rot, s = tight.rotations, tight.scales / prob.scale
    w = tight.weights

    print("\n1. weight step (cameras fixed)")
    t_w = best_of(lambda: weights_step(prob, rot, s), repeat, number=20)
    try:
        from core.nrsfm.reference import (alternate_cvxpy, camera_step_cvxpy,
                                          weights_step_cvxpy)
    except ImportError:  # pragma: no cover
        print("   cvxpy not installed: reference timings skipped")
        print(f"\n3. reconstruct: numpy {1e3 * t_np:.1f} ms")
        return
    t0 = time.perf_counter()
    w_cx, _ = weights_step_cvxpy(prob, model, rot, s)
    t_wc = time.perf_counter() - t0
    o_np = objective(prob, rot, s, weights_step(prob, rot, s))[0]
    o_cx = objective(prob, rot, s, w_cx)[0]
    print(f"   numpy {1e3 * t_w:8.2f} ms   cvxpy {1e3 * t_wc:8.1f} ms   ratio {t_wc / t_w:7.0f}x"
          f"   objective rel. difference {(o_cx - o_np) / o_np:+.1e}")

    print("2. camera step (D fixed)")
    t_cw = best_of(lambda: camera_step(prob, w, rot, s), repeat, number=20)
    t_cc = best_of(lambda: camera_step(prob, w), repeat)
    t0 = time.perf_counter()
    _, _, bound, certified = camera_step_cvxpy(prob, model, w)
    t_cs = time.perf_counter() - t0
    shp = _shapes(prob, w)
    e, c = prob.w @ shp.transpose(0, 2, 1), shp @ shp.transpose(0, 2, 1)
    r_cold, s_cold = camera_step(prob, w)
    cost = _camera_cost(e, c, prob.w2, r_cold, s_cold)
    ok = prob.valid & certified
    gap = np.max(np.abs(cost[ok] - bound[ok]) / bound[ok]) if ok.any() else float("nan")
    print(f"   numpy warm {1e3 * t_cw:6.2f} ms, cold (global search) {1e3 * t_cc:6.1f} ms   "
          f"cvxpy SDP {1e3 * t_cs:8.1f} ms   ratio (cold) {t_cs / t_cc:5.0f}x")
    print(f"   SDP tight in {ok.sum()}/{prob.valid.sum()} frames; there numpy cold start vs "
          f"certified optimum: max rel. difference {gap:.1e}")

    print("3. whole reconstruction")
    print(f"   numpy reconstruct (defaults): {1e3 * t_np:.1f} ms wall, {1e3 * t_cpu:.1f} ms CPU, "
          f"residual {rec.residual_px:.2f} px, {rec.n_iter} iterations")
    print(f"   numpy, paper's objective (final_camera_prior=0): {1e3 * t_np_paper:.1f} ms, "
          f"objective {paper.objective:.8f}; to tol 1e-12: {tight.objective:.8f} "
          f"({(paper.objective - tight.objective) / tight.objective:+.1e} rel.)")
    # the cvxpy alternation starts where numpy's stage 2 starts (stage 1 as reconstruct runs
    # it: coarse basis, camera prior); its stage-1 time is not counted (in cvxpy's favour)
    coarse = prob.truncated(min(8, prob.n_bases))
    zero = np.zeros((coarse.n_bases, model.n_components))
    (ra, sa), (rb, sb) = smooth_initial_cameras(coarse, zero)
    st = min((solve_from(coarse, zero, n_iter=10, tol=1e-5, rot0=r0, s0=s0, smooth=1.0)
              for r0, s0 in ((ra, sa), (rb, sb))), key=lambda x: x.obj)
    w_start = np.zeros_like(w)
    w_start[: coarse.n_bases] = st.weights
    cap = 15 if args.quick else 200
    ref = alternate_cvxpy(prob, model, w_start, rot0=st.rot, s0=st.s, n_iter=cap, tol=1e-6,
                          target=tight.objective)
    hist = np.array(ref["history"])
    reached = np.flatnonzero(hist <= tight.objective * (1 + 1e-6))
    if len(reached):
        t_ref = ref["times"][reached[0]]
        print(f"   cvxpy alternation reached the numpy objective (1e-6 rel.) after "
              f"{reached[0]} iterations, {t_ref:.1f} s -> ratio {t_ref / t_np_paper:.0f}x "
              f"(wall; vs numpy process time {t_ref / t_cpu_paper:.0f}x)")
    else:
        t_ref = ref["seconds"]
        rel = (ref["objective"] - tight.objective) / tight.objective
        print(f"   cvxpy alternation after {ref['n_iter']} iterations ({t_ref:.1f} s): objective "
              f"{ref['objective']:.8f} ({rel:+.1e} rel. to numpy) -> ratio >= "
              f"{t_ref / t_np_paper:.0f}x (wall; vs numpy process time "
              f"{t_ref / t_cpu_paper:.0f}x)")
    per_it = np.diff(ref["times"]).mean() if len(ref["times"]) > 1 else float("nan")
    print(f"   (cvxpy: {per_it:.2f} s per alternation iteration)")


if __name__ == "__main__":
    main()
