"""CasADi 2DOF loop simulation against python-control's independent closed-loop responses."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest

from optilc import SpecError, TwoDofLoop, lift
from optilc.errors import DimensionError
from optilc.models.linear import from_state_space, from_transfer_function


def closed_loop_reference(loop, u_ff, r, v, d, n):
    """y and u_fb of u = u_ff + K (r - y - n), y = G (u + d) + v, by python-control (SISO)."""
    G, K = loop.plant.system, loop.feedback.system
    S = control.feedback(control.ss(1, 0, 0, 1, G.dt), K * G)  # 1 / (1 + K G) as state space
    T_u = control.feedback(G, K)  # G / (1 + K G): from u_ff and d to y
    T_r = control.feedback(G * K, 1)  # G K / (1 + G K): from r (and -n) to y
    t = np.arange(len(u_ff)) * G.dt
    y = (control.forced_response(T_u, t, u_ff + d).outputs
         + control.forced_response(T_r, t, r - n).outputs
         + control.forced_response(S, t, v).outputs)
    u_fb = control.forced_response(K, t, r - y - n).outputs
    return y, u_fb


def test_loop_simulation_equals_python_control_superposition(example_loop, example_signals):
    t, r, v = example_signals
    rng = np.random.default_rng(5)
    u_ff, d, n = (rng.standard_normal(60) for _ in range(3))
    trial = example_loop.simulate(u_ff[:, None], r, output_disturbance=v, input_disturbance=d[:, None],
                                  noise=0.1 * n[:, None])
    y_ref, u_fb_ref = closed_loop_reference(example_loop, u_ff, r[:, 0], v[:, 0], d, 0.1 * n)
    np.testing.assert_allclose(trial.y[:, 0], y_ref, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(trial.u_fb[:, 0], u_fb_ref, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(trial.e[:, 0], r[:, 0] - y_ref, atol=1e-11)
    np.testing.assert_allclose(trial.e_measured, trial.e - 0.1 * n[:, None], atol=1e-14)


def test_feedforward_response_equals_lifted_closed_loop(example_loop):
    # Identity: H u equals the simulated trial (u_ff -> y map of the closed loop, delay 1).
    u = np.random.default_rng(6).standard_normal(60)
    u[-1] = 0.0
    trial = example_loop.simulate(u[:, None], np.zeros((60, 1)))
    lifted = lift(example_loop.feedforward_system(), 59)
    np.testing.assert_allclose(trial.y[1:, 0], lifted.H @ u[:59], rtol=1e-9, atol=1e-12)
    assert trial.y[0, 0] == 0.0


def test_trial_is_one_compiled_casadi_function(example_loop):
    function = example_loop.trial_function(60)
    assert isinstance(function, ca.Function)
    assert function.n_in() == 2 and function.size_in(1) == (1 + 3 + 1, 60)
    assert example_loop.trial_function(60) is function  # cached per trial length


def test_open_loop_plant_with_feedthrough():
    # y(k) = 0.5 x(k) + 2 u(k), x(k+1) = 0.9 x(k) + u(k): Markov 2, 0.5, 0.45, ...
    plant = from_state_space([[0.9]], [[1.0]], [[0.5]], [[2.0]], dt=0.1, continuous=False)
    loop = TwoDofLoop(plant=plant)
    u = np.random.default_rng(7).standard_normal((25, 1))
    trial = loop.simulate(u, np.zeros((25, 1)))
    lifted = lift(plant.system, 25)
    assert lifted.relative_degree == 0
    np.testing.assert_allclose(trial.y[:, 0], lifted.H @ u[:, 0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(trial.u_fb, 0.0)


def test_algebraic_loop_is_refused():
    plant = from_state_space([[0.9]], [[1.0]], [[0.5]], [[2.0]], dt=0.1, continuous=False)
    gain = from_transfer_function([3.0], [1.0], dt=0.1, continuous=False, name="feedback")
    with pytest.raises(SpecError, match="feedback: plant and feedback both have direct feedthrough"):
        TwoDofLoop(plant=plant, feedback=gain)


def test_mismatched_sample_time_and_channels(example_plant):
    slow = from_transfer_function([1.0], [1.0, 0.0], dt=3.0, continuous=False, name="feedback")
    with pytest.raises(DimensionError, match="sample time"):
        TwoDofLoop(plant=example_plant, feedback=slow)
    two_inputs = from_state_space([[0.5]], [[1.0, 1.0]], [[1.0]], None, dt=1.5, continuous=False)
    with pytest.raises(DimensionError, match="feedback maps"):
        TwoDofLoop(plant=two_inputs, feedback=from_transfer_function([1.0], [1.0], dt=1.5, continuous=False))


def test_signal_shapes_are_checked(example_loop):
    with pytest.raises(DimensionError, match=r"u_ff: expected shape \(60, 1\)"):
        example_loop.simulate(np.zeros((59, 1)), np.zeros((60, 1)))


def test_prefilter_structure_needs_feedback(example_plant):
    # The pre-filter structure itself is tested in tests/test_prefilter.py.
    with pytest.raises(SpecError, match=r"^feedback: the pre-filter structure learns the set-point of a feedback loop"):
        TwoDofLoop(plant=example_plant, structure="prefilter")
