"""Norm-optimal ILC on long windows: the Riccati solve (optilc.laws.norm_optimal_riccati), no lifted H.

Identity: the structured step equals the dense closed form
``v = (qe H'H + (s + r) I)^{-1} (qe H' e - r u)`` (ILC-NOTES section 3) to 1e-9, for SISO and MIMO
maps, with and without feedthrough, for several assumed delays; the law above the dense limit
runs the same trials as the dense law below it.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import optilc
from optilc.errors import SpecError
from optilc.laws.norm_optimal_riccati import riccati_gains, riccati_step
from optilc.models import lifted as lifted_model
from optilc.models.lifted import markov_parameters, toeplitz_blocks


@pytest.mark.parametrize(("ny", "nu", "nx", "delay", "feedthrough"),
                         [(1, 1, 3, 1, False), (1, 1, 3, 0, True), (1, 1, 3, 2, False), (2, 2, 4, 1, False),
                          (2, 2, 4, 3, True), (2, 1, 3, 1, False)])
def test_the_riccati_step_equals_the_dense_closed_form(ny, nu, nx, delay, feedthrough):
    rng = np.random.default_rng(7 + nx + delay)
    random = control.drss(nx, ny, nu, dt=1.0)
    system = control.ss(0.9 * random.A, random.B, random.C, random.D if feedthrough else 0 * random.D, 1.0)
    samples, window = 60, 60 - delay
    H = toeplitz_blocks(markov_parameters(system, samples + 5), window, offset=delay)
    qe, s, r = 2.0, 0.3, 0.1
    e, u = rng.normal(size=(samples, ny)), rng.normal(size=(samples, nu))
    dense = np.linalg.solve(qe * H.T @ H + (s + r) * np.eye(window * nu),
                            qe * H.T @ e[delay:].reshape(-1) - r * u[:window].reshape(-1)).reshape(window, nu)
    step = riccati_step(riccati_gains(system, samples=samples, delay=delay, qe=qe, s=s, r=r), e, u)
    np.testing.assert_allclose(step, dense, rtol=0, atol=1e-9 * np.max(np.abs(dense)))


def test_the_law_above_the_dense_limit_runs_the_dense_laws_trials(example_loop, monkeypatch):
    t = 1.5 * np.arange(60)
    reference = np.sin(0.16 * t) + np.sign(np.sin(0.2 * t))
    law = optilc.NormOptimal(qe=1.0, s=0.05, r=0.01)
    dense = optilc.run(example_loop, law, reference=reference, trials=8)
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)  # the 59-sample window is now "long"
    structured = optilc.run(example_loop, law, reference=reference, trials=8)
    np.testing.assert_allclose(structured.u_ff, dense.u_ff, rtol=0, atol=1e-9 * np.max(np.abs(dense.u_ff)))
    certificate = optilc.certify(law, optilc.LearningProblem(loop=example_loop, samples=60))
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 1500)
    exact = optilc.certify(law, optilc.LearningProblem(loop=example_loop, samples=60))
    # Long path: Lanczos on the symmetric input iteration s (qe H'H + (s + r) I)^-1 applied by Riccati solves.
    assert certificate.convergence.method == "Lanczos (FFT products)"
    assert certificate.convergence.max_singular_value == pytest.approx(exact.max_singular_value, rel=1e-8)
    assert certificate.convergence.spectral_radius == pytest.approx(exact.spectral_radius, rel=1e-8)
    assert 0 < certificate.convergence.spectral_radius < 0.05 / 0.06  # s / (s + r)
    assert "s / (s + r)" in certificate.statement and "Riccati" in certificate.statement


def test_a_ten_thousand_sample_window_never_forms_the_lifted_matrix(monkeypatch):
    plant = optilc.LinearPlant(system=control.ss(control.c2d(control.tf([40], [1, 4, 40]), 0.02)))
    loop = optilc.TwoDofLoop(plant=plant)

    def refused(self):
        raise AssertionError("the dense lifted H was formed")

    monkeypatch.setattr(lifted_model.LiftedSystem, "H", property(refused))
    t = 0.02 * np.arange(10_000)
    history = optilc.run(loop, optilc.NormOptimal(qe=1.0, s=0.01), reference=np.sin(0.5 * t) * (1 - np.exp(-t)),
                         trials=3)
    assert history.error_norm[-1] < 0.05 * history.error_norm[0]
    assert np.all(np.diff(history.error_norm) <= 0)  # r = 0: the error 2-norm never increases on the model


def test_a_long_window_without_s_or_r_is_refused(monkeypatch, example_loop):
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)
    problem = optilc.LearningProblem(loop=example_loop, samples=60)
    with pytest.raises(SpecError, match="learning.s: norm-optimal learning on a long window .* needs s \\+ r > 0"):
        optilc.NormOptimal(qe=1.0).init(problem)


def test_the_long_window_rate_approaches_the_dense_spectral_radius(example_loop, monkeypatch):
    """The infinite-trial rate max_w s/(qe sigma_min(G)^2 + s + r) against s/(qe sigma_min(H)^2 + s + r) of a
    400-sample window (Example 5.1's loop: zeros at -0.306 and -0.002, well inside the unit circle, so the
    finite Toeplitz sigma_min approaches min_w |G|; Boettcher & Grudsky, Spectral Properties of Banded Toeplitz
    Matrices, 2005). Tolerance 2 %; measured 1.8e-6 relative here."""
    law = optilc.NormOptimal(qe=1.0, s=0.05, r=0.01)
    problem = optilc.LearningProblem(loop=example_loop, samples=400)
    sigma = np.linalg.svd(problem.lifted(1).H, compute_uv=False)
    dense_rate = 0.05 / (sigma[-1] ** 2 + 0.06)
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)
    certificate = optilc.certify(law, optilc.LearningProblem(loop=example_loop, samples=400))
    assert certificate.convergence.spectral_radius == pytest.approx(dense_rate, rel=0.02)


def test_a_long_constrained_design_is_certified_like_its_unconstrained_update(example_loop, monkeypatch):
    """validate accepted a long constrained spec that design then refused (issue 13, item 2): now both accept it."""
    from optilc.laws import ConstrainedNormOptimal

    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)
    law = ConstrainedNormOptimal(qe=1.0, s=0.05, r=0.01, u_ff_lower=-20.0, u_ff_upper=20.0)
    problem = optilc.LearningProblem(loop=example_loop, samples=60)
    constrained = optilc.certify(law, problem)
    unconstrained = optilc.certify(law.unconstrained, problem)
    assert constrained.law == "constrained"
    assert constrained.convergence.spectral_radius == unconstrained.convergence.spectral_radius
    assert "the bounds of the constrained QP are not covered" in constrained.statement
