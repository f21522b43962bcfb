"""Norm-optimal learning (ILC-NOTES section 3): each update minimises a quadratic trial cost.

``u_{k+1}`` minimises ``||e_{k+1}||_Qe^2 + ||u_{k+1} - u_k||_S^2 + ||u_{k+1}||_R^2`` with the
next error predicted by the design model, ``e_{k+1} = e_k - H (u_{k+1} - u_k)``. This module
solves it with the dense lifted H and a Cholesky factorisation made once per experiment up to
:data:`optilc.analysis.DENSE_LIMIT` samples x channels, and above that by the Riccati recursion
on the design map's state-space model (:mod:`optilc.laws.norm_optimal_riccati`: O(N n_x^3) once,
O(N n_x^2) per trial, no lifted matrix; DESIGN.md numerical rules). Bounds on the input (the
constrained QP) are not covered here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, shift_back
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import is_long

__all__ = ["NormOptimal"]

#: Largest condition number, estimated from the Cholesky factor, accepted for a factorised
#: matrix; beyond it the update would mostly amplify round-off.
CONDITION_LIMIT = 1e12


@dataclass(frozen=True)
class NormOptimal(LearningLaw):
    """Norm-optimal law with scalar weights ``Qe = qe I``, ``S = s I``, ``R = r I``.

    On the window ``u(0 .. n-1)``, ``e(d .. d+n-1)`` (``n = N - d``)::

        u_{k+1} = (H'QeH + S + R)^{-1} ((H'QeH + S) u_k + H'Qe e_k)
                = u_k + (H'QeH + S + R)^{-1} (H'Qe e_k - R u_k)

    with H the design model's lifted window matrix (``problem.lifted(d).H``). The last ``d``
    inputs reach no output inside the trial and are left unchanged (window convention).

    Parameters
    ----------
    qe : float
        Weight of the predicted next error, ``> 0``.
    s : float
        Weight of the input change between trials, ``>= 0``: larger is slower and more robust.
    r : float
        Weight of the input itself, ``>= 0``: ``r > 0`` trades final error for input size, so
        the error converges to a non-zero limit.
    delay : int or None
        Assumed delay ``d``; None takes the design model's relative degree.

    Notes
    -----
    With ``M = H'QeH + S + R`` the input iteration matrix is ``M^{-1} S``, symmetric with
    eigenvalues ``s / (qe sigma_i^2 + s + r)`` (``sigma_i`` the singular values of H), so the
    iteration converges on the design model for every H once ``s + r > 0``. With ``r = 0`` the
    error obeys ``e_{k+1} = (I - H (H'H + (s/qe) I)^{-1} H') e_k``, whose norm is below 1 when H
    has full row rank: the error 2-norm decreases monotonically. With ``r > 0`` the limit is the
    Tikhonov solution ``u* = (H'H + (r/qe) I)^{-1} H' e_0``, independent of ``s``.

    The law is linear: :meth:`linear_model` writes it as ``u <- Q (u + A e)`` with
    ``Q = M^{-1} (H'QeH + S)`` and ``A = (H'QeH + S)^{-1} H'Qe`` (``Q = None`` when ``r = 0``),
    which needs ``H'QeH + S`` invertible: ``s > 0`` or H of full column rank.
    """

    qe: float = 1.0
    s: float = 0.0
    r: float = 0.0
    delay: int | None = None
    name = "norm_optimal"

    @classmethod
    def from_spec(cls, section) -> NormOptimal:
        """From a ``learning: {law: norm_optimal, qe, s, r, delay}`` section."""
        return cls(qe=section.qe, s=section.s, r=section.r, delay=section.delay)

    def __post_init__(self):
        _check_weight(self.qe, "learning.qe", positive=True)
        _check_weight(self.s, "learning.s", positive=False)
        _check_weight(self.r, "learning.r", positive=False)
        if self.delay is not None and (isinstance(self.delay, bool) or not isinstance(self.delay, (int, np.integer))
                                       or self.delay < 0):
            raise SpecError(f"expected a non-negative integer or null, got {self.delay!r}",
                            path="learning.delay")

    def init(self, problem) -> Workspace:
        workspace = self._workspace(problem, self.delay)
        if is_long(problem.lifted(workspace.delay)):
            # Long windows: the Riccati recursion on the state-space model, never the lifted H.
            from optilc.laws.norm_optimal_riccati import riccati_gains

            _check_weights_solvable(self.s, self.r)
            workspace.data["riccati"] = riccati_gains(
                problem.loop.feedforward_system(), samples=problem.samples, delay=workspace.delay,
                qe=float(self.qe), s=float(self.s), r=float(self.r))
            return workspace
        H = self._window_matrix(problem, workspace.delay)
        normal = float(self.qe) * (H.T @ H)
        workspace.data["H"] = H
        workspace.data["factor"] = _cholesky(
            normal + (float(self.s) + float(self.r)) * np.eye(H.shape[1]), "H'QeH + S + R",
            hint="increase s or r")
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        from scipy.linalg import cho_solve

        d, n = workspace.delay, workspace.window
        if "riccati" in workspace.data:
            from optilc.laws.norm_optimal_riccati import riccati_step

            u_next = np.array(u, dtype=float, copy=True)
            u_next[:n] += riccati_step(workspace.data["riccati"], e, u_next)
            return u_next
        H = workspace.data["H"]
        u_window = np.asarray(u, dtype=float)[:n].reshape(-1)
        e_window = shift_back(np.asarray(e, dtype=float), d, n).reshape(-1)
        # M^{-1}((M - R) u + H'Qe e) = u + M^{-1}(H'Qe e - R u): one solve with the stored factor.
        rhs = float(self.qe) * (H.T @ e_window) - float(self.r) * u_window
        step = cho_solve(workspace.data["factor"], rhs)
        u_next = np.array(u, dtype=float, copy=True)
        u_next[:n] += step.reshape(n, -1)
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        from scipy.linalg import cho_solve

        workspace = self._workspace(problem, self.delay)
        H = self._window_matrix(problem, workspace.delay)
        qe, s, r = float(self.qe), float(self.s), float(self.r)
        identity = np.eye(H.shape[1])
        moving = qe * (H.T @ H) + s * identity  # H'QeH + S
        A = cho_solve(_cholesky(moving, "H'QeH + S",
                                hint="the Q-filter form u <- Q(u + A e) needs s > 0 or a lifted H of "
                                     "full column rank"), qe * H.T)
        if r == 0.0:
            return LinearLearning(lifted=problem.lifted(workspace.delay), A=A)
        Q = cho_solve(_cholesky(moving + r * identity, "H'QeH + S + R", hint="increase s or r"), moving)
        return LinearLearning(lifted=problem.lifted(workspace.delay), A=A, Q=Q)

    def parameters(self) -> dict:
        return {"qe": float(self.qe), "s": float(self.s), "r": float(self.r), "delay": self.delay}

    @staticmethod
    def _window_matrix(problem, delay: int) -> np.ndarray:
        """Dense lifted H of the window, refused (before it is formed) above DENSE_LIMIT."""
        lifted = problem.lifted(delay)
        if is_long(lifted):
            raise SpecError(
                f"the dense lifted matrices of norm-optimal learning (its linear model for the certificate) "
                f"are limited to {lifted_model.DENSE_LIMIT} samples x channels; got a {lifted.samples}-sample "
                f"window ({lifted.nu} inputs, {lifted.ny} outputs). The update itself runs on long windows "
                "(the Riccati solve); its input iteration has the eigenvalues s / (qe sigma_i^2 + s + r) < 1 "
                "for every plant model, but the dense certificate of a long window is not computed",
                path="task.samples")
        return lifted.H


def _check_weights_solvable(s, r) -> None:
    """The Riccati solve needs ``s + r > 0`` (then every ``G_t`` is positive definite)."""
    if not float(s) + float(r) > 0:
        raise SpecError("norm-optimal learning on a long window (the Riccati solve) needs s + r > 0, got s = r = 0: "
                        "give s (a slower, more robust step) or r", path="learning.s")


def _check_weight(value, path: str, *, positive: bool) -> None:
    bound = "positive" if positive else "non-negative"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SpecError(f"expected a {bound} number, got {value!r}", path=path)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise SpecError(f"expected a {bound} number, got {value!r}", path=path)


def _cholesky(matrix: np.ndarray, name: str, *, hint: str):
    """``cho_factor`` of a symmetric matrix, refused when it is not (numerically) positive definite."""
    from scipy.linalg import LinAlgError, cho_factor

    if not np.all(np.isfinite(matrix)):
        raise SpecError(f"{name} has non-finite entries (check the design model)")
    try:
        factor = cho_factor(matrix, lower=True)
    except LinAlgError:
        raise SpecError(f"{name} is singular (not positive definite) on this window: {hint}") from None
    diagonal = np.abs(np.diag(factor[0]))
    # cond(M) >= (max L_ii / min L_ii)^2: a cheap lower bound of the condition number.
    estimate = (diagonal.max() / diagonal.min()) ** 2 if diagonal.min() > 0 else math.inf
    if not estimate < CONDITION_LIMIT:
        raise SpecError(f"{name} is numerically singular on this window (condition number at least "
                        f"{estimate:.3g}): {hint}")
    return factor
