"""Model-free gradient ILC (issue 13, item 3): G'e measured by a probe experiment, never simulated.

Identities: on an LTI loop without noise the measured gradient is H'e exactly (H' = J H J for a
SISO Toeplitz H), so the model-free run equals the model-based one; on a mismatched plant it
learns with that plant's H (the point of measuring); with noise the update differs from the
noise-free gradient by exactly the reversed difference of the two trials' noise over the probe
gain.
"""

from __future__ import annotations

import numpy as np
import pytest

import optilc
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.laws import Gradient
from optilc.models.linear import from_state_space
from optilc.simulation.disturbances import Disturbances
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.spec import loads

#: 2/||G||^2 on Example 5.1's 59-sample window is 548.901 (tests/test_gradient_law.py); 300 is inside.
BETA = 300.0


@pytest.fixture(scope="module")
def mismatched_loop(example_feedback):
    """Example 5.1's loop with the plant 1.8 / ((s+1)(s+2)(s+9.5)) replaced by 2.1 / ((s+0.85)(s+2)(s+9.5))."""
    from optilc.models.linear import from_transfer_function

    plant = from_transfer_function([2.1], np.poly([-0.85, -2.0, -9.5]), dt=1.5, continuous=True)
    return TwoDofLoop(plant=plant, feedback=example_feedback)


def _dense_run(H, beta, e0, trials):
    """u <- u + beta H'e, e = e0 - H u: the window inputs of every trial."""
    u, inputs = np.zeros(H.shape[1]), []
    for _ in range(trials + 1):
        inputs.append(u.copy())
        u = u + beta * H.T @ (e0 - H @ u)
    return inputs


@pytest.mark.parametrize("probe_gain", [1.0, 0.05])
def test_model_free_equals_the_model_based_law_on_the_design_model(example_loop, example_signals, probe_gain):
    """Noise-free LTI loop with a repetitive disturbance: every trial's input and error equal the
    adjoint-simulation law's to 1e-10 (the disturbance and the reference cancel in the difference),
    and one probe experiment per update is counted in the History."""
    _, reference, disturbance = example_signals
    disturbances = Disturbances(output=disturbance)
    model_based = optilc.run(example_loop, Gradient(beta=BETA, delay=1), reference=reference, trials=8,
                             disturbances=disturbances)
    model_free = optilc.run(example_loop, Gradient(beta=BETA, delay=1, model_free=True, probe_gain=probe_gain),
                            reference=reference, trials=8, disturbances=disturbances)
    for a, b in zip(model_based.trials, model_free.trials):
        np.testing.assert_allclose(b.u_ff, a.u_ff, rtol=0, atol=1e-10 * max(1.0, np.abs(a.u_ff).max()))
        np.testing.assert_allclose(b.e, a.e, rtol=0, atol=1e-10)
    assert model_based.probes == () and model_based.experiments == 9
    assert [len(p) for p in model_free.probes] == [1] * 8 and model_free.experiments == 17
    first = model_free.probes[0][0]  # u_0 + c J e_0 on the window: u_0 = 0
    e0 = model_free.trials[0].e_measured[1:, 0]
    np.testing.assert_allclose(first.u_ff[:59, 0], probe_gain * e0[::-1], rtol=0, atol=1e-15)


def test_model_free_learns_with_the_real_plant(example_loop, mismatched_loop, example_signals):
    """On a mismatched plant the model-free law is u <- u + beta H_a'e (H_a the actual plant's window
    matrix, dense check to 1e-9), while the model-based law keeps the design model's H."""
    _, reference, _ = example_signals
    H_actual = LearningProblem(loop=mismatched_loop, samples=60).lifted(1).H
    history = optilc.run(example_loop, Gradient(beta=BETA, delay=1, model_free=True), reference=reference,
                         trials=6, actual=mismatched_loop)
    e0 = history.trials[0].e[1:, 0]
    for trial, expected in zip(history.trials, _dense_run(H_actual, BETA, e0, 6)):
        np.testing.assert_allclose(trial.u_ff[:59, 0], expected, rtol=0, atol=1e-9 * max(1.0, np.abs(expected).max()))
    model_based = optilc.run(example_loop, Gradient(beta=BETA, delay=1), reference=reference, trials=6,
                             actual=mismatched_loop)
    assert np.abs(model_based.trials[2].u_ff - history.trials[2].u_ff).max() > 1e-3  # a different law there


def test_noise_enters_the_measured_gradient_as_the_reversed_noise_difference(example_plant, example_signals):
    """Open loop (no feedback, so the noise does not circulate), measurement noise std 0.01, seed 4:
    u_{k+1} - u_k = beta (H'e_k - J (n_p - n_k) / c) on the window, where n = e_measured - e of trial k
    and of its probe, to 1e-10."""
    _, reference, _ = example_signals
    loop = TwoDofLoop(plant=example_plant)
    H = LearningProblem(loop=loop, samples=60).lifted(1).H
    gain, beta = 0.5, 1.0 / np.linalg.norm(H, 2) ** 2
    history = optilc.run(loop, Gradient(beta=beta, delay=1, model_free=True, probe_gain=gain),
                         reference=reference, trials=4, disturbances=Disturbances(noise_std=0.01, seed=4))
    for k in range(4):
        trial, probe = history.trials[k], history.probes[k][0]
        noise_trial = (trial.e_measured - trial.e)[1:, 0]
        noise_probe = (probe.e_measured - probe.e)[1:, 0]
        step = history.trials[k + 1].u_ff[:59, 0] - trial.u_ff[:59, 0]
        expected = beta * (H.T @ trial.e_measured[1:, 0] - (noise_probe - noise_trial)[::-1] / gain)
        np.testing.assert_allclose(step, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
        assert np.abs(noise_probe - noise_trial).max() > 1e-3  # the noise is there


def test_model_free_steepest_runs_two_probes_and_equals_the_model_based_steepest(example_loop, example_signals):
    _, reference, disturbance = example_signals
    disturbances = Disturbances(output=disturbance)
    model_based = optilc.run(example_loop, Gradient(step="steepest", delay=1), reference=reference, trials=6,
                             disturbances=disturbances)
    model_free = optilc.run(example_loop, Gradient(step="steepest", delay=1, model_free=True), reference=reference,
                            trials=6, disturbances=disturbances)
    for a, b in zip(model_based.params[1:], model_free.params[1:]):
        np.testing.assert_allclose(b["beta"], a["beta"], rtol=1e-9)
    np.testing.assert_allclose(model_free.error_norm, model_based.error_norm, rtol=1e-9)
    assert [len(p) for p in model_free.probes] == [2] * 6 and model_free.experiments == 7 + 12


def test_model_free_refusals(example_loop, example_signals):
    _, reference, _ = example_signals
    plant = from_state_space([[0.5, 0.1], [0.15, 0.6]], [[0.8, 0.1], [0.05, 0.6]], [[1, 0], [0.2, 1]],
                             np.zeros((2, 2)), dt=0.5, continuous=False)
    mimo = TwoDofLoop(plant=plant)
    with pytest.raises(SpecError, match="learning.model_free: model-free gradient learning .* SISO loops only"):
        optilc.run(mimo, Gradient(beta=0.1, model_free=True), reference=np.zeros((20, 2)), trials=1)
    law = Gradient(beta=BETA, delay=1, model_free=True)
    problem = LearningProblem(loop=example_loop, samples=60, reference=reference)
    workspace = law.init(problem)
    with pytest.raises(SpecError, match="learning.model_free: .*cannot run one"):
        law.update(workspace, np.zeros((60, 1)), reference)
    with pytest.raises(SpecError, match="learning.probe_gain: expected a positive number"):
        Gradient(model_free=True, probe_gain=0.0)
    with pytest.raises(SpecError, match="learning.model_free: expected true or false"):
        Gradient(model_free="yes")


def test_model_free_converges_where_the_model_is_wrong_in_phase(example_loop, example_feedback, example_signals):
    """docs/spec.md's example: the actual plant has a zero at s = 1 the model lacks; beta = 100 < 2/||H_a||^2 =
    204.4: the model-free error norm decreases monotonically over 20 trials to 0.876, the model-based one
    grows to 79.6 (figures of this run, to 1e-3)."""
    from optilc.models.linear import from_transfer_function

    plant = from_transfer_function([-1.8, 1.8], np.poly([-1.0, -2.0, -9.5]), dt=1.5, continuous=True)
    actual = TwoDofLoop(plant=plant, feedback=example_feedback)
    H_actual = LearningProblem(loop=actual, samples=60).lifted(1).H
    np.testing.assert_allclose(2 / np.linalg.norm(H_actual, 2) ** 2, 204.4, atol=0.05)
    reference = np.sin(0.16 * 1.5 * np.arange(60)) + np.sign(np.sin(0.2 * 1.5 * np.arange(60)))
    free = optilc.run(example_loop, Gradient(beta=100.0, model_free=True), reference=reference, trials=20,
                      actual=actual).error_norm
    based = optilc.run(example_loop, Gradient(beta=100.0), reference=reference, trials=20, actual=actual).error_norm
    assert np.all(np.diff(free) < 0)
    np.testing.assert_allclose([free[-1], based[-1]], [0.876, 79.6], rtol=1e-3)


SPEC = """
name: model_free_gradient
plant: {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback: {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task: {samples: 60, reference: 'sin(0.16*t) + square(0.2*t)'}
learning: LEARNING
verify: {trials: 6}
"""


def test_spec_builds_the_model_free_law_and_the_artifact_refuses_learn(tmp_path):
    built = build(loads(SPEC.replace("LEARNING", "{law: gradient, beta: 300, model_free: true, probe_gain: 0.5}")))
    assert built.law.parameters() == {"beta": 300.0, "step": "fixed", "delay": None, "model_free": True,
                                      "probe_gain": 0.5}
    history = built.run()
    assert history.experiments == 13
    from optilc.machine.artifact import _learn_support

    assert "probe experiment" in _learn_support(built.law)
    for bad, match in (("{law: gradient, model_free: 2}", "learning.model_free"),
                       ("{law: gradient, probe_gain: -1}", "learning.probe_gain")):
        with pytest.raises(SpecError, match=match):
            build(loads(SPEC.replace("LEARNING", bad)))
