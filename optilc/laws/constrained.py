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
:mod:`optilc.simulation.loop`, ``u_fb = K (r - y - n)`` and ``y = G (u + d) + v + (free response of x0)``, so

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
from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SolverFailure, SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace
from optilc.laws.constrained_formulations import (
    _CondensedQP,
    _SparseQP,
    closed_loop_matrices,
    input_sensitivity,
)
from optilc.laws.constrained_qp import _QP, GROUPS, SPEC_KEYS
from optilc.laws.norm_optimal import NormOptimal
from optilc.models.lifted import DENSE_LIMIT, is_long

__all__ = ["ConstrainedNormOptimal", "closed_loop_matrices", "input_sensitivity"]

#: QP formulations: "condensed" (variable u_ff only, dense matrices, up to DENSE_LIMIT),
#: "sparse" (state-space, non-condensed, any length), "auto" (condensed up to DENSE_LIMIT).
FORMULATIONS = ("auto", "condensed", "sparse")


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

    @classmethod
    def from_spec(cls, section) -> ConstrainedNormOptimal:
        """From a ``learning: {law: constrained, qe, s, r, delay, bounds: {u_ff, rate, total}}`` section."""
        b = section.bounds
        return cls(qe=section.qe, s=section.s, r=section.r, delay=section.delay,
                   u_ff_lower=None if b.u_ff is None else b.u_ff.lower,
                   u_ff_upper=None if b.u_ff is None else b.u_ff.upper, rate_max=b.rate,
                   total_lower=None if b.total is None else b.total.lower,
                   total_upper=None if b.total is None else b.total.upper)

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


def _check_signal(signal, samples: int, channels: int, name: str) -> np.ndarray:
    array = np.asarray(signal, dtype=float)
    if array.shape != (samples, channels):
        raise DimensionError(f"{name}: expected shape ({samples}, {channels}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise SolverFailure(f"{name} contains NaN or inf (did an earlier trial diverge?)")
    return array
