"""Delay and first Markov parameters from one recorded trial (ILC-NOTES section 2, issue 4).

A trial that starts at rest (``u(t) = 0`` for ``t < 0``) gives, for a system whose impulse
response is negligible after ``K`` samples,

    y(t) = sum_{k=0}^{K-1} h_k u(t-k) + e(t),   t = 0 .. N-1,

i.e. ``y = T(u) h + e`` with ``T`` the lower-triangular Toeplitz (convolution) regressor of the
input. The least-squares estimate, its covariance ``sigma^2 (T'T)^-1`` and a noise-aware
threshold ``z * se_k`` on every coefficient give the delay estimate: the first index whose
Markov parameter is distinguishable from the noise. Small leading parameters that the noise
hides (the example of [SA] in ILC-NOTES section 2) are *not* significant, so the estimate is
then the first *significant* index, not the true relative degree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.models.lifted import ZERO_MARKOV_RELATIVE_TOLERANCE

__all__ = ["MarkovEstimate", "convolution_regressor", "estimate_markov"]


@dataclass(frozen=True)
class MarkovEstimate:
    """Least-squares estimate of ``h_0 .. h_{K-1}`` from one input/output trial.

    Attributes
    ----------
    markov : (K, ny, nu) ndarray
        Estimated Markov parameters, the layout ``optilc.lift`` accepts.
    standard_errors : (K, ny, nu) ndarray
        Standard error of every entry of ``markov``.
    covariance : (K*ny*nu, K*ny*nu) ndarray
        Covariance of ``markov.ravel()`` (order: lag, output, input). Noise is taken
        independent between outputs, so entries of different outputs are uncorrelated.
    delay : int
        First lag ``k`` with a significant entry of ``h_k``.
    threshold : (K, ny, nu) ndarray
        ``max(z * se, round-off floor)``; an entry is significant when ``|h| > threshold``.
    significant : (K, ny, nu) ndarray of bool
        ``|markov| > threshold``.
    noise_std : (ny,) ndarray
        Output noise standard deviation used, given or estimated.
    noise_std_estimated : bool
        True when ``noise_std`` comes from the residual (unbiased, ``N - K*nu`` dof).
    condition_number : float
        2-norm condition number of the regressor ``T``.
    confidence : float
        Two-sided confidence level of the threshold.
    z : float
        Normal quantile ``Phi^-1(1 - (1 - confidence)/2)``.
    samples : int
        Number of recorded samples ``N``.
    statement : str
        One-sentence summary for a report.
    """

    markov: np.ndarray
    standard_errors: np.ndarray
    covariance: np.ndarray
    delay: int
    threshold: np.ndarray
    significant: np.ndarray
    noise_std: np.ndarray
    noise_std_estimated: bool
    condition_number: float
    confidence: float
    z: float
    samples: int
    statement: str

    @property
    def parameters(self) -> int:
        """Number ``K`` of estimated Markov parameters."""
        return self.markov.shape[0]

    @property
    def first_markov(self) -> np.ndarray:
        """(ny, nu) estimate of ``h_delay``, the diagonal block for the estimated delay."""
        return self.markov[self.delay]


def convolution_regressor(u: np.ndarray, parameters: int) -> np.ndarray:
    """Lower-triangular Toeplitz regressor ``T`` with ``y = T @ vec(h)`` for a trial from rest.

    Parameters
    ----------
    u : (N, nu) ndarray
        Input samples ``u(0) .. u(N-1)``; ``u(t) = 0`` for ``t < 0``.
    parameters : int
        Number ``K`` of Markov parameters.

    Returns
    -------
    (N, K*nu) ndarray
        Row ``t`` is ``[u(t)', u(t-1)', ..., u(t-K+1)']``, so ``y(t)' = T[t] @ Theta`` with
        ``Theta[k*nu + i, o] = h_k[o, i]``.
    """
    n, nu = u.shape
    regressor = np.zeros((n, parameters, nu))
    for k in range(min(parameters, n)):
        regressor[k:, k, :] = u[: n - k]
    return regressor.reshape(n, parameters * nu)


def estimate_markov(
    u: np.ndarray,
    y: np.ndarray,
    *,
    parameters: int,
    noise_std: float | None = None,
    confidence: float = 0.99,
) -> MarkovEstimate:
    """Estimate the delay and the first Markov parameters from one recorded trial.

    Least squares on ``y = T(u) h + e``: ``h = (T'T)^-1 T' y`` (computed by SVD),
    ``cov(h) = sigma^2 (T'T)^-1``, ``se_k = sqrt(diag cov)``, and the delay is the first ``k``
    with ``|h_k| > z se_k`` for ``z = Phi^-1(1 - (1 - confidence)/2)``.

    Parameters
    ----------
    u : (N,) or (N, nu) array_like
        Recorded input ``u(0) .. u(N-1)``; the system is at rest before ``t = 0``.
    y : (N,) or (N, ny) array_like
        Recorded output ``y(0) .. y(N-1)`` (same time base, not shifted by any delay).
    parameters : int
        Number ``K`` of Markov parameters ``h_0 .. h_{K-1}``. The model assumes ``h_k = 0`` for
        ``k >= K``: choose ``K`` beyond the settling of the impulse response, or the tail
        biases the estimate (and the residual-based noise estimate).
    noise_std : float or (ny,) array_like, optional
        Standard deviation of white output noise, per output. Default: estimated from the
        residual, ``sigma^2 = |y - T h|^2 / (N - K*nu)`` (unbiased).
    confidence : float
        Two-sided confidence of the significance test, in (0, 1).

    Returns
    -------
    MarkovEstimate

    Raises
    ------
    DimensionError
        If ``u`` and ``y`` have different lengths or are not 1-D/2-D.
    SpecError
        Too few samples (``N <= K*nu``), an input that is not exciting (rank-deficient ``T``),
        an invalid option, or no significant coefficient (delay undetermined).

    Notes
    -----
    The test is made coefficient by coefficient: with ``m`` true leading zeros, the chance
    that one of them is declared significant by noise alone is about ``m (1 - confidence)``.
    A coefficient below its threshold is *not shown* to be zero; it may be a small Markov
    parameter hidden by the noise (ILC-NOTES section 2). A floor of
    ``ZERO_MARKOV_RELATIVE_TOLERANCE * max|h|`` on the threshold keeps round-off in
    noise-free data from counting as significant. The normal quantile is used also when
    ``sigma`` is estimated; with few residual degrees of freedom the Student t quantile would
    be wider.

    References
    ----------
    L. Ljung, *System Identification: Theory for the User*, 2nd ed., 1999, sections 7.3 and 9.2.
    """
    parameters = _check_parameters(parameters)
    confidence = _check_confidence(confidence)
    u2, y2 = _check_signals(u, y)
    n, nu = u2.shape
    ny = y2.shape[1]
    width = parameters * nu
    if n <= width:
        raise SpecError(
            f"too few samples: {n} recorded, need more than parameters * inputs = {width} "
            "(record a longer trial or estimate fewer parameters)",
            path="u",
        )
    given_std = _check_noise_std(noise_std, ny)

    regressor = convolution_regressor(u2, parameters)
    left, singular, right_t = np.linalg.svd(regressor, full_matrices=False)
    rank_tolerance = singular[0] * max(regressor.shape) * np.finfo(float).eps if singular[0] > 0 else 0.0
    rank = int(np.sum(singular > rank_tolerance))
    if rank < width:
        raise SpecError(
            f"the input is not exciting enough: the convolution regressor has rank {rank}, "
            f"need {width} for {parameters} Markov parameters (use a richer input, e.g. a random "
            "or multisine signal that starts early in the trial and persists)",
            path="u",
        )
    condition_number = float(singular[0] / singular[-1])

    # Least squares through the SVD, stable for badly conditioned inputs: Theta = V S^-1 U' y.
    theta = right_t.T @ ((left.T @ y2) / singular[:, None])
    inverse_gram = (right_t.T / singular**2) @ right_t
    residual = y2 - regressor @ theta
    if given_std is None:
        std = np.sqrt(np.sum(residual**2, axis=0) / (n - width))
    else:
        std = given_std

    markov = theta.reshape(parameters, nu, ny).transpose(0, 2, 1)
    # Entry (k, o, i) has variance std[o]^2 * inverse_gram[(k, i), (k, i)].
    diag = np.diag(inverse_gram).reshape(parameters, nu)
    standard_errors = std[None, :, None] * np.sqrt(diag)[:, None, :]
    covariance = _full_covariance(inverse_gram, std, parameters, ny, nu)

    from scipy.stats import norm

    z = float(norm.ppf(1.0 - (1.0 - confidence) / 2.0))
    floor = ZERO_MARKOV_RELATIVE_TOLERANCE * float(np.max(np.abs(markov)))
    threshold = np.maximum(z * standard_errors, floor)
    significant = np.abs(markov) > threshold
    lags = np.flatnonzero(significant.reshape(parameters, -1).any(axis=1))
    if lags.size == 0:
        raise SpecError(
            f"delay undetermined: no Markov parameter of h_0 .. h_{parameters - 1} is significant "
            f"at {confidence:.3g} confidence (largest |h|/se = "
            f"{float(np.max(np.abs(markov) / np.where(standard_errors > 0, standard_errors, np.inf))):.3g}, "
            f"need > {z:.3g}); excite more (a larger input amplitude) or record a longer trial",
            path="u",
        )
    delay = int(lags[0])

    statement = _statement(
        markov, standard_errors, delay, z, confidence, std, given_std is None, n - width,
        condition_number,
    )
    return MarkovEstimate(
        markov=markov,
        standard_errors=standard_errors,
        covariance=covariance,
        delay=delay,
        threshold=threshold,
        significant=significant,
        noise_std=std,
        noise_std_estimated=given_std is None,
        condition_number=condition_number,
        confidence=confidence,
        z=z,
        samples=n,
        statement=statement,
    )


def _full_covariance(inverse_gram, std, parameters, ny, nu) -> np.ndarray:
    """Covariance of markov.ravel() (lag, output, input) from the per-output (k, i) blocks."""
    blocks = inverse_gram.reshape(parameters, nu, parameters, nu)
    # cov[(k,o,i),(l,p,j)] = delta_op std_o^2 G^-1[(k,i),(l,j)]
    full = np.einsum("kilj,op->koilpj", blocks, np.diag(std**2))
    size = parameters * ny * nu
    return full.reshape(size, size)


def _statement(markov, se, delay, z, confidence, std, estimated, dof, condition) -> str:
    first = np.unravel_index(np.argmax(np.abs(markov[delay]) / np.maximum(se[delay], 1e-300)),
                             markov[delay].shape)
    value = markov[delay][first]
    error = se[delay][first]
    siso = markov.shape[1] == markov.shape[2] == 1
    name = f"h_{delay}" if siso else f"h_{delay}[{first[0]}, {first[1]}]"
    hidden = (f"; h_0 .. h_{delay - 1} are within the noise (may be small, not shown zero)"
              if delay > 0 else "")
    source = f"estimated from the residual ({dof} dof)" if estimated else "given"
    noise = ", ".join(f"{s:.3g}" for s in std)
    return (
        f"estimated delay {delay} samples: {name} = {value:.4g} +/- {error:.2g} (1 se) is the first "
        f"significant Markov parameter at {100 * confidence:.3g} % confidence (|h| > {z:.3g} se)"
        f"{hidden}; noise std {noise} {source}; cond(T) = {condition:.3g}"
    )


def _check_parameters(parameters) -> int:
    if isinstance(parameters, bool) or not isinstance(parameters, (int, np.integer)) or parameters < 1:
        raise SpecError(f"expected a positive integer, got {parameters!r}", path="parameters")
    return int(parameters)


def _check_confidence(confidence) -> float:
    try:
        value = float(confidence)
    except (TypeError, ValueError):
        raise SpecError(f"expected a number in (0, 1), got {confidence!r}", path="confidence") from None
    if not 0.0 < value < 1.0:
        raise SpecError(f"expected a number in (0, 1), got {confidence!r}", path="confidence")
    return value


def _as_columns(signal, name: str) -> np.ndarray:
    array = np.asarray(signal, dtype=float)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] == 0:
        raise DimensionError(
            f"{name}: expected an array of shape (N,) or (N, channels), got shape {np.shape(signal)}"
        )
    if not np.all(np.isfinite(array)):
        raise SpecError("expected finite numbers, got NaN or inf", path=name)
    return array


def _check_signals(u, y) -> tuple[np.ndarray, np.ndarray]:
    u2 = _as_columns(u, "u")
    y2 = _as_columns(y, "y")
    if u2.shape[0] != y2.shape[0]:
        raise DimensionError(
            f"u and y must have the same number of samples; u has {u2.shape[0]}, y has {y2.shape[0]}"
        )
    return u2, y2


def _check_noise_std(noise_std, ny: int) -> np.ndarray | None:
    if noise_std is None:
        return None
    try:
        std = np.asarray(noise_std, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(f"expected a non-negative number, got {noise_std!r}", path="noise_std") from None
    if std.ndim == 0:
        std = np.full(ny, float(std))
    if std.shape != (ny,):
        raise DimensionError(
            f"noise_std: expected a number or one per output ({ny}), got shape {np.shape(noise_std)}"
        )
    if not np.all(np.isfinite(std)) or np.any(std < 0):
        raise SpecError(f"expected a non-negative finite number, got {noise_std!r}", path="noise_std")
    return std
