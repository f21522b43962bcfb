"""Tests of optilc.models.ode: non-linear plants from text right-hand sides (issue 4, item 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from optilc.errors import SpecError
from optilc.models.linear import from_state_space, from_transfer_function
from optilc.models.ode import OdePlant
from optilc.simulation.loop import TwoDofLoop

# x1' = x2, x2' = -2 x1 - 3 x2 + u, y = x1: G(s) = 1 / ((s + 1)(s + 2)).
A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])
DT = 0.1  # s
SAMPLES = 200
SUBSTEPS = 20


def lti_as_ode(*, substeps: int = SUBSTEPS, continuous: bool = True) -> OdePlant:
    return OdePlant.from_expressions(
        states={"x1": "x2", "x2": "-a0*x1 - a1*x2 + u"}, inputs=["u"], outputs={"y": "x1"},
        parameters={"a0": 2.0, "a1": 3.0}, dt=DT, continuous=continuous, substeps=substeps)


def rk4_tolerance(a: np.ndarray, *, h: float, steps: int, scale: float) -> float:
    """Bound on the RK4 error of x' = A x + B u (u constant over a step) after ``steps`` steps.

    On a linear system one RK4 step is the degree-4 Taylor polynomial of the exact flow, so the
    local error is the Taylor remainder, at most (h ||A||)^5 / 5! * exp(h ||A||) times the size
    of the state measured from the step's equilibrium (<= ``scale``). Local errors add up at
    most linearly over ``steps`` steps, each amplified by at most max_t ||exp(A t)||; a factor
    of 10 covers the looseness of ``scale``. (Hairer, Norsett & Wanner, Solving ODEs I, II.3.)
    """
    norm = np.linalg.norm(a, 2)
    amplification = max(np.linalg.norm(scipy.linalg.expm(a * t), 2) for t in np.linspace(0, 10, 101))
    local = (h * norm) ** 5 / math.factorial(5) * math.exp(h * norm)
    return 10 * steps * local * amplification * scale


def test_lti_ode_equals_zoh_state_space():
    """RK4 with many sub-steps reproduces the exact zero-order-hold discretisation."""
    ode = lti_as_ode()
    exact = from_state_space(A, B, C, None, dt=DT, continuous=True)
    k = np.arange(SAMPLES)
    u = (0.5 + np.sin(0.3 * k) + np.sign(np.sin(0.05 * k)))[:, None]  # piecewise constant (ZOH)
    y_exact = TwoDofLoop(plant=exact).simulate(u, np.zeros((SAMPLES, 1))).y
    y_ode = ode.simulate(u)
    # Equilibria of the held inputs are |A^{-1} B u| <= 0.5 * 2.5; the state stays within that.
    scale = 2 * 0.5 * np.max(np.abs(u)) + np.max(np.abs(y_exact))
    tolerance = rk4_tolerance(A, h=DT / SUBSTEPS, steps=SAMPLES * SUBSTEPS, scale=scale)
    assert tolerance < 1e-5 * np.max(np.abs(y_exact))  # the check is sharp enough to mean something
    np.testing.assert_allclose(y_ode, y_exact, rtol=0, atol=tolerance)
    assert ode.nx == 2 and ode.nu == 1 and ode.ny == 1 and not ode.feedthrough
    assert ode.dt == DT and np.array_equal(ode.x0, np.zeros(2))


def test_discrete_ode_equals_discrete_state_space():
    """With continuous=False the right-hand sides are x(k+1): identical to A x + B u."""
    ad = np.array([[0.9, 0.2], [-0.1, 0.7]])
    plant = OdePlant.from_expressions(
        states={"x1": "0.9*x1 + 0.2*x2", "x2": "-0.1*x1 + 0.7*x2 + u"}, inputs=["u"],
        outputs={"y": "x1 + 0.5*u"}, dt=DT, continuous=False)
    lti = from_state_space(ad, B, C, [[0.5]], dt=DT, continuous=False)
    u = np.cos(0.2 * np.arange(50))[:, None]
    y_lti = TwoDofLoop(plant=lti).simulate(u, np.zeros((50, 1))).y
    assert plant.feedthrough
    np.testing.assert_allclose(plant.simulate(u), y_lti, rtol=0, atol=1e-13)


def test_rk4_converges_at_fourth_order():
    """x' = -x + u, u = 1, x(0) = 0 has x(t) = 1 - exp(-t); halving h divides the error by ~16."""
    base = OdePlant.from_expressions(states={"x": "-x + u"}, inputs=["u"], outputs={"y": "x"}, dt=1.0)
    t = np.arange(6) * base.dt
    exact = 1 - np.exp(-t)
    errors = [np.max(np.abs(base.with_substeps(m).simulate(np.ones(6))[:, 0] - exact)) for m in (4, 8, 16, 32)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders >= 3.8) & (orders <= 4.2)), (errors, orders)
    assert base.substeps == 4 and base.with_substeps(8).substeps == 8


def test_ode_plant_in_two_dof_loop_equals_lti_loop():
    """TwoDofLoop treats an OdePlant like the equivalent LinearPlant (same trials)."""
    # PI controller K(z) = (2 z - 1.8) / (z - 1); the closed loop is stable.
    feedback = from_transfer_function([2.0, -1.8], [1.0, -1.0], dt=DT, continuous=False, name="feedback")
    ode_loop = TwoDofLoop(plant=lti_as_ode(), feedback=feedback)
    lti_loop = TwoDofLoop(plant=from_state_space(A, B, C, None, dt=DT, continuous=True), feedback=feedback)
    k = np.arange(SAMPLES)
    reference = (1 - np.exp(-0.05 * k))[:, None]
    u_ff = 0.3 * np.sin(0.1 * k)[:, None]
    ode_trial = ode_loop.simulate(u_ff, reference)
    lti_trial = lti_loop.simulate(u_ff, reference)
    assert np.max(np.abs(lti_trial.y)) < 10  # stable loop: the comparison is meaningful
    # Same bound as the open-loop test, with the loop's plant input as the held input.
    u = lti_trial.u
    scale = 2 * 0.5 * np.max(np.abs(u)) + np.max(np.abs(lti_trial.y))
    # The error in y feeds back through K; |K| <= 2 + 0.2 k over the trial bounds its growth.
    tolerance = (1 + 0.2 * SAMPLES) * rk4_tolerance(A, h=DT / SUBSTEPS, steps=SAMPLES * SUBSTEPS, scale=scale)
    assert tolerance < 1e-4 * np.max(np.abs(lti_trial.y))
    np.testing.assert_allclose(ode_trial.y, lti_trial.y, rtol=0, atol=tolerance)
    np.testing.assert_allclose(ode_trial.u_fb, lti_trial.u_fb, rtol=0, atol=3 * tolerance)


PENDULUM = dict(
    states={"th": "w", "w": "-g/l*sin(th) - c*w + u/(m*l**2)"},  # th in rad, w in rad/s
    inputs=["u"],  # torque, N m
    outputs={"th": "th"},
    parameters={"g": 9.81, "l": 0.5, "m": 0.2, "c": 1.0},  # m/s^2, m, kg, 1/s
    initial_state={"th": 1.0},
    dt=0.01,  # s
    substeps=4,
    name="pendulum",
)


def test_pendulum_runs_2000_samples_in_one_call():
    """A non-linear pendulum, checked against scipy's adaptive RK45 at tight tolerances."""
    plant = OdePlant.from_expressions(**PENDULUM)
    samples, torque = 2000, 0.1
    y = plant.simulate(np.full((samples, 1), torque))
    assert y.shape == (samples, 1)
    # One compiled mapaccum function covers the whole trial.
    trial = plant.trial_function(samples)
    assert trial.n_in() == 2 and trial.size_in(1) == (1, samples) and trial.size_out(1) == (1, samples)
    p = PENDULUM["parameters"]

    def field(_t, z):
        th, w = z
        return [w, -p["g"] / p["l"] * np.sin(th) - p["c"] * w + torque / (p["m"] * p["l"] ** 2)]

    t = np.arange(samples) * plant.dt
    reference = scipy.integrate.solve_ivp(field, (0, t[-1]), [1.0, 0.0], t_eval=t, rtol=1e-11, atol=1e-12)
    assert reference.success
    # RK4 local error ~ (h * omega)^5 / 5! with omega = sqrt(g/l) ~ 4.4 rad/s, h = 2.5 ms,
    # 8000 steps: ~1e-8; 1e-6 leaves room for the non-linearity.
    np.testing.assert_allclose(y[:, 0], reference.y[0], rtol=0, atol=1e-6)
    # The pendulum settles where g/l sin(th) = u / (m l^2).
    assert abs(y[-1, 0] - math.asin(torque / (p["m"] * p["g"] * p["l"]))) < 1e-3


def test_pendulum_in_feedback_loop():
    plant = OdePlant.from_expressions(**{**PENDULUM, "initial_state": {}})
    feedback = from_transfer_function([2.0], [1.0], dt=plant.dt, continuous=False, name="feedback")
    trial = TwoDofLoop(plant=plant, feedback=feedback).simulate(np.zeros((2000, 1)), np.full((2000, 1), 0.2))
    assert np.all(np.isfinite(trial.y)) and abs(trial.y[-1, 0]) > 0.05


def test_output_with_input_is_feedthrough():
    plant = OdePlant.from_expressions(states={"x": "-x + u"}, inputs=["u"], outputs={"y": "x + 2*u"}, dt=0.1)
    assert plant.feedthrough
    np.testing.assert_allclose(plant.output(np.array([1.0]), np.array([3.0])), [[7.0]])


def _spec(**changes):
    spec = dict(states={"x1": "x2", "x2": "-x1 + u"}, inputs=["u"], outputs={"y": "x1"}, dt=0.1)
    spec.update(changes)
    return spec


@pytest.mark.parametrize("changes, match", [
    (dict(states={"x1": "x2", "x2": "-x1 + v"}), r"plant\.states\.x2: .*unknown name 'v'"),
    (dict(outputs={"y": "x3"}), r"plant\.outputs\.y: .*unknown name 'x3'"),
    (dict(inputs=["u", "u2"]), r"plant\.inputs: input 'u2' is used in no right-hand side"),
    (dict(dt=0.0), r"plant\.dt: expected a positive sample time"),
    (dict(dt=-1.0), r"plant\.dt: expected a positive sample time"),
    (dict(substeps=0), r"plant\.substeps: expected an integer number of RK4 sub-steps >= 1"),
    (dict(substeps=2.5), r"plant\.substeps"),
    (dict(parameters={"k": float("nan")}), r"plant\.parameters\.k: expected a finite number"),
    (dict(parameters={"u": 1.0}), r"plant\.parameters: name 'u' is used both in inputs"),
    (dict(parameters={"sin": 1.0}), r"plant\.parameters: name 'sin' clashes"),
    (dict(initial_state={"x9": 1.0}), r"plant\.initial_state: initial values for 'x9'"),
    (dict(states={}), r"plant\.states: expected at least one entry"),
    (dict(inputs="u"), r"plant\.inputs: expected a list of names"),
    (dict(states={"x1": "x2", "x2": "-x1 + u; import os"}), r"plant\.states\.x2: "),
    (dict(states={"x1": "x2", "x2": "-x1 + u", "x y": "0"}), r"plant\.states: expected a name"),
])
def test_error_paths(changes, match):
    with pytest.raises(SpecError, match=match):
        OdePlant.from_expressions(**_spec(**changes))


def test_error_path_uses_given_path_and_with_substeps_checks():
    with pytest.raises(SpecError, match=r"design\.plant\.states\.x2: "):
        OdePlant.from_expressions(**_spec(states={"x1": "x2", "x2": "q"}), path="design.plant")
    with pytest.raises(SpecError, match=r"plant\.substeps"):
        OdePlant.from_expressions(**_spec()).with_substeps(0)
