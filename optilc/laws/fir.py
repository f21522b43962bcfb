"""FIR learning filter, optionally Q-filtered: ``u_{k+1} = Q (u_k + L e_k)`` by convolution.

The learning filter is a finite impulse response with taps at the offsets
``k = -taps_before .. taps_after``,

    L(z) = sum_k l_k z^{-k},        (L e)(t) = sum_k l_k e(t - k),

so a tap at a *negative* offset ``k = -j`` multiplies the error ``j`` samples *ahead*,
``e(t + j)`` (non-causal: fine between trials, the whole error record is known). On the window
of assumed delay ``d`` (``u(0 .. n-1)`` paired with ``e(d .. d+n-1)``, ``n = N - d``) the update is

    u(t) <- u(t) + sum_k l_k e(d + t - k),     t = 0 .. n-1,

with the error taken as zero outside ``e(d .. d+n-1)``. Its lifted matrix is the banded Toeplitz
matrix ``A[i, j] = l_{i-j}`` (:func:`fir_matrix`), so ``update`` is exactly ``u + A e`` on the
window; it is computed by convolution in O(n * taps), never with A, so trials of tens of
thousands of samples cost milliseconds (DESIGN.md numerical rules). With a Q-filter the result
is then filtered by the zero-phase low-pass (lifted ``T T'``, magnitude ``|T(e^{jw})|^2``).

Taps are designed by :func:`optilc.synthesis.fir_filter` against a set of plants, with a
frequency-grid certificate that does not depend on the trial length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, shift_back
from optilc.laws.q_filter import ZeroPhaseLowPass
from optilc.models.lifted import toeplitz_blocks

__all__ = ["FirLaw", "fir_apply", "fir_frequency_response", "fir_matrix"]


def fir_apply(taps: np.ndarray, taps_before: int, signal: np.ndarray) -> np.ndarray:
    """``(L x)(t) = sum_k l_k x(t - k)`` for ``t = 0 .. n-1``, with ``x`` zero outside ``0 .. n-1``.

    Parameters
    ----------
    taps : (T,) ndarray
        ``l_k`` for ``k = -taps_before .. T - 1 - taps_before``.
    taps_before : int
        Number of non-causal taps (negative offsets, looking ahead in ``x``).
    signal : (n,) ndarray

    Returns
    -------
    (n,) ndarray
        Equal to ``fir_matrix(taps, taps_before, n) @ signal``.
    """
    full = np.convolve(signal, taps)  # full[m] = sum_j taps[j] x[m - j], j = k + taps_before
    return full[taps_before:taps_before + signal.shape[0]]


def fir_matrix(taps: np.ndarray, taps_before: int, samples: int) -> np.ndarray:
    """(samples, samples) banded Toeplitz matrix ``A[i, j] = l_{i-j}`` of the filter (dense).

    For analysis of moderate windows only; :func:`fir_apply` applies it without forming it.
    """
    taps = np.asarray(taps, dtype=float)
    return toeplitz_blocks(taps[:, None, None], samples, offset=taps_before)


def fir_frequency_response(taps: np.ndarray, taps_before: int, frequencies: np.ndarray) -> np.ndarray:
    """``L(e^{jw}) = sum_k l_k e^{-jwk}`` at ``frequencies`` (rad/sample), a complex (F,) array."""
    offsets = np.arange(len(taps)) - taps_before
    return np.exp(-1j * np.outer(frequencies, offsets)) @ np.asarray(taps, dtype=float)


@dataclass(frozen=True, eq=False)
class FirLaw(LearningLaw):
    """FIR learning law ``u(0..n-1) <- Q (u(0..n-1) + L e(d..d+n-1))`` (SISO).

    Parameters
    ----------
    taps : (T,) array_like
        ``l_k`` for ``k = -taps_before .. T - 1 - taps_before`` (see the module docstring for
        the sign convention: negative offsets look ahead in the error).
    taps_before : int
        Number of non-causal taps, ``0 <= taps_before < T``.
    q : ZeroPhaseLowPass or None
        Optional zero-phase Q-filter applied after the learning step.
    delay : int or None
        Assumed delay ``d``; None takes the design model's relative degree.

    Notes
    -----
    Without Q the error obeys ``e_{k+1} = (I - H A) e_k``; with Q the input obeys
    ``u_{k+1} = Q (I - A H) u_k + Q A e_0`` and the error converges to a non-zero limit (the
    fixed point of :func:`optilc.analysis.fixed_point`). The dense :meth:`linear_model` exists
    for windows up to :data:`optilc.analysis.DENSE_LIMIT` samples; for longer trials the
    certificate is the frequency-grid bound of :func:`optilc.synthesis.fir_filter`.
    """

    taps: np.ndarray
    taps_before: int = 0
    q: ZeroPhaseLowPass | None = None
    delay: int | None = None
    name = "fir"

    def __post_init__(self):
        taps = np.array(self.taps, dtype=float)
        if taps.ndim != 1 or taps.size == 0:
            raise DimensionError(f"learning.taps: expected a non-empty 1-D array of filter taps, "
                                 f"got shape {taps.shape}")
        if not np.all(np.isfinite(taps)):
            raise SpecError("expected finite filter taps, got NaN or inf", path="learning.taps")
        before = self.taps_before
        if isinstance(before, bool) or not isinstance(before, (int, np.integer)) or not 0 <= before < taps.size:
            raise SpecError(f"expected an integer from 0 to {taps.size - 1} (fewer than the "
                            f"{taps.size} taps), got {before!r}", path="learning.taps_before")
        if self.q is not None and not isinstance(self.q, ZeroPhaseLowPass):
            raise SpecError(f"expected a ZeroPhaseLowPass or None, got {type(self.q).__name__}",
                            path="learning.q_filter")
        delay = self.delay
        if delay is not None and (isinstance(delay, bool) or not isinstance(delay, (int, np.integer))
                                  or delay < 0):
            raise SpecError(f"expected a non-negative integer or None, got {delay!r}", path="learning.delay")
        taps.setflags(write=False)
        object.__setattr__(self, "taps", taps)
        object.__setattr__(self, "taps_before", int(before))

    @property
    def taps_after(self) -> int:
        """Number of causal taps beyond ``l_0`` (largest offset)."""
        return self.taps.size - 1 - self.taps_before

    @property
    def offsets(self) -> np.ndarray:
        """(T,) int array of the offsets ``k = -taps_before .. taps_after`` of :attr:`taps`."""
        return np.arange(self.taps.size) - self.taps_before

    def frequency_response(self, frequencies: np.ndarray) -> np.ndarray:
        """``L(e^{jw})`` at ``frequencies`` (rad/sample), complex (F,) array."""
        return fir_frequency_response(self.taps, self.taps_before, np.asarray(frequencies, dtype=float))

    def init(self, problem) -> Workspace:
        if (problem.nu, problem.ny) != (1, 1):
            raise DimensionError(f"the FIR learning law is SISO; the loop has {problem.ny} outputs "
                                 f"and {problem.nu} inputs")
        return self._workspace(problem, self.delay)

    def update(self, workspace, u, e, *, trial=None):
        d, n = workspace.delay, workspace.window
        learned = fir_apply(self.taps, self.taps_before, shift_back(e, d, n)[:, 0])
        u_next = np.array(u, dtype=float, copy=True)
        window = u_next[:n, 0] + learned
        u_next[:n, 0] = window if self.q is None else self.q.apply(window[:, None])[:, 0]
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        from optilc.models.lifted import DENSE_LIMIT, is_long

        workspace = self.init(problem)
        lifted = problem.lifted(workspace.delay)
        if is_long(lifted):
            raise SpecError(
                f"the dense lifted certificate is limited to {DENSE_LIMIT} samples; this window has "
                f"{lifted.samples}. For long trials the certificate that applies is the FIR design's "
                f"frequency-grid certificate (optilc.synthesis.fir_filter: the bound on "
                f"max_w |Q (1 - L P_i)|, independent of the trial length)", path="task.samples")
        n = lifted.samples
        A = fir_matrix(self.taps, self.taps_before, n)
        return LinearLearning(lifted=lifted, A=A, Q=None if self.q is None else self.q.lifted(n))

    def predict(self, lifted, initial_error: np.ndarray, trials: int) -> np.ndarray:
        """Window errors the lifted model predicts, without forming a matrix (any trial length).

        Iterates ``u_{k+1} = Q (u_k + L e_k)``, ``e_k = e_0 - H u_k`` from ``u_0 = 0``, applying
        H by :meth:`optilc.models.lifted.LiftedSystem.apply` and L by convolution.

        Parameters
        ----------
        lifted : LiftedSystem
            Model over the window (SISO), for this law's delay.
        initial_error : (n,) ndarray
            ``e_0(d .. d+n-1)``.
        trials : int
            Number of updates.

        Returns
        -------
        (trials+1, n) ndarray
            ``e_0 .. e_trials`` on the window.
        """
        e0 = np.asarray(initial_error, dtype=float).reshape(-1)
        if (lifted.ny, lifted.nu) != (1, 1) or e0.size != lifted.samples:
            raise DimensionError(f"expected a SISO lifted model and an error of {lifted.samples} samples, "
                                 f"got a ({lifted.ny}, {lifted.nu}) model and {e0.size} samples")
        errors = np.empty((trials + 1, e0.size))
        errors[0] = e0
        u = np.zeros(e0.size)
        for k in range(trials):
            u = u + fir_apply(self.taps, self.taps_before, errors[k])
            if self.q is not None:
                u = self.q.apply(u[:, None])[:, 0]
            errors[k + 1] = e0 - lifted.apply(u[:, None])[:, 0]
        return errors

    def parameters(self) -> dict:
        return {"taps": self.taps.tolist(), "taps_before": self.taps_before,
                "taps_after": self.taps_after, "delay": self.delay,
                "q_cutoff": None if self.q is None else self.q.cutoff,
                "q_order": None if self.q is None else self.q.order}
