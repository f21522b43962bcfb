"""Tests of optilc.simulation.trial_map: trial maps, exact Jacobian products and instantaneous-gain bounds."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from optilc.analysis.nonlinear_gains import gain_bounds
from optilc.errors import SpecError
from optilc.models.linear import from_state_space, from_transfer_function
from optilc.models.ode import OdePlant
from optilc.simulation.experiment import LearningProblem
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.trial_map import TrialMap, structural_delay

# Damped pendulum, torque input, angle output; sampled slowly (0.5 s) under a proportional
# feedback so that P-type learning is well behaved (see tests/test_newton.py).
PENDULUM = dict(
    states={"th": "w", "w": "-g/l*sin(th) - c*w + u/(m*l**2)"},  # th in rad, w in rad/s
    inputs=["u"],  # torque, N m
    outputs={"th": "th"},
    parameters={"g": 9.81, "l": 0.5, "m": 0.2, "c": 10.0},  # m/s^2, m, kg, 1/s
    dt=0.5,  # s
    substeps=10,
    name="pendulum",
)
SAMPLES = 40


@lru_cache(maxsize=None)
def pendulum_loop(mass: float = 0.2) -> TwoDofLoop:
    plant = OdePlant.from_expressions(**{**PENDULUM, "parameters": {**PENDULUM["parameters"], "m": mass}})
    feedback = from_transfer_function([0.5], [1.0], dt=plant.dt, continuous=False, name="feedback")
    return TwoDofLoop(plant=plant, feedback=feedback)


def pendulum_reference(samples: int = SAMPLES, amplitude: float = 1.0) -> np.ndarray:
    t = np.arange(samples) * PENDULUM["dt"]
    return (amplitude * np.sin(np.pi * t / (samples * PENDULUM["dt"])) ** 2)[:, None]  # rad


# Discrete LTI plant written twice: as difference equations (OdePlant) and as state space.
AD = np.array([[0.9, 0.2], [-0.1, 0.7]])
BD = np.array([[0.0], [1.0]])
CD = np.array([[1.0, 0.0]])


def discrete_lti_loops():
    ode = OdePlant.from_expressions(states={"x1": "0.9*x1 + 0.2*x2", "x2": "-0.1*x1 + 0.7*x2 + u"},
                                    inputs=["u"], outputs={"y": "x1"}, dt=0.1, continuous=False)
    lti = from_state_space(AD, BD, CD, None, dt=0.1, continuous=False)
    feedback = from_transfer_function([2.0, -1.8], [1.0, -1.0], dt=0.1, continuous=False, name="feedback")
    return TwoDofLoop(plant=ode, feedback=feedback), TwoDofLoop(plant=lti, feedback=feedback)


def test_outputs_equal_simulate_with_disturbances():
    loop = pendulum_loop()
    k = np.arange(SAMPLES)
    reference = pendulum_reference()
    v, d = 0.05 * np.sin(0.3 * k)[:, None], 0.02 * np.cos(0.2 * k)[:, None]
    u = 0.4 * np.sin(0.15 * k)[:, None]
    trial_map = TrialMap(loop=loop, reference=reference, output_disturbance=v, input_disturbance=d)
    record = loop.simulate(u, reference, output_disturbance=v, input_disturbance=d)
    # Same compiled trial function, same inputs: equal to round-off.
    np.testing.assert_allclose(trial_map.outputs(u), record.y, rtol=0, atol=1e-13)
    assert trial_map.states(u).shape == (loop._step_function().size1_in(0), SAMPLES)


def test_jvp_vjp_equal_dense_jacobian_and_finite_differences():
    loop = pendulum_loop()
    trial_map = TrialMap(loop=loop, reference=pendulum_reference())
    rng = np.random.default_rng(0)
    u = 0.5 + 0.3 * rng.standard_normal((SAMPLES, 1))
    v, w = rng.standard_normal((SAMPLES, 1)), rng.standard_normal((SAMPLES, 1))
    J = trial_map.jacobian(u)
    assert J.shape == (SAMPLES, SAMPLES)
    # Forward / reverse AD and the dense AD Jacobian agree to round-off.
    np.testing.assert_allclose(trial_map.jvp(u, v).ravel(), J @ v.ravel(), rtol=0, atol=1e-12 * np.abs(J).sum())
    np.testing.assert_allclose(trial_map.vjp(u, w).ravel(), J.T @ w.ravel(), rtol=0, atol=1e-12 * np.abs(J).sum())
    # Independent check: central differences of the simulation, error O(h^2) ~ 1e-10 for h = 1e-5.
    h = 1e-5
    difference = (trial_map.outputs(u + h * v) - trial_map.outputs(u - h * v)) / (2 * h)
    np.testing.assert_allclose(trial_map.jvp(u, v), difference, rtol=0, atol=1e-7 * np.max(np.abs(difference)))
    # Causality with delay 1: y(i) does not depend on u(j) for j >= i (structural zeros, exact).
    assert np.all(np.triu(J) == 0) and np.all(np.diag(J, -1) > 0)


def test_dense_jacobian_refuses_long_trials():
    trial_map = TrialMap(loop=pendulum_loop(), reference=pendulum_reference(1600))
    with pytest.raises(SpecError, match=r"task\.samples: the dense trial Jacobian is limited to 1500"):
        trial_map.jacobian(np.zeros((1600, 1)))


def test_for_problem_needs_reference():
    with pytest.raises(SpecError, match=r"task\.reference: non-linear learning needs the task's reference"):
        TrialMap.for_problem(LearningProblem(loop=pendulum_loop(), samples=SAMPLES))


def test_gain_of_discrete_lti_as_ode_equals_markov_parameter():
    """An LTI loop written as difference equations: g(t) = h_m for every t (closed loop with PI)."""
    ode_loop, lti_loop = discrete_lti_loops()
    problem = LearningProblem(loop=lti_loop, samples=60)
    m = problem.relative_degree
    h_m = problem.markov[m, 0, 0]
    reference = np.sin(0.1 * np.arange(60))[:, None]
    inputs = [np.zeros((60, 1)), np.cos(0.3 * np.arange(60))[:, None]]
    bounds = gain_bounds(ode_loop, inputs, reference=reference)
    assert structural_delay(ode_loop) == m == bounds.delay == 2  # u -> x2 -> x1 = y
    assert bounds.gains.shape == (2, 58, 1, 1) and bounds.trials == 2
    # Same arithmetic up to round-off: 1e-13.
    np.testing.assert_allclose(bounds.gains, h_m, rtol=1e-13)
    np.testing.assert_allclose([bounds.g_low, bounds.g_high], h_m, rtol=1e-13)
    np.testing.assert_allclose(bounds.eta_range, (0.0, 2 / h_m), rtol=1e-13)
    assert bounds.sign_definite and bounds.admissible
    assert "sampled along the evaluated trajectories only" in bounds.statement


def test_gain_of_continuous_lti_as_ode_equals_zoh_markov_parameter():
    """x'' + 3x' + 2x = u by RK4 (20 sub-steps) against the exact ZOH h_1 = C A_d^-1 (A_d - I) B."""
    a = np.array([[0.0, 1.0], [-2.0, -3.0]])
    plant = OdePlant.from_expressions(states={"x1": "x2", "x2": "-2*x1 - 3*x2 + u"}, inputs=["u"],
                                      outputs={"y": "x1"}, dt=0.1, substeps=20)
    lti = from_state_space(a, BD, CD, None, dt=0.1, continuous=True)
    h_1 = LearningProblem(loop=TwoDofLoop(plant=lti), samples=30).markov[1, 0, 0]
    bounds = gain_bounds(TwoDofLoop(plant=plant), np.zeros((30, 1)), reference=np.zeros((30, 1)))
    # RK4 one-sample error for a linear system: (h ||A||)^5 / 5! per sub-step ~ 2e-11 relative,
    # times 20 sub-steps: 1e-8 relative covers it.
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], h_1, rtol=1e-8)


def test_pendulum_gains_equal_dense_jacobian_diagonal_along_visited_trials():
    loop = pendulum_loop()
    reference = pendulum_reference()
    trial_map = TrialMap(loop=loop, reference=reference)
    k = np.arange(SAMPLES)
    inputs = [np.zeros((SAMPLES, 1)), (1.5 * np.sin(np.pi * k / SAMPLES) ** 2)[:, None]]
    records = [loop.simulate(u, reference) for u in inputs]
    bounds = gain_bounds(loop, records, reference=reference)
    diagonals = [np.diag(trial_map.jacobian(u), -1) for u in inputs]
    for gains, diagonal in zip(bounds.gains, diagonals):
        np.testing.assert_allclose(gains[:, 0, 0], diagonal, rtol=1e-12)
    assert bounds.g_low == pytest.approx(min(d.min() for d in diagonals), rel=1e-12)
    assert bounds.g_high == pytest.approx(max(d.max() for d in diagonals), rel=1e-12)
    # The non-linearity shows: the gain varies by more than 10 % along the second trial.
    assert bounds.g_high > 1.1 * bounds.g_low > 0
    assert bounds.eta_range.high == pytest.approx(2 / bounds.g_high)


def test_noise_of_a_record_is_replayed():
    """A trial with measurement noise visited other states; the record's e - e_measured replays it."""
    loop = pendulum_loop()
    reference = pendulum_reference()
    noise = 0.05 * np.random.default_rng(3).standard_normal((SAMPLES, 1))
    u = np.full((SAMPLES, 1), 0.8)
    record = loop.simulate(u, reference, noise=noise)
    replayed = gain_bounds(loop, record, reference=reference).gains[0]
    direct = np.diag(TrialMap(loop=loop, reference=reference, noise=noise).jacobian(u), -1)
    noise_free = np.diag(TrialMap(loop=loop, reference=reference).jacobian(u), -1)
    np.testing.assert_allclose(replayed[:, 0, 0], direct, rtol=1e-12)
    assert np.max(np.abs(direct - noise_free)) > 1e-6  # the noise changed the gains measurably


def test_gain_closed_form_cubic_input_nonlinearity():
    """x(k+1) = 0.5 x + u + u^3/3, y = x: g(t) = dy(t+1)/du(t) = 1 + u(t)^2 exactly."""
    plant = OdePlant.from_expressions(states={"x": "0.5*x + u + u**3/3"}, inputs=["u"], outputs={"y": "x"},
                                      dt=1.0, continuous=False)
    u = np.linspace(-1.0, 2.0, 25)[:, None]
    bounds = gain_bounds(TwoDofLoop(plant=plant), u, reference=np.zeros((25, 1)))
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], 1 + u[:-1, 0] ** 2, rtol=1e-14)
    assert bounds.g_low == pytest.approx(1.0, abs=1e-14)  # u(8) = 0 is a sample
    assert bounds.g_high == pytest.approx(1 + u[-2, 0] ** 2, rel=1e-14)


def test_gain_sign_change_warns_and_admits_no_eta():
    """x(k+1) = sin(u): g(t) = cos(u(t)) changes sign where u crosses pi/2."""
    plant = OdePlant.from_expressions(states={"x": "sin(u)"}, inputs=["u"], outputs={"y": "x"}, dt=1.0,
                                      continuous=False)
    u = np.linspace(0.0, 3.0, 20)[:, None]
    with pytest.warns(UserWarning, match=r"not sign-definite: .*changes sign"):
        bounds = gain_bounds(TwoDofLoop(plant=plant), u, reference=np.zeros((20, 1)))
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], np.cos(u[:-1, 0]), rtol=0, atol=1e-15)
    assert not bounds.sign_definite and bounds.eta_range.empty and not bounds.admissible
    assert "no P-type gain is admissible" in bounds.statement


def test_negative_definite_gain_gives_negative_eta_range():
    plant = OdePlant.from_expressions(states={"x": "0.5*x - u - u**3"}, inputs=["u"], outputs={"y": "x"},
                                      dt=1.0, continuous=False)
    u = np.linspace(0.0, 1.0, 11)[:, None]
    bounds = gain_bounds(TwoDofLoop(plant=plant), u, reference=np.zeros((11, 1)))
    # g = -(1 + 3 u^2): g_l = -(1 + 3 * 0.9^2) = -3.43, g_h = -1; eta g in (0, 2) <=> 2/g_l < eta < 0.
    assert bounds.g_low == pytest.approx(-3.43, rel=1e-14) and bounds.g_high == pytest.approx(-1.0, rel=1e-14)
    np.testing.assert_allclose(bounds.eta_range, (2 / -3.43, 0.0), rtol=1e-14)


def test_structural_delay_and_second_sub_diagonal():
    """y = x2 sees u only through x1: delay 2, and g(t) = d x2(t+2) / d u(t) in closed form."""
    plant = OdePlant.from_expressions(states={"x1": "0.5*x1 + u", "x2": "0.3*x2 + x1 + 0.1*x1**2"},
                                      inputs=["u"], outputs={"y": "x2"}, dt=1.0, continuous=False)
    loop = TwoDofLoop(plant=plant)
    assert structural_delay(loop) == 2
    u = np.linspace(0.0, 1.0, 12)[:, None]
    reference = np.zeros((12, 1))
    bounds = gain_bounds(loop, u, reference=reference)
    J = TrialMap(loop=loop, reference=reference).jacobian(u)
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], np.diag(J, -2), rtol=1e-14)
    assert np.all(np.diag(J, -1) == 0)
    # y = x2 depends on x1(k) = 0.5 x1(k-1) + u(k-1) -> g(t) = 1 + 0.2 x1(t+1).
    x1 = np.zeros(12)
    for k in range(11):  # closed-form recomputation of the first state (a reference, not the code path)
        x1[k + 1] = 0.5 * x1[k] + u[k, 0]
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], 1 + 0.2 * x1[1:11], rtol=1e-14)


def test_feedthrough_delay_zero_and_no_dependence_error():
    feed = OdePlant.from_expressions(states={"x": "0.5*x + u"}, inputs=["u"], outputs={"y": "x + 2*u"}, dt=1.0,
                                     continuous=False)
    assert structural_delay(TwoDofLoop(plant=feed)) == 0
    bounds = gain_bounds(TwoDofLoop(plant=feed), np.zeros((5, 1)), reference=np.zeros((5, 1)))
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], 2.0, rtol=1e-15)
    cut = OdePlant.from_expressions(states={"x1": "u", "x2": "0.5*x2"}, inputs=["u"], outputs={"y": "x2"},
                                    dt=1.0, continuous=False)
    with pytest.raises(SpecError, match=r"plant: the loop's output does not depend on the learned input"):
        structural_delay(TwoDofLoop(plant=cut))


def test_gain_bounds_mimo_blocks_and_eigenvalues():
    plant = OdePlant.from_expressions(
        states={"x1": "0.5*x1 + u1 + 0.2*u2", "x2": "0.4*x2 + 0.1*u1*x1 + u2"}, inputs=["u1", "u2"],
        outputs={"y1": "x1", "y2": "x2"}, dt=1.0, continuous=False)
    loop = TwoDofLoop(plant=plant)
    samples = 15
    u = np.column_stack([np.linspace(0, 1, samples), np.linspace(1, 0, samples)])
    bounds = gain_bounds(loop, u, reference=np.zeros((samples, 2)))
    J = TrialMap(loop=loop, reference=np.zeros((samples, 2))).jacobian(u)
    blocks = np.stack([J[2 * (t + 1):2 * (t + 2), 2 * t:2 * (t + 1)] for t in range(samples - 1)])
    np.testing.assert_allclose(bounds.gains[0], blocks, rtol=1e-14, atol=1e-15)
    # g(t) = [[1, 0.2], [0.1 x1(t), 1]]: eigenvalues 1 +- sqrt(0.02 x1), real parts within (0, 2).
    assert bounds.g_low is None and bounds.eta_range.empty and bounds.sign_definite
    assert 0 < bounds.eigenvalue_real_range[0] <= 1 <= bounds.eigenvalue_real_range[1] < 2
    assert "MIMO loop" in bounds.statement


def test_prefilter_structure_maps_set_point_correction():
    """Pre-filter structure: the learned rho enters the set-point; the map equals simulate()."""
    plant = from_transfer_function([1.0], [1.0, -1.2], dt=0.1, continuous=False)  # open-loop unstable
    feedback = from_transfer_function([0.9], [1.0], dt=0.1, continuous=False, name="feedback")
    loop = TwoDofLoop(plant=plant, feedback=feedback, structure="prefilter")
    reference = np.ones((30, 1))
    rho = 0.1 * np.sin(0.2 * np.arange(30))[:, None]
    trial_map = TrialMap(loop=loop, reference=reference)
    np.testing.assert_allclose(trial_map.outputs(rho), loop.simulate(rho, reference).y, rtol=0, atol=1e-13)
    # rho -> y is the complementary sensitivity T; its first Markov parameter is the gain.
    problem = LearningProblem(loop=loop, samples=30)
    bounds = gain_bounds(loop, rho, reference=reference)
    np.testing.assert_allclose(bounds.gains, problem.markov[problem.relative_degree, 0, 0], rtol=1e-12)


def test_trials_argument_checked():
    with pytest.raises(SpecError, match="expected a History, a TrialRecord"):
        gain_bounds(pendulum_loop(), [], reference=pendulum_reference())


def test_saturated_actuator_gain_vanishes_and_warns():
    """Under saturation the input has no effect (g = 0); elsewhere the gain is the plain loop's."""
    from optilc.simulation.loop import Actuator

    plain = pendulum_loop()
    saturated = TwoDofLoop(plant=plain.plant, feedback=plain.feedback, actuator=Actuator(upper=np.array([0.8])))
    reference = pendulum_reference()
    u = np.full((SAMPLES, 1), 1.0)  # N m: u_ff + u_fb exceeds 0.8 N m at first, then the loop settles below
    with pytest.warns(UserWarning, match=r"not sign-definite: .*vanishes"):
        bounds = gain_bounds(saturated, u, reference=reference)
    applied = saturated.simulate(u, reference).u_applied[:-1, 0]
    commanded = saturated.simulate(u, reference).u[:-1, 0]
    clipped = commanded > 0.8
    assert clipped.any() and (~clipped).any()
    assert bounds.g_low == 0.0 and np.all(bounds.gains[0, clipped, 0, 0] == 0.0)
    assert np.all(applied[clipped] == 0.8)
    assert bounds.eta_range.empty and "vanishes" in bounds.statement
    # Unsaturated samples: the same gain as the loop without the actuator along the same states,
    # checked against the dense Jacobian of the saturated loop (exact AD of fmin).
    J = TrialMap(loop=saturated, reference=reference).jacobian(u)
    np.testing.assert_allclose(bounds.gains[0, :, 0, 0], np.diag(J, -1), rtol=1e-12, atol=0)


def test_cvodes_gains_agree_with_rk4():
    """Second integrator: CVODES (adaptive, rtol 1e-10) vs RK4 with 10 sub-steps per sample."""
    plain = pendulum_loop()
    cvodes = TwoDofLoop(plant=plain.plant.with_integrator("cvodes", tolerance=1e-10), feedback=plain.feedback)
    reference = pendulum_reference()
    u = np.full((SAMPLES, 1), 0.5)
    g_cvodes = TrialMap(loop=cvodes, reference=reference).gains(u)
    g_rk4 = TrialMap(loop=plain, reference=reference).gains(u)
    # RK4 error: h = 0.05 s on the fast mode -10 1/s, (|lambda| h)^5 / 5! ~ 3e-4 per sub-step
    # relative to the step's change, which is small here; measured 1e-5 of |g| ~ 0.65; 1e-4 bounds it.
    np.testing.assert_allclose(g_cvodes, g_rk4, rtol=0, atol=1e-4 * np.max(np.abs(g_rk4)))
    assert structural_delay(cvodes) == 1
