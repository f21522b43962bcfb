"""Robust FIR learning filters for long trials, designed on a frequency grid (ILC-NOTES 3-4).

The law is ``u_{k+1} = Q (u_k + L e_k)`` (:class:`optilc.laws.fir.FirLaw`) with a non-causal FIR
learning filter and an optional zero-phase Q-filter,

    L(z) = sum_{k=-b}^{a} l_k z^{-k},        (L e)(t) = sum_k l_k e(t - k),

(taps at negative offsets look *ahead* in the error). For plants ``P_i`` of a set, taken with
the assumed delay d removed, ``P_i(e^{jw}) = sum_k h^(i)_{d+k} e^{-jwk}`` from their stored
Markov parameters (the symbol of the lifted H), the taps solve the second-order-cone program

    minimise  g   s.t.  |Q(e^{jw}) (1 - L(e^{jw}) P_i(e^{jw}))| <= g
                        for every plant i and every w of a grid on [0, pi],

one 3-dimensional cone ``||(Re r, Im r)||_2 <= g`` per plant and frequency, so the problem size
is (plants x frequencies) cones in ``b + a + 2`` variables, whatever the trial length. With a
zero-phase ``Q = T T'`` (backward-forward Butterworth) ``|Q(e^{jw})| = |T(e^{jw})|^2``, and the
program also requires ``|1 - L P_i| <= 1`` (``unfiltered_bound``): where |Q| is small the
weighted cone alone leaves L free, and the optimum then has huge taps whose finite-trial edge
effects make the iteration diverge although g is small (measured; see :func:`fir_filter`).

What is proven. ``Q (1 - L P_i)`` is the symbol of the iteration (error iteration ``I - H A``
without Q, input iteration ``Q (I - A H)`` with Q). The bound g limits the norm of every
Toeplitz section of that symbol: the trial-length-independent part of the iteration contracts
by a factor of at most g per trial, on every plant of the set. A finite trial adds edge effects at its ends
(the non-causal taps meet the window edges, and the lifted ``T T'`` is not Toeplitz), which the
*lifted check* measures exactly for windows short enough for dense matrices. The bound is
sampled: it is recomputed in numpy on the design grid and on a grid ``check_factor`` times
finer, and a fine-grid excess beyond ``GRID_TOLERANCE`` is reported.

A limitation no bound on the symbol can see: when a plant's response winds around 0 (a
non-minimum-phase zero, or an assumed delay shorter than the plant's), the finite trial has an
error direction near its end that no bounded learning filter removes quickly; the frequency bound
can be tiny while the lifted spectral radius is close to 1. :attr:`FirDesign.winding` flags it.

References
----------
.. [BT] D. A. Bristow, M. Tharayil, A. G. Alleyne, "A survey of iterative learning control",
   IEEE Control Systems Magazine 26(3) (2006) 96-114: frequency-domain convergence condition
   ``|Q (1 - L P)| < 1`` and the Q-filter's fixed point.
.. [BV] S. Boyd, L. Vandenberghe, *Convex Optimization*, Cambridge 2004, section 4.4.2:
   minimax magnitude of complex affine functions as a second-order-cone program.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from optilc.analysis.lifted_iteration import convergence
from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.laws.fir import FirLaw, fir_frequency_response, fir_matrix
from optilc.laws.q_filter import ZeroPhaseLowPass
from optilc.models.lifted import DENSE_LIMIT, LiftedSystem

__all__ = ["FirDesign", "fir_filter", "plant_frequency_response", "winding_number"]

#: Conic solvers tried, in this order, when ``solver=None``.
SOLVERS = ("CLARABEL", "SCS")

#: Options per solver. SCS's defaults (eps 1e-4) are too loose for a bound checked to 1e-6. Its
#: iterations are capped (not its time, so a design does not depend on the machine's speed): a
#: hostile model (a resonance with damping 4e-6, which CLARABEL fails on) kept SCS on 50,000
#: iterations for 90 s; an unconverged solve comes back "optimal_inaccurate" and is used only
#: when the bound holds in numpy.
SOLVER_OPTIONS = {"CLARABEL": {}, "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 3_000}}

#: Statuses whose values are looked at; "optimal_inaccurate" only if the numpy check passes.
USABLE_STATUSES = ("optimal", "optimal_inaccurate")

#: The numpy recomputation on the design grid may exceed the solver's g by at most this much.
CERTIFICATE_TOLERANCE = 1e-6

#: A fine-grid peak above the design-grid one by more than this is reported (field + warning).
GRID_TOLERANCE = 1e-3

#: Frequencies evaluated per block in the direct (non-FFT) frequency response.
_CHUNK = 256


@dataclass(frozen=True, kw_only=True, eq=False)
class FirDesign:
    """A robust FIR learning filter and its checked certificate (arrays are read-only).

    Attributes
    ----------
    taps : (T,) ndarray
        ``l_k`` for ``k = -taps_before .. taps_after`` (T = taps_before + taps_after + 1).
    offsets : (T,) int ndarray
        The offsets k of :attr:`taps`; ``(L e)(t) = sum_k l_k e(t - k)``, so negative k look
        ahead in the error.
    taps_before, taps_after : int
        Number of non-causal (look-ahead) and causal (past) taps besides ``l_0``.
    delay : int
        Assumed delay d of the plants (the law pairs ``u(t)`` with ``e(t + d)``).
    q : ZeroPhaseLowPass or None
        The Q-filter the design accounts for.
    bound : float
        g, the solver's optimal value: ``max_i max_w |Q (1 - L P_i)|`` on the design grid.
    bound_design_grid : float
        The same maximum recomputed in numpy from :attr:`taps` (``<= bound + 1e-6``, checked).
    bound_fine_grid : float
        The maximum on a uniform grid of :attr:`check_frequencies` points on [0, pi].
    plant_peaks : (p,) ndarray
        Per plant, ``max_w |Q (1 - L P_i)|`` on the fine grid.
    plant_peaks_design_grid : (p,) ndarray
        Per plant, the same on the design grid.
    frequencies : (F,) ndarray
        Design grid, rad/sample.
    check_frequencies : int
        Number of points of the fine check grid.
    grid_warning : str or None
        Set when the fine-grid peak exceeds the design-grid one by more than
        ``GRID_TOLERANCE``: the design grid is too coarse for the bound to be trusted.
    unfiltered_bound : float or None
        The constraint ``|1 - L P_i| <= unfiltered_bound`` imposed on the design grid with a
        Q-filter (None: not imposed).
    unfiltered_peak : float
        ``max_i max_w |1 - L P_i|`` on the fine grid: how much the learning step alone, before
        Q, can amplify some frequency.
    winding : tuple of (int or None)
        Per plant, the turns of ``P_i(e^{jw})`` around 0 (:func:`winding_number`); None where
        the response vanishes on the unit circle. Non-zero (a non-minimum-phase zero, or an
        assumed delay shorter than the plant's) means that on a finite trial an error component
        near the trial's end is learned very slowly or not at all, whatever the bound: the
        lifted spectral radius is then close to 1 (ILC with non-minimum-phase plants needs
        pre-actuation before the trial, which this window does not have).
    lifted : tuple of (dict or None)
        Per plant, the lifted check on its own window (``plant.samples``): ``window``,
        ``spectral_radius``, ``max_singular_value``, ``transient_peak`` and ``domain`` of
        :func:`optilc.analysis.lifted_iteration` (``I - H A``, or ``Q (I - A H)`` with a Q-filter);
        None where the window is too long for dense matrices.
    lifted_note : str
        Which lifted checks were computed and why others were not.
    plants : int
        Number of plants the certificate covers.
    solver, status : str
        Solver that produced the taps and its status. "optimal_inaccurate" is accepted only when
        the numpy recomputation confirms the bound: the taps then meet it, but may be slightly
        suboptimal (Clarabel was seen to stall at a duality gap of ~2e-5 on a Q-weighted
        program with 2048 frequencies and 3 plants).
    solve_time : float
        Wall-clock time of the successful solve (cvxpy compilation included), seconds.
    statement : str
        What is proven, in words.
    """

    taps: np.ndarray
    offsets: np.ndarray
    taps_before: int
    taps_after: int
    delay: int
    q: ZeroPhaseLowPass | None
    bound: float
    bound_design_grid: float
    bound_fine_grid: float
    plant_peaks: np.ndarray
    plant_peaks_design_grid: np.ndarray
    frequencies: np.ndarray
    check_frequencies: int
    grid_warning: str | None
    unfiltered_bound: float | None
    unfiltered_peak: float
    winding: tuple
    lifted: tuple
    lifted_note: str
    plants: int
    solver: str
    status: str
    solve_time: float
    statement: str

    @property
    def rate(self) -> float:
        """The certified per-trial contraction: the larger of the two recomputed grid maxima."""
        return max(self.bound_design_grid, self.bound_fine_grid)

    @property
    def converges(self) -> bool:
        """True when :attr:`rate` is below one."""
        return bool(self.rate < 1.0)

    def law(self, *, delay: int | None = None) -> FirLaw:
        """The :class:`~optilc.laws.fir.FirLaw` with these taps and Q (default: the design's delay)."""
        return FirLaw(taps=self.taps, taps_before=self.taps_before, q=self.q,
                      delay=self.delay if delay is None else delay)


def fir_filter(responses: Sequence[LiftedSystem] | LiftedSystem, *, taps_before: int, taps_after: int,
               frequencies: np.ndarray | int = 512, q_filter: ZeroPhaseLowPass | None = None,
               solver: str | None = None, check_factor: int = 8,
               unfiltered_bound: float | None = 1.0, lifted_limit: int = DENSE_LIMIT) -> FirDesign:
    """Design a robust FIR learning filter by a second-order-cone program on a frequency grid.

    Parameters
    ----------
    responses : sequence of LiftedSystem (or one)
        The plant set, SISO, all with the same assumed delay d. Each plant's frequency response
        is ``P_i(e^{jw}) = sum_k h_{d+k} e^{-jwk}`` over all its stored Markov parameters
        (:func:`plant_frequency_response`).
    taps_before, taps_after : int
        Non-causal (look-ahead) and causal taps besides ``l_0``: offsets
        ``k = -taps_before .. taps_after``.
    frequencies : int or (F,) array_like
        Number of uniformly spaced design frequencies on [0, pi] (both ends included), or the
        frequencies themselves in rad/sample.
    q_filter : ZeroPhaseLowPass or None
        Q-filter of the law; its magnitude ``|T(e^{jw})|^2`` weights the constraint.
    solver : {"CLARABEL", "SCS"} or None
        Conic solver; None tries CLARABEL, then SCS.
    check_factor : int
        The fine check grid has ``check_factor * (F - 1) + 1`` uniform points on [0, pi].
    unfiltered_bound : float >= 1 or None
        With a Q-filter, also require ``|1 - L P_i(e^{jw})| <= unfiltered_bound`` on the design
        grid (ignored without Q, where ``g < 1`` implies it). Where |Q| is small the weighted
        cone leaves L unconstrained, and the optimum can then have huge taps: a weighted bound of
        0.2 with ``|1 - L P| ~ 400`` out of band was measured here, whose lifted iteration on a
        300-sample window had spectral radius 2.7 (edge effects of the finite trial). The
        default 1 says the learning step alone amplifies no frequency (L = 0 meets it, so it is
        always feasible); None gives the bare weighted program.
    lifted_limit : int
        Largest window for which the dense lifted check is computed (at most
        :data:`optilc.analysis.DENSE_LIMIT` is sensible). Its cost is that of
        :func:`optilc.analysis.lifted_iteration`, dominated by the transient-peak search (up to 200
        dense products and 2-norms): about a second for a 200-sample window, minutes at 1500.

    Returns
    -------
    FirDesign

    Raises
    ------
    SpecError
        Negative tap counts, an empty plant set, plants with different delays or all-zero Markov
        parameters, frequencies outside [0, pi], a bad check_factor, unfiltered_bound (below 1),
        lifted_limit or solver name.
    DimensionError
        A MIMO plant.
    SolverFailure
        No solver returned finite taps whose bound survives the numpy recomputation.
    InfeasibleDesign
        The best bound is not below ``1 - 1e-6``: no filter of this length (with this Q) proves
        convergence on the whole set. The unfinished design is attached as ``error.design``.

    Notes
    -----
    The variables are scaled by the largest plant gain on the grid, so plants with small or
    large gains give equally well-conditioned programs. The constraint at a frequency where
    ``Q = 0`` (Butterworth at w = pi) is ``0 <= g``.
    """
    plants, delay = _check_plants(responses)
    before = _check_count(taps_before, "taps_before")
    after = _check_count(taps_after, "taps_after")
    grid = _design_grid(frequencies)
    factor = _check_count(check_factor, "check_factor", minimum=1)
    limit = _check_count(lifted_limit, "lifted_limit")
    unfiltered = _check_unfiltered(unfiltered_bound)
    if q_filter is not None and not isinstance(q_filter, ZeroPhaseLowPass):
        raise SpecError(f"expected a ZeroPhaseLowPass or None, got {type(q_filter).__name__}",
                        path="learning.q_filter")
    order = _solver_order(solver)
    fine = np.linspace(0.0, np.pi, factor * max(grid.size - 1, 1) + 1)

    responses_design = np.stack([plant_frequency_response(plant, grid) for plant in plants])
    weight = _q_magnitude(q_filter, grid)
    taps, g, used, status, solve_time = _solve(responses_design, weight, grid, before, after, order,
                                               None if q_filter is None else unfiltered)

    peaks_design = _peaks(taps, before, responses_design, weight, grid)
    responses_fine = np.stack([plant_frequency_response(plant, fine) for plant in plants])
    peaks_fine = _peaks(taps, before, responses_fine, _q_magnitude(q_filter, fine), fine)
    winding = tuple(winding_number(response) for response in responses_fine)
    unfiltered_peak = float(np.max(_peaks(taps, before, responses_fine, np.ones(fine.size), fine)))
    bound_design, bound_fine = float(peaks_design.max()), float(peaks_fine.max())
    grid_warning = None
    if bound_fine > bound_design + GRID_TOLERANCE:
        grid_warning = (f"the bound on the {fine.size}-point check grid, {bound_fine:.6g}, exceeds the "
                        f"design-grid bound {bound_design:.6g} by more than {GRID_TOLERANCE:g}: the "
                        f"{grid.size} design frequencies are too few for {before + after + 1} taps; "
                        f"use more frequencies")
        warnings.warn(grid_warning, RuntimeWarning, stacklevel=2)
    rate = max(bound_design, bound_fine)

    def design(lifted, note):
        return FirDesign(
            taps=_readonly(taps), offsets=_readonly(np.arange(-before, after + 1)), taps_before=before,
            taps_after=after, delay=delay, q=q_filter, bound=g, bound_design_grid=bound_design,
            bound_fine_grid=bound_fine, plant_peaks=_readonly(peaks_fine),
            plant_peaks_design_grid=_readonly(peaks_design), frequencies=_readonly(grid),
            check_frequencies=fine.size, grid_warning=grid_warning,
            unfiltered_bound=None if q_filter is None else unfiltered, unfiltered_peak=unfiltered_peak,
            winding=winding, lifted=lifted,
            lifted_note=note, plants=len(plants), solver=used, status=status, solve_time=solve_time,
            statement=_statement(len(plants), delay, q_filter, g, bound_design, bound_fine, grid.size,
                                 fine.size, used, status, lifted, winding))

    if not rate < 1.0 - CERTIFICATE_TOLERANCE:
        conflicts = fine[_zero_in_hull(responses_fine)]
        conflict = "" if conflicts.size == 0 else (
            f"; at {conflicts.size} check frequencies (from {conflicts[0]:.4g} to {conflicts[-1]:.4g} "
            f"rad/sample) 0 lies in the convex hull of the plants' responses (opposite signs, or a "
            f"response that vanishes), where no filter gets |1 - L P_i| < 1 for all of them: a "
            f"Q-filter must attenuate those frequencies")
        error = InfeasibleDesign(
            f"no FIR filter with {before} look-ahead and {after} past taps proves convergence on all "
            f"{len(plants)} plants: the best bound max_i max_w |Q (1 - L P_i)| is {rate:.9g}, not below 1 "
            f"by more than the solver accuracy {CERTIFICATE_TOLERANCE:g} "
            f"(worst plant {int(np.argmax(peaks_fine))}). Hints: more taps (taps_before for a "
            f"non-minimum-phase or delayed plant, taps_after for slow dynamics), a Q-filter with a "
            f"lower cutoff (learning.q_filter), or a smaller plant set{conflict}")
        error.design = design((), "not computed: the design has no convergence certificate")
        raise error
    lifted, note = _lifted_checks(plants, taps, before, q_filter, limit)
    return design(lifted, note)


def plant_frequency_response(plant: LiftedSystem, frequencies: np.ndarray) -> np.ndarray:
    """``P(e^{jw}) = sum_k h_{d+k} e^{-jwk}`` of a SISO plant for its assumed delay d, complex (F,).

    The sum runs over all stored Markov parameters, ``k = -d, -d+1, ...``: for ``d`` equal to
    the relative degree the terms with ``k < 0`` vanish; for a longer assumed delay they are the
    blocks above the diagonal of the lifted H, and belong to its symbol. On a uniform grid of
    [0, pi] (``linspace(0, pi, M+1)``) the sum is exact by folding the kernel modulo 2M and one
    real FFT; other grids are summed directly, in blocks of frequencies.
    """
    kernel = plant.markov[:, 0, 0]
    frequencies = np.asarray(frequencies, dtype=float)
    points = frequencies.size
    if points >= 2 and np.allclose(frequencies, np.linspace(0.0, np.pi, points), rtol=0, atol=1e-13):
        # e^{-j pi l k / M} has period 2M in k: fold the kernel, then w_l = 2 pi l / (2M).
        period = 2 * (points - 1)
        padded = np.zeros(-(-kernel.size // period) * period)
        padded[: kernel.size] = kernel
        response = np.fft.rfft(padded.reshape(-1, period).sum(axis=0))
    else:
        indices = np.arange(kernel.size)
        response = np.empty(points, dtype=complex)
        for start in range(0, points, _CHUNK):
            block = frequencies[start:start + _CHUNK]
            response[start:start + _CHUNK] = np.exp(-1j * np.outer(block, indices)) @ kernel
    return response * np.exp(1j * frequencies * plant.delay)


def winding_number(response: np.ndarray) -> int | None:
    """Turns of a real system's ``P(e^{jw})`` around 0 as w goes once round the unit circle.

    ``response`` is sampled on a uniform grid of [0, pi] (both ends), fine enough that the
    phase moves by less than pi between points; the lower half circle mirrors it (real Markov
    parameters). None when the response (nearly) vanishes on the grid: the winding is then
    undefined. A non-zero winding of the delay-compensated response means a zero outside the
    unit circle or an assumed delay that is not the plant's.
    """
    magnitude = np.abs(response)
    if magnitude.min() <= 1e-9 * magnitude.max():
        return None
    change = np.unwrap(np.angle(response))
    return int(round((change[-1] - change[0]) / np.pi))


# -- checks of the arguments -------------------------------------------------------------------

def _check_plants(responses) -> tuple[list[LiftedSystem], int]:
    plants = [responses] if isinstance(responses, LiftedSystem) else list(responses)
    if not plants:
        raise SpecError("expected at least one plant (a LiftedSystem) in the set, got none",
                        path="plant_set")
    for index, plant in enumerate(plants):
        if not isinstance(plant, LiftedSystem):
            raise SpecError(f"plant {index}: expected a LiftedSystem (optilc.lift or "
                            f"LearningProblem.lifted), got {type(plant).__name__}", path="plant_set")
        if (plant.ny, plant.nu) != (1, 1):
            raise DimensionError(f"plant {index}: the FIR design is SISO; expected 1 output and 1 input, "
                                 f"got {plant.ny} outputs and {plant.nu} inputs")
    delays = sorted({plant.delay for plant in plants})
    if len(delays) > 1:
        raise SpecError(f"expected one assumed delay for the whole set (one law), got delays {delays}",
                        path="learning.delay")
    delay = delays[0]
    for index, plant in enumerate(plants):
        if not np.any(plant.markov):
            raise SpecError(f"plant {index}: all {plant.markov.shape[0]} stored Markov parameters are "
                            f"zero; the plant has no effect to learn from", path="plant_set")
    return plants, delay


def _check_count(value, name: str, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        kind = "a non-negative integer" if minimum == 0 else f"an integer >= {minimum}"
        raise SpecError(f"expected {kind}, got {value!r}", path=f"learning.{name}")
    return int(value)


def _check_unfiltered(value) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value) or value < 1:
        raise SpecError(f"expected a number >= 1 (L = 0 meets |1 - L P| = 1, so the program stays "
                        f"feasible) or None, got {value!r}", path="learning.unfiltered_bound")
    return float(value)


def _design_grid(frequencies) -> np.ndarray:
    if isinstance(frequencies, (int, np.integer)) and not isinstance(frequencies, bool):
        if frequencies < 2:
            raise SpecError(f"expected at least 2 design frequencies, got {frequencies}",
                            path="learning.frequencies")
        return np.linspace(0.0, np.pi, int(frequencies))
    grid = np.asarray(frequencies, dtype=float)
    if grid.ndim != 1 or grid.size == 0:
        raise SpecError(f"expected a number of frequencies or a non-empty 1-D array, got shape "
                        f"{grid.shape}", path="learning.frequencies")
    if not np.all(np.isfinite(grid)) or grid.min() < 0 or grid.max() > np.pi + 1e-12:
        raise SpecError(f"expected frequencies in [0, pi] rad/sample, got values from {grid.min():.6g} "
                        f"to {grid.max():.6g}", path="learning.frequencies")
    return np.unique(np.clip(grid, 0.0, np.pi))


def _solver_order(solver) -> tuple[str, ...]:
    import cvxpy as cp

    installed = set(cp.installed_solvers())
    if solver is None:
        order = tuple(name for name in SOLVERS if name in installed)
        if not order:
            raise SolverFailure(f"none of the conic solvers {', '.join(SOLVERS)} is installed; "
                                f"hint: pip install clarabel")
        return order
    name = str(solver).upper()
    if name not in SOLVERS:
        raise SpecError(f"expected one of {', '.join(SOLVERS)} or None, got {solver!r}",
                        path="learning.solver")
    if name not in installed:
        raise SpecError(f"solver {name} is not installed; installed: {', '.join(sorted(installed))}",
                        path="learning.solver")
    return (name,)


# -- the program -------------------------------------------------------------------------------

def _q_magnitude(q: ZeroPhaseLowPass | None, frequencies: np.ndarray) -> np.ndarray:
    """``|Q(e^{jw})| = |T(e^{jw})|^2`` of the zero-phase filter (ones without Q)."""
    if q is None:
        return np.ones(frequencies.size)
    from scipy.signal import freqz

    b, a = q.coefficients
    _, response = freqz(b, a, worN=frequencies)
    return np.abs(response) ** 2


def _solve(responses: np.ndarray, weight: np.ndarray, frequencies: np.ndarray, before: int,
           after: int, order: tuple[str, ...], unfiltered: float | None):
    """Solve the SOCP with each solver in turn; ``(taps, g, solver, status, seconds)``."""
    import cvxpy as cp

    plants, points = responses.shape
    offsets = np.arange(-before, after + 1)
    scale = float(np.max(np.abs(responses)))
    # Residual r = Q - Q P L at (plant, frequency) rows, L = E x / scale: linear in x.
    basis = np.exp(-1j * np.outer(frequencies, offsets))                     # (F, T)
    unweighted = (responses[:, :, None] / scale * basis[None]).reshape(-1, offsets.size)
    gain = np.tile(weight, plants)[:, None] * unweighted
    constant = np.tile(weight, plants)
    x = cp.Variable(offsets.size, name="scaled_taps")
    g = cp.Variable(name="bound")
    stacked = cp.vstack([constant - gain.real @ x, -gain.imag @ x])           # (2, plants*F)
    constraints = [cp.SOC(cp.multiply(g, np.ones(constant.size)), stacked, axis=0)]
    if unfiltered is not None:
        # |1 - L P_i| <= unfiltered: where Q is small the weighted cone leaves L free, and the
        # solver may return huge taps whose finite-trial edge effects make the lifted iteration
        # diverge although the weighted bound is small.
        residual = cp.vstack([1.0 - unweighted.real @ x, -unweighted.imag @ x])
        constraints.append(cp.SOC(np.full(constant.size, float(unfiltered)), residual, axis=0))
    problem = cp.Problem(cp.Minimize(g), constraints)
    attempts = []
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
        elapsed = time.perf_counter() - start
        if status not in USABLE_STATUSES:
            attempts.append(f"{name}: {status}")
            continue
        if x.value is None or g.value is None or not np.all(np.isfinite(x.value)) or not np.isfinite(g.value):
            attempts.append(f"{name}: {status} but non-finite taps or bound")
            continue
        taps, bound = np.asarray(x.value, dtype=float) / scale, float(g.value)
        recomputed = float(np.max(np.abs(constant - gain @ x.value)))
        if recomputed > bound + CERTIFICATE_TOLERANCE:
            attempts.append(f"{name}: {status} but the bound {bound:.9g} does not hold in numpy "
                            f"({recomputed:.9g})")
            continue
        return taps, bound, name, status, elapsed
    raise SolverFailure(
        f"FIR design: no solver returned a usable result ({'; '.join(attempts)}); hint: try the other "
        f"solver (solver='SCS' or 'CLARABEL'), fewer taps, or fewer design frequencies")


def _zero_in_hull(responses: np.ndarray) -> np.ndarray:
    """(F,) bool: 0 in the closed convex hull of the plants' responses at each frequency.

    Then no complex ``z = L(e^{jw})`` puts every ``z P_i`` in the disk ``|1 - w| < 1`` (which lies
    in the open right half-plane): the points must leave an angular gap of more than pi.
    """
    magnitude = np.abs(responses)
    vanishing = np.any(magnitude <= 1e-12 * magnitude.max(), axis=0)
    angles = np.sort(np.angle(responses), axis=0)
    gaps = np.diff(np.vstack([angles, angles[:1] + 2 * np.pi]), axis=0)
    return vanishing | (gaps.max(axis=0) <= np.pi + 1e-12)


def _peaks(taps: np.ndarray, before: int, responses: np.ndarray, weight: np.ndarray,
           frequencies: np.ndarray) -> np.ndarray:
    """(p,) ``max_w |Q (1 - L P_i)|`` per plant, in numpy."""
    learning = fir_frequency_response(taps, before, frequencies)
    return np.max(np.abs(weight[None, :] * (1.0 - learning[None, :] * responses)), axis=1)


def _lifted_checks(plants, taps, before, q, limit):
    checks, skipped = [], []
    for index, plant in enumerate(plants):
        n = plant.samples
        if n > limit:
            checks.append(None)
            skipped.append(f"{index} ({n} samples)")
            continue
        A = fir_matrix(taps, before, n)
        result = convergence(plant.H, A, Q=None if q is None else q.lifted(n))
        checks.append({"window": n, "spectral_radius": result.spectral_radius,
                       "max_singular_value": result.max_singular_value,
                       "transient_peak": result.transient_peak, "domain": result.domain})
    if not skipped:
        note = "dense lifted check computed for every plant on its own window"
    else:
        note = (f"dense lifted check not computed for plant(s) {', '.join(skipped)}: windows longer "
                f"than {limit} samples are not formed as dense matrices; the frequency-grid bound is "
                f"the certificate that applies there (finite-trial edge effects not covered)")
    return tuple(checks), note


def _statement(plants, delay, q, g, bound_design, bound_fine, points, fine_points, solver, status,
               lifted, winding) -> str:
    symbol = "|1 - L P_i|" if q is None else "|Q (1 - L P_i)|"
    parts = [f"For each of the {plants} plant(s) of the set (assumed delay {delay}), {symbol} <= "
             f"{g:.6g} at the {points} design frequencies ({solver}, {status}); recomputed in numpy: "
             f"{bound_design:.6g} there and {bound_fine:.6g} on a {fine_points}-point grid of [0, pi]."]
    signal = "error" if q is None else "feed-forward input (towards its non-zero fixed point)"
    parts.append(f"The trial-length-independent (Toeplitz) part of the iteration contracts the "
                 f"{signal} by a factor of at most {max(bound_design, bound_fine):.6g} per trial on "
                 f"every plant; edge effects at the ends of a finite trial are not covered by this "
                 f"bound, and the bound is sampled in frequency.")
    winding_plants = [str(i) for i, turns in enumerate(winding) if turns != 0]
    if winding_plants:
        parts.append(f"Caution: the response of plant(s) {', '.join(winding_plants)} winds around 0 or "
                     f"vanishes on the unit circle (non-minimum-phase zero, or an assumed delay that is not "
                     f"the plant's): on a finite trial some error component near the end is learned very "
                     f"slowly or not at all, whatever this bound.")
    computed = [(i, c) for i, c in enumerate(lifted) if c is not None]
    if computed:
        worst = max(c["max_singular_value"] for _, c in computed)
        radius = max(c["spectral_radius"] for _, c in computed)
        parts.append(f"Dense lifted check on {len(computed)} plant(s): largest spectral radius "
                     f"{radius:.6g}, largest singular value {worst:.6g}.")
    return " ".join(parts)


def _readonly(array) -> np.ndarray:
    array = np.array(array)
    array.setflags(write=False)
    return array
