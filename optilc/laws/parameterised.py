"""Parameterised feed-forward learning (5.4.3): ``u_ff = Psi theta``, refitted every trial.

Each trial a *target* law of the project proposes the next feed-forward,
``u_des = target.update(u_k, e_k)`` (for P-type ``u_k + eta e_k(t+d)``), and theta is fitted
to it by least squares, ``theta_{k+1} = argmin ||Psi theta - u_des||^2`` (+ ridge term), with
optional bounds on theta, on ``u_ff`` and on its rate (a QP solved by OSQP, warm-started from
trial to trial). Few parameters smooth the learned action and generalise: regressors built from
the reference scale with it, regressors scaled by a task variable schedule the feed-forward.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace

__all__ = ["Parameterised"]


@dataclass(frozen=True, eq=False)
class Parameterised(LearningLaw):
    """Fit ``u_ff = Psi theta`` to the update proposed by a target law, every trial.

    Parameters
    ----------
    target : LearningLaw
        Law whose update is the least-squares target (any law of the project).
    regressors : tuple of basis regressors
        Columns of Psi (see :mod:`optilc.models.basis`).
    context : BasisContext
        Time grid, sample time, reference and task variables the regressors are built on.
    bounds : FitBounds or None
        Bounds on theta, on ``u_ff`` and on its rate; None: plain least squares.
    regularisation : float
        Ridge weight ``lam`` in ``||Psi theta - u_des||^2 + lam ||theta||^2`` (0: none).

    Notes
    -----
    Without bounds, and with the target ``u_des = Q(u + A e)`` on the window,
    ``theta_{k+1} = Psi^+ [Q (I - A H) Psi_w ; Psi_t] theta_k + Psi^+ [Q A e_0 ; 0]``
    (``Psi_w`` the window rows, ``Psi_t`` the last d rows); with Q = I the iteration matrix is
    ``I - Psi^+ A H Psi`` (:func:`optilc.analysis.parameter_iteration`).
    """

    target: LearningLaw
    regressors: tuple
    context: object
    bounds: object | None = None
    regularisation: float = 0.0
    name = "parameterised"

    @cached_property
    def Psi(self) -> np.ndarray:
        """(N, p) basis matrix."""
        from optilc.models.basis import basis_matrix

        return basis_matrix(list(self.regressors), self.context)

    @cached_property
    def names(self) -> list[str]:
        """One name per column of Psi."""
        from optilc.models.basis import basis_names

        return basis_names(list(self.regressors), self.context)

    def _check(self, problem) -> None:
        if problem.nu != 1:
            raise SpecError(f"parameterised feed-forward supports single-input plants so far; this plant has "
                            f"{problem.nu} inputs", path="learning.law")
        if self.Psi.shape[0] != problem.samples:
            raise DimensionError(f"learning.basis: expected {problem.samples} rows (task.samples), got "
                                 f"{self.Psi.shape[0]}")

    def init(self, problem) -> Workspace:
        from optilc.laws.least_squares import ConstrainedLeastSquares

        self._check(problem)
        inner = self.target.init(problem)
        workspace = Workspace(samples=inner.samples, delay=inner.delay, window=inner.window)
        workspace.data["target"] = inner
        workspace.data["fitter"] = ConstrainedLeastSquares(self.Psi, bounds=self.bounds,
                                                           regularisation=self.regularisation)
        workspace.data["fits"] = []
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        desired = self.target.update(workspace.data["target"], u, e, trial=trial)
        fit = workspace.data["fitter"].fit(desired[:, 0])
        workspace.data["fits"].append(fit)
        return fit.u[:, None]

    def state(self, workspace) -> dict:
        """``theta`` of the feed-forward in use and, after a constrained fit, its active bounds."""
        fits = workspace.data["fits"]
        if not fits:
            return {"theta": np.zeros(self.Psi.shape[1]), "active": {}}
        return {"theta": fits[-1].theta, "active": dict(fits[-1].active)}

    def linear_model(self, problem) -> LinearLearning:
        """The target law's lifted model (the parameter iteration is in analysis)."""
        self._check(problem)
        return self.target.linear_model(problem)

    def parameters(self) -> dict:
        return {"target": {"law": self.target.name, **self.target.parameters()},
                "basis": self.names, "regularisation": self.regularisation,
                "bounds": None if self.bounds is None else sorted(self.bounds.groups())}
