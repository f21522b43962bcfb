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
from dataclasses import dataclass
from typing import Callable, Sequence

import cvxpy as cp
import numpy as np

from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError

__all__ = ["RobustCertificate", "RobustGain", "SampledWorstCase", "TargetGain", "design_target",
           "eta_from_target", "robust_eta"]

OBJECTIVES = ("spectral_radius", "singular_value")
STRUCTURES = ("scalar", "diagonal", "symmetric")

#: Conic solvers tried, in this order, when ``solver=None``.
SOLVERS = ("CLARABEL", "SCS")

#: Options per solver. SCS's defaults (eps 1e-4) are too loose for a certificate checked to 1e-6.
#: The iteration cap keeps SCS's slow tail near the bisection optimum (tiny margins) to seconds;
#: an unconverged solve comes back "optimal_inaccurate" and is judged by the numpy check alone.
SOLVER_OPTIONS = {"CLARABEL": {},
                  "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 20_000, "warm_start": True}}

#: Statuses whose values are looked at; "optimal_inaccurate" only if the numpy check passes.
USABLE_STATUSES = ("optimal", "optimal_inaccurate")

#: A recomputed per-vertex contraction may exceed the reported rate by at most this much.
CERTIFICATE_TOLERANCE = 1e-6

#: Lyapunov matrices with a larger condition number are not trusted as certificates.
LYAPUNOV_CONDITION_LIMIT = 1e9

#: F counts as normal when ||F F' - F' F||_F <= NORMALITY_TOLERANCE ||F||_F^2.
NORMALITY_TOLERANCE = 1e-12

#: hhat with a larger condition number is treated as singular.
HHAT_CONDITION_LIMIT = 1e12


# -- results -----------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True, eq=False)
class RobustCertificate:
    """What :func:`robust_eta` proves about ``I - h eta``, recomputed in numpy (read-only arrays).

    Attributes
    ----------
    statement : str
        The claim in words: which bound, for which set of plants, in which norm.
    plants : int
        Number of vertices p; the claim covers their convex hull.
    lyapunov : (ny, ny) ndarray
        The Lyapunov matrix P > 0 of the proof, ``||e||_P^2 = e' P e``: ``Q^{-1}`` of the LMI
        for ``"spectral_radius"``, the identity for ``"singular_value"`` (2-norm contraction).
    lyapunov_condition : float
        Condition number of P.
    contraction : (p,) ndarray
        Per vertex, the P-norm contraction factor ::

            c_i = ||P^{1/2} (I - h_i eta) P^{-1/2}||_2
                = sqrt(lambda_max(P^{-1/2} (I - h_i eta)' P (I - h_i eta) P^{-1/2}))

        checked ``<= rate + CERTIFICATE_TOLERANCE``.
    spectral_radius : (p,) ndarray
        ``rho(I - h_i eta)`` per vertex (``<= contraction``).
    max_singular_value : (p,) ndarray
        ``||I - h_i eta||_2`` per vertex (the monotone 2-norm rate; may exceed 1 for a
        spectral-radius design).
    """

    statement: str
    plants: int
    lyapunov: np.ndarray
    lyapunov_condition: float
    contraction: np.ndarray
    spectral_radius: np.ndarray
    max_singular_value: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class RobustGain:
    """A robust per-sample learning gain from :func:`robust_eta` (read-only arrays).

    Attributes
    ----------
    eta : (nu, ny) ndarray
        The gain; the lifted law is ``A = I kron eta``.
    rate : float
        The proven bound g: ``"spectral_radius"``, the smallest bisection level g at which a
        Lyapunov certificate was found and verified, so ``c_i <= g`` for every vertex;
        ``"singular_value"``, ``max_i ||I - h_i eta||_2`` recomputed in numpy. Always < 1.
    objective : str
        ``"spectral_radius"`` or ``"singular_value"``.
    certificate : RobustCertificate
    vertices : tuple of (ny, nu) ndarray
        The plant set, as given.
    lower : float
        ``"spectral_radius"``: the largest bisection level at which no certificate was found
        (0 if none was rejected), so the LMI optimum lies in ``[lower, rate]`` up to solver
        accuracy and ``rate - lower < tolerance``. ``"singular_value"``: the solver's optimal
        value (``rate`` agrees with it to CERTIFICATE_TOLERANCE).
    tolerance : float
        Bisection width asked for.
    solver : str
        The solver that produced the certificate ("CLARABEL" or "SCS").
    status : str
        Its status for that solve ("optimal" or "optimal_inaccurate"; the latter only with a
        certificate that passed the numpy check).
    solve_time : float
        Wall-clock seconds of all solves (bisection included).
    iterations : int
        Solver iterations summed over all solves (interior-point or ADMM iterations).
    solves : int
        Number of conic solves (bisection levels times solvers tried).
    """

    eta: np.ndarray
    rate: float
    objective: str
    certificate: RobustCertificate
    vertices: tuple
    lower: float
    tolerance: float
    solver: str
    status: str
    solve_time: float
    iterations: int
    solves: int


@dataclass(frozen=True, kw_only=True, eq=False)
class SampledWorstCase:
    """Worst case of ``I - h eta`` over sampled plants ``h = (I + Delta) hhat``, ||Delta||_2 = sigma_m.

    A lower estimate of the true worst case over the ball (sampling can miss the maximiser); each
    sample is evaluated exactly. The samples are ``Delta = +sigma_m I``, ``-sigma_m I``, then
    alternately ``sigma_m U`` (U a Haar-random orthogonal matrix: the extreme points of the
    spectral-norm ball, where the convex ``||.||_2`` peaks) and ``sigma_m G / ||G||_2`` (G
    standard Gaussian), from ``numpy.random.default_rng(seed)``.

    Attributes
    ----------
    spectral_radius, max_singular_value : float
        ``max rho(I - h eta)`` and ``max ||I - h eta||_2`` over the samples.
    delta_spectral_radius, delta_max_singular_value : (n, n) ndarray
        The Delta attaining each maximum.
    samples : int
        Number of Delta evaluated (the two vertices included).
    seed : int
    """

    spectral_radius: float
    max_singular_value: float
    delta_spectral_radius: np.ndarray
    delta_max_singular_value: np.ndarray
    samples: int
    seed: int


@dataclass(frozen=True, kw_only=True, eq=False)
class TargetGain:
    """A target-dynamics gain ``eta = hhat^{-1} (I - F)`` and its robustness (read-only arrays).

    Attributes
    ----------
    eta : (n, n) ndarray
        The gain; nominally ``I - hhat eta = F``.
    F : (n, n) ndarray
        Target per-sample iteration dynamics.
    hhat : (n, n) ndarray
        Nominal first Markov block.
    sigma_m : float
        Bound on ``||Delta||_2`` for the true ``h = (I + Delta) hhat``.
    eigenvalues : (n,) complex ndarray
        Eigenvalues of F.
    normal : bool
        Whether ``F F' = F' F`` (to NORMALITY_TOLERANCE, relative).
    bound_form : str
        ``"eigenvalue"`` (normal F): ``max|lambda(F)| + sigma_m max|1 - lambda(F)|`` (5.24);
        ``"singular_value"`` (otherwise): ``||F||_2 + sigma_m ||I - F||_2``.
    bound : float
        That bound on ``||I - h eta||_2`` (hence on ``rho(I - h eta)``) for every h of the set.
    robust : bool
        ``bound < 1``: robust monotone (2-norm) convergence of the per-sample error.
    nominal_spectral_radius, nominal_max_singular_value : float
        ``rho(F)`` and ``||F||_2``.
    sampled_worst_case : SampledWorstCase
    noise_amplification : float
        ``trace(Sigma_e) / trace(W)`` of the nominal per-sample iteration under trial-to-trial
        noise of covariance W (:func:`design_target`, Notes); ``inf`` when ``rho(F) >= 1``.
    noise_covariance : (n, n) ndarray
        The W used (identity unless given).
    structure : str or None
        Family F was chosen from (:func:`design_target`); None for :func:`eta_from_target`.
    noise_weight : float or None
        Weight of the amplification in the design objective; None for :func:`eta_from_target`.
    objective_value : float or None
        ``bound + noise_weight * noise_amplification`` at the design; None if not designed.
    rate_limit : float or None
        Largest bound the design allowed.
    tradeoff : tuple of (float, float, float) or None
        ``(lambda, bound, noise_amplification)`` along ``F = lambda I`` over the allowed range,
        for a report curve; None for :func:`eta_from_target`.
    solver : str
        ``"closed form"`` (:func:`eta_from_target`) or
        ``"scipy.optimize.minimize_scalar(bounded)"`` (:func:`design_target`).
    status : str
        ``"computed"`` or the optimiser's message.
    solve_time : float
        Wall-clock seconds, sampling included.
    iterations : int
        Objective evaluations of the design search (0 for the closed form).
    """

    eta: np.ndarray
    F: np.ndarray
    hhat: np.ndarray
    sigma_m: float
    eigenvalues: np.ndarray
    normal: bool
    bound_form: str
    bound: float
    robust: bool
    nominal_spectral_radius: float
    nominal_max_singular_value: float
    sampled_worst_case: SampledWorstCase
    noise_amplification: float
    noise_covariance: np.ndarray
    structure: str | None = None
    noise_weight: float | None = None
    objective_value: float | None = None
    rate_limit: float | None = None
    tradeoff: tuple | None = None
    solver: str = "closed form"
    status: str = "computed"
    solve_time: float = 0.0
    iterations: int = 0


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


# -- target dynamics ----------------------------------------------------------------------------

def eta_from_target(hhat, F, *, sigma_m: float, samples: int = 2000, seed: int = 0,
                    W=None) -> TargetGain:
    """Gain with target per-sample dynamics F, and its robustness to ``||Delta||_2 <= sigma_m``.

    ``eta = hhat^{-1} (I - F)`` makes the nominal per-sample error map ``I - hhat eta = F``.
    With the true block ``h = (I + Delta) hhat`` (output-multiplicative error) ::

        I - h eta = F - Delta (I - F)                                            (5.22)-(5.23)
        ||I - h eta||_2 <= ||F||_2 + sigma_m ||I - F||_2

    and for normal F (symmetric, diagonal, ...), ``||F||_2 = max|lambda_i|`` and
    ``||I - F||_2 = max|1 - lambda_i|``, which is (5.24) ::

        max_i |lambda_i| + sigma_m max_i |1 - lambda_i| < 1.

    Parameters
    ----------
    hhat : (n, n) array_like
        Nominal first Markov block, square and invertible (a number is 1 x 1).
    F : (n, n) array_like or float
        Target dynamics, real; a number lambda means ``lambda I``.
    sigma_m : float
        Relative error bound, ``0 <= sigma_m < 1``.
    samples : int
        Number of Delta for the sampled worst case (at least 2: the vertices ``+-sigma_m I``).
    seed : int
        Seed of ``numpy.random.default_rng`` for the samples.
    W : (n, n) array_like, optional
        Covariance of the trial-to-trial noise for ``noise_amplification``; identity if None.

    Returns
    -------
    TargetGain

    Raises
    ------
    SpecError
        sigma_m outside [0, 1), hhat singular, non-finite or complex entries, bad samples or W.
    DimensionError
        hhat not square, F or W not n x n.

    Notes
    -----
    The eigenvalue form is a bound only for normal F and output-multiplicative error;
    otherwise the singular-value form is used (``bound_form`` says which). Counterexamples exist
    otherwise (ILC-NOTES section 4): a nilpotent F with a large off-diagonal entry has
    ``max|lambda| = 0`` but ``rho(F - Delta (I - F))`` of order ``sqrt(||F|| sigma_m)``. The
    bound is conservative; ``sampled_worst_case`` shows by how much.
    """
    start = time.perf_counter()
    hhat = _check_hhat(hhat)
    n = hhat.shape[0]
    F = _check_square(F, n, "F", allow_scalar=True)
    sigma_m = _check_sigma_m(sigma_m)
    W = _check_covariance(W, n)
    samples = _check_samples(samples)
    fields = _target_fields(hhat, F, sigma_m, samples, int(seed), W)
    return TargetGain(**fields, solve_time=time.perf_counter() - start)


def design_target(hhat, *, sigma_m: float, noise_weight: float, structure: str = "scalar", W=None,
                  rate_limit: float = 0.99, points: int = 41, samples: int = 2000,
                  seed: int = 0) -> TargetGain:
    """Choose the target dynamics F trading the robust rate bound against noise amplification.

    Minimises, over F of the given structure with ``bound(F) <= rate_limit < 1`` (5.24), ::

        J(F) = bound(F) + noise_weight * amplification(F)

        bound(F)         = max_i |lambda_i| + sigma_m max_i |1 - lambda_i|       (5.24)
        amplification(F) = sum_i wt_i 2 / (1 + lambda_i) / sum_i wt_i

    with ``wt = diag(V' W V)`` for ``F = V diag(lambda) V'`` (for ``F = lambda I`` simply
    ``2 / (1 + lambda)``), and returns ``eta = hhat^{-1} (I - F)`` as :func:`eta_from_target`.

    Parameters
    ----------
    hhat : (n, n) array_like
        Nominal first Markov block, square and invertible.
    sigma_m : float
        Relative (output-multiplicative) error bound, ``0 <= sigma_m < 1``.
    noise_weight : float
        Weight ``>= 0`` of the amplification; 0 gives the fastest robust F (``F = 0``, bound
        sigma_m). Deadbeat ``F = 0`` stays optimal up to ``noise_weight = (1 - sigma_m)/2``;
        beyond, larger weights give slower learning (larger lambda) and less amplification.
    structure : {"scalar", "diagonal", "symmetric"}
        Family of F searched; all three have the same optimum ``F = lambda* I`` (Notes).
    W : (n, n) array_like, optional
        Trial-to-trial noise covariance (symmetric PSD); identity if None.
    rate_limit : float
        Largest robust bound allowed, ``sigma_m < rate_limit < 1``. Needed because for
        ``noise_weight >= 2 (1 - sigma_m)`` the objective decreases all the way to lambda -> 1,
        where learning stops; the strict (5.24) alone has no minimiser there.
    points : int
        Number of points of the ``tradeoff`` curve (``>= 2``).
    samples, seed : int
        For the sampled worst case, as in :func:`eta_from_target`.

    Returns
    -------
    TargetGain
        With ``structure``, ``noise_weight``, ``objective_value``, ``rate_limit`` and
        ``tradeoff`` filled in.

    Raises
    ------
    SpecError
        Bad sigma_m, noise_weight, structure, rate_limit, points, W; singular hhat.
    DimensionError
        hhat not square, W not n x n.
    InfeasibleDesign
        ``rate_limit <= sigma_m``: the smallest bound of any F is sigma_m (at F = 0).
    SolverFailure
        The scalar search did not converge or its result violates the rate limit.

    Notes
    -----
    *Noise amplification (our derivation from ILC-NOTES section 5).* For the per-sample
    iteration with the nominal plant, ``u~_{k+1} = (I - eta h) u~_k - eta w_k`` and
    ``e_k = -h u~_k - w_k``, so with ``G = h eta = I - F`` the stationary covariance is
    ``Sigma_e = W + X``, ``X = F X F' + G W G'``. Scalar (or ``F = lambda I``): ``X = (1 -
    lambda)^2 W / (1 - lambda^2)``, so ``Sigma_e = 2 W / (2 - eta h) = 2 W / (1 + lambda)``
    (deadbeat lambda = 0 doubles the noise, lambda -> 1 leaves it at W). For symmetric
    ``F = V diag(lambda) V'`` the same holds per eigen-direction for the trace, giving the
    weighted mean above. This is the per-sample map only: the lifted trial's covariance also
    depends on the later Markov blocks (:func:`optilc.noise_covariance`).

    *Why a scalar F is optimal for every structure.* Both terms of the bound depend on the
    eigenvalues only through ``max_i |lambda_i|`` and ``max_i (1 - lambda_i)`` (all
    ``|lambda_i| < 1``), and the amplification is decreasing in every lambda_i. Replacing every
    lambda_i by ``lambda_max`` does not increase ``max|lambda|`` nor ``1 - lambda_min``, and does
    not increase the amplification, so ``F = lambda_max I`` is at least as good. The search is
    therefore a 1-D bounded one over ``lambda in [-(L - sigma_m)/(1 + sigma_m),
    (L - sigma_m)/(1 - sigma_m)]`` (``L = rate_limit``), on which J is convex: Brent's bounded
    method, plus the interval ends and the kink lambda = 0 as candidates. (Closed form, used only
    in the tests: ``lambda* = clip(sqrt(2 nu / (1 - sigma_m)) - 1, 0, (L - sigma_m)/(1 - sigma_m))``.)
    """
    from scipy.optimize import minimize_scalar

    start = time.perf_counter()
    hhat = _check_hhat(hhat)
    n = hhat.shape[0]
    sigma_m = _check_sigma_m(sigma_m)
    noise_weight = _check_real(noise_weight, "noise_weight")
    if noise_weight < 0:
        raise SpecError(f"noise_weight: expected a number >= 0, got {noise_weight!r}")
    structure = _check_choice(structure, STRUCTURES, "structure")
    W = _check_covariance(W, n)
    rate_limit = _check_real(rate_limit, "rate_limit")
    if not 0 < rate_limit < 1:
        raise SpecError(f"rate_limit: expected a number in (0, 1), got {rate_limit!r}")
    if rate_limit <= sigma_m:
        raise InfeasibleDesign(
            f"rate_limit = {rate_limit:g} <= sigma_m = {sigma_m:g}: the smallest robust bound of "
            f"any F is sigma_m (at F = 0, deadbeat), so no F meets the limit; raise rate_limit "
            f"or reduce the model error")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise SpecError(f"points: expected an integer >= 2, got {points!r}")
    samples = _check_samples(samples)

    lam_lo = -(rate_limit - sigma_m) / (1 + sigma_m)
    lam_hi = (rate_limit - sigma_m) / (1 - sigma_m)

    def objective(lam: float) -> float:
        return _scalar_bound(lam, sigma_m) + noise_weight * 2.0 / (1.0 + lam)

    search = minimize_scalar(objective, bounds=(lam_lo, lam_hi), method="bounded",
                             options={"xatol": 1e-12, "maxiter": 500})
    if not (search.success and math.isfinite(search.fun)):
        raise SolverFailure(f"design_target: the bounded scalar search failed ({search.message}); "
                            f"hint: check sigma_m and noise_weight")
    candidates = [float(search.x), lam_lo, lam_hi] + ([0.0] if lam_lo <= 0.0 <= lam_hi else [])
    lam = min(candidates, key=objective)
    F = lam * np.eye(n)
    fields = _target_fields(hhat, F, sigma_m, samples, int(seed), W)
    if not fields["bound"] <= rate_limit + 1e-12:
        raise SolverFailure(f"design_target: the chosen lambda = {lam:.9g} gives bound "
                            f"{fields['bound']:.9g} above rate_limit = {rate_limit:g}")
    grid = np.linspace(lam_lo, lam_hi, points)
    tradeoff = tuple((float(x), _scalar_bound(float(x), sigma_m), 2.0 / (1.0 + float(x)))
                     for x in grid)
    return TargetGain(**fields, structure=structure, noise_weight=noise_weight,
                      objective_value=fields["bound"] + noise_weight * fields["noise_amplification"],
                      rate_limit=rate_limit, tradeoff=tradeoff,
                      solver="scipy.optimize.minimize_scalar(bounded)", status=str(search.message),
                      solve_time=time.perf_counter() - start, iterations=int(search.nfev))


def _scalar_bound(lam: float, sigma_m: float) -> float:
    """(5.24) for F = lambda I: |lambda| + sigma_m |1 - lambda|."""
    return abs(lam) + sigma_m * abs(1.0 - lam)


def _target_fields(hhat, F, sigma_m, samples, seed, W) -> dict:
    n = hhat.shape[0]
    identity = np.eye(n)
    eta = np.linalg.solve(hhat, identity - F)
    eigenvalues = np.linalg.eigvals(F)
    commutator = F @ F.T - F.T @ F
    normal = bool(np.linalg.norm(commutator) <= NORMALITY_TOLERANCE * np.linalg.norm(F) ** 2)
    if normal:
        form = "eigenvalue"
        bound = float(np.max(np.abs(eigenvalues)) + sigma_m * np.max(np.abs(1.0 - eigenvalues)))
    else:
        form = "singular_value"
        bound = float(np.linalg.norm(F, 2) + sigma_m * np.linalg.norm(identity - F, 2))
    return {"eta": _readonly(eta), "F": _readonly(F), "hhat": _readonly(hhat), "sigma_m": sigma_m,
            "eigenvalues": _readonly(eigenvalues), "normal": normal, "bound_form": form,
            "bound": bound, "robust": bool(bound < 1.0),
            "nominal_spectral_radius": float(np.max(np.abs(eigenvalues))),
            "nominal_max_singular_value": float(np.linalg.norm(F, 2)),
            "sampled_worst_case": _sampled_worst_case(hhat, eta, sigma_m, samples, seed),
            "noise_amplification": _noise_amplification(F, W),
            "noise_covariance": _readonly(W)}


def _sampled_worst_case(hhat, eta, sigma_m, samples, seed) -> SampledWorstCase:
    """Exact rho and ||.||_2 of ``I - (I + Delta) hhat eta`` over seeded Delta, ||Delta||_2 = sigma_m."""
    n = hhat.shape[0]
    rng = np.random.default_rng(seed)
    deltas = np.empty((samples, n, n))
    deltas[0] = sigma_m * np.eye(n)
    deltas[1] = -sigma_m * np.eye(n)
    for k in range(2, samples):
        G = rng.standard_normal((n, n))
        if k % 2 == 0:
            # Haar orthogonal: QR of a Gaussian with the signs of R's diagonal moved into Q.
            U, R = np.linalg.qr(G)
            G = U * np.where(np.diag(R) < 0, -1.0, 1.0)
        deltas[k] = sigma_m * G / np.linalg.norm(G, 2)
    maps = np.eye(n) - (np.eye(n) + deltas) @ hhat @ eta
    rho = np.max(np.abs(np.linalg.eigvals(maps)), axis=1)
    sigma = np.linalg.norm(maps, ord=2, axis=(1, 2))
    i_rho, i_sigma = int(np.argmax(rho)), int(np.argmax(sigma))
    return SampledWorstCase(spectral_radius=float(rho[i_rho]),
                            max_singular_value=float(sigma[i_sigma]),
                            delta_spectral_radius=_readonly(deltas[i_rho]),
                            delta_max_singular_value=_readonly(deltas[i_sigma]),
                            samples=samples, seed=seed)


def _noise_amplification(F: np.ndarray, W: np.ndarray) -> float:
    """trace(Sigma_e)/trace(W) of ``e_{k+1} = F e_k + (noise)``, nominal plant (design_target Notes)."""
    n = F.shape[0]
    if np.max(np.abs(np.linalg.eigvals(F))) >= 1.0:
        return math.inf
    if np.allclose(F, F.T, rtol=0, atol=NORMALITY_TOLERANCE * max(1.0, np.linalg.norm(F))):
        lam, V = np.linalg.eigh(0.5 * (F + F.T))
        weights = np.einsum("ij,jk,ki->i", V.T, W, V)
        return float(np.sum(weights * 2.0 / (1.0 + lam)) / np.sum(weights))
    from scipy.linalg import solve_discrete_lyapunov

    G = np.eye(n) - F
    X = solve_discrete_lyapunov(F, G @ W @ G.T)
    return float(np.trace(W + X) / np.trace(W))


# -- input checks -------------------------------------------------------------------------------

def _readonly(array) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


def _as_matrix(value, name: str, *, allow_scalar: bool = True) -> np.ndarray:
    array = np.asarray(value)
    if np.iscomplexobj(array):
        raise SpecError(f"{name}: expected real entries, got a complex array")
    try:
        array = array.astype(float)
    except (TypeError, ValueError):
        raise SpecError(f"{name}: expected a real matrix, got {value!r}") from None
    if array.ndim == 0 and allow_scalar:
        array = array.reshape(1, 1)
    if array.ndim != 2:
        raise DimensionError(f"{name}: expected a 2-D (rows, columns) matrix"
                             f"{' or a number' if allow_scalar else ''}, got shape {array.shape}")
    if array.size == 0:
        raise DimensionError(f"{name}: expected a non-empty matrix, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise SpecError(f"{name}: expected finite entries, got {array.tolist()}")
    return array


def _check_vertices(vertices) -> list[np.ndarray]:
    if isinstance(vertices, np.ndarray) and vertices.ndim < 3:
        raise DimensionError(f"vertices: expected a list of (ny, nu) blocks or a (p, ny, nu) "
                             f"array, got an array of shape {vertices.shape}")
    try:
        items = list(vertices)
    except TypeError:
        raise SpecError(f"vertices: expected a list of (ny, nu) first Markov blocks, got "
                        f"{vertices!r}") from None
    if not items:
        raise SpecError("vertices: expected at least one (ny, nu) first Markov block, got an "
                        "empty list")
    blocks = [_as_matrix(h, f"vertices[{i}]") for i, h in enumerate(items)]
    for i, h in enumerate(blocks[1:], start=1):
        if h.shape != blocks[0].shape:
            raise DimensionError(f"vertices[{i}]: has shape {h.shape}; expected "
                                 f"{blocks[0].shape} like vertices[0]")
    return blocks


def _check_hhat(hhat) -> np.ndarray:
    hhat = _as_matrix(hhat, "hhat")
    if hhat.shape[0] != hhat.shape[1]:
        raise DimensionError(f"hhat: expected a square (n, n) first Markov block, got shape "
                             f"{hhat.shape}; eta = hhat^-1 (I - F) needs ny = nu")
    condition = np.linalg.cond(hhat)
    if not condition <= HHAT_CONDITION_LIMIT:
        raise SpecError(f"hhat: expected an invertible first Markov block, got a singular one "
                        f"(condition number {condition:.3g} > {HHAT_CONDITION_LIMIT:g}); check the "
                        f"delay m (a zero first block means the delay is longer)")
    return hhat


def _check_square(value, n: int, name: str, *, allow_scalar: bool) -> np.ndarray:
    array = np.asarray(value)
    if allow_scalar and array.ndim == 0:
        scalar = _as_matrix(array, name)[0, 0]
        return scalar * np.eye(n)
    array = _as_matrix(value, name, allow_scalar=False)
    if array.shape != (n, n):
        raise DimensionError(f"{name}: expected shape {(n, n)} to match hhat, got {array.shape}")
    return array


def _check_covariance(W, n: int) -> np.ndarray:
    if W is None:
        return np.eye(n)
    W = _check_square(W, n, "W", allow_scalar=True)
    scale = max(float(np.max(np.abs(W))), 1e-300)
    if not np.allclose(W, W.T, rtol=0, atol=1e-12 * scale):
        raise SpecError("W: expected a symmetric covariance matrix, got an asymmetric one")
    W = 0.5 * (W + W.T)
    eigenvalues = np.linalg.eigvalsh(W)
    if eigenvalues[0] < -1e-12 * scale or not np.trace(W) > 0:
        raise SpecError(f"W: expected a positive semi-definite covariance with positive trace, "
                        f"got eigenvalues {eigenvalues.tolist()}")
    return W


def _check_real(value, name: str) -> float:
    if isinstance(value, bool):
        raise SpecError(f"{name}: expected a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SpecError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise SpecError(f"{name}: expected a finite number, got {value!r}")
    return number


def _check_sigma_m(sigma_m) -> float:
    number = _check_real(sigma_m, "sigma_m")
    if not 0 <= number < 1:
        raise SpecError(f"sigma_m: expected a relative error bound in [0, 1), got {sigma_m!r} "
                        f"(at sigma_m >= 1 the plant's gain may vanish and no eta is robust)")
    return number


def _check_samples(samples) -> int:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise SpecError(f"samples: expected an integer >= 2 (the two vertices +-sigma_m I come "
                        f"first), got {samples!r}")
    return int(samples)


def _check_tolerance(tolerance) -> float:
    number = _check_real(tolerance, "tolerance")
    if not 0 < number < 0.5:
        raise SpecError(f"tolerance: expected a bisection width in (0, 0.5), got {tolerance!r}")
    return number


def _check_choice(value, choices: tuple[str, ...], name: str) -> str:
    if value not in choices:
        raise SpecError(f"{name}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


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
