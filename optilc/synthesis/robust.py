"""Robust per-sample learning gains: common-Lyapunov LMIs and target dynamics (ILC-NOTES 4-5).

A per-sample learning law ``u_{k+1}(t) = u_k(t) + eta e_k(t + m)`` (lifted ``A = I kron eta``)
has the per-sample error map ``I - h eta``, where ``h`` (ny, nu) is the plant's first non-zero
Markov block h_m. The lifted ``I - H A`` is block lower triangular with that map on its diagonal,
so its eigenvalues are those of ``I - h eta`` (ILC-NOTES section 2). This module chooses eta when
h is uncertain:

* :func:`robust_eta` -- a set of vertex plants ``h_1 .. h_p``; minimise a robust rate bound by
  a convex program (cvxpy, Clarabel by default, SCS as fallback):

  - ``"spectral_radius"``: a common quadratic Lyapunov function ``e' P e`` with
    ``(I - h_i eta)' P (I - h_i eta) <= g^2 P`` for every vertex; with ``Q = P^{-1}``,
    ``Y = eta Q`` the linear matrix inequality ::

        [[ g^2 Q          , (Q - h_i Y)' ],
         [ Q - h_i Y      ,  Q           ]]  >= 0,        i = 1 .. p

    is linear in (Q, Y) for fixed g; g is found by bisection, ``eta = Y Q^{-1}``.
  - ``"singular_value"``: ``minimise g  s.t.  ||I - h_i eta||_2 <= g`` (one SDP, P = I).

* :func:`eta_from_target` -- the target-dynamics gain (5.22)-(5.24): ``eta = hhat^{-1} (I - F)``
  for a nominal ``hhat`` and a relative (output-multiplicative) error bound sigma_m, with the
  robust bound and the worst case over sampled plants.
* :func:`design_target` -- choose F to trade that bound against noise amplification
  (ILC-NOTES section 5).

Every result is a frozen dataclass whose certificate is recomputed in numpy from the returned
eta; a solver result that does not survive the recomputation is rejected (DESIGN.md, numerical
rules).

References
----------
.. [SA] A. Sala, P. Albertos, "Open-loop iterative learning control", ch. 5 of *Iterative
   Identification and Control*, Springer 2002, eqs. (5.22)-(5.27).
.. [BEFB] S. Boyd, L. El Ghaoui, E. Feron, V. Balakrishnan, *Linear Matrix Inequalities in
   System and Control Theory*, SIAM 1994, sections 5.1 (quadratic stability of polytopic
   systems) and 2.2 (generalised eigenvalue problems solved by bisection).
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Callable, Sequence

import cvxpy as cp
import numpy as np

from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.synthesis.robust_certificates import (
    CERTIFICATE_TOLERANCE,
    RobustCertificate,
    RobustGain,
    SampledWorstCase,
    TargetGain,
    _check_choice,
    _check_tolerance,
    _check_vertices,
    _readonly,
)
from optilc.synthesis.robust_certificates import HHAT_CONDITION_LIMIT as HHAT_CONDITION_LIMIT
from optilc.synthesis.robust_certificates import NORMALITY_TOLERANCE as NORMALITY_TOLERANCE
from optilc.synthesis.target_dynamics import STRUCTURES as STRUCTURES
from optilc.synthesis.target_dynamics import design_target, eta_from_target

__all__ = ["RobustCertificate", "RobustGain", "SampledWorstCase", "TargetGain", "design_target",
           "eta_from_target", "robust_eta"]

OBJECTIVES = ("spectral_radius", "singular_value")

#: Conic solvers tried, in this order, when ``solver=None``.
SOLVERS = ("CLARABEL", "SCS")

#: Options per solver. SCS's defaults (eps 1e-4) are too loose for a certificate checked to 1e-6.
#: The iteration cap keeps SCS's slow tail near the bisection optimum (tiny margins) to seconds;
#: an unconverged solve comes back "optimal_inaccurate" and is judged by the numpy check alone.
SOLVER_OPTIONS = {"CLARABEL": {},
                  "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 20_000, "warm_start": True}}

#: Statuses whose values are looked at; "optimal_inaccurate" only if the numpy check passes.
USABLE_STATUSES = ("optimal", "optimal_inaccurate")

#: Lyapunov matrices with a larger condition number are not trusted as certificates.
LYAPUNOV_CONDITION_LIMIT = 1e9


# -- robust_eta ---------------------------------------------------------------------------------

def robust_eta(vertices: Sequence, *, objective: str = "spectral_radius", solver: str | None = None,
               tolerance: float = 1e-6) -> RobustGain:
    """Robust per-sample learning gain for a polytope of first Markov blocks.

    Parameters
    ----------
    vertices : sequence of (ny, nu) array_like
        First Markov blocks h_1 .. h_p of the vertex plants (a number is a 1 x 1 block). The
        result holds for every h in their convex hull. ``"spectral_radius"`` requires square
        blocks (ny = nu): its Lyapunov matrix and gain are both n x n.
    objective : {"spectral_radius", "singular_value"}
        ``"spectral_radius"`` minimises g such that a common P > 0 satisfies
        ``(I - h_i eta)' P (I - h_i eta) <= g^2 P`` for every vertex: the per-sample error
        contracts by g per trial in the P-norm, even if h moves inside the hull from trial to
        trial, so ``rho(I - h eta) <= g``; it does *not* prove monotone decrease of ``||e||_2``.
        ``"singular_value"`` minimises ``g = max_i ||I - h_i eta||_2`` (P = I): monotone decrease
        of the per-sample 2-norm; more conservative (P = I is one candidate of the first).
    solver : {"CLARABEL", "SCS"} or None
        Conic solver; None tries CLARABEL and falls back to SCS when a solve fails or returns an
        unverifiable result.
    tolerance : float
        Bisection stops when the bracket ``[lower, rate]`` is narrower than this. A design whose
        rate would be ``>= 1 - tolerance`` counts as not robustly convergent (eta = 0 already
        gives rate 1).

    Returns
    -------
    RobustGain

    Raises
    ------
    SpecError
        Empty vertex list, non-finite entries, unknown objective or solver, bad tolerance.
    DimensionError
        Vertices of different shapes, not 2-D, or non-square for ``"spectral_radius"``.
    InfeasibleDesign
        No eta gives a rate below ``1 - tolerance``: the vertices are too far apart (e.g. gains
        of opposite sign), or ny > nu.
    SolverFailure
        No solver returned a usable status, or the certificate failed its numpy recomputation.

    Notes
    -----
    *LMI* ([BEFB] 5.1; ILC-NOTES section 4, "our formulation"). With ``A_i = I - h_i eta``,
    ``Q = P^{-1}`` and ``Y = eta Q`` one has ``Q - h_i Y = A_i Q``, and by a Schur complement
    ``[[g^2 Q, (A_i Q)'], [A_i Q, Q]] >= 0  <=>  Q A_i' Q^{-1} A_i Q <= g^2 Q  <=>
    A_i' P A_i <= g^2 P``. The block matrix is symmetric by construction and is passed to
    cvxpy as ``(M + M')/2`` so the PSD constraint is on exactly that matrix (cvxpy's ``>>``
    constrains only the symmetric part). The inequality is affine in h, so holding at the
    vertices it holds on the hull.

    *Normalisation and bisection.* The LMI is homogeneous in (Q, Y): scaling both by c > 0 keeps
    it, so a pure feasibility problem has an unbounded feasible cone and no preferred point.
    Each level g therefore solves the margin problem ::

        maximise t   s.t.   M_i(g) - t I >= 0 (all i),   Q <= I

    which is always feasible (t very negative) and bounded (``t <= lambda_min(Q) <= 1``);
    ``Q <= I`` only fixes the scale (every certificate has a multiple below I), and a
    maximal margin keeps Q away from singular. A level is *accepted* only when the returned
    (Q, Y) passes the numpy check: Q positive definite with condition number
    ``<= LYAPUNOV_CONDITION_LIMIT`` and every ``c_i <= g`` -- the solver's t is not trusted.
    The first level is ``1 - tolerance`` (rejected: InfeasibleDesign); then the bracket
    ``[0, 1 - tolerance]`` is halved until narrower than ``tolerance`` (about 20 small SDPs;
    g^2 is a cvxpy Parameter, so the problem is compiled once). The vertices are scaled by
    ``s = max_i ||h_i||_2`` inside the SDP (``I - h eta = I - (h/s)(s eta)``) so that the
    solver sees O(1) data whatever the plant's units.

    *Lifted trial.* Only the diagonal blocks of the lifted ``I - H A`` are ``I - h eta``; the
    lifted eigenvalues (and, for a plant moving in the hull, the joint spectral radius of the
    block-triangular iteration) are governed by this bound, but ``||I - H A||_2`` also depends
    on the later Markov blocks and may exceed 1 with a large transient (ILC-NOTES section 4).
    """
    blocks = _check_vertices(vertices)
    objective = _check_choice(objective, OBJECTIVES, "objective")
    tolerance = _check_tolerance(tolerance)
    order = _solver_order(solver)
    ny, nu = blocks[0].shape
    if objective == "spectral_radius" and ny != nu:
        raise DimensionError(
            f"vertices: objective='spectral_radius' needs square first Markov blocks (ny = nu), "
            f"got {ny} x {nu}; use objective='singular_value' for non-square plants")
    if ny > nu:
        raise InfeasibleDesign(
            f"no per-sample gain can converge: the plant has more outputs ({ny}) than inputs "
            f"({nu}), so h eta has rank <= {nu} and I - h eta keeps an eigenvalue 1 for every eta")
    scale = max(float(np.linalg.norm(h, 2)) for h in blocks)
    if scale == 0.0:
        raise InfeasibleDesign("every vertex is the zero matrix: the input does not reach the "
                               "output at this delay, so no gain can learn (check the delay m)")
    scaled = [h / scale for h in blocks]
    if objective == "spectral_radius":
        found = _bisect_lyapunov(scaled, blocks, order, tolerance)
    else:
        found = _minimise_singular_value(scaled, blocks, order, tolerance)
    eta = found["eta"]
    certificate = _certificate(blocks, eta, found["P"], objective, found["rate"])
    if np.max(certificate.contraction) > found["rate"] + CERTIFICATE_TOLERANCE:
        raise SolverFailure(
            f"certificate check failed: a vertex contracts by {np.max(certificate.contraction):.9g} "
            f"in the Lyapunov norm, above the claimed rate {found['rate']:.9g}; hint: try "
            f"solver='SCS' or a larger tolerance")
    return RobustGain(eta=_readonly(eta), rate=float(found["rate"]), objective=objective,
                      certificate=certificate, vertices=tuple(_readonly(h) for h in blocks),
                      lower=float(found["lower"]), tolerance=tolerance, solver=found["solver"],
                      status=found["status"], solve_time=found["time"],
                      iterations=found["iterations"], solves=found["solves"])


class _SolveLog:
    """Accumulates solver time, iterations and solve count over many solves."""

    def __init__(self):
        self.time = 0.0
        self.iterations = 0
        self.solves = 0


def _solve(problem: cp.Problem, order: Sequence[str], log: _SolveLog,
           check: Callable[[str], object | None], where: str):
    """Solve with each solver in turn until one gives a verified result.

    ``check(status)`` is called after a solve with a usable status and returns the verified
    payload or None. An "optimal" solve is final even when ``check`` rejects it (for the
    bisection that means "no certificate at this level"); an "optimal_inaccurate" one that is
    rejected, an unusable status or a solver error moves on to the next solver.

    Returns ``(payload or None, solver, status)``; raises SolverFailure when no solver returned a
    usable status.
    """
    attempts = []
    last = None
    for name in order:
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # cvxpy warns "Solution may be inaccurate"; the status is checked right here.
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=name, **SOLVER_OPTIONS[name])
            status = str(problem.status)
        except cp.error.SolverError as exc:
            status = f"solver error ({exc})".replace("\n", " ")
        log.time += time.perf_counter() - start
        log.solves += 1
        stats = problem.solver_stats if status in USABLE_STATUSES else None
        if stats is not None and stats.num_iters is not None:
            log.iterations += int(stats.num_iters)
        attempts.append(f"{name}: {status}")
        if status not in USABLE_STATUSES:
            continue
        payload = check(status)
        last = (payload, name, status)
        if payload is not None or status == "optimal":
            return last
    if last is not None:
        return last
    raise SolverFailure(
        f"{where}: no solver returned a usable result ({'; '.join(attempts)}); hint: install or "
        f"try the other solver (solver='SCS' or 'CLARABEL'), or rescale the vertices so their "
        f"entries are of similar size")


def _lyapunov_problem(scaled: list[np.ndarray]):
    """The margin SDP of the common-Lyapunov LMI; returns (problem, g2 parameter, Q, Y, t)."""
    n = scaled[0].shape[0]
    Q = cp.Variable((n, n), symmetric=True, name="Q")
    Y = cp.Variable((n, n), name="Y")
    t = cp.Variable(name="margin")
    g2 = cp.Parameter(nonneg=True, name="g_squared")
    identity = np.eye(2 * n)
    constraints = [np.eye(n) - Q >> 0]
    for h in scaled:
        AQ = Q - h @ Y
        M = cp.bmat([[g2 * Q, AQ.T], [AQ, Q]])
        constraints.append((M + M.T) / 2 - t * identity >> 0)
    return cp.Problem(cp.Maximize(t), constraints), g2, Q, Y, t


def _bisect_lyapunov(scaled, blocks, order, tolerance):
    problem, g2, Q, Y, _ = _lyapunov_problem(scaled)
    log = _SolveLog()
    scale = max(float(np.linalg.norm(h, 2)) for h in blocks)

    def certify(level: float):
        g2.value = level ** 2

        def check(_status):
            Qv, Yv = Q.value, Y.value
            if Qv is None or Yv is None or not (np.all(np.isfinite(Qv)) and np.all(np.isfinite(Yv))):
                return None
            Qv = 0.5 * (Qv + Qv.T)
            q_eigen = np.linalg.eigvalsh(Qv)
            if q_eigen[0] <= 0 or q_eigen[-1] / q_eigen[0] > LYAPUNOV_CONDITION_LIMIT:
                return None
            # eta = Y Q^{-1} for the scaled vertices; the true gain is eta / s.
            eta = np.linalg.solve(Qv, Yv.T).T / scale
            P = np.linalg.inv(Qv)
            P = 0.5 * (P + P.T)
            if np.max(_contraction(blocks, eta, P)) > level:
                return None
            return eta, P

        return _solve(problem, order, log, check, f"common-Lyapunov LMI at g = {level:.9g}")

    hi = 1.0 - tolerance
    payload, solver, status = certify(hi)
    if payload is None:
        raise InfeasibleDesign(
            f"no common Lyapunov certificate with rate below 1 - tolerance = {hi:.9g} for the "
            f"{len(blocks)} vertices: the vertices are too far apart for one gain (e.g. first "
            f"Markov blocks of opposite sign, or h_i h_j^-1 with eigenvalues far from 1); shrink "
            f"the uncertainty set, split it and schedule the gain, or identify h_m better")
    best = (payload, solver, status)
    lo = 0.0
    while hi - lo >= tolerance:
        mid = 0.5 * (lo + hi)
        payload, solver, status = certify(mid)
        if payload is None:
            lo = mid
        else:
            hi, best = mid, (payload, solver, status)
    (eta, P), solver, status = best
    return {"eta": eta, "P": P, "rate": hi, "lower": lo, "solver": solver, "status": status,
            "time": log.time, "iterations": log.iterations, "solves": log.solves}


def _minimise_singular_value(scaled, blocks, order, tolerance):
    ny, nu = scaled[0].shape
    eta_var = cp.Variable((nu, ny), name="eta")
    g = cp.Variable(name="g")
    identity = np.eye(ny)
    constraints = [cp.sigma_max(identity - h @ eta_var) <= g for h in scaled]
    problem = cp.Problem(cp.Minimize(g), constraints)
    scale = max(float(np.linalg.norm(h, 2)) for h in blocks)
    log = _SolveLog()

    def check(_status):
        value = eta_var.value
        if value is None or g.value is None or not np.all(np.isfinite(value)):
            return None
        eta = value / scale
        rate = float(np.max(_contraction(blocks, eta, identity)))
        claimed = float(g.value)
        # A solver claim that the recomputation contradicts is not accepted, whatever its status.
        if not (math.isfinite(claimed) and rate <= claimed + CERTIFICATE_TOLERANCE):
            return None
        return eta, rate, claimed

    payload, solver, status = _solve(problem, order, log, check,
                                     "robust singular-value problem")
    if payload is None:
        raise SolverFailure(
            f"{solver} returned status {status!r} for the robust singular-value problem, but "
            f"max_i ||I - h_i eta||_2 recomputed in numpy exceeds its optimal value by more than "
            f"{CERTIFICATE_TOLERANCE:g}; hint: try the other solver (solver='SCS' or 'CLARABEL')")
    eta, rate, claimed = payload
    if rate >= 1.0 - tolerance:
        raise InfeasibleDesign(
            f"no common gain with max_i ||I - h_i eta||_2 below 1 - tolerance for the "
            f"{len(blocks)} vertices (best {rate:.9g}): the vertices are too far apart for "
            f"monotone 2-norm convergence; objective='spectral_radius' is less conservative, "
            f"or shrink / split the uncertainty set")
    return {"eta": eta, "P": identity, "rate": rate, "lower": claimed, "solver": solver,
            "status": status, "time": log.time, "iterations": log.iterations, "solves": log.solves}


def _contraction(blocks, eta: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Per vertex ``sqrt(lambda_max(P^{-1/2} A_i' P A_i P^{-1/2}))``, ``A_i = I - h_i eta``."""
    d, V = np.linalg.eigh(P)
    P_inv_half = (V / np.sqrt(d)) @ V.T
    identity = np.eye(P.shape[0])
    factors = []
    for h in blocks:
        A = identity - h @ eta
        M = P_inv_half @ A.T @ P @ A @ P_inv_half
        factors.append(math.sqrt(max(float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]), 0.0)))
    return np.array(factors)


def _certificate(blocks, eta, P, objective, rate) -> RobustCertificate:
    identity = np.eye(P.shape[0])
    maps = [identity - h @ eta for h in blocks]
    rho = np.array([float(np.max(np.abs(np.linalg.eigvals(A)))) for A in maps])
    sigma = np.array([float(np.linalg.norm(A, 2)) for A in maps])
    contraction = _contraction(blocks, eta, P)
    p = len(blocks)
    if objective == "spectral_radius":
        statement = (
            f"e' P e shrinks by a factor of at most {rate**2:.6g} per trial (P-norm rate "
            f"{rate:.6g}) under the per-sample error map I - h eta, for every first Markov "
            f"block h in the convex hull of the {p} vertices, also when h moves inside the hull from trial to trial; "
            f"hence rho(I - h eta) <= {rate:.6g}. Not a proof of monotone ||e||_2: "
            f"max_i ||I - h_i eta||_2 = {float(np.max(sigma)):.6g}.")
    else:
        statement = (
            f"||I - h eta||_2 <= {rate:.6g} for every first Markov block h in the convex hull "
            f"of the {p} vertices: the per-sample error decreases monotonically in the 2-norm "
            f"(P = I).")
    return RobustCertificate(statement=statement, plants=p, lyapunov=_readonly(P),
                             lyapunov_condition=float(np.linalg.cond(P)),
                             contraction=_readonly(contraction), spectral_radius=_readonly(rho),
                             max_singular_value=_readonly(sigma))


# -- input checks -------------------------------------------------------------------------------

def _solver_order(solver) -> list[str]:
    installed = set(cp.installed_solvers())
    if solver is None:
        order = [name for name in SOLVERS if name in installed]
        if not order:
            raise SolverFailure("neither CLARABEL nor SCS is installed for cvxpy; hint: "
                                "pip install clarabel")
        return order
    name = str(solver).upper()
    if name not in SOLVERS:
        raise SpecError(f"solver: expected one of 'CLARABEL', 'SCS' or None, got {solver!r}")
    if name not in installed:
        raise SolverFailure(f"solver {name} is not installed for cvxpy; hint: pip install "
                            f"{name.lower()} or use solver=None")
    return [name]
