"""Q-filtered learning (L.3): ``u_{k+1} = Q (u_k + L e_k)`` with a zero-phase low-pass Q.

``L`` is P- or PD-type on the assumed-delay error,
``(L e)(t) = Gp e(t+d) + Gd (e(t+d) - e(t+d-1))``, and Q is a Butterworth low-pass run
backward then forward between trials (zero phase, magnitude ``|Q|^2``). Its lifted matrix is
``T T'`` with T the lower-triangular Toeplitz matrix of the filter's impulse response; the
filter is applied to the window with zero initial conditions, exactly as ``T T'`` says
(scipy's ``filtfilt`` pads the ends, so its lifted matrix differs: ILC-NOTES section 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from optilc.errors import SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, as_gain, shift_back, spec_gain
from optilc.models.lifted import toeplitz_blocks

__all__ = ["QFilter", "ZeroPhaseLowPass"]


@dataclass(frozen=True)
class ZeroPhaseLowPass:
    """Butterworth low-pass applied backward then forward.

    Parameters
    ----------
    cutoff : float
        Cut-off frequency as a fraction of the Nyquist frequency, in (0, 1).
    order : int
        Butterworth order (the zero-phase filter has twice the attenuation slope).
    """

    cutoff: float
    order: int = 2

    def __post_init__(self):
        if not 0 < self.cutoff < 1:
            raise SpecError(f"expected a fraction of the Nyquist frequency in (0, 1), got {self.cutoff!r}",
                            path="learning.q_filter.cutoff")
        if isinstance(self.order, bool) or not isinstance(self.order, int) or not 1 <= self.order <= 10:
            raise SpecError(f"expected an integer from 1 to 10, got {self.order!r}",
                            path="learning.q_filter.order")

    @cached_property
    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(b, a) of the causal Butterworth filter (powers of z^-1)."""
        from scipy.signal import butter

        return butter(self.order, self.cutoff)

    def apply(self, signal: np.ndarray) -> np.ndarray:
        """``T T' x`` along axis 0 of a (n, channels) array (zero initial conditions)."""
        from scipy.signal import lfilter

        b, a = self.coefficients
        backward = lfilter(b, a, signal[::-1], axis=0)[::-1]
        return lfilter(b, a, backward, axis=0)

    def lifted(self, samples: int, channels: int = 1) -> np.ndarray:
        """(samples*channels, samples*channels) lifted matrix ``T T'`` (per channel)."""
        from scipy.signal import lfilter

        b, a = self.coefficients
        impulse = np.zeros(samples)
        impulse[0] = 1.0
        T = toeplitz_blocks(lfilter(b, a, impulse)[:, None, None], samples)
        return np.kron(T @ T.T, np.eye(channels))


@dataclass(frozen=True)
class QFilter(LearningLaw):
    """Q-filtered P/PD-type law ``u <- Q (u + L e)``.

    Parameters
    ----------
    q : ZeroPhaseLowPass
        The robustness filter Q.
    gp, gd : float or (nu, ny) array_like
        Proportional and difference gains of L (``gd = 0``: P-type).
    delay : int or None
        Assumed delay d; None takes the relative degree.

    Notes
    -----
    The error then converges to a non-zero limit (the fixed point of
    :func:`optilc.analysis.fixed_point`), the price of robustness to high-frequency model error.
    """

    q: ZeroPhaseLowPass
    gp: object = 1.0
    gd: object = 0.0
    delay: int | None = None
    name = "q_filter"

    @classmethod
    def from_spec(cls, section) -> QFilter:
        """From a ``learning: {law: q_filter, q_filter: {cutoff, order}, gp, gd, delay}`` section."""
        q = ZeroPhaseLowPass(cutoff=section.q_filter.cutoff, order=section.q_filter.order)
        return cls(q=q, gp=spec_gain(section.gp), gd=spec_gain(section.gd), delay=section.delay)

    def _gains(self, problem):
        return (as_gain(self.gp, nu=problem.nu, ny=problem.ny, path="learning.gp"),
                as_gain(self.gd, nu=problem.nu, ny=problem.ny, path="learning.gd"))

    def init(self, problem) -> Workspace:
        workspace = self._workspace(problem, self.delay)
        workspace.data["gp"], workspace.data["gd"] = self._gains(problem)
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        d, n = workspace.delay, workspace.window
        ahead = shift_back(e, d, n)
        # e(t+d-1) for t = 0 is e(d-1), before the window (0 when d = 0).
        previous = np.vstack([e[d - 1:d] if d > 0 else np.zeros((1, e.shape[1])), ahead[:-1]])
        learned = ahead @ workspace.data["gp"].T + (ahead - previous) @ workspace.data["gd"].T
        u_next = np.array(u, dtype=float, copy=True)
        u_next[:n] = self.q.apply(u_next[:n] + learned)
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        workspace = self.init(problem)
        lifted = problem.lifted(workspace.delay)
        n, nu = lifted.samples, problem.nu
        gp, gd = workspace.data["gp"], workspace.data["gd"]
        # Lifted L = I kron (gp + gd) - (shift down by one sample) kron gd; the e(d-1) term is a
        # constant of the iteration (before the window) and does not enter the matrix.
        A = np.kron(np.eye(n), gp + gd) - np.kron(np.eye(n, k=-1), gd)
        return LinearLearning(lifted=lifted, A=A, Q=self.q.lifted(n, nu))

    def parameters(self) -> dict:
        def plain(g):
            g = np.asarray(g, dtype=float)
            return float(g) if g.ndim == 0 else g.tolist()

        return {"gp": plain(self.gp), "gd": plain(self.gd), "delay": self.delay,
                "q_cutoff": self.q.cutoff, "q_order": self.q.order}
