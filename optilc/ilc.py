"""The experiment: one generic trial loop for every learning law (DESIGN.md data flow).

``run(loop, law, reference=..., trials=...)`` simulates trial 0 with the initial feed-forward,
then asks the law for the next feed-forward after every trial. The law is initialised on the
*design* loop; the trials run on ``actual`` (another plant in the same loop) when given, which
is how plant-model mismatch is verified.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import DimensionError, SpecError
from .lifted import LiftedSystem, markov_parameters, relative_degree
from .sim import TrialRecord, TwoDofLoop, _as_signal

__all__ = ["Disturbances", "History", "LearningProblem", "run"]


@dataclass(frozen=True, eq=False)
class LearningProblem:
    """What the law may know: the design loop, the trial length and its lifted model.

    Attributes
    ----------
    loop : TwoDofLoop
        Design model of the loop.
    samples : int
        Trial length N.
    reference : (N, ny) ndarray or None
        The task's reference, for laws that simulate the design model themselves (Newton ILC
        builds the trial map ``u_ff -> y`` from it); None when not given.
    disturbances : Disturbances or None
        The task's repetitive disturbances (same use); None when not given.
    """

    loop: TwoDofLoop
    samples: int
    reference: np.ndarray | None = None
    disturbances: Disturbances | None = None
    _lifted: dict = field(default_factory=dict, repr=False)

    @property
    def nu(self) -> int:
        """Channels of the learned signal (the loop's ``learned_channels``: nu, or ny for a pre-filter)."""
        return self.loop.learned_channels

    @property
    def ny(self) -> int:
        return self.loop.ny

    @property
    def dt(self) -> float:
        return self.loop.dt

    @cached_property
    def _feedforward_system(self):
        return self.loop.feedforward_system()

    @cached_property
    def markov(self) -> np.ndarray:
        """(2N + order, ny, nu) Markov parameters of the design map u_ff -> y (rho -> y: T)."""
        system = self._feedforward_system
        return markov_parameters(system, 2 * self.samples + system.nstates + 1)

    @cached_property
    def relative_degree(self) -> int:
        """True delay of the design map u_ff -> y (first non-zero Markov block)."""
        return relative_degree(self.markov, order=self._feedforward_system.nstates)

    def lifted(self, delay: int | None = None) -> LiftedSystem:
        """Lifted design model over the window ``n = N - d`` for assumed delay ``d`` (cached)."""
        used = self.relative_degree if delay is None else delay
        if used not in self._lifted:
            if used >= self.samples:
                raise SpecError(f"expected a delay shorter than the trial ({self.samples} samples), "
                                f"got {used}", path="learning.delay")
            self._lifted[used] = LiftedSystem(
                markov=self.markov, samples=self.samples - used, delay=used,
                relative_degree=self.relative_degree, dt=self.dt, source="design loop u_ff -> y")
        return self._lifted[used]

    def feedback_markov(self, count: int) -> np.ndarray:
        """(count, nu, ny) Markov parameters of the feedback controller K."""
        if self.loop.feedback is None:
            raise SpecError("the loop has no feedback controller")
        return markov_parameters(self.loop.feedback.system, count)


@dataclass(frozen=True)
class Disturbances:
    """Exogenous signals of the trials.

    Attributes
    ----------
    output : (N, ny) ndarray or None
        Repetitive output disturbance v (the same every trial).
    input : (N, nu) ndarray or None
        Repetitive input disturbance d.
    noise_std : float
        Standard deviation of white measurement noise, new every trial.
    seed : int
        Seed of ``numpy.random.default_rng`` for the noise.
    output_varying_std, input_varying_std : float
        Standard deviation of non-repetitive output / input disturbances, new every trial
        (stationary first-order noise, :func:`optilc.noise.coloured_noise`), added to the
        repetitive ones. Drawn after the measurement noise of the same trial, output first.
    varying_pole : float
        AR(1) pole of those disturbances in [0, 1) (0: white).
    """

    output: np.ndarray | None = None
    input: np.ndarray | None = None
    noise_std: float = 0.0
    seed: int = 0
    output_varying_std: float = 0.0
    input_varying_std: float = 0.0
    varying_pole: float = 0.0

    def trial_signals(self, rng, samples: int, ny: int, nu: int):
        """(noise, output disturbance, input disturbance) of one trial; None where zero.

        Draw order (fixed, so seeded runs are reproducible): noise, output, input.
        """
        from .noise import coloured_noise

        noise = self.noise_std * rng.standard_normal((samples, ny)) if self.noise_std > 0 else None
        output, inputs = self.output, self.input
        if self.output_varying_std > 0:
            varying = coloured_noise(rng, samples, ny, std=self.output_varying_std, pole=self.varying_pole)
            output = varying if output is None else output + varying
        if self.input_varying_std > 0:
            varying = coloured_noise(rng, samples, nu, std=self.input_varying_std, pole=self.varying_pole)
            inputs = varying if inputs is None else inputs + varying
        return noise, output, inputs


@dataclass(frozen=True)
class History:
    """Signals of every trial, trial 0 first (before any learning).

    Attributes
    ----------
    t : (N,) ndarray
        Sample times in seconds.
    reference : (N, ny) ndarray
    trials : tuple of TrialRecord
        ``trials[k]`` is trial k; there are ``learning trials + 1`` of them.
    law : str
        Name of the learning law.
    actual : bool
        True when the trials ran on a plant other than the design model.
    params : tuple of (dict or None)
        ``params[k]``: what the law had learned for trial k beyond u_ff (e.g. ``theta`` of a
        parameterised feed-forward), from ``law.state``; None for laws without such state.
    """

    t: np.ndarray
    reference: np.ndarray
    trials: tuple[TrialRecord, ...]
    law: str
    actual: bool = False
    params: tuple = ()

    def stack(self, name: str) -> np.ndarray:
        """(trials+1, N, channels) array of one signal (``y``, ``e``, ``u_ff``, ``u_fb``, ...)."""
        return np.stack([getattr(trial, name) for trial in self.trials])

    @property
    def y(self) -> np.ndarray:
        return self.stack("y")

    @property
    def e(self) -> np.ndarray:
        return self.stack("e")

    @property
    def u_ff(self) -> np.ndarray:
        return self.stack("u_ff")

    @property
    def u_fb(self) -> np.ndarray:
        return self.stack("u_fb")

    @property
    def error_norm(self) -> np.ndarray:
        """(trials+1,) 2-norm of each trial's error vector (all samples and channels)."""
        return np.linalg.norm(self.e.reshape(len(self.trials), -1), axis=1)

    @property
    def error_rms(self) -> np.ndarray:
        """(trials+1,) root-mean-square error per trial."""
        return np.sqrt(np.mean(self.e.reshape(len(self.trials), -1) ** 2, axis=1))

    @property
    def error_max(self) -> np.ndarray:
        """(trials+1,) largest absolute error per trial."""
        return np.max(np.abs(self.e.reshape(len(self.trials), -1)), axis=1)

    @property
    def feedback_norm(self) -> np.ndarray:
        """(trials+1,) 2-norm of each trial's feedback input."""
        return np.linalg.norm(self.u_fb.reshape(len(self.trials), -1), axis=1)


def run(loop: TwoDofLoop, law, *, reference: np.ndarray, trials: int,
        actual: TwoDofLoop | None = None, disturbances: Disturbances | None = None,
        u0: np.ndarray | None = None, progress: bool = False) -> History:
    """Run ``trials`` learning trials after trial 0 and return their History.

    Parameters
    ----------
    loop : TwoDofLoop
        Design model: the law is initialised on it.
    law : LearningLaw
        Any object with ``init(problem)`` and ``update(workspace, u, e, trial=...)``.
    reference : (N,) or (N, ny) ndarray
        Desired output, sample i at time ``i * loop.dt``.
    trials : int
        Number of learning updates (the History has trials + 1 trials).
    actual : TwoDofLoop, optional
        Loop the trials run on (default the design loop).
    disturbances : Disturbances, optional
        Repetitive disturbances and seeded measurement noise.
    u0 : (N, nu) ndarray, optional
        Feed-forward of trial 0 (default zero).
    progress : bool
        Print one line per trial on stderr.

    Returns
    -------
    History
    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 0:
        raise SpecError(f"trials: expected a non-negative integer, got {trials!r}")
    reference = _as_signal(reference, None, loop.ny, "reference")
    samples = reference.shape[0]
    disturbances = disturbances or Disturbances()
    plant_loop = actual or loop
    if (plant_loop.nu, plant_loop.ny, plant_loop.learned_channels) != (loop.nu, loop.ny, loop.learned_channels) \
            or abs(plant_loop.dt - loop.dt) > 1e-12 * loop.dt:
        raise DimensionError("the actual loop must have the design loop's channels, structure and sample time")
    workspace = law.init(LearningProblem(loop=loop, samples=samples, reference=reference,
                                         disturbances=disturbances))
    channels = loop.learned_channels
    u = np.zeros((samples, channels)) if u0 is None else _as_signal(u0, samples, channels, "u0").copy()
    rng = np.random.default_rng(disturbances.seed)
    records, params = [], []
    for k in range(trials + 1):
        params.append(law.state(workspace) if hasattr(law, "state") else None)
        noise, output, inputs = disturbances.trial_signals(rng, samples, loop.ny, loop.nu)
        record = plant_loop.simulate(u, reference, output_disturbance=output, input_disturbance=inputs,
                                     noise=noise)
        records.append(record)
        if progress:
            print(f"optilc: trial {k:3d}: error norm {np.linalg.norm(record.e):.4e}", file=sys.stderr)
        if k < trials:
            u = law.update(workspace, u, record.e_measured, trial=record)
    t = loop.dt * np.arange(samples)
    return History(t=t, reference=reference, trials=tuple(records), law=law.name,
                   actual=actual is not None, params=tuple(params))
