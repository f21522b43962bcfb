"""Tests of optilc.synthesis.lifted: robust lifted learning matrices by semidefinite programming.

Every design's certificate is recomputed here in numpy; the optimum is checked against closed
forms (one plant: A = H^-1; two scalar multiples of one plant: A = 2/(a+b) H0^-1) and against
the nesting of the structures' feasible sets.
"""

from __future__ import annotations

import numpy as np
import pytest

import optilc
from optilc.errors import DimensionError, SolverFailure, SpecError
from optilc.synthesis import LiftedDesign, lifted_matrix
from optilc.synthesis import lifted as lifted_module

N = 8


def lag(gain: float, pole: float, samples: int = N) -> np.ndarray:
    """Lifted H of h_0 = 0, h_k = gain * pole^(k-1): a first-order lag with one-sample delay."""
    markov = np.concatenate([[0.0], gain * pole ** np.arange(40)])
    return optilc.lift(markov, samples).H


@pytest.fixture(scope="module")
def two_plants():
    """Two vertex plants with different dynamics (not multiples of each other)."""
    return [lag(0.5, 0.8), lag(0.65, 0.6)]


@pytest.fixture(scope="module")
def designs(two_plants):
    """One design per structure over the two plants, bandwidth 2 where there is one."""
    return {
        "full": lifted_matrix(two_plants, structure="full"),
        "causal": lifted_matrix(two_plants, structure="causal"),
        "banded": lifted_matrix(two_plants, structure="banded", bandwidth=2),
        "toeplitz": lifted_matrix(two_plants, structure="toeplitz", bandwidth=2),
    }


def numpy_bound(plants, A):
    return [np.linalg.norm(np.eye(H.shape[0]) - H @ A, 2) for H in plants]


@pytest.mark.parametrize("structure", ["full", "causal", "banded", "toeplitz"])
def test_certificate_recomputed_in_numpy(designs, two_plants, structure):
    design = designs[structure]
    assert isinstance(design, LiftedDesign)
    assert design.status in ("optimal", "optimal_inaccurate")
    assert design.solver == "CLARABEL"  # N = 8 <= CLARABEL_MAX_SAMPLES
    assert np.all(np.isfinite(design.A)) and design.A.shape == (N, N)
    norms = numpy_bound(two_plants, design.A)
    for norm in norms:
        assert norm <= design.bound + 1e-5
    np.testing.assert_allclose(design.per_plant_max_singular_value, norms, rtol=0, atol=1e-10)
    radii = [np.max(np.abs(np.linalg.eigvals(np.eye(N) - H @ design.A))) for H in two_plants]
    np.testing.assert_allclose(design.per_plant_spectral_radius, radii, rtol=0, atol=1e-6)
    assert design.accuracy < 1e-6  # Clarabel's g against the numpy bound
    assert design.monotone and design.plants == 2 and design.samples == N


def test_trials_converge_at_the_certified_rate(designs, two_plants):
    """u_{k+1} = u_k + A e_k simulated on each plant: ||e_{k+1}|| <= bound ||e_k|| every trial."""
    rng = np.random.default_rng(3)
    reference = rng.standard_normal(N)
    for design in designs.values():
        for H in two_plants:
            u = np.zeros(N)
            error = reference - H @ u
            for _ in range(10):
                u = u + design.A @ error
                new_error = reference - H @ u
                assert np.linalg.norm(new_error) <= design.bound * np.linalg.norm(error) + 1e-12
                error = new_error


def test_structures_are_exact(designs):
    A = designs["causal"].A
    assert np.all(np.triu(A, 1) == 0.0)
    i, j = np.indices((N, N))
    assert np.all(designs["banded"].A[np.abs(i - j) > 2] == 0.0)
    T = designs["toeplitz"].A
    assert np.all(T[np.abs(i - j) > 2] == 0.0)
    for lag_ in range(-2, 3):
        diagonal = np.diagonal(T, offset=-lag_)
        np.testing.assert_allclose(diagonal, diagonal[0], rtol=0, atol=1e-14)
    assert designs["toeplitz"].parameters == 5
    assert designs["full"].parameters == N * N
    assert designs["causal"].parameters == N * (N + 1) // 2


def test_nested_structures_order_the_bounds(designs):
    """Feasible sets: toeplitz(b) c banded(b) c full and causal c full, so the optima are ordered."""
    full, causal = designs["full"].bound, designs["causal"].bound
    banded, toeplitz = designs["banded"].bound, designs["toeplitz"].bound
    assert causal >= full - 1e-7
    assert banded >= full - 1e-7
    assert toeplitz >= banded - 1e-7


def test_one_plant_full_optimum_is_the_inverse():
    """One plant, full A: ||I - H A|| = 0 at A = H^-1, so the optimum is 0."""
    H = lag(0.5, 0.8)
    design = lifted_matrix([H])
    assert design.bound < 1e-5
    inverse = np.linalg.inv(H)
    assert np.linalg.norm(design.A - inverse) <= 1e-5 * np.linalg.norm(inverse)


@pytest.mark.parametrize("a, b", [(0.6, 1.4), (1.0, 3.0)])
def test_two_scalar_multiples_closed_form(a, b):
    """H_1 = a H0, H_2 = b H0. With X = H0 A and any unit vector v, t = v'Xv gives
    ||I - c X|| >= |1 - c t|, and max(|1 - a t|, |1 - b t|) >= (b - a)/(b + a) for every real t,
    with equality at t = 2/(a + b); A = 2/(a + b) H0^-1 attains it (X = t I). So the optimum is
    (b - a)/(b + a) at A = 2/(a + b) H0^-1 (unique: a skew part of X only raises the norm)."""
    H0 = lag(0.5, 0.8)
    design = lifted_matrix([a * H0, b * H0])
    np.testing.assert_allclose(design.bound, (b - a) / (b + a), rtol=0, atol=1e-4)
    expected = 2.0 / (a + b) * np.linalg.inv(H0)
    assert np.linalg.norm(design.A - expected) <= 1e-3 * np.linalg.norm(expected)


def test_lifted_system_plants_and_causal_triangular_rate():
    """LiftedSystem plants are accepted; for causal A on a triangular H the eigenvalues are
    the diagonal 1 - h_1 a_ii (ILC-NOTES section 4)."""
    markov = np.concatenate([[0.0], 0.5 * 0.8 ** np.arange(20)])
    plants = [optilc.lift(markov, N), optilc.lift(1.2 * markov, N)]
    design = lifted_matrix(plants, structure="causal")
    for plant, radius in zip(plants, design.per_plant_spectral_radius):
        diagonal = 1.0 - plant.markov_block(1)[0, 0] * np.diag(design.A)
        np.testing.assert_allclose(radius, np.max(np.abs(diagonal)), rtol=0, atol=1e-12)


def test_mimo_block_causal():
    """2x2 plant: per-sample (nu, ny) = (2, 2) blocks; causal means block lower triangular."""
    samples = 4
    k = np.arange(12)
    markov = np.zeros((13, 2, 2))
    markov[1:, 0, 0] = 0.5 * 0.8**k
    markov[1:, 1, 1] = 0.4 * 0.7**k
    markov[1:, 0, 1] = 0.1 * 0.5**k
    plants = [optilc.lift(markov, samples), optilc.lift(markov * 1.25, samples)]
    design = lifted_matrix(plants, structure="causal")
    assert design.block == (2, 2) and design.A.shape == (8, 8)
    blocks = design.A.reshape(samples, 2, samples, 2)
    for i in range(samples):
        for j in range(i + 1, samples):
            assert np.all(blocks[i, :, j, :] == 0.0)
    for norm in numpy_bound([p.H for p in plants], design.A):
        assert norm <= design.bound + 1e-5
    np.testing.assert_allclose(design.bound, 0.25 / 2.25, rtol=0, atol=1e-4)  # b/a = 1.25


def test_noise_weight_trades_bound_for_noise(two_plants):
    """Larger noise weight: smaller trace(A W A'), larger bound. For weights w1 < w2, optimality
    of each design against the other's A gives t(w2) <= t(w1) and g(w2) >= g(w1); the weights
    are chosen (by a scan) where both change clearly: g = 0.195, 0.337, 0.900."""
    baseline = lifted_matrix(two_plants)
    results = [lifted_matrix(two_plants, noise_weight=w) for w in (0.001, 0.015, 0.1)]
    traces = [np.trace(r.A @ r.A.T) for r in results]  # W = I
    np.testing.assert_allclose([r.noise_term for r in results], traces, rtol=1e-10)
    bounds = [r.bound for r in results]
    assert traces[0] <= np.trace(baseline.A @ baseline.A.T) + 1e-6
    assert bounds[0] >= baseline.bound - 1e-7
    assert traces[0] > traces[1] + 1.0 > traces[2] + 2.0
    assert bounds[0] < bounds[1] - 0.1 < bounds[2] - 0.2
    for r in results:
        np.testing.assert_allclose(r.objective, r.bound + r.noise_weight * r.noise_term, rtol=1e-12)


def test_noise_covariance_is_used(two_plants):
    """A given W enters as trace(A W A'): the W-weighted design is optimal for the W-weighted
    objective, at least as good there as the design made with W = I, and differs from it."""
    weight = 0.03
    W = np.diag(np.r_[np.full(N - 2, 1e-3), 1.0, 1.0])
    design = lifted_matrix(two_plants, noise_weight=weight, noise_covariance=W)
    np.testing.assert_allclose(design.noise_term, np.trace(design.A @ W @ design.A.T), rtol=1e-10)
    plain = lifted_matrix(two_plants, noise_weight=weight)
    plain_objective = plain.bound + weight * np.trace(plain.A @ W @ plain.A.T)
    assert design.objective <= plain_objective + 1e-6
    assert np.linalg.norm(design.A - plain.A) > 0.1


def test_solver_by_size_scs_above_clarabel_limit():
    samples = lifted_module.CLARABEL_MAX_SAMPLES + 4
    plants = [lag(0.5, 0.8, samples), lag(0.65, 0.6, samples)]
    design = lifted_matrix(plants, structure="toeplitz", bandwidth=1)
    assert design.solver == "SCS"
    for norm in numpy_bound(plants, design.A):
        assert norm <= design.bound + 1e-5
    assert design.accuracy < 1e-3
    reference = lifted_matrix(plants, structure="toeplitz", bandwidth=1, solver="CLARABEL")
    np.testing.assert_allclose(design.bound, reference.bound, rtol=0, atol=1e-3)


# --- error paths ---------------------------------------------------------------------------


def test_too_many_samples_points_to_fir():
    samples = lifted_module.SAMPLE_LIMITS["full"] + 1
    H = np.eye(samples)
    with pytest.raises(SpecError, match="FIR") as info:
        lifted_matrix([H])
    message = str(info.value)
    assert f"got {samples}" in message and "max_samples" in message
    for limit in set(lifted_module.SAMPLE_LIMITS.values()):
        assert f"up to N = {limit}" in message
    with pytest.raises(SpecError, match="FIR"):
        lifted_matrix([lag(0.5, 0.8)], structure="toeplitz", bandwidth=1, max_samples=N - 1)


def test_mismatched_shapes():
    with pytest.raises(DimensionError, match=r"plants\[1\]"):
        lifted_matrix([lag(0.5, 0.8, 6), lag(0.5, 0.8, 7)])
    with pytest.raises(DimensionError, match="2-D"):
        lifted_matrix([np.ones(3)])
    with pytest.raises(DimensionError, match="block"):
        lifted_matrix([np.ones((4, 6))])


def test_bad_structure_lists_valid_ones():
    with pytest.raises(SpecError, match="structure: expected one of 'full'.*'causal'.*'banded'.*'toeplitz'"):
        lifted_matrix([lag(0.5, 0.8)], structure="diagonal")


@pytest.mark.parametrize(
    "options, error, match",
    [
        ({"structure": "banded"}, SpecError, "bandwidth: structure 'banded' needs"),
        ({"structure": "banded", "bandwidth": -1}, SpecError, "bandwidth: expected a non-negative"),
        ({"structure": "full", "bandwidth": 2}, SpecError, "only structures 'banded' and 'toeplitz'"),
        ({"noise_weight": -1.0}, SpecError, "noise_weight"),
        ({"noise_weight": float("nan")}, SpecError, "noise_weight"),
        ({"noise_covariance": np.eye(3)}, DimensionError, "noise_covariance: expected shape"),
        ({"noise_covariance": -np.eye(N)}, SpecError, "positive semidefinite"),
        ({"noise_covariance": np.triu(np.ones((N, N)))}, SpecError, "symmetric"),
        ({"solver": "OSQP"}, SpecError, "solver: expected one of CLARABEL, SCS"),
        ({"max_samples": 0}, SpecError, "max_samples"),
        ({"solver_options": {"verbose": True}}, SpecError, "solver_options"),
        ({"solver_options": {"no_such_setting": 1}}, SpecError, "solver_options: CLARABEL rejected"),
    ],
)
def test_bad_arguments(options, error, match):
    with pytest.raises(error, match=match):
        lifted_matrix([lag(0.5, 0.8)], **options)


def test_empty_and_non_finite_plants():
    with pytest.raises(SpecError, match="at least one"):
        lifted_matrix([])
    H = lag(0.5, 0.8)
    H[2, 1] = np.nan
    with pytest.raises(SpecError, match="finite"):
        lifted_matrix([H])


def test_solver_exception_becomes_solver_failure(monkeypatch, two_plants):
    import cvxpy as cp

    def failing_solve(self, *args, **kwargs):
        raise cp.error.SolverError("simulated breakdown")

    monkeypatch.setattr(cp.Problem, "solve", failing_solve)
    with pytest.raises(SolverFailure, match="simulated breakdown.*FIR"):
        lifted_matrix(two_plants)


def test_bad_status_becomes_solver_failure(two_plants):
    """SCS stopped after 2 iterations: not optimal, or inaccurate beyond 1e-4 -> SolverFailure."""
    with pytest.raises(SolverFailure, match="status") as info:
        lifted_matrix(two_plants, solver="SCS", solver_options={"max_iters": 2})
    assert "SCS" in str(info.value) and "CLARABEL" in str(info.value)
    with pytest.raises(SolverFailure, match="status 'user_limit'.*solver='SCS'"):
        lifted_matrix(two_plants, solver="CLARABEL", solver_options={"max_iter": 1})
