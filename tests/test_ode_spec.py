"""Non-linear plants from specs (``plant.kind: ode``), CVODES, linearisation, actuator limits.

Issue 4, item 2: an LTI system written as an ode spec gives the same trials as the LTI path;
CVODES is a checked option (against RK4 and a closed form); saturation and rate limits are loop
elements whose simulated effect equals a plain numpy recursion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from optilc.design.builder import build
from optilc.errors import DimensionError, SpecError
from optilc.models.linear import from_state_space, from_transfer_function
from optilc.models.ode import OdePlant
from optilc.simulation import experiment as ilc
from optilc.simulation.experiment import LearningProblem
from optilc.simulation.loop import Actuator, TwoDofLoop
from optilc.spec import loads

# x1' = x2, x2' = -2 x1 - 3 x2 + u, y = x1: G(s) = 1/((s+1)(s+2)), dt = 0.1 s.
ODE_SPEC = """
name: ode-lti
plant:
  kind: ode
  states: {x1: x2, x2: "-a0*x1 - a1*x2 + u"}
  inputs: [u]
  outputs: {y: x1}
  parameters: {a0: 2, a1: 3}
  dt: 0.1
  substeps: 20
feedback: {kind: transfer_function, num: [2.0, -1.8], den: [1, -1]}
task:
  samples: 80
  reference: "1 - exp(-0.5*t)"
learning: {law: p_type, eta: 2}
verify: {trials: 6}
"""

LTI_SPEC = """
name: lti
plant: {kind: state_space, A: [[0, 1], [-2, -3]], B: [[0], [1]], C: [[1, 0]], dt: 0.1}
feedback: {kind: transfer_function, num: [2.0, -1.8], den: [1, -1]}
task:
  samples: 80
  reference: "1 - exp(-0.5*t)"
learning: {law: p_type, eta: 2}
verify: {trials: 6}
"""


def run_spec(text: str):
    design = build(loads(text))
    return design, ilc.run(design.loop, design.law, reference=design.reference, trials=design.trials)


def test_lti_written_as_ode_spec_gives_the_lti_trials():
    """Same trials through spec -> build -> run; RK4 with 20 sub-steps (h = 5 ms) is exact to ~1e-10."""
    ode_design, ode_history = run_spec(ODE_SPEC)
    lti_design, lti_history = run_spec(LTI_SPEC)
    assert isinstance(ode_design.loop.plant, OdePlant)
    # RK4 local error (h ||A||)^5 / 5! ~ (0.005 * 3.7)^5 / 120 ~ 2e-11 per step, 1600 steps per trial.
    np.testing.assert_allclose(ode_history.e, lti_history.e, rtol=0, atol=1e-7)
    np.testing.assert_allclose(ode_history.u_ff, lti_history.u_ff, rtol=0, atol=1e-6)
    # The lifted model of the ode plant (its exact linearisation) equals the ZOH model's.
    ode_problem = LearningProblem(loop=ode_design.loop, samples=80)
    lti_problem = LearningProblem(loop=lti_design.loop, samples=80)
    assert ode_problem.relative_degree == lti_problem.relative_degree == 1
    np.testing.assert_allclose(ode_problem.markov[:40], lti_problem.markov[:40], rtol=0, atol=1e-10)
    assert ode_history.error_norm[-1] < 0.6 * ode_history.error_norm[0]  # 1.496 -> 0.730 (LTI path)


def test_linearisation_of_rk4_map_is_the_zoh_discretisation():
    """d x_next/dx of RK4 with m sub-steps is the degree-4 Taylor polynomial of exp(A h), m times."""
    plant = OdePlant.from_expressions(states={"x1": "x2", "x2": "-2*x1 - 3*x2 + u"}, inputs=["u"],
                                      outputs={"y": "x1"}, dt=0.1, substeps=5)
    A, B, C, D = plant.linearise()
    a = np.array([[0.0, 1.0], [-2.0, -3.0]]) * 0.1 / 5
    taylor = sum(np.linalg.matrix_power(a, k) / math.factorial(k) for k in range(5))
    np.testing.assert_allclose(A, np.linalg.matrix_power(taylor, 5), rtol=0, atol=1e-15)
    zoh = scipy.signal.cont2discrete((np.array([[0.0, 1.0], [-2.0, -3.0]]), np.array([[0.0], [1.0]]),
                                      np.array([[1.0, 0.0]]), np.array([[0.0]])), 0.1)
    np.testing.assert_allclose(B, zoh[1], rtol=0, atol=1e-7)  # RK4 error of the ZOH input matrix
    np.testing.assert_array_equal(C, [[1.0, 0.0]])
    np.testing.assert_array_equal(D, [[0.0]])


def test_linearisation_of_pendulum_at_its_initial_state():
    """th'' = -g/l sin(th) + u: at the equilibrium (th0, u0 = g/l sin th0) the Jacobian is
    [[0, 1], [-g/l cos(th0), 0]]; the one-sample map's Jacobian is its ZOH discretisation."""
    g, l, th0 = 9.81, 0.5, 0.7
    plant = OdePlant.from_expressions(states={"th": "w", "w": "-g/l*sin(th) + u"}, inputs=["u"],
                                      outputs={"y": "th"}, parameters={"g": g, "l": l},
                                      initial_state={"th": th0}, dt=0.01, substeps=10)
    A, B, _, _ = plant.linearise(u=[g / l * math.sin(th0)])
    jacobian = np.array([[0.0, 1.0], [-g / l * math.cos(th0), 0.0]])
    ad, bd, *_ = scipy.signal.cont2discrete((jacobian, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]),
                                             np.array([[0.0]])), 0.01)
    np.testing.assert_allclose(A, ad, rtol=0, atol=1e-12)  # RK4 error (h |lambda|)^5/5! ~ 1e-14
    np.testing.assert_allclose(B, bd, rtol=0, atol=1e-12)
    # system is the linearisation at the initial state with zero input, which is not an
    # equilibrium here: the state moves within the sample, so its A differs (by ~2.7e-5).
    A0 = plant.system.A
    assert plant.system.dt == 0.01 and A0.shape == (2, 2) and 1e-6 < np.max(np.abs(A0 - ad)) < 1e-3


def test_cvodes_matches_rk4_and_the_closed_form():
    """x' = -x + u, u = 1: x(t) = 1 - exp(-t). CVODES at tolerance 1e-10 and RK4 agree with it."""
    rk4 = OdePlant.from_expressions(states={"x": "-x + u"}, inputs=["u"], outputs={"y": "x"}, dt=0.1, substeps=10)
    cvodes = rk4.with_integrator("cvodes", tolerance=1e-10)
    assert cvodes.symbolic == "MX" and "CVODES" in cvodes.description
    t = 0.1 * np.arange(50)
    exact = 1 - np.exp(-t)
    np.testing.assert_allclose(cvodes.simulate(np.ones(50))[:, 0], exact, rtol=0, atol=1e-8)
    np.testing.assert_allclose(rk4.simulate(np.ones(50))[:, 0], exact, rtol=0, atol=1e-8)
    # The linearisation through CVODES (AD of the integrator) is exp(-dt).
    A, B, _, _ = cvodes.linearise()
    assert abs(A[0, 0] - math.exp(-0.1)) < 1e-8 and abs(B[0, 0] - (1 - math.exp(-0.1))) < 1e-8


def test_cvodes_spec_in_a_feedback_loop_equals_rk4():
    text = ODE_SPEC.replace("substeps: 20", "integrator: cvodes\n  tolerance: 1.0e-9")
    cvodes_design, cvodes_history = run_spec(text)
    _, rk4_history = run_spec(ODE_SPEC)
    assert cvodes_design.loop.plant.integrator == "cvodes"
    np.testing.assert_allclose(cvodes_history.e, rk4_history.e, rtol=0, atol=1e-6)


def test_stiff_plant_needs_cvodes_or_substeps():
    """x' = -2000 (x - u): RK4 at h = 10 ms has h*lambda = -20, outside its stability region."""
    rk4 = OdePlant.from_expressions(states={"x": "-2000*(x - u)"}, inputs=["u"], outputs={"y": "x"},
                                    dt=0.01, substeps=1)
    with pytest.raises(Exception, match="non-finite"):
        rk4.simulate(np.ones(100))
    y = rk4.with_integrator("cvodes", tolerance=1e-8).simulate(np.ones(100))[:, 0]
    np.testing.assert_allclose(y[1:], 1 - np.exp(-2000 * 0.01 * np.arange(1, 100)), rtol=0, atol=1e-6)


def lti_loop(actuator: Actuator | None) -> TwoDofLoop:
    plant = from_transfer_function([1.0], [1.0, 1.0], dt=0.05, continuous=True, name="plant")
    feedback = from_transfer_function([5.0], [1.0], dt=0.05, continuous=False, name="feedback")
    return TwoDofLoop(plant=plant, feedback=feedback, actuator=actuator)


def reference_actuator_trial(lower, upper, rate, *, samples=200, dt=0.05):
    """The same loop simulated by a plain Python recursion (independent of CasADi)."""
    a = math.exp(-dt)  # ZOH of 1/(s + 1)
    b = 1 - a
    x, previous = 0.0, 0.0
    r = np.ones(samples)
    u_ff = 0.5 * np.sin(0.1 * np.arange(samples))
    y_out, applied_out = [], []
    for k in range(samples):
        y = x
        command = u_ff[k] + 5.0 * (r[k] - y)
        limited = command if rate is None else previous + np.clip(command - previous, -rate * dt, rate * dt)
        applied = np.clip(limited, -np.inf if lower is None else lower, np.inf if upper is None else upper)
        previous = limited
        x = a * x + b * applied
        y_out.append(y)
        applied_out.append(applied)
    return np.array(y_out), np.array(applied_out), u_ff, r


@pytest.mark.parametrize("lower, upper, rate", [(-1.0, 2.0, None), (None, None, 4.0), (-0.5, 1.5, 10.0)])
def test_actuator_equals_a_numpy_recursion(lower, upper, rate):
    loop = lti_loop(Actuator(lower=lower, upper=upper, rate=rate))
    y_ref, applied_ref, u_ff, r = reference_actuator_trial(lower, upper, rate)
    trial = loop.simulate(u_ff[:, None], r[:, None])
    np.testing.assert_allclose(trial.y[:, 0], y_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(trial.u_applied[:, 0], applied_ref, rtol=0, atol=1e-12)
    # The limits bind somewhere in this trial, so the test checks the non-linearity.
    unlimited = lti_loop(None).simulate(u_ff[:, None], r[:, None])
    assert np.max(np.abs(unlimited.u[:, 0] - applied_ref)) > 0.1
    if lower is not None:
        assert np.min(trial.u_applied) >= lower - 1e-12
    if rate is not None:
        assert np.max(np.abs(np.diff(trial.u_applied[:, 0]))) <= rate * 0.05 + 1e-12


def test_actuator_from_spec_with_ode_plant_and_learning_under_saturation():
    """A saturated input cannot be learned past its limit: the error floor is what the limit allows."""
    text = ODE_SPEC.replace("verify: {trials: 6}", "actuator: {lower: -0.4, upper: 1.4}\nverify: {trials: 6}")
    design, history = run_spec(text)
    assert design.loop.actuator is not None
    applied = np.stack([trial.u_applied for trial in history.trials])
    assert np.min(applied) >= -0.4 - 1e-12 and np.max(applied) <= 1.4 + 1e-12
    assert np.any(np.isclose(applied, 1.4))  # the upper limit is reached


@pytest.mark.parametrize("text, match", [
    (ODE_SPEC.replace("inputs: [u]", "inputs: [u, v]"), r"plant\.inputs: input 'v' is used in no"),
    (ODE_SPEC.replace('x2: "-a0*x1 - a1*x2 + u"', 'x2: "-a0*x1 - a1*x2 + u + __import__"'),
     r"plant\.states\.x2"),
    (ODE_SPEC.replace("outputs: {y: x1}", "outputs: {y: x7}"), r"plant\.outputs\.y: .*unknown name 'x7'"),
    (ODE_SPEC.replace('states: {x1: x2, x2: "-a0*x1 - a1*x2 + u"}', "states: [x1, x2]"),
     r"plant\.states: expected a mapping of names to expressions \(text\), one entry per state .*got \['x1', 'x2'\]"),
    (ODE_SPEC.replace("inputs: [u]", "inputs: []"), r"plant\.inputs: expected a list of names, e\.g\. \[u\], got \[\]"),
    (ODE_SPEC.replace("substeps: 20", "substeps: 20\n  method: zoh"), r"plant\.method: unknown key"),
    (ODE_SPEC.replace("substeps: 20", "integrator: euler"), r"plant\.integrator: expected one of 'rk4' or 'cvodes'"),
    (ODE_SPEC.replace("substeps: 20", "substeps: 20\n  domain: discrete\n  integrator: cvodes"),
     r"plant\.integrator: the cvodes integrator integrates continuous plants"),
    (ODE_SPEC.replace("verify: {trials: 6}", "actuator: {lower: 2, upper: 1}\nverify: {trials: 6}"),
     r"actuator: expected lower < upper"),
    (ODE_SPEC.replace("verify: {trials: 6}", "actuator: {lower: [0, 1, 2], upper: [3, 4]}\nverify: {trials: 6}"),
     r"actuator: expected lower and upper of the same length \(or one value\), got 3 and 2 values"),
    (ODE_SPEC.replace("verify: {trials: 6}", "actuator: {rate: -1}\nverify: {trials: 6}"),
     r"actuator\.rate: expected a positive rate limit"),
    (ODE_SPEC.replace("verify: {trials: 6}", "actuator: {lower: [0, 1]}\nverify: {trials: 6}"),
     r"actuator\.lower: expected 1 value \(the plant has one input\), got 2"),
    (ODE_SPEC.replace("verify: {trials: 6}", "actuator: {lowr: 0}\nverify: {trials: 6}"),
     r"actuator\.lowr: unknown key; did you mean 'lower'"),
    (ODE_SPEC.replace("verify: {trials: 6}", "uncertainty: {kind: multiplicative, sigma_m: 0.1}\nverify: {trials: 6}"),
     r"uncertainty: plant sets .* are sets of LTI plants"),
])
def test_spec_error_paths(text, match):
    with pytest.raises(SpecError, match=match):
        build(loads(text))


def test_actuator_dimension_check_and_feedthrough():
    with pytest.raises(DimensionError, match=r"actuator\.upper: expected 1 value \(the plant has one input\), got 2"):
        lti_loop(Actuator(upper=[1.0, 2.0]))
    plant = from_state_space([[-1.0]], [[1.0]], [[1.0]], [[0.5]], dt=0.1, continuous=True)
    with pytest.raises(SpecError, match=r"actuator: an actuator with limits needs a strictly proper plant"):
        TwoDofLoop(plant=plant, actuator=Actuator(upper=1.0))


def test_actuator_derivative_at_a_limit_is_one_inside_zero_outside():
    """A command exactly on a limit counts as inside (slope 1), beyond it the slope is 0.

    fmax/fmin give slope 1/2 at the tie, which halved the Jacobian of a trial starting at
    u = 0 on a lower limit of 0 (and made a full Newton step twice too long).
    """
    import casadi as ca

    actuator = Actuator(lower=0.0, upper=1.0, rate=10.0)
    command, previous = ca.SX.sym("c"), ca.SX.sym("p")
    applied, _ = actuator.apply(command, previous, 0.01)
    slope = ca.Function("slope", [command, previous], [ca.jacobian(applied, command)])
    # Rate step 10 * 0.01 = 0.1 around previous = 0.5: slope 1 inside, 0 when rate-limited.
    assert float(slope(0.55, 0.5)) == 1.0 and float(slope(0.7, 0.5)) == 0.0
    assert float(slope(0.0, 0.05)) == 1.0  # on the lower limit 0, within the rate step: inside
    assert float(slope(-0.01, 0.0)) == 0.0  # below the lower limit: saturated
    assert float(slope(1.0, 0.95)) == 1.0 and float(slope(1.01, 0.95)) == 0.0
