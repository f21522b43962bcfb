"""Constrained least-squares fit of a parameterised feed-forward ``u_ff = Psi theta``.

A parameterised learning law computes, each trial, a target feed-forward ``u_des`` (N,) and
fits the parameters ``theta`` (p,) of a basis ``Psi`` (N, p) by

    minimise    ||Psi theta - u_des||_2^2 + lam ||theta||_2^2
    subject to  theta_lower <= theta <= theta_upper                         (group "theta")
                u_lower <= Psi theta <= u_upper                              (group "u_ff")
                |(Psi theta)(i+1) - (Psi theta)(i)| <= rate_max * dt,
                    i = 0 .. N-2                                             (group "rate")

Without bounds the fit is a linear least-squares problem solved directly
(:func:`numpy.linalg.lstsq`). With bounds it is a QP solved by OSQP [OSQP]_; the problem is set
up once per experiment and each trial only changes ``q = -2 Psi' u_des``, so the solve starts
from the previous trial's solution.

References
----------
.. [OSQP] B. Stellato, G. Banjac, P. Goulart, A. Bemporad, S. Boyd, "OSQP: an operator
   splitting solver for quadratic programs", Math. Prog. Comp. 12 (2020) 637-672.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import osqp
import scipy.sparse as sparse

from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.laws.fit_bounds import _DESCRIBE, GROUPS, SPEC_KEYS, FitBounds, _as_number, _constraint_rows
from optilc.laws.qp_support import ACTIVE_TOLERANCE as ACTIVE_TOLERANCE
from optilc.laws.qp_support import VIOLATION_TOLERANCE, _gap, _join, _relative_gap, _silenced_c_stdout

__all__ = ["ConstrainedLeastSquares", "FitBounds", "FitResult"]


@dataclass(frozen=True, kw_only=True, eq=False)
class FitResult:
    """One constrained least-squares fit (arrays are read-only).

    Attributes
    ----------
    theta : (p,) ndarray
        Fitted parameters.
    u : (N,) ndarray
        Fitted feed-forward ``Psi theta``.
    residual_norm : float
        ``||Psi theta - u_des||_2``.
    objective : float
        ``||Psi theta - u_des||_2^2 + lam ||theta||_2^2``, the value minimised.
    active : dict[str, int]
        For every constraint group present, how many of its constraints hold with equality (to
        within ``ACTIVE_TOLERANCE * max(1, |bound|)``); empty for an unconstrained fit.
    active_indices : dict[str, tuple[tuple[str, int], ...]]
        For every group present, the active constraints as ``(side, index)``, side "lower" or
        "upper": for "theta" the parameter index, for "u_ff" the sample index, for "rate" the
        index ``i`` of the step ``u(i+1) - u(i)`` ("upper": rising at the limit). A bound with
        lower == upper is reported once, as the closer side.
    solver : str
        "lstsq" (no bounds) or "osqp".
    status : str
        Solver status; always "solved" (anything else raises).
    iterations : int
        OSQP (ADMM) iterations; 0 for lstsq.
    solve_time : float
        Wall-clock time of the update and solve, seconds.
    warm_started : bool
        True when OSQP started from a previous fit's solution (every fit after the first
        successful one); always False for lstsq, which has no starting point.
    """

    theta: np.ndarray
    u: np.ndarray
    residual_norm: float
    objective: float
    active: dict
    active_indices: dict
    solver: str
    status: str
    iterations: int
    solve_time: float
    warm_started: bool


class ConstrainedLeastSquares:
    """Fit ``theta`` so that ``u_ff = Psi theta`` is the bounded least-squares match of ``u_des``.

    Construct once per experiment; call :meth:`fit` every trial.

    Parameters
    ----------
    Psi : (N, p) ndarray
        Basis: column j is the feed-forward that parameter j contributes, over N samples.
    bounds : FitBounds or None
        Constraint groups "theta", "u_ff", "rate" (see module docstring). None, or bounds with
        no group, give the unconstrained fit.
    regularisation : float
        Ridge weight ``lam >= 0`` on ``||theta||^2``.
    eps : float
        OSQP absolute and relative tolerance (``eps_abs = eps_rel = eps``).
    max_iter : int
        OSQP iteration limit per fit.

    Raises
    ------
    DimensionError
        Psi not 2-D, or a bound whose length is neither 1 nor p (theta) or N (u).
    SpecError
        Non-finite Psi, negative regularisation, non-positive eps or max_iter.

    Notes
    -----
    *Unconstrained* (no bounds): :func:`numpy.linalg.lstsq`, which gives the minimum-norm
    solution when Psi is rank deficient; with ``lam > 0`` it solves the augmented system
    ``[Psi; sqrt(lam) I] theta = [u_des; 0]``, i.e. ``(Psi'Psi + lam I) theta = Psi' u_des``
    without forming the normal equations.

    *Constrained*: one sparse OSQP problem is set up here, with
    ``P = 2 (Psi'Psi + lam I)`` (upper triangle), ``q = -2 Psi' u_des`` and the constraint
    matrix stacking ``I`` (theta), ``Psi`` (u_ff) and ``D Psi`` (rate, D the (N-1, N) first
    difference), each group with its own ``l <= A theta <= u``. A fit only updates ``q`` and
    solves; OSQP keeps its last primal and dual iterates, so each trial is warm-started from the
    previous solution. Polishing is on, so active bounds hold exactly, and the adaptive-rho
    interval is fixed (25 iterations) so that iteration counts do not depend on timing. For a
    rank-deficient Psi with ``lam = 0`` the constrained solution is *a* minimiser, not
    necessarily the minimum-norm one.

    Primal infeasibility does not depend on ``u_des``; when OSQP reports it, the groups
    responsible are found by linear feasibility programs (``scipy.optimize.linprog`` with HiGHS,
    zero objective): first each group alone, then each pair, then all three. An LP gives a
    definite answer without ADMM's tolerances and iteration limit, and checks OSQP's verdict
    independently.
    """

    def __init__(self, Psi: np.ndarray, *, bounds: FitBounds | None = None,
                 regularisation: float = 0.0, eps: float = 1e-9, max_iter: int = 20000):
        self._Psi = _check_basis(Psi)
        samples, parameters = self._Psi.shape
        self._lam = _as_number(regularisation, "regularisation")
        if not (self._lam >= 0 and math.isfinite(self._lam)):
            raise SpecError(f"regularisation: expected a non-negative, finite weight, got {regularisation!r}")
        self._eps = _as_number(eps, "eps")
        if not (self._eps > 0 and math.isfinite(self._eps)):
            raise SpecError(f"eps: expected a positive OSQP tolerance, got {eps!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise SpecError(f"max_iter: expected a positive integer, got {max_iter!r}")
        self._max_iter = int(max_iter)
        if bounds is not None and not isinstance(bounds, FitBounds):
            raise SpecError(f"bounds: expected a FitBounds or None, got {type(bounds).__name__}")
        self._bounds = bounds
        self._groups = bounds.groups() if bounds is not None else ()
        self._fits = 0
        self._diagnosis: InfeasibleDesign | None = None
        if self._groups:
            self._rows = _constraint_rows(self._Psi, bounds)
            self._setup_osqp()
        else:
            self._rows = {}
            # Augmented system for the ridge fit: lstsq on [Psi; sqrt(lam) I].
            self._augmented = (np.vstack([self._Psi, math.sqrt(self._lam) * np.eye(parameters)])
                               if self._lam > 0 else self._Psi)

    # -- properties -----------------------------------------------------------------------

    @property
    def Psi(self) -> np.ndarray:
        """(N, p) ndarray: the basis (read-only)."""
        return self._Psi

    @property
    def bounds(self) -> FitBounds | None:
        """The bounds given at construction."""
        return self._bounds

    @property
    def groups(self) -> tuple[str, ...]:
        """Constraint groups present (empty for an unconstrained fit)."""
        return self._groups

    @property
    def regularisation(self) -> float:
        """Ridge weight ``lam``."""
        return self._lam

    @property
    def solver(self) -> str:
        """Which solver fits: "lstsq" (no bounds) or "osqp"."""
        return "osqp" if self._groups else "lstsq"

    @property
    def samples(self) -> int:
        """N, the length of u_des."""
        return self._Psi.shape[0]

    @property
    def parameters(self) -> int:
        """p, the number of parameters."""
        return self._Psi.shape[1]

    # -- fitting --------------------------------------------------------------------------

    def fit(self, u_des: np.ndarray) -> FitResult:
        """Fit theta to the target feed-forward ``u_des``.

        Parameters
        ----------
        u_des : (N,) ndarray
            Target feed-forward of this trial.

        Returns
        -------
        FitResult

        Raises
        ------
        DimensionError
            ``u_des`` not of shape (N,).
        InfeasibleDesign
            No theta satisfies the bounds; the message names the groups and spec keys to relax,
            and its ``groups`` attribute holds the smallest infeasible combinations, e.g.
            ``(("u_ff", "rate"),)``. Raised again, without a new solve, on every later fit.
        SolverFailure
            OSQP did not reach "solved" (e.g. the iteration limit), or a non-finite result.
        """
        u_des = _check_target(u_des, self.samples)
        if self._groups:
            return self._fit_osqp(u_des)
        return self._fit_lstsq(u_des)

    def _fit_lstsq(self, u_des: np.ndarray) -> FitResult:
        start = time.perf_counter()
        rhs = np.concatenate([u_des, np.zeros(self.parameters)]) if self._lam > 0 else u_des
        theta, *_ = np.linalg.lstsq(self._augmented, rhs, rcond=None)
        elapsed = time.perf_counter() - start
        _check_finite(theta, "lstsq")
        return self._result(theta, u_des, solver="lstsq", status="solved", iterations=0,
                            solve_time=elapsed, warm_started=False)

    def _fit_osqp(self, u_des: np.ndarray) -> FitResult:
        if self._diagnosis is not None:  # infeasibility does not depend on u_des: no new solve
            raise _copy_error(self._diagnosis)
        warm = self._fits > 0
        start = time.perf_counter()
        self._solver.update(q=-2.0 * (self._Psi.T @ u_des))
        with _silenced_c_stdout():
            result = self._solver.solve(raise_error=False)
        elapsed = time.perf_counter() - start
        status_val = result.info.status_val
        if status_val != osqp.SolverStatus.OSQP_SOLVED:
            self._restart_from_last_solution()
            if status_val in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                              osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
                self._diagnosis = self._infeasibility(result.info.status)
                raise _copy_error(self._diagnosis)
            raise SolverFailure(self._failure_message(result.info.status, result.info.iter))
        theta = np.array(result.x, dtype=float)
        _check_finite(theta, "OSQP")
        self._check_bounds_met(theta)
        self._fits += 1
        self._last_x, self._last_y = theta.copy(), np.array(result.y, dtype=float)
        return self._result(theta, u_des, solver="osqp", status=result.info.status,
                            iterations=int(result.info.iter), solve_time=elapsed, warm_started=warm)

    def _result(self, theta, u_des, **info) -> FitResult:
        u = self._Psi @ theta
        residual = float(np.linalg.norm(u - u_des))
        active, indices = self._active(theta)
        for array in (theta, u):
            array.setflags(write=False)
        return FitResult(theta=theta, u=u, residual_norm=residual,
                         objective=residual**2 + self._lam * float(theta @ theta),
                         active=active, active_indices=indices, **info)

    # -- OSQP problem ---------------------------------------------------------------------

    def _setup_osqp(self) -> None:
        parameters = self.parameters
        hessian = 2.0 * (self._Psi.T @ self._Psi + self._lam * np.eye(parameters))
        P = sparse.triu(sparse.csc_matrix(hessian), format="csc")
        A = sparse.vstack([sparse.csc_matrix(rows.matrix) for rows in self._rows.values()], format="csc")
        lower = np.concatenate([rows.lower for rows in self._rows.values()])
        upper = np.concatenate([rows.upper for rows in self._rows.values()])
        self._solver = osqp.OSQP()
        self._solver.setup(P, np.zeros(parameters), A, lower, upper, eps_abs=self._eps,
                           eps_rel=self._eps, max_iter=self._max_iter, polishing=True,
                           warm_starting=True, adaptive_rho_interval=25, verbose=False)
        self._last_x = self._last_y = None

    def _restart_from_last_solution(self) -> None:
        """After a failed solve, start the next one from the last good solution (or zero)."""
        x = self._last_x if self._last_x is not None else np.zeros(self.parameters)
        y = self._last_y if self._last_y is not None else np.zeros(sum(r.lower.size for r in self._rows.values()))
        self._solver.warm_start(x=x, y=y)

    def _failure_message(self, status: str, iterations: int) -> str:
        if status in ("solved inaccurate", "maximum iterations reached"):
            hint = (f"raise max_iter (now {self._max_iter}) or relax eps (now {self._eps:g}); "
                    "a badly scaled basis Psi (columns of very different norms) also slows OSQP")
        else:
            hint = "check the basis Psi and the bounds for extreme values"
        return (f"the constrained least-squares fit of theta did not converge: OSQP stopped with "
                f"status '{status}' after {iterations} iterations: {hint}")

    def _check_bounds_met(self, theta: np.ndarray) -> None:
        """Reject a 'solved' result that violates a bound by more than VIOLATION_TOLERANCE."""
        for group, rows in self._rows.items():
            values = rows.matrix @ theta
            worst = max(np.max(-_relative_gap(values - rows.lower, rows.lower), initial=-np.inf),
                        np.max(-_relative_gap(rows.upper - values, rows.upper), initial=-np.inf))
            if worst > VIOLATION_TOLERANCE:
                raise SolverFailure(
                    f"OSQP returned 'solved' but its theta violates {_DESCRIBE[group](self._bounds)} "
                    f"by {worst:.2g} (relative): lower eps (now {self._eps:g}) or raise max_iter")

    def _active(self, theta: np.ndarray) -> tuple[dict, dict]:
        active, indices = {}, {}
        for group, rows in self._rows.items():
            values = rows.matrix @ theta
            gap_lower, at_lower = _gap(values - rows.lower, rows.lower)
            gap_upper, at_upper = _gap(rows.upper - values, rows.upper)
            tagged = []
            for index in np.flatnonzero(at_lower | at_upper):
                upper_side = at_upper[index] and (not at_lower[index] or gap_upper[index] <= gap_lower[index])
                tagged.append(("upper" if upper_side else "lower", int(index)))
            active[group] = len(tagged)
            indices[group] = tuple(tagged)
        return active, indices

    # -- infeasibility diagnosis ----------------------------------------------------------

    def _infeasibility(self, status: str) -> InfeasibleDesign:
        """InfeasibleDesign naming the smallest combinations of groups that cannot hold."""
        culprits = self._infeasible_combinations()
        bounds = self._bounds
        if not culprits:
            keys = _join((SPEC_KEYS[group] for group in self._groups), last="or")
            error = InfeasibleDesign(
                f"no theta gives a feed-forward within the bounds: OSQP reports '{status}', while "
                f"a linear feasibility check finds {_join(_DESCRIBE[g](bounds) for g in self._groups)} "
                f"feasible only to within its tolerance (1e-7), so they are contradictory or "
                f"nearly so: relax {keys}")
            error.groups = (self._groups,)
            return error
        phrases = []
        for combination in culprits:
            described = [_DESCRIBE[group](bounds) for group in combination]
            if len(combination) == 1:
                phrase = f"{described[0]} cannot hold for any theta in the span of the basis"
                if combination == ("u_ff",):
                    phrase += self._zero_rows_note()
            elif len(combination) == 2:
                phrase = f"{described[0]} and {described[1]} cannot both hold for any theta in the span of the basis"
            else:
                phrase = (f"{_join(described)} cannot all hold for any theta in the span of the "
                          f"basis (each pair of them can)")
            phrases.append(phrase)
        involved = [group for group in GROUPS if any(group in c for c in culprits)]
        hint = _join((SPEC_KEYS[group] for group in involved), last="or")
        if involved == ["u_ff"]:
            hint += ", or add basis functions (columns of Psi) that reach them"
        error = InfeasibleDesign("; ".join(phrases) + f": relax {hint}")
        error.groups = culprits
        return error

    def _infeasible_combinations(self) -> tuple[tuple[str, ...], ...]:
        """Smallest combinations of groups (alone, then pairs, then all) that are infeasible."""
        for size in range(1, len(self._groups) + 1):
            found = tuple(combination for combination in combinations(self._groups, size)
                          if not self._feasible(combination))
            if found:
                return found
        return ()

    def _feasible(self, groups: tuple[str, ...]) -> bool:
        """Whether some theta meets the bounds of ``groups``: an LP with zero objective (HiGHS)."""
        from scipy.optimize import linprog

        variable_bounds = [(None, None)] * self.parameters
        rows_ub, rhs_ub = [], []
        for group in groups:
            rows = self._rows[group]
            if group == "theta":
                variable_bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None)
                                   for lo, hi in zip(rows.lower, rows.upper)]
                continue
            finite_upper, finite_lower = np.isfinite(rows.upper), np.isfinite(rows.lower)
            rows_ub += [rows.matrix[finite_upper], -rows.matrix[finite_lower]]
            rhs_ub += [rows.upper[finite_upper], -rows.lower[finite_lower]]
        A_ub = np.vstack(rows_ub) if rows_ub else None
        b_ub = np.concatenate(rhs_ub) if rhs_ub else None
        if A_ub is not None and A_ub.shape[0] == 0:
            A_ub = b_ub = None
        result = linprog(np.zeros(self.parameters), A_ub=A_ub, b_ub=b_ub, bounds=variable_bounds,
                         method="highs")
        return result.status != 2  # 2: infeasible; anything else does not prove infeasibility

    def _zero_rows_note(self) -> str:
        """Samples where every basis function is zero but the u bounds exclude zero."""
        rows = self._rows["u_ff"]
        zero = np.all(self._Psi == 0.0, axis=1)
        excluded = np.flatnonzero(zero & ((rows.lower > 0) | (rows.upper < 0)))
        if excluded.size == 0:
            return ""
        shown = ", ".join(str(i) for i in excluded[:5]) + (", ..." if excluded.size > 5 else "")
        return (f" (at sample{'s' if excluded.size > 1 else ''} {shown} every basis function is "
                f"zero, so u_ff = 0 there, outside the bounds)")


def _check_basis(Psi) -> np.ndarray:
    array = np.array(Psi, dtype=float)
    if array.ndim != 2 or 0 in array.shape:
        raise DimensionError(f"Psi: expected a 2-D (N, p) basis with N, p >= 1, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise SpecError("Psi: expected finite values, got NaN or inf in the basis")
    array.setflags(write=False)
    return array


def _check_target(u_des, samples: int) -> np.ndarray:
    array = np.asarray(u_des, dtype=float)
    if array.shape != (samples,):
        raise DimensionError(f"u_des: expected shape ({samples},) (one value per sample of the "
                             f"basis), got {array.shape}")
    if not np.isfinite(array).all():
        raise SolverFailure("u_des: the target feed-forward contains NaN or inf (did the learning "
                            "update diverge?)")
    return array


def _check_finite(theta: np.ndarray, solver: str) -> None:
    if not np.isfinite(theta).all():
        raise SolverFailure(f"{solver} returned non-finite parameters theta: check the basis Psi "
                            f"for near-parallel columns or add regularisation")


def _copy_error(error: InfeasibleDesign) -> InfeasibleDesign:
    """A fresh InfeasibleDesign with the same message and groups (no shared traceback)."""
    copy = InfeasibleDesign(str(error))
    copy.groups = error.groups
    return copy


