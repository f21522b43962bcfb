"""Assumed-delay study: how the P-type gain range depends on the delay a design assumes.

ILC-NOTES section 2. A P-type law ``u_{k+1}(t) = u_k(t) + eta e_k(t + d)`` that assumes the delay
``d`` learns through the lifted matrix ``H'`` with blocks ``H'[i, j] = h_{d + i - j}``:

- ``d = m`` (the true relative degree): H' is lower triangular with diagonal ``h_m``, the
  eigenvalues of ``I - eta H'`` are all ``1 - eta h_m`` and ``0 < eta < 2/h_m`` converges;
- ``d < m``: the diagonal of H' is zero, every eigenvalue of ``I - eta H'`` is exactly 1 and no
  gain converges. The first learnable input sample ``u(0)`` is updated from ``e(d)``, which no
  input reaches, so it ramps: ``u_k(0) = u_0(0) + k eta e_0(d)``;
- ``d > m``: ``h_m .. h_{d-1}`` lie above the diagonal, H' is not triangular and its admissible
  range must be computed from its numerical spectrum; the "optimal" gain ``1/h_d`` need not
  converge.

When the first Markov parameters are tiny (hidden by noise, the situation of [SA]), assuming the
true delay demands a huge gain ``1/h_m``, and a longer assumed delay is the practical choice:
:func:`delay_study` computes, for each assumed delay, the spectral radius and the largest
singular value of ``I - eta H'`` over a sweep of scalar gains, the admissible ranges of both
criteria, the deadbeat gain ``1/h_d`` and whether it converges, and simulates a few trials of the
loop at one gain to show the convergence or the ramp-like growth.

Dense lifted matrices are used (analysis of windows up to ``DENSE_LIMIT`` samples x channels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.lifted_iteration import EtaRange, block_triangular_eigenvalues, eta_range
from optilc.errors import SpecError
from optilc.models.lifted import DENSE_LIMIT, is_long

__all__ = ["DelayCase", "DelayStudy", "delay_study", "delay_study_of_design"]

#: A first Markov block whose norm is below this fraction of the largest counts as zero.
ZERO_BLOCK_TOLERANCE = 1e-10

#: Relative size of the seeded perturbations that probe the conditioning of the spectrum of a
#: non-triangular H' (a few hundred times the unit round-off).
PERTURBATION = 1e-13

#: Perturbed copies of H' whose spectra give the spread of the asymptotic range.
PERTURBED_COPIES = 4

#: Relative spread of the far end above which the asymptotic range is called ill-conditioned.
SPREAD_TOLERANCE = 1e-6


@dataclass(frozen=True)
class DelayCase:
    """One assumed delay of a :class:`DelayStudy`.

    Attributes
    ----------
    delay : int
        Assumed delay ``d``.
    too_short : bool
        ``d < m``: zero diagonal, every eigenvalue of ``I - eta H'`` is 1.
    triangular : bool
        H' is (block) lower triangular, i.e. ``d <= m``.
    first_markov : (ny, nu) ndarray
        ``h_d``, the diagonal block of H'.
    eigenvalues : (n*ny,) complex ndarray
        Eigenvalues of H' (exact diagonal blocks when H' is triangular).
    spectral_radius, max_singular_value : (G,) ndarray
        ``rho(I - eta H')`` and ``||I - eta H'||_2`` for every swept gain.
    eta_range_asymptotic, eta_range_monotone : EtaRange
        Gains with ``rho < 1`` and with ``||.||_2 < 1`` (:func:`optilc.eta_range`).
    asymptotic_spread : (float, float)
        Smallest and largest far end of the asymptotic range over the spectra of H', H'' and
        ``PERTURBED_COPIES`` copies of H' with seeded relative perturbations of
        ``PERTURBATION`` (round-off level). Equal ends for a triangular H' (exact diagonal);
        for a non-triangular H' the eigenvalues of the non-normal Toeplitz matrix can be very
        sensitive, and a wide spread says the asymptotic range is not to be trusted beyond it
        (the singular-value range is well conditioned). NaNs when no gain converges.
    deadbeat_gain : float or None
        ``1/h_d`` (SISO) or None when ``h_d`` is zero (too short) or the plant is MIMO.
    deadbeat_spectral_radius, deadbeat_max_singular_value : float
        Of ``I - H'/h_d`` (NaN without a deadbeat gain).
    eta_spectral_radius, eta_max_singular_value : float
        Of ``I - eta H'`` at the simulated gain.
    error_norm : (trials+1,) ndarray
        Simulated error 2-norm per trial (the whole trial), P-type at the study's ``eta``.
    predicted_error_norm : (trials+1,) ndarray
        The same from the lifted model, ``e_k = (I - eta H')^k e_0`` on the window and the
        samples ``t < d`` unchanged.
    feedforward_start : (trials+1, nu) ndarray
        ``u_ff(0)`` of every trial: it ramps by ``eta e_0(d)`` per trial when ``d < m``.
    statement : str
        One-sentence verdict for the report.
    """

    delay: int
    too_short: bool
    triangular: bool
    first_markov: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: np.ndarray
    max_singular_value: np.ndarray
    eta_range_asymptotic: EtaRange
    eta_range_monotone: EtaRange
    asymptotic_spread: tuple
    deadbeat_gain: float | None
    deadbeat_spectral_radius: float
    deadbeat_max_singular_value: float
    eta_spectral_radius: float
    eta_max_singular_value: float
    error_norm: np.ndarray
    predicted_error_norm: np.ndarray
    feedforward_start: np.ndarray
    statement: str

    @property
    def ill_conditioned(self) -> bool:
        """True when round-off-level perturbations move the asymptotic range by more than 1e-6."""
        low, high = self.asymptotic_spread
        if np.isnan(low) and np.isnan(high):
            return False
        if np.isnan(low) or np.isnan(high):
            return True
        return bool(abs(high - low) > SPREAD_TOLERANCE * max(abs(high), abs(low)))

    @property
    def deadbeat_converges(self) -> bool:
        """True when the deadbeat gain ``1/h_d`` exists and gives ``rho < 1``."""
        return bool(self.deadbeat_gain is not None and self.deadbeat_spectral_radius < 1.0)


@dataclass(frozen=True)
class DelayStudy:
    """Gain sweeps and short simulations for several assumed delays.

    Attributes
    ----------
    gains : (G,) ndarray
        Swept scalar gains.
    spacing : str
        ``"linear"`` or ``"log"``.
    eta : float
        Gain of the simulated trials (and marked in the sweep).
    relative_degree : int
        True delay ``m`` of the design map ``u_ff -> y``.
    samples : int
        Trial length N (the window of delay d has ``N - d`` samples).
    trials : int
        Learning trials simulated per assumed delay.
    cases : tuple of DelayCase
        One per assumed delay, in the order given.
    source : str
        What was lifted (the design loop's ``u_ff -> y``).
    """

    gains: np.ndarray
    spacing: str
    eta: float
    relative_degree: int
    samples: int
    trials: int
    cases: tuple
    source: str = "design loop u_ff -> y"


def delay_study(problem, *, delays, gains: int = 121, gain_range: tuple[float, float] | None = None,
                spacing: str = "linear", eta: float, trials: int = 5, reference: np.ndarray | None = None,
                disturbances=None) -> DelayStudy:
    """Sweep the scalar P-type gain for several assumed delays and simulate a few trials.

    For each assumed delay ``d`` the lifted matrix ``H'`` of the window ``n = N - d`` is built
    (:meth:`optilc.LearningProblem.lifted`), and over the gain grid

        rho(eta)   = max_i |1 - eta lambda_i(H')|        (eigenvalues of H' computed once)
        sigma(eta) = ||I - eta H'||_2                      (one SVD per gain)

    Parameters
    ----------
    problem : LearningProblem
        Design loop and trial length N.
    delays : sequence of int
        Assumed delays, each ``0 <= d < N``.
    gains : int
        Number of grid points (>= 2).
    gain_range : (low, high), optional
        Grid ends; default from 0 to 1.5 times the largest finite end of the asymptotic ranges
        and ``|eta|`` (negative side likewise).
    spacing : {"linear", "log"}
        Grid spacing; ``"log"`` needs ``0 < low < high``.
    eta : float
        Gain of the simulated trials, non-zero.
    trials : int
        Learning trials per delay (0: no simulation).
    reference : (N, ny) ndarray, optional
        Reference of the simulated trials; needed when ``trials > 0``.
    disturbances : Disturbances, optional
        Repetitive disturbances of the simulated trials (noise is ignored: the comparison with
        the lifted prediction is exact only without it).

    Returns
    -------
    DelayStudy

    Raises
    ------
    SpecError
        Bad delays, grid or gain (path ``verify.delay_study...``), a non-square plant (a scalar
        gain needs ``nu = ny``), or a window above ``DENSE_LIMIT``.
    """
    from optilc.simulation.experiment import Disturbances

    path = "verify.delay_study"
    delays = _check_delays(delays, problem.samples, path)
    if problem.nu != problem.ny:
        raise SpecError(f"a scalar gain needs as many inputs as outputs, the plant has {problem.nu} and "
                        f"{problem.ny}", path=path)
    eta = float(eta)
    if not np.isfinite(eta) or eta == 0:
        raise SpecError(f"expected a non-zero finite gain, got {eta!r}", path=f"{path}.eta")
    if isinstance(gains, bool) or not isinstance(gains, (int, np.integer)) or gains < 2:
        raise SpecError(f"expected an integer >= 2, got {gains!r}", path=f"{path}.gains")
    if spacing not in ("linear", "log"):
        raise SpecError(f"expected one of 'linear', 'log', got {spacing!r}", path=f"{path}.spacing")
    lifted = {}
    for index, d in enumerate(delays):
        system = problem.lifted(d)
        if is_long(system):
            raise SpecError(f"the delay study uses dense lifted matrices, limited to {DENSE_LIMIT} samples x "
                            f"channels; the window of delay {d} has {system.samples} samples", path="task.samples")
        lifted[d] = system
    ranges = {d: (eta_range(lifted[d], criterion="spectral_radius"), eta_range(lifted[d], criterion="singular_value"))
              for d in delays}
    grid = _grid(gains, gain_range, spacing, eta, [r for pair in ranges.values() for r in pair], path)
    disturbances = disturbances or Disturbances()
    quiet = Disturbances(output=disturbances.output, input=disturbances.input)
    cases = tuple(_case(problem, lifted[d], grid, eta, ranges[d], trials, reference, quiet) for d in delays)
    return DelayStudy(gains=grid, spacing=spacing, eta=eta, relative_degree=problem.relative_degree,
                      samples=problem.samples, trials=trials if reference is not None else 0, cases=cases)


def delay_study_of_design(built) -> DelayStudy:
    """:func:`delay_study` with the options of ``verify.delay_study`` of a built design."""
    from optilc.simulation.problem import LearningProblem

    options = built.spec.verify.delay_study
    if options is None:
        raise SpecError("the spec has no delay study", path="verify.delay_study")
    eta = options.eta
    if eta is None:
        law_eta = getattr(built.law, "eta", None)
        if built.law.name != "p_type" or np.ndim(law_eta) != 0:
            raise SpecError(f"expected a gain for the simulated trials: the design law ({built.law.name}) has no "
                            "scalar eta to take", path="verify.delay_study.eta")
        eta = float(law_eta)
    problem = LearningProblem(loop=built.loop, samples=built.t.size)
    return delay_study(problem, delays=options.delays, gains=options.gains, gain_range=options.gain_range,
                       spacing=options.spacing, eta=eta, trials=options.trials, reference=built.reference,
                       disturbances=built.disturbances)


def _check_delays(delays, samples: int, path: str) -> tuple[int, ...]:
    if isinstance(delays, (int, np.integer)) or not len(delays):
        raise SpecError(f"expected a non-empty list of delays, got {delays!r}", path=f"{path}.delays")
    out = []
    for index, d in enumerate(delays):
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise SpecError(f"expected a non-negative integer, got {d!r}", path=f"{path}.delays[{index}]")
        if d >= samples:
            raise SpecError(f"expected a delay shorter than task.samples = {samples}, got {d}",
                            path=f"{path}.delays[{index}]")
        if d in out:
            raise SpecError(f"delay {d} is listed twice", path=f"{path}.delays[{index}]")
        out.append(int(d))
    return tuple(out)


def _grid(count: int, gain_range, spacing: str, eta: float, ranges, path: str) -> np.ndarray:
    if gain_range is None:
        ends = [eta] + [end for r in ranges if not r.empty for end in (r.low, r.high)]
        low, high = 1.5 * min(0.0, *ends), 1.5 * max(0.0, *ends)
        if spacing == "log":
            if high <= 0:
                raise SpecError("a log-spaced sweep needs positive gains; give gain_range", path=f"{path}.spacing")
            low = high * 1e-4
    else:
        low, high = (float(v) for v in gain_range)
        if not low < high:
            raise SpecError(f"expected [low, high] with low < high, got {list(gain_range)}", path=f"{path}.gain_range")
        if spacing == "log" and low <= 0:
            raise SpecError(f"a log-spaced sweep needs 0 < low, got {low:g}", path=f"{path}.gain_range")
    if spacing == "log":
        return np.geomspace(low, high, count)
    return np.linspace(low, high, count)


def _deadbeat(first: np.ndarray, scale: float) -> float | None:
    if first.shape != (1, 1) or abs(first[0, 0]) <= ZERO_BLOCK_TOLERANCE * scale:
        return None
    return float(1.0 / first[0, 0])


def _case(problem, lifted, grid, eta, ranges, trials, reference, disturbances) -> DelayCase:
    H = lifted.H
    d, m = lifted.delay, lifted.relative_degree
    identity = np.eye(H.shape[0])
    eigenvalues = block_triangular_eigenvalues(H, lifted.ny)
    rho = np.max(np.abs(1.0 - grid[:, None] * eigenvalues[None, :]), axis=1)
    sigma = np.array([np.linalg.norm(identity - gain * H, 2) for gain in grid])
    scale = float(np.max(np.linalg.norm(lifted.markov.reshape(lifted.markov.shape[0], -1), axis=1)))
    deadbeat = _deadbeat(lifted.first_markov, scale)

    def measures(gain):
        M = identity - gain * H
        return (float(np.max(np.abs(block_triangular_eigenvalues(M, lifted.ny)))), float(np.linalg.norm(M, 2)))

    spread = _asymptotic_spread(H, lifted.ny, ranges[0], triangular=d <= m)
    db_rho, db_sigma = measures(deadbeat) if deadbeat is not None else (float("nan"), float("nan"))
    eta_rho, eta_sigma = measures(eta)
    error_norm, predicted, start = _simulate(problem, lifted, eta, trials, reference, disturbances)
    case = dict(delay=d, too_short=d < m, triangular=d <= m, first_markov=lifted.first_markov.copy(),
                eigenvalues=eigenvalues, spectral_radius=rho, max_singular_value=sigma,
                eta_range_asymptotic=ranges[0], eta_range_monotone=ranges[1],
                asymptotic_spread=spread, deadbeat_gain=deadbeat,
                deadbeat_spectral_radius=db_rho, deadbeat_max_singular_value=db_sigma,
                eta_spectral_radius=eta_rho, eta_max_singular_value=eta_sigma, error_norm=error_norm,
                predicted_error_norm=predicted, feedforward_start=start)
    return DelayCase(**case, statement=_statement(case, m, eta))


def _far_end(r: EtaRange) -> float:
    """The end of a gain range away from 0 (NaN when empty)."""
    if r.empty:
        return float("nan")
    return r.high if r.high != 0 else r.low


def _asymptotic_spread(H: np.ndarray, size: int, nominal: EtaRange, *, triangular: bool) -> tuple:
    """(min, max) of the asymptotic range's far end over round-off-level changes of H'."""
    from optilc.analysis.lifted_iteration import _asymptotic_range

    end = _far_end(nominal)
    if triangular:
        return (end, end)
    rng = np.random.default_rng(0)
    ends = [end, _far_end(_asymptotic_range(np.linalg.eigvals(H.T)))]
    for _ in range(PERTURBED_COPIES):
        perturbed = H * (1.0 + PERTURBATION * rng.standard_normal(H.shape))
        ends.append(_far_end(_asymptotic_range(np.linalg.eigvals(perturbed))))
    ends = np.asarray(ends)
    if np.all(np.isnan(ends)):
        return (float("nan"), float("nan"))
    if np.any(np.isnan(ends)):
        finite = ends[np.isfinite(ends)]
        return (float("nan"), float(np.max(finite))) if finite.size else (float("nan"), float("nan"))
    return (float(np.min(ends)), float(np.max(ends)))


def _simulate(problem, lifted, eta, trials, reference, disturbances):
    """Simulated and lifted-model error norms of ``trials`` P-type trials assuming ``lifted.delay``."""
    if reference is None or trials == 0:
        empty = np.zeros(0)
        return empty, empty, np.zeros((0, problem.nu))
    from optilc.laws import PType
    from optilc.simulation import experiment as ilc

    d, n = lifted.delay, lifted.samples
    history = ilc.run(problem.loop, PType(eta=eta, delay=d), reference=reference, trials=trials,
                      disturbances=disturbances)
    e0 = history.trials[0].e
    head = float(np.linalg.norm(e0[:d]))
    window = e0[d:d + n].reshape(-1)
    M = np.eye(window.size) - eta * lifted.H
    predicted = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(trials + 1):
            predicted.append(float(np.hypot(head, np.linalg.norm(window))))
            window = M @ window
    return history.error_norm, np.asarray(predicted), history.u_ff[:, 0, :]


def _range_text(r: EtaRange) -> str:
    return "none" if r.empty else f"({r.low:.4g}, {r.high:.4g})"


def _statement(case: dict, m: int, eta: float) -> str:
    d = case["delay"]
    asym, mono = case["eta_range_asymptotic"], case["eta_range_monotone"]
    if case["too_short"]:
        text = (f"assumed delay {d} < relative degree {m}: H' has a zero diagonal, every eigenvalue of I - eta H' "
                "is exactly 1 and no gain converges")
        norms = case["error_norm"]
        if norms.size > 1:
            ramp = np.diff(case["feedforward_start"][:, 0])
            low = int(np.argmin(norms))
            course = (f"went from {norms[0]:.4g} down to {norms[low]:.4g} (trial {low}) and back up to "
                      f"{norms[-1]:.4g} (trial {norms.size - 1})" if 0 < low < norms.size - 1 else
                      f"went from {norms[0]:.4g} to {norms[-1]:.4g} in {norms.size - 1} trials")
            text += f"; at eta = {eta:.4g} the error 2-norm {course} while u_ff(0) ramps by {ramp[-1]:.4g} per trial"
        return text
    above = f"h_{m} lies" if d - 1 == m else f"h_{m} .. h_{d - 1} lie"
    structure = ("H' is triangular (the true delay)" if case["triangular"] else
                 f"H' is not triangular ({above} above its diagonal)")
    text = (f"assumed delay {d}: {structure}; rho < 1 for eta in {_range_text(asym)}, ||.||_2 < 1 for eta in "
            f"{_range_text(mono)}")
    low, high = case["asymptotic_spread"]
    if not case["triangular"] and not (np.isnan(low) and np.isnan(high)) and not (
            np.isfinite(low) and abs(high - low) <= SPREAD_TOLERANCE * max(abs(high), abs(low))):
        text += (f" (its spectrum is ill-conditioned: round-off-level changes of H' move the far end between "
                 f"{low:.4g} and {high:.4g}; trust the singular-value range)")
    if case["deadbeat_gain"] is not None:
        verdict = "converges" if case["deadbeat_spectral_radius"] < 1 else "diverges"
        text += (f"; the deadbeat gain 1/h_{d} = {case['deadbeat_gain']:.4g} {verdict} (rho "
                 f"{case['deadbeat_spectral_radius']:.4g}, ||.||_2 {case['deadbeat_max_singular_value']:.4g})")
    return text
