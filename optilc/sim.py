"""Fixed-step CasADi simulation of two-degree-of-freedom loops (ILC-NOTES section 6).

Feed-forward structure (Fig. 5.2b)::

    y(t)    = plant output + v(t)                 (output disturbance v)
    e_m(t)  = r(t) - y(t) - n(t)                  (measured error, noise n)
    u_fb(t) = K e_m (t)                           (any LTI controller K)
    plant input = u_ff(t) + u_fb(t) + d(t)        (input disturbance d)

One sample of the loop is a CasADi SX function of ``z = [x_plant; x_controller]`` and
``w = [u_ff; r; v; d; n]``; ``mapaccum`` turns it into one compiled function over the whole
trial, so there is no Python loop over samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import DimensionError, SpecError

__all__ = ["TrialRecord", "TwoDofLoop"]

STRUCTURES = ("feedforward",)


@dataclass(frozen=True)
class TrialRecord:
    """Signals of one simulated trial, each (N, channels), sample i at time i*dt.

    Attributes
    ----------
    y : (N, ny) ndarray
        Plant output including the output disturbance (without measurement noise).
    e : (N, ny) ndarray
        Tracking error ``r - y``.
    e_measured : (N, ny) ndarray
        Error the loop and the learning law see, ``r - y - n``.
    u_ff : (N, nu) ndarray
        Feed-forward input applied in this trial.
    u_fb : (N, nu) ndarray
        Feedback input ``K e_measured``.
    """

    y: np.ndarray
    e: np.ndarray
    e_measured: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray

    @property
    def u(self) -> np.ndarray:
        """(N, nu) total controller output ``u_ff + u_fb``."""
        return self.u_ff + self.u_fb


@dataclass(frozen=True, eq=False)
class TwoDofLoop:
    """A plant in a 2DOF loop with an LTI feedback controller.

    Parameters
    ----------
    plant : LinearPlant
        The plant (any object with ``nx, nu, ny, dt, x0, feedthrough, transition, output``).
    feedback : LinearPlant or None
        Controller from the measured error (ny channels) to the plant input (nu channels);
        None for pure feed-forward (open-loop) learning.
    structure : {"feedforward"}
        Where the learned signal enters: ``feedforward`` adds it to the plant input.
    """

    plant: object
    feedback: object | None = None
    structure: str = "feedforward"
    _trial_functions: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self.structure == "prefilter":
            raise SpecError("the set-point pre-filter structure (prefilter) is not implemented yet; "
                            "use structure: feedforward", path="structure")
        if self.structure not in STRUCTURES:
            raise SpecError(f"expected one of {', '.join(STRUCTURES)}, got {self.structure!r}", path="structure")
        k = self.feedback
        if k is not None:
            if (k.nu, k.ny) != (self.plant.ny, self.plant.nu):
                raise DimensionError(
                    f"feedback maps {k.nu} error channels to {k.ny} inputs; the plant has "
                    f"{self.plant.ny} outputs and {self.plant.nu} inputs")
            if abs(k.dt - self.plant.dt) > 1e-12 * self.plant.dt:
                raise DimensionError(f"feedback sample time {k.dt} s differs from the plant's {self.plant.dt} s")
            if self.plant.feedthrough and k.feedthrough:
                raise SpecError("plant and feedback both have direct feedthrough (D != 0): the loop "
                                "has an algebraic loop, which the simulator does not solve; make one "
                                "of them strictly proper", path="feedback")

    @property
    def dt(self) -> float:
        return self.plant.dt

    @property
    def nu(self) -> int:
        return self.plant.nu

    @property
    def ny(self) -> int:
        return self.plant.ny

    def feedforward_system(self):
        """python-control system from ``u_ff`` to ``y``: ``(I + G K)^{-1} G`` (or G alone)."""
        import control

        if self.feedback is None:
            return self.plant.system
        return control.feedback(self.plant.system, self.feedback.system, sign=-1)

    def with_plant(self, plant) -> TwoDofLoop:
        """The same loop around another plant (an "actual" plant differing from the model)."""
        return TwoDofLoop(plant=plant, feedback=self.feedback, structure=self.structure)

    def _step_function(self):
        import casadi as ca

        p, k = self.plant, self.feedback
        nu, ny = p.nu, p.ny
        nk = 0 if k is None else k.nx
        x, xk = ca.SX.sym("x", p.nx), ca.SX.sym("xk", nk)
        u_ff, r, v, d, n = (ca.SX.sym(s, m) for s, m in
                            (("u_ff", nu), ("r", ny), ("v", ny), ("d", nu), ("n", ny)))

        def controller_output(error):
            return ca.SX.zeros(nu) if k is None else k.output(xk, error)

        if p.feedthrough:
            # K strictly proper here (checked in __post_init__): u_fb(t) needs no e(t).
            u_fb = controller_output(ca.SX.zeros(ny))
            y = p.output(x, u_ff + u_fb + d) + v
            e_m = r - y - n
        else:
            y = p.output(x, ca.SX.zeros(nu)) + v
            e_m = r - y - n
            u_fb = controller_output(e_m)
        x_next = p.transition(x, u_ff + u_fb + d)
        xk_next = xk if k is None else k.transition(xk, e_m)
        z, w = ca.vertcat(x, xk), ca.vertcat(u_ff, r, v, d, n)
        return ca.Function("loop_step", [z, w], [ca.vertcat(x_next, xk_next), ca.vertcat(y, u_fb, e_m)],
                           ["z", "w"], ["z_next", "out"])

    def trial_function(self, samples: int):
        """Compiled CasADi function ``(z0, W) -> (Z, OUT)`` over ``samples`` samples (cached).

        ``W`` is (nu + 3 ny + nu, N) with columns ``[u_ff; r; v; d; n]``; ``OUT`` is
        (2 ny + nu, N) with columns ``[y; u_fb; e_measured]``.
        """
        if samples not in self._trial_functions:
            self._trial_functions[samples] = self._step_function().mapaccum("loop_trial", samples)
        return self._trial_functions[samples]

    def simulate(self, u_ff: np.ndarray, reference: np.ndarray, *,
                 output_disturbance: np.ndarray | None = None,
                 input_disturbance: np.ndarray | None = None,
                 noise: np.ndarray | None = None) -> TrialRecord:
        """Simulate one trial from the plant's initial state (controller at rest).

        Parameters
        ----------
        u_ff : (N, nu) ndarray
        reference : (N, ny) ndarray
        output_disturbance, noise : (N, ny) ndarray, optional
        input_disturbance : (N, nu) ndarray, optional

        Returns
        -------
        TrialRecord
        """
        reference = _as_signal(reference, None, self.ny, "reference")
        samples = reference.shape[0]
        u_ff = _as_signal(u_ff, samples, self.nu, "u_ff")
        v = _as_signal(output_disturbance, samples, self.ny, "output_disturbance")
        d = _as_signal(input_disturbance, samples, self.nu, "input_disturbance")
        n = _as_signal(noise, samples, self.ny, "noise")
        nk = 0 if self.feedback is None else self.feedback.nx
        z0 = np.concatenate([self.plant.x0, np.zeros(nk)])
        columns = np.hstack([u_ff, reference, v, d, n]).T
        _, out = self.trial_function(samples)(z0, columns)
        out = np.asarray(out).T
        ny, nu = self.ny, self.nu
        y, u_fb, e_m = out[:, :ny], out[:, ny:ny + nu], out[:, ny + nu:]
        if not np.all(np.isfinite(out)):
            from .errors import SolverFailure

            raise SolverFailure("the trial simulation produced non-finite values (unstable loop?)")
        return TrialRecord(y=y, e=reference - y, e_measured=e_m, u_ff=u_ff.copy(), u_fb=u_fb)


def _as_signal(signal, samples: int | None, channels: int, name: str) -> np.ndarray:
    """(N, channels) float array from None (zeros), (N,) or (N, channels) data."""
    if signal is None:
        return np.zeros((samples, channels))
    array = np.asarray(signal, dtype=float)
    if array.ndim == 1 and channels == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[1] != channels or (samples is not None and array.shape[0] != samples):
        expected = f"({samples if samples is not None else 'N'}, {channels})"
        raise DimensionError(f"{name}: expected shape {expected}, got {np.shape(signal)}")
    return array
