"""convergence(), eta_range(), deadbeat_gain(), fixed_point(): certificates recomputed in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import condition_number, convergence, deadbeat_gain, eta_range, fixed_point, lift
from optilc.errors import DimensionError, SpecError

# A strictly proper SISO plant with relative degree 1 (first-order lag, pole 0.8).
H_SISO = 0.5 * 0.8 ** np.arange(30)
MARKOV = np.concatenate([[0.0], H_SISO])


def spectral_radius(M):
    return np.max(np.abs(np.linalg.eigvals(M)))


def test_scalar_gain_on_triangular_H_has_closed_form_spectrum():
    # (5.19)-(5.21): eigenvalues of I - eta H are all 1 - eta h_1.
    lifted = lift(MARKOV, 20)
    result = convergence(lifted, 1.2)
    np.testing.assert_allclose(result.eigenvalues, 1 - 1.2 * 0.5, atol=1e-15)
    assert result.spectral_radius == pytest.approx(0.4, abs=1e-15)
    M = np.eye(20) - 1.2 * lifted.H
    assert result.max_singular_value == pytest.approx(np.linalg.svd(M, compute_uv=False)[0], rel=1e-12)
    assert result.asymptotic and result.domain == "error"


def test_transient_peak_of_non_monotone_design_is_the_largest_power_norm():
    # A slow plant with a high gain: rho < 1 but ||I - HA|| > 1 (ILC-NOTES section 4 warning).
    markov = np.concatenate([[0.0], 0.1 * 0.97 ** np.arange(40)])
    lifted = lift(markov, 25)
    result = convergence(lifted, 9.0)
    assert result.asymptotic and not result.monotone
    M = np.eye(25) - 9.0 * lifted.H
    powers = [np.linalg.norm(np.linalg.matrix_power(M, k), 2) for k in range(201)]
    assert result.transient_peak == pytest.approx(max(powers), rel=1e-9)
    assert result.transient_peak > 10


def test_block_gain_expands_to_block_diagonal_A():
    rng = np.random.default_rng(0)
    markov = np.zeros((6, 2, 2))
    markov[1:] = rng.standard_normal((5, 2, 2))
    lifted = lift(markov, 5)
    eta = np.linalg.inv(markov[1]) * 0.5
    block = convergence(lifted, eta)
    full = convergence(lifted.H, np.kron(np.eye(5), eta))
    np.testing.assert_allclose(block.iteration_matrix, full.iteration_matrix, atol=1e-14)
    # eig(I - h_1 eta) = 0.5 (twice), N times.
    assert block.spectral_radius == pytest.approx(0.5, abs=1e-12)


def test_q_filtered_iteration_is_analysed_in_the_input_domain():
    lifted = lift(MARKOV, 10)
    Q = 0.9 * np.eye(10)
    result = convergence(lifted, 1.0, Q=Q)
    np.testing.assert_allclose(result.iteration_matrix, Q @ (np.eye(10) - lifted.H), atol=1e-15)
    assert result.domain == "input"


def test_eta_range_triangular_is_zero_to_two_over_h():
    low, high = eta_range(lift(MARKOV, 15))
    assert low == 0.0 and high == pytest.approx(2 / 0.5, rel=1e-12)
    negative = eta_range(lift(-MARKOV, 15))
    assert negative.low == pytest.approx(-4.0, rel=1e-12) and negative.high == 0.0


def test_eta_range_non_triangular_H_matches_a_brute_force_scan():
    # Assumed delay 3 > true delay 2: h_2 above the diagonal; the range must come from the
    # numerical spectrum (ILC-NOTES section 2). Reference: dense eigvals on a fine grid.
    h = np.array([0.0, 0.0, 0.1, 0.5, 0.2, 0.05])
    lifted = lift(h, 12, delay=3)
    low, high = eta_range(lifted)
    grid = np.linspace(0.01, 6.0, 600)
    stable = np.array([spectral_radius(np.eye(12) - g * lifted.H) < 1 for g in grid])
    assert stable.any()
    assert grid[stable].min() >= low - 1e-9
    assert grid[stable].max() == pytest.approx(high, abs=0.011)
    assert spectral_radius(np.eye(12) - 0.999 * high * lifted.H) < 1
    assert spectral_radius(np.eye(12) - 1.001 * high * lifted.H) > 1


def test_monotone_range_ends_where_the_norm_is_one():
    lifted = lift(MARKOV, 15)
    low, high = eta_range(lifted, criterion="singular_value")
    assert low == 0.0
    assert np.linalg.norm(np.eye(15) - high * lifted.H, 2) == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(np.eye(15) - 0.5 * high * lifted.H, 2) < 1
    assert high < eta_range(lifted).high  # monotone is stricter than asymptotic


def test_too_short_assumed_delay_admits_no_gain():
    # d < m: zero diagonal, eigenvalues exactly 1 whatever the gain.
    lifted = lift(np.array([0.0, 0.0, 0.3, 0.1]), 8, delay=1)
    assert eta_range(lifted).empty
    assert convergence(lifted, 5.0).spectral_radius == pytest.approx(1.0, abs=1e-15)
    with pytest.raises(SpecError, match="no deadbeat gain"):
        deadbeat_gain(lifted)


def test_deadbeat_gain_makes_the_iteration_nilpotent():
    lifted = lift(MARKOV, 10)
    gain = deadbeat_gain(lifted)
    assert gain == pytest.approx(2.0, rel=1e-14)
    M = convergence(lifted, gain).iteration_matrix
    np.testing.assert_allclose(np.linalg.matrix_power(M, 10), 0.0, atol=1e-12)


def test_condition_number_matches_numpy():
    lifted = lift(MARKOV, 12)
    assert condition_number(lifted) == pytest.approx(np.linalg.cond(lifted.H), rel=1e-12)


def test_fixed_point_is_the_limit_of_the_iteration():
    lifted = lift(MARKOV, 10)
    H, A, Q = lifted.H, 1.0 * np.eye(10), 0.8 * np.eye(10)
    e0 = np.sin(np.arange(10.0))
    u = np.zeros(10)
    for _ in range(500):
        u = Q @ (u + A @ (e0 - H @ u))
    u_star, e_star = fixed_point(H, A, Q, e0)
    np.testing.assert_allclose(u_star, u, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(e_star, e0 - H @ u, atol=1e-12)


def test_gain_of_wrong_shape_is_a_dimension_error():
    with pytest.raises(DimensionError, match="learning gain has shape"):
        convergence(lift(MARKOV, 5), np.ones((3, 3)))


def test_unknown_criterion():
    with pytest.raises(SpecError, match="criterion: expected one of"):
        eta_range(lift(MARKOV, 5), criterion="fastest")


def test_long_trial_certificate_bounds_the_dense_one():
    # Frequency-response bound: ||I - eta H||_2 <= max_w |1 - eta G(w)| (Toeplitz section of the
    # symbol), and the eigenvalues are exact. Reference: the dense lifted matrix at N = 150.
    from optilc.analysis.lifted_iteration import long_trial_convergence

    markov = np.concatenate([[0.0], 0.3 * 0.95 ** np.arange(400) * np.cos(0.2 * np.arange(400))])
    lifted = lift(markov, 150)
    for eta in (0.5, 2.0, 4.0):
        M = np.eye(150) - eta * lifted.H
        dense_sigma = np.linalg.norm(M, 2)
        dense_rho = np.max(np.abs(np.linalg.eigvals(M)))
        structured = long_trial_convergence(lifted, eta)
        assert structured.iteration_matrix is None and structured.method == "frequency bound"
        assert structured.spectral_radius == pytest.approx(dense_rho, abs=1e-6)
        assert structured.max_singular_value >= dense_sigma * (1 - 1e-9)
        # Long section of a decaying symbol: the bound is nearly attained (6 % at N = 150).
        assert structured.max_singular_value == pytest.approx(dense_sigma, rel=0.1)


def test_long_trial_certificate_needs_the_true_delay():
    from optilc.analysis.lifted_iteration import long_trial_convergence

    with pytest.raises(SpecError, match="learning.delay: the long-trial certificate needs"):
        long_trial_convergence(lift(MARKOV, 20, delay=2), 1.0)


def test_certify_switches_to_the_structured_path_for_long_trials(example_loop, monkeypatch):
    from optilc import LearningProblem, PType, QFilter, ZeroPhaseLowPass, certify
    from optilc.models import lifted

    problem = LearningProblem(loop=example_loop, samples=60)
    dense = certify(PType(eta=9.2), problem)
    monkeypatch.setattr(lifted, "DENSE_LIMIT", 10)
    long = certify(PType(eta=9.2), problem)
    # The long path never forms the lifted matrices: Lanczos on the operator (FFT products) gives the
    # window's own ||M||_2, and the frequency bound (a Toeplitz section's symbol) lies above it.
    assert long.convergence.method == "Lanczos (FFT products)"
    assert long.spectral_radius == pytest.approx(dense.spectral_radius, rel=1e-12)
    assert long.max_singular_value == pytest.approx(dense.max_singular_value, rel=1e-8)
    assert long.convergence.frequency_bound >= dense.max_singular_value * (1 - 1e-9)
    q_law = QFilter(q=ZeroPhaseLowPass(cutoff=0.5), gp=9.2)
    monkeypatch.setattr(lifted, "DENSE_LIMIT", 1500)
    q_dense = certify(q_law, problem)
    monkeypatch.setattr(lifted, "DENSE_LIMIT", 10)
    q_long = certify(q_law, problem)  # a Q-filter on a long window: certified since issue 13
    assert q_long.max_singular_value == pytest.approx(q_dense.max_singular_value, rel=1e-8)
    # Zero-phase Q: M is neither triangular nor symmetric nor a Toeplitz section; the bound sup|Q| sup|1 - L P| of
    # Q = T T' and of the section I - A H stands in for rho (the Lanczos value, from below, proves nothing).
    c = q_long.convergence
    assert c.spectral_radius_is_bound and "not computed" in c.eigenvalue_method and "sup_w |Q|" in c.eigenvalue_method
    assert c.norm_bound >= q_dense.max_singular_value and q_long.spectral_radius == c.norm_bound < 1 and c.monotone
