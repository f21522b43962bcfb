"""The experiment: one generic trial loop for every learning law (DESIGN.md data flow).

``run(loop, law, reference=..., trials=...)`` simulates trial 0 with the initial feed-forward,
then asks the law for the next feed-forward after every trial. The law is initialised on the
*design* loop; the trials run on ``actual`` (another plant in the same loop) when given, which
is how plant-model mismatch is verified.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, NumericalFailure, SpecError
from optilc.simulation.disturbances import Disturbances
from optilc.simulation.loop import TrialRecord, TwoDofLoop, _as_signal
from optilc.simulation.problem import LearningProblem

__all__ = ['Disturbances', 'History', 'run']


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
    probes : tuple of tuple of TrialRecord
        ``probes[k]``: the probe experiments the law ran after trial k to make trial k+1's input
        (model-free gradient ILC measures ``G' e`` with one); empty for laws that run none.
    """

    t: np.ndarray
    reference: np.ndarray
    trials: tuple[TrialRecord, ...]
    law: str
    actual: bool = False
    params: tuple = ()
    probes: tuple = ()

    @property
    def experiments(self) -> int:
        """Every experiment run on the plant: the trials and the probe experiments."""
        return len(self.trials) + sum(len(probes) for probes in self.probes)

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


def _check_finite(record, trial: int | str, actual: bool, *, user_plant: bool = False) -> None:
    """Refuse a trial whose output, error or inputs are not finite (an unstable loop, a diverging law).

    ``trial`` is the trial's index, or the words naming another experiment ("probe 1 after trial 3").
    """
    trial = f"trial {trial}" if isinstance(trial, (int, np.integer)) else trial
    for name in ("y", "e", "u_fb"):
        values = np.asarray(getattr(record, name), dtype=float)
        if values.ndim and not np.all(np.isfinite(values)):
            sample = int(np.flatnonzero(~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1))[0])
            if user_plant:
                raise NumericalFailure(f"{trial}: the plant callable returned {_NAMES[name]} that is not finite "
                                       f"from sample {sample} on; the learning stops there")
            on = "the actual plant" if actual else "the design model"
            raise NumericalFailure(
                f"{trial} on {on}: the simulated {_NAMES[name]} is not finite from sample {sample} on "
                "(float64 overflow): the loop is unstable or the learning diverges; the design is not reported")


_NAMES = {"y": "output y", "e": "error e", "u_fb": "feedback input u_fb"}


def _user_trial(plant, u: np.ndarray, reference: np.ndarray, loop: TwoDofLoop, trial: int) -> TrialRecord:
    """One trial on a user's callable: ``y`` (and ``u_fb``) checked, ``e = r - y``."""
    result = plant(np.array(u, copy=True))
    y, u_fb = result if isinstance(result, tuple) else (result, None)
    y = _as_signal(y, reference.shape[0], loop.ny, f"trial {trial}: the plant callable's y")
    u_fb = np.zeros((reference.shape[0], loop.nu)) if u_fb is None else _as_signal(
        u_fb, reference.shape[0], loop.nu, f"trial {trial}: the plant callable's u_fb")
    error = reference - y
    return TrialRecord(y=y, e=error, e_measured=error, u_ff=np.array(u, copy=True), u_fb=u_fb)


def run(loop: TwoDofLoop, law, *, reference: np.ndarray, trials: int,
        actual=None, disturbances: Disturbances | None = None,
        u0: np.ndarray | None = None, progress: bool = False, reference_rate: np.ndarray | None = None,
        reference_acceleration: np.ndarray | None = None) -> History:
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
    actual : TwoDofLoop or callable, optional
        What the trials run on (default the design loop): another loop, or a user's own plant as
        a callable ``actual(u_ff) -> y`` for a whole trial, ``u_ff`` (N, channels) in, the
        measured ``y`` (N, ny) out (or a tuple ``(y, u_fb)`` when the callable knows its feedback
        input) — a simulator or a hardware driver in Python. The callable runs its own loop,
        disturbances and noise (``disturbances`` must then be None), ``e = r - y``, and it is given
        the law's update limited by the design loop's actuator (feed-forward structure), as
        ``optilc learn`` issues it.
    disturbances : Disturbances, optional
        Repetitive disturbances and seeded measurement noise.
    u0 : (N, nu) ndarray, optional
        Feed-forward of trial 0 (default zero).
    progress : bool
        Print one line per trial on stderr.
    reference_rate, reference_acceleration : (N, ny) ndarray, optional
        ``r'`` and ``r''``, for a loop with a PD feedback and for laws with in-trial dynamics.

    Notes
    -----
    A law with in-trial dynamics (``law.in_trial(problem)`` returns a term, see
    :mod:`optilc.simulation.loop`) starts each trial from ``law.in_trial_state(workspace)``;
    its update reads what the term recorded from ``trial.in_trial``.

    Returns
    -------
    History
    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 0:
        raise SpecError(f"trials: expected a non-negative integer, got {trials!r}")
    reference = _as_signal(reference, None, loop.ny, "reference")
    samples = reference.shape[0]
    disturbances = disturbances or Disturbances()
    user_plant = callable(actual) and not isinstance(actual, TwoDofLoop)
    plant_loop = loop if user_plant or actual is None else actual
    if (plant_loop.nu, plant_loop.ny, plant_loop.learned_channels) != (loop.nu, loop.ny, loop.learned_channels) \
            or abs(plant_loop.dt - loop.dt) > 1e-12 * loop.dt:
        raise DimensionError("the actual loop must have the design loop's channels, structure and sample time")
    problem = LearningProblem(loop=loop, samples=samples, reference=reference, disturbances=disturbances,
                              reference_rate=reference_rate, reference_acceleration=reference_acceleration)
    workspace = law.init(problem)
    in_trial = law.in_trial(problem) if hasattr(law, "in_trial") else None
    if user_plant and (disturbances.output is not None or disturbances.input is not None
                       or disturbances.varies_per_trial):
        raise SpecError("a plant given as a callable runs its own disturbances and noise: pass disturbances=None")
    if user_plant and in_trial is not None:
        raise SpecError(f"the {law.name} law has in-trial dynamics (a term inside the loop's sample loop): it cannot "
                        "run on a plant given as a callable of whole trials")
    channels = loop.learned_channels
    u = np.zeros((samples, channels)) if u0 is None else _as_signal(u0, samples, channels, "u0").copy()
    rng = np.random.default_rng(disturbances.seed)
    records, params, probes = [], [], []

    def experiment(u, k, what=None):
        noise, output, inputs = disturbances.trial_signals(rng, samples, loop.ny, loop.nu)
        if user_plant:
            if loop.actuator is not None and loop.structure == "feedforward":
                u = loop.actuator.limit_signal(u, loop.dt)  # what the machine is asked to play
            record = _user_trial(actual, u, reference, loop, k)
        else:
            record = plant_loop.simulate(
                u, reference, output_disturbance=output, input_disturbance=inputs, noise=noise,
                reference_rate=reference_rate, reference_acceleration=reference_acceleration, in_trial=in_trial,
                in_trial_state=None if in_trial is None else law.in_trial_state(workspace))
        _check_finite(record, k if what is None else what, actual is not None, user_plant=user_plant)
        return record

    for k in range(trials + 1):
        params.append(law.state(workspace) if hasattr(law, "state") else None)
        record = experiment(u, k)
        records.append(record)
        if progress:
            print(f"optilc: trial {k:3d}: error norm {np.linalg.norm(record.e):.4e}", file=sys.stderr)
        if k < trials:
            probed = []
            extra = {}
            if getattr(law, "probes", 0):
                def measure(u_probe, k=k, probed=probed):
                    probed.append(experiment(u_probe, k, f"probe experiment {len(probed) + 1} after trial {k}"))
                    return probed[-1]
                extra["measure"] = measure
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging update is refused just below
                u = law.update(workspace, u, record.e_measured, trial=record, **extra)
            if "measure" in extra:
                probes.append(tuple(probed))
            if not np.all(np.isfinite(u)):
                raise NumericalFailure(f"the {law.name} law's update after trial {k} is not finite (overflow): the "
                                       "learning diverges; a smaller gain, or a law with a convergence certificate")
    t = loop.dt * np.arange(samples)
    return History(t=t, reference=reference, trials=tuple(records), law=law.name,
                   actual=actual is not None, params=tuple(params), probes=tuple(probes))
