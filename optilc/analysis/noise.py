"""Stationary covariance of learning under non-repetitive disturbances (ILC-NOTES section 5).

A disturbance that changes from trial to trial cannot be learned: with ``D_k = dbar + w_k``,
``w_k`` independent across trials with covariance W, the mean error converges but its covariance
settles at a non-zero level that learning can amplify above W. :func:`noise_covariance` computes
that level from the lifted model, the learning gain and (optionally) the Q-filter; it is what a
design report quotes beside the convergence certificate (lower gains amplify less and converge
slower).

The dense lifted matrices are used, so this is analysis of windows up to
:data:`optilc.models.lifted.DENSE_LIMIT` samples x channels (DESIGN.md numerical rules).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.blas_threads import blas_threads
from optilc.analysis.lifted_iteration import block_triangular_eigenvalues, expand_gain
from optilc.errors import DimensionError, SolverFailure, SpecError
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import LiftedSystem, is_long

__all__ = ['NoiseCovariance', 'ar1_covariance', 'noise_covariance']

#: Relative residual of the Lyapunov equation above which the solution is not trusted.
LYAPUNOV_RESIDUAL_TOLERANCE = 1e-8


#: Relative asymmetry / negative eigenvalue of W tolerated as round-off.
COVARIANCE_TOLERANCE = 1e-10


@dataclass(frozen=True)
class NoiseCovariance:
    """Stationary trial-to-trial covariances of a linear learning iteration.

    Attributes
    ----------
    sigma_e : (n_y, n_y) ndarray
        ``Sigma_e``: covariance of the window error ``e(d .. d+n-1)`` of a trial, including that
        trial's own disturbance ``w_k``.
    sigma_u : (n_u, n_u) ndarray
        ``Sigma_u``: covariance of the learned input ``u(0 .. n-1)`` about its limit.
    error_rms : float
        ``sqrt(mean(diag(Sigma_e)))``: the RMS error the noise leaves once learning has settled.
    amplification : float
        ``trace(Sigma_e) / trace(W)``: 1 without learning, 2 for SISO deadbeat learning
        (NaN when ``W = 0``).
    spectral_radius : float
        Of the iteration matrix ``I - A H`` (or ``Q (I - A H)``), checked ``< 1``.
    filtered : bool
        True when a Q-filter was part of the iteration.
    """

    sigma_e: np.ndarray
    sigma_u: np.ndarray
    error_rms: float
    amplification: float
    spectral_radius: float
    filtered: bool = False


def noise_covariance(H, A, W, *, Q=None, block: tuple[int, int] | None = None) -> NoiseCovariance:
    """Stationary covariances of ``u <- u + A e`` (or ``u <- Q (u + A e)``) under trial noise.

    The error of trial k is ``e_k = dbar - H u_k + w_k`` (window of the lifted model), with
    ``w_k`` zero-mean, covariance W, independent across trials. With ``u~ = u - u*`` (``u*`` the
    fixed point of the noise-free iteration) the input deviation obeys (ILC-NOTES section 5)::

        u~_{k+1} = (I - A H) u~_k + A w_k

        Sigma_u = (I - A H) Sigma_u (I - A H)' + A W A'
        Sigma_e = H Sigma_u H' + W

    (the notes write ``- A w_k`` for a disturbance that enters the error with a minus sign; the
    covariance is the same). ``Sigma_e`` has no cross term because ``u~_k`` depends only on
    ``w_0 .. w_{k-1}``, which are independent of ``w_k``.

    With a Q-filter, ``u_{k+1} = Q (u_k + A e_k)``. *Our derivation* (not in the sources):
    the fixed point satisfies ``u* = Q (u* + A (dbar - H u*))``; subtracting it from the update
    with ``e_k`` inserted gives ::

        u~_{k+1} = Q (I - A H) u~_k + Q A w_k

        Sigma_u = Q (I - A H) Sigma_u (Q (I - A H))' + Q A W A' Q'
        Sigma_e = H Sigma_u H' + W

    ``e*`` is then non-zero (see :func:`optilc.analysis.fixed_point`); ``Sigma_e`` is the
    covariance about it. Both forms are solved with ``scipy.linalg.solve_discrete_lyapunov``.

    Parameters
    ----------
    H : (n_y, n_u) ndarray or LiftedSystem
        Lifted plant of the window (for a LiftedSystem its ``H``; ``n_y = n ny``,
        ``n_u = n nu``).
    A : float, (nu, ny) array_like or (n_u, n_y) array_like
        Learning gain: ``eta`` (``A = eta I``), a per-sample block (``I kron eta``) or the full
        lifted matrix, as in :func:`optilc.analysis.expand_gain`.
    W : float or (n_y, n_y) array_like
        Covariance of ``w_k`` (symmetric positive semi-definite); a scalar is ``W I``, e.g.
        ``sigma**2`` for white noise of standard deviation ``sigma``.
    Q : (n_u, n_u) array_like, optional
        Lifted Q-filter.
    block : (nu, ny), optional
        Channel counts for a plain matrix H (read from a LiftedSystem; inferred as in
        :func:`optilc.analysis.lifted_iteration` otherwise).

    Returns
    -------
    NoiseCovariance

    Raises
    ------
    SpecError
        When the iteration matrix has spectral radius ``>= 1`` (no stationary covariance: the
        input variance grows without bound), when W is not a symmetric positive semi-definite
        matrix, or when the window is longer than ``DENSE_LIMIT``.
    DimensionError
        When H, A, W or Q do not fit together.
    SolverFailure
        When the Lyapunov solution is not finite or does not satisfy its equation (spectral
        radius too close to 1).

    Notes
    -----
    Scalar check: ``H = h``, ``A = eta`` gives ``Sigma_u = eta^2 W / (1 - (1 - eta h)^2)`` and
    ``Sigma_e = W (1 + (eta h)^2 / (1 - (1 - eta h)^2)) = 2 W / (2 - eta h)`` for
    ``0 < eta h < 2``: ``W`` as ``eta -> 0``, ``2 W`` at deadbeat ``eta h = 1``, unbounded as
    ``eta h -> 2``.

    Caveats. The formula of the source ([SA] (5.26)-(5.27)) is garbled; the one here is our own
    derivation and is verified against Monte Carlo simulation in tests/test_noise.py. W must be
    the covariance of the disturbance *as it appears in the error the law learns from*: for
    measurement noise inside a loop with feedback that is the noise filtered by the closed loop,
    not the sensor covariance itself. For pure measurement noise (``e_measured = e - n``) the
    covariance of the true tracking error is ``H Sigma_u H'`` (without ``+ W``). Samples before
    the window (``t < d``) are not changed by learning and keep the disturbance's own variance.

    Examples
    --------
    For a law, ``linear = law.linear_model(problem)`` and
    ``noise_covariance(linear.lifted, linear.A, sigma**2, Q=linear.Q)``.
    """
    H, block = _lifted_matrix(H, A, block)
    n_y, n_u = H.shape
    A_full = expand_gain(A, rows=n_u, cols=n_y, block=block)
    W = _covariance(W, n_y)
    identity = np.eye(n_u)
    if Q is None:
        M, B = identity - A_full @ H, A_full
        name = "I - A H"
    else:
        Q = np.asarray(Q, dtype=float)
        if Q.shape != (n_u, n_u):
            raise DimensionError(f"Q: expected shape {(n_u, n_u)}, got {Q.shape}")
        M, B = Q @ (identity - A_full @ H), Q @ A_full
        name = "Q (I - A H)"
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(B))):
        raise SpecError("the learning iteration contains non-finite entries (check H, A and Q)")
    with blas_threads(n_u):
        rho = float(np.max(np.abs(block_triangular_eigenvalues(M, block[0]))))
    if not rho < 1.0:
        raise SpecError(
            f"no stationary noise covariance: the iteration matrix {name} has spectral radius "
            f"{rho:.6g} >= 1, so the input variance grows without bound from trial to trial; "
            "lower the learning gain (or check the assumed delay)")
    with blas_threads(max(n_u, n_y)):  # Schur-based Lyapunov solve: small dense algebra
        sigma_u = _solve_lyapunov(M, B @ W @ B.T, rho)
        sigma_e = H @ sigma_u @ H.T + W
    sigma_e = 0.5 * (sigma_e + sigma_e.T)
    trace_w = float(np.trace(W))
    return NoiseCovariance(
        sigma_e=sigma_e,
        sigma_u=sigma_u,
        error_rms=float(np.sqrt(np.mean(np.diag(sigma_e)))),
        amplification=float(np.trace(sigma_e)) / trace_w if trace_w > 0 else float("nan"),
        spectral_radius=rho,
        filtered=Q is not None,
    )


def _lifted_matrix(H, A, block):
    """Dense (n_y, n_u) H and the (nu, ny) block from a LiftedSystem or an array."""
    if isinstance(H, LiftedSystem):
        if is_long(H):
            raise SpecError(
                f"the noise covariance uses dense lifted matrices, limited to "
                f"{lifted_model.DENSE_LIMIT} samples x channels; got a {H.samples}-sample window",
                path="task.samples")
        return H.H, (H.nu, H.ny)
    H = np.asarray(H, dtype=float)
    if H.ndim == 0:
        H = H.reshape(1, 1)
    if H.ndim != 2:
        raise DimensionError(f"H: expected a 2-D lifted matrix, got shape {H.shape}")
    if max(H.shape) > lifted_model.DENSE_LIMIT:
        raise SpecError(
            f"the noise covariance uses dense lifted matrices, limited to {lifted_model.DENSE_LIMIT} "
            f"rows and columns; got H of shape {H.shape}", path="task.samples")
    if block is None:
        # As optilc.analysis.lifted_iteration: a 2-D gain smaller than the lifted A is a per-sample block.
        a_shape = np.shape(A)
        block = a_shape if len(a_shape) == 2 and a_shape[0] < H.shape[1] else (1, 1)
    return H, tuple(block)


def _covariance(W, size: int) -> np.ndarray:
    """Checked (size, size) symmetric positive semi-definite covariance from a scalar or matrix."""
    W = np.asarray(W, dtype=float)
    if W.ndim == 0:
        if not np.isfinite(W) or W < 0:
            raise SpecError(f"expected a non-negative variance, got {float(W)!r}", path="W")
        return float(W) * np.eye(size)
    if W.shape != (size, size):
        raise DimensionError(f"W: expected a scalar or a covariance of shape {(size, size)} "
                             f"(the lifted error), got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise SpecError("expected a finite covariance matrix, got non-finite entries", path="W")
    scale = max(float(np.max(np.abs(W))), np.finfo(float).tiny)
    asymmetry = float(np.max(np.abs(W - W.T)))
    if asymmetry > COVARIANCE_TOLERANCE * scale:
        raise SpecError(f"expected a symmetric covariance matrix, got max |W - W'| = {asymmetry:.3g}",
                        path="W")
    W = 0.5 * (W + W.T)
    lowest = float(np.min(np.linalg.eigvalsh(W)))
    if lowest < -COVARIANCE_TOLERANCE * scale:
        raise SpecError(f"expected a positive semi-definite covariance matrix, got an eigenvalue "
                        f"{lowest:.3g}", path="W")
    return W


def _solve_lyapunov(M: np.ndarray, forcing: np.ndarray, rho: float) -> np.ndarray:
    """``X = M X M' + forcing``, checked for finiteness and by its residual."""
    from scipy.linalg import solve_discrete_lyapunov

    X = solve_discrete_lyapunov(M, forcing)
    hint = (f"(spectral radius {rho:.6g}: too close to 1 for an accurate stationary covariance; "
            "lower the learning gain)")
    if not np.all(np.isfinite(X)):
        raise SolverFailure(f"the discrete Lyapunov solution is not finite {hint}")
    X = 0.5 * (X + X.T)
    residual = np.linalg.norm(X - M @ X @ M.T - forcing)
    scale = max(np.linalg.norm(X), np.linalg.norm(forcing), np.finfo(float).tiny)
    if residual > LYAPUNOV_RESIDUAL_TOLERANCE * scale:
        raise SolverFailure(f"the discrete Lyapunov solution has relative residual "
                            f"{residual / scale:.3g} {hint}")
    return X


def ar1_covariance(samples: int, *, std: float, pole: float = 0.0) -> np.ndarray:
    """(samples, samples) covariance ``std^2 pole^|i - j|`` of :func:`coloured_noise` (one channel)."""
    index = np.arange(samples)
    lags = np.abs(index[:, None] - index[None, :])
    return std ** 2 * (pole ** lags if pole > 0 else (lags == 0).astype(float))
