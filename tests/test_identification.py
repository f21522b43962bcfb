"""estimate_markov(): delay and Markov parameters from one trial, against known systems."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import norm

from optilc.analysis.markov_estimation import convolution_regressor, estimate_markov
from optilc.errors import DimensionError, SpecError
from tests.conftest import zoh_markov

# ILC-NOTES section 2: tiny first Markov parameters that noise can hide; true relative degree 1.
HIDDEN = np.array([0.0, 1e-4, 3e-4, 0.05, 0.03, 0.01, 0.004, 0.001])


def simulate(h, u):
    """Independent FIR simulation from rest, y(t) = sum_k h_k u(t-k) (scipy lfilter)."""
    return lfilter(h, [1.0], u)


def test_regressor_times_h_equals_convolution():
    rng = np.random.default_rng(0)
    u = rng.standard_normal(50)
    h = rng.standard_normal(7)
    T = convolution_regressor(u[:, None], 7)
    np.testing.assert_allclose(T @ h, simulate(h, u), rtol=1e-12, atol=1e-14)
    assert np.allclose(np.triu(T[:7], 1), 0.0)  # lower triangular Toeplitz from rest


def test_noise_free_fir_with_two_sample_delay_is_recovered_exactly():
    h = np.array([0.0, 0.0, 0.7, -0.4, 0.25, 0.1, -0.05])
    u = np.random.default_rng(1).standard_normal(80)
    est = estimate_markov(u, simulate(h, u), parameters=10)
    np.testing.assert_allclose(est.markov[:, 0, 0], np.r_[h, 0, 0, 0], rtol=1e-9, atol=1e-13)
    assert est.delay == 2
    assert est.noise_std_estimated and est.noise_std[0] < 1e-13
    assert est.significant[:, 0, 0].tolist() == [False, False] + [True] * 5 + [False] * 3
    assert "delay 2" in est.statement


def test_noise_free_example_5_1_plant_markov_recovered():
    # [SA] Example 5.1 plant 1.8/((s+1)(s+2)(s+9.5)), ZOH at 1.5 s (scipy cont2discrete). Its
    # impulse response decays like exp(-1.5)^k, so 30 parameters truncate it below 1e-19.
    h = zoh_markov([1.8], np.poly([-1, -2, -9.5]), 1.5, 120)
    u = np.random.default_rng(2).standard_normal(120)
    y = simulate(h, u)  # the full (untruncated) response over the trial
    est = estimate_markov(u, y, parameters=30)
    np.testing.assert_allclose(est.markov[:, 0, 0], h[:30], rtol=1e-9, atol=1e-14)
    assert est.delay == 1  # strictly proper after ZOH: h_0 = 0
    np.testing.assert_allclose(est.first_markov[0, 0], 0.0535, atol=5e-5)  # book value


def test_noisy_estimate_within_standard_errors_and_delay_right():
    h = np.array([0.0, 0.0, 0.7, -0.4, 0.25, 0.1, -0.05, 0.0])
    rng = np.random.default_rng(3)
    u = rng.standard_normal(400)
    y = simulate(h, u) + 0.05 * rng.standard_normal(400)
    est = estimate_markov(u, y, parameters=8)
    z_scores = (est.markov[:, 0, 0] - h) / est.standard_errors[:, 0, 0]
    assert np.all(np.abs(z_scores) < 4.0)
    assert est.delay == 2
    np.testing.assert_allclose(est.noise_std[0], 0.05, rtol=0.1)
    # The covariance is sigma^2 (T'T)^-1, recomputed independently.
    T = convolution_regressor(u[:, None], 8)
    np.testing.assert_allclose(est.covariance, est.noise_std[0] ** 2 * np.linalg.inv(T.T @ T),
                               rtol=1e-8)
    np.testing.assert_allclose(est.standard_errors[:, 0, 0], np.sqrt(np.diag(est.covariance)),
                               rtol=1e-12)
    assert est.condition_number == pytest.approx(np.linalg.cond(T), rel=1e-9)


@pytest.mark.parametrize(("noise", "expected_delay"), [(1e-2, 3), (1e-6, 1)])
def test_noise_hides_tiny_first_markov_parameters(noise, expected_delay):
    # ILC-NOTES section 2 / [SA]: with large noise h_1 = 1e-4 and h_2 = 3e-4 lie below the
    # threshold (se ~ 7e-4 for N = 200), so the estimated delay is the first *significant*
    # index 3; with small noise (se ~ 7e-8) the true relative degree 1 shows.
    rng = np.random.default_rng(4)
    u = rng.standard_normal(200)
    y = simulate(HIDDEN, u) + noise * rng.standard_normal(200)
    est = estimate_markov(u, y, parameters=10, confidence=0.99)
    assert est.delay == expected_delay
    assert not est.significant[:expected_delay].any()
    assert est.z == pytest.approx(norm.ppf(0.995))
    if expected_delay == 3:
        assert "h_0 .. h_2 are within the noise" in est.statement


def test_given_noise_std_is_used_and_flagged():
    rng = np.random.default_rng(5)
    u = rng.standard_normal(200)
    y = simulate(HIDDEN, u) + 1e-2 * rng.standard_normal(200)
    est = estimate_markov(u, y, parameters=10, noise_std=1e-2)
    assert not est.noise_std_estimated
    T = convolution_regressor(u[:, None], 10)
    np.testing.assert_allclose(est.standard_errors[:, 0, 0],
                               1e-2 * np.sqrt(np.diag(np.linalg.inv(T.T @ T))), rtol=1e-9)
    np.testing.assert_allclose(est.threshold[:, 0, 0], norm.ppf(0.995) * est.standard_errors[:, 0, 0],
                               rtol=1e-12)
    assert "given" in est.statement


def test_monte_carlo_standard_error_matches_empirical_spread():
    # Monte Carlo, seed 6, 300 trials with a fixed input and fresh noise: the spread of the h_1
    # estimate equals the reported (residual-based) standard error; sampling error of a standard
    # deviation from 300 draws is about 1/sqrt(600) = 4 %, tolerance 15 %.
    rng = np.random.default_rng(6)
    h = np.array([0.0, 0.5, 0.3, -0.1, 0.05])
    u = rng.standard_normal(100)
    clean = simulate(h, u)
    estimates, errors, covered = [], [], 0
    for _ in range(300):
        est = estimate_markov(u, clean + 0.1 * rng.standard_normal(100), parameters=6,
                              confidence=0.95)
        estimates.append(est.markov[1, 0, 0])
        errors.append(est.standard_errors[1, 0, 0])
        covered += abs(est.markov[1, 0, 0] - h[1]) <= est.z * est.standard_errors[1, 0, 0]
    np.testing.assert_allclose(np.std(estimates, ddof=1), np.mean(errors), rtol=0.15)
    np.testing.assert_allclose(np.mean(estimates), h[1], atol=3 * np.mean(errors) / np.sqrt(300))
    assert 0.91 <= covered / 300 <= 0.99  # nominal 95 % coverage, binomial sd 1.3 %


def test_mimo_noise_free_recovery_and_layout():
    rng = np.random.default_rng(7)
    h = np.zeros((6, 2, 2))
    h[1] = [[0.0, 0.4], [0.0, 0.0]]
    h[2:] = rng.standard_normal((4, 2, 2))
    u = rng.standard_normal((150, 2))
    y = np.stack([sum(simulate(h[:, o, i], u[:, i]) for i in range(2)) for o in range(2)], axis=1)
    est = estimate_markov(u, y, parameters=8)
    np.testing.assert_allclose(est.markov[:6], h, rtol=1e-9, atol=1e-13)
    assert est.markov.shape == (8, 2, 2) and est.covariance.shape == (32, 32)
    assert est.delay == 1


def test_mimo_covariance_is_independent_per_output():
    rng = np.random.default_rng(8)
    u = rng.standard_normal((300, 2))
    h = rng.standard_normal((4, 2, 2))
    y = np.stack([sum(simulate(h[:, o, i], u[:, i]) for i in range(2)) for o in range(2)], axis=1)
    y += rng.standard_normal((300, 2)) * [0.01, 0.1]
    est = estimate_markov(u, y, parameters=4, noise_std=[0.01, 0.1])
    T = convolution_regressor(u, 4)
    gram_inv = np.linalg.inv(T.T @ T)  # order (lag, input)
    var = np.diag(est.covariance).reshape(4, 2, 2)  # order (lag, output, input)
    for o, s in enumerate([0.01, 0.1]):
        np.testing.assert_allclose(var[:, o, :].ravel(), s**2 * np.diag(gram_inv), rtol=1e-9)
    np.testing.assert_allclose(est.standard_errors, np.sqrt(var), rtol=1e-12)


# --- error paths -------------------------------------------------------------------------


def test_too_few_samples():
    u = np.random.default_rng(9).standard_normal(10)
    with pytest.raises(SpecError, match="too few samples: 10 recorded, need more than"):
        estimate_markov(u, u, parameters=10)


def test_input_not_exciting():
    with pytest.raises(SpecError, match="input is not exciting enough.*rank 0"):
        estimate_markov(np.zeros(50), np.zeros(50), parameters=5)
    late = np.zeros(50)
    late[-2:] = 1.0  # an input that starts too late reaches only the first two lags
    with pytest.raises(SpecError, match="not exciting enough.*rank 2, need 5"):
        estimate_markov(late, late, parameters=5)


def test_mismatched_lengths():
    with pytest.raises(DimensionError, match="u has 50, y has 49"):
        estimate_markov(np.ones(50), np.ones(49), parameters=3)
    with pytest.raises(DimensionError, match=r"u: expected an array of shape \(N,\)"):
        estimate_markov(np.ones((5, 2, 2)), np.ones(5), parameters=1)


def test_no_significant_coefficient_raises_with_hint():
    rng = np.random.default_rng(10)
    u = 1e-6 * rng.standard_normal(60)
    y = simulate(HIDDEN, u) + 0.1 * rng.standard_normal(60)
    with pytest.raises(SpecError, match="delay undetermined.*excite more.*record a longer trial"):
        estimate_markov(u, y, parameters=6)


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"parameters": 0}, SpecError, "parameters: expected a positive integer, got 0"),
        ({"parameters": 2.5}, SpecError, "parameters: expected a positive integer"),
        ({"parameters": 3, "confidence": 1.0}, SpecError, r"confidence: expected a number in \(0, 1\)"),
        ({"parameters": 3, "noise_std": -1.0}, SpecError, "noise_std: expected a non-negative"),
        ({"parameters": 3, "noise_std": [0.1, 0.2]}, DimensionError, r"one per output \(1\)"),
    ],
)
def test_invalid_options(options, error, match):
    u = np.random.default_rng(11).standard_normal(30)
    with pytest.raises(error, match=match):
        estimate_markov(u, simulate(HIDDEN, u), **options)


def test_non_finite_data():
    y = np.ones(20)
    y[3] = np.nan
    with pytest.raises(SpecError, match="y: expected finite numbers"):
        estimate_markov(np.ones(20), y, parameters=2)
