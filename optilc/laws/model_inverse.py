"""Model-inverse ILC with a Q-filter: ``u_{k+1} = Q (u_k + alpha L e_k)``, ``L`` a stable inverse of G.

G is the design map the loop learns through, ``problem.loop.feedforward_system()``: from ``u_ff``
to ``y`` when the learned signal is added at the plant input (the plant, or the process
sensitivity ``G_p / (1 + G_p K)`` with feedback), from ``rho`` to ``y`` when it shifts the
reference of the feedback loop (the pre-filter structure: the complementary sensitivity
``T = G_p K / (1 + G_p K)``). On the learning window of the relative degree ``d`` (``u(0 .. n-1)``
paired with ``e(d .. d+n-1)``, :mod:`optilc.laws.base`) the map is ``z^d G = B(z^-1) / A(z^-1)``
with ``b_0 = h_d != 0``. Its zeros are split into

    B(z^-1) = B_s(z^-1) B_u(z^-1),     B_s = h_d prod_{|z_i| < 1 - margin} (1 - z_i z^-1),
                                       B_u =     prod_{others}              (1 - z_i z^-1),

the zeros a causal filter may cancel (B_s) and the others (B_u: outside the unit circle, or on or
near it). The learning filter is then

    zpetc  (Tomizuka 1987):        L = A(z^-1) B_u(z) / (B_s(z^-1) B_u(1)^2)
    stable (Hunt, Meyer, Su 1996): L = A(z^-1) / (B_s(z^-1) B_u(z^-1)), 1/B_u expanded anti-causally

and a minimum-phase map (no B_u) gets the exact inverse ``A / B`` from either. ``B_u(z)`` is the
reversed (anti-causal) factor: ZPETC makes ``L G = B_u(e^-jw) B_u(e^jw) / B_u(1)^2 = |B_u|^2/B_u(1)^2``
real and non-negative at every frequency (zero phase error), 1 at DC. Stable inversion runs the
unstable factor backward in time over the trial (its poles ``1/z_i`` are inside the unit circle
in reversed time), so ``L G = 1`` at every frequency of the infinite trial.

The update applies everything as filters, O(N), never an N x N matrix (DESIGN.md numerical rules):
first the causal ``A / B_s`` on the window error from rest (``scipy.signal.lfilter``), then the
anti-causal part on its output (zero beyond the window), then Q, forward (``causal``) or backward
then forward (``zero_phase``, lifted ``T T'``, magnitude ``|Q|^2``), from rest.

**What that gives on the finite window.** Lower-triangular Toeplitz matrices commute, so the causal
factors cancel exactly in ``L H``:

- ZPETC: ``L H = F_u' F_u / B_u(1)^2``, ``F_u`` the banded lower-triangular Toeplitz matrix of
  ``B_u``: symmetric positive semi-definite, the lifted twin of the zero phase. The input iteration
  ``I - alpha L H`` has the eigenvalues ``1 - alpha lambda_i``, ``lambda_i`` between
  ``sigma_min(F_u)^2 / B_u(1)^2`` and ``max_w |B_u(e^jw)|^2 / B_u(1)^2`` (:attr:`ModelInverse.inverse_peak`),
  so ``0 < alpha < 2 / inverse_peak`` is needed (a zero outside on the negative real axis, a
  sampling zero, gives a peak of 1; one on the positive axis amplifies: ``z_u = 1.5`` gives 25).
  ``sigma_min(F_u)`` falls like ``|z_u|^-n``: one direction, concentrated at the end of the trial
  and alternating for a negative zero, is learned arbitrarily slowly (the spectral radius tends to
  1 as N grows) unless the Q-filter removes it.
- stable inversion: ``L H = I`` except in its last ``m`` rows (``m`` the number of factors in B_u;
  their inverse needs the error after the trial) and rows near them (a difference decaying like
  ``|z_u|^-(n-t)``); ``H L = I`` away from the start (the exact inverse wants input before the trial,
  pre-actuation; the difference decays like the design map's impulse response). The last ``m``
  inputs are not learned, so the lifted spectral radius of ``I - alpha L H`` is exactly 1 and the
  error converges to a non-zero limit on the design model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.errors import NumericalFailure, SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, shift_back
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import is_long, toeplitz_blocks

__all__ = ["ModelInverse", "QTransfer", "model_inverse"]

#: Inversion methods of non-minimum-phase zeros.
INVERSIONS = ("zpetc", "stable")
#: How the Q-filter is applied between trials.
Q_APPLY = ("zero_phase", "causal")
#: Where the learned signal enters the loop (input: the feed-forward structure; reference: the
#: pre-filter structure).
PLACES = ("input", "reference")
#: Default distance to the unit circle below which a zero is not cancelled (zpetc) or refused (stable).
ZERO_MARGIN = 0.01
#: Relative tolerance of a zero and a pole that cancel in the design map (a non-minimal realisation).
CANCEL_TOLERANCE = 1e-6


def _poly(coefficients: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``sum_k c_k x^k`` (ascending powers: a polynomial in z^-1 evaluated at ``x = z^-1``)."""
    return np.polynomial.polynomial.polyval(x, np.asarray(coefficients, dtype=float))


def _finite_vector(value, *, path: str) -> np.ndarray:
    array = np.array(value, dtype=float).reshape(-1) if np.ndim(value) <= 1 else None
    if array is None or array.size == 0:
        raise SpecError(f"expected a non-empty list of coefficients, got {value!r}", path=path)
    if not np.all(np.isfinite(array)):
        raise SpecError(f"expected finite coefficients, got {array.tolist()}", path=path)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class QTransfer:
    """The robustness filter ``Q(z) = num(z^-1) / den(z^-1)``, applied causally or zero-phase.

    Parameters
    ----------
    num, den : (k,) array_like
        Coefficients of ``z^0, z^-1, ...``; ``den[0] != 0`` and the poles inside the unit circle.
    cutoff, order : float, int or None
        Set when Q is a Butterworth low-pass (:meth:`butterworth`): for the report only.
    """

    num: np.ndarray
    den: np.ndarray
    cutoff: float | None = None
    order: int | None = None

    def __post_init__(self):
        num = _finite_vector(self.num, path="learning.q.num")
        den = _finite_vector(self.den, path="learning.q.den")
        if den[0] == 0:
            raise SpecError(f"expected a non-zero first coefficient (of z^0), got {den.tolist()}",
                            path="learning.q.den")
        poles = np.roots(den) if den.size > 1 else np.zeros(0)
        if poles.size and np.max(np.abs(poles)) >= 1.0:
            worst = poles[np.argmax(np.abs(poles))]
            raise SpecError(f"expected a stable Q (poles inside the unit circle), got a pole at {_complex(worst)} "
                            f"(|z| = {abs(worst):.4g})", path="learning.q.den")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    @classmethod
    def butterworth(cls, cutoff: float, order: int = 2) -> QTransfer:
        """The Butterworth low-pass of ``q_filter`` (cutoff a fraction of Nyquist, in (0, 1))."""
        from optilc.laws.q_filter import ZeroPhaseLowPass

        b, a = ZeroPhaseLowPass(cutoff=cutoff, order=order).coefficients
        return cls(num=b, den=a, cutoff=float(cutoff), order=int(order))

    @property
    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(b, a)`` in powers of z^-1 (as :class:`~optilc.laws.q_filter.ZeroPhaseLowPass`)."""
        return self.num, self.den

    def apply(self, signal: np.ndarray, *, zero_phase: bool) -> np.ndarray:
        """``T x`` (causal) or ``T T' x`` (zero phase: backward, then forward) along axis 0, from rest."""
        from scipy.signal import lfilter

        if zero_phase:
            signal = lfilter(self.num, self.den, signal[::-1], axis=0)[::-1]
        return lfilter(self.num, self.den, signal, axis=0)

    def lifted(self, samples: int, *, zero_phase: bool) -> np.ndarray:
        """(samples, samples) lifted Q: ``T`` or ``T T'``, T the lower-triangular Toeplitz of Q's impulse response."""
        T = toeplitz_blocks(_impulse(self.num, self.den, samples)[:, None, None], samples)
        return T @ T.T if zero_phase else T

    def response(self, frequencies: np.ndarray, *, zero_phase: bool) -> np.ndarray:
        """The effective Q at ``frequencies`` (rad/sample): ``|Q(e^jw)|^2`` (zero phase) or ``Q(e^jw)``, complex (F,)."""
        x = np.exp(-1j * np.asarray(frequencies, dtype=float))
        value = _poly(self.num, x) / _poly(self.den, x)
        return np.abs(value) ** 2 + 0j if zero_phase else value

    def describe(self) -> str:
        if self.cutoff is not None:
            return f"Butterworth low-pass, order {self.order}, cut-off {self.cutoff:g} x Nyquist"
        return f"Q(z) = ({_text(self.num)}) / ({_text(self.den)}) in powers of z^-1"


def _impulse(num: np.ndarray, den: np.ndarray, samples: int) -> np.ndarray:
    from scipy.signal import lfilter

    impulse = np.zeros(samples)
    impulse[0] = 1.0
    return lfilter(num, den, impulse)


def _text(coefficients) -> str:
    return ", ".join(f"{c:.6g}" for c in coefficients)


def _complex(z: complex) -> str:
    z = complex(z)
    if abs(z.imag) <= 1e-12 * max(abs(z), 1.0):
        return f"{z.real:.6g}"
    return f"{z.real:.6g}{z.imag:+.6g}j"


@dataclass(frozen=True, eq=False)
class ModelInverse(LearningLaw):
    """Model-inverse law ``u(0..n-1) <- Q (u(0..n-1) + alpha L e(d..d+n-1))`` (SISO).

    Built on a design map by :func:`model_inverse` (which factors it); the fields hold the
    factors, so the law applies the same inverse on every plant it is analysed or run on.

    Parameters
    ----------
    numerator : (p,) array_like
        ``A(z^-1)``, the design map's denominator (monic): the causal part's numerator.
    denominator : (s,) array_like
        ``B_s(z^-1)`` (``h_d`` times the cancelled zeros' factors): the causal part's denominator.
    uncancelled : (m+1,) array_like
        ``B_u(z^-1) = prod (1 - z_i z^-1)`` of the zeros not cancelled (``[1.0]``: none).
    delay : int
        The design map's relative degree d (the window's shift).
    alpha : float
        Learning gain, ``0 < alpha``; ``alpha = 1`` with no Q is deadbeat on a minimum-phase model.
    inversion : {"zpetc", "stable"}
    q : QTransfer or None
        Robustness filter, or None.
    q_apply : {"zero_phase", "causal"}
    at : {"input", "reference"}
        Where the learned signal enters: the plant input (feed-forward structure) or the
        reference of the feedback loop (pre-filter structure); checked against the loop.
    zero_margin : float
        The margin the zeros were split with (recorded for the report).

    Notes
    -----
    Lifted (dense, :meth:`linear_model`): ``A = alpha U T_c`` with ``T_c`` the lower-triangular
    Toeplitz matrix of ``A / B_s`` and ``U`` the anti-causal part (ZPETC: ``F_u' / B_u(1)^2``;
    stable: the upper-triangular Toeplitz matrix of ``1 / B_u`` expanded in powers of z),
    ``Q = T`` or ``T T'``. :meth:`frequency_response` gives ``alpha L(e^jw)`` with the delay
    removed (the symbol of that A in the middle of the trial) and :meth:`q_response` the effective Q,
    for the frequency-domain condition ``|Q (1 - alpha L P)| < 1``.

    References
    ----------
    M. Tomizuka, "Zero phase error tracking algorithm for digital control", J. Dyn. Sys., Meas.,
    Control 109 (1987) 65-68. L. R. Hunt, G. Meyer, R. Su, "Noncausal inverses for linear
    systems", IEEE Trans. Automatic Control 41 (1996) 608-611.
    """

    numerator: np.ndarray
    denominator: np.ndarray
    uncancelled: np.ndarray
    delay: int
    alpha: float = 1.0
    inversion: str = "zpetc"
    q: QTransfer | None = None
    q_apply: str = "zero_phase"
    at: str = "input"
    zero_margin: float = ZERO_MARGIN
    name = "model_inverse"

    def __post_init__(self):
        for field, path in (("numerator", "learning"), ("denominator", "learning"), ("uncancelled", "learning")):
            object.__setattr__(self, field, _finite_vector(getattr(self, field), path=path))
        if self.denominator[0] == 0 or self.uncancelled[0] == 0:
            raise SpecError("the inverse's leading coefficients must be non-zero (h_d and B_u(0) = 1)",
                            path="learning")
        _choice(self.inversion, INVERSIONS, "learning.inversion")
        _choice(self.q_apply, Q_APPLY, "learning.q_apply")
        _choice(self.at, PLACES, "learning.at")
        alpha = self.alpha
        if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.integer, np.floating)) \
                or not math.isfinite(alpha) or alpha <= 0:
            raise SpecError(f"expected a positive number, got {alpha!r}", path="learning.alpha")
        object.__setattr__(self, "alpha", float(alpha))
        if self.q is not None and not isinstance(self.q, QTransfer):
            raise SpecError(f"expected a QTransfer or None, got {type(self.q).__name__}", path="learning.q")
        delay = self.delay
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
            raise SpecError(f"expected a non-negative integer, got {delay!r}", path="learning.delay")
        object.__setattr__(self, "delay", int(delay))
        # The filters run from rest over the window: 1/B_s forward needs its roots inside the unit circle, 1/B_u
        # backward (stable inversion) its roots outside (a law read from an untrusted artifact is checked too).
        cancelled = np.roots(self.denominator) if self.denominator.size > 1 else np.zeros(0)
        if cancelled.size and np.max(np.abs(cancelled)) >= 1.0:
            raise SpecError(f"the causal part of the inverse, 1/B_s, must be stable: expected every zero of B_s inside "
                            f"the unit circle, got |z| = {np.max(np.abs(cancelled)):.6g}", path="learning")
        if self.inversion == "stable" and self.uncancelled.size > 1 \
                and np.min(np.abs(np.roots(self.uncancelled))) <= 1.0:
            raise SpecError(f"stable inversion runs 1/B_u backward in time: expected every zero of B_u outside the unit "
                            f"circle, got |z| = {np.min(np.abs(np.roots(self.uncancelled))):.6g}", path="learning")
        if self.inversion == "zpetc" and self.uncancelled.size > 1 and abs(self.dc_factor) < 1e-12:
            raise SpecError("ZPETC normalises the DC gain by B_u(1), which is zero here (a zero at z = 1)",
                            path="learning.inversion")

    # -- the inverse ------------------------------------------------------------------------------

    @property
    def dc_factor(self) -> float:
        """``B_u(1)``: ZPETC divides by its square."""
        return float(np.sum(self.uncancelled))

    @property
    def inverse_peak(self) -> float:
        """``max_w L(e^jw) P(e^jw) / alpha`` on the design model: ``max_w |B_u|^2 / B_u(1)^2`` (ZPETC), else 1.

        The largest eigenvalue of ``L H / alpha`` is at most this, so ``alpha < 2 / inverse_peak`` keeps the
        input iteration without Q inside the unit circle (ZPETC).
        """
        if self.uncancelled.size == 1 or self.inversion == "stable":
            return 1.0
        w = np.linspace(0.0, np.pi, 4097)
        return float(np.max(np.abs(_poly(self.uncancelled, np.exp(-1j * w))) ** 2) / self.dc_factor ** 2)

    @property
    def zeros_cancelled(self) -> np.ndarray:
        """Zeros of the design map the causal part inverts (complex)."""
        return np.roots(self.denominator) if self.denominator.size > 1 else np.zeros(0, dtype=complex)

    @property
    def zeros_uncancelled(self) -> np.ndarray:
        """Zeros handled by ZPETC's reversed factor or stable inversion's backward pass (complex)."""
        return np.roots(self.uncancelled) if self.uncancelled.size > 1 else np.zeros(0, dtype=complex)

    def learning_filter(self, error: np.ndarray) -> np.ndarray:
        """``alpha L x`` on a window signal ``x`` (n,), zero outside the window; O(n) filters, no matrix.

        The causal part ``A / B_s`` runs first, from rest; then the anti-causal part on its output, taken as
        zero beyond the window, so that ``L H = U F_u`` exactly (the causal factors cancel in
        lower-triangular Toeplitz algebra).
        """
        from scipy.signal import lfilter

        x = lfilter(self.numerator, self.denominator, np.asarray(error, dtype=float).reshape(-1))
        n, m = x.size, self.uncancelled.size - 1
        if m == 0:
            return self.alpha * x
        if self.inversion == "zpetc":
            # B_u(z) x / B_u(1)^2: w(t) = sum_k bu_k x(t + k), x zero beyond the window.
            return (self.alpha / self.dc_factor ** 2) * np.convolve(x, self.uncancelled[::-1])[m:m + n]
        # 1/B_u(z^-1) = z^m / (bu_m + bu_{m-1} z + ... + bu_0 z^m): stable backward in time (poles 1/z_i), then
        # the advance z^m; the backward recursion starts at rest after the window.
        backward = lfilter([1.0], self.uncancelled[::-1], x[::-1])[::-1]
        w = np.zeros(n)
        w[:n - m] = backward[m:]
        return self.alpha * w

    def frequency_response(self, frequencies: np.ndarray) -> np.ndarray:
        """``alpha L(e^jw)`` at ``frequencies`` (rad/sample), the delay removed: complex (F,).

        ``L P`` with ``P(e^jw) = sum_k h_{d+k} e^{-jwk}`` is 1 (exact or stable inverse) or
        ``|B_u(e^jw)|^2 / B_u(1)^2`` (ZPETC), real and non-negative: no phase error.
        """
        x = np.exp(-1j * np.asarray(frequencies, dtype=float))
        value = self.alpha * _poly(self.numerator, x) / _poly(self.denominator, x)
        if self.uncancelled.size > 1:
            if self.inversion == "zpetc":
                value = value * _poly(self.uncancelled, 1.0 / x) / self.dc_factor ** 2
            else:
                value = value / _poly(self.uncancelled, x)
        return value

    def q_response(self, frequencies: np.ndarray) -> np.ndarray:
        """The effective Q at ``frequencies``: ``|Q|^2`` (zero phase), ``Q(e^jw)`` (causal), 1 without Q; complex (F,)."""
        frequencies = np.asarray(frequencies, dtype=float)
        if self.q is None:
            return np.ones(frequencies.shape, dtype=complex)
        return self.q.response(frequencies, zero_phase=self.q_apply == "zero_phase")

    def learning_matrix(self, samples: int) -> np.ndarray:
        """(samples, samples) dense ``alpha L = alpha U T_c`` on a window (analysis of moderate windows only)."""
        n, m = samples, self.uncancelled.size - 1
        causal = toeplitz_blocks(_impulse(self.numerator, self.denominator, n)[:, None, None], n)
        if m == 0:
            return self.alpha * causal
        if self.inversion == "zpetc":
            taps = np.zeros(n)
            taps[:min(m + 1, n)] = self.uncancelled[:n]
            banded = toeplitz_blocks(taps[:, None, None], n)
            return (self.alpha / self.dc_factor ** 2) * banded.T @ causal
        # U[t, j] = r_{j - t - m}, r the impulse response of 1 / (bu_m + ... + bu_0 s) (backward in time).
        reversed_impulse = _impulse(np.array([1.0]), self.uncancelled[::-1], n)
        backward = toeplitz_blocks(reversed_impulse[:, None, None], n, offset=-m)
        return self.alpha * backward.T @ causal

    # -- the law interface --------------------------------------------------------------------------

    def _check(self, problem) -> None:
        if (problem.nu, problem.ny) != (1, 1):
            raise SpecError(f"model-inverse learning is SISO (one learned signal, one output); the loop has "
                            f"{problem.ny} outputs and {problem.nu} learned channels: use norm_optimal or "
                            "gradient for a MIMO loop", path="learning.law")
        structure = getattr(problem.loop, "structure", "feedforward")
        place = "reference" if structure == "prefilter" else "input"
        if self.at != place:
            raise SpecError(_place_message(self.at, structure), path="learning.at")

    def init(self, problem) -> Workspace:
        self._check(problem)
        return self._workspace(problem, self.delay)

    def update(self, workspace, u, e, *, trial=None):
        d, n = workspace.delay, workspace.window
        learned = self.learning_filter(shift_back(np.asarray(e, dtype=float), d, n)[:, 0])
        u_next = np.array(u, dtype=float, copy=True)
        window = u_next[:n, 0] + learned
        if self.q is not None:
            window = self.q.apply(window, zero_phase=self.q_apply == "zero_phase")
        u_next[:n, 0] = window
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        workspace = self.init(problem)
        lifted = problem.lifted(workspace.delay)
        if is_long(lifted):
            raise SpecError(
                f"the dense lifted certificate is limited to {lifted_model.DENSE_LIMIT} samples; this window has "
                f"{lifted.samples}. The law itself runs on long trials (filters, never a matrix); its long-trial "
                "condition is the frequency-domain max_w |Q (1 - alpha L P)| (frequency_response, q_response)",
                path="task.samples")
        n = lifted.samples
        Q = None if self.q is None else self.q.lifted(n, zero_phase=self.q_apply == "zero_phase")
        return LinearLearning(lifted=lifted, A=self.learning_matrix(n), Q=Q)

    def parameters(self) -> dict:
        def pairs(zeros):
            return [[float(z.real), float(z.imag)] for z in zeros]

        return {"alpha": self.alpha, "inversion": self.inversion, "at": self.at, "delay": self.delay,
                "q": None if self.q is None else self.q.describe(), "q_apply": self.q_apply if self.q else None,
                "q_cutoff": None if self.q is None else self.q.cutoff,
                "q_order": None if self.q is None else self.q.order,
                "zero_margin": self.zero_margin, "inverse_peak": self.inverse_peak,
                "zeros_cancelled": pairs(self.zeros_cancelled), "zeros_uncancelled": pairs(self.zeros_uncancelled)}


def _choice(value, choices, path: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise SpecError(f"expected one of {', '.join(repr(c) for c in choices)}, got {value!r}", path=path)


def _place_message(at: str, structure: str) -> str:
    if at == "reference":
        return ("expected 'input' with structure: feedforward (the learned u_ff is added at the plant input and the law "
                "inverts u_ff -> y); got 'reference': to learn a shift of the feedback loop's reference (the law "
                "then inverts the complementary sensitivity T), set structure: prefilter")
    return (f"expected 'reference' with structure: {structure} (the learned rho shifts the set-point of the feedback "
            "loop and the law inverts the complementary sensitivity T); got 'input': to add the learned signal at "
            "the plant input, set structure: feedforward")


def model_inverse(problem, *, alpha: float = 1.0, inversion: str = "zpetc", q: QTransfer | None = None,
                  q_apply: str = "zero_phase", at: str | None = None, zero_margin: float = ZERO_MARGIN) -> ModelInverse:
    """Factor the design map of ``problem`` and build its model-inverse law.

    Parameters
    ----------
    problem : LearningProblem
        The design loop and trial length; the map inverted is ``problem.loop.feedforward_system()``.
    alpha, inversion, q, q_apply
        As :class:`ModelInverse`.
    at : {"input", "reference"} or None
        None follows the loop's structure (feedforward: input; prefilter: reference); a value that
        disagrees with it is refused.
    zero_margin : float
        Zeros with ``|z| >= 1 - zero_margin`` are not cancelled by the causal part (ZPETC: the
        reversed factor; stable inversion refuses those with ``| |z| - 1 | < zero_margin``, which
        have no stable inverse). In (0, 0.5).

    Raises
    ------
    SpecError
        MIMO loops (``learning.law``), a zero stable inversion cannot invert or a zero at ``z = 1``
        for ZPETC (``learning.inversion``, naming the zero), a bad margin (``learning.zero_margin``).
    """
    _choice(inversion, INVERSIONS, "learning.inversion")
    if isinstance(zero_margin, bool) or not isinstance(zero_margin, (int, float)) or not 0 < zero_margin < 0.5:
        raise SpecError(f"expected a number in (0, 0.5), got {zero_margin!r}", path="learning.zero_margin")
    structure = getattr(problem.loop, "structure", "feedforward")
    place = "reference" if structure == "prefilter" else "input"
    if at is None:
        at = place
    _choice(at, PLACES, "learning.at")
    if at != place:
        raise SpecError(_place_message(at, structure), path="learning.at")
    if (problem.nu, problem.ny) != (1, 1):
        raise SpecError(f"model-inverse learning is SISO (one learned signal, one output); the loop has {problem.ny} "
                        f"outputs and {problem.nu} learned channels: use norm_optimal or gradient for a MIMO loop",
                        path="learning.law")
    delay = problem.relative_degree
    numerator, b = _window_polynomials(problem.loop.feedforward_system(), delay)
    zeros = np.roots(b) if b.size > 1 else np.zeros(0, dtype=complex)
    poles = np.roots(numerator) if numerator.size > 1 else np.zeros(0, dtype=complex)
    zeros, poles = _cancel(zeros, poles, margin=zero_margin)
    near = zeros[np.abs(np.abs(zeros) - 1.0) < zero_margin]
    if inversion == "stable" and near.size:
        raise SpecError(
            f"stable inversion needs every zero of the design map off the unit circle (| |z| - 1 | >= zero_margin = "
            f"{zero_margin:g}); it has {_zero_list(near)}: their inverse neither decays forward nor backward in "
            "time. Use inversion: zpetc (which does not invert them), or a smaller learning.zero_margin",
            path="learning.inversion")
    at_one = zeros[np.abs(zeros - 1.0) < zero_margin]
    if inversion == "zpetc" and at_one.size:
        raise SpecError(f"the design map has {_zero_list(at_one)}, at or near z = 1: its DC gain is (almost) zero, "
                        "which ZPETC's normalisation by B_u(1)^2 cannot undo; ILC cannot learn a constant error "
                        "through it", path="learning.inversion")
    cancel = np.abs(zeros) < 1.0 - zero_margin
    denominator = b[0] * _real_poly(zeros[cancel])
    uncancelled = _real_poly(zeros[~cancel])
    numerator = _real_poly(poles)
    _check_factors(b, np.convolve(denominator, uncancelled), numerator, zeros.size < b.size - 1)
    return ModelInverse(numerator=numerator, denominator=denominator, uncancelled=uncancelled, delay=delay,
                        alpha=alpha, inversion=inversion, q=q, q_apply=q_apply, at=at,
                        zero_margin=float(zero_margin))


def _check_factors(b: np.ndarray, product: np.ndarray, numerator: np.ndarray, cancelled: bool) -> None:
    """Refuse a factorisation whose zeros do not rebuild the design map's numerator (roots of a high order)."""
    if cancelled:  # a zero-pole pair was dropped: B has one factor more than the product
        return
    scale = float(np.max(np.abs(b)))
    error = float(np.max(np.abs(product - b))) if product.size == b.size else float("inf")
    if not error <= 1e-6 * scale or not np.all(np.isfinite(numerator)):
        raise NumericalFailure(f"the zeros of the design map's numerator (degree {b.size - 1}) do not rebuild it "
                               f"(relative error {error / scale:.2g}): the polynomial is too ill-conditioned for "
                               "root finding; use a lower-order design model, or another law (norm_optimal, gradient)")


def _zero_list(zeros: np.ndarray) -> str:
    shown = [z for z in zeros if z.imag >= -1e-12 * max(abs(z), 1.0)]
    words = ", ".join(f"{_complex(z)} (|z| = {abs(z):.4g})" for z in shown)
    return f"zero{'s' if len(shown) > 1 else ''} at {words}"


def _real_poly(roots: np.ndarray) -> np.ndarray:
    """``prod (1 - r_i x)`` in ascending powers of x = z^-1 (real for roots in conjugate pairs)."""
    return np.real(np.poly(roots)) if roots.size else np.ones(1)


def _window_polynomials(system, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)``, ascending powers of z^-1, with ``z^delay G = B / A``, ``A`` monic and ``B[0] = h_delay``."""
    import control

    tf = control.tf(system)
    if (tf.noutputs, tf.ninputs) != (1, 1):
        raise SpecError("model-inverse learning is SISO", path="learning.law")
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
    den = den[np.flatnonzero(den)[0]:] if np.any(den) else den
    if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)) or den.size == 0 or den[0] == 0:
        raise NumericalFailure("the design map's transfer function has non-finite or zero coefficients")
    num, den = num / den[0], den / den[0]
    # z^d G = num(z) z^d / den(z): keep the last len(den) - d coefficients of num (degree deg(den) - d).
    keep = den.size - delay
    if keep < 1:
        raise NumericalFailure(f"the design map's relative degree {delay} exceeds its order {den.size - 1}")
    head = num[:max(num.size - keep, 0)]
    scale = float(np.max(np.abs(num))) if num.size else 0.0
    if head.size and np.max(np.abs(head)) > 1e-8 * scale:
        raise NumericalFailure(f"the design map's transfer function has relative degree {den.size - num.size} but "
                               f"its Markov parameters say {delay}: the model is badly conditioned")
    b = np.zeros(keep)
    tail = num[-keep:]
    b[keep - tail.size:] = tail
    if b[0] == 0:
        raise NumericalFailure(f"the design map's first Markov parameter h_{delay} is zero in its transfer function")
    return den, b


def _cancel(zeros: np.ndarray, poles: np.ndarray, *, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Drop the zero-pole pairs of a non-minimal realisation whose zero would not be cancelled otherwise.

    Only zeros with ``|z| >= 1 - margin`` are matched (to :data:`CANCEL_TOLERANCE`): a zero inside is inverted
    with its pole kept in the numerator, exactly, whether or not a pole lies near it.
    """
    zeros, poles = list(zeros), list(poles)
    kept = []
    for z in zeros:
        if abs(z) < 1.0 - margin:
            kept.append(z)
            continue
        distances = [abs(z - p) for p in poles]
        index = int(np.argmin(distances)) if distances else -1
        if index >= 0 and distances[index] <= CANCEL_TOLERANCE * (1.0 + abs(poles[index])):
            poles.pop(index)
        else:
            kept.append(z)
    return np.array(kept, dtype=complex), np.array(poles, dtype=complex)

