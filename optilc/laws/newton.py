"""Newton and Gauss-Newton ILC on a non-linear design model (ILC-NOTES section 7, [SA] 5.4.2).

The design model's trial map ``y = f(u)`` (CasADi, :class:`optilc.simulation.trial_map.TrialMap`) is
linearised at the current feed-forward; its exact Jacobian ``J`` comes from automatic
differentiation. On the learning window (assumed delay ``d``, ``u(0 .. n-1)`` paired with
``e(d .. d+n-1)``, ``n = N - d``, as every law in optilc) the update is

    Newton:        J_w du = e_w,                                   u <- u + beta du
    Gauss-Newton:  du = argmin ||e_w - J_w du||^2 + reg ||du||^2,  u <- u + beta du

with ``0 < beta <= 1``. Nothing ``N x N`` is formed:

- Newton with ``d`` equal to the structural delay solves the lower-triangular ``J_w du = e_w``
  exactly by a causal forward sweep of the linearised loop (one compiled CasADi call,
  :func:`optilc.simulation.trial_map.newton_sweep_function`), then checks the residual with one ``J v``
  product and refines (``du += sweep(residual)``) while it exceeds ``tolerance``.
- Newton with a longer assumed delay (``J_w`` no longer triangular) uses GMRES on ``J v``.
- Gauss-Newton uses LSQR on ``J v`` / ``J' w`` (damping ``sqrt(reg)``); it also handles
  non-square loops.

On the design model itself with ``beta = 1``, Newton is deadbeat on an LTI loop and converges
locally quadratically on a smooth non-linear one (standard Newton theory: ``J_w`` invertible
and Lipschitz near the solution); with ``beta < 1`` the local rate is ``1 - beta``. On a plant
other than the model the local iteration is ``e <- (I - beta J_plant J_model^{-1}) e``
(:func:`optilc.analysis.newton.newton_certificate`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from optilc.errors import SolverFailure, SpecError
from optilc.laws.base import LearningLaw, Workspace, shift_back

__all__ = ["NewtonIlc"]

METHODS = ("newton", "gauss_newton")


@dataclass(frozen=True, kw_only=True)
class NewtonIlc(LearningLaw):
    """Newton / Gauss-Newton ILC: ``u <- u + beta J^{-1} e`` with the exact model Jacobian.

    Parameters
    ----------
    beta : float
        Step length, ``0 < beta <= 1`` (1: full Newton step).
    method : {"newton", "gauss_newton"}
        ``newton`` solves ``J_w du = e_w`` (square loops); ``gauss_newton`` minimises
        ``||e_w - J_w du||^2 + regularisation ||du||^2``.
    regularisation : float
        Tikhonov weight of Gauss-Newton (>= 0); must be 0 for ``newton``.
    delay : int or None
        Assumed delay ``d``; None takes the loop's structural delay
        (:func:`optilc.simulation.trial_map.structural_delay`). Newton refuses a shorter one (``J_w``
        then has a zero diagonal: singular).
    tolerance : float
        Relative residual ``||e_w - J_w du|| / ||e_w||`` the linear solve must reach
        (Newton; the stopping tolerance of GMRES / LSQR).
    max_iterations : int
        Largest number of refinement steps (sweep), GMRES restarts or LSQR iterations.

    Notes
    -----
    ``state(workspace)`` reports the last linear solve: solver, iterations and relative
    residual, so ``History.params[k]`` tells how the feed-forward of trial k was computed.
    The law needs the reference and disturbances of the task (``LearningProblem.reference``,
    ``.disturbances``), which :func:`optilc.simulation.experiment.run` passes.
    """

    beta: float = 1.0
    method: str = "newton"
    regularisation: float = 0.0
    delay: int | None = None
    tolerance: float = 1e-10
    max_iterations: int = 200
    name = "newton"

    @classmethod
    def from_spec(cls, section) -> NewtonIlc:
        """From a ``learning: {law: newton, beta, method, regularisation, delay, ...}`` section."""
        return cls(beta=section.beta, method=section.method, regularisation=section.regularisation,
                   delay=section.delay, tolerance=section.tolerance, max_iterations=section.max_iterations)
    #: No lifted linear model: optilc.studies.assessment.assess and certify refuse it with a clear message.
    nonlinear = True

    def __post_init__(self):
        if not _real(self.beta) or not 0 < self.beta <= 1:
            raise SpecError(f"expected a step length 0 < beta <= 1, got {self.beta!r}", path="learning.beta")
        if self.method not in METHODS:
            raise SpecError(f"expected one of {', '.join(METHODS)}, got {self.method!r}", path="learning.method")
        if not _real(self.regularisation) or self.regularisation < 0:
            raise SpecError(f"expected a regularisation >= 0, got {self.regularisation!r}",
                            path="learning.regularisation")
        if self.method == "newton" and self.regularisation > 0:
            raise SpecError("regularisation applies to method: gauss_newton (Newton solves J du = e exactly); "
                            f"got {self.regularisation!r} with method: newton", path="learning.regularisation")
        if self.delay is not None and (isinstance(self.delay, bool) or not isinstance(self.delay, numbers.Integral)
                                       or self.delay < 0):
            raise SpecError(f"expected a non-negative integer delay, got {self.delay!r}", path="learning.delay")
        if not _real(self.tolerance) or not 0 < self.tolerance < 1:
            raise SpecError(f"expected a relative tolerance 0 < tolerance < 1, got {self.tolerance!r}",
                            path="learning.tolerance")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, numbers.Integral) \
                or self.max_iterations < 1:
            raise SpecError(f"expected a positive integer, got {self.max_iterations!r}",
                            path="learning.max_iterations")

    # ----------------------------------------------------------------------------------------

    def init(self, problem) -> Workspace:
        from optilc.simulation.trial_map import TrialMap, newton_sweep_function, structural_delay

        trial_map = TrialMap.for_problem(problem)
        structural = structural_delay(problem.loop)
        used = structural if self.delay is None else int(self.delay)
        if used >= problem.samples:
            raise SpecError(f"expected a delay shorter than the trial ({problem.samples} samples), got {used}",
                            path="learning.delay")
        if self.method == "newton" and used < structural:
            raise SpecError(f"assumed delay {used} is shorter than the loop's delay {structural}: the window "
                            "Jacobian has a zero diagonal and is singular, so the Newton step does not exist; "
                            f"use delay: {structural} (or null)", path="learning.delay")
        if self.method == "newton" and trial_map.nu != trial_map.ny:
            raise SpecError(f"Newton ILC needs as many learned inputs as outputs (got {trial_map.nu} and "
                            f"{trial_map.ny}); use method: gauss_newton", path="learning.method")
        workspace = Workspace(samples=problem.samples, delay=used, window=problem.samples - used)
        workspace.data.update(trial_map=trial_map, structural_delay=structural, last=None, solves=[])
        if self.method == "newton" and used == structural:
            workspace.data["sweep"] = newton_sweep_function(problem.loop, used, workspace.window)
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        u = np.array(u, dtype=float, copy=True)
        target = shift_back(np.asarray(e, dtype=float), workspace.delay, workspace.window)
        if "sweep" in workspace.data:
            step, info = self._sweep_solve(workspace, u, target)
        elif self.method == "newton":
            step, info = self._gmres_solve(workspace, u, target)
        else:
            step, info = self._lsqr_solve(workspace, u, target)
        _check_step(step)
        info["trial"] = len(workspace.data["solves"])
        workspace.data["solves"].append(info)
        workspace.data["last"] = info
        u[: workspace.window] += self.beta * step
        return u

    def state(self, workspace) -> dict | None:
        """The linear solve that produced the current feed-forward (None before the first update)."""
        last = workspace.data.get("last")
        return None if last is None else dict(last)

    def linear_model(self, problem):
        raise SpecError(
            "newton learning is non-linear: its update depends on the model Jacobian at the current "
            "feed-forward, so it has no lifted linear model (no fixed A) and no spectral-radius certificate; "
            "use optilc.analysis.newton.newton_certificate (local convergence, Jacobian diagonal range) and "
            "optilc.gain_bounds instead", path="learning.law")

    def parameters(self) -> dict:
        return {"beta": float(self.beta), "method": self.method, "regularisation": float(self.regularisation),
                "delay": self.delay, "tolerance": float(self.tolerance), "max_iterations": int(self.max_iterations)}

    # ----------------------------------------------------------------------------------------
    # Linear solves on the window, all matrix-free
    # ----------------------------------------------------------------------------------------

    @staticmethod
    def _window_products(workspace, u):
        """``J_w x`` and ``J_w' y`` as functions of flat window vectors (time-major)."""
        trial_map = workspace.data["trial_map"]
        d, n, N = workspace.delay, workspace.window, workspace.samples
        nl, ny = trial_map.nu, trial_map.ny

        def matvec(x):
            v = np.zeros((N, nl))
            v[:n] = np.reshape(x, (n, nl))
            return trial_map.jvp(u, v)[d:d + n].reshape(-1)

        def rmatvec(y):
            w = np.zeros((N, ny))
            w[d:d + n] = np.reshape(y, (n, ny))
            return trial_map.vjp(u, w)[:n].reshape(-1)

        return matvec, rmatvec

    def _sweep_solve(self, workspace, u, target):
        from optilc.simulation.trial_map import _dense, _windows

        trial_map = workspace.data["trial_map"]
        d, n = workspace.delay, workspace.window
        Z, W = trial_map.states(u), trial_map.exogenous(u)
        S0, rest = _windows(trial_map.loop, W, d, n)
        sweep = workspace.data["sweep"]
        dz0 = np.zeros(Z.shape[0])
        matvec, _ = self._window_products(workspace, u)

        def solve(rhs):
            return _dense(sweep(dz0, Z[:, :n], S0, rest, rhs.T)[1]).T

        scale = max(np.linalg.norm(target), 1e-300)
        step = _check_step(solve(target))
        residual = np.linalg.norm(target.reshape(-1) - matvec(step.reshape(-1))) / scale
        iterations = 1
        # Iterative refinement: the sweep is an exact inverse up to round-off, which an
        # ill-conditioned J_w (long trials, small gains) amplifies; one more sweep of the
        # residual recovers the lost digits.
        while residual > self.tolerance and iterations < self.max_iterations and np.isfinite(residual):
            correction = solve(target - matvec(step.reshape(-1)).reshape(target.shape))
            candidate = step + correction
            new = np.linalg.norm(target.reshape(-1) - matvec(candidate.reshape(-1))) / scale
            iterations += 1
            if not new < residual:
                break
            step, residual = candidate, new
        return step, {"solver": "forward sweep", "iterations": iterations, "residual": float(residual),
                      "converged": bool(residual <= self.tolerance)}

    def _operator(self, workspace, u):
        from scipy.sparse.linalg import LinearOperator

        trial_map = workspace.data["trial_map"]
        n = workspace.window
        matvec, rmatvec = self._window_products(workspace, u)
        return LinearOperator((n * trial_map.ny, n * trial_map.nu), matvec=matvec, rmatvec=rmatvec,
                              dtype=float)

    def _gmres_solve(self, workspace, u, target):
        from scipy.sparse.linalg import gmres

        operator = self._operator(workspace, u)
        b = target.reshape(-1)
        count = {"matvec": 0}

        def callback(_):
            count["matvec"] += 1

        x, info = gmres(operator, b, rtol=self.tolerance, atol=0.0, restart=min(b.size, 200),
                        maxiter=self.max_iterations, callback=callback, callback_type="pr_norm")
        residual = np.linalg.norm(b - operator.matvec(x)) / max(np.linalg.norm(b), 1e-300)
        return x.reshape(workspace.window, -1), {"solver": "gmres", "iterations": count["matvec"],
                                                 "residual": float(residual), "converged": info == 0}

    def _lsqr_solve(self, workspace, u, target):
        from scipy.sparse.linalg import lsqr

        operator = self._operator(workspace, u)
        b = target.reshape(-1)
        result = lsqr(operator, b, damp=math.sqrt(self.regularisation), atol=self.tolerance,
                      btol=self.tolerance, iter_lim=self.max_iterations)
        x, istop, itn = result[0], result[1], result[2]
        residual = np.linalg.norm(b - operator.matvec(x)) / max(np.linalg.norm(b), 1e-300)
        return x.reshape(workspace.window, -1), {"solver": "lsqr", "iterations": int(itn),
                                                 "residual": float(residual), "converged": istop in (1, 2),
                                                 "stop_reason": int(istop)}


def _check_step(step: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(step)):
        raise SolverFailure(
            "the Newton step is not finite: the instantaneous gain g(t) vanishes somewhere along the "
            "model trajectory (check optilc.gain_bounds); use method: gauss_newton with "
            "regularisation > 0")
    return step


def _real(value) -> bool:
    return (isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
            and math.isfinite(float(value)))
