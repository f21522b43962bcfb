"""The OSQP problem of :class:`~optilc.laws.constrained.ConstrainedNormOptimal` shared by its
formulations (:class:`_QP`: set-up, warm start, bound checks, active sets, infeasibility
diagnosis), the constraint groups and their spec keys, and the helpers of its messages."""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING

import numpy as np

from optilc.errors import InfeasibleDesign, SolverFailure
from optilc.laws.base import shift_back

if TYPE_CHECKING:
    from optilc.laws.constrained import ConstrainedNormOptimal

#: Constraint groups, in the order they are stacked in the QP.
GROUPS = ("u_ff", "rate", "total")

#: OSQP tolerance of the first, screening solve of every update. ADMM's tail is slow (at
#: N = 10^4 on a lightly damped loop: about 5000 iterations to 1e-9 against 25 to 100 to
#: 1e-3), but the polished solution of the screening solve, a KKT solve on the active set OSQP
#: found, usually meets the law's own tolerance already; it is accepted only when it does, by
#: OSQP's termination test at ``law.eps`` (:meth:`_QP._meets`), else ADMM continues to ``law.eps``.
SCREENING_EPS = 1e-3

#: Spec keys of each group (``learning.bounds`` of a ``constrained`` law); messages name these.
SPEC_KEYS = {"u_ff": "learning.bounds.u_ff", "rate": "learning.bounds.rate",
             "total": "learning.bounds.total"}


# -- the QP ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Rows:
    """One constraint group: ``lower <= matrix @ x + offset <= upper`` (offset set per trial)."""

    matrix: object  # scipy.sparse csr matrix, (rows, variables)
    lower: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True)
class _Solution:
    u_window: np.ndarray  # (n, nu)
    objective: float
    active: dict
    active_indices: dict
    status: str
    iterations: int
    solve_time: float
    warm_started: bool


class _QP(ABC):
    """The OSQP problem of one experiment; its first ``n * nu`` variables are ``v = u_{k+1}``.

    A formulation (subclass) gives the variables' size, the constant Hessian ``P``, the group
    rows, an optional block of equalities ``E x = b`` and how ``q``, ``b`` and the row offsets
    follow from this trial's data. Everything else (OSQP set-up, warm start, checks, active
    sets, infeasibility diagnosis) is shared.
    """

    formulation = ""

    def __init__(self, law: ConstrainedNormOptimal, problem, delay: int, window: int):
        import osqp
        import scipy.sparse as sparse

        self.law, self.delay, self.window, self.samples = law, delay, window, problem.samples
        self.nu, self.ny, self.dt = problem.nu, problem.ny, problem.dt
        self.groups = law.groups()
        self.window_size = window * self.nu
        P = self._build(problem)  # sets size, equality and total-row data
        self.rows = {group: getattr(self, f"_{group}_rows")(problem) for group in self.groups}
        blocks = [rows.matrix for rows in self.rows.values()]
        if self.equality is not None:
            blocks.append(self.equality)
        A = sparse.vstack(blocks or [sparse.csr_matrix((0, self.size))], format="csc")
        self.constraints = A.shape[0]
        self._P, self._A = sparse.csr_matrix(P), sparse.csr_matrix(A)
        lower, upper = self._bounds({group: 0.0 for group in self.groups}, self._zero_rhs())
        self.screening_eps = max(float(law.eps), SCREENING_EPS)
        self.solver = osqp.OSQP()
        self.solver.setup(sparse.triu(P, format="csc"), np.zeros(self.size), A, lower, upper,
                          eps_abs=self.screening_eps, eps_rel=self.screening_eps, max_iter=int(law.max_iter),
                          polishing=True, warm_starting=True, adaptive_rho_interval=25, verbose=False)
        self._last_x = self._last_y = None

    # -- what a formulation provides ----------------------------------------------------------

    size: int
    equality = None  # sparse (m_eq, size) or None

    @abstractmethod
    def _build(self, problem):
        """Set ``size`` (and the equality block); return the constant Hessian P (sparse)."""

    @abstractmethod
    def _linear_cost(self, u_window: np.ndarray, e_window: np.ndarray) -> np.ndarray:
        """Linear term q of the QP for this trial."""

    def _equality_rhs(self, u_window: np.ndarray, e_window: np.ndarray) -> np.ndarray:
        return np.zeros(0)

    def _zero_rhs(self) -> np.ndarray:
        return np.zeros(0 if self.equality is None else self.equality.shape[0])

    @abstractmethod
    def _predicted_error(self, x: np.ndarray, u_window: np.ndarray, e_window: np.ndarray) -> np.ndarray:
        """``e_k - H du`` on the window, the next trial's error as the model predicts it."""

    @abstractmethod
    def _total_offset(self, u_window: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Offset of the predicted total input that does not depend on the QP variable."""

    def _extend(self, matrix):
        """Rows acting on v, padded with zero columns for the other variables (csr)."""
        import scipy.sparse as sparse

        rest = self.size - self.window_size
        if rest == 0:
            return sparse.csr_matrix(matrix)
        return sparse.hstack([matrix, sparse.csr_matrix((matrix.shape[0], rest))], format="csr")

    # -- constraint rows ----------------------------------------------------------------------

    def _u_ff_rows(self, problem) -> _Rows:
        import scipy.sparse as sparse

        size = self.window_size
        return _Rows(self._extend(sparse.identity(size, format="csr")),
                     *_filled(self.law.u_ff_lower, self.law.u_ff_upper, size))

    def _rate_rows(self, problem) -> _Rows:
        """Steps ``v(i+1) - v(i)``, and ``u_k(n) - v(n-1)`` into the fixed tail when d > 0."""
        import scipy.sparse as sparse

        n, nu = self.window, self.nu
        steps = sparse.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
        if n < self.samples:
            into_tail = sparse.csr_matrix(([-1.0], ([0], [n - 1])), shape=(1, n))
            steps = sparse.vstack([steps, into_tail])
        matrix = sparse.kron(steps, sparse.identity(nu), format="csr")
        step = self.law.rate_max * self.dt
        return _Rows(self._extend(matrix), np.full(matrix.shape[0], -step), np.full(matrix.shape[0], step))

    def _offsets(self, u: np.ndarray, base: np.ndarray | None) -> dict:
        """Per group, what the rows add to ``matrix @ x`` this trial (u_k, the measured total)."""
        n, nu = self.window, self.nu
        offsets = {}
        for group in self.groups:
            if group == "u_ff":
                offsets[group] = 0.0
            elif group == "rate":
                offset = np.zeros(self.rows[group].lower.size)
                if n < self.samples:
                    offset[-nu:] = u[n]
                offsets[group] = offset
            else:  # total: u_tot,k+1 = u_tot,k + T_u (v - u_k)
                offsets[group] = self._total_offset(u[:n].reshape(-1), base.reshape(-1))
        return offsets

    def _bounds(self, offsets: dict, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lower = [rows.lower - offsets[g] for g, rows in self.rows.items()] + [rhs]
        upper = [rows.upper - offsets[g] for g, rows in self.rows.items()] + [rhs]
        return np.concatenate(lower), np.concatenate(upper)

    # -- one update ---------------------------------------------------------------------------

    def solve(self, u: np.ndarray, e: np.ndarray, base: np.ndarray | None, *, warm: bool) -> _Solution:
        import osqp


        n, d = self.window, self.delay
        qe, s, r = float(self.law.qe), float(self.law.s), float(self.law.r)
        u_window = u[:n].reshape(-1)
        e_window = shift_back(e, d, n).reshape(-1)
        self._check_tail(u)
        offsets = self._offsets(u, base)
        rhs = self._equality_rhs(u_window, e_window)
        lower, upper = self._bounds(offsets, rhs)
        start = time.perf_counter()
        q = self._linear_cost(u_window, e_window)
        if self.constraints:
            self.solver.update(q=q, l=lower, u=upper)
        else:
            self.solver.update(q=q)
        result = self._solve_to_tolerance(q, lower, upper)
        elapsed = time.perf_counter() - start
        status_val = result.info.status_val
        if status_val != osqp.SolverStatus.OSQP_SOLVED:
            self._restart_from_last_solution()
            infeasible = status_val in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                                        osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE)
            if infeasible or not self._feasible(self.groups, offsets, rhs):
                raise self._infeasibility(result.info.status, offsets, rhs)
            raise SolverFailure(self._failure_message(result.info.status, int(result.info.iter)))
        x = np.array(result.x, dtype=float)
        if not np.all(np.isfinite(x)):
            raise SolverFailure("OSQP returned a non-finite feed-forward for the constrained norm-optimal "
                                "update: check the weights and the design model for extreme values")
        self._check_bounds_met(x, offsets)
        self._last_x, self._last_y = x.copy(), np.array(result.y, dtype=float)
        v = x[: self.window_size]
        du = v - u_window
        predicted = self._predicted_error(x, u_window, e_window)
        objective = qe * float(predicted @ predicted) + s * float(du @ du) + r * float(v @ v)
        active, indices = self._active(x, offsets)
        return _Solution(u_window=v.reshape(n, self.nu), objective=objective, active=active,
                         active_indices=indices, status=result.info.status,
                         iterations=int(result.info.iter), solve_time=elapsed, warm_started=warm)

    def _solve_to_tolerance(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray):
        """OSQP's result meeting ``law.eps``: the screening solve's when it does, else ADMM on to ``law.eps``.

        The continuation starts from the screening iterate (OSQP keeps it: warm starting), and
        the iterations reported are those of both solves.
        """
        import osqp

        from optilc.laws.qp_support import _silenced_c_stdout

        with _silenced_c_stdout():
            result = self.solver.solve(raise_error=False)
        tight = float(self.law.eps)
        if self.screening_eps <= tight or result.info.status_val != osqp.SolverStatus.OSQP_SOLVED \
                or self._meets(result, q, lower, upper, tight):
            return result
        screened = int(result.info.iter)
        self.solver.update_settings(eps_abs=tight, eps_rel=tight)
        try:
            with _silenced_c_stdout():
                result = self.solver.solve(raise_error=False)
        finally:
            self.solver.update_settings(eps_abs=self.screening_eps, eps_rel=self.screening_eps)
        result.info.iter = screened + int(result.info.iter)
        return result

    def _meets(self, result, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, eps: float) -> bool:
        """OSQP's termination test at ``eps`` (absolute = relative), on the unscaled problem.

        ``||A x - z||_inf <= eps (1 + max(||A x||, ||z||))`` and
        ``||P x + q + A'y||_inf <= eps (1 + max(||P x||, ||A'y||, ||q||))`` with ``z`` the
        projection of ``A x`` on ``[l, u]`` (OSQP documentation, "Convergence"), and ``y`` in the
        normal cone of ``[l, u]`` at ``z`` to ``eps (1 + ||y||)``: a multiplier of the wrong sign
        (ADMM's iterates never have one, a polish on a wrong active set may) is refused.
        """
        x, y = np.asarray(result.x, dtype=float), np.asarray(result.y, dtype=float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            return False
        Ax, Px, Aty = self._A @ x, self._P @ x, self._A.T @ y
        z = np.clip(Ax, lower, upper)
        norm = _inf_norm
        margin = eps * (1.0 + max(norm(Ax), norm(z)))
        primal = norm(Ax - z) <= margin
        dual = norm(Px + q + Aty) <= eps * (1.0 + max(norm(Px), norm(Aty), norm(q)))
        wrong_sign = np.where(z > lower + margin, np.minimum(y, 0.0), 0.0) \
            + np.where(z < upper - margin, np.maximum(y, 0.0), 0.0)
        return primal and dual and norm(wrong_sign) <= eps * (1.0 + norm(y))

    def _restart_from_last_solution(self) -> None:
        """After a failed solve, start the next one from the last good solution (or zero)."""
        x = self._last_x if self._last_x is not None else np.zeros(self.size)
        y = self._last_y if self._last_y is not None else np.zeros(self.constraints)
        self.solver.warm_start(x=x, y=y)

    def _check_tail(self, u: np.ndarray) -> None:
        """The last d samples are not learned: u_k there must already meet the u_ff and rate bounds."""
        n, N = self.window, self.samples
        if n == N:
            return
        tail = u[n:]
        problems = []
        if "u_ff" in self.groups:
            lower, upper = _or_inf(self.law.u_ff_lower, -1), _or_inf(self.law.u_ff_upper, 1)
            wrong = (tail < lower - _slack(lower)) | (tail > upper + _slack(upper))
            outside = np.flatnonzero(np.any(wrong, axis=1))
            if outside.size:
                first = int(outside[0])
                problems.append(("u_ff", f"u_ff at sample {n + first} is {tail[first].tolist()}, "
                                         f"outside {_describe('u_ff', self.law, self.dt)}"))
        if "rate" in self.groups and tail.shape[0] > 1:
            step = self.law.rate_max * self.dt
            fast = np.flatnonzero(np.any(np.abs(np.diff(tail, axis=0)) > step + _slack(step), axis=1))
            if fast.size:
                problems.append(("rate", f"u_ff changes by more than {step:g} between samples "
                                         f"{n + int(fast[0])} and {n + int(fast[0]) + 1}, against "
                                         f"{_describe('rate', self.law, self.dt)}"))
        if problems:
            error = InfeasibleDesign(
                "; ".join(text for _, text in problems)
                + f": u_ff in the last {_samples(N - n)} of the trial reaches no output inside it "
                f"(delay {self.delay}), so the law does not learn it and it keeps the initial "
                f"feed-forward u0; start from a u0 that meets the bounds there, or relax "
                + _join(SPEC_KEYS[g] for g, _ in problems))
            error.groups = tuple((group,) for group, _ in problems)
            raise error

    def _check_bounds_met(self, x: np.ndarray, offsets: dict) -> None:
        """Reject a 'solved' result that violates a bound by more than VIOLATION_TOLERANCE."""
        from optilc.laws.qp_support import _relative_gap

        for group, rows in self.rows.items():
            values = rows.matrix @ x + offsets[group]
            worst = max(np.max(-_relative_gap(values - rows.lower, rows.lower), initial=-np.inf),
                        np.max(-_relative_gap(rows.upper - values, rows.upper), initial=-np.inf))
            if worst > _violation_tolerance():
                raise SolverFailure(
                    f"OSQP returned 'solved' but its feed-forward violates "
                    f"{_describe(group, self.law, self.dt)} by {worst:.2g} (relative): lower eps "
                    f"(now {self.law.eps:g}) or raise max_iter (now {self.law.max_iter})")

    def _active(self, x: np.ndarray, offsets: dict) -> tuple[dict, dict]:
        from optilc.laws.qp_support import _gap

        active, indices = {}, {}
        for group, rows in self.rows.items():
            values = rows.matrix @ x + offsets[group]
            gap_lower, at_lower = _gap(values - rows.lower, rows.lower)
            gap_upper, at_upper = _gap(rows.upper - values, rows.upper)
            tagged = []
            for index in np.flatnonzero(at_lower | at_upper):
                upper_side = at_upper[index] and (not at_lower[index] or gap_upper[index] <= gap_lower[index])
                sample, channel = divmod(int(index), self.nu)
                tagged.append(("upper" if upper_side else "lower", sample, channel))
            active[group] = len(tagged)
            indices[group] = tuple(tagged)
        return active, indices

    def _failure_message(self, status: str, iterations: int) -> str:
        if status in ("solved inaccurate", "maximum iterations reached"):
            hint = (f"raise max_iter (now {self.law.max_iter}) or relax eps (now {self.law.eps:g}); "
                    "weights of very different sizes (qe against s and r) also slow OSQP")
        else:
            hint = ("check the weights (s + r > 0 makes the QP strictly convex) and the design model "
                    "and bounds for extreme values")
        return (f"the constrained norm-optimal update ({self.formulation} QP) did not solve: OSQP "
                f"stopped with status '{status}' after {iterations} iterations: {hint}")

    # -- infeasibility diagnosis ---------------------------------------------------------------

    def _infeasibility(self, status: str, offsets: dict, rhs: np.ndarray) -> InfeasibleDesign:
        """InfeasibleDesign naming the smallest combinations of groups that cannot hold."""
        tolerance = _violation_tolerance()
        culprits, violations = (), {}
        for size in range(1, len(self.groups) + 1):
            for combination in combinations(self.groups, size):
                violation = self._least_violation(combination, offsets, rhs)
                if violation is not None and violation > tolerance:
                    violations[combination] = violation
            culprits = tuple(c for c in combinations(self.groups, size) if c in violations)
            if culprits:
                break
        if not culprits:
            error = InfeasibleDesign(
                f"no feed-forward meets the bounds: OSQP reports '{status}', while a linear "
                f"feasibility check finds {_join(_describe(g, self.law, self.dt) for g in self.groups)} "
                f"feasible to within {tolerance:g}, so they are contradictory or nearly so: relax "
                + _join((SPEC_KEYS[g] for g in self.groups), last="or"))
            error.groups = (self.groups,)
            return error
        phrases = []
        for combination in culprits:
            described = [_describe(group, self.law, self.dt) for group in combination]
            if len(combination) == 1:
                phrase = f"{described[0]} cannot hold for any feed-forward on the window"
            elif len(combination) == 2:
                phrase = f"{described[0]} and {described[1]} cannot both hold"
            else:
                phrase = f"{_join(described)} cannot all hold (each pair of them can)"
            phrases.append(phrase + f" (least summed relative violation {violations[combination]:.3g})")
        involved = [group for group in GROUPS if any(group in c for c in culprits)]
        note = ""
        if "total" in involved:
            note = ("; the total input of the next trial is this trial's measured u_ff + u_fb plus "
                    "(I + K G)^-1 times the change of u_ff, so where u_ff is bounded or not learned "
                    f"(the last {_samples(self.samples - self.window)}) only the feedback's response "
                    "can move it")
        error = InfeasibleDesign("; ".join(phrases) + note + ": relax "
                                 + _join((SPEC_KEYS[g] for g in involved), last="or"))
        error.groups = culprits
        return error

    def _feasible(self, groups: tuple[str, ...], offsets: dict, rhs: np.ndarray) -> bool:
        """Whether some x meets the bounds of ``groups`` this trial (to VIOLATION_TOLERANCE)."""
        violation = self._least_violation(groups, offsets, rhs)
        return violation is None or violation <= _violation_tolerance()

    def _least_violation(self, groups: tuple[str, ...], offsets: dict, rhs: np.ndarray) -> float | None:
        """Smallest total violation of the bounds of ``groups`` over all x (None if the LP fails).

        An *elastic* LP (HiGHS): minimise ``sum(t)`` subject to
        ``lower_i - t_i c_i <= (matrix x + offset)_i <= upper_i + t_i c_i``, ``t >= 0``, with
        ``c_i = max(1, |bound_i|)`` (and the formulation's equalities), so the value is the least
        summed relative violation. Unlike a zero-objective feasibility LP it is always feasible
        and bounded, which keeps HiGHS' simplex out of its "unknown" status on nearly degenerate
        total-input rows (seen on the Example 5.1 loop), and it gives a definite margin instead
        of ADMM's tolerances.
        """
        import scipy.sparse as sparse
        from scipy.optimize import linprog

        blocks, bounds_ub, scales = [], [], []
        for group in groups:
            rows = self.rows[group]
            lower = rows.lower - offsets[group]
            upper = rows.upper - offsets[group]
            finite_upper, finite_lower = np.isfinite(upper), np.isfinite(lower)
            blocks += [rows.matrix[finite_upper], -rows.matrix[finite_lower]]
            bounds_ub += [upper[finite_upper], -lower[finite_lower]]
            scales += [np.maximum(1.0, np.abs(rows.upper[finite_upper])),
                       np.maximum(1.0, np.abs(rows.lower[finite_lower]))]
        count = sum(block.shape[0] for block in blocks)
        if count == 0:
            return 0.0
        A_ub = sparse.hstack([sparse.vstack(blocks), -sparse.diags(np.concatenate(scales))], format="csc")
        A_eq = b_eq = None
        if self.equality is not None and self.equality.shape[0]:
            A_eq = sparse.hstack([self.equality, sparse.csr_matrix((self.equality.shape[0], count))],
                                 format="csc")
            b_eq = rhs
        cost = np.concatenate([np.zeros(self.size), np.ones(count)])
        bounds = [(None, None)] * self.size + [(0.0, None)] * count
        result = linprog(cost, A_ub=A_ub, b_ub=np.concatenate(bounds_ub), A_eq=A_eq, b_eq=b_eq,
                         bounds=bounds, method="highs")
        return float(result.fun) if result.status == 0 else None


# -- helpers -------------------------------------------------------------------------------------

def _inf_norm(vector: np.ndarray) -> float:
    return float(np.max(np.abs(vector))) if vector.size else 0.0


def _filled(lower: float | None, upper: float | None, size: int) -> tuple[np.ndarray, np.ndarray]:
    return (np.full(size, -np.inf if lower is None else lower),
            np.full(size, np.inf if upper is None else upper))


def _or_inf(bound: float | None, sign: int) -> float:
    return sign * np.inf if bound is None else bound


def _samples(count: int) -> str:
    return f"{count} sample{'' if count == 1 else 's'}"


def _violation_tolerance() -> float:
    from optilc.laws.qp_support import VIOLATION_TOLERANCE

    return VIOLATION_TOLERANCE


def _slack(bound: float) -> float:
    """Tolerance of a bound check: VIOLATION_TOLERANCE of max(1, |bound|)."""
    from optilc.laws.qp_support import VIOLATION_TOLERANCE

    return VIOLATION_TOLERANCE * max(1.0, abs(bound)) if math.isfinite(bound) else 0.0


def _join(parts, *, last: str = "and") -> str:
    from optilc.laws.qp_support import _join as join

    return join(parts, last=last)


def _describe(group: str, law: ConstrainedNormOptimal, dt: float) -> str:
    """User-facing description of a group, naming the spec key that sets it."""
    def interval(lower, upper):
        return f"[{'-inf' if lower is None else f'{lower:g}'}, {'inf' if upper is None else f'{upper:g}'}]"

    if group == "u_ff":
        return f"the bounds on u_ff ({SPEC_KEYS['u_ff']}: {interval(law.u_ff_lower, law.u_ff_upper)})"
    if group == "rate":
        return (f"the bound on the rate of u_ff ({SPEC_KEYS['rate']}: {law.rate_max:g} per second, "
                f"{law.rate_max * dt:g} per sample at dt = {dt:g} s)")
    return (f"the bounds on the total input u_ff + u_fb ({SPEC_KEYS['total']}: "
            f"{interval(law.total_lower, law.total_upper)})")
