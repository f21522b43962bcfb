"""General lifted learning law (5.17): ``u_{k+1} = u_k + A e_k`` with any matrix A."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, shift_back

__all__ = ["LiftedMatrix"]


@dataclass(frozen=True, eq=False)
class LiftedMatrix(LearningLaw):
    """Lifted law ``u(0..n-1) <- u(0..n-1) + A e(d..d+n-1)`` (non-causal A allowed).

    Parameters
    ----------
    A : (n*nu, n*ny) ndarray
        Learning matrix on the window of ``n = N - d`` samples, time-major stacking.
    delay : int or None
        Assumed delay ``d``; None takes the relative degree.
    """

    A: np.ndarray
    delay: int | None = None
    name = "lifted"

    def init(self, problem) -> Workspace:
        workspace = self._workspace(problem, self.delay)
        shape = (workspace.window * problem.nu, workspace.window * problem.ny)
        A = np.asarray(self.A, dtype=float)
        if A.shape != shape:
            raise DimensionError(
                f"learning.A: expected shape {shape} for a window of {workspace.window} samples "
                f"({problem.samples} samples, delay {workspace.delay}), got {A.shape}")
        workspace.data["A"] = A
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        window = workspace.window
        step = workspace.data["A"] @ shift_back(e, workspace.delay, window).reshape(-1)
        u_next = np.array(u, dtype=float, copy=True)
        u_next[:window] += step.reshape(window, -1)
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        workspace = self.init(problem)
        return LinearLearning(lifted=problem.lifted(workspace.delay), A=workspace.data["A"])

    def parameters(self) -> dict:
        return {"delay": self.delay, "shape": list(np.shape(self.A))}
