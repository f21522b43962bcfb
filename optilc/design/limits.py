"""Size limits of a design, checked on the spec before anything is allocated (issue 15, item 3).

A spec's numbers size arrays and loops: the samples of a trial (a robot's ``duration / dt``),
the trials, the channels, the plant order, the FIR taps and frequencies, the Monte Carlo runs,
the compared laws, the drawn and gridded plants, the gain sweeps. :func:`estimate` reads those
numbers off the validated spec (nothing is built) and predicts the memory and the time the
design will take from what it allocates: the trial histories every run keeps (and the Monte
Carlo arrays), dense lifted matrices only up to :data:`~optilc.models.lifted.DENSE_LIMIT` (long
trials run without them), the FIR program's frequency-by-taps matrices. :func:`check` refuses a
spec whose estimate passes the :class:`Budget` with a :class:`~optilc.errors.SpecError` naming the
key path of the largest part, the estimate, the budget and how to raise it.

The memory budget follows from the machine: :data:`MEMORY_FRACTION` of the memory available when
the run starts (``MemAvailable`` of ``/proc/meminfo``, or ``os.sysconf``, capped by a cgroup
limit); the time budget is :data:`DEFAULT_MINUTES`. The CLI's ``--max-memory GIB`` and
``--max-time MINUTES`` replace them. The cost constants were measured on the 2-core machines
of this project (docs/spec.md, "Size limits"); the estimate is meant to be within a factor of a
few, enough to refuse a spec that would take hours or exhaust memory in well under a second.
Two limits are fixed, since the cost they bound is not memory: :data:`MAX_ORDER` states of a
plant or controller (the compiled loop step grows with its square) and :data:`MAX_CHANNELS`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from optilc.errors import SpecError
from optilc.models.lifted import DENSE_LIMIT
from optilc.spec.sizes import MAX_MARKOV, MAX_ORDER

__all__ = ["DEFAULT_MINUTES", "MAX_CHANNELS", "MAX_ORDER", "MEMORY_FRACTION", "Budget", "Estimate", "Part",
           "available_memory", "check", "estimate"]

GIB = float(2 ** 30)
#: Share of the available memory a design may plan to use (the rest: the OS, other programs).
MEMORY_FRACTION = 0.5
#: Memory budget when the machine does not say how much it has.
FALLBACK_MEMORY = 4 * GIB
#: Default time budget of one design (estimated), minutes.
DEFAULT_MINUTES = 5.0
#: Inputs or outputs of a loop (fixed: the per-channel convolutions and gains grow with ny * nu).
MAX_CHANNELS = 50

# Costs measured here (2 cores, under load; rough): a 100,000-sample SISO design with 20 trials
# peaked 250 MB above start-up and ran 15 s more than a 20,000-sample one; the 3-link arm (16,001
# samples, 3 laws x 6 trials, JIT) 220 MB and 37 s; the FIR program ~340 bytes per entry of its
# (plants x frequencies x cones, taps) matrix, and Clarabel took 3.2 s for 3 plants x 2048
# frequencies x 2 cones and 9 taps, 15 s for 10,000 frequencies, 57 s for 69 taps (so about
# rows x taps^1.25); building a design (validate) ~22 us a sample.
#: Bytes per sample, trial and channel (inputs + outputs) of the kept trial histories.
BYTES_PER_SAMPLE_TRIAL_CHANNEL = 64.0
#: Seconds per sample and trial of an LTI loop (SISO; more channels cost more).
SECONDS_PER_SAMPLE_TRIAL = 1.0e-5
#: Seconds per sample, trial and RK4 sub-step of a non-linear (ode) plant or an arm.
SECONDS_PER_SUBSTEP = 4.0e-5
#: Seconds per sample to build a design (signals on the time grid, the law's first init).
BUILD_SECONDS_PER_SAMPLE = 2.5e-5
#: Dense lifted algebra (windows up to DENSE_LIMIT): copies of an m x m matrix, and seconds per m^3.
DENSE_COPIES, DENSE_SECONDS_PER_CUBE = 16, 2.0e-8
#: The FIR program: bytes per entry of its constraint matrix, seconds per row and taps^1.25.
FIR_BYTES_PER_ENTRY, FIR_SECONDS_PER_ROW_TAP = 400.0, 1.7e-5
#: Building one more plant of a set (its loop and lifted model), seconds.
SECONDS_PER_PLANT = 0.05
# A markov plant's FIR model (measured here): a trial of 1000 samples took 2 ms at 200 states and
# 40 ms at 2000 (the sparse shift register), compiling its trial step ~3.5 s at 2000 states, its
# zeros 4.7 s at 1000 states and 48 s at 2000 (a dense generalised eigenvalue problem).
#: States of an FIR model that cost one unit of SECONDS_PER_SAMPLE_TRIAL a sample.
FIR_STATES_PER_UNIT = 500
#: Seconds per cubed state of the FIR model's zeros and poles; seconds per state to compile a run's step.
FIR_SECONDS_PER_STATE_CUBED, FIR_COMPILE_SECONDS_PER_STATE = 6.0e-9, 2.0e-3
#: Bytes per squared state of the dense matrices of the zeros' eigenvalue problem (a few copies).
FIR_BYTES_PER_STATE_SQUARED = 64.0


@dataclass(frozen=True)
class Budget:
    """How much memory (bytes) and time (seconds) a design may plan to use, and where that comes from."""

    memory: float
    seconds: float
    memory_source: str = ""
    time_source: str = ""

    @classmethod
    def of(cls, *, max_memory_gib: float | None = None, max_minutes: float | None = None) -> Budget:
        """The budget of this machine, or the one given (the CLI's ``--max-memory`` / ``--max-time``)."""
        if max_memory_gib is not None:
            memory, memory_source = float(max_memory_gib) * GIB, f"--max-memory {max_memory_gib:g}"
        else:
            available = available_memory()
            if available is None:
                memory = FALLBACK_MEMORY
                memory_source = "assumed: this machine does not say how much memory it has"
            else:
                memory = MEMORY_FRACTION * available
                memory_source = f"{MEMORY_FRACTION:.0%} of the {_size(available)} this machine has available"
        if max_minutes is not None:
            seconds, time_source = 60.0 * float(max_minutes), f"--max-time {max_minutes:g}"
        else:
            seconds, time_source = 60.0 * DEFAULT_MINUTES, "the default"
        return cls(memory=memory, seconds=seconds, memory_source=memory_source, time_source=time_source)


def available_memory() -> float | None:
    """Bytes of memory available now (``MemAvailable``, or ``os.sysconf``; a cgroup limit caps it), or None."""
    available = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                available = float(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        try:
            available = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (AttributeError, ValueError, OSError):
            return None
    try:  # a container's limit (cgroup v2)
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            used = float(Path("/sys/fs/cgroup/memory.current").read_text().strip())
            available = min(available, max(float(limit) - used, 0.0))
    except (OSError, ValueError):
        pass
    return available


@dataclass(frozen=True)
class Part:
    """One part of the estimate: the key that sizes it, what it is, its bytes and seconds, how to shrink it."""

    path: str
    what: str
    memory: float
    seconds: float
    hint: str


@dataclass(frozen=True)
class Estimate:
    """The predicted memory and time of a design, by part."""

    parts: tuple[Part, ...]

    @property
    def memory(self) -> float:
        """Bytes: the parts are held together (histories are kept for the report)."""
        return sum(part.memory for part in self.parts)

    @property
    def seconds(self) -> float:
        return sum(part.seconds for part in self.parts)

    def summary(self) -> str:
        """``"about 1.2 GiB and 3 min"``."""
        return f"about {_size(self.memory)} and {_duration(self.seconds)}"


def _size(bytes_: float) -> str:
    if bytes_ >= 1e6 * GIB:
        return f"{bytes_ / GIB:.3g} GiB"
    return f"{bytes_ / GIB:.1f} GiB" if bytes_ >= 0.1 * GIB else f"{bytes_ / 2 ** 20:.0f} MiB"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 1e6 * 3600:
        return f"{seconds / 3600:.0f} h"
    return f"{seconds / 3600:.3g} h"


# ---------------------------------------------------------------------------------------------
# Reading the sizes off the spec
# ---------------------------------------------------------------------------------------------

def _plant_shape(model, spec=None) -> tuple[int, int, int]:
    """(states, inputs, outputs) of a plant section, read off the spec (nothing is built).

    A markov plant's CSV file (inside the spec's folder) is counted, not parsed; one the estimate
    cannot read counts as the largest it may be (building the plant reports what is wrong with it).
    """
    kind = model.kind
    if kind == "transfer_function":
        return max(len(model.den), len(model.num)) - 1, 1, 1
    if kind == "state_space":
        return len(model.A), len(model.B[0]), len(model.C)
    if kind == "markov":
        count = _markov_rows(spec, model.markov) if isinstance(model.markov, str) else len(model.markov)
        return max(min(count - 1, MAX_MARKOV // model.inputs), 1) * model.inputs, model.inputs, model.outputs
    if kind == "ode":
        return len(model.states), len(model.inputs), len(model.outputs)
    if kind == "planar_manipulator":
        n = len(model.masses)
        return 2 * n, n, n
    if kind == "pid":
        return 2, 1, 1  # at most an integrator and a derivative filter
    return 0, 1, 1  # pd feedback: no states


def _markov_rows(spec, name: str) -> int:
    """Rows of numbers (at most) in a markov plant's CSV file; MAX_MARKOV when the file cannot be read here."""
    from optilc.design.input_files import InputFiles

    if spec is None:
        return MAX_MARKOV
    try:
        _, text = InputFiles.of(spec).read_text(name, path="plant.markov")
    except SpecError:
        return MAX_MARKOV
    lines = sum(1 for line in text.splitlines() if line.split("#", 1)[0].strip())
    return min(lines, MAX_MARKOV)


def _order_path(model, path: str) -> str:
    return {"transfer_function": f"{path}.den", "state_space": f"{path}.A", "ode": f"{path}.states",
            "planar_manipulator": f"{path}.masses", "markov": f"{path}.markov"}.get(model.kind, path)


def _samples(spec) -> tuple[int, str, str]:
    """(samples, key path, words) of the trial: task.samples, or a robot motion's duration / dt + 1."""
    task = spec.task
    if spec.plant.kind != "planar_manipulator" or not hasattr(task, "waypoints"):
        return int(task.samples), "task.samples", f"{task.samples} samples"
    dwell = task.dwell_times
    dwells = dwell * len(task.waypoints) if isinstance(dwell, float) else sum(dwell)
    duration = float(sum(task.move_times)) + float(dwells)
    samples = math.floor(duration / task.dt) + 1 if duration / task.dt < 1e300 else math.inf
    return samples, "task.dt", f"{_count(samples)} samples ({duration:g} s at dt = {task.dt:g} s)"


def _count(value: float) -> str:
    return f"{value:.3g}" if value >= 1e15 or not math.isfinite(value) else f"{int(value)}"


def _check_fixed(spec) -> None:
    """Plant order and channels (fixed limits), before the estimate reads them."""
    sections = [("plant", spec.plant), ("feedback", spec.feedback), ("verify.actual", spec.verify.actual)]
    sections += [(f"uncertainty.plants[{i}]", item)
                 for i, item in enumerate(getattr(spec.uncertainty, "plants", None) or ())]
    for path, model in sections:
        if model is None:
            continue
        states, inputs, outputs = _plant_shape(model, spec)
        if max(inputs, outputs) > MAX_CHANNELS:
            raise SpecError(f"expected at most {MAX_CHANNELS} inputs and outputs, got {inputs} input(s) and "
                            f"{outputs} output(s)", path=path)
        # An FIR model's states are bounded by MAX_MARKOV where it is read (its step is built sparse).
        if states > MAX_ORDER and model.kind != "markov":
            raise SpecError(f"expected a model of at most {MAX_ORDER} states (the compiled loop step grows with "
                            f"the square of the order), got {states}; give a reduced model (e.g. balanced "
                            "truncation, control.balred)", path=_order_path(model, path))


def _laws(spec) -> list[tuple[str, object]]:
    return [("learning", spec.learning)] + [(f"compare[{i}]", item) for i, item in enumerate(spec.compare or ())]


def estimate(spec) -> Estimate:
    """Predicted memory and time of designing ``spec`` (a validated DesignSpec), read off its numbers.

    Raises
    ------
    SpecError
        A plant or controller above :data:`MAX_ORDER` states or :data:`MAX_CHANNELS` channels.
    """
    _check_fixed(spec)
    samples, samples_path, samples_words = _samples(spec)
    order, nu, ny = _plant_shape(spec.plant, spec)
    fir = spec.plant.kind == "markov"
    if spec.feedback is not None:
        order += _plant_shape(spec.feedback)[0]
    channels = nu + ny
    trials = spec.verify.trials + 1
    robot = spec.plant.kind == "planar_manipulator"
    substeps = spec.task.substeps if robot else getattr(spec.plant, "substeps", 0)
    if substeps == "auto":  # chosen when built, from 1 up: the estimate counts the first candidate
        substeps = 1
    per_trial_sample = (SECONDS_PER_SUBSTEP * max(substeps, 1) * max(order / 6, 1.0) if robot or spec.plant.kind == "ode"
                        else SECONDS_PER_SAMPLE_TRIAL * max(channels / 2, 1.0)
                        * max(1.0, order / (FIR_STATES_PER_UNIT if fir else 20)))
    history_bytes = samples * trials * channels * BYTES_PER_SAMPLE_TRIAL_CHANNEL
    history_seconds = samples * trials * per_trial_sample
    uncertainty = spec.uncertainty
    drawn = 0 if uncertainty is None else uncertainty.samples + len(getattr(uncertainty, "plants", ()) or ())
    runs = 1 + (spec.verify.actual is not None) + drawn + len(spec.compare or ())
    run_words = f"{runs} run(s) of {trials} trials (trial 0 and verify.trials: {spec.verify.trials})"
    shrink = "fewer samples (a longer dt)" if robot else "fewer samples"
    parts = [Part(samples_path, f"{samples_words} x {run_words}", runs * history_bytes,
                  runs * history_seconds + samples * BUILD_SECONDS_PER_SAMPLE * (1 + len(spec.compare or ())),
                  f"{shrink}, fewer trials or fewer drawn plants")]
    if robot:
        parts.append(Part(samples_path, f"the step-halving check ({substeps} and {2 * substeps} RK4 sub-steps)",
                          3 * samples * channels * BYTES_PER_SAMPLE_TRIAL_CHANNEL, 3 * samples * per_trial_sample,
                          shrink))
    if fir:
        parts.append(_fir_part(spec.plant, order, runs))
    window = samples * max(nu, ny)
    covered = 1 + _covered_plants(uncertainty)
    dense = window <= DENSE_LIMIT
    dense_bytes = DENSE_COPIES * 8.0 * window ** 2 if dense else 0.0
    dense_seconds = DENSE_SECONDS_PER_CUBE * float(window) ** 3 if dense else 0.0
    if uncertainty is not None and covered > 1:
        parts.append(Part("uncertainty.grid" if uncertainty.kind == "interval" else "uncertainty",
                          f"{covered - 1} plant(s) the certificate covers", dense_bytes,
                          (covered - 1) * (SECONDS_PER_PLANT + dense_seconds + samples * BUILD_SECONDS_PER_SAMPLE),
                          "a coarser grid or fewer parameters"))
    for path, law in _laws(spec):
        parts.append(_law_part(path, law, window=window, plants=covered, dense=(dense_bytes, dense_seconds)))
    parts.extend(_study_parts(spec, samples=samples, window=window, ny=ny, trials=trials,
                              history=(history_bytes, history_seconds), dense=(dense_bytes, dense_seconds)))
    return Estimate(tuple(part for part in parts if part.memory > 0 or part.seconds > 0))


def _fir_part(model, states: int, runs: int) -> Part:
    """The FIR model of a markov plant: its zeros and poles (O(states^3)) and its compiled trial steps."""
    what = f"the FIR model of {states} states (its zeros, poles and compiled trial steps)"
    return Part("plant.markov", what, FIR_BYTES_PER_STATE_SQUARED * float(states) ** 2,
                FIR_SECONDS_PER_STATE_CUBED * float(states) ** 3 + runs * FIR_COMPILE_SECONDS_PER_STATE * states,
                "fewer Markov parameters")


def _covered_plants(uncertainty) -> int:
    if uncertainty is None:
        return 0
    if uncertainty.kind == "interval":
        return uncertainty.grid ** len(uncertainty.parameters)
    if uncertainty.kind == "vertices":
        return len(uncertainty.plants)
    return 2


def _law_part(path: str, law, *, window: int, plants: int, dense: tuple[float, float]) -> Part:
    """The law's synthesis and certificate: the FIR program, or dense lifted algebra of short windows."""
    if law.law == "fir":
        taps = law.taps_before + law.taps_after + 1
        rows = plants * law.frequencies * (2 if law.q_filter is not None else 1)
        fine = 8 * law.frequencies * plants * taps  # the check grid, 8 times finer
        key = "frequencies" if taps <= 64 else ("taps_after" if law.taps_after >= law.taps_before else "taps_before")
        return Part(f"{path}.{key}", f"the FIR program: {plants} plant(s) x {law.frequencies} frequencies x "
                    f"{taps} taps", FIR_BYTES_PER_ENTRY * rows * taps + 16.0 * fine,
                    FIR_SECONDS_PER_ROW_TAP * rows * taps ** 1.25 + dense[1] * plants,
                    "fewer frequencies or taps (taps_before, taps_after)")
    return Part(path, f"dense lifted algebra of a {window}-sample window on {plants} plant(s)", dense[0],
                dense[1] * plants, "fewer samples")


def _study_parts(spec, *, samples: int, window: int, ny: int, trials: int, history: tuple[float, float],
                 dense: tuple[float, float]) -> list[Part]:
    verify, parts = spec.verify, []
    runs = verify.noise.runs
    if runs:
        parts.append(Part("verify.noise.runs", f"{runs} Monte Carlo runs of {trials} trials x {samples} samples",
                          history[0] + runs * trials * samples * ny * 16.0, runs * history[1] + dense[1],
                          "fewer runs, samples or trials"))
    study = verify.delay_study
    if study is not None:
        cases = len(study.delays)
        parts.append(Part("verify.delay_study.gains", f"{cases} delay(s) x {study.gains} gains and "
                          f"{study.trials + 1} trials each", dense[0],
                          cases * (study.gains * dense[1] / 10 + (study.trials + 1) * history[1] / trials),
                          "fewer gains or delays"))
    generalisation = verify.generalisation
    if generalisation is not None:
        tasks = len(generalisation.scales or ()) + (generalisation.variables is not None)
        parts.append(Part("verify.generalisation", f"{tasks} further task(s)", 0.0,
                          tasks * samples * (BUILD_SECONDS_PER_SAMPLE + 2 * history[1] / trials), "fewer tasks"))
    return parts


# ---------------------------------------------------------------------------------------------
# The check
# ---------------------------------------------------------------------------------------------

def _whole(show, part: float, whole: float) -> str:
    return f" ({show(whole)} for the whole design)" if whole > 1.05 * part else ""


def check(spec, budget: Budget | None = None) -> Estimate:
    """Refuse ``spec`` when its :func:`estimate` passes ``budget`` (default :meth:`Budget.of` this machine).

    Returns
    -------
    Estimate
        The estimate, when it fits.

    Raises
    ------
    SpecError
        Naming the key path of the largest part, the estimate, the budget and how to go beyond it.
    """
    budget = Budget.of() if budget is None else budget
    found = estimate(spec)
    if found.memory > budget.memory:
        part = max(found.parts, key=lambda item: item.memory)
        raise SpecError(
            f"{part.what} need an estimated {_size(part.memory)} of memory{_whole(_size, part.memory, found.memory)}; "
            f"the memory budget is {_size(budget.memory)} ({budget.memory_source}). Use "
            f"{part.hint}, or raise the budget with --max-memory GIB (docs/spec.md, 'Size limits')", path=part.path)
    if found.seconds > budget.seconds:
        part = max(found.parts, key=lambda item: item.seconds)
        raise SpecError(
            f"{part.what} need an estimated {_duration(part.seconds)}{_whole(_duration, part.seconds, found.seconds)} "
            f"(costs measured on a 2-core machine); the time budget is {_duration(budget.seconds)} "
            f"({budget.time_source}). Use {part.hint}, or raise the budget with --max-time MINUTES "
            "(docs/spec.md, 'Size limits')", path=part.path)
    return found
