"""The built design: everything a spec describes, as objects (the result of :func:`optilc.design.build`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.laws import LearningLaw
from optilc.simulation.experiment import Disturbances
from optilc.simulation.loop import TwoDofLoop

__all__ = ["Design"]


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
    plant_set : PlantSet or None
        The uncertainty set (``uncertainty`` section): covered and drawn plants in the loop.
    synthesis : object or None
        The convex program's result that produced the law (RobustGain, TargetGain,
        LiftedDesign, FirDesign), with its own certificate, solver and timing.
    reference_rate, reference_acceleration : (N, ny) ndarray or None
        ``r'`` and ``r''`` of a joint motion (robot designs; None otherwise).
    trajectory : JointTrajectory or None
        The robot motion (waypoints, move and dwell times) the reference samples.
    files : InputFiles or None
        The folders the spec's files were read from (the spec's own and those the user allowed).
    """

    spec: object
    loop: TwoDofLoop
    actual_loop: TwoDofLoop | None
    law: LearningLaw
    t: np.ndarray
    reference: np.ndarray
    disturbances: Disturbances
    plant_set: object | None = None
    synthesis: object | None = None
    reference_rate: np.ndarray | None = None
    reference_acceleration: np.ndarray | None = None
    trajectory: object | None = None
    files: object | None = None

    def __post_init__(self):
        _check_units(self.spec, self.loop)

    @property
    def trials(self) -> int:
        return self.spec.verify.trials

    @property
    def samples(self) -> int:
        return self.t.size

    def task_signals(self) -> dict:
        """The keyword arguments of :func:`optilc.simulation.run` that describe the task."""
        return {"reference": self.reference, "disturbances": self.disturbances,
                "reference_rate": self.reference_rate, "reference_acceleration": self.reference_acceleration}

    def problem(self, loop=None):
        """The :class:`~optilc.simulation.problem.LearningProblem` of this task on ``loop`` (default the design loop)."""
        from optilc.simulation.problem import LearningProblem

        return LearningProblem(loop=self.loop if loop is None else loop, samples=self.samples,
                               reference=self.reference, disturbances=self.disturbances,
                               reference_rate=self.reference_rate, reference_acceleration=self.reference_acceleration)

    def run(self, law=None, *, actual=None, progress: bool = False):
        """Trials of ``law`` (default the design's law) on the design loop, or on ``actual``."""
        from optilc.simulation.experiment import run

        return run(self.loop, self.law if law is None else law, trials=self.trials, actual=actual,
                   progress=progress, **self.task_signals())


def _check_units(spec, loop) -> None:
    """A list of units under ``units.outputs`` / ``units.inputs`` has one entry per channel."""
    from optilc.errors import SpecError

    units = getattr(spec, "units", None)
    for key, channels in (("outputs", loop.ny), ("inputs", loop.nu)):
        value = None if units is None else getattr(units, key)
        if value is not None and len(value) not in (1, channels):
            raise SpecError(f"expected one unit, or a list of {channels} (one per {key[:-1]} channel), got a list of "
                            f"{len(value)}", path=f"units.{key}")
