"""Convergence analysis of linear learning laws in the trial domain (ILC-NOTES section 4).

With a repetitive disturbance the trial error obeys ``e_{k+1} = (I - H A) e_k``, so learning
converges asymptotically iff ``rho(I - H A) < 1`` and monotonically in the 2-norm for every
initial error iff ``||I - H A||_2 < 1``. With a Q-filter, ``u_{k+1} = Q (u_k + A e_k)``, the
input obeys ``u_{k+1} = Q (I - A H) u_k + Q A e_0`` and the same tests apply to ``Q (I - A H)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from optilc.analysis.blas_threads import blas_threads
from optilc.errors import DimensionError, SpecError
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import LiftedSystem, is_long

__all__ = ['Convergence', 'EtaRange', 'block_triangular_eigenvalues', 'condition_number', 'convergence', 'deadbeat_gain', 'eta_range', 'expand_gain', 'fixed_point', 'frequency_condition', 'long_trial_convergence', 'nonsingular_window', 'transient_peak']

#: Number of trials over which the transient peak max_k ||M^k||_2 is searched.
TRANSIENT_TRIALS = 200


#: Largest iteration matrix whose transient peak is searched (200 dense 2-norms cost minutes at
#: n = 1500); beyond it the peak is NaN unless ||M||_2 < 1, which makes it exactly 1.
TRANSIENT_LIMIT = 400


#: Oversampling of the frequency grid of the long-trial singular-value bound.
FREQUENCY_OVERSAMPLING = 16


@dataclass(frozen=True)
class Convergence:
    """Convergence certificate of a linear learning iteration ``x_{k+1} = M x_k``.

    Attributes
    ----------
    iteration_matrix : (n, n) ndarray or None
        ``M = I - H A`` (error iteration), or ``Q (I - A H)`` with a Q-filter (input iteration);
        None for the long-trial certificate, which never forms it.
    eigenvalues : (n,) complex ndarray
        Eigenvalues of ``M`` (exact diagonal blocks when ``M`` is block triangular).
    spectral_radius : float
        ``max |lambda(M)|``; ``< 1`` proves asymptotic convergence.
    max_singular_value : float
        ``||M||_2``; ``< 1`` proves monotone decrease of the 2-norm.
    transient_peak : float
        ``max_{0 <= k <= 200} ||M^k||_2``: how much the norm can grow before it decays
        (1 when ``||M||_2 < 1``; NaN when not computed: ``n > TRANSIENT_LIMIT``).
    domain : str
        ``"error"`` (no Q-filter) or ``"input"`` (Q-filtered law).
    method : str
        ``"dense"`` (exact lifted matrices), ``"frequency bound"`` (:func:`long_trial_convergence`:
        exact eigenvalues, ``max_singular_value`` an upper bound from the frequency response) or
        ``"Lanczos (FFT products)"`` (long trials, :mod:`optilc.analysis.operator_certificate`:
        ``max_singular_value`` of the N-sample operator to ``norm_tolerance``).
    frequency_bound : float
        ``max_w sigma_max(M(w))`` of the law's symbol on the design model (NaN: not computed;
        :func:`optilc.analysis.frequency_view`).
    frequency_bounds_norm : bool or None
        True when ``frequency_bound`` is a proven upper bound of this window's ``||M||_2`` (M the
        Toeplitz section of its symbol); False when it is the infinite-trial rate only.
    norm_tolerance : float or None
        Relative accuracy of ``max_singular_value`` when it comes from Lanczos (None: dense).
    products : int or None
        Products with M or M' the Lanczos estimate used.
    eigenvalue_method : str or None
        How the eigenvalues were obtained, or why they were not (long trials).
    seconds : float or None
        Time of the long-trial computation.
    spectral_radius_is_bound : bool
        True when ``spectral_radius`` is a proven upper bound of it (eigenvalues not computed).
    norm_is_estimate : bool
        True when ``max_singular_value`` is the Lanczos value, which approaches ``||M||_2`` from below,
        and nothing proves ``||M||_2 < 1`` (no frequency bound below 1 of a Toeplitz section, no theory
        of the law): then monotone decrease is not proven, whatever the value.
    norm_bound : float
        A proven upper bound of ``||M||_2`` on a long window (the frequency bound of a Toeplitz
        section, or ``sup |Q| sup |1 - L P|`` for a zero-phase Q with causal factors); NaN: none.
    """

    iteration_matrix: np.ndarray | None
    eigenvalues: np.ndarray
    spectral_radius: float
    max_singular_value: float
    transient_peak: float
    domain: str
    method: str = "dense"
    frequency_bound: float = float("nan")
    frequency_bounds_norm: bool | None = None
    norm_tolerance: float | None = None
    products: int | None = None
    eigenvalue_method: str | None = None
    seconds: float | None = None
    spectral_radius_is_bound: bool = False
    norm_is_estimate: bool = False
    norm_bound: float = float("nan")

    @property
    def asymptotic(self) -> bool:
        """True when the spectral radius is below one."""
        return bool(self.spectral_radius < 1.0)

    @property
    def monotone(self) -> bool:
        """True when the largest singular value is proven below one (not a Lanczos estimate alone)."""
        return bool(self.max_singular_value < 1.0) and not self.norm_is_estimate


class EtaRange(NamedTuple):
    """Open interval ``(low, high)`` of scalar gains ``eta`` for which the criterion holds.

    Both ends are NaN when no gain works (e.g. an assumed delay shorter than the plant's).
    """

    low: float
    high: float

    @property
    def empty(self) -> bool:
        """True when no scalar gain satisfies the criterion."""
        return bool(np.isnan(self.low))


def expand_gain(A, *, rows: int, cols: int, block: tuple[int, int]) -> np.ndarray:
    """Lifted learning matrix from a scalar, a per-sample (nu, ny) block, or a full matrix.

    Parameters
    ----------
    A : float, (nu, ny) array_like or (N*nu, N*ny) array_like
        Scalar ``eta`` (``A = eta I``), per-sample gain block (``A = I_N kron eta``) or the
        lifted matrix itself.
    rows, cols : int
        Shape of the lifted A, ``(N*nu, N*ny)``.
    block : (int, int)
        ``(nu, ny)``.

    Returns
    -------
    (rows, cols) ndarray
    """
    A = np.asarray(A, dtype=float)
    nu, ny = block
    if A.ndim == 0:
        if rows != cols:
            raise DimensionError(
                f"a scalar gain needs as many inputs as outputs; H has {cols} rows and {rows} columns"
            )
        return float(A) * np.eye(rows)
    if A.shape == (rows, cols):
        return A
    if A.shape == (nu, ny) and rows % nu == 0:
        return np.kron(np.eye(rows // nu), A)
    raise DimensionError(
        f"learning gain has shape {A.shape}; expected a scalar, a per-sample block {(nu, ny)} "
        f"or a lifted matrix {(rows, cols)}"
    )


def convergence(H, A, *, Q=None, block: tuple[int, int] | None = None) -> Convergence:
    """Spectral radius, largest singular value and transient peak of a learning iteration.

    Parameters
    ----------
    H : (N*ny, N*nu) ndarray or LiftedSystem
        Lifted plant (for a LiftedSystem its ``H``).
    A : float, (nu, ny) ndarray or (N*nu, N*ny) ndarray
        Learning gain: ``eta`` (A = eta I), a per-sample block (block-diagonal A) or the full
        lifted learning matrix.
    Q : (N*nu, N*nu) ndarray, optional
        Lifted Q-filter; then the input iteration ``Q (I - A H)`` is analysed.
    block : (nu, ny), optional
        Channel counts; taken from a LiftedSystem, else assumed SISO-compatible from A's shape.

    Returns
    -------
    Convergence
    """
    if isinstance(H, LiftedSystem):
        block = (H.nu, H.ny)
        H = H.H
    H = np.asarray(H, dtype=float)
    if H.ndim != 2:
        raise DimensionError(f"H: expected a 2-D lifted matrix, got shape {H.shape}")
    if block is None:
        a_shape = np.shape(A)
        block = a_shape if len(a_shape) == 2 and a_shape[0] < H.shape[1] else (1, 1)
    nu, ny = block
    A_full = expand_gain(A, rows=H.shape[1], cols=H.shape[0], block=(nu, ny))
    if Q is None:
        M = np.eye(H.shape[0]) - H @ A_full
        domain, size = "error", ny
    else:
        Q = np.asarray(Q, dtype=float)
        if Q.shape != (H.shape[1], H.shape[1]):
            raise DimensionError(f"Q: expected shape {(H.shape[1], H.shape[1])}, got {Q.shape}")
        M = Q @ (np.eye(H.shape[1]) - A_full @ H)
        domain, size = "input", nu
    with blas_threads(M.shape[0]):  # eigenvalues, one SVD and up to 200 more: small dense algebra
        eigenvalues = block_triangular_eigenvalues(M, size)
        sigma = float(np.linalg.norm(M, 2))
        if sigma < 1:
            peak = 1.0  # ||M^k|| <= ||M||^k < 1 for k >= 1
        elif M.shape[0] <= TRANSIENT_LIMIT:
            peak = transient_peak(M)
        else:
            peak = float("nan")
    return Convergence(
        iteration_matrix=M,
        eigenvalues=eigenvalues,
        spectral_radius=float(np.max(np.abs(eigenvalues))),
        max_singular_value=sigma,
        transient_peak=peak,
        domain=domain,
    )


def long_trial_convergence(lifted: LiftedSystem, gain) -> Convergence:
    """Certificate of a per-sample gain ``A = I kron eta`` on a long window, without forming H.

    Parameters
    ----------
    lifted : LiftedSystem
        Lifted model whose assumed delay equals its relative degree (H block triangular).
    gain : float or (nu, ny) array_like
        The per-sample gain ``eta``.

    Returns
    -------
    Convergence
        Exact eigenvalues (those of ``I - h_d eta``, each N times) and, as
        ``max_singular_value``, the bound ``||I - H A||_2 <= max_w sigma_max(I - G(w) eta)``
        with ``G(w) = sum_{k<N} h_{d+k} e^{-jwk}``: a block Toeplitz section is never larger
        than the supremum of its symbol. The supremum is taken on a grid of
        ``16 * 2^ceil(log2 N)`` frequencies (FFT), so it is a sampled value of that bound.
    """
    if lifted.delay != lifted.relative_degree:
        raise SpecError(
            f"the long-trial certificate needs the assumed delay to equal the relative degree "
            f"({lifted.relative_degree}), got {lifted.delay}; assumed-delay studies use the dense "
            f"lifted model, limited to {lifted_model.DENSE_LIMIT} samples x channels", path="learning.delay")
    eta = np.asarray(gain, dtype=float)
    eta = eta * np.eye(lifted.nu) if eta.ndim == 0 else eta
    n, d = lifted.samples, lifted.delay
    block = np.eye(lifted.ny) - lifted.first_markov @ eta
    eigenvalues = np.tile(np.linalg.eigvals(block), n)
    kernel = lifted.markov_range(d, n)
    length = FREQUENCY_OVERSAMPLING * 2 ** int(np.ceil(np.log2(n)))
    symbol = np.fft.fft(kernel, n=length, axis=0)  # (L, ny, nu): G(w_l)
    bound = float(np.max(np.linalg.svd(np.eye(lifted.ny) - symbol @ eta, compute_uv=False)))
    rho = float(np.max(np.abs(eigenvalues)))
    return Convergence(iteration_matrix=None, eigenvalues=eigenvalues, spectral_radius=rho,
                       max_singular_value=bound, transient_peak=1.0 if bound < 1 else float("nan"),
                       domain="error", method="frequency bound")


def q_filter_magnitude(law, frequencies: np.ndarray):
    """``|Q(e^{jw})|`` of a law's zero-phase Q-filter (``|T|^2`` of its Butterworth T), or 1 without one.

    Parameters
    ----------
    law : LearningLaw
        A law with a ``q`` attribute (the FIR law) holding ``coefficients`` ``(b, a)``, or ``None``.
    frequencies : (F,) ndarray
        rad/sample.
    """
    if getattr(law, "q", None) is None:
        return 1.0
    from scipy.signal import freqz

    b, a = law.q.coefficients
    return np.abs(freqz(b, a, worN=frequencies)[1]) ** 2


def frequency_condition(law, lifted: LiftedSystem) -> Convergence:
    """Frequency-domain convergence condition of an FIR law on a long trial (no dense H).

    ``max_w |Q(e^{jw}) (1 - L(e^{jw}) P(e^{jw}))|`` with ``P(e^{jw}) = sum_{k<N} h_{d+k} e^{-jwk}``
    on an FFT grid of ``16 * 2^ceil(log2 N)`` frequencies: the condition of the infinite-length
    trial, which the lifted finite-N iteration approaches for long trials. It is reported as both
    the spectral radius and the largest singular value (``method = "frequency condition"``) and
    is not a finite-N proof; no eigenvalues are computed.
    """

    n, d = lifted.samples, lifted.delay
    length = FREQUENCY_OVERSAMPLING * 2 ** int(np.ceil(np.log2(n)))
    symbol = np.fft.fft(lifted.markov_range(d, n)[:, 0, 0], n=length)[: length // 2 + 1]
    frequencies = np.linspace(0.0, np.pi, length // 2 + 1)
    magnitude = q_filter_magnitude(law, frequencies)
    bound = float(np.max(np.abs(magnitude * (1.0 - law.frequency_response(frequencies) * symbol))))
    return Convergence(iteration_matrix=None, eigenvalues=np.zeros(0, dtype=complex), spectral_radius=bound,
                       max_singular_value=bound, transient_peak=1.0 if bound < 1 else float("nan"),
                       domain="input" if law.q is not None else "error", method="frequency condition")


def _law_convergence(law, linear_or_none, lifted: LiftedSystem) -> Convergence:
    """The law's iteration on one lifted plant: dense, structured, or the frequency condition."""
    if is_long(lifted) and getattr(law, "name", "") == "fir":
        return frequency_condition(law, lifted)
    if is_long(lifted):
        return long_trial_convergence(lifted, linear_or_none.A)
    return convergence(lifted, linear_or_none.A, Q=linear_or_none.Q)


def block_triangular_eigenvalues(M: np.ndarray, size: int) -> np.ndarray:
    """Eigenvalues of M, read from its diagonal blocks when M is block lower triangular.

    The lifted matrices of causal laws are block triangular Toeplitz: their eigenvalues are
    those of the diagonal block, each N times, but a general eigensolver returns them spread
    on a circle of radius ~ eps^(1/N) (a Jordan block). Reading the blocks keeps them exact.
    """
    n = M.shape[0]
    if size >= 1 and n % size == 0:
        block_of = np.arange(n) // size
        if not np.any(M[block_of[:, None] < block_of[None, :]]):
            return np.concatenate(
                [np.linalg.eigvals(M[i : i + size, i : i + size]) for i in range(0, n, size)]
            )
    return np.linalg.eigvals(M)


def transient_peak(M: np.ndarray, trials: int = TRANSIENT_TRIALS) -> float:
    """``max_{0 <= k <= trials} ||M^k||_2`` (1 for k = 0): the worst transient growth."""
    peak = 1.0
    power = np.eye(M.shape[0])
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(trials):
            power = power @ M
            if not np.all(np.isfinite(power)):
                return float("inf")
            norm = float(np.linalg.norm(power, 2))
            peak = max(peak, norm)
            if norm < 1e-8:
                break
    return peak


def eta_range(lifted: LiftedSystem | np.ndarray, *, criterion: str = "spectral_radius") -> EtaRange:
    """Open interval of scalar gains ``eta`` (A = eta I) that make learning converge.

    Parameters
    ----------
    lifted : LiftedSystem or (n, n) ndarray
        Lifted plant for the assumed delay (square: as many inputs as outputs).
    criterion : {"spectral_radius", "singular_value"}
        ``rho(I - eta H) < 1`` (asymptotic) or ``||I - eta H||_2 < 1`` (monotone).

    Returns
    -------
    EtaRange
        ``(low, high)``; NaNs when no gain works.

    Notes
    -----
    Asymptotic: each eigenvalue ``lambda`` of H needs ``|1 - eta lambda| < 1``, i.e. eta
    between 0 and ``2 Re(lambda) / |lambda|^2``; the range is the intersection over all
    eigenvalues, computed from the numerical spectrum so it is right for non-triangular H
    (assumed delay longer than the true one). Monotone: ``||I - eta H||_2 < 1`` holds exactly
    when ``eta H'H < H + H'`` (for eta > 0; the mirror image for eta < 0), so the far end is
    ``1 / lambda_max(H'H, H + H')``, one generalised eigenvalue (:func:`_monotone_range`). The
    bracketed search of optilc 0.2 (about 100 dense SVDs) agrees with it to 1e-10 relative
    or better (tests/test_analysis.py). Both run with one BLAS thread
    (:func:`optilc.analysis.blas_threads.blas_threads`).
    """
    H = lifted.H if isinstance(lifted, LiftedSystem) else np.asarray(lifted, dtype=float)
    if H.ndim != 2 or H.shape[0] != H.shape[1]:
        raise DimensionError(f"eta_range needs a square lifted matrix, got shape {H.shape}")
    with blas_threads(H.shape[0]):
        if criterion == "spectral_radius":
            size = lifted.ny if isinstance(lifted, LiftedSystem) else 1
            return _asymptotic_range(block_triangular_eigenvalues(H, size))
        if criterion == "singular_value":
            return _monotone_range(H)
    raise SpecError(
        f"criterion: expected one of 'spectral_radius', 'singular_value', got {criterion!r}"
    )


def _asymptotic_range(eigenvalues: np.ndarray) -> EtaRange:
    real = eigenvalues.real
    scale = np.max(np.abs(eigenvalues))
    if scale == 0 or np.any(np.abs(real) <= 1e-12 * scale) or not (np.all(real > 0) or np.all(real < 0)):
        return EtaRange(float("nan"), float("nan"))
    limits = 2.0 * real / np.abs(eigenvalues) ** 2
    if np.all(real > 0):
        return EtaRange(0.0, float(np.min(limits)))
    return EtaRange(float(np.max(limits)), 0.0)


def _monotone_range(H: np.ndarray) -> EtaRange:
    """Scalar gains with ``||I - eta H||_2 < 1``, in closed form (no search over eta).

    For a unit vector v, ``||(I - eta H) v||^2 = 1 - eta v'(H + H')v + eta^2 ||H v||^2``, so

        ||I - eta H||_2 < 1   <=>   eta^2 H'H - eta S < 0,   S = H + H'   (eta != 0).

    For eta > 0 this is ``eta H'H < S``: it needs S positive definite, and then holds exactly
    for ``0 < eta < 1 / lambda_max(H'H, S)``, the largest eigenvalue of the symmetric-definite
    pencil. With the Cholesky factor ``S = L L'`` that eigenvalue is ``||L^{-1} H'||_2^2``,
    computed from H itself (H'H, whose condition is cond(H)^2, is never formed). For eta < 0
    the same holds with -S; an indefinite S admits no gain (the derivative of the norm at
    eta = 0 is then non-negative on both sides and the norm is convex in eta).

    Cost: one symmetric eigenvalue decomposition of S, one Cholesky factor, one triangular
    solve and one 2-norm, instead of the ~100 dense SVDs of a bracketed search.

    S counts as definite when its eigenvalues all have one sign by more than
    ``n * eps * ||S||_2`` (their rounding level); otherwise the range is empty.
    """
    from scipy.linalg import cholesky, eigvalsh, solve_triangular

    n = H.shape[0]
    symmetric = H + H.T
    eigenvalues = eigvalsh(symmetric)
    scale = float(np.max(np.abs(eigenvalues)))
    tolerance = n * np.finfo(float).eps * scale
    if scale == 0:
        return EtaRange(float("nan"), float("nan"))
    if eigenvalues[0] > tolerance:
        sign = 1.0
    elif eigenvalues[-1] < -tolerance:
        sign = -1.0
    else:
        return EtaRange(float("nan"), float("nan"))
    factor = cholesky(sign * symmetric, lower=True)
    whitened = solve_triangular(factor, H.T, lower=True)  # L^{-1} H', ||.||_2^2 = lambda_max(H'H, S)
    edge = sign / float(np.linalg.norm(whitened, 2)) ** 2
    return EtaRange(0.0, edge) if sign > 0 else EtaRange(edge, 0.0)


def deadbeat_gain(lifted: LiftedSystem) -> np.ndarray | float:
    """Deadbeat gain ``h_d^{-1}`` of the assumed delay d (``1/h_d`` for SISO).

    With a triangular H (d equal to the relative degree) it puts every eigenvalue of
    ``I - H A`` at 0; for a non-triangular H (d too long) it need not even converge.

    Raises
    ------
    SpecError
        When ``h_d`` is zero or singular (assumed delay shorter than the relative degree).
    """
    block = lifted.first_markov
    scale = np.linalg.norm(lifted.markov.reshape(lifted.markov.shape[0], -1), axis=1).max()
    if block.shape[0] != block.shape[1] or np.linalg.matrix_rank(block, tol=1e-10 * scale) < block.shape[0]:
        raise SpecError(
            f"no deadbeat gain: the Markov block h_{lifted.delay} of the assumed delay is "
            f"singular or not square (relative degree {lifted.relative_degree})"
        )
    inverse = np.linalg.inv(block)
    return float(inverse[0, 0]) if inverse.shape == (1, 1) else inverse


def condition_number(lifted: LiftedSystem | np.ndarray) -> float:
    """2-norm condition number of the lifted matrix (large for unstable plants)."""
    H = lifted.H if isinstance(lifted, LiftedSystem) else np.asarray(lifted, dtype=float)
    return float(np.linalg.cond(H))


def fixed_point(H: np.ndarray, A: np.ndarray, Q: np.ndarray | None, initial_error: np.ndarray):
    """Limit of a converging linear iteration started from ``u_0 = 0``.

    ``u_{k+1} = Q (u_k + A e_k)``, ``e_k = e_0 - H u_k`` has the fixed point
    ``u* = (I - Q (I - A H))^{-1} Q A e_0`` and ``e* = e_0 - H u*`` (``Q = I`` without filter).

    Parameters
    ----------
    H : (n_y, n_u) ndarray
    A : (n_u, n_y) ndarray
    Q : (n_u, n_u) ndarray or None
    initial_error : (n_y,) ndarray

    Returns
    -------
    (u_star, e_star) : tuple of ndarray
    """
    n_u = H.shape[1]
    Q = np.eye(n_u) if Q is None else Q
    u_star = np.linalg.solve(np.eye(n_u) - Q @ (np.eye(n_u) - A @ H), Q @ A @ initial_error)
    return u_star, initial_error - H @ u_star


def nonsingular_window(law, problem) -> bool:
    """The design window's H is nonsingular: square diagonal block ``h_d`` of full rank (well conditioned).

    Then the symmetric iterations of the gradient (fixed beta in its range) and norm-optimal laws have
    every eigenvalue strictly inside (-1, 1): ``1 - beta sigma_i^2`` and ``s / (qe sigma_i^2 + s + r)``
    with every ``sigma_i > 0`` (ILC-NOTES sections 9-10).
    """
    delay = problem.relative_degree if law.delay is None else law.delay
    block = np.atleast_2d(problem.lifted(delay).markov_range(delay, 1)[0])
    if block.shape[0] != block.shape[1]:
        return False
    return bool(np.linalg.cond(block) < 1e12)
