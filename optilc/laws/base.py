"""The interface every learning law implements (DESIGN.md: problem, law, experiment apart).

A law is a frozen object with its parameters. ``init(problem)`` returns a workspace with what
the law precomputes for one experiment; ``update(workspace, u, e, trial=...)`` returns the
feed-forward input of the next trial. ``linear_model(problem)`` gives the lifted matrices that
the convergence certificate is computed from (dense; for analysis of moderate N only).

Window convention (ILC-NOTES section 2): with assumed delay ``d`` and a trial of N samples, the
learnable window is ``u(0 .. n-1)`` paired with ``e(d .. d+n-1)``, ``n = N - d``. The last ``d``
inputs reach no output inside the trial; laws leave them unchanged.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from optilc.errors import SpecError

if TYPE_CHECKING:  # pragma: no cover
    from optilc.models.lifted import LiftedSystem
    from optilc.simulation.loop import TrialRecord
    from optilc.simulation.problem import LearningProblem

__all__ = ["LearningLaw", "LinearLearning", "Workspace", "shift_back", "spec_gain"]


@dataclass(frozen=True)
class LinearLearning:
    """Lifted description of a linear law for analysis: ``u <- Q (u + A e)`` on the window.

    Attributes
    ----------
    lifted : LiftedSystem
        Design model over the window, for the law's assumed delay.
    A : float, (nu, ny) ndarray or (n*nu, n*ny) ndarray
        Learning gain in the form :func:`optilc.convergence` accepts.
    Q : (n*nu, n*nu) ndarray or None
        Lifted Q-filter, or None.
    """

    lifted: LiftedSystem
    A: object
    Q: np.ndarray | None = None


@dataclass
class Workspace:
    """Per-experiment state of a law (mutable: laws may keep warm starts here)."""

    samples: int
    delay: int
    window: int
    data: dict = field(default_factory=dict)


class LearningLaw(ABC):
    """Base class of learning laws.

    A law that a spec's ``learning:`` section builds directly has a classmethod
    ``from_spec(section)`` (the section's fields -> the constructor); :func:`optilc.design.build_law`
    finds it by its ``name`` among the classes of ``optilc.laws.__all__``, so a new law is its
    module, one line in ``optilc/laws/__init__.py`` and its section in ``optilc/spec/learning.py``.
    Synthesised laws (a convex program on the design model) are built by
    :func:`optilc.design.builder.synthesise_law` instead.
    """

    #: Name used in specs and summary.json.
    name: str = ""

    @abstractmethod
    def init(self, problem: LearningProblem) -> Workspace:
        """Precompute what the law needs for one experiment."""

    @abstractmethod
    def update(self, workspace: Workspace, u: np.ndarray, e: np.ndarray, *,
               trial: TrialRecord | None = None) -> np.ndarray:
        """Feed-forward of the next trial from this trial's ``u`` (N, nu) and error ``e`` (N, ny)."""

    @abstractmethod
    def linear_model(self, problem: LearningProblem) -> LinearLearning:
        """Lifted matrices for the convergence certificate."""

    @abstractmethod
    def parameters(self) -> dict:
        """Plain-data parameters for the report and summary.json."""

    def state(self, workspace: Workspace) -> dict | None:
        """What the law has learned so far, beyond u_ff itself (e.g. ``theta``); None if nothing."""
        return None

    def _workspace(self, problem: LearningProblem, delay: int | None) -> Workspace:
        used = problem.relative_degree if delay is None else delay
        if used >= problem.samples:
            raise SpecError(
                f"expected a delay shorter than the trial ({problem.samples} samples), got {used}",
                path="learning.delay")
        return Workspace(samples=problem.samples, delay=used, window=problem.samples - used)


def spec_gain(value):
    """A gain from a spec section: a float stays, a list or matrix (tuples) becomes an ndarray."""
    return value if isinstance(value, float) else np.asarray(value, dtype=float)


def shift_back(signal: np.ndarray, shift: int, window: int) -> np.ndarray:
    """``signal(shift .. shift+window-1)`` as a (window, channels) array, zero past the end."""
    out = np.zeros((window, signal.shape[1]))
    available = signal[shift:shift + window]
    out[: available.shape[0]] = available
    return out


def as_gain(gain, *, nu: int, ny: int, path: str) -> np.ndarray:
    """(nu, ny) gain block from a scalar (SISO or square: times identity) or a matrix."""
    array = np.asarray(gain, dtype=float)
    if array.ndim == 0:
        if nu != ny:
            raise SpecError(f"expected a ({nu}, {ny}) gain matrix for this non-square plant, got a scalar",
                            path=path)
        return float(array) * np.eye(nu)
    if array.shape != (nu, ny):
        raise SpecError(f"expected a gain of shape ({nu}, {ny}) (inputs x outputs), got shape {array.shape}",
                        path=path)
    return array
