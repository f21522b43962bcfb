"""Target-dynamics gains (ILC-NOTES section 5, [SA] (5.22)-(5.27)): :func:`eta_from_target`
(``eta = hhat^{-1} (I - F)`` with its robust bound and sampled worst case for a relative error
bound sigma_m) and :func:`design_target` (choose F against noise amplification). The results
are the dataclasses of :mod:`optilc.synthesis.robust_certificates`."""

from __future__ import annotations

import math
import time

import numpy as np

from optilc.errors import InfeasibleDesign, SolverFailure, SpecError
from optilc.synthesis.robust_certificates import (
    NORMALITY_TOLERANCE,
    SampledWorstCase,
    TargetGain,
    _check_choice,
    _check_covariance,
    _check_hhat,
    _check_real,
    _check_samples,
    _check_sigma_m,
    _check_square,
    _readonly,
)

STRUCTURES = ("scalar", "diagonal", "symmetric")


# -- target dynamics ----------------------------------------------------------------------------

def eta_from_target(hhat, F, *, sigma_m: float, samples: int = 2000, seed: int = 0,
                    W=None) -> TargetGain:
    """Gain with target per-sample dynamics F, and its robustness to ``||Delta||_2 <= sigma_m``.

    ``eta = hhat^{-1} (I - F)`` makes the nominal per-sample error map ``I - hhat eta = F``.
    With the true block ``h = (I + Delta) hhat`` (output-multiplicative error) ::

        I - h eta = F - Delta (I - F)                                            (5.22)-(5.23)
        ||I - h eta||_2 <= ||F||_2 + sigma_m ||I - F||_2

    and for normal F (symmetric, diagonal, ...), ``||F||_2 = max|lambda_i|`` and
    ``||I - F||_2 = max|1 - lambda_i|``, which is (5.24) ::

        max_i |lambda_i| + sigma_m max_i |1 - lambda_i| < 1.

    Parameters
    ----------
    hhat : (n, n) array_like
        Nominal first Markov block, square and invertible (a number is 1 x 1).
    F : (n, n) array_like or float
        Target dynamics, real; a number lambda means ``lambda I``.
    sigma_m : float
        Relative error bound, ``0 <= sigma_m < 1``.
    samples : int
        Number of Delta for the sampled worst case (at least 2: the vertices ``+-sigma_m I``).
    seed : int
        Seed of ``numpy.random.default_rng`` for the samples.
    W : (n, n) array_like, optional
        Covariance of the trial-to-trial noise for ``noise_amplification``; identity if None.

    Returns
    -------
    TargetGain

    Raises
    ------
    SpecError
        sigma_m outside [0, 1), hhat singular, non-finite or complex entries, bad samples or W.
    DimensionError
        hhat not square, F or W not n x n.

    Notes
    -----
    The eigenvalue form is a bound only for normal F and output-multiplicative error;
    otherwise the singular-value form is used (``bound_form`` says which). Counterexamples exist
    otherwise (ILC-NOTES section 4): a nilpotent F with a large off-diagonal entry has
    ``max|lambda| = 0`` but ``rho(F - Delta (I - F))`` of order ``sqrt(||F|| sigma_m)``. The
    bound is conservative; ``sampled_worst_case`` shows by how much.
    """
    start = time.perf_counter()
    hhat = _check_hhat(hhat)
    n = hhat.shape[0]
    F = _check_square(F, n, "F", allow_scalar=True)
    sigma_m = _check_sigma_m(sigma_m)
    W = _check_covariance(W, n)
    samples = _check_samples(samples)
    fields = _target_fields(hhat, F, sigma_m, samples, int(seed), W)
    return TargetGain(**fields, solve_time=time.perf_counter() - start)


def design_target(hhat, *, sigma_m: float, noise_weight: float, structure: str = "scalar", W=None,
                  rate_limit: float = 0.99, points: int = 41, samples: int = 2000,
                  seed: int = 0) -> TargetGain:
    """Choose the target dynamics F trading the robust rate bound against noise amplification.

    Minimises, over F of the given structure with ``bound(F) <= rate_limit < 1`` (5.24), ::

        J(F) = bound(F) + noise_weight * amplification(F)

        bound(F)         = max_i |lambda_i| + sigma_m max_i |1 - lambda_i|       (5.24)
        amplification(F) = sum_i wt_i 2 / (1 + lambda_i) / sum_i wt_i

    with ``wt = diag(V' W V)`` for ``F = V diag(lambda) V'`` (for ``F = lambda I`` simply
    ``2 / (1 + lambda)``), and returns ``eta = hhat^{-1} (I - F)`` as :func:`eta_from_target`.

    Parameters
    ----------
    hhat : (n, n) array_like
        Nominal first Markov block, square and invertible.
    sigma_m : float
        Relative (output-multiplicative) error bound, ``0 <= sigma_m < 1``.
    noise_weight : float
        Weight ``>= 0`` of the amplification; 0 gives the fastest robust F (``F = 0``, bound
        sigma_m). Deadbeat ``F = 0`` stays optimal up to ``noise_weight = (1 - sigma_m)/2``;
        beyond, larger weights give slower learning (larger lambda) and less amplification.
    structure : {"scalar", "diagonal", "symmetric"}
        Family of F searched; all three have the same optimum ``F = lambda* I`` (Notes).
    W : (n, n) array_like, optional
        Trial-to-trial noise covariance (symmetric PSD); identity if None.
    rate_limit : float
        Largest robust bound allowed, ``sigma_m < rate_limit < 1``. Needed because for
        ``noise_weight >= 2 (1 - sigma_m)`` the objective decreases all the way to lambda -> 1,
        where learning stops; the strict (5.24) alone has no minimiser there.
    points : int
        Number of points of the ``tradeoff`` curve (``>= 2``).
    samples, seed : int
        For the sampled worst case, as in :func:`eta_from_target`.

    Returns
    -------
    TargetGain
        With ``structure``, ``noise_weight``, ``objective_value``, ``rate_limit`` and
        ``tradeoff`` filled in.

    Raises
    ------
    SpecError
        Bad sigma_m, noise_weight, structure, rate_limit, points, W; singular hhat.
    DimensionError
        hhat not square, W not n x n.
    InfeasibleDesign
        ``rate_limit <= sigma_m``: the smallest bound of any F is sigma_m (at F = 0).
    SolverFailure
        The scalar search did not converge or its result violates the rate limit.

    Notes
    -----
    *Noise amplification (our derivation from ILC-NOTES section 5).* For the per-sample
    iteration with the nominal plant, ``u~_{k+1} = (I - eta h) u~_k - eta w_k`` and
    ``e_k = -h u~_k - w_k``, so with ``G = h eta = I - F`` the stationary covariance is
    ``Sigma_e = W + X``, ``X = F X F' + G W G'``. Scalar (or ``F = lambda I``): ``X = (1 -
    lambda)^2 W / (1 - lambda^2)``, so ``Sigma_e = 2 W / (2 - eta h) = 2 W / (1 + lambda)``
    (deadbeat lambda = 0 doubles the noise, lambda -> 1 leaves it at W). For symmetric
    ``F = V diag(lambda) V'`` the same holds per eigen-direction for the trace, giving the
    weighted mean above. This is the per-sample map only: the lifted trial's covariance also
    depends on the later Markov blocks (:func:`optilc.noise_covariance`).

    *Why a scalar F is optimal for every structure.* Both terms of the bound depend on the
    eigenvalues only through ``max_i |lambda_i|`` and ``max_i (1 - lambda_i)`` (all
    ``|lambda_i| < 1``), and the amplification is decreasing in every lambda_i. Replacing every
    lambda_i by ``lambda_max`` does not increase ``max|lambda|`` nor ``1 - lambda_min``, and does
    not increase the amplification, so ``F = lambda_max I`` is at least as good. The search is
    therefore a 1-D bounded one over ``lambda in [-(L - sigma_m)/(1 + sigma_m),
    (L - sigma_m)/(1 - sigma_m)]`` (``L = rate_limit``), on which J is convex: Brent's bounded
    method, plus the interval ends and the kink lambda = 0 as candidates. (Closed form, used only
    in the tests: ``lambda* = clip(sqrt(2 nu / (1 - sigma_m)) - 1, 0, (L - sigma_m)/(1 - sigma_m))``.)
    """
    from scipy.optimize import minimize_scalar

    start = time.perf_counter()
    hhat = _check_hhat(hhat)
    n = hhat.shape[0]
    sigma_m = _check_sigma_m(sigma_m)
    noise_weight = _check_real(noise_weight, "noise_weight")
    if noise_weight < 0:
        raise SpecError(f"noise_weight: expected a number >= 0, got {noise_weight!r}")
    structure = _check_choice(structure, STRUCTURES, "structure")
    W = _check_covariance(W, n)
    rate_limit = _check_real(rate_limit, "rate_limit")
    if not 0 < rate_limit < 1:
        raise SpecError(f"rate_limit: expected a number in (0, 1), got {rate_limit!r}")
    if rate_limit <= sigma_m:
        raise InfeasibleDesign(
            f"rate_limit = {rate_limit:g} <= sigma_m = {sigma_m:g}: the smallest robust bound of "
            f"any F is sigma_m (at F = 0, deadbeat), so no F meets the limit; raise rate_limit "
            f"or reduce the model error")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise SpecError(f"points: expected an integer >= 2, got {points!r}")
    samples = _check_samples(samples)

    lam_lo = -(rate_limit - sigma_m) / (1 + sigma_m)
    lam_hi = (rate_limit - sigma_m) / (1 - sigma_m)

    def objective(lam: float) -> float:
        return _scalar_bound(lam, sigma_m) + noise_weight * 2.0 / (1.0 + lam)

    search = minimize_scalar(objective, bounds=(lam_lo, lam_hi), method="bounded",
                             options={"xatol": 1e-12, "maxiter": 500})
    if not (search.success and math.isfinite(search.fun)):
        raise SolverFailure(f"design_target: the bounded scalar search failed ({search.message}); "
                            f"hint: check sigma_m and noise_weight")
    candidates = [float(search.x), lam_lo, lam_hi] + ([0.0] if lam_lo <= 0.0 <= lam_hi else [])
    lam = min(candidates, key=objective)
    F = lam * np.eye(n)
    fields = _target_fields(hhat, F, sigma_m, samples, int(seed), W)
    if not fields["bound"] <= rate_limit + 1e-12:
        raise SolverFailure(f"design_target: the chosen lambda = {lam:.9g} gives bound "
                            f"{fields['bound']:.9g} above rate_limit = {rate_limit:g}")
    grid = np.linspace(lam_lo, lam_hi, points)
    tradeoff = tuple((float(x), _scalar_bound(float(x), sigma_m), 2.0 / (1.0 + float(x)))
                     for x in grid)
    return TargetGain(**fields, structure=structure, noise_weight=noise_weight,
                      objective_value=fields["bound"] + noise_weight * fields["noise_amplification"],
                      rate_limit=rate_limit, tradeoff=tradeoff,
                      solver="scipy.optimize.minimize_scalar(bounded)", status=str(search.message),
                      solve_time=time.perf_counter() - start, iterations=int(search.nfev))


def _scalar_bound(lam: float, sigma_m: float) -> float:
    """(5.24) for F = lambda I: |lambda| + sigma_m |1 - lambda|."""
    return abs(lam) + sigma_m * abs(1.0 - lam)


def _target_fields(hhat, F, sigma_m, samples, seed, W) -> dict:
    n = hhat.shape[0]
    identity = np.eye(n)
    eta = np.linalg.solve(hhat, identity - F)
    eigenvalues = np.linalg.eigvals(F)
    commutator = F @ F.T - F.T @ F
    normal = bool(np.linalg.norm(commutator) <= NORMALITY_TOLERANCE * np.linalg.norm(F) ** 2)
    if normal:
        form = "eigenvalue"
        bound = float(np.max(np.abs(eigenvalues)) + sigma_m * np.max(np.abs(1.0 - eigenvalues)))
    else:
        form = "singular_value"
        bound = float(np.linalg.norm(F, 2) + sigma_m * np.linalg.norm(identity - F, 2))
    return {"eta": _readonly(eta), "F": _readonly(F), "hhat": _readonly(hhat), "sigma_m": sigma_m,
            "eigenvalues": _readonly(eigenvalues), "normal": normal, "bound_form": form,
            "bound": bound, "robust": bool(bound < 1.0),
            "nominal_spectral_radius": float(np.max(np.abs(eigenvalues))),
            "nominal_max_singular_value": float(np.linalg.norm(F, 2)),
            "sampled_worst_case": _sampled_worst_case(hhat, eta, sigma_m, samples, seed),
            "noise_amplification": _noise_amplification(F, W),
            "noise_covariance": _readonly(W)}


def _sampled_worst_case(hhat, eta, sigma_m, samples, seed) -> SampledWorstCase:
    """Exact rho and ||.||_2 of ``I - (I + Delta) hhat eta`` over seeded Delta, ||Delta||_2 = sigma_m."""
    n = hhat.shape[0]
    rng = np.random.default_rng(seed)
    deltas = np.empty((samples, n, n))
    deltas[0] = sigma_m * np.eye(n)
    deltas[1] = -sigma_m * np.eye(n)
    for k in range(2, samples):
        G = rng.standard_normal((n, n))
        if k % 2 == 0:
            # Haar orthogonal: QR of a Gaussian with the signs of R's diagonal moved into Q.
            U, R = np.linalg.qr(G)
            G = U * np.where(np.diag(R) < 0, -1.0, 1.0)
        deltas[k] = sigma_m * G / np.linalg.norm(G, 2)
    maps = np.eye(n) - (np.eye(n) + deltas) @ hhat @ eta
    rho = np.max(np.abs(np.linalg.eigvals(maps)), axis=1)
    sigma = np.linalg.norm(maps, ord=2, axis=(1, 2))
    i_rho, i_sigma = int(np.argmax(rho)), int(np.argmax(sigma))
    return SampledWorstCase(spectral_radius=float(rho[i_rho]),
                            max_singular_value=float(sigma[i_sigma]),
                            delta_spectral_radius=_readonly(deltas[i_rho]),
                            delta_max_singular_value=_readonly(deltas[i_sigma]),
                            samples=samples, seed=seed)


def _noise_amplification(F: np.ndarray, W: np.ndarray) -> float:
    """trace(Sigma_e)/trace(W) of ``e_{k+1} = F e_k + (noise)``, nominal plant (design_target Notes)."""
    n = F.shape[0]
    if np.max(np.abs(np.linalg.eigvals(F))) >= 1.0:
        return math.inf
    if np.allclose(F, F.T, rtol=0, atol=NORMALITY_TOLERANCE * max(1.0, np.linalg.norm(F))):
        lam, V = np.linalg.eigh(0.5 * (F + F.T))
        weights = np.einsum("ij,jk,ki->i", V.T, W, V)
        return float(np.sum(weights * 2.0 / (1.0 + lam)) / np.sum(weights))
    from scipy.linalg import solve_discrete_lyapunov

    G = np.eye(n) - F
    X = solve_discrete_lyapunov(F, G @ W @ G.T)
    return float(np.trace(W + X) / np.trace(W))
