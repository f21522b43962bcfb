"""noise_covariance(): stationary covariances checked against closed forms and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import LearningProblem, ZeroPhaseLowPass, fixed_point, lift
from optilc.errors import DimensionError, SpecError
from optilc.noise import NoiseCovariance, noise_covariance

N = 60
ETA = 9.2  # the P-type gain of Example 5.1 of [SA]
SIGMA = 0.05


@pytest.fixture(scope="module")
def lifted(example_loop):
    return LearningProblem(loop=example_loop, samples=N).lifted(1)


def scalar_error_variance(eta_h, W):
    # Closed form (our derivation, ILC-NOTES section 5 with H = h, A = eta, x = eta h):
    # Sigma_u = (1 - x)^2 Sigma_u + eta^2 W  =>  Sigma_u = eta^2 W / (1 - (1 - x)^2), and
    # Sigma_e = h^2 Sigma_u + W = W (1 + x^2 / (x (2 - x))) = 2 W / (2 - x), for 0 < x < 2.
    return W * 2.0 / (2.0 - eta_h)


@pytest.mark.parametrize("eta_h", [0.1, 0.5, 1.0, 1.5, 1.9])
def test_scalar_error_variance_has_closed_form(eta_h):
    h, W = 0.4, 0.3
    result = noise_covariance(np.array([[h]]), eta_h / h, W)
    expected = W * (1 + eta_h**2 / (1 - (1 - eta_h) ** 2))
    np.testing.assert_allclose(result.sigma_e, [[expected]], rtol=1e-12)
    np.testing.assert_allclose(result.sigma_e, [[scalar_error_variance(eta_h, W)]], rtol=1e-12)
    np.testing.assert_allclose(result.sigma_u, [[(eta_h / h) ** 2 * W / (1 - (1 - eta_h) ** 2)]], rtol=1e-12)
    assert result.spectral_radius == pytest.approx(abs(1 - eta_h), abs=1e-15)
    assert result.amplification == pytest.approx(2 / (2 - eta_h), rel=1e-12)


def test_deadbeat_learning_doubles_the_noise_variance():
    # ILC-NOTES section 5 scalar check: eta h = 1 gives Sigma_e = 2 W; with a diagonal H = h I the
    # samples decouple and each has the scalar result.
    result = noise_covariance(0.25, 4.0, 0.7)
    assert isinstance(result, NoiseCovariance) and not result.filtered
    np.testing.assert_allclose(result.sigma_e, [[1.4]], rtol=1e-13)
    assert result.amplification == pytest.approx(2.0, rel=1e-13)
    assert result.error_rms == pytest.approx(np.sqrt(1.4), rel=1e-13)
    diagonal = noise_covariance(0.25 * np.eye(5), 4.0, 0.7 * np.eye(5))
    np.testing.assert_allclose(diagonal.sigma_e, 1.4 * np.eye(5), rtol=1e-12, atol=1e-14)


def test_covariances_satisfy_their_lyapunov_equations(lifted):
    H = lifted.H
    W = SIGMA**2 * np.eye(H.shape[0])
    result = noise_covariance(lifted, ETA, W)
    M = np.eye(H.shape[1]) - ETA * H
    np.testing.assert_allclose(result.sigma_u, M @ result.sigma_u @ M.T + ETA**2 * W,
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(result.sigma_e, H @ result.sigma_u @ H.T + W, rtol=1e-12, atol=1e-16)
    assert result.error_rms == pytest.approx(np.sqrt(np.mean(np.diag(result.sigma_e))), rel=1e-14)
    assert result.amplification == pytest.approx(np.trace(result.sigma_e) / np.trace(W), rel=1e-14)
    # The same from the lifted matrix and a scalar W.
    plain = noise_covariance(H, ETA, SIGMA**2)
    np.testing.assert_allclose(plain.sigma_e, result.sigma_e, rtol=1e-13)


def monte_carlo_error_variance(H, A, Q, e_bar, *, runs, trials, seed):
    """Mean diagonal of the sample covariance of e_k after ``trials`` learning trials.

    Simulates the actual recursion u_{k+1} = Q (u_k + A e_k), e_k = e_bar - H u_k + w_k with
    w_k ~ N(0, SIGMA^2 I), ``runs`` independent experiments side by side (columns), and takes the
    deviation from the noise-free limit e* of :func:`optilc.fixed_point`.
    """
    rng = np.random.default_rng(seed)
    n_y, n_u = H.shape
    Q = np.eye(n_u) if Q is None else Q
    u = np.zeros((n_u, runs))
    for _ in range(trials):
        e = e_bar[:, None] - H @ u + SIGMA * rng.standard_normal((n_y, runs))
        u = Q @ (u + A @ e)
    e = e_bar[:, None] - H @ u + SIGMA * rng.standard_normal((n_y, runs))
    _, e_star = fixed_point(H, A, None if np.array_equal(Q, np.eye(n_u)) else Q, e_bar)
    deviation = e - e_star[:, None]
    return float(np.mean(deviation**2))


@pytest.mark.parametrize("filtered", [False, True], ids=["p_type", "q_filter"])
def test_formula_matches_monte_carlo_on_example_5_1(lifted, example_signals, filtered):
    # Seeded Monte Carlo (numpy default_rng(51)) of the lifted Example 5.1 loop, A = 9.2 I.
    # 30 trials make ||(I - A H)^30|| < 1e-7 (||I - 9.2 H||_2 = 0.57), so the initial transient
    # has died out; the runs are independent, so for Gaussian e with covariance Sigma_e the
    # estimate mean_i (1/R) sum_r e_ir^2 has standard error sqrt(2 trace(Sigma_e^2) / R) / n_y
    # (about 0.2 % of the estimate for R = 8000 runs). Tolerance: 4 standard errors.
    H = lifted.H
    n = H.shape[0]
    _, reference, _ = example_signals
    e_bar = reference[1:, 0]  # window error of trial 0 (u = 0): r(1 .. 59)
    A = ETA * np.eye(n)
    Q = ZeroPhaseLowPass(cutoff=0.4).lifted(n) if filtered else None
    result = noise_covariance(lifted, ETA, SIGMA**2, Q=Q)
    assert result.filtered is filtered
    iteration = (np.eye(n) if Q is None else Q) @ (np.eye(n) - A @ H)
    assert np.linalg.norm(np.linalg.matrix_power(iteration, 30), 2) < 1e-6  # transient gone
    runs = 8000
    estimate = monte_carlo_error_variance(H, A, Q, e_bar, runs=runs, trials=30, seed=51)
    predicted = float(np.mean(np.diag(result.sigma_e)))
    standard_error = np.sqrt(2 * np.trace(result.sigma_e @ result.sigma_e) / runs) / n
    assert abs(estimate - predicted) < 4 * standard_error
    # The test can tell: learning amplifies the noise by far more than 4 standard errors.
    assert predicted - SIGMA**2 > 30 * standard_error
    if filtered:
        # ... and it tells our derivation (noise term Q A W A' Q') from the plausible slip of
        # leaving the noise unfiltered (A W A') with the same iteration matrix Q (I - A H).
        from scipy.linalg import solve_discrete_lyapunov

        slip = solve_discrete_lyapunov(Q @ (np.eye(n) - A @ H), SIGMA**2 * A @ A.T)
        wrong = float(np.mean(np.diag(H @ slip @ H.T))) + SIGMA**2
        assert abs(estimate - wrong) > 20 * standard_error


def test_lower_gains_amplify_less(lifted):
    # ILC-NOTES section 5: the trade-off a report must quantify; exact for SISO (2 / (2 - eta h)),
    # checked here on the lifted Example 5.1 loop.
    amplification = [noise_covariance(lifted, eta, SIGMA**2).amplification for eta in (1.0, 4.0, 9.2, 15.0)]
    assert np.all(np.diff(amplification) > 0)
    assert amplification[0] > 1.0  # learning amplifies noise even at a low gain
    scalar = [scalar_error_variance(x, 1.0) for x in (0.2, 0.6, 1.0, 1.4, 1.8)]
    assert np.all(np.diff(scalar) > 0)


def test_block_gain_and_lifted_system_for_mimo():
    rng = np.random.default_rng(3)
    markov = np.zeros((6, 2, 2))
    markov[1:] = 0.3 * rng.standard_normal((5, 2, 2))
    markov[1] = np.array([[1.0, 0.2], [0.1, 0.8]])
    system = lift(markov, 5)
    eta = 0.5 * np.linalg.inv(markov[1])
    block = noise_covariance(system, eta, 0.1)
    full = noise_covariance(system.H, np.kron(np.eye(5), eta), 0.1 * np.eye(10))
    np.testing.assert_allclose(block.sigma_e, full.sigma_e, rtol=1e-12)
    assert block.spectral_radius == pytest.approx(0.5, abs=1e-12)


def test_unstable_iteration_has_no_stationary_covariance(lifted):
    # eta h_1 = 2.1: every eigenvalue of I - eta H is -1.1.
    eta = 2.1 / lifted.first_markov[0, 0]
    with pytest.raises(SpecError, match=r"spectral radius 1\.1 >= 1"):
        noise_covariance(lifted, eta, SIGMA**2)
    with pytest.raises(SpecError, match=r"no stationary noise covariance.*Q \(I - A H\)"):
        noise_covariance(lifted, 0.0, SIGMA**2, Q=np.eye(N - 1))


def test_covariance_input_is_checked(lifted):
    n = N - 1
    with pytest.raises(DimensionError, match=r"W: expected a scalar or a covariance of shape \(59, 59\)"):
        noise_covariance(lifted, ETA, np.eye(3))
    with pytest.raises(SpecError, match="W: expected a symmetric covariance"):
        noise_covariance(lifted, ETA, np.eye(n) + np.triu(np.ones((n, n)), 1))
    with pytest.raises(SpecError, match="W: expected a positive semi-definite covariance"):
        noise_covariance(lifted, ETA, -np.eye(n))
    with pytest.raises(SpecError, match="W: expected a non-negative variance, got -1.0"):
        noise_covariance(lifted, ETA, -1.0)
    with pytest.raises(SpecError, match="W: expected a finite covariance"):
        noise_covariance(lifted, ETA, np.full((n, n), np.nan))
    with pytest.raises(DimensionError, match=r"Q: expected shape \(59, 59\)"):
        noise_covariance(lifted, ETA, 1.0, Q=np.eye(3))
    with pytest.raises(DimensionError, match="learning gain has shape"):
        noise_covariance(lifted, np.ones(4), 1.0)
    with pytest.raises(DimensionError, match="H: expected a 2-D lifted matrix"):
        noise_covariance(np.ones(4), 1.0, 1.0)


def test_zero_noise_gives_zero_covariance(lifted):
    result = noise_covariance(lifted, ETA, 0.0)
    assert np.all(result.sigma_e == 0) and np.isnan(result.amplification)


def test_long_window_is_refused(lifted, monkeypatch):
    import optilc.analysis

    monkeypatch.setattr(optilc.analysis, "DENSE_LIMIT", 20)
    with pytest.raises(SpecError, match="task.samples: the noise covariance uses dense lifted matrices, limited to 20"):
        noise_covariance(lifted, ETA, 1.0)
