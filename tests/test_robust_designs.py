"""Robust designs end to end: plant sets, synthesised laws, certificates on every plant, noise."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import LearningProblem, certify, run, spec
from optilc.design.builder import build
from optilc.errors import SpecError
from tests.conftest import DESIGNS


@pytest.fixture(scope="module")
def robust_mimo():
    built = build(spec.load(DESIGNS / "robust_mimo_2x2.yaml"))
    problem = LearningProblem(loop=built.loop, samples=built.t.size)
    return built, problem, certify(built.law, problem, plant_set=built.plant_set)


def first_markov(loop, samples):
    return LearningProblem(loop=loop, samples=samples).lifted().first_markov


def test_robust_eta_rate_holds_on_every_vertex(robust_mimo):
    built, problem, certificate = robust_mimo
    eta = np.asarray(built.law.eta)
    rate = built.synthesis.rate
    assert certificate.plants == 1 + len(built.plant_set.covered) == 4
    assert certificate.robust is True
    # Recomputed in numpy: the per-sample block I - h_i eta of each vertex (the eigenvalues of
    # the block-triangular lifted iteration) has spectral radius <= the certified rate.
    for loop in (built.loop, *built.plant_set.covered):
        block = np.eye(2) - first_markov(loop, built.t.size) @ eta
        assert np.max(np.abs(np.linalg.eigvals(block))) <= rate + 1e-6
    assert certificate.spectral_radius <= rate + 1e-6


def test_first_sample_error_contracts_in_the_lyapunov_norm_on_drawn_plants(robust_mimo):
    # The LMI proves ||(I - h eta) x||_P <= rate ||x||_P for every h in the hull of the vertices.
    # e_k(d), the first learnable sample, obeys e_{k+1}(d) = (I - h eta) e_k(d) exactly, so its
    # P-norm must shrink by at least the rate every trial on every plant drawn from the hull.
    built, problem, _ = robust_mimo
    P = np.asarray(built.synthesis.certificate.lyapunov)
    rate = built.synthesis.rate
    d = problem.relative_degree
    for loop in built.plant_set.drawn[:4]:
        history = run(built.loop, built.law, reference=built.reference, trials=8, actual=loop)
        x = history.e[:, d, :]
        norms = np.sqrt(np.einsum("ki,ij,kj->k", x, P, x))
        assert np.all(norms[1:] <= rate * norms[:-1] * (1 + 1e-6) + 1e-12)


def test_target_law_with_multiplicative_set_meets_its_bound():
    text = (DESIGNS / "example_5_1.yaml").read_text().replace(
        "learning:   {law: p_type, eta: 9.2, delay: 1}",
        "learning:   {law: target, F: 0.5}\nuncertainty: {kind: multiplicative, sigma_m: 0.3, samples: 6, seed: 2}")
    built = build(spec.loads(text))
    result = built.synthesis
    # (5.24) with F = 0.5 I: |0.5| + 0.3 |1 - 0.5| = 0.65.
    assert result.bound == pytest.approx(0.65, abs=1e-12) and result.robust
    h = first_markov(built.loop, 60)
    np.testing.assert_allclose(np.eye(1) - h @ np.asarray(built.law.eta), 0.5 * np.eye(1), atol=1e-12)
    problem = LearningProblem(loop=built.loop, samples=60)
    certificate = certify(built.law, problem, plant_set=built.plant_set)
    # Covered vertices (1 -+ 0.3) G: |1 - (1 -+ 0.3) 0.5| = 0.65 and 0.35.
    assert certificate.spectral_radius == pytest.approx(0.65, rel=1e-9)
    for loop in built.plant_set.drawn:
        history = run(built.loop, built.law, reference=built.reference, trials=6, actual=loop,
                      disturbances=built.disturbances)
        first = np.abs(history.e[:, 1, 0])
        assert np.all(first[1:] <= 0.65 * first[:-1] * (1 + 1e-9))


def test_synthesised_lifted_matrix_is_monotone_on_both_vertices():
    text = """
name: lifted-two-vertices
plant: {kind: transfer_function, num: [0.5], den: [1, -0.8], dt: 1, domain: discrete}
task: {samples: 13, reference: "sin(0.4*t)"}
learning: {law: lifted, structure: banded, bandwidth: 3}
uncertainty:
  kind: vertices
  plants:
    - {kind: transfer_function, num: [0.35], den: [1, -0.8], domain: discrete}
    - {kind: transfer_function, num: [0.7], den: [1, -0.75], domain: discrete}
  samples: 3
verify: {trials: 8}
"""
    built = build(spec.loads(text))
    bound = built.synthesis.bound
    assert bound < 1
    A = np.asarray(built.law.A)
    assert np.allclose(np.triu(A, 4), 0) and np.allclose(np.tril(A, -4), 0)  # banded, bandwidth 3
    for loop in (built.loop, *built.plant_set.covered, *built.plant_set.drawn):
        H = LearningProblem(loop=loop, samples=13).lifted(1).H
        assert np.linalg.norm(np.eye(12) - H @ A, 2) <= bound + 1e-6  # hull: convex in H
        history = run(built.loop, built.law, reference=built.reference, trials=8, actual=loop)
        window = np.linalg.norm(history.e[:, 1:, 0], axis=1)
        assert np.all(window[1:] <= bound * window[:-1] * (1 + 1e-6))


def test_interval_set_grid_covers_the_corners():
    text = (DESIGNS / "example_5_1.yaml").read_text().replace(
        "num: [1.8]", 'num: ["gain"]').replace(
        "task:\n", "task:\n  variables: {gain: 1.8}\n").replace(
        "learning:   {law: p_type, eta: 9.2, delay: 1}",
        "learning:   {law: robust_eta}\nuncertainty: {kind: interval, parameters: {gain: [1.4, 2.2]}, grid: 3, samples: 2}")
    built = build(spec.loads(text))
    assert len(built.plant_set.covered) == 3
    h = [first_markov(loop, 60)[0, 0] for loop in built.plant_set.covered]
    np.testing.assert_allclose(np.array(h) / h[1], [1.4 / 1.8, 1.0, 2.2 / 1.8], rtol=1e-12)
    # SISO closed form of the robust gain over [a, b]: eta = 2 / (a + b), rate (b - a) / (b + a).
    a, b = min(h + [first_markov(built.loop, 60)[0, 0]]), max(h)
    np.testing.assert_allclose(np.asarray(built.law.eta).item(), 2 / (a + b), rtol=1e-4)
    assert built.synthesis.rate == pytest.approx((b - a) / (b + a), abs=1e-5)


def test_interval_parameter_must_be_a_task_variable():
    text = (DESIGNS / "example_5_1.yaml").read_text().replace(
        "learning:   {law: p_type, eta: 9.2, delay: 1}",
        "learning:   {law: robust_eta}\nuncertainty: {kind: interval, parameters: {gain: [1.4, 2.2]}}")
    with pytest.raises(SpecError, match=r"uncertainty\.parameters: expected task variables"):
        build(spec.loads(text))


def test_noise_study_matches_the_predicted_stationary_covariance():
    # ILC-NOTES section 5 with W = std^2 S_w S_w' (sensor noise through the sensitivity). Monte
    # Carlo: 120 seeded runs; the mean square over the stationary trials 15..25 estimates
    # trace(Sigma_e)/n with a relative standard error of about 1 % (6000+ correlated samples per
    # trial); 4 % tolerance. W = std^2 I instead would predict 11 % less: the test tells them apart.
    from optilc.studies.task_generalisation import noise_study

    built = build(spec.load(DESIGNS / "noise_study.yaml"))
    study = noise_study(built, runs=120)
    stationary = np.sqrt(np.mean(study.measured_rms_mean[15:] ** 2))
    assert stationary == pytest.approx(study.predicted_rms, rel=0.04)
    assert study.noise_free_rms[-1] < 1e-3 * study.predicted_rms


def test_vertices_cover_the_hull_only_without_feedback():
    # Open loop, H is linear in the plant's Markov parameters: the vertex certificate covers the
    # hull. In a loop, H = G/(1 + G K) is not affine in G, so covering the vertices is no proof.
    base = (DESIGNS / "example_5_1.yaml").read_text().replace(
        "learning:   {law: p_type, eta: 9.2, delay: 1}",
        "learning:   {law: robust_eta}\nuncertainty:\n  kind: vertices\n  plants:\n"
        "    - {kind: transfer_function, num: [1.5], den: {roots: [-1, -2, -9.5]}}\n"
        "    - {kind: transfer_function, num: [2.1], den: {roots: [-1, -2, -9.5]}}\n  samples: 2")
    in_loop = build(spec.loads(base))
    assert in_loop.plant_set.proof is False and "not affine" in in_loop.plant_set.description
    open_loop = build(spec.loads(base.replace("feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}\n", "")))
    assert open_loop.plant_set.proof is True


def test_target_law_needs_a_multiplicative_set():
    text = (DESIGNS / "robust_mimo_2x2.yaml").read_text().replace(
        "  law: robust_eta\n  objective: spectral_radius", "  law: target\n  F: 0.5")
    with pytest.raises(SpecError, match=r"uncertainty\.kind: the target law's bound \(5\.24\) is for an output-multiplicative set"):
        spec.loads(text)
