"""What the robust gains of :mod:`optilc.synthesis.robust` return and how their inputs are
checked: the result dataclasses (:class:`RobustCertificate`, :class:`RobustGain`,
:class:`SampledWorstCase`, :class:`TargetGain`), the tolerances their certificates are checked
to, and the input checks shared by :func:`~optilc.synthesis.robust.robust_eta` and the
target-dynamics designs."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError

#: A recomputed per-vertex contraction may exceed the reported rate by at most this much.
CERTIFICATE_TOLERANCE = 1e-6

#: F counts as normal when ||F F' - F' F||_F <= NORMALITY_TOLERANCE ||F||_F^2.
NORMALITY_TOLERANCE = 1e-12

#: hhat with a larger condition number is treated as singular.
HHAT_CONDITION_LIMIT = 1e12


# -- results -----------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True, eq=False)
class RobustCertificate:
    """What :func:`robust_eta` proves about ``I - h eta``, recomputed in numpy (read-only arrays).

    Attributes
    ----------
    statement : str
        The claim in words: which bound, for which set of plants, in which norm.
    plants : int
        Number of vertices p; the claim covers their convex hull.
    lyapunov : (ny, ny) ndarray
        The Lyapunov matrix P > 0 of the proof, ``||e||_P^2 = e' P e``: ``Q^{-1}`` of the LMI
        for ``"spectral_radius"``, the identity for ``"singular_value"`` (2-norm contraction).
    lyapunov_condition : float
        Condition number of P.
    contraction : (p,) ndarray
        Per vertex, the P-norm contraction factor ::

            c_i = ||P^{1/2} (I - h_i eta) P^{-1/2}||_2
                = sqrt(lambda_max(P^{-1/2} (I - h_i eta)' P (I - h_i eta) P^{-1/2}))

        checked ``<= rate + CERTIFICATE_TOLERANCE``.
    spectral_radius : (p,) ndarray
        ``rho(I - h_i eta)`` per vertex (``<= contraction``).
    max_singular_value : (p,) ndarray
        ``||I - h_i eta||_2`` per vertex (the monotone 2-norm rate; may exceed 1 for a
        spectral-radius design).
    """

    statement: str
    plants: int
    lyapunov: np.ndarray
    lyapunov_condition: float
    contraction: np.ndarray
    spectral_radius: np.ndarray
    max_singular_value: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class RobustGain:
    """A robust per-sample learning gain from :func:`robust_eta` (read-only arrays).

    Attributes
    ----------
    eta : (nu, ny) ndarray
        The gain; the lifted law is ``A = I kron eta``.
    rate : float
        The proven bound g: ``"spectral_radius"``, the smallest bisection level g at which a
        Lyapunov certificate was found and verified, so ``c_i <= g`` for every vertex;
        ``"singular_value"``, ``max_i ||I - h_i eta||_2`` recomputed in numpy. Always < 1.
    objective : str
        ``"spectral_radius"`` or ``"singular_value"``.
    certificate : RobustCertificate
    vertices : tuple of (ny, nu) ndarray
        The plant set, as given.
    lower : float
        ``"spectral_radius"``: the largest bisection level at which no certificate was found
        (0 if none was rejected), so the LMI optimum lies in ``[lower, rate]`` up to solver
        accuracy and ``rate - lower < tolerance``. ``"singular_value"``: the solver's optimal
        value (``rate`` agrees with it to CERTIFICATE_TOLERANCE).
    tolerance : float
        Bisection width asked for.
    solver : str
        The solver that produced the certificate ("CLARABEL" or "SCS").
    status : str
        Its status for that solve ("optimal" or "optimal_inaccurate"; the latter only with a
        certificate that passed the numpy check).
    solve_time : float
        Wall-clock seconds of all solves (bisection included).
    iterations : int
        Solver iterations summed over all solves (interior-point or ADMM iterations).
    solves : int
        Number of conic solves (bisection levels times solvers tried).
    """

    eta: np.ndarray
    rate: float
    objective: str
    certificate: RobustCertificate
    vertices: tuple
    lower: float
    tolerance: float
    solver: str
    status: str
    solve_time: float
    iterations: int
    solves: int


@dataclass(frozen=True, kw_only=True, eq=False)
class SampledWorstCase:
    """Worst case of ``I - h eta`` over sampled plants ``h = (I + Delta) hhat``, ||Delta||_2 = sigma_m.

    A lower estimate of the true worst case over the ball (sampling can miss the maximiser); each
    sample is evaluated exactly. The samples are ``Delta = +sigma_m I``, ``-sigma_m I``, then
    alternately ``sigma_m U`` (U a Haar-random orthogonal matrix: the extreme points of the
    spectral-norm ball, where the convex ``||.||_2`` peaks) and ``sigma_m G / ||G||_2`` (G
    standard Gaussian), from ``numpy.random.default_rng(seed)``.

    Attributes
    ----------
    spectral_radius, max_singular_value : float
        ``max rho(I - h eta)`` and ``max ||I - h eta||_2`` over the samples.
    delta_spectral_radius, delta_max_singular_value : (n, n) ndarray
        The Delta attaining each maximum.
    samples : int
        Number of Delta evaluated (the two vertices included).
    seed : int
    """

    spectral_radius: float
    max_singular_value: float
    delta_spectral_radius: np.ndarray
    delta_max_singular_value: np.ndarray
    samples: int
    seed: int


@dataclass(frozen=True, kw_only=True, eq=False)
class TargetGain:
    """A target-dynamics gain ``eta = hhat^{-1} (I - F)`` and its robustness (read-only arrays).

    Attributes
    ----------
    eta : (n, n) ndarray
        The gain; nominally ``I - hhat eta = F``.
    F : (n, n) ndarray
        Target per-sample iteration dynamics.
    hhat : (n, n) ndarray
        Nominal first Markov block.
    sigma_m : float
        Bound on ``||Delta||_2`` for the true ``h = (I + Delta) hhat``.
    eigenvalues : (n,) complex ndarray
        Eigenvalues of F.
    normal : bool
        Whether ``F F' = F' F`` (to NORMALITY_TOLERANCE, relative).
    bound_form : str
        ``"eigenvalue"`` (normal F): ``max|lambda(F)| + sigma_m max|1 - lambda(F)|`` (5.24);
        ``"singular_value"`` (otherwise): ``||F||_2 + sigma_m ||I - F||_2``.
    bound : float
        That bound on ``||I - h eta||_2`` (hence on ``rho(I - h eta)``) for every h of the set.
    robust : bool
        ``bound < 1``: robust monotone (2-norm) convergence of the per-sample error.
    nominal_spectral_radius, nominal_max_singular_value : float
        ``rho(F)`` and ``||F||_2``.
    sampled_worst_case : SampledWorstCase
    noise_amplification : float
        ``trace(Sigma_e) / trace(W)`` of the nominal per-sample iteration under trial-to-trial
        noise of covariance W (:func:`design_target`, Notes); ``inf`` when ``rho(F) >= 1``.
    noise_covariance : (n, n) ndarray
        The W used (identity unless given).
    structure : str or None
        Family F was chosen from (:func:`design_target`); None for :func:`eta_from_target`.
    noise_weight : float or None
        Weight of the amplification in the design objective; None for :func:`eta_from_target`.
    objective_value : float or None
        ``bound + noise_weight * noise_amplification`` at the design; None if not designed.
    rate_limit : float or None
        Largest bound the design allowed.
    tradeoff : tuple of (float, float, float) or None
        ``(lambda, bound, noise_amplification)`` along ``F = lambda I`` over the allowed range,
        for a report curve; None for :func:`eta_from_target`.
    solver : str
        ``"closed form"`` (:func:`eta_from_target`) or
        ``"scipy.optimize.minimize_scalar(bounded)"`` (:func:`design_target`).
    status : str
        ``"computed"`` or the optimiser's message.
    solve_time : float
        Wall-clock seconds, sampling included.
    iterations : int
        Objective evaluations of the design search (0 for the closed form).
    """

    eta: np.ndarray
    F: np.ndarray
    hhat: np.ndarray
    sigma_m: float
    eigenvalues: np.ndarray
    normal: bool
    bound_form: str
    bound: float
    robust: bool
    nominal_spectral_radius: float
    nominal_max_singular_value: float
    sampled_worst_case: SampledWorstCase
    noise_amplification: float
    noise_covariance: np.ndarray
    structure: str | None = None
    noise_weight: float | None = None
    objective_value: float | None = None
    rate_limit: float | None = None
    tradeoff: tuple | None = None
    solver: str = "closed form"
    status: str = "computed"
    solve_time: float = 0.0
    iterations: int = 0


# -- input checks -------------------------------------------------------------------------------

def _readonly(array) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


def _as_matrix(value, name: str, *, allow_scalar: bool = True) -> np.ndarray:
    array = np.asarray(value)
    if np.iscomplexobj(array):
        raise SpecError(f"{name}: expected real entries, got a complex array")
    try:
        array = array.astype(float)
    except (TypeError, ValueError):
        raise SpecError(f"{name}: expected a real matrix, got {value!r}") from None
    if array.ndim == 0 and allow_scalar:
        array = array.reshape(1, 1)
    if array.ndim != 2:
        raise DimensionError(f"{name}: expected a 2-D (rows, columns) matrix"
                             f"{' or a number' if allow_scalar else ''}, got shape {array.shape}")
    if array.size == 0:
        raise DimensionError(f"{name}: expected a non-empty matrix, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise SpecError(f"{name}: expected finite entries, got {array.tolist()}")
    return array


def _check_vertices(vertices) -> list[np.ndarray]:
    if isinstance(vertices, np.ndarray) and vertices.ndim < 3:
        raise DimensionError(f"vertices: expected a list of (ny, nu) blocks or a (p, ny, nu) "
                             f"array, got an array of shape {vertices.shape}")
    try:
        items = list(vertices)
    except TypeError:
        raise SpecError(f"vertices: expected a list of (ny, nu) first Markov blocks, got "
                        f"{vertices!r}") from None
    if not items:
        raise SpecError("vertices: expected at least one (ny, nu) first Markov block, got an "
                        "empty list")
    blocks = [_as_matrix(h, f"vertices[{i}]") for i, h in enumerate(items)]
    for i, h in enumerate(blocks[1:], start=1):
        if h.shape != blocks[0].shape:
            raise DimensionError(f"vertices[{i}]: has shape {h.shape}; expected "
                                 f"{blocks[0].shape} like vertices[0]")
    return blocks


def _check_hhat(hhat) -> np.ndarray:
    hhat = _as_matrix(hhat, "hhat")
    if hhat.shape[0] != hhat.shape[1]:
        raise DimensionError(f"hhat: expected a square (n, n) first Markov block, got shape "
                             f"{hhat.shape}; eta = hhat^-1 (I - F) needs ny = nu")
    condition = np.linalg.cond(hhat)
    if not condition <= HHAT_CONDITION_LIMIT:
        raise SpecError(f"hhat: expected an invertible first Markov block, got a singular one "
                        f"(condition number {condition:.3g} > {HHAT_CONDITION_LIMIT:g}); check the "
                        f"delay m (a zero first block means the delay is longer)")
    return hhat


def _check_square(value, n: int, name: str, *, allow_scalar: bool) -> np.ndarray:
    array = np.asarray(value)
    if allow_scalar and array.ndim == 0:
        scalar = _as_matrix(array, name)[0, 0]
        return scalar * np.eye(n)
    array = _as_matrix(value, name, allow_scalar=False)
    if array.shape != (n, n):
        raise DimensionError(f"{name}: expected shape {(n, n)} to match hhat, got {array.shape}")
    return array


def _check_covariance(W, n: int) -> np.ndarray:
    if W is None:
        return np.eye(n)
    W = _check_square(W, n, "W", allow_scalar=True)
    scale = max(float(np.max(np.abs(W))), 1e-300)
    if not np.allclose(W, W.T, rtol=0, atol=1e-12 * scale):
        raise SpecError("W: expected a symmetric covariance matrix, got an asymmetric one")
    W = 0.5 * (W + W.T)
    eigenvalues = np.linalg.eigvalsh(W)
    if eigenvalues[0] < -1e-12 * scale or not np.trace(W) > 0:
        raise SpecError(f"W: expected a positive semi-definite covariance with positive trace, "
                        f"got eigenvalues {eigenvalues.tolist()}")
    return W


def _check_real(value, name: str) -> float:
    if isinstance(value, bool):
        raise SpecError(f"{name}: expected a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SpecError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise SpecError(f"{name}: expected a finite number, got {value!r}")
    return number


def _check_sigma_m(sigma_m) -> float:
    number = _check_real(sigma_m, "sigma_m")
    if not 0 <= number < 1:
        raise SpecError(f"sigma_m: expected a relative error bound in [0, 1), got {sigma_m!r} "
                        f"(at sigma_m >= 1 the plant's gain may vanish and no eta is robust)")
    return number


def _check_samples(samples) -> int:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise SpecError(f"samples: expected an integer >= 2 (the two vertices +-sigma_m I come "
                        f"first), got {samples!r}")
    return int(samples)


def _check_tolerance(tolerance) -> float:
    number = _check_real(tolerance, "tolerance")
    if not 0 < number < 0.5:
        raise SpecError(f"tolerance: expected a bisection width in (0, 0.5), got {tolerance!r}")
    return number


def _check_choice(value, choices: tuple[str, ...], name: str) -> str:
    if value not in choices:
        raise SpecError(f"{name}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
    return value
