"""Constrained norm-optimal learning: the norm-optimal update as a QP with input bounds (OSQP).

Each update solves, over the change ``du = u_{k+1} - u_k`` of the feed-forward on the window
``u(0 .. n-1)`` (``n = N - d``, ILC-NOTES sections 2-3)::

    minimise    ||e_k - H du||_Qe^2 + ||du||_S^2 + ||u_k + du||_R^2
    subject to  u_lower <= u_k + du <= u_upper                               (group "u_ff")
                |u_{k+1}(i+1) - u_{k+1}(i)| <= rate_max * dt                 (group "rate")
                total_lower <= u_tot,k + T_u du <= total_upper               (group "total")

with ``e_k = e_k(d .. N-1)``, H the design model's lifted window matrix (``problem.lifted(d).H``)
and ``Qe = qe I``, ``S = s I``, ``R = r I``. Without active bounds the solution is the closed
form of :class:`~optilc.laws.norm_optimal.NormOptimal`.

Total input through the closed loop
-----------------------------------
The bound "total" is on the controller output of the *next* trial, ``u = u_ff + u_fb`` (what
``TrialRecord.u`` holds), which the feedback changes as soon as u_ff changes. With the loop of
:mod:`optilc.sim`, ``u_fb = K (r - y - n)`` and ``y = G (u + d) + v + (free response of x0)``, so

    u = u_ff + K (r - n - v - G d - y_x0) - K G u
      = (I + K G)^{-1} u_ff + (I + K G)^{-1} K (r - n - v - G d - y_x0).

The second term is the same in every trial when r, v, d and the initial state repeat and there is
no measurement noise, so the total input of the next trial is predicted exactly on the design
model by ``u_tot,k+1 = u_tot,k + T_u (u_ff,k+1 - u_ff,k)``, with ``u_tot,k`` the *measured*
total input of trial k (``trial.u``) and ``T_u`` the lifted lower-triangular Toeplitz matrix of
the Markov parameters of the input sensitivity ``S_i = (I + K G)^{-1}``
(:func:`input_sensitivity`, python-control ``feedback(I, K G)``). The loop refuses direct
feedthrough in G and K together, so ``K G`` is strictly proper and the first Markov block of
``S_i`` is ``I``. Measurement noise makes the prediction miss by
``(I + K G)^{-1} K (n_k - n_{k+1})``; a plant other than the design model by the model error.
``T_u`` has ``N`` block rows (every sample of the next trial, including the last d, whose
u_ff is not learned but whose feedback still responds) and ``n`` block columns.

Formulations
------------
The QP is solved in the shifted variable ``v = u_k + du = u_{k+1}`` on the window (the same
QP): when learning converges, the previous trial's solution is then the right starting point,
and the u_ff bounds are constant. It is set up once per experiment (``init``, constant ``P``
and constraint matrix); every update changes only ``q`` and the bounds ``l, u`` (they depend
on u_k, e_k and the measured total input) and warm-starts OSQP [OSQP]_ from the previous
solution.

- *condensed* (``formulation="condensed"``): the variable is v alone,
  ``P = 2 (qe H'H + (s + r) I)`` is a dense n x n matrix (stored sparse, upper triangle) and
  the total-input rows are the dense ``T_u``. Fewest variables and fewest ADMM iterations, but
  dense: refused above :data:`optilc.analysis.DENSE_LIMIT` samples x channels.
- *sparse* (``formulation="sparse"``): non-condensed, with the closed loop's state-space model
  (:func:`closed_loop_matrices`). The variables are v, the state deviations ``dz(1 .. N-1)``
  that ``du`` causes and the predicted error ``p(d .. N-1)``; the dynamics and the output
  equation are equality rows, P is diagonal, and every matrix has O(N) non-zeros, so the
  set-up and each solve grow about linearly with N (DESIGN.md, OSQP facts). It never forms H.
- *auto* (default): condensed up to ``DENSE_LIMIT``, sparse above.

Both give the same QP, hence the same solution (to OSQP's tolerance; polished solutions with
active bounds agree to round-off).

References
----------
.. [OSQP] B. Stellato, G. Banjac, P. Goulart, A. Bemporad, S. Boyd, "OSQP: an operator
   splitting solver for quadratic programs", Math. Prog. Comp. 12 (2020) 637-672.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, shift_back
from optilc.laws.norm_optimal import NormOptimal
from optilc.models.lifted import DENSE_LIMIT, is_long

__all__ = ["ConstrainedNormOptimal", "closed_loop_matrices", "input_sensitivity"]

#: Constraint groups, in the order they are stacked in the QP.
GROUPS = ("u_ff", "rate", "total")

#: QP formulations: "condensed" (variable u_ff only, dense matrices, up to DENSE_LIMIT),
#: "sparse" (state-space, non-condensed, any length), "auto" (condensed up to DENSE_LIMIT).
FORMULATIONS = ("auto", "condensed", "sparse")

#: Spec keys of each group (``learning.bounds`` of a ``constrained`` law); messages name these.
SPEC_KEYS = {"u_ff": "learning.bounds.u_ff", "rate": "learning.bounds.rate",
             "total": "learning.bounds.total"}


@dataclass(frozen=True, kw_only=True)
class ConstrainedNormOptimal(LearningLaw):
    """Norm-optimal law with bounds on u_ff, its rate and the total input, solved as a QP.

    The update ``u_{k+1} = u_k + du`` minimises
    ``||e_k - H du||_Qe^2 + ||du||_S^2 + ||u_k + du||_R^2`` over the window subject to the
    bounds (module docstring); the last ``d`` inputs reach no output inside the trial and are
    left unchanged (window convention).

    Parameters
    ----------
    qe, s, r : float
        Scalar weights ``Qe = qe I`` (``> 0``), ``S = s I`` and ``R = r I`` (``>= 0``), as in
        :class:`~optilc.laws.norm_optimal.NormOptimal`.
    delay : int or None
        Assumed delay ``d``; None takes the design model's relative degree.
    u_ff_lower, u_ff_upper : float or None
        Bounds on the feed-forward at every learned sample and channel (the last ``d`` samples
        are not learned: they keep the values of ``u_0``, which must lie within the bounds).
    rate_max : float or None
        Bound on the rate of change of u_ff, in units of u per **second**:
        ``|u_ff(i+1) - u_ff(i)| <= rate_max * dt`` (``dt = problem.dt``) for every step that
        involves a learned sample. Zero forces a constant u_ff.
    total_lower, total_upper : float or None
        Bounds on the total controller output ``u_ff + u_fb`` of the next trial at every
        sample, predicted through the design loop from the measured total input of this trial
        (module docstring). They need the ``trial`` record in :meth:`update`.
    formulation : {"auto", "condensed", "sparse"}
        How the QP is written for OSQP (module docstring): "condensed" (dense, windows up to
        ``DENSE_LIMIT`` samples x channels), "sparse" (state space, any length) or "auto"
        (condensed up to ``DENSE_LIMIT``, sparse above).
    eps : float
        OSQP absolute and relative tolerance.
    max_iter : int
        OSQP iteration limit per update.

    Notes
    -----
    An infinite bound is the same as None. With no bound at all the law still solves the
    (unconstrained) QP with OSQP; :class:`~optilc.laws.norm_optimal.NormOptimal` is the
    cheaper way to get the same update.

    On the design model with ``r = 0`` and a feasible ``u_k`` (``du = 0`` is then feasible),
    the QP's optimum is at most ``qe ||e_k||^2``, so the error 2-norm does not increase from
    trial to trial; with active bounds it stalls at the best error the bounds allow.

    Polishing is on, so active bounds hold to about 1e-12 once OSQP identifies them. The
    adaptive-rho interval is fixed (25 iterations) so that iteration counts do not depend on
    timing.
    """

    qe: float = 1.0
    s: float = 0.0
    r: float = 0.0
    delay: int | None = None
    u_ff_lower: float | None = None
    u_ff_upper: float | None = None
    rate_max: float | None = None
    total_lower: float | None = None
    total_upper: float | None = None
    formulation: str = "auto"
    eps: float = 1e-9
    max_iter: int = 50000
    name = "constrained"

    def __post_init__(self):
        self.unconstrained  # noqa: B018 -- NormOptimal checks qe, s, r and delay
        for field_name, key in (("u_ff_lower", "u_ff.lower"), ("u_ff_upper", "u_ff.upper"),
                                ("total_lower", "total.lower"), ("total_upper", "total.upper")):
            object.__setattr__(self, field_name, _as_bound(getattr(self, field_name), f"learning.bounds.{key}"))
        _check_ordered(self.u_ff_lower, self.u_ff_upper, "u_ff")
        _check_ordered(self.total_lower, self.total_upper, "total")
        rate = _as_bound(self.rate_max, SPEC_KEYS["rate"])
        if rate is not None and rate < 0:
            raise SpecError(f"expected a non-negative rate (units of u per second), got {self.rate_max!r}",
                            path=SPEC_KEYS["rate"])
        object.__setattr__(self, "rate_max", rate)
        eps = _as_bound(self.eps, "eps")
        if eps is None or not eps > 0:
            raise SpecError(f"eps: expected a positive, finite OSQP tolerance, got {self.eps!r}")
        object.__setattr__(self, "eps", eps)
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise SpecError(f"max_iter: expected a positive integer, got {self.max_iter!r}")
        if self.formulation not in FORMULATIONS:
            raise SpecError(f"expected one of {', '.join(FORMULATIONS)}, got {self.formulation!r}",
                            path="learning.formulation")

    # -- the interface ----------------------------------------------------------------------

    @property
    def unconstrained(self) -> NormOptimal:
        """The same weights and delay without bounds (the closed form)."""
        return NormOptimal(qe=self.qe, s=self.s, r=self.r, delay=self.delay)

    def groups(self) -> tuple[str, ...]:
        """Constraint groups present, a sub-tuple of ``("u_ff", "rate", "total")``."""
        present = {"u_ff": self.u_ff_lower is not None or self.u_ff_upper is not None,
                   "rate": self.rate_max is not None,
                   "total": self.total_lower is not None or self.total_upper is not None}
        return tuple(group for group in GROUPS if present[group])

    def init(self, problem) -> Workspace:
        """Set up the QP once (constant P and constraint matrix); updates change only q, l, u.

        Raises
        ------
        SpecError
            ``formulation="condensed"`` with a window above ``DENSE_LIMIT`` samples x channels
            (path ``task.samples``), or a delay not shorter than the trial.
        """
        if getattr(problem.loop, "structure", "feedforward") == "prefilter":
            raise SpecError("constrained norm-optimal learning bounds the plant-input feed-forward u_ff and the "
                            "total input u_ff + u_fb; the pre-filter structure learns a set-point correction "
                            "instead", path="learning.law")
        workspace = self._workspace(problem, self.delay)
        d, n = workspace.delay, workspace.window
        long = is_long(problem.lifted(d))
        if self.formulation == "condensed" and long:
            raise SpecError(
                f"the condensed QP of constrained norm-optimal learning has the whole window of u_ff "
                f"as its variable, so its Hessian H'QeH ({n * problem.nu} x {n * problem.nu}) and the "
                f"total-input map (I + K G)^-1 are dense lifted matrices, limited to "
                f"{DENSE_LIMIT} samples x channels; got a {n}-sample window ({problem.nu} "
                f"inputs, {problem.ny} outputs): use formulation 'sparse' (or 'auto', which picks it "
                "for long windows) or shorten the task", path="task.samples")
        sparse = self.formulation == "sparse" or (self.formulation == "auto" and long)
        qp = (_SparseQP if sparse else _CondensedQP)(self, problem, d, n)
        workspace.data.update(qp=qp, solves=0, last=None)
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        """Solve this trial's QP and return the feed-forward of the next trial.

        Parameters
        ----------
        workspace : Workspace
            From :meth:`init`.
        u : (N, nu) ndarray
            Feed-forward of trial k.
        e : (N, ny) ndarray
            Measured error of trial k.
        trial : TrialRecord, optional
            Trial k's record; required with total-input bounds (its ``u = u_ff + u_fb`` is the
            base of the prediction), and its ``u_ff`` must be ``u``.

        Returns
        -------
        (N, nu) ndarray

        Raises
        ------
        InfeasibleDesign
            No feed-forward meets the bounds; the message names the groups (and spec keys) to
            relax, its ``groups`` attribute holds the smallest infeasible combinations, e.g.
            ``(("u_ff", "total"),)``.
        SolverFailure
            OSQP did not reach "solved" on a feasible problem, or returned a non-finite or
            bound-violating result; the message gives the status and a hint.
        """
        qp: _QP = workspace.data["qp"]
        u = _check_signal(u, workspace.samples, qp.nu, "u")
        e = _check_signal(e, workspace.samples, qp.ny, "e")
        base = None
        if "total" in qp.groups:
            if trial is None:
                raise SpecError("bounds on the total input (learning.bounds.total) are predicted from "
                                "the measured total input of this trial: pass trial= (the TrialRecord "
                                "of the trial whose u and e are given; optilc.run does)")
            base = _check_signal(trial.u, workspace.samples, qp.nu, "trial.u")
        if trial is not None and not np.allclose(trial.u_ff, u, rtol=1e-12, atol=1e-12):
            raise SpecError("trial.u_ff differs from u: pass the record of the trial that u was applied in")
        solution = qp.solve(u, e, base, warm=workspace.data["solves"] > 0)
        workspace.data["solves"] += 1
        workspace.data["last"] = solution
        u_next = np.array(u, dtype=float, copy=True)
        u_next[: workspace.window] = solution.u_window
        return u_next

    def state(self, workspace) -> dict:
        """Active bounds, OSQP iterations and solve time of the QP that made this trial's u_ff.

        Returns
        -------
        dict
            ``{"active": {group: count}, "iterations": int, "solve_time": float}`` (seconds,
            OSQP update and solve) plus ``"active_indices"`` (per group, ``(side, sample,
            channel)`` of each active bound; for "rate" the sample is i of the step
            ``u(i+1) - u(i)``), ``"status"``, ``"objective"`` (the QP's cost at the solution),
            ``"warm_started"`` and ``"formulation"`` ("condensed" or "sparse"). Before the first
            update (trial 0) the counts are empty and the numbers zero.
        """
        last = workspace.data.get("last")
        formulation = workspace.data["qp"].formulation
        if last is None:
            return {"active": {}, "active_indices": {}, "iterations": 0, "solve_time": 0.0,
                    "status": None, "objective": None, "warm_started": False, "formulation": formulation}
        return {"active": dict(last.active), "active_indices": dict(last.active_indices),
                "iterations": last.iterations, "solve_time": last.solve_time, "status": last.status,
                "objective": last.objective, "warm_started": last.warm_started,
                "formulation": formulation}

    def linear_model(self, problem) -> LinearLearning:
        """The *unconstrained* norm-optimal law's lifted model, ``u <- Q (u + A e)``.

        The certificate computed from it covers the unconstrained law only: the bounds are not
        covered. While no bound is active the update is this linear map; an active bound makes
        the update a (piecewise affine) projection, which this model does not describe. Like
        :class:`~optilc.laws.norm_optimal.NormOptimal` it needs the dense lifted H, so it is
        refused above ``DENSE_LIMIT`` even though the sparse QP itself runs there.
        """
        return self.unconstrained.linear_model(problem)

    def parameters(self) -> dict:
        return {"qe": float(self.qe), "s": float(self.s), "r": float(self.r), "delay": self.delay,
                "bounds": {"u_ff": {"lower": self.u_ff_lower, "upper": self.u_ff_upper},
                           "rate": self.rate_max,
                           "total": {"lower": self.total_lower, "upper": self.total_upper}},
                "groups": list(self.groups()), "solver": "osqp", "formulation": self.formulation,
                "eps": self.eps, "max_iter": int(self.max_iter)}


def input_sensitivity(loop):
    """python-control system from u_ff to the total controller output ``u_ff + u_fb``.

    ``S_i = (I + K G)^{-1}`` (module docstring), or ``I`` for a loop without feedback.

    Parameters
    ----------
    loop : TwoDofLoop

    Returns
    -------
    control.StateSpace
        Discrete, nu inputs and nu outputs, sample time ``loop.dt``.
    """
    import control

    nu = loop.nu
    identity = control.ss(np.zeros((0, 0)), np.zeros((0, nu)), np.zeros((nu, 0)), np.eye(nu), loop.dt)
    if loop.feedback is None:
        return identity
    open_loop = control.ss(loop.feedback.system) * control.ss(loop.plant.system)  # K G: u -> u_fb - K r
    return control.feedback(identity, open_loop, sign=-1)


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
        lower, upper = self._bounds({group: 0.0 for group in self.groups}, self._zero_rhs())
        self.solver = osqp.OSQP()
        self.solver.setup(sparse.triu(P, format="csc"), np.zeros(self.size), A, lower, upper,
                          eps_abs=law.eps, eps_rel=law.eps, max_iter=int(law.max_iter), polishing=True,
                          warm_starting=True, adaptive_rho_interval=25, verbose=False)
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

        from optilc.laws.qp_support import _silenced_c_stdout

        n, d = self.window, self.delay
        qe, s, r = float(self.law.qe), float(self.law.s), float(self.law.r)
        u_window = u[:n].reshape(-1)
        e_window = shift_back(e, d, n).reshape(-1)
        self._check_tail(u)
        offsets = self._offsets(u, base)
        rhs = self._equality_rhs(u_window, e_window)
        lower, upper = self._bounds(offsets, rhs)
        start = time.perf_counter()
        if self.constraints:
            self.solver.update(q=self._linear_cost(u_window, e_window), l=lower, u=upper)
        else:
            self.solver.update(q=self._linear_cost(u_window, e_window))
        with _silenced_c_stdout():
            result = self.solver.solve(raise_error=False)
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


class _CondensedQP(_QP):
    """Variables ``v`` alone: dense ``P = 2 (qe H'H + (s + r) I)`` and total rows ``T_u``."""

    formulation = "condensed"

    def _build(self, problem):
        import scipy.sparse as sparse

        self.H = problem.lifted(self.delay).H
        self.size = self.window_size
        qe, s, r = float(self.law.qe), float(self.law.s), float(self.law.r)
        return sparse.csc_matrix(2.0 * (qe * (self.H.T @ self.H) + (s + r) * np.eye(self.size)))

    def _linear_cost(self, u_window, e_window):
        # qe||e + H u_k - H v||^2 + s||v - u_k||^2 + r||v||^2 = v'Pv/2 + q'v + const.
        qe, s = float(self.law.qe), float(self.law.s)
        return -2.0 * (qe * (self.H.T @ (e_window + self.H @ u_window)) + s * u_window)

    def _predicted_error(self, x, u_window, e_window):
        return e_window - self.H @ (x - u_window)

    def _total_rows(self, problem) -> _Rows:
        import scipy.sparse as sparse

        from optilc.models.lifted import markov_parameters, toeplitz_blocks

        markov = markov_parameters(input_sensitivity(problem.loop), self.samples)
        self.T = toeplitz_blocks(markov, self.samples)[:, : self.window_size]  # (N nu, n nu)
        return _Rows(sparse.csr_matrix(self.T),
                     *_filled(self.law.total_lower, self.law.total_upper, self.T.shape[0]))

    def _total_offset(self, u_window, base):
        return base - self.T @ u_window


class _SparseQP(_QP):
    """Non-condensed: v, the closed loop's state deviations and the predicted error as variables.

    With ``dz(t)`` the change of the closed-loop state ``z = [x_plant; x_controller]`` that
    ``du`` causes (``dz(0) = 0``) and ``p(t)`` the predicted error at ``t = d .. N-1``::

        dz(t+1) = A_cl dz(t) + B_cl du(t)           (equalities, t = 0 .. N-2)
        p(t)    = e_k(t) - C_y dz(t) - D_y du(t)    (equalities, t = d .. N-1)
        u_tot,k+1(t) = u_tot,k(t) + C_u dz(t) + du(t)

    with ``du(t) = v(t) - u_k(t)`` on the window and 0 on the last d samples. The cost is
    ``qe ||p||^2 + s ||v - u_k||^2 + r ||v||^2``: P is diagonal and every matrix has O(N)
    non-zeros, so the QP grows linearly with the trial (DESIGN.md, OSQP facts). Only ``q`` and
    the equality right-hand sides change between trials.
    """

    formulation = "sparse"

    def _build(self, problem):
        import scipy.sparse as sparse

        N, n, d, ny = self.samples, self.window, self.delay, self.ny
        A, B, Cy, Dy, Cu = closed_loop_matrices(problem.loop)
        nz = A.shape[0]
        self.nz = nz
        self.B, self.Dy, self.Cu = B, Dy, Cu
        self.z_size, self.p_size = (N - 1) * nz, n * ny
        self.size = self.window_size + self.z_size + self.p_size
        shift = sparse.eye(N - 1, N - 1, k=-1)
        # Dynamics rows (block t for dz(t+1)): dz(t+1) - A dz(t) - B v(t) = -B u_k(t).
        dynamics = sparse.hstack([
            -sparse.kron(sparse.eye(N - 1, n), B),
            sparse.kron(sparse.eye(N - 1), sparse.eye(nz)) - sparse.kron(shift, A),
            sparse.csr_matrix((self.z_size, self.p_size))])
        # Output rows (block i for t = d + i): p(t) + C_y dz(t) + D_y v(t) = e_k(t) + D_y u_k(t).
        outputs = sparse.hstack([
            sparse.kron(sparse.eye(n, n, k=d), Dy),
            sparse.kron(sparse.eye(n, N - 1, k=d - 1), Cy),
            sparse.eye(self.p_size)])
        self.equality = sparse.vstack([dynamics, outputs], format="csr")
        qe, s, r = float(self.law.qe), float(self.law.s), float(self.law.r)
        return sparse.diags(np.concatenate([np.full(self.window_size, 2.0 * (s + r)), np.zeros(self.z_size),
                                            np.full(self.p_size, 2.0 * qe)]), format="csc")

    def _linear_cost(self, u_window, e_window):
        q = np.zeros(self.size)
        q[: self.window_size] = -2.0 * float(self.law.s) * u_window
        return q

    def _equality_rhs(self, u_window, e_window):
        n, nu, N = self.window, self.nu, self.samples
        u = u_window.reshape(n, nu)
        dynamics = np.zeros((N - 1, self.nz))
        rows = min(n, N - 1)
        dynamics[:rows] = -u[:rows] @ self.B.T
        outputs = e_window.reshape(n, self.ny).copy()
        d = self.delay
        if n > d:  # v(t) appears in output row i = t - d for t < n
            outputs[: n - d] += u[d:] @ self.Dy.T
        return np.concatenate([dynamics.reshape(-1), outputs.reshape(-1)])

    def _predicted_error(self, x, u_window, e_window):
        return x[self.window_size + self.z_size:]

    def _total_rows(self, problem) -> _Rows:
        import scipy.sparse as sparse

        N, nu = self.samples, self.nu
        z_part = sparse.vstack([sparse.csr_matrix((nu, self.z_size)), sparse.kron(sparse.eye(N - 1), self.Cu)])
        matrix = sparse.hstack([sparse.eye(N * nu, self.window_size), z_part,
                                sparse.csr_matrix((N * nu, self.p_size))], format="csr")
        return _Rows(matrix, *_filled(self.law.total_lower, self.law.total_upper, N * nu))

    def _total_offset(self, u_window, base):
        offset = base.copy()
        offset[: self.window_size] -= u_window
        return offset


def closed_loop_matrices(loop):
    """State-space matrices of the design loop from u_ff to the output and the total input.

    With the plant ``(A_p, B_p, C_p, D_p)``, the controller ``(A_k, B_k, C_k, D_k)`` (from the
    error ``e = -y`` of the deviation loop) and ``z = [x_p; x_k]``, and ``D_k D_p = 0`` (the loop
    refuses feedthrough in both)::

        u_tot = u_ff + C_k x_k - D_k C_p x_p  =  C_u z + u_ff
        y     = C_p x_p + D_p u_tot           =  C_y z + D_y u_ff,   C_y = [C_p, 0] + D_p C_u
        z+    = [A_p x_p + B_p u_tot; A_k x_k - B_k y]  =  A_cl z + B_cl u_ff

    Returns
    -------
    A_cl : (nz, nz) ndarray
    B_cl : (nz, nu) ndarray
    C_y : (ny, nz) ndarray
    D_y : (ny, nu) ndarray
    C_u : (nu, nz) ndarray
    """
    import control

    plant = control.ss(loop.plant.system)
    Ap, Bp, Cp, Dp = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (plant.A, plant.B, plant.C, plant.D))
    nx, nu, ny = plant.nstates, loop.nu, loop.ny
    Ap, Bp, Cp = Ap.reshape(nx, nx), Bp.reshape(nx, nu), Cp.reshape(ny, nx)
    Dp = Dp.reshape(ny, nu)
    if loop.feedback is None:
        Ak, Bk, Ck, Dk = np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0)), np.zeros((nu, ny))
    else:
        k = control.ss(loop.feedback.system)
        nk = k.nstates
        Ak, Bk, Ck, Dk = (np.asarray(m, dtype=float).reshape(shape) for m, shape in (
            (k.A, (nk, nk)), (k.B, (nk, ny)), (k.C, (nu, nk)), (k.D, (nu, ny))))
    Cu = np.hstack([-Dk @ Cp, Ck])
    Cy = np.hstack([Cp, np.zeros((ny, Ak.shape[0]))]) + Dp @ Cu
    Dy = Dp
    nz = nx + Ak.shape[0]
    A = np.zeros((nz, nz))
    A[:nx, :nx], A[nx:, nx:] = Ap, Ak
    A += np.vstack([Bp, np.zeros((Ak.shape[0], nu))]) @ Cu - np.vstack([np.zeros((nx, ny)), Bk]) @ Cy
    B = np.vstack([Bp, -Bk @ Dp])
    return A, B, Cy, Dy, Cu


# -- helpers -------------------------------------------------------------------------------------

def _as_bound(value, path: str) -> float | None:
    """A float bound, None for None or +-inf; SpecError for anything else (NaN, text, arrays)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SpecError(f"expected a number or null, got {value!r}", path=path)
    number = float(value)
    if math.isnan(number):
        raise SpecError("expected a number or null, got NaN", path=path)
    return None if math.isinf(number) else number


def _check_ordered(lower: float | None, upper: float | None, group: str) -> None:
    if lower is not None and upper is not None and lower > upper:
        raise SpecError(f"lower = {lower:g} exceeds upper = {upper:g} (expected lower <= upper)",
                        path=f"{SPEC_KEYS[group]}.lower")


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


def _check_signal(signal, samples: int, channels: int, name: str) -> np.ndarray:
    array = np.asarray(signal, dtype=float)
    if array.shape != (samples, channels):
        raise DimensionError(f"{name}: expected shape ({samples}, {channels}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise SolverFailure(f"{name} contains NaN or inf (did an earlier trial diverge?)")
    return array
