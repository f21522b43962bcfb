"""Learning laws: each update equals its lifted matrix form; the Q-filter is exactly T T'."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import LearningProblem, LiftedMatrix, PreviousFeedback, PType, QFilter, ZeroPhaseLowPass, convergence
from optilc.errors import DimensionError, SpecError

N = 60


@pytest.fixture(scope="module")
def problem(example_loop):
    return LearningProblem(loop=example_loop, samples=N)


def random_trial(seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((N, 1)), rng.standard_normal((N, 1))


def window_update(law, problem, u, e, trial=None):
    """Update of the window u(0..n-1) and the untouched tail."""
    workspace = law.init(problem)
    u_next = law.update(workspace, u, e, trial=trial)
    return workspace, u_next


def test_p_type_update_is_eta_times_the_advanced_error(problem):
    # (5.7): u_{k+1}(t) = u_k(t) + eta e_k(t+1); the last input (no output in the trial) is kept.
    u, e = random_trial()
    workspace, u_next = window_update(PType(eta=9.2), problem, u, e)
    assert workspace.delay == 1 and workspace.window == N - 1
    np.testing.assert_allclose(u_next[:-1], u[:-1] + 9.2 * e[1:], rtol=1e-15)
    assert u_next[-1, 0] == u[-1, 0]


def test_lifted_matrix_law_with_eta_identity_equals_p_type(problem):
    u, e = random_trial(1)
    _, p_type = window_update(PType(eta=9.2), problem, u, e)
    _, lifted = window_update(LiftedMatrix(A=9.2 * np.eye(N - 1)), problem, u, e)
    np.testing.assert_allclose(lifted, p_type, rtol=1e-14)


def test_lifted_matrix_law_checks_shape(problem):
    with pytest.raises(DimensionError, match=r"learning.A: expected shape \(59, 59\)"):
        LiftedMatrix(A=np.eye(60)).init(problem)


def test_zero_phase_filter_applies_its_lifted_matrix_T_Tt():
    q = ZeroPhaseLowPass(cutoff=0.3, order=2)
    x = np.random.default_rng(2).standard_normal((40, 1))
    np.testing.assert_allclose(q.apply(x)[:, 0], q.lifted(40) @ x[:, 0], rtol=1e-12, atol=1e-14)
    # Zero phase: the lifted matrix is symmetric (T T').
    np.testing.assert_allclose(q.lifted(40), q.lifted(40).T, atol=1e-15)
    # Interior DC gain |Q(1)|^2 = 1 for a Butterworth low-pass.
    assert q.apply(np.ones((200, 1)))[100, 0] == pytest.approx(1.0, abs=1e-9)


def test_q_filter_update_equals_lifted_model(problem):
    # u <- Q (u + L e) with PD-type L: Gp e(t+1) + Gd (e(t+1) - e(t)) (ILC-NOTES section 3).
    law = QFilter(q=ZeroPhaseLowPass(cutoff=0.4), gp=6.0, gd=2.0)
    u, e = random_trial(3)
    u[-1] = 0.0
    _, u_next = window_update(law, problem, u, e)
    linear = law.linear_model(problem)
    n = N - 1
    # The e(d-1) = e(0) term is outside the window: add it by hand.
    constant = np.zeros(n)
    constant[0] = -2.0 * e[0, 0]
    expected = linear.Q @ (u[:n, 0] + linear.A @ e[1:, 0] + constant)
    np.testing.assert_allclose(u_next[:n, 0], expected, rtol=1e-11, atol=1e-13)


def test_previous_feedback_lifted_gain_reproduces_the_recorded_feedback(problem, example_loop, example_signals):
    # (5.8) with shift d: u_ff <- u_ff + u_fb(t+1); u_fb = K e, so the update is A e_window
    # exactly when e(0) = 0 (r(0) = 0 and the loop at rest).
    t, r, v = example_signals
    trial = example_loop.simulate(np.zeros((N, 1)), r, output_disturbance=v)
    assert trial.e_measured[0, 0] == 0.0
    law = PreviousFeedback()
    _, u_next = window_update(law, problem, np.zeros((N, 1)), trial.e_measured, trial=trial)
    A = law.linear_model(problem).A
    np.testing.assert_allclose(u_next[:-1, 0], A @ trial.e_measured[1:, 0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(u_next[:-1, 0], trial.u_fb[1:, 0], rtol=1e-14)


def test_previous_feedback_without_shift_cannot_converge(problem):
    # With shift 0 the lifted H A is strictly lower triangular: every eigenvalue of I - HA is 1.
    linear = PreviousFeedback(shift=0).linear_model(problem)
    result = convergence(linear.lifted, linear.A)
    assert result.spectral_radius == pytest.approx(1.0, abs=1e-12)
    shifted = PreviousFeedback().linear_model(problem)
    # Shift 1: diagonal 1 - h_1 k_0 = 1 - 0.05346 * 9.55.
    h1 = shifted.lifted.first_markov[0, 0]
    assert convergence(shifted.lifted, shifted.A).spectral_radius == pytest.approx(abs(1 - 9.55 * h1), rel=1e-9)


def test_previous_feedback_needs_a_controller(example_plant):
    from optilc import TwoDofLoop

    open_loop = LearningProblem(loop=TwoDofLoop(plant=example_plant), samples=10)
    with pytest.raises(SpecError, match="learning.law: previous-feedback learning needs a feedback"):
        PreviousFeedback().init(open_loop)


@pytest.mark.parametrize("kwargs, match", [
    ({"cutoff": 1.2}, "learning.q_filter.cutoff"),
    ({"cutoff": 0.5, "order": 0}, "learning.q_filter.order"),
])
def test_q_filter_options_are_checked(kwargs, match):
    with pytest.raises(SpecError, match=match):
        ZeroPhaseLowPass(**kwargs)


def test_gain_shape_is_checked(problem):
    with pytest.raises(SpecError, match=r"learning.eta: expected a gain of shape \(1, 1\)"):
        PType(eta=np.ones((2, 2))).init(problem)


def test_delay_longer_than_trial(problem):
    with pytest.raises(SpecError, match="learning.delay: expected a delay shorter than the trial"):
        PType(eta=1.0, delay=60).init(problem)
