"""Speed of the physical model (prints figures; not a test).

    .venv/bin/python benchmarks/bench_physics.py [--quick]

1. Equations of motion per state, single and in a batch of 256: the production path
   (``fast_forward_dynamics``: CRBA + Cholesky below 16 states, ABA above), ABA alone, and the
   paper's TMT formulation (``J^T M J`` + dense solve) as the reference, plus the full
   right-hand side of a simulation (springs + 8 contact points + dynamics).
2. One second of walking-like motion with ground contact (two spring phases, forward speed
   1.2 m/s, heel strike): wall time of :func:`core.physics.simulate` and of
   ``scipy.integrate.solve_ivp(method="RK45")`` on the same right-hand side and tolerances.

Timings are the minimum over repeats (the machine is shared); the load average is printed.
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

from core.physics import BodyModel, ContactParams, SpringParams, simulate  # noqa: E402
from core.physics.dynamics import aba, fast_forward_dynamics, spatial_state  # noqa: E402
from core.physics.kinematics import _fk  # noqa: E402
from core.physics.simulate import _state_rhs  # noqa: E402
from core.physics.tmt import tmt_forward_dynamics  # noqa: E402

LENGTHS = {"lumbar": 0.10, "thorax": 0.20, "neck": 0.25, "head": 0.15, "l_shoulder": 0.18,
           "r_shoulder": 0.18, "l_elbow": 0.30, "r_elbow": 0.30, "l_wrist": 0.25,
           "r_wrist": 0.25, "l_hip": 0.09, "r_hip": 0.09, "l_knee": 0.42, "r_knee": 0.42,
           "l_ankle": 0.41, "r_ankle": 0.41, "l_heel": 0.09, "r_heel": 0.09, "l_toe": 0.16,
           "r_toe": 0.16}


def per_state(fn, batch: int, repeat: int) -> float:
    """Minimum seconds per state of ``fn()`` processing ``batch`` states."""
    number = max(1, 200 // batch)
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number / batch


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
    from core.physics import contact_positions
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
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args(argv)
    repeat = 3 if args.quick else 7
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}, "
          f"load average {os.getloadavg()[0]:.2f}")
    model = BodyModel.from_segment_lengths(LENGTHS, 75.0)
    springs = SpringParams(kappa=300.0, q_rest=0.0, damping=3.0)
    contact = ContactParams(kappa_v=3e4, d_v=300.0, d_h=300.0)
    rng = np.random.default_rng(0)

    print("\n1. equations of motion, microseconds per state (min of repeats)")
    print(f"   {'':34s}{'single':>10s}{'batch 256':>12s}")
    rows = {}
    for B in (1, 256):
        q = model.neutral_q() + rng.normal(0, 0.3, (B, 29))
        qd = rng.normal(0, 1.0, (B, 29))
        tau = np.zeros((B, 29))

        def fast():
            sp = spatial_state(model, _fk(model, q), qd)
            return fast_forward_dynamics(model, sp, tau)

        def aba_only():
            sp = spatial_state(model, _fk(model, q), qd)
            return aba(model, sp, tau)

        rhs = _state_rhs(model, springs, contact)
        y = np.concatenate([q, qd], axis=1)
        rows.setdefault("production EOM (CRBA<16 | ABA)", []).append(per_state(fast, B, repeat))
        rows.setdefault("ABA", []).append(per_state(aba_only, B, repeat))
        rows.setdefault("TMT J^T M J + solve (reference)", []).append(
            per_state(lambda: tmt_forward_dynamics(model, q, qd, tau), B, max(2, repeat // 2)))
        rows.setdefault("full RHS (springs+contact+EOM)", []).append(
            per_state(lambda: rhs(0.0, y), B, repeat))
    for name, (t1, t256) in rows.items():
        print(f"   {name:34s}{t1 * 1e6:10.1f}{t256 * 1e6:12.1f}")
    print("   goal: <= 10 us/state in a batch of 256")

    print("\n2. one second of walking-like motion with contact (rtol 1e-5, atol 1e-7)")
    q0, qd0, sets, ct = walking_setup(model)
    t = np.linspace(0.0, 1.0, 101)
    t0 = time.perf_counter()
    res = simulate(model, q0, qd0, t, sets, ct, phase_times=[0.5])
    wall = time.perf_counter() - t0
    st = res.stats
    grf = res.grf()[:, 2] / (model.total_mass * 9.81)
    print(f"   core.physics.simulate (DP5 numpy): {wall:7.3f} s   {st.n_steps} steps, "
          f"{st.n_rejected} rejected, {st.n_rhs} RHS calls, h in [{st.h_min * 1e3:.3g}, "
          f"{st.h_max * 1e3:.3g}] ms; peak vertical GRF {grf.max():.2f} BW, pelvis moved "
          f"{res.q[-1, 1] - res.q[0, 1]:.2f} m")
    try:
        from scipy.integrate import solve_ivp
    except ImportError:  # pragma: no cover
        print("   scipy not installed: no reference timing")
        return
    y0 = np.concatenate([q0, qd0])
    t0 = time.perf_counter()
    nfev = 0
    for i, (ta, tb) in enumerate(((0.0, 0.5), (0.5, 1.0))):
        rhs = _state_rhs(model, sets[i], ct)
        sol = solve_ivp(lambda tt, yy: rhs(tt, yy[None])[0], (ta, tb), y0, method="RK45",
                        rtol=1e-5, atol=1e-7, t_eval=t[(t >= ta) & (t <= tb)])
        nfev += sol.nfev
        y0 = sol.y[:, -1]
    wall_ref = time.perf_counter() - t0
    print(f"   scipy solve_ivp RK45, same RHS:    {wall_ref:7.3f} s   {nfev} RHS calls")
    err = np.abs(sol.y[:29, -1] - res.q[-1]).max()
    print(f"   ratio scipy / numpy DP5: {wall_ref / wall:.2f}; final-state difference "
          f"{err:.2e} (both at rtol 1e-5)")
    print("   goal: <= 0.25 s")


if __name__ == "__main__":
    main()
