"""P-type next-error learning (5.7) and previous-feedback learning (5.8)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, as_gain, shift_back, spec_gain
from optilc.models.lifted import toeplitz_blocks

__all__ = ["PType", "PreviousFeedback"]


@dataclass(frozen=True)
class PType(LearningLaw):
    """P-type next-error law (5.7): ``u_{k+1}(t) = u_k(t) + eta e_k(t + d)``.

    Parameters
    ----------
    eta : float or (nu, ny) array_like
        Learning gain; lifted ``A = eta I`` (or ``I kron eta`` per sample).
    delay : int or None
        Assumed delay ``d``; None takes the design model's relative degree.

    Notes
    -----
    SISO with the true delay: eigenvalues of ``I - H A`` are all ``1 - eta h_d``, so
    ``0 < eta < 2/h_d`` converges and ``eta = 1/h_d`` is deadbeat (5.19)-(5.21).
    """

    eta: object
    delay: int | None = None
    name = "p_type"

    @classmethod
    def from_spec(cls, section) -> PType:
        """From a ``learning: {law: p_type, eta, delay}`` section."""
        return cls(eta=spec_gain(section.eta), delay=section.delay)

    def init(self, problem) -> Workspace:
        workspace = self._workspace(problem, self.delay)
        workspace.data["eta"] = as_gain(self.eta, nu=problem.nu, ny=problem.ny, path="learning.eta")
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        step = shift_back(e, workspace.delay, workspace.window) @ workspace.data["eta"].T
        u_next = np.array(u, dtype=float, copy=True)
        u_next[: workspace.window] += step
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        workspace = self._workspace(problem, self.delay)
        eta = as_gain(self.eta, nu=problem.nu, ny=problem.ny, path="learning.eta")
        return LinearLearning(lifted=problem.lifted(workspace.delay), A=eta)

    def parameters(self) -> dict:
        eta = np.asarray(self.eta, dtype=float)
        return {"eta": float(eta) if eta.ndim == 0 else eta.tolist(), "delay": self.delay}


@dataclass(frozen=True)
class PreviousFeedback(LearningLaw):
    """Previous-feedback law (5.8): ``u^ff_{k+1}(t) = u^ff_k(t) + gain u^fb_k(t + shift)``.

    Parameters
    ----------
    gain : float
        Fraction of the feedback input learned (1 in [SA]).
    shift : int or None
        Time advance of the feedback record. None takes the assumed delay d: with ``shift = 0``
        and a strictly proper plant the lifted ``H A`` is strictly lower triangular, so every
        eigenvalue of ``I - H A`` is 1 and learning does not converge asymptotically.
    delay : int or None
        Assumed delay of the lifted window; None takes the relative degree.

    Notes
    -----
    ``u_fb = K e`` makes the lifted gain ``A[t, c] = gain k_{shift - d + t - c}`` with
    ``k_j`` the Markov parameters of the controller K.
    """

    gain: float = 1.0
    shift: int | None = None
    delay: int | None = None
    name = "previous_feedback"

    @classmethod
    def from_spec(cls, section) -> PreviousFeedback:
        """From a ``learning: {law: previous_feedback, gain, shift, delay}`` section."""
        return cls(gain=section.gain, shift=section.shift, delay=section.delay)

    def init(self, problem) -> Workspace:
        if problem.loop.feedback is None:
            raise SpecError("previous-feedback learning needs a feedback controller; the spec has none",
                            path="learning.law")
        if getattr(problem.loop, "structure", "feedforward") == "prefilter":
            raise SpecError("previous-feedback learning adds u_fb to a plant-input feed-forward; the pre-filter "
                            "structure learns a set-point correction instead", path="learning.law")
        workspace = self._workspace(problem, self.delay)
        workspace.data["shift"] = workspace.delay if self.shift is None else self.shift
        return workspace

    def update(self, workspace, u, e, *, trial=None):
        if trial is None:
            raise SpecError("previous-feedback learning needs the trial record (its u_fb)")
        u_next = np.array(u, dtype=float, copy=True)
        u_next[: workspace.window] += self.gain * shift_back(trial.u_fb, workspace.data["shift"],
                                                             workspace.window)
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        workspace = self.init(problem)
        lifted = problem.lifted(workspace.delay)
        controller = problem.feedback_markov(lifted.samples + abs(workspace.data["shift"]) + 1)
        A = self.gain * toeplitz_blocks(controller, lifted.samples,
                                        offset=workspace.data["shift"] - workspace.delay)
        return LinearLearning(lifted=lifted, A=A)

    def parameters(self) -> dict:
        return {"gain": self.gain, "shift": self.shift, "delay": self.delay}
