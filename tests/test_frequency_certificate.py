"""The frequency certificate of every LTI law and the long-trial certificates from the iteration operator.

References, all recomputed here in numpy, independently of the code under test:
- the dense lifted iteration matrix ``I - H A`` / ``Q (I - A H)`` of each law's ``linear_model`` (ILC-NOTES
  section 4): its 2-norm (``np.linalg.norm(M, 2)``) and eigenvalues are what the Lanczos operator path
  must reproduce on short windows (to 1e-8 relative);
- ``|Q(e^jw) (1 - L(e^jw) P(e^jw))|`` written out from the law's taps and gains and the Markov parameters
  ``P(e^jw) = sum_k h_{d+k} e^{-jwk}`` (ILC-NOTES section 10, the frequency-domain ILC theorem);
- the Toeplitz-section bound ``||T_n(m)||_2 <= sup_w |m(w)|`` (Boettcher & Silbermann, Introduction to
  Large Truncated Toeplitz Matrices, 1999, ch. 1), which holds for the causal laws; for the others the
  frequency value is the infinite-trial rate, above the dense norm here by the measured margins below.
"""

from __future__ import annotations

import tracemalloc

import control
import numpy as np
import pytest

import optilc
from optilc.analysis.frequency_view import frequency_view
from optilc.analysis.lifted_iteration import block_triangular_eigenvalues, convergence
from optilc.analysis.operator_certificate import iteration_operator, operator_convergence, operator_norm
from optilc.design.plant_sets import PlantSet
from optilc.laws.fir import FirLaw
from optilc.laws.gradient import Gradient
from optilc.models import lifted as lifted_model
from optilc.models.linear import LinearPlant
from optilc.simulation.loop import TwoDofLoop

H1 = 0.0535  # h_1 of Example 5.1's open-loop plant; the closed loop's first Markov parameter is the same


def laws(h: float) -> dict:
    """One law of each LTI kind (Example 5.1 loop), with gains well inside their ranges."""
    q = optilc.ZeroPhaseLowPass(cutoff=0.3)
    return {
        "p_type": optilc.PType(eta=0.5 / h),
        "previous_feedback": optilc.PreviousFeedback(gain=0.5),
        "q_filter": optilc.QFilter(q=q, gp=0.5 / h, gd=0.1 / h),
        "fir": FirLaw(taps=np.array([0.1, 0.3, 0.5 / h, 1.0]), taps_before=2),
        "fir_q": FirLaw(taps=np.array([0.3 / h, 1.0]), q=q),
        "gradient": Gradient(beta=0.5),
        "norm_optimal": optilc.NormOptimal(qe=1.0, s=0.01),
        "norm_optimal_r": optilc.NormOptimal(qe=1.0, s=0.01, r=0.001),
    }


LAWS = list(laws(H1))


def first_markov(problem) -> float:
    return float(problem.lifted(problem.relative_degree).first_markov[0, 0])


def dense_iteration(law, problem):
    linear = law.linear_model(problem)
    return convergence(linear.lifted, linear.A, Q=linear.Q)


# -- short windows: the operator path against the dense lifted matrices ------------------------------

@pytest.mark.parametrize("name", LAWS)
def test_the_operator_is_the_dense_iteration_matrix_and_lanczos_its_norm(example_loop, name):
    problem = optilc.LearningProblem(loop=example_loop, samples=80)
    law = laws(first_markov(problem))[name]
    dense = dense_iteration(law, problem)
    M = dense.iteration_matrix
    operator = iteration_operator(law, problem)
    assert operator.domain == dense.domain and operator.size == M.shape[0]
    columns = np.eye(operator.size)
    applied = np.array([operator.matvec(c) for c in columns]).T
    adjoint = np.array([operator.rmatvec(c) for c in columns]).T
    np.testing.assert_allclose(applied, M, rtol=0, atol=1e-12 * np.max(np.abs(M)))
    np.testing.assert_allclose(adjoint, M.T, rtol=0, atol=1e-12 * np.max(np.abs(M)))
    norm = operator_norm(operator)
    assert norm.method == "Lanczos (FFT products)"
    assert norm.value == pytest.approx(np.linalg.norm(M, 2), rel=1e-8)


@pytest.mark.parametrize("name", LAWS)
def test_eigenvalues_and_the_frequency_bound_against_the_dense_ones(example_loop, name):
    problem = optilc.LearningProblem(loop=example_loop, samples=80)
    law = laws(first_markov(problem))[name]
    dense = dense_iteration(law, problem)
    view = frequency_view(law, problem)
    result = operator_convergence(law, problem, frequency_bound=view.peak["design model"])
    M = dense.iteration_matrix
    if name in ("p_type", "previous_feedback"):  # block triangular: the diagonal block's eigenvalues, exactly
        np.testing.assert_allclose(np.sort_complex(result.eigenvalues),
                                   np.sort_complex(block_triangular_eigenvalues(M, 1)), rtol=0, atol=1e-12)
        assert result.spectral_radius == pytest.approx(dense.spectral_radius, rel=1e-12)
        assert result.frequency_bounds_norm is True
    elif name in ("gradient", "norm_optimal", "norm_optimal_r"):  # symmetric: the extremes, rho = ||M||_2
        values = np.linalg.eigvalsh(0.5 * (M + M.T))
        np.testing.assert_allclose(result.eigenvalues.real, [values[0], values[-1]], rtol=1e-8, atol=1e-10)
        assert result.spectral_radius == pytest.approx(dense.spectral_radius, rel=1e-8)
    elif np.isfinite(result.norm_bound):  # a zero-phase Q with causal factors: sup|Q| sup|1 - L P| bounds ||M||_2
        assert result.norm_bound >= np.linalg.norm(M, 2) * (1 - 1e-9) and "not computed" in result.eigenvalue_method
        assert result.spectral_radius_is_bound and result.spectral_radius == result.norm_bound < 1
        assert result.monotone and not result.norm_is_estimate and result.spectral_radius >= dense.spectral_radius
    else:  # neither: not computed, and said so; the Lanczos value approaches ||M||_2 from below and proves no bound
        assert name == "fir"  # look-ahead taps: no section, no bound
        assert not result.spectral_radius_is_bound and "not computed" in result.eigenvalue_method
        assert np.isnan(result.spectral_radius) and result.norm_is_estimate
        assert not result.asymptotic and not result.monotone
    sigma = np.linalg.norm(M, 2)
    assert result.max_singular_value == pytest.approx(sigma, rel=1e-8)
    # The frequency value lies above the window's norm: a theorem for the Toeplitz sections (p_type,
    # previous_feedback), measured here for the others (margins 1e-6 .. 2e-3 on this loop); tolerance 1e-9.
    assert result.frequency_bound >= sigma - 1e-9


@pytest.mark.parametrize("name", ["p_type", "q_filter", "norm_optimal_r"])
def test_the_frequency_bound_approaches_the_norm_as_the_trial_grows(example_loop, name):
    from optilc.analysis.lifted_iteration import expand_gain

    gaps = []
    for samples in (30, 90, 270):
        problem = optilc.LearningProblem(loop=example_loop, samples=samples)
        law = laws(first_markov(problem))[name]
        bound = frequency_view(law, problem).peak["design model"]
        linear = law.linear_model(problem)
        H = linear.lifted.H
        A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(1, 1))
        M = np.eye(H.shape[0]) - H @ A if linear.Q is None else linear.Q @ (np.eye(H.shape[0]) - A @ H)
        gaps.append(bound - np.linalg.norm(M, 2))
    assert gaps[0] > gaps[1] > gaps[2] > -1e-9 and gaps[2] < 1e-3


# -- the frequency certificate, written out independently -------------------------------------------

def independent_factor(name, law, problem, frequencies, markov=None):
    """``|Q (1 - L P)|`` (or ``|1 - P L|``) from the law's parameters and the Markov parameters, in plain numpy."""
    from scipy.signal import butter, freqz

    lifted = problem.lifted(problem.relative_degree)
    d, n = lifted.delay, lifted.samples
    taps = lifted.markov[d:d + n, 0, 0] if markov is None else markov[d:d + n]
    E = np.exp(-1j * np.outer(frequencies, np.arange(taps.size)))
    P = E @ taps
    Pd = E @ lifted.markov[d:d + n, 0, 0]
    z = np.exp(-1j * frequencies)
    Q = 1.0
    if name == "p_type":
        L = law.eta
    elif name == "previous_feedback":
        k = problem.feedback_markov(n + 1)[:, 0, 0]
        L = law.gain * (np.exp(-1j * np.outer(frequencies, np.arange(k.size))) @ k)  # shift = d: offset 0
    elif name == "q_filter":
        L = law.gp + law.gd - law.gd * z
        Q = np.abs(freqz(*butter(2, 0.3), worN=frequencies)[1]) ** 2
    elif name in ("fir", "fir_q"):
        L = sum(t * z ** k for t, k in zip(law.taps, law.offsets))
        if law.q is not None:
            Q = np.abs(freqz(*butter(2, 0.3), worN=frequencies)[1]) ** 2
    elif name == "gradient":
        L = 0.5 * np.conj(Pd)
    else:
        qe, s, r = law.qe, law.s, law.r
        W = qe * np.abs(Pd) ** 2 + s
        return np.abs((W - qe * np.conj(Pd) * P) / (W + r))
    return np.abs(Q * (1 - L * P))


@pytest.mark.parametrize("name", LAWS)
def test_the_frequency_certificate_is_the_symbol_written_out(example_loop, name):
    problem = optilc.LearningProblem(loop=example_loop, samples=300)
    law = laws(first_markov(problem))[name]
    view = frequency_view(law, problem)
    assert view.computed and view.source == "law parameters" and view.frequencies.size == 513
    expected = independent_factor(name, law, problem, view.frequencies)
    np.testing.assert_allclose(view.curves["design model"], expected, rtol=1e-9, atol=1e-12)
    assert view.peak["design model"] >= expected.max() - 1e-12  # the fine grid holds the plot grid
    assert view.summary()["peak"] == view.peak and view.summary()["contraction"]["design model"] is True
    assert ("caveat" in view.summary()) and ((view.caveat is not None) == name.startswith("norm_optimal"))


def scaled_loop(loop, factor: float):
    system = loop.plant.system
    return loop.with_plant(LinearPlant(control.ss(system.A, system.B, factor * system.C, factor * system.D,
                                                  system.dt), name="scaled", description=f"{factor:g} G"))


def test_drawn_and_covered_plants_appear_in_the_frequency_data(example_loop):
    problem = optilc.LearningProblem(loop=example_loop, samples=300)
    law = laws(first_markov(problem))["gradient"]
    drawn, covered = scaled_loop(example_loop, 1.15), scaled_loop(example_loop, 0.8)
    view = frequency_view(law, problem, plants=[drawn], covered=[covered])
    assert list(view.curves) == ["design model", "covered plant 1", "drawn plant 1"]
    assert view.models["drawn plant 1"] == "1.15 G" and view.models["design model"] == "design model"
    markov = optilc.LearningProblem(loop=drawn, samples=300).lifted(1).markov[:, 0, 0]
    expected = independent_factor("gradient", law, problem, view.frequencies, markov=markov)
    np.testing.assert_allclose(view.curves["drawn plant 1"], expected, rtol=1e-9, atol=1e-12)
    assert view.peak["drawn plant 1"] != view.peak["design model"]


def test_a_plant_set_on_a_long_window_is_certified_per_plant_by_the_operator(example_loop, monkeypatch):
    problem = optilc.LearningProblem(loop=example_loop, samples=80)
    law = laws(first_markov(problem))["q_filter"]
    plants = PlantSet(kind="vertices", description="0.8 G and 1.2 G", covered=(scaled_loop(example_loop, 0.8),
                      scaled_loop(example_loop, 1.2)), drawn=(), proof=True)
    dense = optilc.certify(law, problem, plant_set=plants)
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)
    long = optilc.certify(law, problem, plant_set=plants)
    assert long.convergence.method == "Lanczos (FFT products)" and long.plants == 3
    for (label, _, sigma), (_, _, exact) in zip(long.per_plant, dense.per_plant):
        assert sigma == pytest.approx(exact, rel=1e-8), label
    # q_filter's zero-phase iteration is bounded by sup|Q| sup|1 - L P| on every plant of the set (causal factors).
    assert long.robust is True and not long.convergence.norm_is_estimate and np.isfinite(long.convergence.frequency_bound)


# -- MIMO -----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mimo_loop():
    system = control.ss(np.array([[0.6, 0.1, 0.0], [0.0, 0.5, 0.2], [0.1, 0.0, 0.4]]),
                        np.array([[1.0, 0.2], [0.0, 1.0], [0.3, 0.1]]),
                        np.array([[1.0, 0.0, 0.5], [0.2, 1.0, 0.0]]), np.zeros((2, 2)), 1.0)
    return TwoDofLoop(plant=LinearPlant(system, name="mimo", description="3-state 2 x 2"))


@pytest.mark.parametrize("name", ["p_type", "gradient", "norm_optimal"])
def test_mimo_laws_get_the_largest_singular_value_per_frequency(mimo_loop, name):
    problem = optilc.LearningProblem(loop=mimo_loop, samples=60)
    h = problem.lifted(1).first_markov
    law = {"p_type": optilc.PType(eta=0.5 * np.linalg.inv(h)), "gradient": Gradient(beta=0.1),
           "norm_optimal": optilc.NormOptimal(qe=1.0, s=0.1, r=0.01)}[name]
    view = frequency_view(law, problem)
    assert view.computed and view.quantity.startswith("sigma_max")
    # sigma_max of the symbol, written out per frequency from the Markov blocks.
    w = view.frequencies
    blocks = problem.lifted(1).markov[1:60]
    P = np.einsum("fk,kij->fij", np.exp(-1j * np.outer(w, np.arange(59))), blocks)
    if name == "p_type":
        M = np.eye(2) - P @ law.eta
    elif name == "gradient":
        M = np.eye(2) - 0.1 * P @ np.conj(np.transpose(P, (0, 2, 1)))
    else:
        M = 0.1 * np.linalg.inv(np.einsum("fji,fjk->fik", np.conj(P), P) + 0.11 * np.eye(2))
    np.testing.assert_allclose(view.curves["design model"], np.linalg.svd(M, compute_uv=False)[:, 0], rtol=1e-9)
    dense = dense_iteration(law, problem)
    result = operator_convergence(law, problem, frequency_bound=view.peak["design model"])
    assert result.max_singular_value == pytest.approx(np.linalg.norm(dense.iteration_matrix, 2), rel=1e-8)
    assert result.frequency_bound >= result.max_singular_value - 1e-9
    if name == "p_type":
        np.testing.assert_allclose(np.sort_complex(result.eigenvalues[:2]),
                                   np.sort_complex(np.linalg.eigvals(np.eye(2) - h @ law.eta)), atol=1e-12)


# -- N = 10^4 without H, in O(N) memory ----------------------------------------------------------

@pytest.mark.parametrize("name", ["p_type", "q_filter", "fir", "gradient", "norm_optimal_r"])
def test_ten_thousand_samples_are_certified_without_the_lifted_matrix(example_loop, name, monkeypatch):
    from optilc.analysis import operator_certificate

    problem = optilc.LearningProblem(loop=example_loop, samples=10_000)
    law = laws(first_markov(problem))[name]

    def refused(self):
        raise AssertionError("the dense lifted H was formed")

    monkeypatch.setattr(lifted_model.LiftedSystem, "H", property(refused))
    # A short Lanczos budget keeps the test fast; the tolerance reported says what it reached.
    monkeypatch.setattr(operator_certificate, "STEPS", 150)
    monkeypatch.setattr(operator_certificate, "SOLVE_STEPS", 30)
    tracemalloc.start()
    try:
        certificate = optilc.certify(law, problem)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    c = certificate.convergence
    assert c.method == "Lanczos (FFT products)" and c.iteration_matrix is None and certificate.window == 9999
    assert peak < 20e6, f"peak traced memory {peak / 1e6:.1f} MB"
    assert 0 < c.max_singular_value < 1 and np.isfinite(c.frequency_bound)
    # The Ritz value is a lower bound; the frequency value lies above it (a bound for p_type).
    assert c.max_singular_value <= c.frequency_bound + 1e-9
    assert c.max_singular_value == pytest.approx(c.frequency_bound, rel=max(5 * c.norm_tolerance, 1e-6))
    assert "Lanczos" in certificate.statement and "Frequency certificate" in certificate.statement
    if name == "p_type":
        assert c.spectral_radius == pytest.approx(0.5, rel=1e-12) and c.eigenvalues.size == 9999


def test_model_inverse_uses_its_own_frequency_response_and_gets_the_condition_on_long_windows(example_loop,
                                                                                             monkeypatch):
    from optilc.laws.model_inverse import QTransfer, model_inverse

    problem = optilc.LearningProblem(loop=example_loop, samples=120)
    law = model_inverse(problem, alpha=0.5, q=QTransfer.butterworth(0.3))
    view = frequency_view(law, problem)
    assert view.computed and view.source == "law parameters" and view.domain == "input"
    # |Q (1 - alpha L P)| from the law's own frequency_response and q_response and the Markov parameters.
    lifted = problem.lifted(law.init(problem).delay)
    taps = lifted.markov[lifted.delay:lifted.delay + lifted.samples, 0, 0]
    w = view.frequencies
    P = np.exp(-1j * np.outer(w, np.arange(taps.size))) @ taps
    expected = np.abs(law.q_response(w) * (1 - law.frequency_response(w) * P))
    np.testing.assert_allclose(view.curves["design model"], expected, rtol=1e-9, atol=1e-12)
    dense = optilc.certify(law, problem)
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)
    long = optilc.certify(law, problem)
    assert long.convergence.method == "frequency condition"
    # The infinite-trial condition is kept as the frequency bound only: it proves nothing about this window.
    assert long.convergence.frequency_bound == pytest.approx(view.peak["design model"], rel=1e-12)
    assert np.isnan(long.spectral_radius) and np.isnan(long.max_singular_value)
    assert not long.convergence.asymptotic and not long.convergence.monotone
    assert "not a finite-N proof" in long.statement and np.isfinite(dense.max_singular_value)


def test_a_norm_bound_above_one_leaves_the_spectral_radius_not_computed(example_loop, monkeypatch):
    # Zero-phase Q with a large gain: ||Q (I - A H)||_2 > 1, so rho <= ||M||_2 proves nothing and rho is NaN.
    problem = optilc.LearningProblem(loop=example_loop, samples=80)
    law = optilc.QFilter(q=optilc.ZeroPhaseLowPass(cutoff=0.3), gp=2.5 / first_markov(problem))
    dense = dense_iteration(law, problem)
    monkeypatch.setattr(lifted_model, "DENSE_LIMIT", 20)
    certificate = optilc.certify(law, problem)
    c = certificate.convergence
    assert c.max_singular_value == pytest.approx(dense.max_singular_value, rel=1e-8) and c.max_singular_value > 1
    assert np.isnan(c.spectral_radius) and not c.spectral_radius_is_bound and not c.asymptotic
    assert "proves no bound" in c.eigenvalue_method and "not proven" in certificate.statement
