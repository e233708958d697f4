"""Real-data validation of the physical model's fitting (issue 4): writes
``eval/physics_validation.json`` and, with matplotlib, PNG figures next to it.

    .venv/bin/python tools/validate_physics.py [--quick | --smoke] [--walks N] [--lifts 115_02 ..]
        [--weights paper|per-kg] [--phase-iterations N] [--grow-iterations N]
        [--polish-iterations N] [--skip-opensim] [--skip-cmu] [--skip-lifting] [--merge]

Parts can run separately: ``--merge`` updates the parts run into an existing JSON and keeps the
others (``settings_by_part`` records the settings of every part).  The published numbers:

    tools/validate_physics.py --skip-cmu --skip-lifting --merge             # subject01, 10/3/3
    tools/validate_physics.py --skip-opensim --quick --merge                # 5 CMU walks + lift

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
   * the plates are paired with frames on the trial's clock (plate sample 0 = trial frame 0,
     :func:`core.physics.fit_data.plate_wrenches` with the cycle's frame range); the root
     generalised forces our RNEA needs on top of the plates are reported as a consistency check
     ("reference_check_root_residual").

2. **CMU walks**: the first ``--walks`` clips of ``sample_data/mocap/walking`` with a left gait
   cycle, floor levelled (:func:`core.physics.fit_data.level_floor`), 75 kg assumed (CMU does not
   give masses): tracking error per joint, effort (RMS joint torque per kg), foot sliding, wall
   time and number of simulations.
3. **Lifting** (``sample_data/mocap/lifting/115_02.npz``, the whole clip, 30 fps): the same.

``--weights paper`` uses Eq. 10 with the paper's weights on torques in N m (the default of
``fit_motion``); ``per-kg`` divides w1 by the squared body mass (Eq. 10 on torques in N m/kg).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.io.opensim import read_opensim_table  # noqa: E402
from core.physics import BodyModel  # noqa: E402
from core.physics.dynamics import inverse_dynamics  # noqa: E402
from core.physics.fit import (PAPER_WEIGHTS, fit_motion, inverse_dynamics_torques,  # noqa: E402
                              prepare_target)
from core.physics.fit_data import (OPENSIM_ID_TORQUES, PLATE_SIDES,  # noqa: E402
                                   curve_agreement, grf_peaks, level_floor,
                                   plate_forces_at_frames, plate_strike_cycles, plate_wrenches,
                                   complete_stances, treadmill_to_overground)
from core.segmentation import gait_cycles  # noqa: E402
from core.types import Motion3D  # noqa: E402

G = 9.81
OPENSIM = ROOT / "sample_data" / "opensim"
MASS_OPENSIM = 72.6
MASS_CMU = 75.0
TORQUES = OPENSIM_ID_TORQUES     # model DOF, OpenSim ID column, sign (core.physics.fit_data)
SIDES = PLATE_SIDES


def weights_for(kind: str, category: str, mass: float):
    w = PAPER_WEIGHTS[category]
    if kind == "paper":
        return w
    return (w[0], w[1] / mass ** 2, w[2])


def fit_kwargs(quick, args=None) -> dict:
    """SQP iterations: full (10/3/3), ``--quick`` (5/1/2), ``--smoke`` (1/0/0); the
    ``--phase-iterations`` / ``--grow-iterations`` / ``--polish-iterations`` flags override."""
    if quick == "smoke":
        kw = dict(phase_iterations=1, grow_iterations=0, polish_iterations=0)
    elif quick:
        kw = dict(phase_iterations=5, grow_iterations=1, polish_iterations=2)
    else:
        kw = dict(phase_iterations=10, grow_iterations=3, polish_iterations=3)
    for k in kw:
        v = getattr(args, k, None) if args is not None else None
        if v is not None:
            kw[k] = int(v)
    kw["tracking"] = getattr(args, "tracking", None) or "joints"
    return kw


def fit_entry(fit, mass: float) -> dict:
    """The fit's summary plus the effort as an RMS joint torque per body mass."""
    e = {"fit": fit.summary(), "body_mass_kg": mass,
         "rms_joint_torque_n_m_per_kg": float(np.sqrt(fit.effort) / mass),
         "rms_joint_torque_rate_n_m_per_kg_s": float(np.sqrt(fit.jerk) / mass)}
    return e


def _r(x, nd=4):
    if isinstance(x, dict):
        return {k: _r(v, nd) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_r(v, nd) for v in x]
    if isinstance(x, (float, np.floating)):
        return None if not np.isfinite(x) else float(f"{float(x):.{nd + 1}g}")
    return x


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
    t0, c0 = time.perf_counter(), time.process_time()
    raw = Motion3D.load_npz(OPENSIM / "subject01_walk.npz")
    motion, belt = treadmill_to_overground(raw)
    side = getattr(args, "cycle_side", "r")
    cycles = gait_cycles(motion, side)
    if not cycles and side == "l":
        # the kinematic detector finds no whole left cycle here: use the left plate's strikes
        fz = plate_forces_at_frames(motion)[SIDES[side]][:, 2]
        cycles = plate_strike_cycles(fz, motion.fps)
    if not cycles:
        raise SystemExit(f"no {SIDES[side]} gait cycle found in the OpenSim walk")
    a, b = cycles[0]
    clip = motion.frames(a, b)
    model = BodyModel.from_motion(motion, body_mass=MASS_OPENSIM)
    w = weights_for(args.weights, "walking", MASS_OPENSIM)
    fit = fit_motion(model, clip, category="walking", weights=w, seed=0,
                     n_starts=args.starts, polish=args.polish, **fit_kwargs(args.quick, args),
                     progress=_progress("opensim"))
    ref = read_opensim_table(OPENSIM / "Gait10dof18musc" / "subject01_walk_ID.sto")
    if ref.n_rows != raw.n_frames:
        raise SystemExit(f"ID table has {ref.n_rows} rows, the motion {raw.n_frames} frames")
    bw = MASS_OPENSIM * G
    plates = plate_forces_at_frames(motion, (a, b))     # the whole trial + the cycle's frames
    fz_ref = {s: plates[SIDES[s]][:, 2] / bw * 100 for s in SIDES}
    stance = {s: fz_ref[s] > 20.0 / bw * 100 for s in SIDES}          # > 20 N
    sim = fit.simulation
    tau_fit = sim.joint_torques()
    # the same torques from the kinematics alone: ID + estimated contact (the initialisation)
    q, qd, qdd, fps, _ = prepare_target(model, clip)
    tau_init, forces_init, _ = inverse_dynamics_torques(model, q, qd, qdd, fit.floor_height)
    # reference check: our RNEA with the measured plates, same kinematics
    W = plate_wrenches(model, motion, (a, b))   # plate sample 0 = frame 0 of the whole trial
    tau_all = inverse_dynamics(model, q, qd, qdd, f_ext=W)
    tau_plates = tau_all[:, 6:]
    # consistency of plates and kinematics: the root generalised forces the plates leave
    # unexplained (0 for perfect data; a 37-frame plate offset gave 495 N m about x)
    root_resid = {"force_rms_percent_bw": float(100 * np.sqrt(np.mean(tau_all[:, :3] ** 2))
                                                / bw),
                  "moment_rms_n_m_per_kg": float(np.sqrt(np.mean(tau_all[:, 3:6] ** 2))
                                                 / MASS_OPENSIM),
                  "without_plates_force_rms_percent_bw":
                      float(100 * np.sqrt(np.mean(inverse_dynamics(model, q, qd, qdd)[:, :3]
                                                  ** 2)) / bw)}
    res = {"clip": [a, b], "cycle_side": side, "frames": b - a, "belt_velocity_m_s": belt.tolist(),
           "body_mass_kg": MASS_OPENSIM, "weights": list(w), "fit": fit.summary()}
    res["torques_fit"] = torque_comparison(tau_fit, model, ref, a, b, stance, MASS_OPENSIM)
    res["torques_id_estimated_contact"] = torque_comparison(tau_init, model, ref, a, b, stance,
                                                            MASS_OPENSIM)
    res["reference_check_id_with_plates"] = torque_comparison(tau_plates, model, ref, a, b,
                                                              stance, MASS_OPENSIM)
    res["reference_check_root_residual"] = root_resid
    grf = {}
    for s in SIDES:
        fz = sim.grf(s)[:, 2] / bw * 100
        fz_init = forces_init[:, model.foot_contacts(s), 2].sum(axis=1) / bw * 100
        g = {"cycle": curve_agreement(fz, fz_ref[s]),
             "stance": curve_agreement(fz, fz_ref[s], stance[s]),
             "id_estimated_contact_cycle": curve_agreement(fz_init, fz_ref[s]),
             "peaks": [grf_peaks(fz, fz_ref[s], win)
                       for win in complete_stances(fz_ref[s], 20.0 / bw * 100)]}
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
    res["cpu_time_s"] = time.process_time() - c0
    res["load_average_after"] = os.getloadavg()[0]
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
        t0, c0 = time.perf_counter(), time.process_time()
        fit = fit_motion(model, clip, category="walking",
                         weights=weights_for(args.weights, "walking", MASS_CMU),
                         n_starts=args.starts, polish=args.polish, **fit_kwargs(args.quick, args),
                         progress=_progress(path.stem))
        e = fit_entry(fit, MASS_CMU)
        e.update({"clip": path.stem, "cycle": [a, b], "floor": info,
                  "wall_time_s": time.perf_counter() - t0,
                  "cpu_time_s": time.process_time() - c0,
                  "load_average_after": os.getloadavg()[0]})
        out.append(e)
    report["cmu_walking"] = out


def validate_lifting(args, report: dict, figs: dict) -> None:
    out = []
    for name in args.lifts:
        path = ROOT / "sample_data" / "mocap" / "lifting" / f"{name}.npz"
        m, info = level_floor(Motion3D.load_npz(path))
        model = BodyModel.from_motion(m, body_mass=MASS_CMU)
        t0, c0 = time.perf_counter(), time.process_time()
        fit = fit_motion(model, m, category="lifting",
                         weights=weights_for(args.weights, "lifting", MASS_CMU),
                         n_starts=args.starts, polish=args.polish, **fit_kwargs(args.quick, args),
                         progress=_progress(name))
        e = fit_entry(fit, MASS_CMU)
        e.update({"clip": name, "frames": m.n_frames, "fps": m.fps, "floor": info,
                  "wall_time_s": time.perf_counter() - t0,
                  "cpu_time_s": time.process_time() - c0,
                  "load_average_after": os.getloadavg()[0]})
        out.append(e)
    report["lifting"] = out


def plots(figs: dict, outdir: Path, report: dict) -> list:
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
    rows = [(f"walk {e['clip']}", e["fit"]) for e in report.get("cmu_walking", [])] + \
           [(f"lift {e['clip']}", e["fit"]) for e in report.get("lifting", [])]
    if rows:
        from core import skeleton as sk
        fig, ax = plt.subplots(figsize=(14, 5))
        width = 0.8 / len(rows)
        x = np.arange(len(sk.JOINTS))
        for i, (name, f) in enumerate(rows):
            ax.bar(x + i * width, [100 * f["joint_error_m"][j] for j in sk.JOINTS], width,
                   label=f"{name} (mean {100 * f['mean_joint_error_m']:.1f} cm)")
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


def markdown(report: dict) -> str:
    """Tables of the headline numbers (also written to physics_validation.md)."""
    out = []
    os_ = report.get("opensim_subject01")
    if os_:
        f = os_["fit"]
        out.append(f"OpenSim subject01, {SIDES[os_.get('cycle_side', 'r')]} gait cycle frames {os_['clip'][0]}-{os_['clip'][1]}"
                   f" ({os_['frames']} frames), weights {os_['weights']}: objective "
                   f"{f['initial_objective']:.4g} -> {f['objective']:.4g}, mean joint error "
                   f"{100 * f['mean_joint_error_m']:.1f} cm, {f['n_simulations']} simulations, "
                   f"{f['wall_time_s']:.0f} s.\n")
        out.append("| torque (N m/kg) | fit r cycle | fit RMSE cycle | fit r stance | "
                   "fit RMSE stance | ID + estimated contact r | our RNEA + plates r |")
        out.append("|---|---|---|---|---|---|---|")
        for k, v in os_["torques_fit"].items():
            e = os_["torques_id_estimated_contact"][k]["cycle"]
            c = os_["reference_check_id_with_plates"][k]["cycle"]
            out.append(f"| {k} | {v['cycle']['r']:.2f} | {v['cycle']['rmse']:.3f} | "
                       f"{v['stance']['r']:.2f} | {v['stance']['rmse']:.3f} | {e['r']:.2f} | "
                       f"{c['r']:.2f} |")
        rr = os_.get("reference_check_root_residual")
        if rr:
            out.append(f"\nRoot generalised forces left over by our RNEA with the plates (would "
                       f"be 0 for perfect data): force RMS {rr['force_rms_percent_bw']:.1f} % BW "
                       f"(without the plates {rr['without_plates_force_rms_percent_bw']:.0f} % "
                       f"BW), moment RMS {rr['moment_rms_n_m_per_kg']:.3f} N m/kg.")
        out.append("")
        out.append("| vertical GRF (% BW) | r cycle | RMSE cycle | r stance | RMSE stance | "
                   "peaks (rel. error) | ID + estimated contact: r, RMSE |")
        out.append("|---|---|---|---|---|---|---|")
        for s_, g in os_["vertical_grf_percent_bw"].items():
            pk = "; ".join(f"{p['first_rel_error']:+.1%}, {p['second_rel_error']:+.1%}"
                           for p in g["peaks"]) or "no complete stance in the cycle"
            e = g["id_estimated_contact_cycle"]
            out.append(f"| {SIDES[s_]} | {g['cycle']['r']:.2f} | {g['cycle']['rmse']:.1f} | "
                       f"{g['stance']['r']:.2f} | {g['stance']['rmse']:.1f} | {pk} | "
                       f"{e['r']:.2f}, {e['rmse']:.1f} |")
        out.append("")
        out.append("Targets: " + "; ".join(f"{k}: {'met' if v['met'] else 'NOT met'} "
                                           f"({v['values']})"
                                           for k, v in os_["targets"].items()))
        out.append("")
    rows = [("walk", e) for e in report.get("cmu_walking", [])] + \
           [("lift", e) for e in report.get("lifting", [])]
    if rows:
        out.append("| clip | frames | objective init -> fit | mean joint error (cm) | pelvis | "
                   "knees | ankles | wrists | head | RMS torque (N m/kg) | foot sliding (m/s) | "
                   "simulations | wall (CPU) time, s |")
        out.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for kind, e in rows:
            f = e["fit"]
            je = f["joint_error_m"]
            fr = e.get("cycle") or [0, e.get("frames")]
            out.append(
                f"| {kind} {e['clip']} | {fr[1] - fr[0]} | {f['initial_objective']:.3g} -> "
                f"{f['objective']:.3g} | {100 * f['mean_joint_error_m']:.1f} | "
                f"{100 * je['pelvis']:.1f} | {50 * (je['l_knee'] + je['r_knee']):.1f} | "
                f"{50 * (je['l_ankle'] + je['r_ankle']):.1f} | "
                f"{50 * (je['l_wrist'] + je['r_wrist']):.1f} | {100 * je['head']:.1f} | "
                f"{e.get('rms_joint_torque_n_m_per_kg', float('nan')):.2f} | "
                f"{f['foot_sliding_m_s']:.3f} | {f['n_simulations']} | "
                f"{f['wall_time_s']:.0f} ({e.get('cpu_time_s', float('nan')):.0f}) |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few iterations")
    ap.add_argument("--smoke", action="store_true", help="one iteration per phase (plumbing)")
    ap.add_argument("--walks", type=int, default=5, help="number of CMU walks")
    ap.add_argument("--lifts", nargs="*", default=["115_02"], help="lifting clips")
    ap.add_argument("--weights", choices=("paper", "per-kg"), default="per-kg")
    ap.add_argument("--polish", choices=("contact", "all"), default="contact")
    ap.add_argument("--tracking", choices=("joints", "state"), default="joints",
                    help="Eq. 10 state distance (core.physics.fit.tracking_metric)")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--phase-iterations", type=int, default=None)
    ap.add_argument("--grow-iterations", type=int, default=None)
    ap.add_argument("--polish-iterations", type=int, default=None)
    ap.add_argument("--cycle-side", choices=("r", "l"), default="r",
                    help="subject01: fit the first right (default) or left gait cycle")
    ap.add_argument("--skip-opensim", action="store_true")
    ap.add_argument("--skip-cmu", action="store_true")
    ap.add_argument("--skip-lifting", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "eval")
    ap.add_argument("--merge", action="store_true",
                    help="update an existing physics_validation.json (parts run separately)")
    args = ap.parse_args(argv)
    if args.smoke:
        args.quick = "smoke"
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                          "numpy": np.__version__, "cores": os.cpu_count(),
                          "load_average_at_start": os.getloadavg()[0]},
              "settings": {"quick": args.quick, "weights": args.weights, "polish": args.polish,
                           "starts": args.starts, **fit_kwargs(args.quick, args)}}
    path = args.out / "physics_validation.json"
    if args.merge and path.exists():
        old = json.loads(path.read_text())
        old.update(report)                  # "settings": this run's; see settings_by_part
        old.setdefault("settings_by_part", {})
        report = old
    figs: dict = {}
    t0 = time.perf_counter()
    parts = [("opensim_subject01", args.skip_opensim, validate_opensim),
             ("cmu_walking", args.skip_cmu, validate_cmu),
             ("lifting", args.skip_lifting, validate_lifting)]
    for key, skip, fn in parts:
        if skip:
            continue
        fn(args, report, figs)
        report.setdefault("settings_by_part", {})[key] = {
            "quick": args.quick, "weights": args.weights, "polish": args.polish,
            "starts": args.starts, **fit_kwargs(args.quick, args)}
        path.write_text(json.dumps(_r(report), indent=1))     # keep partial results
    report["last_run_wall_time_s"] = time.perf_counter() - t0
    figures = set(report.get("figures", [])) | set(plots(figs, args.out, _r(report)))
    report["figures"] = sorted(figures)
    path.write_text(json.dumps(_r(report), indent=1))
    md = markdown(_r(report))
    (args.out / "physics_validation.md").write_text(md)
    print(md)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
