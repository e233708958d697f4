"""Real-data validation of the physical model's fitting (issue 4): writes
``eval/physics_validation.json`` and, with matplotlib, PNG figures next to it.

    .venv/bin/python tools/validate_physics.py [--quick] [--walks N] [--weights paper|per-kg]
                                               [--skip-opensim] [--skip-cmu] [--skip-lifting]

1. **OpenSim subject01 walk** (``sample_data/opensim/subject01_walk.npz``: markers -> canonical
   joints, 60 Hz, two force plates, 72.6 kg).  The trial is a treadmill walk; it is moved to the
   belt's frame first (:func:`core.physics.fit_data.treadmill_to_overground`; a constant-speed
   belt is an inertial frame, forces are unchanged).  One right gait cycle
   (:func:`core.segmentation.gait_cycles`) -> IK -> :func:`core.physics.fit.fit_motion`
   (kinematics only; the plates are used for comparison, never for fitting).  Compared over the
   stance and the whole cycle:

   * hip / knee / ankle flexion-extension torques against the reference inverse dynamics
     ``Gait10dof18musc/subject01_walk_ID.sto`` (N m -> N m/kg).  Signs: OpenSim's hip_flexion
     and ankle_angle (dorsiflexion) are positive in the same sense as the model's
     ``*_thigh.flexion`` and ``*_foot.flexion``; OpenSim's knee_angle is positive in extension
     while the model's ``*_shank.flexion`` is positive in flexion, so the knee moment changes
     sign.  Checked, not assumed: our own RNEA with the measured plate forces reproduces the
     reference with r = 0.90-1.00 on all six curves under these signs ("reference_check").
   * vertical GRF per foot against the plates, % body weight: correlation, RMSE, and the two
     peaks of every stance.

2. **CMU walks**: the first ``--walks`` clips of ``sample_data/mocap/walking`` with a left gait
   cycle, floor levelled (:func:`core.physics.fit_data.level_floor`), 75 kg assumed (CMU does not
   give masses): tracking error per joint.
3. **Lifting** (``sample_data/mocap/lifting/115_02.npz``, 30 fps): the same.

``--weights paper`` uses Eq. 10 with the paper's weights on torques in N m (the default of
``fit_motion``); ``per-kg`` divides w1 by the squared body mass (Eq. 10 on torques in N m/kg).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.io.opensim import read_opensim_table  # noqa: E402
from core.physics import BodyModel  # noqa: E402
from core.physics.dynamics import inverse_dynamics, point_wrenches  # noqa: E402
from core.physics.fit import (PAPER_WEIGHTS, fit_motion, inverse_dynamics_torques,  # noqa: E402
                              prepare_target)
from core.physics.fit_data import (curve_agreement, grf_peaks, level_floor,  # noqa: E402
                                   plate_forces_at_frames, stance_windows,
                                   treadmill_to_overground)
from core.segmentation import gait_cycles  # noqa: E402
from core.types import Motion3D  # noqa: E402

G = 9.81
OPENSIM = ROOT / "sample_data" / "opensim"
MASS_OPENSIM = 72.6
MASS_CMU = 75.0
#: model DOF, OpenSim ID column, sign that maps OpenSim's convention onto the model's
TORQUES = {
    "hip": ("thigh.flexion", "hip_flexion_{s}_moment", +1.0),
    "knee": ("shank.flexion", "knee_angle_{s}_moment", -1.0),
    "ankle": ("foot.flexion", "ankle_angle_{s}_moment", +1.0),
}
SIDES = {"r": "right", "l": "left"}


def weights_for(kind: str, category: str, mass: float):
    w = PAPER_WEIGHTS[category]
    if kind == "paper":
        return w
    return (w[0], w[1] / mass ** 2, w[2])


def fit_kwargs(quick) -> dict:
    if quick == "smoke":
        return dict(phase_iterations=1, grow_iterations=0, polish_iterations=0)
    if quick:
        return dict(phase_iterations=3, grow_iterations=1, polish_iterations=1)
    return dict(phase_iterations=10, grow_iterations=3, polish_iterations=3)


def _r(x, nd=4):
    if isinstance(x, dict):
        return {k: _r(v, nd) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_r(v, nd) for v in x]
    if isinstance(x, (float, np.floating)):
        return None if not np.isfinite(x) else round(float(x), nd)
    return x


def plate_wrenches(model: BodyModel, motion: Motion3D) -> np.ndarray:
    """Measured plate forces as segment wrenches (F, 13, 6) on the feet (for the ID check)."""
    F = motion.n_frames
    t = np.arange(F) / motion.fps
    W = np.zeros((F, 13, 6))
    for fp in motion.force_plates:
        side = "r" if fp.name.lower().startswith("r") else "l"
        seg = model.segment_names.index(f"{side}_foot")
        interp = lambda a: np.stack([np.interp(t, fp.time, np.nan_to_num(a[:, i]))  # noqa
                                     for i in range(3)], axis=1)
        f, c, mo = interp(fp.force), interp(fp.cop), interp(fp.moment)
        w = point_wrenches(c[:, None], f[:, None], np.array([seg]))
        w[:, seg, :3] += mo
        W += w
    return W


def torque_comparison(tau_model: np.ndarray, model: BodyModel, ref, a: int, b: int,
                      stance: dict, mass: float) -> dict:
    """Agreement of model torques (F, 23) with the reference ID table over frames a..b."""
    out = {}
    for joint, (dof, col, sign) in TORQUES.items():
        for s in ("r", "l"):
            k = model.dof_index(f"{s}_{dof}") - 6
            mod = tau_model[:, k] / mass
            rf = sign * ref.column(col.format(s=s))[a:b] / mass
            out[f"{joint}_{s}"] = {
                "cycle": curve_agreement(mod, rf),
                "stance": curve_agreement(mod, rf, stance[s]),
            }
    return out


def validate_opensim(args, report: dict, figs: dict) -> None:
    t0 = time.perf_counter()
    raw = Motion3D.load_npz(OPENSIM / "subject01_walk.npz")
    motion, belt = treadmill_to_overground(raw)
    cycles = gait_cycles(motion, "r")
    if not cycles:
        raise SystemExit("no right gait cycle found in the OpenSim walk")
    a, b = cycles[0]
    clip = motion.frames(a, b)
    model = BodyModel.from_motion(motion, body_mass=MASS_OPENSIM)
    w = weights_for(args.weights, "walking", MASS_OPENSIM)
    fit = fit_motion(model, clip, category="walking", weights=w, seed=0,
                     n_starts=args.starts, polish=args.polish, **fit_kwargs(args.quick),
                     progress=_progress("opensim"))
    ref = read_opensim_table(OPENSIM / "Gait10dof18musc" / "subject01_walk_ID.sto")
    if ref.n_rows != raw.n_frames:
        raise SystemExit(f"ID table has {ref.n_rows} rows, the motion {raw.n_frames} frames")
    bw = MASS_OPENSIM * G
    plates = plate_forces_at_frames(motion)
    fz_ref = {s: plates[SIDES[s]][a:b, 2] / bw * 100 for s in SIDES}
    stance = {s: fz_ref[s] > 20.0 / bw * 100 for s in SIDES}          # > 20 N
    sim = fit.simulation
    tau_fit = sim.joint_torques()
    # the same torques from the kinematics alone: ID + estimated contact (the initialisation)
    q, qd, qdd, fps, _ = prepare_target(model, clip)
    tau_init, forces_init, _ = inverse_dynamics_torques(model, q, qd, qdd, fit.floor_height)
    # reference check: our RNEA with the measured plates, same kinematics
    W = plate_wrenches(model, clip)
    tau_plates = inverse_dynamics(model, q, qd, qdd, f_ext=W)[:, 6:]
    res = {"clip": [a, b], "frames": b - a, "belt_velocity_m_s": belt.tolist(),
           "body_mass_kg": MASS_OPENSIM, "weights": list(w), "fit": fit.summary()}
    res["torques_fit"] = torque_comparison(tau_fit, model, ref, a, b, stance, MASS_OPENSIM)
    res["torques_id_estimated_contact"] = torque_comparison(tau_init, model, ref, a, b, stance,
                                                            MASS_OPENSIM)
    res["reference_check_id_with_plates"] = torque_comparison(tau_plates, model, ref, a, b,
                                                              stance, MASS_OPENSIM)
    grf = {}
    for s in SIDES:
        fz = sim.grf(s)[:, 2] / bw * 100
        fz_init = forces_init[:, model.foot_contacts(s), 2].sum(axis=1) / bw * 100
        g = {"cycle": curve_agreement(fz, fz_ref[s]),
             "stance": curve_agreement(fz, fz_ref[s], stance[s]),
             "id_estimated_contact_cycle": curve_agreement(fz_init, fz_ref[s]),
             "peaks": [grf_peaks(fz, fz_ref[s], win)
                       for win in stance_windows(fz_ref[s], 20.0 / bw * 100)
                       if win[1] - win[0] >= 10 and win[0] > 0 and win[1] < b - a]}
        grf[s] = g
    res["vertical_grf_percent_bw"] = grf
    knee_r = [res["torques_fit"][f"knee_{s}"]["cycle"]["r"] for s in SIDES]
    rmse = [grf[s]["cycle"]["rmse"] for s in SIDES]
    peaks = [abs(p[k]) for s in SIDES for p in grf[s]["peaks"]
             for k in ("first_rel_error", "second_rel_error")]
    res["targets"] = {
        "knee_moment_r_ge_0.7": {"values": knee_r, "met": bool(min(knee_r) >= 0.7)},
        "vgrf_rmse_le_15_percent_bw": {"values": rmse, "met": bool(max(rmse) <= 15.0)},
        "vgrf_peaks_within_20_percent": {"values": peaks,
                                         "met": bool(peaks) and bool(max(peaks) <= 0.2)},
    }
    res["wall_time_s"] = time.perf_counter() - t0
    report["opensim_subject01"] = res
    figs["opensim"] = dict(t=np.arange(b - a) / fps, tau_fit=tau_fit, tau_init=tau_init,
                           tau_plates=tau_plates, ref=ref, a=a, b=b, model=model,
                           fz_fit={s: sim.grf(s)[:, 2] / bw * 100 for s in SIDES},
                           fz_ref=fz_ref, stance=stance)


def _progress(tag):
    state = {"last": -1.0}

    def cb(frac, msg):
        if frac - state["last"] >= 0.1 or frac >= 1.0:
            state["last"] = frac
            print(f"  [{tag}] {100 * frac:5.1f} % {msg}", flush=True)
    return cb


def validate_cmu(args, report: dict, figs: dict) -> None:
    out = []
    for path in sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz")):
        if len(out) >= args.walks:
            break
        m, info = level_floor(Motion3D.load_npz(path))
        cyc = gait_cycles(m, "l")
        if not cyc:
            continue
        a, b = cyc[0]
        clip = m.frames(a, b)
        model = BodyModel.from_motion(m, body_mass=MASS_CMU)
        t0 = time.perf_counter()
        fit = fit_motion(model, clip, category="walking",
                         weights=weights_for(args.weights, "walking", MASS_CMU),
                         n_starts=args.starts, polish=args.polish, **fit_kwargs(args.quick),
                         progress=_progress(path.stem))
        e = {"fit": fit.summary()}
        e.update({"clip": path.stem, "cycle": [a, b], "floor": info,
                  "wall_time_s": time.perf_counter() - t0})
        out.append(e)
        figs.setdefault("cmu", []).append((path.stem, fit))
    report["cmu_walking"] = out


def validate_lifting(args, report: dict, figs: dict) -> None:
    out = []
    for name in args.lifts:
        path = ROOT / "sample_data" / "mocap" / "lifting" / f"{name}.npz"
        m, info = level_floor(Motion3D.load_npz(path))
        model = BodyModel.from_motion(m, body_mass=MASS_CMU)
        t0 = time.perf_counter()
        fit = fit_motion(model, m, category="lifting",
                         weights=weights_for(args.weights, "lifting", MASS_CMU),
                         n_starts=args.starts, polish=args.polish, **fit_kwargs(args.quick),
                         progress=_progress(name))
        e = {"fit": fit.summary()}
        e.update({"clip": name, "frames": m.n_frames, "fps": m.fps, "floor": info,
                  "wall_time_s": time.perf_counter() - t0})
        out.append(e)
        figs.setdefault("lifting", []).append((name, fit))
    report["lifting"] = out


def plots(figs: dict, outdir: Path) -> list:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []
    if "opensim" in figs:
        d = figs["opensim"]
        fig, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True)
        for col, (joint, (dof, refcol, sign)) in enumerate(TORQUES.items()):
            for row, s in enumerate(("r", "l")):
                ax = axes[row, col]
                k = d["model"].dof_index(f"{s}_{dof}") - 6
                ax.plot(d["t"], sign * d["ref"].column(refcol.format(s=s))[d["a"]:d["b"]]
                        / MASS_OPENSIM, "k", lw=2, label="OpenSim ID (plates)")
                ax.plot(d["t"], d["tau_plates"][:, k] / MASS_OPENSIM, "g--",
                        label="our RNEA + plates")
                ax.plot(d["t"], d["tau_init"][:, k] / MASS_OPENSIM, "c:",
                        label="our ID, estimated contact")
                ax.plot(d["t"], d["tau_fit"][:, k] / MASS_OPENSIM, "r", label="fitted springs")
                st = d["stance"][s]
                ax.fill_between(d["t"], 0, 1, where=st, transform=ax.get_xaxis_transform(),
                                color="0.9")
                ax.set_title(f"{SIDES[s]} {joint} ({'+' if sign > 0 else '-'}OpenSim)")
                ax.set_ylabel("N m/kg")
        for row, s in enumerate(("r", "l")):
            ax = axes[row, 3]
            ax.plot(d["t"], d["fz_ref"][s], "k", lw=2, label="force plate")
            ax.plot(d["t"], d["fz_fit"][s], "r", label="simulated")
            ax.set_title(f"{SIDES[s]} vertical GRF")
            ax.set_ylabel("% body weight")
        axes[0, 0].legend(fontsize=7)
        axes[0, 3].legend(fontsize=7)
        for ax in axes[1]:
            ax.set_xlabel("time in the gait cycle, s")
        fig.suptitle("OpenSim subject01: fitted model vs reference inverse dynamics and plates")
        fig.tight_layout()
        p = outdir / "physics_validation_opensim.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p.name)
    rows = [(f"walk {n}", f) for n, f in figs.get("cmu", [])] + \
           [(f"lift {n}", f) for n, f in figs.get("lifting", [])]
    if rows:
        from core import skeleton as sk
        fig, ax = plt.subplots(figsize=(14, 5))
        width = 0.8 / len(rows)
        x = np.arange(len(sk.JOINTS))
        for i, (name, f) in enumerate(rows):
            ax.bar(x + i * width, [100 * f.joint_error[j] for j in sk.JOINTS], width,
                   label=f"{name} (mean {100 * f.mean_joint_error:.1f} cm)")
        ax.set_xticks(x + 0.4)
        ax.set_xticklabels(sk.JOINTS, rotation=60, fontsize=8)
        ax.set_ylabel("mean joint position error, cm")
        ax.set_title("Fitted simulation vs target motion, per canonical joint")
        ax.legend(fontsize=7)
        fig.tight_layout()
        p = outdir / "physics_validation_tracking.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p.name)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few iterations")
    ap.add_argument("--smoke", action="store_true", help="one iteration per phase (plumbing)")
    ap.add_argument("--walks", type=int, default=5, help="number of CMU walks")
    ap.add_argument("--lifts", nargs="*", default=["115_02"], help="lifting clips")
    ap.add_argument("--weights", choices=("paper", "per-kg"), default="per-kg")
    ap.add_argument("--polish", choices=("contact", "all"), default="contact")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--skip-opensim", action="store_true")
    ap.add_argument("--skip-cmu", action="store_true")
    ap.add_argument("--skip-lifting", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "eval")
    args = ap.parse_args(argv)
    if args.smoke:
        args.quick = "smoke"
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                          "numpy": np.__version__},
              "settings": {"quick": args.quick, "weights": args.weights, "polish": args.polish,
                           "starts": args.starts, **fit_kwargs(args.quick)}}
    figs: dict = {}
    t0 = time.perf_counter()
    if not args.skip_opensim:
        validate_opensim(args, report, figs)
    if not args.skip_cmu:
        validate_cmu(args, report, figs)
    if not args.skip_lifting:
        validate_lifting(args, report, figs)
    report["total_wall_time_s"] = time.perf_counter() - t0
    report["figures"] = plots(figs, args.out)
    path = args.out / "physics_validation.json"
    path.write_text(json.dumps(_r(report), indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
