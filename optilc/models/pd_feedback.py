"""PD feedback on the tracking error and its rate, the feedback of the robot loop (ILC-NOTES section 9).

::

    z = e' + a e,   u_fb = L z,   e = r - y - n,   e' = r' - y'

``y'`` is the plant's measured output rate (the joint rates of a manipulator,
``plant.output_rate``), ``r'`` the reference rate. The feedback has no state and acts at once
(direct feedthrough from e to u_fb); the plant it closes the loop around must be strictly
proper. It has no transfer function from e alone (it reads ``y'``), so the lifted analysis of the
linear laws does not apply to its loop: the robot laws' argument is the composite energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError

__all__ = ["PdFeedback", "as_gain_matrix"]


def as_gain_matrix(gain, n: int, path: str) -> np.ndarray:
    """A scalar, a per-joint list (diagonal) or an (n, n) matrix -> symmetric positive definite (n, n)."""
    array = np.asarray(gain, dtype=float)
    if array.ndim == 0:
        array = np.eye(n) * float(array)
    elif array.ndim == 1 or (array.ndim == 2 and array.shape[0] == 1 and n > 1):
        array = array.reshape(-1)
        if array.size != n:
            raise SpecError(f"expected 1, {n} or {n}x{n} gains, got {array.size}", path=path)
        array = np.diag(array)
    if array.shape != (n, n):
        raise SpecError(f"expected an {n}x{n} gain matrix, got shape {array.shape}", path=path)
    if not np.allclose(array, array.T) or np.linalg.eigvalsh(array).min() <= 0:
        raise SpecError(f"expected a symmetric positive definite gain (L > 0), got {array.tolist()}", path=path)
    return array


@dataclass(frozen=True, eq=False)
class PdFeedback:
    """``u_fb = L (e' + a e)`` for a plant with ``n`` outputs and ``n`` inputs.

    Parameters
    ----------
    L : float, (n,) or (n, n) array_like
        Gain, symmetric positive definite (N m s/rad for an arm).
    a : float
        Corner of the PD, 1/s (> 0).
    dt : float
        Sample time of the loop, s.
    channels : int
        n, the number of error channels (joints).
    """

    L: np.ndarray
    a: float
    dt: float
    channels: int

    #: Stateless; reads the error rate (see the module docstring).
    nx = 0
    uses_error_rate = True
    feedthrough = True

    def __post_init__(self):
        object.__setattr__(self, "L", as_gain_matrix(self.L, self.channels, "feedback.L"))
        if not (np.isfinite(self.a) and self.a > 0):
            raise SpecError(f"expected a > 0 (1/s), got {self.a!r}", path="feedback.a")
        object.__setattr__(self, "a", float(self.a))

    @property
    def nu(self) -> int:
        """Error channels in."""
        return self.channels

    @property
    def ny(self) -> int:
        """Inputs out."""
        return self.channels

    @property
    def gain_text(self) -> str:
        """L as text: ``5``, ``diag(30, 15, 4)``, or ``[a, b; c, d]`` when it is not diagonal."""
        L = np.atleast_2d(self.L)
        if np.count_nonzero(L - np.diag(np.diag(L))) == 0:  # diagonal: one gain per joint
            gains = ", ".join(f"{g:.4g}" for g in np.diag(L))
            return gains if L.shape[0] == 1 else f"diag({gains})"
        return "[" + "; ".join(", ".join(f"{x:.4g}" for x in row) for row in L) + "]"

    @property
    def description(self) -> str:
        return f"PD u_fb = L (e' + a e), a = {self.a:g} 1/s, L = {self.gain_text}"

    def error_rate_term(self, e, e_rate):
        """CasADi ``z = e' + a e``."""
        return e_rate + self.a * e

    def output_from_error(self, e, e_rate):
        """CasADi ``(u_fb, z)`` for one sample."""
        import casadi as ca

        z = self.error_rate_term(e, e_rate)
        return ca.DM(self.L) @ z, z
