"""Parameterised feed-forward (ILC-NOTES 5.4.3, [SA] Example 5.2): law, analysis, studies, CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from optilc import LearningProblem, PType, assess, certify, run, spec
from optilc.analysis.certificate import parameter_iteration
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.laws.fit_bounds import FitBounds
from optilc.laws.parameterised import Parameterised
from optilc.models.basis import BasisContext, Constant, Exponential, PowerExponential
from optilc.studies.task_generalisation import generalisation
from tests.conftest import DESIGNS

N = 60
T = 1.5 * np.arange(N)
STEP_REFERENCE = (1 - np.exp(-0.3 * T))[:, None]  # Example 5.2


def example_law(regressors, *, bounds=None, eta=9.2):
    context = BasisContext(t=T, dt=1.5, reference=STEP_REFERENCE[:, 0], variables={})
    return Parameterised(target=PType(eta=eta, delay=1), regressors=tuple(regressors), context=context,
                         bounds=bounds)


THREE = (Exponential(0.3), Constant(), PowerExponential(1, 0.6))
TWO = (Exponential(0.3), Constant())


def test_update_is_the_least_squares_fit_of_the_p_type_target(example_loop):
    law = example_law(THREE)
    problem = LearningProblem(loop=example_loop, samples=N)
    workspace = law.init(problem)
    rng = np.random.default_rng(0)
    u, e = rng.standard_normal((N, 1)), rng.standard_normal((N, 1))
    target = u.copy()
    target[:-1] += 9.2 * e[1:]
    theta = np.linalg.lstsq(law.Psi, target[:, 0], rcond=None)[0]
    np.testing.assert_allclose(law.update(workspace, u, e)[:, 0], law.Psi @ theta, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(law.state(workspace)["theta"], theta, rtol=1e-10)


def test_parameter_iteration_matrix_is_I_minus_pinv_A_H_Psi(example_loop):
    # Closed form for the P-type target (A = eta I on the window, Q = I):
    # M = I - Psi^+ [eta H Psi_w ; 0] (ILC-NOTES section 3, last item).
    law = example_law(THREE)
    problem = LearningProblem(loop=example_loop, samples=N)
    H = problem.lifted(1).H
    Psi = law.Psi
    lifted_effect = np.vstack([9.2 * H @ Psi[:N - 1], np.zeros((1, 3))])
    expected = np.eye(3) - np.linalg.pinv(Psi) @ lifted_effect
    iteration = parameter_iteration(law, problem)
    np.testing.assert_allclose(iteration.convergence.iteration_matrix, expected, rtol=1e-9, atol=1e-12)
    assert iteration.basis_rank == 3


def test_simulation_follows_the_parameter_iteration_and_reaches_its_fixed_point(example_loop):
    law = example_law(THREE)
    problem = LearningProblem(loop=example_loop, samples=N)
    history = run(example_loop, law, reference=STEP_REFERENCE, trials=60)
    assessment = assess(history, law, problem)
    # Identity on the design model: simulated norms equal the lifted parameter iteration.
    assert assessment.prediction_deviation < 1e-10
    # After 60 trials (rho = 0.51) the error is at the predicted fixed point.
    np.testing.assert_allclose(history.error_norm[-1], assessment.limit_error_norm, rtol=1e-8)
    iteration = parameter_iteration(law, problem)
    e0 = history.trials[0].e[1:, 0]
    theta_star, _ = iteration.fixed_point(problem.lifted(1).H, law.Psi[:N - 1], e0)
    np.testing.assert_allclose(history.params[-1]["theta"], theta_star, rtol=1e-8)


def test_three_regressors_end_with_a_clearly_smaller_error_than_two(example_loop):
    # [SA] Example 5.2: quadratic error 0.004 with three regressors, 0.02 with two (ratio 5).
    final = {}
    for label, regressors in (("three", THREE), ("two", TWO)):
        history = run(example_loop, example_law(regressors), reference=STEP_REFERENCE, trials=20)
        final[label] = float(np.sum(history.e[-1] ** 2))
    ratio = final["two"] / final["three"]
    assert 4.0 < ratio < 7.0, final  # the book's ratio is 5 (0.02 / 0.004)


def test_bounds_on_u_ff_hold_in_every_trial_and_are_reported_active(example_loop):
    bounds = FitBounds(u_upper=2.5, u_lower=-2.5)
    law = example_law(THREE, bounds=bounds)
    unconstrained = run(example_loop, example_law(THREE), reference=STEP_REFERENCE, trials=10)
    assert np.max(np.abs(unconstrained.u_ff)) > 2.5  # the bound matters
    history = run(example_loop, law, reference=STEP_REFERENCE, trials=10)
    assert np.max(np.abs(history.u_ff)) <= 2.5 + 1e-7
    assert history.params[-1]["active"]["u_ff"] >= 1
    assert history.error_norm[-1] > unconstrained.error_norm[-1]


def test_rank_deficient_basis_is_reported(example_loop):
    law = example_law((Exponential(0.3), Constant(), Constant()))
    certificate = certify(law, LearningProblem(loop=example_loop, samples=N))
    iteration = certificate.parameter_iteration
    assert (iteration.basis_rank, iteration.basis_columns) == (2, 3)
    assert iteration.basis_condition_number == float("inf")


def test_reference_built_feed_forward_scales_with_the_reference():
    # Linear loop, zero initial state, regressors built from r only (no constant): the error of
    # the learned feed-forward on s r is exactly s times the error on r (superposition).
    text = (DESIGNS / "mass_scheduled_feedforward.yaml").read_text()
    text = text.replace("    - {kind: constant}\n", "").replace("trials: 15", "trials: 4")
    loaded = spec.loads(text, source_path=str(DESIGNS / "x.yaml"))
    built = build(loaded)
    history = run(built.loop, built.law, reference=built.reference, trials=4)
    theta = history.params[-1]["theta"]
    (half, double) = generalisation(loaded, theta, scales=(0.5, 2.0))
    at_one = np.linalg.norm(history.trials[-1].e)
    np.testing.assert_allclose([half.error_norm, double.error_norm], [0.5 * at_one, 2.0 * at_one], rtol=1e-9)


def test_mass_scheduled_feed_forward_carries_over_to_a_heavier_payload():
    loaded = spec.load(DESIGNS / "mass_scheduled_feedforward.yaml")
    built = build(loaded)
    history = run(built.loop, built.law, reference=built.reference, trials=loaded.verify.trials)
    theta = history.params[-1]["theta"]
    # theta_1 multiplies m r'': it identifies the scheduled mass coefficient (m = 1 kg -> ~1).
    assert theta[0] == pytest.approx(1.0, abs=0.05)
    (heavier,) = generalisation(loaded, theta, variables={"mass": 2.0})
    assert heavier.error_norm < 0.05 * heavier.baseline_error_norm


@pytest.mark.parametrize("edit, match", [
    (("{kind: constant}", "{kind: konstant}"), r"learning\.basis\[1\]\.kind: expected one of .*did you mean 'constant'"),
    (("target: {law: p_type, eta: 9.2, delay: 1}", "target: {law: parameterised}"), r"learning\.target\.law: expected one of"),
    (("{kind: exponential, rate: 0.3}", "{kind: exponential, rate: 0.3, scale_by: mass}"),
     r"learning\.basis\[0\]: .*mass"),
    (("generalisation: {scales: [0.5, 2.0]}", "generalisation: {scales: [0.5, 2.0], variables: {mass: 2}}"),
     r"verify\.generalisation\.variables: expected variables declared in task\.variables"),
])
def test_spec_errors_name_their_path(edit, match):
    text = (DESIGNS / "example_5_2.yaml").read_text().replace(*edit)
    with pytest.raises(SpecError, match=match):
        build(spec.loads(text))


def test_generalisation_needs_the_parameterised_law():
    text = (DESIGNS / "example_5_1.yaml").read_text().replace("verify:     {trials: 20,",
                                                               "verify:     {generalisation: {scales: [2]}, trials: 20,")
    with pytest.raises(SpecError, match=r"verify\.generalisation: .*needs learning\.law: parameterised"):
        spec.loads(text)


@pytest.mark.parametrize("name", ["example_5_2", "example_5_2_two_regressors"])
def test_cli_designs_example_5_2(tmp_path, name):
    out = tmp_path / name
    result = subprocess.run([sys.executable, "-m", "optilc.cli", "design", str(DESIGNS / f"{name}.yaml"),
                             "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "Polishing" not in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    final = summary["verification"]["final_error"]
    assert final["norm"] == pytest.approx(summary["verification"]["error_norm"][-1], rel=1e-12)
    assert final["sum_of_squares"] == pytest.approx(final["norm"] ** 2, rel=1e-12)
    published = summary["verification"]["published"]
    assert published["source"] == "[SA] Example 5.2"
    assert summary["design"]["parameterised"]["basis_rank"] == (3 if name == "example_5_2" else 2)
    html = (out / "report.html").read_text()
    assert "Parameterised feed-forward" in html and "sum of squares" in html
