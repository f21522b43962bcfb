"""Gradient ILC (issue 13, item 3): G'e by adjoint simulation equals H'e, ||G|| equals the SVD, runs match
the dense iteration, steepest descent never increases the error, long trials never form H."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import optilc
from optilc.analysis.certificate import certify
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.laws import Gradient, law_class
from optilc.laws.gradient import frequency_norm, max_singular_value, window_operator
from optilc.models.lifted import LiftedSystem
from optilc.models.linear import from_state_space
from optilc.simulation.disturbances import Disturbances
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.spec import loads


@pytest.fixture(scope="module")
def mimo_loop():
    """2x2 plant with a direct term D (so h_0 != 0 and delay 0 has a non-zero diagonal) under a strictly proper
    coupled lag controller (an algebraic loop otherwise)."""
    plant = from_state_space([[0.5, 0.1], [0.15, 0.6]], [[0.8, 0.1], [0.05, 0.6]], [[1, 0], [0.2, 1]],
                             [[0.1, 0.0], [0.0, 0.05]], dt=0.5, continuous=False)
    feedback = from_state_space(0.5 * np.eye(2), np.eye(2), [[0.3, 0.05], [0.0, 0.2]], np.zeros((2, 2)), dt=0.5,
                                continuous=False, name="feedback")
    return TwoDofLoop(plant=plant, feedback=feedback)


def _loops(example_loop, mimo_loop):
    return {"siso": example_loop, "mimo": mimo_loop}


def _relative(a, b):
    return np.linalg.norm(np.ravel(a) - np.ravel(b)) / np.linalg.norm(np.ravel(b))


@pytest.mark.parametrize("which", ["siso", "mimo"])
@pytest.mark.parametrize("delay", [0, 1, 3])
def test_adjoint_simulation_equals_h_transpose(example_loop, mimo_loop, which, delay):
    """G'e by the reversed-time dual simulation equals H.T @ e (and G u equals H @ u) to 1e-12 relative."""
    loop = _loops(example_loop, mimo_loop)[which]
    problem = LearningProblem(loop=loop, samples=40)
    operator = window_operator(problem, delay)
    H = problem.lifted(delay).H
    n = 40 - delay
    rng = np.random.default_rng(delay)
    e = rng.standard_normal((n, loop.ny))
    u = rng.standard_normal((n, problem.nu))
    assert _relative(operator.adjoint(e), H.T @ e.reshape(-1)) < 1e-12
    assert _relative(operator.apply(u), H @ u.reshape(-1)) < 1e-12


@pytest.mark.parametrize("which", ["siso", "mimo"])
@pytest.mark.parametrize("samples", [8, 60])
def test_norm_estimate_equals_the_svd(example_loop, mimo_loop, which, samples):
    """Lanczos on H'H (N = 60) and the explicit normal matrix (N = 8 SISO) give numpy's ||H||_2 to 1e-6."""
    loop = _loops(example_loop, mimo_loop)[which]
    problem = LearningProblem(loop=loop, samples=samples)
    H = problem.lifted(1).H
    estimate = max_singular_value(window_operator(problem, 1))
    np.testing.assert_allclose(estimate, np.linalg.svd(H, compute_uv=False)[0], rtol=1e-6)
    # The peak gain bounds every window (finite section of the Laurent operator).
    assert frequency_norm(window_operator(problem, 1)) >= estimate * (1 - 1e-9)


def _bound(problem, delay=1):
    return 2.0 / np.linalg.norm(problem.lifted(delay).H, 2) ** 2


@pytest.mark.parametrize("fraction", [0.3, 0.9])
def test_fixed_run_equals_the_dense_iteration_and_decreases(example_loop, example_signals, fraction):
    """optilc.run with a fixed beta equals u <- u + beta H'e, e = e_0 - H u, trial by trial (1e-10), and the
    error norm decreases monotonically for beta inside (0, 2/||G||^2)."""
    _, reference, disturbance = example_signals
    problem = LearningProblem(loop=example_loop, samples=60)
    H, beta = problem.lifted(1).H, fraction * _bound(problem)
    history = optilc.run(example_loop, Gradient(beta=beta, delay=1), reference=reference, trials=10,
                         disturbances=Disturbances(output=disturbance))
    e0 = history.trials[0].e[1:, 0]
    u = np.zeros(59)
    for trial in history.trials:
        np.testing.assert_allclose(trial.u_ff[:59, 0], u, rtol=0, atol=1e-10 * max(1.0, np.abs(u).max()))
        np.testing.assert_allclose(trial.e[1:, 0], e0 - H @ u, rtol=0, atol=1e-10)
        u = u + beta * H.T @ (e0 - H @ u)
    norms = [np.linalg.norm(trial.e) for trial in history.trials]
    assert all(b < a for a, b in zip(norms, norms[1:]))


def test_beta_beyond_the_bound_is_refused_and_would_diverge(example_loop, example_signals):
    """beta = 1.01 * 2/||G||^2 is refused with the bound in the message; the dense iteration's ||I - beta HH'||
    is then above 1 (diverging direction), and just below the bound it is below 1."""
    _, reference, _ = example_signals
    problem = LearningProblem(loop=example_loop, samples=60)
    bound, H = _bound(problem), problem.lifted(1).H
    with pytest.raises(SpecError, match=rf"learning\.beta: expected 0 < beta < 2/\|\|G\|\|\^2 = {bound:.6g}"):
        optilc.run(example_loop, Gradient(beta=1.01 * bound), reference=reference, trials=1)
    with pytest.raises(SpecError, match="learning.beta"):
        Gradient(beta=1.01 * bound).linear_model(problem)
    assert np.linalg.norm(np.eye(59) - 1.01 * bound * H @ H.T, 2) > 1.0
    assert np.linalg.norm(np.eye(59) - 0.99 * bound * H @ H.T, 2) < 1.0
    Gradient(beta=0.99 * bound).init(problem)  # inside: accepted


def test_steepest_never_increases_and_beats_the_fixed_step(example_loop, example_signals):
    """Example 5.1 (ILC-NOTES 8): steepest descent's error norm never increases over 10 trials and ends below
    that of the fixed step beta = 1/||G||^2 (half the bound); beta_k is the closed form of the dense H."""
    _, reference, disturbance = example_signals
    disturbances = Disturbances(output=disturbance)
    problem = LearningProblem(loop=example_loop, samples=60)
    H = problem.lifted(1).H
    steepest = optilc.run(example_loop, Gradient(step="steepest"), reference=reference, trials=10,
                          disturbances=disturbances)
    fixed = optilc.run(example_loop, Gradient(beta=0.5 * _bound(problem)), reference=reference, trials=10,
                       disturbances=disturbances)
    norms = [np.linalg.norm(trial.e) for trial in steepest.trials]
    assert all(b <= a * (1 + 1e-12) for a, b in zip(norms, norms[1:]))
    assert norms[-1] < np.linalg.norm(fixed.trials[-1].e)
    for k in range(10):  # the step recorded for trial k+1 is ||H'e_k||^2 / ||H H'e_k||^2
        g = H.T @ steepest.trials[k].e[1:, 0]
        np.testing.assert_allclose(steepest.params[k + 1]["beta"], g @ g / np.sum((H @ g) ** 2), rtol=1e-10)
    assert steepest.params[0] == {"beta": None}


@pytest.mark.parametrize("step", ["fixed", "steepest"])
def test_a_long_window_never_forms_h(example_loop, monkeypatch, step):
    """N = 10^4: H is never formed (LiftedSystem.H raises) and peak traced memory stays far below 8 N^2 bytes."""
    samples = 10_000

    def refuse(self):
        raise AssertionError("the dense lifted H was formed")

    monkeypatch.setattr(LiftedSystem, "H", property(refuse))
    t = 1.5 * np.arange(samples)
    reference = np.sin(0.16 * t)[:, None]
    law = Gradient(step="steepest") if step == "steepest" else Gradient(beta=300.0)
    tracemalloc.start()
    try:
        history = optilc.run(example_loop, law, reference=reference, trials=2)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * samples**2 / 100  # 8 MB, a hundredth of one dense H
    norms = [np.linalg.norm(trial.e) for trial in history.trials]
    assert norms[2] < norms[1] < norms[0]
    with pytest.raises(SpecError, match="task.samples" if step == "fixed" else "learning.step"):
        law.linear_model(LearningProblem(loop=example_loop, samples=samples))


def test_long_window_fixed_step_is_checked_against_the_peak_gain(example_loop):
    """Above DENSE_LIMIT the fixed beta is refused against 2/||G||_inf^2 (the grid's peak gain)."""
    problem = LearningProblem(loop=example_loop, samples=2000)
    peak = frequency_norm(window_operator(problem, 1))
    with pytest.raises(SpecError, match=r"learning\.beta: .*\|\|G\|\|_inf"):
        Gradient(beta=2.0 / peak**2 * 1.001).init(problem)


def test_steepest_has_no_lifted_certificate(example_loop):
    with pytest.raises(SpecError, match=r"learning\.step: steepest-descent .* monotone-decrease"):
        Gradient(step="steepest").linear_model(LearningProblem(loop=example_loop, samples=60))


def test_linear_model_is_beta_h_transpose(example_loop):
    problem = LearningProblem(loop=example_loop, samples=60)
    model = Gradient(beta=100.0).linear_model(problem)
    np.testing.assert_allclose(model.A, 100.0 * problem.lifted(1).H.T, rtol=0, atol=0)
    assert model.Q is None


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"beta": -1.0}, r"learning\.beta: expected a positive number, got -1.0"),
    ({"beta": 0.0}, "learning.beta"),
    ({"beta": float("nan")}, "learning.beta"),
    ({"beta": True}, "learning.beta"),
    ({"beta": 1.0, "step": "steepest"}, r"learning\.beta: the steepest step computes"),
    ({"step": "newton"}, r"learning\.step: expected one of 'fixed', 'steepest', got 'newton'"),
    ({"delay": -1}, "learning.delay"),
])
def test_law_error_paths(kwargs, match):
    with pytest.raises(SpecError, match=match):
        Gradient(**kwargs)


SPEC = """
name: gradient-example-5-1
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task:
  samples: 60
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning:   LEARNING
verify:     {trials: 10}
"""


def test_spec_designs_end_to_end():
    """loads -> build -> certify -> run: the certificate's monotone rate is ||I - beta H H'||_2 < 1."""
    built = build(loads(SPEC.replace("LEARNING", "{law: gradient, beta: 300.0, step: fixed, delay: null}")))
    assert isinstance(built.law, Gradient) and law_class("gradient") is Gradient
    assert built.law.parameters() == {"beta": 300.0, "step": "fixed", "delay": None}
    certificate = certify(built.law, built.problem())
    H = built.problem().lifted(1).H
    np.testing.assert_allclose(certificate.convergence.max_singular_value,
                               np.linalg.norm(np.eye(59) - 300.0 * H @ H.T, 2), rtol=1e-9)
    assert certificate.convergence.max_singular_value < 1.0
    history = built.run()
    norms = [np.linalg.norm(trial.e) for trial in history.trials]
    assert len(norms) == 11 and all(b < a for a, b in zip(norms, norms[1:]))


def test_spec_defaults_and_steepest_through_the_api():
    built = build(loads(SPEC.replace("LEARNING", "{law: gradient}")))
    assert built.law.parameters() == {"beta": 0.5, "step": "fixed", "delay": None}
    steepest = build(loads(SPEC.replace("LEARNING", "{law: gradient, step: steepest}")))
    with pytest.raises(SpecError, match="learning.step"):
        steepest.law.linear_model(steepest.problem())  # not a linear map
    certificate = certify(steepest.law, steepest.problem())  # the monotone-decrease argument instead
    assert certificate.convergence.method == "monotone argument" and np.isnan(certificate.spectral_radius)
    norms = [np.linalg.norm(trial.e) for trial in steepest.run().trials]
    assert all(b <= a for a, b in zip(norms, norms[1:]))


@pytest.mark.parametrize(("learning", "match"), [
    ("{law: gradient, beta: -3}", "learning.beta"),
    ("{law: gradient, beta: 0}", "learning.beta"),
    ("{law: gradient, beta: 1.0, step: steepest}", "learning.beta"),
    ("{law: gradient, step: newton}", "learning.step"),
    ("{law: gradient, delay: -1}", "learning.delay"),
    ("{law: gradient, gain: 1.0}", "learning.gain"),
])
def test_spec_error_paths(learning, match):
    with pytest.raises(SpecError, match=match):
        build(loads(SPEC.replace("LEARNING", learning)))


def test_spec_beta_beyond_the_bound_is_refused_when_the_design_is_built():
    """2/||G||^2 = 548.901 on Example 5.1's 59-sample window (numpy's SVD, test above): 600 is refused."""
    with pytest.raises(SpecError, match=r"learning\.beta: expected 0 < beta < 2/\|\|G\|\|\^2 = 548\.9"):
        build(loads(SPEC.replace("LEARNING", "{law: gradient, beta: 600.0}")))


def test_a_steepest_descent_spec_designs_with_the_cli_and_its_certificate_is_the_monotone_argument(tmp_path):
    """optilc design of `step: steepest` (it exited 2 when the certificate asked for a lifted model)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    spec = tmp_path / "steepest.yaml"
    spec.write_text("name: steepest\nplant: {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}\n"
                    "feedback: {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}\n"
                    "task: {samples: 60, reference: 'sin(0.16*t) + square(0.2*t)'}\n"
                    "learning: {law: gradient, step: steepest}\nverify: {trials: 10}\n")
    optilc = str(Path(sys.executable).parent / "optilc")
    made = subprocess.run([optilc, "design", str(spec), "--out", str(tmp_path / "out")], capture_output=True,
                          text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    assert "the error 2-norm never increases on the design model" in made.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    norms = summary["verification"]["error_norm"]
    assert all(b <= a for a, b in zip(norms, norms[1:]))  # the argument, seen in the trials
    assert summary["design"]["certificate"]["spectral_radius"] is None  # not computed, said as such
    assert summary["review"]["verdict"] == "warn"
    assert summary["design"]["certificate"]["frequency_view"]["computed"] is False
