"""From a validated spec to the objects of one design: loop, actual loop, law and task signals.

This is the composition step the CLI runs after :func:`optilc.spec.load`; ``optilc validate``
stops after it, so every check that needs the built plants (channel counts, CSV lengths,
expression values) happens here, with the key path of the offending entry.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import expr, plants
from .errors import SpecError
from .ilc import Disturbances
from .laws import LearningLaw, LiftedMatrix, PreviousFeedback, PType, QFilter, ZeroPhaseLowPass
from .sim import TwoDofLoop

__all__ = ["Design", "build", "build_law", "signal_array"]


@dataclass(frozen=True, eq=False)
class Design:
    """Everything a spec describes, built.

    Attributes
    ----------
    spec : DesignSpec
    loop : TwoDofLoop
        Design model in its loop.
    actual_loop : TwoDofLoop or None
        The same loop around the spec's ``verify.actual`` plant.
    law : LearningLaw
    t : (N,) ndarray
        Sample times, ``k * dt``.
    reference : (N, ny) ndarray
    disturbances : Disturbances
    """

    spec: object
    loop: TwoDofLoop
    actual_loop: TwoDofLoop | None
    law: LearningLaw
    t: np.ndarray
    reference: np.ndarray
    disturbances: Disturbances

    @property
    def trials(self) -> int:
        return self.spec.verify.trials


def build(spec) -> Design:
    """Build plants, loop, law and signals of a validated :class:`~optilc.spec.DesignSpec`.

    Raises
    ------
    SpecError
        With the key path, for anything that only shows once the parts are built.
    """
    dt = spec.dt
    plant = plants.build(spec.plant, dt=dt, path="plant", default_domain="continuous")
    feedback = (None if spec.feedback is None else
                plants.build(spec.feedback, dt=dt, path="feedback", default_domain="discrete"))
    try:
        loop = TwoDofLoop(plant=plant, feedback=feedback, structure=spec.structure)
    except SpecError:
        raise
    except ValueError as error:
        raise SpecError(str(error), path="feedback") from None
    actual_loop = None
    if spec.verify.actual is not None:
        actual = plants.build(spec.verify.actual, dt=dt, path="verify.actual", default_domain="continuous")
        if (actual.nu, actual.ny) != (plant.nu, plant.ny):
            raise SpecError(f"expected a plant with {plant.nu} input(s) and {plant.ny} output(s) like "
                            f"the design model, got {actual.nu} and {actual.ny}", path="verify.actual")
        actual_loop = loop.with_plant(actual)
    samples = spec.task.samples
    t = dt * np.arange(samples)
    base = spec.base_dir
    reference = signal_array(spec.task.reference, t=t, channels=plant.ny, path="task.reference", base_dir=base)
    disturbance = spec.task.disturbance
    disturbances = Disturbances(
        output=None if disturbance.output is None else signal_array(
            disturbance.output, t=t, channels=plant.ny, path="task.disturbance.output", base_dir=base),
        input=None if disturbance.input is None else signal_array(
            disturbance.input, t=t, channels=plant.nu, path="task.disturbance.input", base_dir=base),
        noise_std=spec.verify.noise.output_std, seed=spec.verify.noise.seed)
    law = build_law(spec.learning, base_dir=base)
    _check_law(law, loop, samples)
    return Design(spec=spec, loop=loop, actual_loop=actual_loop, law=law, t=t, reference=reference,
                  disturbances=disturbances)


def _check_law(law: LearningLaw, loop: TwoDofLoop, samples: int) -> None:
    """Initialise the law once on the design loop, so ``validate`` catches what ``design`` would."""
    from .errors import DimensionError
    from .ilc import LearningProblem

    problem = LearningProblem(loop=loop, samples=samples)
    if problem.relative_degree >= samples:
        raise SpecError(f"expected more samples than the loop's relative degree "
                        f"{problem.relative_degree}, got {samples}", path="task.samples")
    try:
        law.init(problem)
    except DimensionError as error:
        message = str(error)
        raise (SpecError(message) if message.startswith("learning.") else
               SpecError(message, path="learning")) from None


def build_law(learning, *, base_dir: Path) -> LearningLaw:
    """The learning law a ``learning:`` section names."""
    if learning.law == "p_type":
        return PType(eta=_plain_gain(learning.eta), delay=learning.delay)
    if learning.law == "previous_feedback":
        return PreviousFeedback(gain=learning.gain, shift=learning.shift, delay=learning.delay)
    if learning.law == "q_filter":
        q = ZeroPhaseLowPass(cutoff=learning.q_filter.cutoff, order=learning.q_filter.order)
        return QFilter(q=q, gp=_plain_gain(learning.gp), gd=_plain_gain(learning.gd), delay=learning.delay)
    if learning.law == "lifted":
        if isinstance(learning.A, tuple):
            A = np.asarray(learning.A, dtype=float)
        else:
            A = _read_csv_matrix(learning.A, base_dir=base_dir, path="learning.A")
        return LiftedMatrix(A=A, delay=learning.delay)
    raise SpecError(f"unknown law {learning.law!r}", path="learning.law")


def _plain_gain(gain):
    return gain if isinstance(gain, float) else np.asarray(gain, dtype=float)


def signal_array(value, *, t: np.ndarray, channels: int, path: str, base_dir: Path) -> np.ndarray:
    """(N, channels) array of a spec signal: number, expression, CSV, or a list per channel."""
    if isinstance(value, (list, tuple)):
        if len(value) != channels:
            raise SpecError(f"expected {channels} signal(s), one per channel, got a list of {len(value)}",
                            path=path)
        columns = [_one_signal(v, t=t, path=f"{path}[{i}]", base_dir=base_dir) for i, v in enumerate(value)]
        return np.column_stack(columns)
    if channels != 1 and not isinstance(value, float):
        raise SpecError(f"expected a list of {channels} signals (one per channel), got one signal", path=path)
    return np.tile(_one_signal(value, t=t, path=path, base_dir=base_dir)[:, None], (1, channels))


def _one_signal(value, *, t: np.ndarray, path: str, base_dir: Path) -> np.ndarray:
    if isinstance(value, float):
        return np.full(t.shape, value)
    if isinstance(value, expr.Expression):
        try:
            return value.evaluate(t=t, k=np.arange(t.size, dtype=float))
        except SpecError as error:
            raise SpecError(error.message, path=path) from None
    return _read_csv_column(value, samples=t.size, base_dir=base_dir, path=path)


def _csv_path(source, *, base_dir: Path, path: str) -> Path:
    file = (base_dir / source.csv).resolve()
    if not file.is_file():
        raise SpecError(f"expected a CSV file relative to the spec, got {source.csv!r} (no such file: {file})",
                        path=f"{path}.csv")
    return file


def _read_csv_column(source, *, samples: int, base_dir: Path, path: str) -> np.ndarray:
    import csv

    file = _csv_path(source, base_dir=base_dir, path=path)
    skip = source.skip_header
    index = source.column
    if isinstance(source.column, str):
        with file.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
        header = [name.strip() for name in rows[skip]] if len(rows) > skip else []
        if source.column not in header:
            raise SpecError(f"expected one of the CSV header's columns {', '.join(header) or '(none)'}, "
                            f"got {source.column!r}", path=f"{path}.column")
        index, skip = header.index(source.column), skip + 1
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # an empty file: reported below
            table = np.loadtxt(file, delimiter=",", skiprows=skip, ndmin=2)
    except ValueError as error:
        raise SpecError(f"expected numbers in {file.name}: {error}", path=f"{path}.csv") from None
    if not 0 <= index < table.shape[1]:
        raise SpecError(f"expected a column index from 0 to {table.shape[1] - 1}, got {index}",
                        path=f"{path}.column")
    column = table[:, index]
    if column.size != samples:
        raise SpecError(f"expected {samples} values (task.samples), got {column.size} in {file.name}", path=path)
    if not np.all(np.isfinite(column)):
        raise SpecError(f"expected finite numbers, got NaN or inf in {file.name}", path=path)
    return column


def _read_csv_matrix(source, *, base_dir: Path, path: str) -> np.ndarray:
    file = _csv_path(source, base_dir=base_dir, path=path)
    try:
        matrix = np.loadtxt(file, delimiter=",", skiprows=source.skip_header, ndmin=2)
    except ValueError as error:
        raise SpecError(f"cannot read a numeric matrix from {file.name}: {error}", path=path) from None
    return matrix
