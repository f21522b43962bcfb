"""Run-to-run learning on measured trials: the law's own update, one trial at a time.

A :class:`Learner` holds a law, the problem it was initialised on (the design loop, the trial
length, the reference) and its workspace. ``next(measured)`` forms the error ``e = r - y`` of a
measured trial and returns ``law.update(workspace, u_ff, e, trial=record)``, the next
feed-forward, limited by the actuator (:meth:`optilc.simulation.actuator.Actuator.limit_signal`)
in the feed-forward structure. It is the update the design's simulation ran: loaded from a law
artifact (:meth:`Learner.from_artifact`), the law and the loop are rebuilt by their own classes.

Before the update the measured trial is checked: its length, its channels, finite values, and
that the feed-forward it applied is the one issued last (within :data:`APPLIED_TOLERANCE`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError

__all__ = ["APPLIED_TOLERANCE", "LearnStep", "Learner", "Measured", "needs_feedback_input", "same_input"]

#: Largest difference accepted between the applied and the issued feed-forward, relative to the
#: issued input's peak (a machine that logs 7 significant digits passes; a different input does not).
APPLIED_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Measured:
    """One measured trial.

    Attributes
    ----------
    y : (N, ny) ndarray
        Measured output (noise included: the law sees what the machine measured).
    u_ff : (N, channels) ndarray
        The learned signal the trial applied (the feed-forward, or rho in the pre-filter structure).
    u_fb : (N, nu) ndarray or None
        The measured feedback input, needed by laws that learn from it (previous_feedback) or
        bound the total input (constrained with ``total`` bounds).
    """

    y: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray | None = None


@dataclass(frozen=True)
class LearnStep:
    """The result of one step.

    Attributes
    ----------
    error : (N, ny) ndarray
        ``r - y`` of the measured trial.
    u_next : (N, channels) ndarray
        The next trial's input, as issued (actuator limits applied).
    u_law : (N, channels) ndarray
        The law's update before the actuator limits.
    clipped : int
        Samples where the limits changed the law's update.
    """

    error: np.ndarray
    u_next: np.ndarray
    u_law: np.ndarray
    clipped: int

    @property
    def error_norm(self) -> float:
        return float(np.linalg.norm(self.error))


def same_input(applied: np.ndarray, issued: np.ndarray, tolerance: float = APPLIED_TOLERANCE) -> bool:
    """Whether two inputs of one shape agree to ``tolerance`` relative to the issued one's peak."""
    applied, issued = np.asarray(applied, dtype=float), np.asarray(issued, dtype=float)
    if applied.shape != issued.shape:
        return False
    scale = max(float(np.max(np.abs(issued))), 1e-300)
    return bool(np.max(np.abs(applied - issued)) <= tolerance * scale)


def needs_feedback_input(law) -> bool:
    """True when the law's update reads the trial's feedback input u_fb."""
    name = type(law).__name__
    if name == "Parameterised":
        return needs_feedback_input(law.target)
    if name == "PreviousFeedback":
        return True
    return name == "ConstrainedNormOptimal" and "total" in law.groups()


class Learner:
    """A law learning from measured trials.

    Parameters
    ----------
    law : LearningLaw
    problem : LearningProblem
        What the law is initialised on (its ``reference`` is the task's: required).
    actuator : Actuator or None
        Limits applied to the issued input (feed-forward structure only); default the problem
        loop's actuator.
    limit : bool
        False: issue the law's update as it is (a simulation, where the loop's actuator limits
        the applied input itself).
    issued : (N, channels) ndarray or None
        The input issued last (a resumed session); None: the next measured trial may have
        applied any input (the first trial: zeros, or the design's ``u_ff.csv``).
    tolerance : float
        :data:`APPLIED_TOLERANCE` by default.
    workspace : Workspace or None
        ``law.init(problem)`` when the caller has it already (an artifact's).
    """

    def __init__(self, law, problem, *, actuator=None, limit: bool = True, issued: np.ndarray | None = None,
                 tolerance: float = APPLIED_TOLERANCE, workspace=None):
        if problem.reference is None:
            raise SpecError("the learner forms e = r - y: the problem needs its reference")
        self.law, self.problem = law, problem
        self.workspace = law.init(problem) if workspace is None else workspace
        loop = problem.loop
        limited = limit and loop.structure == "feedforward"
        self.actuator = (loop.actuator if actuator is None else actuator) if limited else None
        self.issued = None if issued is None else np.asarray(issued, dtype=float)
        self.tolerance = float(tolerance)

    @classmethod
    def from_artifact(cls, folder, *, issued: np.ndarray | None = None,
                      tolerance: float = APPLIED_TOLERANCE) -> Learner:
        """The learner of a law artifact (``DIR/law/``; see :func:`optilc.machine.load_law`)."""
        from optilc.machine.artifact import load_law

        artifact = folder if hasattr(folder, "problem") else load_law(folder)
        problem = artifact.problem()
        return cls(artifact.law, problem, issued=issued, tolerance=tolerance, workspace=artifact.workspace(problem))

    @property
    def reference(self) -> np.ndarray:
        return self.problem.reference

    @property
    def samples(self) -> int:
        return self.problem.samples

    @property
    def channels(self) -> int:
        """Channels of the learned signal."""
        return self.problem.nu

    def next(self, measured: Measured) -> np.ndarray:
        """The next trial's input (N, channels) from a measured trial; see :meth:`step`."""
        return self.step(measured).u_next

    def step(self, measured: Measured) -> LearnStep:
        """Check a measured trial, update, limit; remember the issued input.

        Raises
        ------
        DimensionError
            A signal of the wrong length or channel count.
        SpecError
            Non-finite values, a missing u_fb the law needs, or an applied input that is not the
            one issued last (the message gives the largest difference and its sample).
        """
        y = self._signal(measured.y, self.problem.ny, "y (measured output)")
        u_ff = self._signal(measured.u_ff, self.channels, "u_ff (the applied feed-forward)")
        u_fb = None if measured.u_fb is None else self._signal(measured.u_fb, self.problem.loop.nu, "u_fb")
        if u_fb is None and needs_feedback_input(self.law):
            raise SpecError(f"the {self.law.name} law learns from the trial's feedback input: the trial needs its "
                            "measured u_fb (columns u_fb, or u_fb1, u_fb2, ...)")
        self.check_applied(u_ff)
        record = self.record(y, u_ff, u_fb)
        u_law = np.asarray(self.law.update(self.workspace, u_ff, record.e_measured, trial=record), dtype=float)
        if not np.all(np.isfinite(u_law)):
            raise SpecError(f"the {self.law.name} law's update is not finite: nothing is issued")
        u_next = u_law if self.actuator is None else self.actuator.limit_signal(u_law, self.problem.dt)
        clipped = int(np.count_nonzero(np.any(u_next != u_law, axis=1)))
        self.issued = u_next
        return LearnStep(error=record.e, u_next=u_next, u_law=u_law, clipped=clipped)

    def record(self, y: np.ndarray, u_ff: np.ndarray, u_fb: np.ndarray | None):
        """The :class:`~optilc.simulation.loop.TrialRecord` a law reads, from measured signals."""
        from optilc.simulation.loop import TrialRecord

        error = self.reference - y
        feedback = np.zeros((self.samples, self.problem.loop.nu)) if u_fb is None else u_fb
        return TrialRecord(y=y, e=error, e_measured=error, u_ff=u_ff, u_fb=feedback)

    def check_applied(self, u_ff: np.ndarray) -> None:
        """Refuse an applied input that is not the one issued last."""
        if self.issued is None or same_input(u_ff, self.issued, self.tolerance):
            return
        difference = np.abs(u_ff - self.issued)
        scale = max(float(np.max(np.abs(self.issued))), 1e-300)
        worst = float(difference.max())
        if worst > self.tolerance * scale:
            sample, channel = np.unravel_index(int(np.argmax(difference)), difference.shape)
            raise SpecError(f"the trial applied a feed-forward that is not the one optilc issued last: they differ by "
                            f"{worst:.3g} (relative {worst / scale:.2g}, tolerance {self.tolerance:g}) at sample "
                            f"{sample}, channel {channel + 1}; play the last NEXT.csv, then learn from that trial")

    def _signal(self, values, channels: int, name: str) -> np.ndarray:
        array = np.asarray(values, dtype=float)
        if array.ndim == 1 and channels == 1:
            array = array[:, None]
        if array.shape != (self.samples, channels):
            raise DimensionError(f"{name}: expected {self.samples} samples x {channels} channel(s) (the law's "
                                 f"trial), got shape {array.shape}")
        if not np.all(np.isfinite(array)):
            raise SpecError(f"{name}: expected finite numbers, got NaN or inf")
        return array
