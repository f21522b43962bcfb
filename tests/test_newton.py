"""Tests of optilc.laws.newton: Newton / Gauss-Newton ILC with exact CasADi Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from optilc.analysis.certificate import certify
from optilc.analysis.newton import newton_certificate
from optilc.analysis.nonlinear_gains import gain_bounds
from optilc.errors import SpecError
from optilc.laws.newton import NewtonIlc
from optilc.laws.p_type import PType
from optilc.models.linear import from_transfer_function
from optilc.models.ode import OdePlant
from optilc.simulation.experiment import Disturbances, LearningProblem, run
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.trial_map import TrialMap
from optilc.studies.assessment import assess

from .test_nonlinear import SAMPLES, discrete_lti_loops, pendulum_loop, pendulum_reference


def window_error(history, k: int, delay: int) -> float:
    """2-norm of trial k's error on the learning window e(delay .. N-1)."""
    return float(np.linalg.norm(history.trials[k].e[delay:]))


def test_newton_is_deadbeat_on_lti_as_ode_and_equals_lifted_inverse():
    """beta = 1 on an LTI loop: one Newton step solves H du = e exactly (H the lifted model)."""
    ode_loop, lti_loop = discrete_lti_loops()
    samples = 60
    reference = np.sin(0.1 * np.arange(samples))[:, None]
    disturbances = Disturbances(output=0.2 * np.cos(0.3 * np.arange(samples))[:, None])
    history = run(ode_loop, NewtonIlc(), reference=reference, trials=2, disturbances=disturbances)
    lifted = LearningProblem(loop=lti_loop, samples=samples).lifted()
    d = lifted.delay
    assert d == 2
    e0 = window_error(history, 0, d)
    # Deadbeat: the window error after one trial is round-off (the sweep is exact; 1e-12 relative).
    assert window_error(history, 1, d) <= 1e-12 * e0
    assert window_error(history, 2, d) <= 1e-12 * e0
    # Independent computation: the lifted inverse of the python-control model, H u_1 = e_0.
    u_expected = np.linalg.solve(lifted.H, history.trials[0].e[d:].ravel())
    np.testing.assert_allclose(history.trials[1].u_ff[:samples - d, 0], u_expected, rtol=1e-10,
                               atol=1e-12 * np.max(np.abs(u_expected)))
    assert np.all(history.trials[1].u_ff[samples - d:] == 0)  # inputs reaching no output stay unchanged
    assert history.params[0] is None
    assert history.params[1]["solver"] == "forward sweep" and history.params[1]["residual"] < 1e-12


def test_newton_deadbeat_on_continuous_lti_as_ode_with_feedback():
    plant = OdePlant.from_expressions(states={"x1": "x2", "x2": "-2*x1 - 3*x2 + u"}, inputs=["u"],
                                      outputs={"y": "x1"}, dt=0.1, substeps=8)
    feedback = from_transfer_function([2.0, -1.8], [1.0, -1.0], dt=0.1, continuous=False, name="feedback")
    loop = TwoDofLoop(plant=plant, feedback=feedback)
    reference = (1 - np.exp(-0.05 * np.arange(80)))[:, None]
    history = run(loop, NewtonIlc(), reference=reference, trials=1)
    assert window_error(history, 1, 1) <= 1e-10 * window_error(history, 0, 1)


def _pendulum_runs():
    loop, reference = pendulum_loop(), pendulum_reference()
    newton = run(loop, NewtonIlc(), reference=reference, trials=6)
    return loop, reference, newton


def test_newton_converges_quadratically_on_pendulum_and_faster_than_p_type():
    loop, reference, newton = _pendulum_runs()
    errors = np.array([window_error(newton, k, 1) for k in range(7)])
    # Quadratic convergence: e_{k+1} <= C e_k^2 with one C over the trials until round-off
    # (measured C ~ 0.05 - 0.2; 1 leaves room), and machine precision after 5 trials.
    for k in range(1, 4):
        assert errors[k + 1] <= 1.0 * errors[k] ** 2, errors
    assert errors[5] <= 1e-12 * errors[0]
    # P-type with the admissible gain eta = 1/g_h from the gains along the visited trials.
    bounds = gain_bounds(loop, newton, reference=reference)
    assert bounds.admissible
    eta = 0.5 * bounds.eta_range.high
    p_type = run(loop, PType(eta=eta), reference=reference, trials=30)
    p_errors = np.array([window_error(p_type, k, 1) for k in range(31)])
    # P-type converges (linearly) but is far slower: after 4 trials Newton is 1e5 times closer.
    assert p_errors[30] <= 1e-9 * p_errors[0]
    assert p_errors[4] >= 1e5 * errors[4]
    # The P-type gain stays admissible along the trajectories P-type itself visited.
    own = gain_bounds(loop, p_type, reference=reference)
    assert eta < own.eta_range.high


def test_damped_newton_has_linear_rate_one_minus_beta_near_solution():
    """Near the solution the iteration is e <- (1 - beta) e (design model): ratio -> 0.5."""
    loop, reference, newton = _pendulum_runs()
    start = newton.trials[3].u_ff  # close to the solution already
    history = run(loop, NewtonIlc(beta=0.5), reference=reference, trials=4, u0=start)
    ratios = [window_error(history, k + 1, 1) / window_error(history, k, 1) for k in range(4)]
    np.testing.assert_allclose(ratios, 0.5, rtol=1e-3)  # the quadratic remainder is ~ e_k^2 / e_k


def test_matrix_free_steps_equal_dense_solves():
    loop, reference = pendulum_loop(), pendulum_reference()
    problem = LearningProblem(loop=loop, samples=SAMPLES, reference=reference)
    trial_map = TrialMap(loop=loop, reference=reference)
    rng = np.random.default_rng(1)
    u = 0.6 + 0.2 * rng.standard_normal((SAMPLES, 1))
    e = reference - trial_map.outputs(u)
    J = trial_map.jacobian(u)
    # Newton, structural delay 1: J_w = J[1:, :-1]; forward sweep vs numpy solve.
    law = NewtonIlc()
    step = law.update(law.init(problem), u, e)[:-1, 0] - u[:-1, 0]
    expected = np.linalg.solve(J[1:, :-1], e[1:, 0])
    np.testing.assert_allclose(step, expected, rtol=1e-10, atol=1e-12 * np.max(np.abs(expected)))
    # Gauss-Newton with regularisation: LSQR vs the normal equations (J'J + reg I) du = J' e.
    reg = 1e-3
    law = NewtonIlc(method="gauss_newton", regularisation=reg, tolerance=1e-12, max_iterations=500)
    workspace = law.init(problem)
    step = law.update(workspace, u, e)[:-1, 0] - u[:-1, 0]
    Jw = J[1:, :-1]
    expected = np.linalg.solve(Jw.T @ Jw + reg * np.eye(SAMPLES - 1), Jw.T @ e[1:, 0])
    np.testing.assert_allclose(step, expected, rtol=1e-6, atol=1e-8 * np.max(np.abs(expected)))
    assert law.state(workspace)["solver"] == "lsqr"


def test_longer_assumed_delay_uses_gmres_and_equals_dense_solve():
    """A tiny first Markov parameter (0.01) hidden by assuming delay 2 (ILC-NOTES section 2).

    J_w = J[2:, :-2] then has the tiny gains above its diagonal: not triangular, so the law
    uses GMRES on J v products; the reference is numpy's dense solve of the same window.
    """
    plant = OdePlant.from_expressions(states={"x1": "0.5*x1 + u", "x2": "0.4*x2 + x1 + 0.1*x1**2"},
                                      inputs=["u"], outputs={"y": "x2 + 0.01*x1"}, dt=1.0, continuous=False)
    loop = TwoDofLoop(plant=plant)
    samples = 30
    reference = np.sin(0.2 * np.arange(samples))[:, None]
    problem = LearningProblem(loop=loop, samples=samples, reference=reference)
    trial_map = TrialMap(loop=loop, reference=reference)
    u = np.linspace(0.0, 0.5, samples)[:, None]
    e = reference - trial_map.outputs(u)
    law = NewtonIlc(delay=2, tolerance=1e-12)
    workspace = law.init(problem)
    step = law.update(workspace, u, e)[:-2, 0] - u[:-2, 0]
    expected = np.linalg.solve(trial_map.jacobian(u)[2:, :-2], e[2:, 0])
    np.testing.assert_allclose(step, expected, rtol=1e-9, atol=1e-11 * np.max(np.abs(expected)))
    info = law.state(workspace)
    assert info["solver"] == "gmres" and info["converged"] and info["residual"] < 1e-11


def test_gauss_newton_on_non_square_loop():
    """Two inputs, one output: Newton refuses, Gauss-Newton (minimum-norm LSQR) learns."""
    plant = OdePlant.from_expressions(states={"x": "0.6*x + u1 + 0.5*tanh(u2)"}, inputs=["u1", "u2"],
                                      outputs={"y": "x"}, dt=1.0, continuous=False)
    loop = TwoDofLoop(plant=plant)
    reference = np.sin(0.2 * np.arange(30))[:, None]
    with pytest.raises(SpecError, match=r"learning\.method: Newton ILC needs as many learned inputs as outputs"):
        run(loop, NewtonIlc(), reference=reference, trials=1)
    history = run(loop, NewtonIlc(method="gauss_newton"), reference=reference, trials=4)
    assert window_error(history, 4, 1) <= 1e-8 * window_error(history, 0, 1)


def test_newton_on_actual_plant_and_local_certificate():
    """Model mass 0.2 kg, plant 0.25 kg: the local iteration I - J_plant J_model^-1 predicts the rate."""
    model, actual = pendulum_loop(0.2), pendulum_loop(0.25)
    reference = pendulum_reference()
    law = NewtonIlc()
    problem = LearningProblem(loop=model, samples=SAMPLES, reference=reference)
    nominal = newton_certificate(law, problem)
    assert nominal.spectral_radius == 0.0 and nominal.max_singular_value == 0.0 and nominal.plants == 1
    history = run(model, law, reference=reference, trials=25, actual=actual)
    u_final = history.trials[-1].u_ff
    certificate = newton_certificate(law, problem, u_ff=u_final, actual=actual)
    # Independent recomputation from the dense Jacobians at the same point.
    Jm = TrialMap(loop=model, reference=reference).jacobian(u_final)[1:, :-1]
    Jp = TrialMap(loop=actual, reference=reference).jacobian(u_final)[1:, :-1]
    M = np.eye(SAMPLES - 1) - Jp @ np.linalg.inv(Jm)
    np.testing.assert_allclose(certificate.spectral_radius, np.max(np.abs(np.linalg.eigvals(M))), rtol=1e-8)
    np.testing.assert_allclose(certificate.spectral_radius, np.max(np.abs(1 - np.diag(Jp) / np.diag(Jm))),
                               rtol=1e-10)
    np.testing.assert_allclose(certificate.max_singular_value, np.linalg.norm(M, 2), rtol=1e-10)
    assert 0 < certificate.spectral_radius < 1 and certificate.plants == 2
    assert "NOT" not in certificate.statement and "local" in certificate.statement
    # The simulated mismatch iteration converges (a heavier pendulum: smaller gains, slower).
    errors = [window_error(history, k, 1) for k in range(26)]
    assert errors[25] <= 1e-6 * errors[0]


def test_state_reports_solver_per_trial():
    loop, reference = pendulum_loop(), pendulum_reference()
    history = run(loop, NewtonIlc(method="gauss_newton", max_iterations=300), reference=reference, trials=3)
    assert history.params[0] is None
    for k in (1, 2, 3):
        info = history.params[k]
        assert info["solver"] == "lsqr" and info["trial"] == k - 1
        # LSQR to the law's tolerance 1e-10: 10-11 iterations, relative residual 1.4e-10 .. 3.8e-10 measured.
        assert info["converged"] and 1 <= info["iterations"] <= 300 and info["residual"] < 1e-8


def test_long_trial_runs_matrix_free():
    """N = 2000 (beyond the dense limit): the sweep step solves J_w du = e to round-off (~0.3 s)."""
    loop = pendulum_loop()
    samples = 2000
    reference = pendulum_reference(samples)
    history = run(loop, NewtonIlc(), reference=reference, trials=5)
    assert all(history.params[k]["residual"] < 1e-10 for k in range(1, 6))
    assert window_error(history, 5, 1) <= 1e-10 * window_error(history, 0, 1)


def test_linear_model_refuses_and_certify_assess_use_the_local_analysis():
    """No lifted linear model; certify gives the local Jacobian certificate, assess the design-model run."""
    _, lti_loop = discrete_lti_loops()
    problem = LearningProblem(loop=lti_loop, samples=30, reference=np.ones((30, 1)))
    law = NewtonIlc()
    with pytest.raises(SpecError, match=r"learning\.law: newton learning is non-linear"):
        law.linear_model(problem)
    certificate = certify(law, problem)
    local = newton_certificate(law, problem)
    assert certificate.convergence.method == "local Jacobian (Newton)"
    assert certificate.spectral_radius == local.spectral_radius == 0.0  # beta = 1 on the model: deadbeat
    assert certificate.statement == local.statement
    with pytest.raises(SpecError, match=r"uncertainty: newton learning is certified locally"):
        certify(law, problem, plant_set=object())
    history = run(lti_loop, law, reference=np.ones((30, 1)), trials=2)
    assessment = assess(history, law, problem)
    np.testing.assert_array_equal(assessment.predicted_error_norm, history.error_norm)
    assert assessment.prediction_deviation == 0.0 and np.isnan(assessment.limit_error_norm)
    with pytest.raises(SpecError, match=r"task\.reference: assessing newton learning needs the task's reference"):
        assess(history, law, LearningProblem(loop=lti_loop, samples=30))


@pytest.mark.parametrize("options, match", [
    (dict(beta=0.0), r"learning\.beta: expected a step length 0 < beta <= 1, got 0\.0"),
    (dict(beta=1.5), r"learning\.beta"),
    (dict(beta=True), r"learning\.beta"),
    (dict(method="levenberg"), r"learning\.method: expected one of newton, gauss_newton, got 'levenberg'"),
    (dict(regularisation=-1.0, method="gauss_newton"), r"learning\.regularisation: expected a regularisation >= 0"),
    (dict(regularisation=0.1), r"learning\.regularisation: regularisation applies to method: gauss_newton"),
    (dict(delay=-1), r"learning\.delay: expected a non-negative integer delay"),
    (dict(tolerance=0.0), r"learning\.tolerance"),
    (dict(max_iterations=0), r"learning\.max_iterations: expected a positive integer"),
])
def test_parameter_errors(options, match):
    with pytest.raises(SpecError, match=match):
        NewtonIlc(**options)


def test_init_errors():
    loop = pendulum_loop()
    with pytest.raises(SpecError, match=r"task\.reference: non-linear learning needs the task's reference"):
        NewtonIlc().init(LearningProblem(loop=loop, samples=SAMPLES))
    problem = LearningProblem(loop=loop, samples=SAMPLES, reference=pendulum_reference())
    with pytest.raises(SpecError, match=r"learning\.delay: assumed delay 0 is shorter than the loop's delay 1"):
        NewtonIlc(delay=0).init(problem)
    with pytest.raises(SpecError, match=r"learning\.delay: expected a delay shorter than the trial"):
        NewtonIlc(delay=SAMPLES).init(problem)


def test_vanishing_gain_fails_with_hint():
    """A dead zone (no gain for |u| < 0.5) makes the exact Newton step infinite: a clear failure."""
    plant = OdePlant.from_expressions(states={"x": "0.5*x + max(u - 0.5, 0) + min(u + 0.5, 0)"}, inputs=["u"],
                                      outputs={"y": "x"}, dt=1.0, continuous=False)
    loop = TwoDofLoop(plant=plant)
    from optilc.errors import SolverFailure

    with pytest.raises(SolverFailure, match="instantaneous gain g\\(t\\) vanishes"):
        run(loop, NewtonIlc(), reference=np.ones((10, 1)), trials=1)
    with pytest.warns(UserWarning, match="vanishes"):
        gain_bounds(loop, np.zeros((10, 1)), reference=np.ones((10, 1)))
    # Gauss-Newton with regularisation still steps (and learns once the input leaves the dead zone).
    history = run(loop, NewtonIlc(method="gauss_newton", regularisation=1e-6), reference=np.ones((10, 1)),
                  trials=1, u0=np.ones((10, 1)))
    assert window_error(history, 1, 1) < 1e-4 * window_error(history, 0, 1)


def test_other_laws_ignore_the_new_problem_fields():
    ode_loop, lti_loop = discrete_lti_loops()
    reference = np.ones((30, 1))
    a = run(lti_loop, PType(eta=1.0), reference=reference, trials=3)
    b = run(ode_loop, PType(eta=1.0, delay=2), reference=reference, trials=3)
    np.testing.assert_allclose(a.e, b.e, rtol=0, atol=1e-12)


def test_newton_on_cvodes_plant_matches_rk4_run():
    """The MX path (CVODES integrator): the same quadratic convergence, the same errors as RK4."""
    plain = pendulum_loop()
    cvodes = TwoDofLoop(plant=plain.plant.with_integrator("cvodes", tolerance=1e-10), feedback=plain.feedback)
    reference = pendulum_reference()
    a = run(cvodes, NewtonIlc(), reference=reference, trials=4)
    b = run(plain, NewtonIlc(), reference=reference, trials=4)
    errors = [window_error(a, k, 1) for k in range(5)]
    assert errors[4] <= 1e-9 * errors[0]
    # The two integrators differ by ~1e-5 (tests/test_nonlinear.py); so do the learned inputs.
    np.testing.assert_allclose(a.trials[3].u_ff, b.trials[3].u_ff, rtol=0, atol=1e-3)


def test_newton_learns_the_set_point_in_the_prefilter_structure():
    """Pre-filter structure on an open-loop unstable plant: rho -> y is T; Newton is deadbeat."""
    from optilc.models.linear import from_transfer_function as tf

    plant = tf([1.0], [1.0, -1.2], dt=0.1, continuous=False)  # pole 1.2: unstable
    feedback = tf([0.9], [1.0], dt=0.1, continuous=False, name="feedback")
    loop = TwoDofLoop(plant=plant, feedback=feedback, structure="prefilter")
    reference = (1 - np.exp(-0.1 * np.arange(50)))[:, None]
    history = run(loop, NewtonIlc(), reference=reference, trials=1)
    lifted = LearningProblem(loop=loop, samples=50).lifted()
    d = lifted.delay
    assert window_error(history, 1, d) <= 1e-12 * window_error(history, 0, d)
    # Independent: the lifted complementary sensitivity T solves for the same rho.
    expected = np.linalg.solve(lifted.H, history.trials[0].e[d:].ravel())
    np.testing.assert_allclose(history.trials[1].u_ff[:50 - d, 0], expected, rtol=1e-10,
                               atol=1e-12 * np.max(np.abs(expected)))
