"""Speed of the physical model (prints figures; not a test).

    .venv/bin/python benchmarks/bench_physics.py [--quick]

1. Equations of motion per state, single and in a batch of 256: the simulation right-hand side
   (springs + 8 contact points + dynamics; the single-state path for one state, the
   batch-last ABA for 256), the public :func:`core.physics.forward_dynamics` (CRBA + Cholesky
   for a few states, ABA for batches) and the paper's TMT formulation (``J^T M J`` + dense
   solve, :func:`core.physics.tmt_forward_dynamics`) as the reference.
2. One second of walking-like motion with ground contact (two spring phases, forward speed
   1.2 m/s, heel strike): wall time of :func:`core.physics.simulate` at the default tolerance
   and at the previous default, and of ``scipy.integrate.solve_ivp(method="RK45")`` on the same
   right-hand side, model and tolerances in the same run.
   With Pinocchio installed (``pin``, requirements-dev.txt): the same body as a Pinocchio model
   (``tools/pinocchio_ref.py``) gives the same-run references -- its compiled ABA called from
   Python per state (row 1), and the same 1 s of walking with Pinocchio's ABA, frame kinematics
   and Jacobians in the right-hand side integrated by our DP5 (section 2).  The goals are then
   also stated as ratios to these references.
3. Accuracy against a 1e-9 reference for rtol 1e-3 / 1e-4 / 1e-5 (the step-size trade-off).
4. A batch of 64 perturbed walking simulations (a finite-difference Jacobian's worth).
5. Why the steps are small: the largest eigenvalues of the right-hand side's Jacobian (finite
   differences, 58 x 58) at states of the walk of section 2 in contact, with its contact
   parameters and with the bundled walking model's fitted ones, against the DP5 stability
   bound (an explicit 5th-order Runge-Kutta is stable on the negative real axis only for
   ``h |lambda| <= 3.3``) and the mean accepted step of section 2.
6. The Rosenbrock-W integrator (:mod:`core.physics.rosw`, damping implicit; the inference
   default) against DP5 on the walk of section 2, with its contact and with the bundled walking
   model's: wall time, steps, right-hand sides, and the largest joint and GRF deviation from a
   DP5 1e-8 reference; the ratio DP5 / Rosenbrock-W in the same run.

Timings are the minimum over repeats (the machine is shared: the load average before and after
is printed, and thread CPU time next to wall time for the simulations).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from core.physics import (BodyModel, ContactParams, SpringParams, contact_positions,  # noqa: E402
                          forward_dynamics, simulate)
from core.physics.simulate import _state_rhs  # noqa: E402
from core.physics.tmt import tmt_forward_dynamics  # noqa: E402

LENGTHS = {"lumbar": 0.10, "thorax": 0.20, "neck": 0.25, "head": 0.15, "l_shoulder": 0.18,
           "r_shoulder": 0.18, "l_elbow": 0.30, "r_elbow": 0.30, "l_wrist": 0.25,
           "r_wrist": 0.25, "l_hip": 0.09, "r_hip": 0.09, "l_knee": 0.42, "r_knee": 0.42,
           "l_ankle": 0.41, "r_ankle": 0.41, "l_heel": 0.09, "r_heel": 0.09, "l_toe": 0.16,
           "r_toe": 0.16}
GOAL_BATCH_US = 10.0
GOAL_WALK_S = 0.25


class PinocchioRHS:
    """The simulation right-hand side (Eq. 7 springs + Eq. 8 contact + gravity) with
    Pinocchio's compiled ABA, frame kinematics and Jacobians (one state per call)."""

    def __init__(self, model: BodyModel, springs, contact) -> None:
        import pinocchio as pin
        from tools.pinocchio_ref import add_contact_frames, pinocchio_model
        self.pin = pin
        self.m, _ = pinocchio_model(model)
        self.frames = add_contact_frames(self.m, model)
        self.d = self.m.createData()
        self.springs, self.contact = springs, contact

    def aba(self, q, qd, tau):
        return self.pin.aba(self.m, self.d, q, qd, tau)

    def qdd(self, q, qd):
        pin, m, d = self.pin, self.m, self.d
        pin.forwardKinematics(m, d, q, qd)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        pos = np.array([d.oMf[f].translation for f in self.frames])
        vel = np.array([pin.getFrameVelocity(m, d, f, pin.LOCAL_WORLD_ALIGNED).linear
                        for f in self.frames])
        F = self.contact.forces(pos[None], vel[None])[0]
        tau = self.springs.torques(q[None], qd[None])[0]
        for f, Fc in zip(self.frames, F):
            tau += pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:3].T @ Fc
        return pin.aba(m, d, q, qd, tau)

    def derivative(self, y):
        y = y[0]
        return np.concatenate([y[29:], self.qdd(y[:29], y[29:])])[None]


def per_state(fn, batch: int, repeat: int) -> float:
    """Minimum seconds per state of ``fn()`` processing ``batch`` states."""
    number = max(1, 400 // batch)
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number / batch


def timed(fn, repeat: int):
    """(min wall s, min thread CPU s, last result) of ``fn()`` over ``repeat`` runs."""
    wall = cpu = np.inf
    out = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        out = fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.thread_time() - c0)
    return wall, cpu, out


def walking_setup(model: BodyModel):
    """Initial state, two spring phases and contact for a 1 s walking-like motion."""
    q0 = model.neutral_q()
    idx = model.dof_index
    q0[idx("l_thigh.flexion")] = 0.35
    q0[idx("r_thigh.flexion")] = -0.25
    q0[idx("r_shank.flexion")] = 0.15
    q0[idx("l_foot.flexion")] = 0.25
    q0[idx("l_upper_arm.flexion")] = -0.3
    q0[idx("r_upper_arm.flexion")] = 0.3
    q0[2] -= contact_positions(model, q0)[:, 2].min()      # lowest point on the floor
    qd0 = np.zeros(29)
    qd0[1] = 1.2                                            # forward walking speed
    qd0[idx("r_thigh.flexion")] = 1.5
    base = np.zeros(23)
    rest_a, rest_b = base.copy(), base.copy()
    for rest, swing, stance in ((rest_a, "r", "l"), (rest_b, "l", "r")):
        rest[idx(f"{swing}_thigh.flexion") - 6] = 0.4
        rest[idx(f"{swing}_shank.flexion") - 6] = 0.6
        rest[idx(f"{stance}_thigh.flexion") - 6] = -0.2
    kappa = np.full(23, 300.0)
    damping = np.full(23, 3.0)
    springs = [SpringParams(kappa, rest_a, damping), SpringParams(kappa, rest_b, damping)]
    contact = ContactParams(kappa_v=3e4, d_v=300.0, d_h=300.0)
    return q0, qd0, springs, contact


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no accuracy table")
    args = ap.parse_args(argv)
    repeat = 3 if args.quick else 7
    load0 = os.getloadavg()[0]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {load0:.2f}")
    model = BodyModel.from_segment_lengths(LENGTHS, 75.0)
    springs = SpringParams(kappa=300.0, q_rest=0.0, damping=3.0)
    contact = ContactParams(kappa_v=3e4, d_v=300.0, d_h=300.0)
    rng = np.random.default_rng(0)
    try:
        pin_rhs = PinocchioRHS(model, springs, contact)
    except ImportError:
        pin_rhs = None
        print("   (Pinocchio not installed: no compiled reference; pip install pin==2.7.0)")

    print("\n1. equations of motion, microseconds per state (min of repeats)")
    print(f"   {'':40s}{'single':>10s}{'batch 256':>12s}")
    rows = {}
    for B in (1, 256):
        q = model.neutral_q() + rng.normal(0, 0.3, (B, 29))
        q[:, 2] -= contact_positions(model, q)[..., 2].min(axis=1) + 0.005   # in contact
        qd = rng.normal(0, 1.0, (B, 29))
        tau = np.zeros((B, 29))
        rhs = _state_rhs(model, springs, contact)
        y = np.concatenate([q, qd], axis=1)
        rows.setdefault("simulation RHS (springs+contact+EOM)", []).append(
            per_state(lambda: rhs(0.0, y), B, repeat))
        rows.setdefault("forward_dynamics (public API)", []).append(
            per_state(lambda: forward_dynamics(model, q, qd, tau), B, repeat))
        rows.setdefault("TMT J^T M J + solve (reference)", []).append(
            per_state(lambda: tmt_forward_dynamics(model, q, qd, tau), B, max(2, repeat // 2)))
        if pin_rhs is not None:
            rows.setdefault("Pinocchio ABA, compiled (reference)", []).append(
                per_state(lambda: [pin_rhs.aba(q[i], qd[i], tau[i]) for i in range(B)], B,
                          repeat))
            rows.setdefault("Pinocchio RHS: ABA + springs+contact", []).append(
                per_state(lambda: [pin_rhs.qdd(q[i], qd[i]) for i in range(B)], B, repeat))
    for name, (t1, t256) in rows.items():
        print(f"   {name:40s}{t1 * 1e6:10.1f}{t256 * 1e6:12.1f}")
    rhs256 = rows["simulation RHS (springs+contact+EOM)"][1] * 1e6
    print(f"   goal: <= {GOAL_BATCH_US:g} us/state in a batch of 256: "
          f"{'met' if rhs256 <= GOAL_BATCH_US else 'NOT met'} ({rhs256:.1f})")
    if pin_rhs is not None:
        ref = rows["Pinocchio ABA, compiled (reference)"][1] * 1e6
        print(f"   same-run ratio: our batched RHS / Pinocchio's ABA per state = "
              f"{rhs256 / ref:.2f} (goal <= {GOAL_BATCH_US / 10.6:.2f}, i.e. 10 us against the "
              f"10.6 us the issue quotes: {'met' if rhs256 / ref <= GOAL_BATCH_US / 10.6 else 'NOT met'})")

    print("\n2. one second of walking-like motion with 8 contact points")
    q0, qd0, sets, ct = walking_setup(model)
    t = np.linspace(0.0, 1.0, 101)
    sim_rep = 3
    results = {}
    for rtol, atol in ((1e-4, 1e-6), (1e-5, 1e-7)):
        wall, cpu, res = timed(lambda: simulate(model, q0, qd0, t, sets, ct, phase_times=[0.5],
                                                rtol=rtol, atol=atol), sim_rep)
        results[rtol] = (wall, res)
        st = res.stats
        grf = res.grf()[:, 2] / (model.total_mass * 9.81)
        tag = "default" if rtol == 1e-4 else "previous default"
        print(f"   simulate, rtol {rtol:g} ({tag}): {wall:6.3f} s wall, {cpu:6.3f} s CPU; "
              f"{st.n_steps} steps, {st.n_rejected} rejected, {st.n_rhs} RHS, "
              f"h in [{st.h_min * 1e3:.3g}, {st.h_max * 1e3:.3g}] ms; peak vertical GRF "
              f"{grf.max():.2f} BW, pelvis moved {res.q[-1, 1] - res.q[0, 1]:.2f} m")
    wall = results[1e-4][0]
    print(f"   goal: <= {GOAL_WALK_S:g} s: {'met' if wall <= GOAL_WALK_S else 'NOT met'} "
          f"({wall:.3f} s at the default tolerance)")
    if pin_rhs is not None:
        from core.physics.integrate import IntegrationStats, dopri5

        def run_pin():
            y0 = np.concatenate([q0, qd0])
            st = IntegrationStats()
            for i, (ta, tb) in enumerate(((0.0, 0.5), (0.5, 1.0))):
                f = PinocchioRHS(model, sets[i], ct)
                te = t[(t >= ta) & (t <= tb)]
                ys = dopri5(lambda tt, yy: f.derivative(yy), ta, y0[None], te, rtol=1e-4,
                            atol=1e-6, max_step=0.01, stats=st)
                y0 = ys[-1, 0]
            return y0, st
        w_pin, _, (y_end, st) = timed(run_pin, 2)
        err = np.abs(y_end[:29] - results[1e-4][1].q[-1]).max()
        print(f"   same walk, Pinocchio RHS in our DP5, rtol 0.0001: {w_pin:6.3f} s wall, "
              f"{st.n_rhs} RHS; ratio ours / Pinocchio-backed {wall / w_pin:.2f} (goal: "
              f"{GOAL_WALK_S:g} s on the machine the issue was written for); final-state "
              f"difference {err:.1e}")
    try:
        from scipy.integrate import solve_ivp
    except ImportError:  # pragma: no cover
        print("   scipy not installed: no reference timing")
        solve_ivp = None
    if solve_ivp is not None:
        for rtol, atol in ((1e-4, 1e-6), (1e-5, 1e-7)):
            def run_scipy():
                y0 = np.concatenate([q0, qd0])
                nfev = 0
                for i, (ta, tb) in enumerate(((0.0, 0.5), (0.5, 1.0))):
                    f = _state_rhs(model, sets[i], ct)
                    sol = solve_ivp(lambda tt, yy: f(tt, yy[None])[0], (ta, tb), y0,
                                    method="RK45", rtol=rtol, atol=atol,
                                    t_eval=t[(t >= ta) & (t <= tb)])
                    nfev += sol.nfev
                    y0 = sol.y[:, -1]
                return sol, nfev
            w_ref, c_ref, (sol, nfev) = timed(run_scipy, 2)
            w_np, res = results[rtol]
            err = np.abs(sol.y[:29, -1] - res.q[-1]).max()
            print(f"   scipy solve_ivp RK45, same RHS, rtol {rtol:g}: {w_ref:6.3f} s wall, "
                  f"{nfev} RHS; ratio scipy / numpy DP5 {w_ref / w_np:.2f}; final-state "
                  f"difference {err:.1e}")

    if not args.quick:
        print("\n3. accuracy of the walking simulation against rtol 1e-9 (max over 101 frames)")
        ref = simulate(model, q0, qd0, t, sets, ct, phase_times=[0.5], rtol=1e-9, atol=1e-11)
        jr, gr = ref.joint_positions(), ref.grf()
        for rtol, atol in ((1e-3, 1e-5), (1e-4, 1e-6), (1e-5, 1e-7)):
            wall, _, res = timed(lambda: simulate(model, q0, qd0, t, sets, ct,
                                                  phase_times=[0.5], rtol=rtol, atol=atol), 2)
            e = np.linalg.norm(res.joint_positions() - jr, axis=-1).max()
            g = np.abs(res.grf() - gr).max()
            print(f"   rtol {rtol:g}, atol {atol:g}: joints {e * 1e3:.3f} mm, GRF {g:.2f} N, "
                  f"{res.stats.n_steps} steps, {wall:.3f} s")

    print("\n4. batch of 64 walking simulations (perturbed initial velocities), 0.5 s")
    B = 64
    Q0 = np.tile(q0, (B, 1))
    QD0 = np.tile(qd0, (B, 1)) + np.random.default_rng(1).normal(0, 1e-3, (B, 29))
    t5 = np.linspace(0.0, 0.5, 51)
    wall, cpu, res = timed(lambda: simulate(model, Q0, QD0, t5, sets[0], ct), 1)
    print(f"   simulate, B = {B}: {wall:.2f} s wall ({wall / B * 1e3:.1f} ms per member), "
          f"{cpu:.2f} s CPU, {res.stats.n_steps} shared steps, {res.stats.n_rhs} RHS")
    stiffness_report(model, q0, qd0, sets, ct, t, results[1e-4][1])
    rosw_report(model, q0, qd0, sets, ct, t, 2 if args.quick else 3)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f} (start {load0:.2f})")


def rhs_eigenvalues(model, springs, contact, y, eps=1e-6):
    """Eigenvalues of d(y')/dy (58 x 58, central differences) at one state, largest first."""
    rhs = _state_rhs(model, springs, contact)
    n = y.size
    Y = np.concatenate([y + eps * np.eye(n), y - eps * np.eye(n)])
    F = np.asarray(rhs(0.0, Y))
    jac = (F[:n] - F[n:]).T / (2 * eps)
    w = np.linalg.eigvals(jac)
    return w[np.argsort(-np.abs(w))]


def walking_model_contact():
    """The bundled walking model's contact parameters (median over its Thetas, whose last
    entries are kappa_v, d_v, d_h), or None when the model is not there."""
    fitted = Path(__file__).resolve().parents[1] / "sample_data/models/walking/jointmodel.json"
    if not fitted.is_file():
        return None
    from core.jointmodel import JointModel
    th = np.asarray(JointModel.load(fitted.parent, category="walking").theta)
    kv, dv, dh = (float(np.median(th[:, i])) for i in (-3, -2, -1))
    return ContactParams(kappa_v=kv, d_v=dv, d_h=dh)


def stiffness_report(model, q0, qd0, sets, ct, t, res) -> None:
    print("\n5. stiffness: largest |eigenvalue| of the RHS Jacobian at states in contact, 1/s")
    frames = [i for i in (10, 30, 50, 70, 90) if i < len(res.q)]
    h_mean = (t[-1] - t[0]) / max(res.stats.n_steps, 1)
    params = [("section 2 contact", ct)]
    wm = walking_model_contact()
    if wm is not None:
        params.append((f"walking model median (kappa_v {wm.kappa_v:.3g}, d_v {wm.d_v:.3g}, "
                       f"d_h {wm.d_h:.3g})", wm))
    bounds = []
    for name, c in params + [("no contact", None)]:
        lam = []
        for f in frames:
            y = np.concatenate([res.q[f], res.qd[f]])
            ph = 0 if t[f] < 0.5 else 1
            lam.append(np.abs(rhs_eigenvalues(model, sets[ph], c, y)[0]))
        lam = np.max(lam)
        bounds.append(3.3 / lam)
        print(f"   {name:58s} {lam:8.0f}  -> DP5 stable step <= {3.3 / lam * 1e3:.2f} ms")
    print(f"   mean accepted step of section 2 (rtol 1e-4): {h_mean * 1e3:.2f} ms = "
          f"{h_mean / bounds[0]:.2f} x its stability bound with contact, "
          f"{h_mean / bounds[-1]:.2f} x without")


def rosw_report(model, q0, qd0, sets, ct, t, repeat: int) -> None:
    from core.pipeline import ROSW_TOLERANCES
    print("\n6. Rosenbrock-W (damping implicit) against DP5, the walk of section 2")
    params = [("section 2 contact", ct)]
    wm = walking_model_contact()
    if wm is not None:
        params.append(("walking model contact", wm))
    rw_tol = tuple(ROSW_TOLERANCES)
    for name, c in params:
        kw = dict(phase_times=[0.5])
        ref = simulate(model, q0, qd0, t, sets, c, rtol=1e-8, atol=1e-10, **kw)
        jr, gr = ref.joint_positions(), ref.grf()
        walls = {}
        print(f"   {name}:")
        for integ, (rtol, atol) in (("dp5", (1e-4, 1e-6)), ("rosw", rw_tol),
                                    ("rosw", (1e-4, 1e-6))):
            wall, _, res = timed(lambda: simulate(model, q0, qd0, t, sets, c, rtol=rtol,
                                                  atol=atol, integrator=integ, **kw), repeat)
            walls.setdefault(integ, wall)
            e = np.linalg.norm(res.joint_positions() - jr, axis=-1).max()
            g = np.abs(res.grf() - gr).max()
            st = res.stats
            print(f"     {integ:4s} rtol {rtol:g}: {wall:6.3f} s wall, {st.n_steps} steps "
                  f"({st.n_rejected} rejected), {st.n_rhs} RHS; joints {e * 1e3:.3f} mm, "
                  f"GRF {g:.1f} N (peak {np.abs(gr).max():.0f} N) from the 1e-8 reference")
        print(f"     ratio DP5 (rtol 1e-4) / Rosenbrock-W (rtol {rw_tol[0]:g}): "
              f"{walls['dp5'] / walls['rosw']:.2f}; goal <= {GOAL_WALK_S:g} s: "
              f"{'met' if walls['rosw'] <= GOAL_WALK_S else 'NOT met'} ({walls['rosw']:.3f} s)")


if __name__ == "__main__":
    main()
