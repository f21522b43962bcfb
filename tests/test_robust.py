"""Robust per-sample gains and target dynamics (optilc.synthesis.robust).

Reference numbers and where they come from:

* SISO interval plants h in [a, b], 0 < a < b: ``max_{h in [a, b]} |1 - eta h|`` is convex in h,
  so it is ``max(|1 - eta a|, |1 - eta b|)``; this is smallest when ``1 - eta a = -(1 - eta b)``,
  i.e. ``eta = 2 / (a + b)``, with value ``(b - a) / (b + a)``. For SISO the Lyapunov matrix is a
  positive scalar, the P-norm is |.|, so this is also the optimum of the common-Lyapunov LMI.
  Scaled copies ``c h0`` of one invertible block give the same number in MIMO (any eigenvalue mu
  of ``h0 eta`` has ``max(|1 - a mu|, |1 - b mu|) >= (b - a)/(b + a)``, equality at
  ``eta = 2/(a + b) h0^{-1}``).
* Singular-value objective on random 2 x 2 vertices: a direct minimisation of
  ``max_i ||I - h_i eta||_2`` by scipy's Nelder-Mead from seeded starts (an independent
  heuristic: it can only be worse than the convex optimum, and should come close).
* (5.24) for ``F = lambda I``: ``|lambda| + sigma_m |1 - lambda| < 1`` iff
  ``-(1 - sigma_m)/(1 + sigma_m) < lambda < 1`` (ILC-NOTES section 4).
* Noise amplification of the per-sample iteration: ``2 / (1 + lambda)`` per eigen-direction
  (ILC-NOTES section 5, scalar ``Sigma_e = 2 W / (2 - eta h)``), checked against
  ``scipy.linalg.solve_discrete_lyapunov`` and a seeded Monte Carlo run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov
from scipy.optimize import minimize

from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.synthesis import RobustGain, TargetGain, design_target, eta_from_target, robust, robust_eta

#: A certificate recomputed here must hold to this (the module's own check uses the same).
CERT_ATOL = 1e-6


def _random_vertices(seed: int, count: int = 4, spread: float = 0.3) -> list[np.ndarray]:
    """2 x 2 vertices around a fixed invertible, non-symmetric nominal block (seeded)."""
    rng = np.random.default_rng(seed)
    h0 = np.array([[1.0, 0.3], [-0.2, 0.8]])
    return [h0 + spread * rng.standard_normal((2, 2)) for _ in range(count)]


def _p_norm_factor(P: np.ndarray, A: np.ndarray) -> float:
    """||A||_P = ||L' A L^{-T}||_2 with P = L L' (Cholesky; another route than the module's)."""
    L = np.linalg.cholesky(P)
    return float(np.linalg.norm(L.T @ A @ np.linalg.inv(L.T), 2))


def _max_sv(vertices, eta) -> float:
    n = vertices[0].shape[0]
    return max(float(np.linalg.norm(np.eye(n) - h @ eta, 2)) for h in vertices)


# -- robust_eta: closed forms ---------------------------------------------------------------------

@pytest.mark.parametrize("objective", ["spectral_radius", "singular_value"])
@pytest.mark.parametrize("a, b", [(0.5, 2.0), (1.0, 1.1), (0.04, 0.07)])
def test_siso_interval_closed_form(objective, a, b):
    """Optimal robust rate (b - a)/(b + a) at eta = 2/(a + b); an interior vertex changes nothing."""
    optimum = (b - a) / (b + a)
    result = robust_eta([a, 0.5 * (a + b), b], objective=objective)
    assert isinstance(result, RobustGain)
    # A proven bound cannot beat the true optimum; the bisection stops within its tolerance.
    assert result.rate >= optimum - 1e-9
    assert result.rate <= optimum + 2 * result.tolerance
    # Excess rate >= a |eta - eta*|, so eta is within excess / a of 2/(a+b).
    np.testing.assert_allclose(result.eta[0, 0], 2 / (a + b), rtol=0, atol=2e-6 / a)
    assert result.lower <= result.rate
    if objective == "spectral_radius":
        assert result.rate - result.lower < result.tolerance


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_solvers_agree_on_closed_form(solver):
    result = robust_eta([0.5, 2.0], solver=solver)
    assert result.solver == solver
    assert result.status in ("optimal", "optimal_inaccurate")
    np.testing.assert_allclose(result.rate, 0.6, rtol=0, atol=2e-6)
    assert result.solves >= 20 and result.iterations > 0 and result.solve_time > 0


@pytest.mark.parametrize("objective", ["spectral_radius", "singular_value"])
def test_mimo_scaled_copies_closed_form(objective):
    """Vertices c h0, c in [0.5, 1.5]: rate (1.5 - 0.5)/(1.5 + 0.5) = 0.5, eta = h0^{-1}."""
    h0 = np.array([[1.0, 0.5], [-0.3, 2.0]])
    result = robust_eta([0.5 * h0, 1.5 * h0, 0.8 * h0], objective=objective)
    assert 0.5 - 1e-9 <= result.rate <= 0.5 + 2e-6
    np.testing.assert_allclose(result.eta, np.linalg.inv(h0), rtol=0, atol=1e-4)


# -- robust_eta: certificates ---------------------------------------------------------------------

@pytest.mark.parametrize("objective", ["spectral_radius", "singular_value"])
@pytest.mark.parametrize("seed", [1, 7])
def test_certificate_recomputed_on_vertices_and_hull(objective, seed):
    vertices = _random_vertices(seed)
    result = robust_eta(vertices, objective=objective)
    eta, rate, cert = result.eta, result.rate, result.certificate
    assert rate < 1 and cert.plants == 4
    P = cert.lyapunov
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12)
    assert np.linalg.eigvalsh(P)[0] > 0
    for i, h in enumerate(vertices):
        A = np.eye(2) - h @ eta
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        sigma = float(np.linalg.norm(A, 2))
        factor = _p_norm_factor(P, A)
        np.testing.assert_allclose(cert.spectral_radius[i], rho, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cert.max_singular_value[i], sigma, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cert.contraction[i], factor, rtol=1e-9, atol=1e-12)
        assert rho <= rate + CERT_ATOL
        assert factor <= rate + CERT_ATOL
    # The claim covers the convex hull: random convex combinations of the vertices.
    weights = np.random.default_rng(seed + 100).dirichlet(np.ones(4), size=200)
    for w in weights:
        h = np.tensordot(w, np.array(vertices), axes=1)
        assert _p_norm_factor(P, np.eye(2) - h @ eta) <= rate + CERT_ATOL
    if objective == "singular_value":
        np.testing.assert_allclose(P, np.eye(2))
        np.testing.assert_allclose(rate, np.max(cert.max_singular_value), rtol=1e-12)


def test_plant_moving_in_hull_contracts_at_certified_rate():
    """Per-sample trials with h drawn from the hull every trial: ||e||_P shrinks by <= rate."""
    vertices = _random_vertices(3)
    result = robust_eta(vertices)
    P, eta = result.certificate.lyapunov, result.eta
    rng = np.random.default_rng(11)
    e = rng.standard_normal(2)
    norm = float(np.sqrt(e @ P @ e))
    for _ in range(30):
        h = np.tensordot(rng.dirichlet(np.ones(4)), np.array(vertices), axes=1)
        e = (np.eye(2) - h @ eta) @ e
        new = float(np.sqrt(e @ P @ e))
        assert new <= (result.rate + CERT_ATOL) * norm
        norm = new


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_singular_value_optimum_against_nelder_mead(seed):
    """The convex optimum is <= a direct Nelder-Mead minimisation, and within 1e-3 of its best."""
    vertices = _random_vertices(seed, count=3)
    convex = robust_eta(vertices, objective="singular_value").rate

    def worst(x):
        return _max_sv(vertices, x.reshape(2, 2))

    rng = np.random.default_rng(seed)
    starts = [np.linalg.inv(np.mean(vertices, axis=0)).ravel()]
    starts += [starts[0] + 0.5 * rng.standard_normal(4) for _ in range(2)]
    best = np.inf
    for x0 in starts:
        x, value = x0, np.inf
        for _ in range(6):  # restarts: Nelder-Mead stalls on the kinks of a max of norms
            run = minimize(worst, x, method="Nelder-Mead",
                           options={"xatol": 1e-9, "fatol": 1e-11, "maxiter": 2000})
            if run.fun >= value - 1e-11:
                break
            x, value = run.x, run.fun
        best = min(best, value)
    assert convex <= best + 1e-6
    assert best - convex <= 1e-3


@pytest.mark.parametrize("seed", [1, 4])
def test_lyapunov_rate_at_most_singular_value_rate(seed):
    """P = I is feasible in the LMI, so the common-Lyapunov optimum is <= the SV optimum."""
    vertices = _random_vertices(seed)
    lyapunov = robust_eta(vertices, tolerance=1e-7)
    singular = robust_eta(vertices, objective="singular_value")
    assert lyapunov.rate <= singular.rate + 1e-6
    assert np.all(lyapunov.certificate.spectral_radius <= lyapunov.rate + CERT_ATOL)


def test_lyapunov_strictly_better_on_a_seeded_set():
    """For these vertices (seed 1) a weighted norm proves a clearly smaller rate than P = I."""
    vertices = _random_vertices(1)
    assert robust_eta(vertices).rate < robust_eta(vertices, objective="singular_value").rate - 1e-3


def test_wide_plant_singular_value():
    """ny = 1 < nu = 2: the singular-value design works; the certificate is recomputed."""
    vertices = [np.array([[1.0, 0.5]]), np.array([[0.8, 0.9]]), np.array([[1.2, 0.2]])]
    result = robust_eta(vertices, objective="singular_value")
    assert result.eta.shape == (2, 1)
    assert _max_sv(vertices, result.eta) <= result.rate + 1e-12 < 1


# -- robust_eta: infeasible and failing --------------------------------------------------------------

@pytest.mark.parametrize("objective", ["spectral_radius", "singular_value"])
@pytest.mark.parametrize("vertices", [[-1.0, 2.0],
                                      [np.array([[1.0, 0.2], [0.1, 1.0]]),
                                       -np.array([[1.0, 0.2], [0.1, 1.0]])]],
                         ids=["siso", "mimo"])
def test_opposite_signs_are_infeasible(objective, vertices):
    with pytest.raises(InfeasibleDesign, match="too far apart"):
        robust_eta(vertices, objective=objective)


def test_more_outputs_than_inputs_is_infeasible():
    with pytest.raises(InfeasibleDesign, match="more outputs"):
        robust_eta([np.ones((2, 1))], objective="singular_value")


def test_zero_vertices_are_infeasible():
    with pytest.raises(InfeasibleDesign, match="zero matrix"):
        robust_eta([np.zeros((2, 2))])


@pytest.mark.parametrize("vertices, kwargs, error, match", [
    ([], {}, SpecError, "at least one"),
    ([np.eye(2), np.eye(3)], {}, DimensionError, r"vertices\[1\].*\(3, 3\)"),
    ([np.ones((2, 3))], {}, DimensionError, "square"),
    ([np.array([1.0, 2.0])], {}, DimensionError, r"vertices\[0\].*2-D"),
    (np.eye(2), {}, DimensionError, "list of"),
    ([np.array([[np.nan]])], {}, SpecError, "finite"),
    ([1.0], {"objective": "h_infinity"}, SpecError, "objective.*'spectral_radius'"),
    ([1.0], {"solver": "MOSEK"}, SpecError, "solver.*CLARABEL"),
    ([1.0], {"tolerance": 0.0}, SpecError, "tolerance"),
])
def test_robust_eta_input_errors(vertices, kwargs, error, match):
    with pytest.raises(error, match=match):
        robust_eta(vertices, **kwargs)


def test_solver_errors_become_solver_failure(monkeypatch):
    import cvxpy as cp

    def broken(self, *args, **kwargs):
        raise cp.error.SolverError("simulated crash")

    monkeypatch.setattr(cp.Problem, "solve", broken)
    with pytest.raises(SolverFailure, match="no solver returned a usable result.*CLARABEL.*SCS"):
        robust_eta([0.5, 2.0])
    with pytest.raises(SolverFailure, match="hint"):
        robust_eta([0.5, 2.0], objective="singular_value")


def test_inaccurate_status_accepted_only_with_a_valid_certificate(monkeypatch):
    """Every solve reports 'optimal_inaccurate': accepted, because the numpy check passes."""
    import cvxpy as cp

    solve = cp.Problem.solve

    def inaccurate(self, *args, **kwargs):
        value = solve(self, *args, **kwargs)
        self._status = "optimal_inaccurate"
        return value

    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    result = robust_eta([0.5, 2.0], objective="singular_value")
    assert result.status == "optimal_inaccurate"
    np.testing.assert_allclose(result.rate, 0.6, atol=1e-6)


def test_failed_final_check_raises(monkeypatch):
    """A bisection result whose certificate does not hold is never returned."""
    def bogus(scaled, blocks, order, tolerance):
        return {"eta": np.zeros((1, 1)), "P": np.eye(1), "rate": 0.5, "lower": 0.4,
                "solver": "CLARABEL", "status": "optimal", "time": 0.0, "iterations": 0,
                "solves": 1}

    monkeypatch.setattr(robust, "_bisect_lyapunov", bogus)
    with pytest.raises(SolverFailure, match="certificate check failed.*hint"):
        robust_eta([0.5, 2.0])


def test_results_are_frozen_and_read_only():
    result = robust_eta([0.5, 2.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.rate = 0.1
    with pytest.raises(ValueError):
        result.eta[0, 0] = 1.0
    assert "convex hull of the 2 vertices" in result.certificate.statement


# -- eta_from_target --------------------------------------------------------------------------------

HHAT = np.array([[1.2, 0.4], [-0.3, 0.9]])


def _rotation(angle):
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


NORMAL_TARGETS = {
    "scalar": 0.3 * np.eye(2),
    "diagonal": np.diag([0.1, 0.6]),
    "symmetric": _rotation(0.7) @ np.diag([-0.2, 0.5]) @ _rotation(0.7).T,
    "scaled_rotation": 0.4 * _rotation(0.5),  # normal, complex eigenvalues
}


@pytest.mark.parametrize("name", sorted(NORMAL_TARGETS))
def test_eta_identity(name):
    F = NORMAL_TARGETS[name]
    gain = eta_from_target(HHAT, F, sigma_m=0.2)
    assert isinstance(gain, TargetGain)
    np.testing.assert_allclose(gain.eta, np.linalg.inv(HHAT) @ (np.eye(2) - F), rtol=1e-12,
                               atol=1e-14)
    np.testing.assert_allclose(np.eye(2) - HHAT @ gain.eta, F, rtol=0, atol=1e-14)


@pytest.mark.parametrize("sigma_m", [0.0, 0.1, 0.3, 0.6])
@pytest.mark.parametrize("name", sorted(NORMAL_TARGETS))
def test_sampled_worst_case_never_exceeds_bound(name, sigma_m):
    """The theorem (5.24): for normal F and ||Delta||_2 <= sigma_m, ||I - h eta||_2 <= bound."""
    F = NORMAL_TARGETS[name]
    gain = eta_from_target(HHAT, F, sigma_m=sigma_m, samples=2000, seed=5)
    assert gain.normal and gain.bound_form == "eigenvalue"
    lam = np.linalg.eigvals(F)
    np.testing.assert_allclose(gain.bound, np.max(np.abs(lam)) + sigma_m * np.max(np.abs(1 - lam)),
                               rtol=1e-12)
    worst = gain.sampled_worst_case
    assert worst.samples == 2000
    assert worst.spectral_radius <= worst.max_singular_value + 1e-12
    assert worst.max_singular_value <= gain.bound + 1e-12
    # Independent samples, drawn here, including Delta inside the ball.
    rng = np.random.default_rng(99)
    for _ in range(300):
        G = rng.standard_normal((2, 2))
        delta = sigma_m * rng.uniform(0, 1) * G / np.linalg.norm(G, 2)
        M = np.eye(2) - (np.eye(2) + delta) @ HHAT @ gain.eta
        assert np.linalg.norm(M, 2) <= gain.bound + 1e-12
    assert gain.robust == (gain.bound < 1)


@pytest.mark.parametrize("lam", [0.0, 0.5, 0.9])
def test_scalar_target_worst_case_attained_at_vertex(lam):
    """F = lambda I >= 0: the bound lambda + sigma_m (1 - lambda) is attained at Delta = -sigma_m I."""
    sigma_m = 0.25
    gain = eta_from_target(HHAT, lam, sigma_m=sigma_m)
    np.testing.assert_allclose(gain.bound, lam + sigma_m * (1 - lam), rtol=1e-12)
    np.testing.assert_allclose(gain.sampled_worst_case.max_singular_value, gain.bound, rtol=1e-12)
    # The vertex Delta = -sigma_m I is among the samples and attains the bound (other samples,
    # e.g. reflections sigma_m U with eigenvalue -1, may tie with it to rounding).
    at_vertex = np.eye(2) - (1 - sigma_m) * HHAT @ gain.eta
    np.testing.assert_allclose(np.linalg.norm(at_vertex, 2), gain.bound, rtol=1e-12)


@pytest.mark.parametrize("sigma_m", [0.0, 0.2, 0.5, 0.9])
def test_scalar_target_range(sigma_m):
    """(5.24) for F = lambda I holds exactly on (-(1 - sigma_m)/(1 + sigma_m), 1) (ILC-NOTES 4)."""
    low = -(1 - sigma_m) / (1 + sigma_m)
    inside = np.linspace(low, 1, 23)[1:-1]
    outside = np.concatenate([np.linspace(-1.5, low - 1e-9, 5), np.linspace(1.0 + 1e-9, 1.8, 5)])
    for lam in inside:
        gain = eta_from_target(HHAT, lam, sigma_m=sigma_m, samples=2)
        assert gain.bound < 1 and gain.robust
    for lam in outside:
        gain = eta_from_target(HHAT, lam, sigma_m=sigma_m, samples=2)
        assert gain.bound >= 1 and not gain.robust
    for lam in (low, 1.0):  # the ends: bound = 1 up to rounding
        np.testing.assert_allclose(eta_from_target(HHAT, lam, sigma_m=sigma_m, samples=2).bound,
                                   1.0, rtol=0, atol=1e-12)


def test_non_normal_target_uses_singular_value_form():
    """Nilpotent F: the eigenvalue form would claim sigma_m, but sampled plants reach ~sqrt(2 sigma_m)."""
    F = np.array([[0.0, 2.0], [0.0, 0.0]])
    sigma_m = 0.1
    gain = eta_from_target(HHAT, F, sigma_m=sigma_m, samples=4000, seed=1)
    assert not gain.normal and gain.bound_form == "singular_value"
    np.testing.assert_allclose(gain.bound, 2.0 + sigma_m * np.linalg.norm(np.eye(2) - F, 2),
                               rtol=1e-12)
    eigenvalue_form = 0.0 + sigma_m * 1.0
    assert gain.sampled_worst_case.spectral_radius > 3 * eigenvalue_form  # why the SV form is needed
    assert gain.sampled_worst_case.max_singular_value <= gain.bound + 1e-12
    assert not gain.robust


def test_noise_amplification_against_lyapunov_and_monte_carlo():
    """Symmetric F, non-isotropic W: closed form = Stein equation = seeded Monte Carlo."""
    F = NORMAL_TARGETS["symmetric"]
    W = np.array([[1.0, 0.3], [0.3, 2.0]])
    gain = eta_from_target(HHAT, F, sigma_m=0.1, W=W)
    G = np.eye(2) - F
    X = solve_discrete_lyapunov(F, G @ W @ G.T)
    np.testing.assert_allclose(gain.noise_amplification, np.trace(W + X) / np.trace(W), rtol=1e-10)
    # Monte Carlo of u <- u + eta e, e = -hhat u - w (ILC-NOTES 5): 4000 chains, 60 trials.
    rng = np.random.default_rng(2024)
    chol = np.linalg.cholesky(W)
    u = np.zeros((4000, 2))
    for _ in range(60):
        e = -u @ HHAT.T - rng.standard_normal((4000, 2)) @ chol.T
        u = u + e @ gain.eta.T
    sigma_e = np.cov(e.T)
    np.testing.assert_allclose(np.trace(sigma_e) / np.trace(W), gain.noise_amplification, rtol=0.05)
    # F = lambda I: 2 / (1 + lambda) whatever W is.
    np.testing.assert_allclose(eta_from_target(HHAT, 0.4, sigma_m=0.1, W=W).noise_amplification,
                               2 / 1.4, rtol=1e-12)


@pytest.mark.parametrize("hhat, F, kwargs, error, match", [
    (np.ones((2, 3)), 0.0, {"sigma_m": 0.1}, DimensionError, "hhat.*square"),
    (np.array([[1.0, 2.0], [2.0, 4.0]]), 0.0, {"sigma_m": 0.1}, SpecError, "hhat.*invertible"),
    (HHAT, 0.0, {"sigma_m": 1.0}, SpecError, r"sigma_m.*\[0, 1\)"),
    (HHAT, 0.0, {"sigma_m": -0.1}, SpecError, "sigma_m"),
    (HHAT, 0.0, {"sigma_m": float("nan")}, SpecError, "sigma_m"),
    (HHAT, np.eye(3), {"sigma_m": 0.1}, DimensionError, r"F.*\(2, 2\)"),
    (HHAT, np.eye(2) * 1j, {"sigma_m": 0.1}, SpecError, "F.*real"),
    (HHAT, 0.0, {"sigma_m": 0.1, "samples": 1}, SpecError, "samples"),
    (HHAT, 0.0, {"sigma_m": 0.1, "W": -np.eye(2)}, SpecError, "W.*semi-definite"),
])
def test_eta_from_target_input_errors(hhat, F, kwargs, error, match):
    with pytest.raises(error, match=match):
        eta_from_target(hhat, F, **kwargs)


# -- design_target ----------------------------------------------------------------------------------

def _closed_form_lambda(noise_weight, sigma_m, rate_limit):
    """Stationary point of lambda + sigma_m (1 - lambda) + nu 2/(1 + lambda) on lambda >= 0, clipped."""
    high = (rate_limit - sigma_m) / (1 - sigma_m)
    return float(np.clip(np.sqrt(2 * noise_weight / (1 - sigma_m)) - 1, 0.0, high))


@pytest.mark.parametrize("sigma_m", [0.05, 0.4])
def test_zero_noise_weight_is_fastest_robust_target(sigma_m):
    design = design_target(HHAT, sigma_m=sigma_m, noise_weight=0.0)
    np.testing.assert_allclose(design.F, np.zeros((2, 2)), atol=1e-9)  # min of |l| + s|1 - l|
    np.testing.assert_allclose(design.bound, sigma_m, atol=1e-9)
    np.testing.assert_allclose(design.noise_amplification, 2.0, atol=1e-8)  # deadbeat doubles W
    assert design.robust and design.bound < 1


def test_noise_weight_slows_learning_monotonically():
    sigma_m, rate_limit = 0.2, 0.99
    weights = [0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 2.0]
    designs = [design_target(HHAT, sigma_m=sigma_m, noise_weight=w, rate_limit=rate_limit)
               for w in weights]
    lams = [float(d.F[0, 0]) for d in designs]
    for w, lam, d in zip(weights, lams, designs):
        np.testing.assert_allclose(lam, _closed_form_lambda(w, sigma_m, rate_limit), atol=1e-6)
        np.testing.assert_allclose(d.F, lam * np.eye(2), atol=0)
        assert d.bound <= rate_limit + 1e-12 and d.bound < 1 and d.robust
        np.testing.assert_allclose(d.objective_value, d.bound + w * d.noise_amplification,
                                   rtol=1e-12)
    assert all(b >= a for a, b in zip(lams, lams[1:]))
    # Deadbeat stays optimal up to nu = (1 - sigma_m)/2 = 0.4 (the kink of |lambda| at 0), then
    # lambda grows strictly.
    assert lams[0] == lams[1] == 0.0
    assert all(b > a for a, b in zip(lams[2:], lams[3:]))
    amps = [d.noise_amplification for d in designs]
    bounds = [d.bound for d in designs]
    assert all(b <= a + 1e-12 for a, b in zip(amps, amps[1:]))  # less amplification ...
    assert all(b >= a - 1e-12 for a, b in zip(bounds, bounds[1:]))  # ... for a slower rate


def test_heavy_noise_weight_stops_at_rate_limit():
    """nu >= 2 (1 - sigma_m): J decreases up to lambda -> 1; the design stops at rate_limit."""
    design = design_target(HHAT, sigma_m=0.2, noise_weight=5.0, rate_limit=0.95)
    np.testing.assert_allclose(design.bound, 0.95, atol=1e-9)


def test_tradeoff_points_match_formulas():
    sigma_m, nu = 0.3, 0.8
    design = design_target(HHAT, sigma_m=sigma_m, noise_weight=nu, points=21)
    assert len(design.tradeoff) == 21
    for lam, bound, amp in design.tradeoff:
        np.testing.assert_allclose(bound, abs(lam) + sigma_m * abs(1 - lam), rtol=1e-12)
        np.testing.assert_allclose(amp, 2 / (1 + lam), rtol=1e-12)
        assert bound <= design.rate_limit + 1e-12
        assert design.objective_value <= bound + nu * amp + 1e-12  # the optimum beats the grid
    for lam, bound, amp in design.tradeoff[::5]:
        check = eta_from_target(HHAT, lam, sigma_m=sigma_m, samples=2)
        np.testing.assert_allclose([check.bound, check.noise_amplification], [bound, amp],
                                   rtol=1e-12)
    assert design.solver.startswith("scipy") and design.iterations > 0


@pytest.mark.parametrize("structure", ["diagonal", "symmetric"])
def test_structured_designs_cannot_beat_scalar(structure):
    """No diagonal/symmetric F found by an independent search does better than lambda* I."""
    sigma_m, nu, rate_limit = 0.2, 0.7, 0.99
    W = np.diag([1.0, 5.0])
    design = design_target(HHAT, sigma_m=sigma_m, noise_weight=nu, structure=structure, W=W)
    scalar = design_target(HHAT, sigma_m=sigma_m, noise_weight=nu, W=W)
    assert design.structure == structure
    np.testing.assert_allclose(design.F, scalar.F, atol=0)
    V = _rotation(0.4) if structure == "symmetric" else np.eye(2)

    def objective(lam):
        # (5.24) and the Stein-equation amplification, computed here without the module.
        if np.max(np.abs(lam)) >= 1:
            return np.inf
        F = V @ np.diag(lam) @ V.T
        bound = np.max(np.abs(lam)) + sigma_m * np.max(np.abs(1 - lam))
        X = solve_discrete_lyapunov(F, (np.eye(2) - F) @ W @ (np.eye(2) - F).T)
        amplification = np.trace(W + X) / np.trace(W)
        return bound + nu * amplification + 1e3 * max(bound - rate_limit, 0)

    rng = np.random.default_rng(8)
    for x0 in rng.uniform(-0.3, 0.9, size=(4, 2)):
        run = minimize(objective, x0, method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12})
        assert run.fun >= design.objective_value - 1e-9


@pytest.mark.parametrize("kwargs, error, match", [
    ({"sigma_m": 0.5, "noise_weight": 0.1, "rate_limit": 0.4}, InfeasibleDesign, "rate_limit"),
    ({"sigma_m": 0.1, "noise_weight": -1.0}, SpecError, "noise_weight"),
    ({"sigma_m": 0.1, "noise_weight": 0.1, "structure": "full"}, SpecError,
     "structure.*'scalar'"),
    ({"sigma_m": 1.2, "noise_weight": 0.1}, SpecError, "sigma_m"),
    ({"sigma_m": 0.1, "noise_weight": 0.1, "rate_limit": 1.0}, SpecError, "rate_limit"),
    ({"sigma_m": 0.1, "noise_weight": 0.1, "points": 1}, SpecError, "points"),
    ({"sigma_m": 0.1, "noise_weight": 0.1, "W": np.eye(3)}, DimensionError, "W"),
])
def test_design_target_input_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        design_target(HHAT, **kwargs)


@pytest.mark.parametrize("hhat, error, match", [
    (np.ones((1, 2)), DimensionError, "square"),
    (np.zeros((2, 2)), SpecError, "invertible"),
])
def test_design_target_bad_hhat(hhat, error, match):
    with pytest.raises(error, match=match):
        design_target(hhat, sigma_m=0.1, noise_weight=0.1)
