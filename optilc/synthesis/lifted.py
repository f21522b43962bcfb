"""Lifted learning matrices ``A`` synthesised by semidefinite programming (ILC-NOTES sections 4-5).

For a set of lifted plants ``H_1 ... H_p`` (the vertices of an uncertainty set, or samples of
it) and the learning law ``u_{k+1} = u_k + A e_k``, the trial error obeys
``e_{k+1} = (I - H_i A) e_k`` on plant ``i``. :func:`lifted_matrix` solves

    minimise    g + noise_weight * trace(A W A')
    subject to  ||I - H_i A||_2 <= g,   i = 1 .. p
                A in the chosen structure (full, causal, banded or Toeplitz),

so ``g < 1`` proves monotone decrease of ``||e||_2`` on every plant of the set, for every
initial error (ILC-NOTES section 4). Each norm bound is the linear matrix inequality

    [[g I,  M_i'],
     [M_i,  g I ]]  >= 0,         M_i = I - H_i A,

which is built symmetric term by term (cvxpy's ``>>`` constrains only the symmetric part of its
argument, so a non-symmetric block matrix would silently constrain something else).

Noise term
----------
With non-repetitive output noise ``w_k`` (independent between trials, covariance ``W``), the
input error ``u~ = u - u*`` obeys ``u~_{k+1} = (I - A H) u~_k - A w_k`` (ILC-NOTES section 5):
every trial injects the covariance ``A W A'`` into the feed-forward, and
``trace(A W A') = E ||A w_k||_2^2 = ||A W^(1/2)||_F^2`` is the expected squared size of the
input change one trial's noise causes. It is convex in ``A`` (a sum of squares), unlike the
stationary covariance ``Sigma_u``, which solves a Lyapunov equation in ``A``; it drives
``Sigma_u`` (``Sigma_u = sum_k (I - A H)^k A W A' (I - A H)'^k``) and is what a smaller gain
buys. ``W`` defaults to ``I`` (white noise of unit variance per sample and output), and then
the term is ``||A||_F^2``. Note that it grows with N: scale ``noise_weight`` accordingly.

Sizes, solvers and limits
-------------------------
Interior-point cost on these SDPs grows roughly like N^6 (Clarabel: 1 s at N = 20, 7 s at
N = 30, no answer within 300 s at N = 60); a first-order method (SCS) gets much further but
less accurately, and its iteration count depends erratically on the plants. ``solver=None``
picks CLARABEL for ``N <= CLARABEL_MAX_SAMPLES`` (20) and SCS above. Lifted sizes above
:data:`SAMPLE_LIMITS` (N = 100 for every structure) are refused unless ``max_samples`` says
otherwise: for long trials design an FIR learning filter on a frequency grid
(``optilc.synthesis.fir``), whose size does not grow with N.

Measured on this machine (2 cores, shared with other jobs; two plants ``h_k = 0.5 * 0.8^(k-1)``
and ``0.65 * 0.6^(k-1)``; ``python bench/bench_synthesis.py``): wall-clock seconds of
``Problem.solve`` (cvxpy compilation and solver), SCS iterations in brackets;
banded and toeplitz with bandwidth 5:

    ===========  ========  ===========  ============  =============  ============
    structure     N = 20     N = 40        N = 60         N = 80         N = 100
    ===========  ========  ===========  ============  =============  ============
    full            1.1     1.4 (725)    29 (5825)      86 (8225)     104 (5950)
    causal          0.3     0.6 (375)    8.5 (2125)    106 (12450)    8.3 (625)
    banded(5)       0.6     0.4 (250)    4.6 (1200)     23 (3175)      26 (2300)
    toeplitz(5)     0.6     2.1 (1425)   12 (3375)      34 (5050)      71 (6350)
    ===========  ========  ===========  ============  =============  ============

N = 20 is solved by CLARABEL (8-22 iterations, ``accuracy`` ~1e-10), N >= 40 by SCS
(``accuracy`` 3e-6 to 7e-5 up to N = 80, 5e-4 at N = 100). An SCS iteration costs 11-18 ms at
N = 100 whatever the structure: it is dominated by the eigendecomposition of each 2N x 2N LMI,
so the 11 parameters of a Toeplitz A do not make it cheaper. Other runs of the same script
(under heavier load) gave full 45 s at N = 60 and 134 s at N = 100, full 24 s but causal more
than 300 s at N = 150: the limit is the largest N at which every structure always finished
within about two minutes. The cost grows with the number of plants (one LMI each).

For a lower-triangular H and a causal A the *spectral radius* of ``I - H A`` is
``max |1 - h_m a_ii|``, linear in A, but that says little about transients (ILC-NOTES section 4);
the singular-value bound minimised here still needs the SDP.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse

from optilc.analysis.lifted_iteration import block_triangular_eigenvalues
from optilc.errors import DimensionError, SolverFailure, SpecError
from optilc.models.lifted import LiftedSystem

__all__ = ["LiftedDesign", "lifted_matrix"]

#: Structures of the learning matrix A, with what each means (block indices i = input sample,
#: j = error sample, blocks of size (nu, ny)).
STRUCTURES = {
    "full": "any A",
    "causal": "block lower triangular: A[i, j] = 0 for j > i",
    "banded": "non-causal band: A[i, j] = 0 for |i - j| > bandwidth",
    "toeplitz": "LTI filter: A[i, j] = a_{i-j} for |i - j| <= bandwidth, else 0",
}

#: Largest lifted size N * max(ny, nu) each structure accepts without ``max_samples``: the
#: largest N at which every structure always finished within about two minutes with SCS and two
#: plants (module docstring; bench/bench_synthesis.py). Toeplitz is not cheaper: SCS's iteration
#: cost is the eigendecomposition of the 2N x 2N LMIs, shared by every structure.
SAMPLE_LIMITS = {"full": 100, "causal": 100, "banded": 100, "toeplitz": 100}

#: ``solver=None`` uses CLARABEL (interior point, accurate to ~1e-8) up to this lifted size
#: and SCS (first order, ~1e-5 to 5e-4) above it: Clarabel's time grows like N^6 (1 s at
#: N = 20, 7 s at N = 30, no answer within 300 s at N = 60).
CLARABEL_MAX_SAMPLES = 20

#: Solvers accepted by name (they handle the semidefinite cone); when neither CLARABEL nor SCS
#: is installed, ``solver=None`` takes the first of these that is.
SDP_SOLVERS = ("CLARABEL", "SCS", "MOSEK", "CVXOPT", "COPT")

#: A status "optimal_inaccurate" is accepted only when the numpy-recomputed bound is within
#: this distance of the solver's g.
INACCURATE_TOLERANCE = 1e-4

#: Relative tolerance for the symmetry of a given noise covariance, and for how negative its
#: smallest eigenvalue may be (round-off) against the largest.
COVARIANCE_TOLERANCE = 1e-10


@dataclass(frozen=True, kw_only=True, eq=False)
class LiftedDesign:
    """A synthesised lifted learning matrix and its certificate (arrays are read-only).

    Attributes
    ----------
    A : (N*nu, N*ny) ndarray
        Learning matrix of ``u_{k+1} = u_k + A e_k``, exactly in the requested structure.
    bound : float
        ``max_i ||I - H_i A||_2`` recomputed in numpy for the returned A: the proven rate of
        monotone convergence of ``||e||_2`` on every plant (``< 1``: monotone).
    per_plant_max_singular_value : (p,) ndarray
        ``||I - H_i A||_2`` for each plant, numpy.
    per_plant_spectral_radius : (p,) ndarray
        ``rho(I - H_i A)`` for each plant, numpy (exact diagonal blocks when block triangular).
    noise_term : float
        ``trace(A W A')``, numpy, whatever ``noise_weight`` was (see the module docstring).
    noise_weight : float
        Weight of the noise term in the objective.
    objective : float
        ``bound + noise_weight * noise_term``.
    structure : str
        "full", "causal", "banded" or "toeplitz".
    bandwidth : int or None
        Band half-width in samples (banded, toeplitz); None otherwise.
    parameters : int
        Number of free scalar entries of A the program optimised.
    plants : int
        Number of plants the bound covers.
    block : (int, int)
        ``(nu, ny)``, the per-sample block size.
    samples : int
        N, the number of samples in the lifted window.
    solver : str
        cvxpy solver used.
    status : str
        cvxpy status: "optimal", or "optimal_inaccurate" when ``accuracy`` was small enough.
    solve_time : float
        Wall-clock seconds of ``Problem.solve`` (compilation and solver).
    iterations : int or None
        Solver iterations, as the solver reports them.
    accuracy : float
        ``|g_solver - bound|``: how far the solver's optimal g is from the bound recomputed
        in numpy (~1e-8 with CLARABEL, ~1e-4 with SCS).
    """

    A: np.ndarray
    bound: float
    per_plant_max_singular_value: np.ndarray
    per_plant_spectral_radius: np.ndarray
    noise_term: float
    noise_weight: float
    objective: float
    structure: str
    bandwidth: int | None
    parameters: int
    plants: int
    block: tuple[int, int]
    samples: int
    solver: str
    status: str
    solve_time: float
    iterations: int | None
    accuracy: float

    @property
    def monotone(self) -> bool:
        """True when the bound proves monotone convergence on every plant (bound < 1)."""
        return bool(self.bound < 1.0)

    @property
    def statement(self) -> str:
        """One sentence saying what is proven, for which plants, by which solver."""
        verdict = "monotone convergence of ||e||_2" if self.monotone else "no monotone convergence"
        return (
            f"max_i ||I - H_i A||_2 = {self.bound:.4g} over {self.plants} plant(s), N = {self.samples}: "
            f"{verdict} ({self.structure} A, {self.solver} {self.status}, accuracy {self.accuracy:.1e})"
        )


def lifted_matrix(
    plants,
    *,
    structure: str = "full",
    bandwidth: int | None = None,
    noise_weight: float = 0.0,
    noise_covariance: np.ndarray | None = None,
    solver: str | None = None,
    max_samples: int | None = None,
    block: tuple[int, int] | None = None,
    solver_options: dict | None = None,
) -> LiftedDesign:
    """Robust monotone lifted learning matrix: minimise ``max_i ||I - H_i A||_2`` (+ noise).

    Solves ``minimise g + noise_weight * trace(A W A')`` subject to ``||I - H_i A||_2 <= g``
    for every plant and ``A`` in ``structure`` (module docstring; ILC-NOTES sections 4-5).

    Parameters
    ----------
    plants : list of LiftedSystem or (N*ny, N*nu) array_like
        The lifted plants ``H_i``, all of the same shape (a single one may be given bare).
    structure : {"full", "causal", "banded", "toeplitz"}
        ``"causal"``: ``A`` block lower triangular (``u(i)`` learns from errors up to sample
        ``i`` of the lifted window, i.e. up to time ``i + d`` for delay ``d``); ``"banded"``:
        non-causal with ``|i - j| <= bandwidth``; ``"toeplitz"``: an LTI non-causal FIR filter,
        ``A[i, j] = a_{i-j}`` for ``|i - j| <= bandwidth``, ``(2 bandwidth + 1) nu ny``
        parameters.
    bandwidth : int, optional
        Band half-width in samples; required for "banded", default ``N - 1`` (every diagonal)
        for "toeplitz", not allowed for "full" and "causal". Values above ``N - 1`` are clipped.
    noise_weight : float
        Weight (>= 0) of the noise-amplification term ``trace(A W A')``.
    noise_covariance : (N*ny, N*ny) array_like, optional
        ``W``, the covariance of the non-repetitive output noise of one trial (symmetric
        positive semidefinite); default ``I``.
    solver : str, optional
        cvxpy solver with semidefinite support ("CLARABEL", "SCS", ...); default CLARABEL for
        ``N <= CLARABEL_MAX_SAMPLES``, SCS above.
    max_samples : int, optional
        Override the refused size :data:`SAMPLE_LIMITS` ``[structure]`` (at your own cost).
    block : (nu, ny), optional
        Channel counts for plants given as matrices (taken from LiftedSystem plants); default
        (1, 1), SISO.
    solver_options : dict, optional
        Passed to the solver through ``cvxpy.Problem.solve``, e.g. ``{"eps_abs": 1e-6,
        "eps_rel": 1e-6}`` for a more accurate SCS answer or ``{"time_limit_secs": 60}``.

    Returns
    -------
    LiftedDesign
        ``A``, the numpy-recomputed ``bound`` and per-plant certificate, solver provenance.

    Raises
    ------
    SpecError
        An unknown structure (the message lists them), a bad bandwidth, weight, covariance or
        solver name, or N above the structure's limit (the message says what each structure
        handles and points to the FIR design for long trials).
    DimensionError
        Plants of different shapes, non-2-D plants, or a covariance of the wrong shape.
    SolverFailure
        The solver raised, or returned a status other than optimal (optimal_inaccurate only
        when the recomputed bound is within ``INACCURATE_TOLERANCE`` of the solver's), or a
        non-finite A; the message has the status and what to try.

    Notes
    -----
    The returned ``bound`` is recomputed from the returned ``A``, so it is a valid certificate
    for that ``A`` whatever the solver's accuracy; ``accuracy`` says how far the solver's own
    g was from it. The optimum itself is only as good as the solver's tolerance (measured: SCS
    within 5e-4 up to N = 100, CLARABEL ~1e-9).

    Examples
    --------
    >>> import numpy as np, optilc
    >>> from optilc.synthesis import lifted_matrix
    >>> h = np.concatenate([[0], 0.5 * 0.8 ** np.arange(20)])
    >>> design = lifted_matrix([optilc.lift(h, 8), optilc.lift(1.5 * h, 8)])
    >>> round(design.bound, 3)            # (b - a) / (b + a) for H2 = 1.5 H1
    0.2
    """
    structure = _check_structure(structure)
    matrices, (nu, ny), samples = _plant_matrices(plants, block)
    size = samples * max(nu, ny)
    _check_size(structure, size, max_samples)
    bandwidth = _check_bandwidth(structure, bandwidth, samples)
    noise_weight = _check_weight(noise_weight)
    noise_factor = _noise_factor(noise_covariance, samples * ny)
    solver = _choose_solver(solver, size)
    options = _check_options(solver_options)

    import cvxpy as cp

    basis = _structure_basis(structure, samples, (nu, ny), bandwidth)
    rows, cols = samples * nu, samples * ny
    theta = cp.Variable(basis.shape[1], name="a")
    A = cp.reshape(basis @ theta, (rows, cols), order="F")
    g = cp.Variable(name="g")
    identity = np.eye(cols)
    constraints = []
    for H in matrices:
        M = identity - H @ A
        # [[g I, M'], [M, g I]] is symmetric term by term, so ">>" constrains exactly it.
        constraints.append(cp.bmat([[g * identity, M.T], [M, g * identity]]) >> 0)
    objective = g
    if noise_weight > 0.0:
        weighted = A if noise_factor is None else A @ noise_factor
        objective = g + noise_weight * cp.sum_squares(weighted)
    problem = cp.Problem(cp.Minimize(objective), constraints)

    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # cvxpy warns "Solution may be inaccurate"; the status is checked below instead.
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            problem.solve(solver=solver, verbose=False, **options)
    except (TypeError, ValueError) as exc:
        if not options:
            raise
        raise SpecError(f"solver_options: {solver} rejected {options!r}: {exc}") from exc
    except cp.error.SolverError as exc:
        raise SolverFailure(
            f"lifted_matrix: solver {solver} failed on N = {samples} ({exc}); "
            + _hint(solver)
        ) from exc
    solve_time = time.perf_counter() - start
    return _checked_design(
        problem, theta, g, basis, matrices, noise_factor,
        structure=structure, bandwidth=bandwidth, noise_weight=noise_weight, block=(nu, ny),
        samples=samples, solver=solver, solve_time=solve_time,
    )


def _checked_design(problem, theta, g, basis, matrices, noise_factor, *, structure, bandwidth,
                    noise_weight, block, samples, solver, solve_time) -> LiftedDesign:
    """Check the solver's answer and recompute the certificate in numpy."""
    status = problem.status
    if status not in ("optimal", "optimal_inaccurate"):
        raise SolverFailure(
            f"lifted_matrix: solver {solver} returned status {status!r} on N = {samples} "
            f"({structure} A, {len(matrices)} plant(s)); " + _hint(solver)
        )
    values = theta.value
    if values is None or g.value is None or not np.all(np.isfinite(values)) or not math.isfinite(float(g.value)):
        raise SolverFailure(
            f"lifted_matrix: solver {solver} returned status {status!r} but no finite A on "
            f"N = {samples}; " + _hint(solver)
        )
    nu, ny = block
    A = np.asarray(basis @ values).reshape((samples * nu, samples * ny), order="F")
    identity = np.eye(samples * ny)
    singular, spectral = [], []
    for H in matrices:
        M = identity - H @ A
        singular.append(float(np.linalg.norm(M, 2)))
        spectral.append(float(np.max(np.abs(block_triangular_eigenvalues(M, ny)))))
    bound = max(singular)
    accuracy = abs(float(g.value) - bound)
    if status == "optimal_inaccurate" and accuracy > INACCURATE_TOLERANCE:
        raise SolverFailure(
            f"lifted_matrix: solver {solver} returned status 'optimal_inaccurate' on N = {samples} and its "
            f"g = {float(g.value):.6g} is {accuracy:.1e} from the recomputed bound {bound:.6g} "
            f"(accepted up to {INACCURATE_TOLERANCE:g}); " + _hint(solver)
        )
    weighted = A if noise_factor is None else A @ noise_factor
    noise_term = float(np.sum(weighted**2))
    return LiftedDesign(
        A=_read_only(A), bound=bound, per_plant_max_singular_value=_read_only(np.array(singular)),
        per_plant_spectral_radius=_read_only(np.array(spectral)), noise_term=noise_term,
        noise_weight=noise_weight, objective=bound + noise_weight * noise_term,
        structure=structure, bandwidth=bandwidth, parameters=int(basis.shape[1]),
        plants=len(matrices), block=block, samples=samples, solver=solver, status=status,
        solve_time=solve_time, iterations=_iterations(problem), accuracy=accuracy,
    )


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _iterations(problem) -> int | None:
    stats = problem.solver_stats
    count = getattr(stats, "num_iters", None) if stats is not None else None
    return None if count is None else int(count)


def _hint(solver: str) -> str:
    other = "solver='SCS'" if solver != "SCS" else "solver='CLARABEL' (small N only)"
    return (
        f"try {other}, fewer samples N or fewer plants, or for long trials the FIR design "
        "(optilc.synthesis.fir, frequency grid)"
    )


# --- input checks -------------------------------------------------------------------------


def _check_structure(structure) -> str:
    if not isinstance(structure, str) or structure not in STRUCTURES:
        valid = ", ".join(f"{name!r} ({meaning})" for name, meaning in STRUCTURES.items())
        raise SpecError(f"structure: expected one of {valid}; got {structure!r}")
    return structure


def _plant_matrices(plants, block) -> tuple[list[np.ndarray], tuple[int, int], int]:
    """Dense lifted matrices, the (nu, ny) block and N, checked once here."""
    if isinstance(plants, LiftedSystem) or (isinstance(plants, np.ndarray) and plants.ndim == 2):
        plants = [plants]
    plants = list(plants)
    if not plants:
        raise SpecError("plants: expected at least one lifted plant, got an empty list")
    blocks = {(p.nu, p.ny) for p in plants if isinstance(p, LiftedSystem)}
    if block is not None:
        blocks.add(_check_block(block))
    if len(blocks) > 1:
        raise DimensionError(f"plants: expected one channel layout (nu, ny), got {sorted(blocks)}")
    nu, ny = blocks.pop() if blocks else (1, 1)
    matrices = []
    for index, plant in enumerate(plants):
        H = plant.H if isinstance(plant, LiftedSystem) else np.asarray(plant, dtype=float)
        if H.ndim != 2:
            raise DimensionError(f"plants[{index}]: expected a 2-D lifted matrix, got shape {H.shape}")
        if not np.all(np.isfinite(H)):
            raise SpecError(f"plants[{index}]: expected finite entries, got NaN or inf")
        matrices.append(H)
    shape = matrices[0].shape
    for index, H in enumerate(matrices[1:], start=1):
        if H.shape != shape:
            raise DimensionError(
                f"plants[{index}]: has shape {H.shape}; expected {shape} like plants[0]"
            )
    if shape[0] % ny or shape[1] % nu or shape[0] // ny != shape[1] // nu or shape[0] == 0:
        raise DimensionError(
            f"plants: a lifted matrix of shape {shape} does not have N*ny = N*{ny} rows and "
            f"N*nu = N*{nu} columns for one N; give block=(nu, ny) for MIMO matrices"
        )
    return matrices, (nu, ny), shape[0] // ny


def _check_block(block) -> tuple[int, int]:
    try:
        nu, ny = block
    except (TypeError, ValueError):
        raise SpecError(f"block: expected (nu, ny), two positive integers, got {block!r}") from None
    if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in (nu, ny)):
        raise SpecError(f"block: expected (nu, ny), two positive integers, got {block!r}")
    return int(nu), int(ny)


def _check_size(structure: str, size: int, max_samples) -> None:
    if max_samples is not None:
        if isinstance(max_samples, bool) or not isinstance(max_samples, (int, np.integer)) or max_samples < 1:
            raise SpecError(f"max_samples: expected a positive integer or None, got {max_samples!r}")
        limit = int(max_samples)
    else:
        limit = SAMPLE_LIMITS[structure]
    if size > limit:
        if len(set(SAMPLE_LIMITS.values())) == 1:
            handled = f"every structure up to N = {next(iter(SAMPLE_LIMITS.values()))}"
        else:
            handled = ", ".join(f"{name} up to N = {n}" for name, n in SAMPLE_LIMITS.items())
        raise SpecError(
            f"samples: the lifted design with structure {structure!r} is limited to N = {limit} "
            f"(samples x channels), got {size}. The SDP has a 2N x 2N LMI per plant (with SCS "
            f"and two plants, 8 s to 2 min at N = 100); it handles {handled}. For "
            "long trials use "
            "the FIR design (optilc.synthesis.fir, a frequency grid whose size does not grow with "
            "N), or pass max_samples to override"
        )


def _check_bandwidth(structure: str, bandwidth, samples: int) -> int | None:
    if structure in ("full", "causal"):
        if bandwidth is not None:
            raise SpecError(
                f"bandwidth: only structures 'banded' and 'toeplitz' have a bandwidth; got "
                f"bandwidth={bandwidth!r} with structure {structure!r}"
            )
        return None
    if bandwidth is None:
        if structure == "banded":
            raise SpecError("bandwidth: structure 'banded' needs a band half-width (a non-negative "
                            "integer number of samples); got None")
        return samples - 1
    if isinstance(bandwidth, bool) or not isinstance(bandwidth, (int, np.integer)) or bandwidth < 0:
        raise SpecError(f"bandwidth: expected a non-negative integer number of samples, got {bandwidth!r}")
    return min(int(bandwidth), samples - 1)


def _check_weight(noise_weight) -> float:
    try:
        weight = float(noise_weight)
    except (TypeError, ValueError):
        raise SpecError(f"noise_weight: expected a non-negative number, got {noise_weight!r}") from None
    if not (weight >= 0.0 and math.isfinite(weight)):
        raise SpecError(f"noise_weight: expected a non-negative, finite number, got {noise_weight!r}")
    return weight


def _noise_factor(noise_covariance, size: int) -> np.ndarray | None:
    """``L`` with ``L L' = W`` (so ``trace(A W A') = ||A L||_F^2``); None for ``W = I``.

    ``W = I`` is kept implicit: ``A @ eye(n)`` would give cvxpy an n^2 x n^2 coefficient matrix.
    """
    if noise_covariance is None:
        return None
    W = np.asarray(noise_covariance, dtype=float)
    if W.shape != (size, size):
        raise DimensionError(f"noise_covariance: expected shape {(size, size)} (N*ny square), got {W.shape}")
    if not np.all(np.isfinite(W)):
        raise SpecError("noise_covariance: expected finite entries, got NaN or inf")
    scale = max(float(np.max(np.abs(W))), np.finfo(float).tiny)
    if np.max(np.abs(W - W.T)) > COVARIANCE_TOLERANCE * scale:
        raise SpecError("noise_covariance: expected a symmetric matrix, got one with W != W'")
    eigenvalues, vectors = np.linalg.eigh(W)
    if eigenvalues[0] < -COVARIANCE_TOLERANCE * scale * size:
        raise SpecError(
            f"noise_covariance: expected a positive semidefinite matrix, got an eigenvalue "
            f"{eigenvalues[0]:.3g}"
        )
    return vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))


def _choose_solver(solver, size: int) -> str:
    import cvxpy as cp

    installed = set(cp.installed_solvers())
    available = [name for name in SDP_SOLVERS if name in installed]
    if solver is None:
        preferred = "CLARABEL" if size <= CLARABEL_MAX_SAMPLES else "SCS"
        if preferred in installed:
            return preferred
        if not available:
            raise SolverFailure("lifted_matrix: no installed cvxpy solver handles semidefinite "
                                "programs; install clarabel or scs")
        return available[0]
    name = str(solver).upper()
    if name not in SDP_SOLVERS:
        raise SpecError(f"solver: expected one of {', '.join(SDP_SOLVERS)} (semidefinite "
                        f"programs), got {solver!r}")
    if name not in installed:
        raise SpecError(f"solver: {name} is not installed; installed solvers that handle this "
                        f"problem: {', '.join(available) or 'none'}")
    return name


def _check_options(solver_options) -> dict:
    if solver_options is None:
        return {}
    if not isinstance(solver_options, dict) or not all(isinstance(k, str) for k in solver_options):
        raise SpecError(f"solver_options: expected a dict of option names to values, got {solver_options!r}")
    reserved = {"solver", "verbose"} & set(solver_options)
    if reserved:
        raise SpecError(f"solver_options: {sorted(reserved)} are set by lifted_matrix; use its "
                        "own arguments")
    return dict(solver_options)


# --- structure ------------------------------------------------------------------------------


def _structure_basis(structure: str, samples: int, block: tuple[int, int], bandwidth: int | None):
    """Sparse 0/1 matrix ``B`` with ``vec(A) = B a`` (column-major) for the free parameters ``a``.

    Every structure is a linear subspace of matrices, so A is exactly structured (zeros are
    not small numbers) and the program has only the free entries as variables.
    """
    nu, ny = block
    i, j = np.meshgrid(np.arange(samples), np.arange(samples), indexing="ij")
    if structure == "full":
        keep = np.ones_like(i, dtype=bool)
    elif structure == "causal":
        keep = j <= i
    else:
        keep = np.abs(i - j) <= bandwidth
    bi, bj = i[keep], j[keep]                    # allowed blocks (input sample, error sample)
    p, q = np.meshgrid(np.arange(nu), np.arange(ny), indexing="ij")
    p, q = p.ravel(), q.ravel()                  # entries inside one (nu, ny) block
    row = (bi[:, None] * nu + p[None, :]).ravel()
    col = (bj[:, None] * ny + q[None, :]).ravel()
    vec_index = col * (samples * nu) + row       # column-major position in A
    if structure == "toeplitz":
        lag = (bi - bj + bandwidth)[:, None]     # a_{-b} .. a_{b}: index 0 .. 2b
        parameter = (lag * (nu * ny) + (p * ny + q)[None, :]).ravel()
        count = (2 * bandwidth + 1) * nu * ny
    else:
        parameter = np.arange(vec_index.size)
        count = vec_index.size
    return sparse.csc_matrix(
        (np.ones(vec_index.size), (vec_index, parameter)), shape=(samples * nu * samples * ny, count)
    )
