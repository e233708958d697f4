"""The numpy Dormand-Prince 5(4) integrator against scipy's RK45 and closed forms."""
import numpy as np
import pytest

from core.errors import CancelledError, InvalidValueError, SolverError
from core.physics import BodyModel, IntegrationStats, dopri5
from core.physics.simulate import _state_rhs
from tests.core.test_physics_model import LENGTHS


def van_der_pol(t, y, mu=np.array([[0.5], [1.0], [2.0]])):
    return np.concatenate([y[:, 1:2], mu[: y.shape[0]] * (1 - y[:, 0:1] ** 2) * y[:, 1:2]
                           - y[:, 0:1]], axis=1)


def test_harmonic_oscillator_matches_closed_form_with_dense_output():
    w = np.array([[1.0], [3.0]])

    def f(t, y):
        return np.concatenate([y[:, 1:2], -(w ** 2) * y[:, 0:1]], axis=1)

    t = np.linspace(0, 5, 2001)         # many more output times than steps: dense output
    st = IntegrationStats()
    Y = dopri5(f, 0.0, np.array([[1.0, 0.0], [0.0, 3.0]]), t, rtol=1e-10, atol=1e-12,
               stats=st)
    exact = np.stack([np.stack([np.cos(t), -np.sin(t)], 1),
                      np.stack([np.sin(3 * t), 3 * np.cos(3 * t)], 1)], axis=1)
    assert st.n_steps < 1000  # outputs came from the interpolant, not from forced steps
    # global error of a 1e-10 tolerance over ~2.5 periods of the fast member, and the
    # interpolant's O(h^5) error: both far below 1e-7
    np.testing.assert_allclose(Y, exact, atol=1e-7)


def test_matches_scipy_rk45_on_van_der_pol():
    from scipy.integrate import solve_ivp
    y0 = np.array([[2.0, 0.0], [1.0, 1.0], [0.5, -1.0]])
    t = np.linspace(0, 6, 61)
    Y = dopri5(van_der_pol, 0.0, y0, t, rtol=1e-9, atol=1e-11)
    for b in range(3):
        def g(tt, yy, b=b):
            return van_der_pol(tt, yy[None], mu=np.array([[0.5], [1.0], [2.0]])[b:b + 1])[0]
        ref = solve_ivp(g, (0, 6), y0[b], method="RK45", t_eval=t, rtol=1e-9, atol=1e-11)
        # both integrators meet a 1e-9 tolerance; solutions of size ~2 agree to ~1e-7
        np.testing.assert_allclose(Y[:, b], ref.y.T, atol=2e-6)


@pytest.fixture(scope="module")
def free_body():
    model = BodyModel.from_segment_lengths(LENGTHS, 75.0)
    rng = np.random.default_rng(0)
    q = model.neutral_q() + rng.normal(0, 0.2, 29)
    qd = rng.normal(0, 1.0, 29)
    return model, np.concatenate([q, qd])


def test_matches_scipy_rk45_on_the_body_model(free_body):
    from scipy.integrate import solve_ivp
    model, y0 = free_body
    rhs = _state_rhs(model, __import__("core.physics", fromlist=["SpringParams"]).SpringParams(
        200.0, 0.0, 1.0), None)
    t = np.linspace(0, 0.2, 11)
    Y = dopri5(rhs, 0.0, y0[None], t, rtol=1e-9, atol=1e-11)[:, 0]
    ref = solve_ivp(lambda tt, yy: rhs(tt, yy[None])[0], (0, 0.2), y0, method="RK45",
                    t_eval=t, rtol=1e-9, atol=1e-11)
    # same RHS, same method family, both at 1e-9: states of size ~1-10 agree to ~1e-7
    np.testing.assert_allclose(Y, ref.y.T, atol=1e-6)


def test_batched_equals_unbatched(free_body):
    from core.physics import SpringParams
    model, y0 = free_body
    rng = np.random.default_rng(1)
    Y0 = y0 + np.concatenate([np.zeros((3, 29)), rng.normal(0, 0.5, (3, 29))], axis=1)
    rhs = _state_rhs(model, SpringParams(100.0, 0.0, 0.5), None)
    t = np.linspace(0, 0.15, 4)
    batch = dopri5(rhs, 0.0, Y0, t, rtol=1e-8, atol=1e-10)
    for b in range(3):
        single = dopri5(rhs, 0.0, Y0[b:b + 1], t, rtol=1e-8, atol=1e-10)
        # shared vs own step sequence: both within the 1e-8 tolerance of the true solution
        np.testing.assert_allclose(batch[:, b], single[:, 0], atol=1e-5)


def test_nan_derivative_is_a_solver_error_with_time():
    def f(t, y):
        return np.where(t > 0.5, np.nan, -y)

    with pytest.raises(SolverError, match=r"t = 0\.5.*non-finite derivatives in batch member 0"):
        dopri5(f, 0.0, np.ones((1, 2)), np.array([0.0, 1.0]), min_step=1e-8)


def test_check_cancel_progress_and_bad_arguments():
    calls = []

    def check(t, y):
        if t > 0.3:
            raise SolverError(f"stop at {t:.2f}")

    with pytest.raises(SolverError, match="stop at"):
        dopri5(lambda t, y: -y, 0.0, np.ones((2, 3)), np.linspace(0, 1, 5), check=check,
               max_step=0.01)
    with pytest.raises(CancelledError, match="cancelled"):
        dopri5(lambda t, y: -y, 0.0, np.ones((2, 3)), np.linspace(0, 1, 5),
               should_cancel=lambda: True)
    dopri5(lambda t, y: -y, 0.0, np.ones((1, 1)), np.linspace(0, 1, 5), max_step=0.001,
           progress=lambda f, m: calls.append(f))
    assert calls and 0 < calls[-1] <= 1
    with pytest.raises(InvalidValueError, match="non-decreasing"):
        dopri5(lambda t, y: -y, 0.0, np.ones((1, 1)), np.array([0.5, 0.2]))
    with pytest.raises(InvalidValueError, match="positive"):
        dopri5(lambda t, y: -y, 0.0, np.ones((1, 1)), np.array([1.0]), rtol=0)
