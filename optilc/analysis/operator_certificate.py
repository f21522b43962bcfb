"""Long-trial certificates from the iteration operator applied by FFT products: no N x N matrix.

The trial iteration of a linear law on an n-sample window is ``e <- M e`` with ``M = I - H A``
(no Q-filter) or ``u <- M u + c`` with ``M = Q (I - A H)`` (a Q-filter; ILC-NOTES section 4). Here
``M v`` and ``M' v`` are computed without forming M or H (DESIGN.md numerical rules):

- ``H v`` and ``H' v`` by FFT convolution (:func:`scipy.signal.oaconvolve`) with the Markov blocks
  of the window (:class:`BlockToeplitz`; ``H' = J H^T J``, J the time reversal, blockwise);
- the law's ``A`` and Q by its own O(n) filters: a per-sample gain (``p_type``), the controller's
  Markov blocks (``previous_feedback``), the PD difference and the zero-phase Butterworth
  (``q_filter``, ``Q = T T'`` symmetric), the taps (``fir``; ``A'`` is the filter with the taps
  reversed), ``beta H_d'`` (``gradient``), and ``(qe H_d'H_d + (s + r) I)^{-1}`` by the Riccati
  solve of :mod:`optilc.laws.norm_optimal_riccati` (``norm_optimal``, symmetric).

From the operator:

- ``||M||_2`` by Lanczos (:func:`operator_norm`: the three-term recurrence, three vectors) on
  ``M'M``, or on M itself when M is symmetric (gradient and norm-optimal on their design model).
  The extreme Ritz value never exceeds the extreme eigenvalue and increases to it: the figure is a
  lower bound of ``||M||_2`` of the finite-N operator, with its relative accuracy (converged: the
  last change; else an estimate). For a law whose M is the Toeplitz section of its symbol, the
  frequency certificate is an upper bound, and the two bracket ``||M||_2``;
- the eigenvalues exactly from the diagonal block when M is block lower triangular (causal factors
  and the assumed delay at most the relative degree: ``I - h_d A_0``, each n times;
  :func:`optilc.analysis.lifted_iteration.block_triangular_eigenvalues`), the extreme eigenvalues
  by Lanczos when M is symmetric (then ``rho = ||M||_2``), and otherwise not computed: the
  spectral radius reported is then the bound ``rho <= ||M||_2`` when it is below 1 (flagged
  ``spectral_radius_is_bound``), else NaN.

Memory is O(n) (three Lanczos vectors, the Markov blocks, the filters' states) and time O(n log n) per product
(the norm-optimal solve: O(n n_x^2), the two recursions of optilc.laws.norm_optimal_riccati.riccati_passes).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np

from optilc.errors import NumericalFailure, SpecError

__all__ = ["BlockToeplitz", "IterationOperator", "OPERATOR_LAWS", "OperatorNorm", "iteration_operator",
           "operator_norm"]

#: Laws whose iteration operator is built here (``constrained``: its unconstrained update).
OPERATOR_LAWS = ("p_type", "previous_feedback", "q_filter", "fir", "gradient", "norm_optimal", "constrained")

#: Relative change of the Ritz value over CHECK Lanczos steps below which ||M||_2 counts as converged.
TOLERANCE = 1e-12

#: The step budgets below are those of a window of this many unknowns; a window of n gets
#: ``budget * BUDGET_WINDOW / n`` steps (the same work), at least the budget.
BUDGET_WINDOW = 10_000

#: Steps between convergence checks of the Ritz value.
CHECK = 25

#: Largest number of Lanczos steps (products with M'M): about 0.1 s per 100 at n = 10^4 for FFT products
#: (measured on 2 shared cores), so that a long design stays within seconds (bench/bench_design_long.py).
STEPS = 500

#: The same for norm-optimal laws, whose products are Riccati solves (about 40 ms each at n = 10^4, n_x = 4).
SOLVE_STEPS = 40

#: Operators of at most this many unknowns are formed column by column (exact dense norm).
SMALL = 24


def _window(full: np.ndarray, offset: int, n: int) -> np.ndarray:
    """``full[offset + t]`` for ``t = 0 .. n-1``, zero outside ``full`` (offset may be negative)."""
    out = np.zeros(n)
    lo, hi = max(0, -offset), min(n, full.size - offset)
    if hi > lo:
        out[lo:hi] = full[offset + lo:offset + hi]
    return out


@dataclass(frozen=True)
class BlockToeplitz:
    """The block Toeplitz window operator ``y_t = sum_j c_{offset + t - j} x_j`` (``c_k = 0`` outside 0 .. K-1).

    Attributes
    ----------
    taps : (K, p, q) ndarray
        Blocks ``c_0 .. c_{K-1}``.
    offset : int
        Index of the diagonal block (negative: strictly lower triangular).
    window : int
        n, the number of block rows and columns.

    Notes
    -----
    Equal to ``optilc.models.lifted.toeplitz_blocks(taps, n, offset=offset)`` applied to x, computed by
    FFT convolution per channel pair (the kernels' spectra computed once). The adjoint is ``J T(c^T) J``
    (time reversal J, transposed blocks).
    """

    taps: np.ndarray
    offset: int
    window: int

    @cached_property
    def _spectra(self) -> tuple[int, dict]:
        """FFT length and the rfft of every non-zero kernel ``c_k[out, inp]``, computed once."""
        from scipy.fft import next_fast_len, rfft

        length = next_fast_len(self.taps.shape[0] + self.window - 1, real=True)
        spectra = {(out, inp): rfft(self.taps[:, out, inp], length)
                   for out in range(self.taps.shape[1]) for inp in range(self.taps.shape[2])
                   if np.any(self.taps[:, out, inp])}
        return length, spectra

    def _convolve(self, x: np.ndarray, *, transpose: bool) -> np.ndarray:
        from scipy.fft import irfft, rfft

        n = self.window
        length, spectra = self._spectra
        p, q = self.taps.shape[1:]
        rows, cols = (q, p) if transpose else (p, q)
        x = np.asarray(x, dtype=float).reshape(n, cols)
        y = np.zeros((n, rows))
        inputs = {}
        for (out, inp), spectrum in spectra.items():
            row, col = (inp, out) if transpose else (out, inp)
            if col not in inputs:
                inputs[col] = rfft(x[:, col], length) if np.any(x[:, col]) else None
            if inputs[col] is not None:  # the full convolution fits in the FFT length: no wrap-around
                y[:, row] += _window(irfft(spectrum * inputs[col], length), self.offset, n)
        return y

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(n, q) -> (n, p)."""
        return self._convolve(x, transpose=False)

    def adjoint(self, y: np.ndarray) -> np.ndarray:
        """(n, p) -> (n, q): the transpose, by the time-reversed convolution with the transposed blocks."""
        y = np.asarray(y, dtype=float).reshape(self.window, self.taps.shape[1])
        return self._convolve(y[::-1], transpose=True)[::-1]

    def lower_triangular(self) -> bool:
        """True when no block lies above the diagonal (``c_k = 0`` for ``k < offset``)."""
        return self.offset <= 0 or not np.any(self.taps[:self.offset])

    def diagonal(self) -> np.ndarray:
        """The (p, q) diagonal block ``c_offset``."""
        if 0 <= self.offset < self.taps.shape[0]:
            return self.taps[self.offset]
        return np.zeros(self.taps.shape[1:])


def lifted_operator(lifted) -> BlockToeplitz:
    """The window's lifted H as a :class:`BlockToeplitz` (``H_ij = h_{d+i-j}``), never formed."""
    return BlockToeplitz(taps=lifted.markov_range(0, lifted.delay + lifted.samples), offset=lifted.delay,
                         window=lifted.samples)


@dataclass(frozen=True)
class IterationOperator:
    """The trial iteration matrix M of a law on one plant, as products.

    Attributes
    ----------
    matvec, rmatvec : callable
        ``v -> M v`` and ``v -> M' v`` on flat vectors of ``size`` (time-major).
    size : int
        ``n k`` (k channels of the iterated signal).
    channels : int
        k: ``ny`` (error iteration) or ``nu`` (input iteration).
    domain : str
        ``"error"`` (``M = I - H A``) or ``"input"`` (``M = Q (I - A H)``).
    symmetric : bool
        M = M' (gradient and norm-optimal laws on their design model).
    diagonal_block : (k, k) ndarray or None
        The diagonal block when M is block lower triangular (its eigenvalues are M's), else None.
    structure : str
        Why M is or is not triangular / symmetric, in words.
    toeplitz_section : bool
        M is exactly the Toeplitz section of its symbol (causal Toeplitz factors): then
        ``||M||_2 <= sup_w sigma_max(M(w))`` for every window.
    solves : bool
        The products are structured solves (norm-optimal), slower than FFT products.
    """

    matvec: Callable
    rmatvec: Callable
    size: int
    channels: int
    domain: str
    symmetric: bool
    diagonal_block: np.ndarray | None
    structure: str
    toeplitz_section: bool
    solves: bool = False


@dataclass(frozen=True)
class OperatorNorm:
    """``||M||_2`` (and, for a symmetric M, its extreme eigenvalues) from products with M.

    Attributes
    ----------
    value : float
        ``||M||_2``.
    method : str
        ``"Lanczos (FFT products)"`` or ``"dense (operator columns)"`` for tiny windows.
    tolerance : float
        Relative accuracy of ``value`` (0 for the dense one, to rounding).
    products : int
        Products with M or M' used.
    seconds : float
    extremes : (2,) ndarray or None
        ``(lambda_min, lambda_max)`` of a symmetric M.
    """

    value: float
    method: str
    tolerance: float
    products: int
    seconds: float
    extremes: np.ndarray | None = None


def iteration_operator(law, problem, *, plant=None) -> IterationOperator:
    """The iteration operator of a linear law (:data:`OPERATOR_LAWS`) on the design model or on ``plant``.

    Parameters
    ----------
    law : LearningLaw
    problem : LearningProblem
        Design loop and trial length (the law's filters are those of the design model).
    plant : LiftedSystem, optional
        The lifted plant the iteration runs on, for the law's assumed delay (a covered plant); default
        the design model.
    """
    name = getattr(law, "name", "")
    if name not in OPERATOR_LAWS:
        raise SpecError(f"no iteration operator for {name} learning; expected one of {', '.join(OPERATOR_LAWS)}")
    delay = problem.relative_degree if law.delay is None else law.delay
    design = problem.lifted(delay)
    lifted = design if plant is None else plant
    n, ny, nu = design.samples, design.ny, design.nu
    H = lifted_operator(lifted)
    triangular_plant = H.lower_triangular()
    same = plant is None

    def error_iteration(step, step_adjoint, *, a0=None, causal_law=False, symmetric=False, structure=""):
        def matvec(v):
            e = v.reshape(n, ny)
            return (e - H.apply(step(e))).reshape(-1)

        def rmatvec(v):
            e = v.reshape(n, ny)
            return (e - step_adjoint(H.adjoint(e))).reshape(-1)

        triangular = triangular_plant and causal_law and a0 is not None
        block = np.eye(ny) - H.diagonal() @ a0 if triangular else None
        return IterationOperator(matvec, rmatvec, n * ny, ny, "error", symmetric, block,
                                 structure or _triangular_words(triangular_plant, causal_law), triangular)

    if name == "p_type":
        from optilc.laws.base import as_gain

        eta = as_gain(law.eta, nu=nu, ny=ny, path="learning.eta")
        return error_iteration(lambda e: e @ eta.T, lambda y: y @ eta, a0=eta, causal_law=True)
    if name == "previous_feedback":
        workspace = law.init(problem)
        offset = workspace.data["shift"] - workspace.delay
        A = BlockToeplitz(taps=law.gain * problem.feedback_markov(n + abs(offset) + 1), offset=offset, window=n)
        causal = A.lower_triangular()
        return error_iteration(A.apply, A.adjoint, a0=A.diagonal(), causal_law=causal)
    if name == "fir":
        from optilc.laws.fir import fir_apply

        taps, before = law.taps, law.taps_before

        def learn(e):
            return fir_apply(taps, before, e[:, 0])[:, None]

        def learn_adjoint(y):
            return fir_apply(taps[::-1], taps.size - 1 - before, y[:, 0])[:, None]

        if law.q is None:
            return error_iteration(learn, learn_adjoint, a0=np.array([[taps[before]]]), causal_law=before == 0)
        return _input_iteration(H, learn, learn_adjoint, lambda x: law.q.apply(x), n, nu)
    if name == "q_filter":
        from optilc.laws.base import as_gain

        gp = as_gain(law.gp, nu=nu, ny=ny, path="learning.gp")
        gd = as_gain(law.gd, nu=nu, ny=ny, path="learning.gd")

        def learn(e):
            previous = np.vstack([np.zeros((1, ny)), e[:-1]])
            return e @ (gp + gd).T - previous @ gd.T

        def learn_adjoint(y):
            following = np.vstack([y[1:], np.zeros((1, nu))])
            return y @ (gp + gd) - following @ gd

        return _input_iteration(H, learn, learn_adjoint, lambda x: law.q.apply(x), n, nu)
    if name == "gradient":
        if law.step != "fixed":
            raise SpecError("steepest-descent gradient learning is not linear: no iteration operator",
                            path="learning.step")
        Hd, beta = lifted_operator(design), law.fixed_beta
        return error_iteration(lambda e: beta * Hd.adjoint(e), lambda y: beta * Hd.apply(y), symmetric=same,
                               structure="M = I - beta H H' is symmetric (not triangular)" if same else
                               "M = I - beta H_p H_d' (a covered plant: neither symmetric nor triangular)")
    return _norm_optimal_iteration(law, problem, design, H, same)


def _triangular_words(plant: bool, law: bool) -> str:
    if plant and law:
        return "M is block lower triangular (causal law, assumed delay at most the relative degree)"
    if not plant:
        return "H has blocks above the diagonal (the assumed delay exceeds the relative degree): M is not triangular"
    return "the learning filter looks ahead (non-causal): M is not triangular"


def _input_iteration(H: BlockToeplitz, learn, learn_adjoint, q_apply, n: int, nu: int) -> IterationOperator:
    """``M = Q (I - A H)`` with a symmetric zero-phase Q (``T T'``)."""
    def matvec(v):
        u = v.reshape(n, nu)
        return q_apply(u - learn(H.apply(u))).reshape(-1)

    def rmatvec(v):
        w = q_apply(v.reshape(n, nu))
        return (w - H.adjoint(learn_adjoint(w))).reshape(-1)

    return IterationOperator(matvec, rmatvec, n * nu, nu, "input", False, None,
                             "the zero-phase Q-filter T T' is not triangular: M = Q (I - A H) is not triangular",
                             False)


def _norm_optimal_iteration(law, problem, design, H: BlockToeplitz, same: bool) -> IterationOperator:
    """Norm-optimal ILC's iteration with ``(qe H_d'H_d + (s + r) I)^{-1}`` applied by the Riccati solve."""
    from optilc.laws.norm_optimal_riccati import riccati_gains, riccati_passes

    weights = law.unconstrained if law.name == "constrained" else law
    qe, s, r = float(weights.qe), float(weights.s), float(weights.r)
    if not s + r > 0:
        raise SpecError("the long-trial certificate of norm-optimal learning uses the Riccati solve, which needs "
                        "s + r > 0, got s = r = 0", path="learning.s")
    N, n, d, ny, nu = problem.samples, design.samples, design.delay, design.ny, design.nu
    gains = riccati_gains(problem.loop.feedforward_system(), samples=N, delay=d, qe=qe, s=s, r=r)
    Hd = lifted_operator(design)

    no_state_forcing = np.zeros((N, gains.A.shape[0]))

    def solve(y):  # (qe H'H + (s + r) I)^{-1} y: the Riccati passes with the input forcing y alone
        return riccati_passes(gains, no_state_forcing, np.asarray(y, dtype=float).reshape(n, nu))

    if r == 0.0:  # the dense certificate's error iteration I - H A, A = (qe H'H + s I)^{-1} qe H'
        def matvec(v):
            e = v.reshape(n, ny)
            return (e - H.apply(solve(qe * Hd.adjoint(e)))).reshape(-1)

        def rmatvec(v):
            e = v.reshape(n, ny)
            return (e - qe * Hd.apply(solve(H.adjoint(e)))).reshape(-1)

        channels, domain = ny, "error"
    else:  # M = (W + r I)^{-1} (W - qe H_d' H_p), W = qe H_d'H_d + s I; s (qe H'H + (s + r) I)^{-1} on the design model
        def matvec(v):
            u = v.reshape(n, nu)
            extra = 0.0 if same else qe * Hd.adjoint(Hd.apply(u) - H.apply(u))
            return solve(s * u + extra).reshape(-1)

        def rmatvec(v):
            z = solve(v.reshape(n, nu))
            extra = 0.0 if same else qe * (Hd.adjoint(Hd.apply(z)) - H.adjoint(Hd.apply(z)))
            return (s * z + extra).reshape(-1)

        channels, domain = nu, "input"
    structure = ("M is symmetric (norm-optimal on its design model): rho = ||M||_2" if same else
                 "a covered plant: M is neither symmetric nor triangular")
    return IterationOperator(matvec, rmatvec, n * channels, channels, domain, same, None, structure, False,
                             solves=True)


def operator_norm(operator: IterationOperator, *, tol: float = TOLERANCE, steps: int | None = None,
                  seed: int = 0) -> OperatorNorm:
    """``||M||_2`` by Lanczos on ``M'M`` (or on a symmetric M), from products only, in O(n) memory.

    The three-term Lanczos recurrence (no reorthogonalisation: three vectors of the window's size)
    builds the tridiagonal ``T_k``; its largest eigenvalue (Ritz value) ``theta_k`` never exceeds the
    largest eigenvalue of the operator (Cauchy interlacing; a lost orthogonality only repeats
    converged values) and increases with k. It stops when ``theta`` changed by less than ``tol``
    (relative) over the last :data:`CHECK` steps (converged), when the Krylov space is invariant
    (exact), or after ``steps`` steps.

    Parameters
    ----------
    operator : IterationOperator
    tol : float
        Relative change of the Ritz value below which it counts as converged.
    steps : int, optional
        Largest number of Lanczos steps (each one product with M'M, or with a symmetric M); default
        :data:`STEPS`, or :data:`SOLVE_STEPS` for an operator whose products are Riccati solves, scaled
        up by ``BUDGET_WINDOW / n`` for windows shorter than :data:`BUDGET_WINDOW`.
    seed : int
        Seed of the start vector (``numpy.random.default_rng``): the result is reproducible.

    Returns
    -------
    OperatorNorm
        ``value`` is a lower bound of ``||M||_2`` (to rounding); ``tolerance`` is, when converged, the
        last relative change, else the estimate ``(theta_k - theta_{k/2}) / theta_k`` of its distance to
        the limit (the error of an extreme Ritz value in a cluster falls like 1/k^2: the estimate is
        about three times the error).

    Raises
    ------
    NumericalFailure
        A value that is not finite.
    """
    from scipy.linalg import eigvalsh_tridiagonal

    started = time.perf_counter()
    size = operator.size
    count = [0]
    if steps is None:  # the budget is in products x window samples: shorter windows get more steps
        base = SOLVE_STEPS if operator.solves else STEPS
        steps = max(base, base * BUDGET_WINDOW // size)
    steps = int(steps)

    def counted(function):
        def wrapped(v):
            count[0] += 1
            return function(np.asarray(v, dtype=float).reshape(-1))
        return wrapped

    matvec, rmatvec = counted(operator.matvec), counted(operator.rmatvec)
    if size <= SMALL:
        M = np.array([matvec(column) for column in np.eye(size)]).T
        extremes = None
        if operator.symmetric:
            values = np.linalg.eigvalsh(0.5 * (M + M.T))
            extremes = np.array([values[0], values[-1]])
        return OperatorNorm(float(np.linalg.norm(M, 2)), "dense (operator columns)", 0.0, count[0],
                            time.perf_counter() - started, extremes)
    product = matvec if operator.symmetric else (lambda v: rmatvec(matvec(v)))
    v = np.random.default_rng(seed).standard_normal(size)
    v /= np.linalg.norm(v)
    previous, beta = np.zeros(size), 0.0
    alphas, betas, history = [], [], {}
    scale = None
    extremes = (0.0, 0.0)
    tolerance = float("nan")
    for k in range(1, steps + 1):
        w = product(v) - beta * previous
        alpha = float(v @ w)
        w -= alpha * v
        beta = float(np.linalg.norm(w))
        alphas.append(alpha)
        betas.append(beta)
        scale = max(abs(alpha), beta) if scale is None else max(scale, abs(alpha), beta)
        invariant = beta <= 1e-14 * scale
        last = k == steps
        if k % CHECK == 0 or invariant or last:
            diagonal, off = np.array(alphas), np.array(betas[:-1])
            low = eigvalsh_tridiagonal(diagonal, off, select="i", select_range=(0, 0))[0]
            high = eigvalsh_tridiagonal(diagonal, off, select="i", select_range=(k - 1, k - 1))[0]
            extremes = (float(low), float(high))
            theta = max(abs(low), abs(high)) if operator.symmetric else max(high, 0.0)
            history[k] = theta
            earlier = history.get(k - CHECK)
            change = float("inf") if earlier is None else (theta - earlier) / max(theta, 1e-300)
            if invariant:
                tolerance = 0.0
                break
            if change <= tol:
                tolerance = max(change, 0.0)
                break
            if last:
                half = history.get(CHECK * max(1, (k // 2) // CHECK), history[min(history)])
                tolerance = max((theta - half) / max(theta, 1e-300), change if np.isfinite(change) else 0.0)
        previous, v = v, w / beta
    value = theta if operator.symmetric else math.sqrt(theta)
    if not math.isfinite(value):
        raise NumericalFailure(f"||M||_2 is {value!r}: the lifted model is beyond float64")
    if not operator.symmetric:
        tolerance = tolerance / 2  # of a square root
    return OperatorNorm(value, "Lanczos (FFT products)", float(tolerance), count[0], time.perf_counter() - started,
                        np.array(extremes) if operator.symmetric else None)


def operator_convergence(law, problem, *, plant=None, frequency_bound: float = float("nan"),
                         tol: float = TOLERANCE, steps: int | None = None):
    """The long-trial :class:`~optilc.analysis.lifted_iteration.Convergence` of a law: no N x N matrix.

    Parameters
    ----------
    law : LearningLaw
        One of :data:`OPERATOR_LAWS`.
    problem : LearningProblem
    plant : LiftedSystem, optional
        A covered plant's lifted window (default the design model).
    frequency_bound : float
        ``max_w sigma_max(M(w))`` of the same plant, reported beside the Lanczos value.
    tol, steps :
        Lanczos tolerance and step budget (:func:`operator_norm`).

    Returns
    -------
    Convergence
        ``method = "Lanczos (FFT products)"``; eigenvalues exact from the diagonal block (block
        triangular M), the extremes of a symmetric M (``rho = ||M||_2``), or none: then
        ``spectral_radius`` is the upper bound ``||M||_2`` when it is below 1 (``spectral_radius_is_bound``
        True: it proves asymptotic convergence), NaN (not computed) otherwise; ARPACK's Arnoldi does
        not converge on these non-normal operators (measured at n = 2000).
    """
    from optilc.analysis.frequency_view import q_product_bound
    from optilc.analysis.lifted_iteration import Convergence, nonsingular_window

    started = time.perf_counter()
    operator = iteration_operator(law, problem, plant=plant)
    norm = operator_norm(operator, tol=tol, steps=steps)
    window = operator.size // operator.channels
    product = q_product_bound(law, problem, plant=plant)
    if operator.toeplitz_section and np.isfinite(frequency_bound):
        upper, upper_how = float(frequency_bound), "the frequency bound of a Toeplitz section"
    elif np.isfinite(product):
        upper, upper_how = product, "sup_w |Q| x sup_w |1 - L P|, the bounds of Q = T T' and of I - A H"
    else:
        upper, upper_how = float("nan"), ""
    bounded = bool(np.isfinite(upper))
    theory = operator.symmetric and nonsingular_window(law, problem)
    if operator.diagonal_block is not None:
        eigenvalues = np.tile(np.linalg.eigvals(operator.diagonal_block), window)
        rho = float(np.max(np.abs(eigenvalues)))
        how = f"exact: the diagonal block's, each {window} times ({operator.structure})"
    elif operator.symmetric and norm.extremes is not None:
        eigenvalues = norm.extremes.astype(complex)
        rho = norm.value
        how = (f"the extreme eigenvalues by Lanczos, from below ({operator.structure}); rho < 1 and ||M||_2 < 1 "
               "hold on every window by the law's theory (its eigenvalues lie in (-1, 1) when the window's H is "
               "nonsingular, as its diagonal block is here)" if theory else
               f"the extreme eigenvalues by Lanczos, from below ({operator.structure}); an estimate, not a bound")
    else:  # Arnoldi is unreliable on these non-normal operators: only a proven bound stands in for rho
        eigenvalues = np.zeros(0, dtype=complex)
        if bounded and upper < 1:
            rho = upper
            how = (f"not computed ({operator.structure}); the spectral radius reported is the bound "
                   f"rho <= ||M||_2 <= {upper:.4g} < 1 ({upper_how})")
        else:  # the Lanczos value approaches ||M||_2 from below: it bounds nothing
            rho = float("nan")
            how = (f"not computed ({operator.structure}); the Lanczos value {norm.value:.4g} approaches ||M||_2 "
                   "from below, so it proves no bound")
    sigma = norm.value
    # The Lanczos value approaches ||M||_2 from below: ||M||_2 < 1 is proven only by the frequency bound of a
    # Toeplitz section, or by the law's theory; otherwise the value is an estimate that proves nothing.
    estimate = not ((bounded and upper < 1) or theory)
    monotone = (sigma < 1) and not estimate
    return Convergence(iteration_matrix=None, eigenvalues=eigenvalues, spectral_radius=rho, max_singular_value=sigma,
                       transient_peak=1.0 if monotone else float("nan"), domain=operator.domain,
                       method=norm.method,
                       frequency_bound=float(frequency_bound), frequency_bounds_norm=operator.toeplitz_section,
                       norm_tolerance=norm.tolerance, products=norm.products, eigenvalue_method=how,
                       spectral_radius_is_bound=eigenvalues.size == 0 and bool(np.isfinite(rho)),
                       norm_is_estimate=estimate, norm_bound=upper, seconds=time.perf_counter() - started)
