"""What a learning law may know: the design loop, the trial length and its lifted model."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from optilc.errors import SpecError
from optilc.models.lifted import LiftedSystem, check_markov, markov_parameters, relative_degree
from optilc.simulation.disturbances import Disturbances
from optilc.simulation.loop import TwoDofLoop

__all__ = ['LearningProblem']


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
    reference_rate, reference_acceleration : (N, ny) ndarray or None
        ``r'`` and ``r''`` of the task (a joint motion's rates), for error-rate feedback and
        laws with in-trial dynamics; None when the task gives none.
    """

    loop: TwoDofLoop
    samples: int
    reference: np.ndarray | None = None
    disturbances: Disturbances | None = None
    reference_rate: np.ndarray | None = None
    reference_acceleration: np.ndarray | None = None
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
        """(2N + order, ny, nu) Markov parameters of the design map u_ff -> y (rho -> y: T).

        Raises
        ------
        NumericalFailure
            The loop is unstable and its Markov parameters overflow, or grow beyond what float64
            resolves over the trial (:func:`~optilc.models.lifted.check_markov`). An unstable loop
            whose parameters stay resolvable (a short trial) is defined: a RuntimeWarning says so.
        """
        system = self._feedforward_system
        what = "the closed loop (u_ff -> y)" if self.loop.feedback is not None else "the plant (u_ff -> y)"
        markov = markov_parameters(system, 2 * self.samples + system.nstates + 1, what=what)
        poles = check_markov(markov, system, what=what, order=system.nstates)
        if poles is not None:
            import warnings

            warnings.warn(f"{what} is unstable (largest pole |z| = {abs(poles[0]):.4g}): over this finite trial "
                          "ILC is defined, but every trial's error grows within it; a stabilising feedback is "
                          "advisable", RuntimeWarning, stacklevel=2)
        return markov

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
        return markov_parameters(self.loop.feedback.system, count, what="the feedback controller")
