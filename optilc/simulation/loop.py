"""Fixed-step CasADi simulation of two-degree-of-freedom loops (ILC-NOTES section 6).

Feed-forward structure (Fig. 5.2b)::

    y(t)    = plant output + v(t)                 (output disturbance v)
    e_m(t)  = r(t) - y(t) - n(t)                  (measured error, noise n)
    u_fb(t) = K e_m (t)                           (any LTI controller K)
    plant input = u_ff(t) + u_fb(t) + d(t)        (input disturbance d)

Set-point pre-filter structure (Fig. 5.2a; :mod:`optilc.models.prefilter`)::

    s(t)    = (Q r)(t) + rho(t)                   (set-point the loop tracks; rho is learned)
    u_fb(t) = K (s - y - n)(t)                    (the plant input is K of the loop error)
    plant input = u_fb(t) + d(t)
    e_m(t)  = r(t) - y(t) - n(t)                  (what the learning law sees: the task error)

The same compiled step serves both: in the pre-filter structure its ``r`` column carries the
set-point s and its ``u_ff`` column zeros; ``Q r`` is filtered once per trial (scipy lfilter).

An optional :class:`Actuator` sits between the controller and the plant: the commanded input
``u_ff + u_fb`` passes a rate limiter and then a saturation before the input disturbance is
added, ``plant input = sat(rate_limit(u_ff + u_fb)) + d``.

A feedback that reads the error rate (:class:`optilc.models.pd_feedback.PdFeedback`, the robot
loop) gets ``e' = r' - y'`` from the reference rate and the plant's ``output_rate``.

A learning law may have **in-trial dynamics** (the adaptive robot laws): controller states ``s``
and a control term compiled into the same step, beside its between-trial update. The law hands
the trial an object with ``states`` (int), ``recorded`` (``(name, size)`` pairs) and
``step(x=, e=, e_rate=, r=, r_rate=, r_acc=, s=) -> (u_term, s_next, recorded column)``; the
step sees the plant state (measured joint angles and rates, without noise). Then::

    plant input = (u_fb + u_term) + u_ff + d,     s(k+1) = s_next

One sample of the loop is a CasADi SX function (MX when the plant integrates with CVODES) of
``z = [x_plant; x_controller; u_applied(previous); s]`` and ``w = [u_ff; r; v; d; n]`` (plus
``[r'; r'']`` when the feedback or an in-trial term reads them); ``mapaccum`` turns it into one
function over the whole trial, so there is no Python loop over samples. A long trial (the arm's
16,001 samples) is compiled to native code and cached on disk (:mod:`optilc.models.compiled`);
a short one runs on the CasADi virtual machine, which is faster than compiling it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from optilc.errors import DimensionError, NumericalFailure, SpecError
from optilc.simulation.actuator import Actuator

__all__ = ['TrialRecord', 'TwoDofLoop']

STRUCTURES = ("feedforward", "prefilter")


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
    u_ff : (N, nu) ndarray, or (N, ny) in the pre-filter structure
        The learned signal applied in this trial: the feed-forward input (feed-forward
        structure), or the set-point correction rho (pre-filter structure, s = Q r + rho).
    u_fb : (N, nu) ndarray
        Feedback input: ``K e_measured`` (feed-forward), ``K (s - y - n)`` (pre-filter).
    u_applied : (N, nu) ndarray or None
        Input applied to the plant (before the input disturbance): the actuator's output when
        the loop has an :class:`Actuator`, ``u_fb`` in the pre-filter structure; None otherwise
        (then it equals ``u_ff + u_fb``).
    setpoint : (N, ny) ndarray or None
        Pre-filter structure: the set-point the loop tracked, ``s = Q r + rho``; None otherwise.
    in_trial : dict of str to (N, size) ndarray, or None
        What a law's in-trial dynamics recorded per sample (``recorded`` names, e.g. ``z``,
        ``u_c``, ``theta`` of the adaptive robot laws); None without in-trial dynamics.
    """

    y: np.ndarray
    e: np.ndarray
    e_measured: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray
    u_applied: np.ndarray | None = None
    setpoint: np.ndarray | None = None
    in_trial: dict | None = None

    @property
    def u(self) -> np.ndarray:
        """(N, nu) total controller output: ``u_ff + u_fb`` (feed-forward), ``u_fb`` (pre-filter)."""
        if self.setpoint is not None:
            return self.u_fb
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
    structure : {"feedforward", "prefilter"}
        Where the learned signal enters: ``feedforward`` adds it to the plant input;
        ``prefilter`` adds it to the pre-filtered set-point, ``s = Q r + rho`` (needs feedback).
    actuator : Actuator or None
        Saturation and rate limits of the plant input (None: the input is applied as commanded).
    """

    plant: object
    feedback: object | None = None
    structure: str = "feedforward"
    actuator: Actuator | None = None
    #: Pre-filter structure: a LeadLagPrefilter (default: a pure gain Ke = 1 / (1 - e_p)) or an
    #: already resolved DiscretePrefilter; must be None in the feed-forward structure.
    prefilter: object | None = None
    _trial_functions: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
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

        if self.actuator is not None:
            self.actuator.check(self.plant.nu)
            if self.plant.feedthrough:
                raise SpecError("an actuator with limits needs a strictly proper plant (no direct "
                                "feedthrough from input to output)", path="actuator")
        self._resolve_prefilter()

    def _resolve_prefilter(self) -> None:
        """Pre-filter structure: check the loop has K, fix Q (gain, discretisation) on this loop."""
        if self.structure != "prefilter":
            if self.prefilter is not None:
                raise SpecError("a pre-filter is used only in the pre-filter structure; expected "
                                f"structure: prefilter, got {self.structure!r}", path="prefilter")
            return
        if self.feedback is None:
            raise SpecError("the pre-filter structure learns the set-point of a feedback loop: it needs a "
                            "feedback controller K (the plant input is K applied to the loop error)",
                            path="feedback")
        from optilc.models.prefilter import DiscretePrefilter, LeadLagPrefilter

        design = LeadLagPrefilter() if self.prefilter is None else self.prefilter
        # An already resolved Q (a loop around an actual plant) needs no model of this loop.
        system = None if isinstance(design, DiscretePrefilter) else self.feedforward_system()
        resolved = design.resolve(system, dt=self.dt)
        if resolved.ny != self.ny:
            raise DimensionError(f"prefilter: expected {self.ny} channel(s) (the plant's outputs), got {resolved.ny}")
        object.__setattr__(self, "prefilter", resolved)  # frozen: set once, here

    @property
    def dt(self) -> float:
        return self.plant.dt

    @property
    def nonlinear_plant(self) -> bool:
        """True when the plant is non-linear (an ode plant, whose analysis uses a linearisation, or an arm)."""
        return hasattr(self.plant, "linearise") or getattr(self.plant, "nonlinear", False)

    @property
    def uses_error_rate(self) -> bool:
        """True when the feedback reads ``e' = r' - y'`` (a PD feedback): trials need the reference rate."""
        return getattr(self.feedback, "uses_error_rate", False)

    @property
    def nonlinear(self) -> bool:
        """True when the loop is non-linear: a non-linear plant, or actuator limits."""
        return self.nonlinear_plant or self.actuator is not None

    @property
    def nu(self) -> int:
        return self.plant.nu

    @property
    def learned_channels(self) -> int:
        """Channels of the learned signal: nu (feed-forward u_ff) or ny (pre-filter rho)."""
        return self.ny if self.structure == "prefilter" else self.nu

    @property
    def ny(self) -> int:
        return self.plant.ny

    def feedforward_system(self):
        """python-control system from the learned signal to ``y``, which every law lifts.

        Feed-forward: from ``u_ff``, ``(I + G K)^{-1} G`` (or G alone). Pre-filter: from rho, the
        complementary sensitivity ``T = (I + G K)^{-1} G K``.
        """
        import control

        if self.uses_error_rate or not hasattr(self.plant, "system"):
            raise SpecError("this loop has no transfer function from the learned input (a PD feedback on the "
                            "measured rates, or a plant without a linear model): linear laws and their lifted "
                            "certificate need an LTI plant and feedback; learn with a robot law (pd_ilc, ailc, "
                            "ailc_baseline)", path="learning.law")
        if self.structure == "prefilter":
            from optilc.models.prefilter import complementary_sensitivity

            return complementary_sensitivity(self.plant.system, self.feedback.system)
        if self.feedback is None:
            return self.plant.system
        return control.feedback(self.plant.system, self.feedback.system, sign=-1)

    def with_plant(self, plant) -> TwoDofLoop:
        """The same loop around another plant (an "actual" plant differing from the model)."""
        # The resolved pre-filter (Ke of the design loop) goes along: Q is part of the controller.
        return TwoDofLoop(plant=plant, feedback=self.feedback, structure=self.structure, actuator=self.actuator,
                          prefilter=self.prefilter)

    def needs_reference_rates(self, in_trial=None) -> bool:
        """True when a trial needs ``r'`` and ``r''`` (error-rate feedback or in-trial dynamics)."""
        return self.uses_error_rate or in_trial is not None

    def _step_function(self, in_trial=None):
        import casadi as ca

        p, k = self.plant, self.feedback
        kind = ca.MX if getattr(p, "symbolic", "SX") == "MX" else ca.SX
        nu, ny = p.nu, p.ny
        nk = 0 if k is None else k.nx
        na = 0 if self.actuator is None else nu
        ns = 0 if in_trial is None else in_trial.states
        x, xk, xa, s = kind.sym("x", p.nx), kind.sym("xk", nk), kind.sym("xa", na), kind.sym("s", ns)
        u_ff, r, v, d, n = (kind.sym(label, m) for label, m in
                            (("u_ff", nu), ("r", ny), ("v", ny), ("d", nu), ("n", ny)))
        rates = self.needs_reference_rates(in_trial)
        r_rate, r_acc = (kind.sym("r_rate", ny if rates else 0), kind.sym("r_acc", ny if rates else 0))
        e_rate = r_rate - p.output_rate(x) if rates else None

        def controller_output(error):
            if k is None:
                return kind.zeros(nu)
            if self.uses_error_rate:
                return k.output_from_error(error, e_rate)[0]
            return k.output(xk, error)

        if p.feedthrough:
            # K strictly proper here (checked in __post_init__): u_fb(t) needs no e(t).
            u_fb = controller_output(kind.zeros(ny))
            y = p.output(x, u_ff + u_fb + d) + v
            e_m = r - y - n
        else:
            y = p.output(x, kind.zeros(nu)) + v
            e_m = r - y - n
            u_fb = controller_output(e_m)
        command, s_next, recorded = u_ff + u_fb, s, kind(0, 1)
        if in_trial is not None:
            u_term, s_next, recorded = in_trial.step(x=x, e=e_m, e_rate=e_rate, r=r, r_rate=r_rate, r_acc=r_acc,
                                                     s=s)
            command = u_fb + u_term + u_ff
        if self.actuator is None:
            applied, xa_next = command, xa
        else:
            applied, xa_next = self.actuator.apply(command, xa, p.dt)
        x_next = p.transition(x, applied + d)
        xk_next = xk if k is None or k.nx == 0 else k.transition(xk, e_m)
        z, w = ca.vertcat(x, xk, xa, s), ca.vertcat(u_ff, r, v, d, n, r_rate, r_acc)
        z_next, out = ca.vertcat(x_next, xk_next, xa_next, s_next), ca.vertcat(y, u_fb, e_m, applied, recorded)
        if kind is ca.SX:
            # Common subexpressions (the arm's M, C, friction in the in-trial term and in every RK4
            # stage) evaluated once: 40-45% fewer VM instructions for the arm, the same values bit for bit.
            z_next, out = ca.vertsplit(ca.cse(ca.vertcat(z_next, out)), [0, z_next.numel(), z_next.numel() + out.numel()])
        return ca.Function("loop_step", [z, w], [z_next, out], ["z", "w"], ["z_next", "out"])

    def trial_function(self, samples: int, in_trial=None):
        """Compiled CasADi function ``(z0, W) -> (Z, OUT)`` over ``samples`` samples (cached).

        Native code when the trial is long enough to pay for the compile and a C compiler works
        (:func:`optilc.models.compiled.native_function`, cached on disk), else the CasADi virtual
        machine; :meth:`trial_compilation` says which, and why.

        ``W`` is (nu + 3 ny + nu, N) with columns ``[u_ff; r; v; d; n]`` (then ``[r'; r'']`` when
        :meth:`needs_reference_rates`); ``OUT`` is (2 ny + 2 nu + recorded, N) with columns
        ``[y; u_fb; e_measured; u_applied; recorded by the in-trial term]``; the state ``z`` is
        ``[x_plant; x_controller; x_actuator; s]`` (see :meth:`initial_state`).
        """
        return self._trial(samples, in_trial)[0]

    def trial_compilation(self, samples: int, in_trial=None):
        """How :meth:`trial_function` runs: a :class:`~optilc.models.compiled.Compilation` (native or VM, why)."""
        return self._trial(samples, in_trial)[1]

    def _trial(self, samples: int, in_trial=None):
        """(Function, Compilation) of the trial, built once per (samples, in_trial)."""
        key = (samples, in_trial)
        if key not in self._trial_functions:
            from optilc.models.compiled import native_function, trial_work, virtual_machine

            step = self._step_function(in_trial)
            trial = step.mapaccum("loop_trial", samples)
            if getattr(self.plant, "symbolic", "SX") == "MX":
                self._trial_functions[key] = (trial, virtual_machine("the plant integrates with CVODES, which "
                                                                     "CasADi does not generate C code for"))
            else:
                self._trial_functions[key] = native_function(trial, work=trial_work(step, samples))
        return self._trial_functions[key]

    def simulate(self, u_ff: np.ndarray, reference: np.ndarray, *,
                 output_disturbance: np.ndarray | None = None,
                 input_disturbance: np.ndarray | None = None,
                 noise: np.ndarray | None = None, reference_rate: np.ndarray | None = None,
                 reference_acceleration: np.ndarray | None = None, in_trial=None,
                 in_trial_state: np.ndarray | None = None) -> TrialRecord:
        """Simulate one trial from the plant's initial state (controller at rest).

        Parameters
        ----------
        u_ff : (N, learned_channels) ndarray
            The learned signal: feed-forward input (nu) or set-point correction rho (ny).
        reference : (N, ny) ndarray
        output_disturbance, noise : (N, ny) ndarray, optional
        input_disturbance : (N, nu) ndarray, optional
        reference_rate, reference_acceleration : (N, ny) ndarray, optional
            ``r'`` and ``r''``; required by an error-rate feedback and by in-trial dynamics.
        in_trial : in-trial dynamics of a law, optional
            See the module docstring; ``in_trial_state`` (states,) is its state at t = 0.

        Returns
        -------
        TrialRecord
        """
        reference = _as_signal(reference, None, self.ny, "reference")
        samples = reference.shape[0]
        u_ff = _as_signal(u_ff, samples, self.learned_channels, "u_ff")
        v = _as_signal(output_disturbance, samples, self.ny, "output_disturbance")
        d = _as_signal(input_disturbance, samples, self.nu, "input_disturbance")
        n = _as_signal(noise, samples, self.ny, "noise")
        rates = []
        if self.needs_reference_rates(in_trial):
            if reference_rate is None or reference_acceleration is None:
                raise DimensionError("this loop reads the reference rate and acceleration (a PD feedback or a "
                                     "law with in-trial dynamics): give reference_rate and reference_acceleration")
            rates = [_as_signal(reference_rate, samples, self.ny, "reference_rate"),
                     _as_signal(reference_acceleration, samples, self.ny, "reference_acceleration")]
        z0 = self.initial_state(in_trial, in_trial_state)
        setpoint = None
        if self.structure == "prefilter":
            setpoint = self.prefilter.apply(reference) + u_ff
            rows = np.hstack([np.zeros((samples, self.nu)), setpoint, v, d, n, *rates])
        else:
            rows = np.hstack([u_ff, reference, v, d, n, *rates])
        from optilc.models.compiled import call_samples

        # (N, columns) arrays straight into the function's memory: no conversion to a CasADi DM.
        _, out = call_samples(self.trial_function(samples, in_trial), z0, rows)
        ny, nu = self.ny, self.nu
        y, u_fb, e_m = out[:, :ny], out[:, ny:ny + nu], out[:, ny + nu:2 * ny + nu]
        applied = out[:, 2 * ny + nu:2 * ny + 2 * nu]
        recorded = _recorded(out[:, 2 * ny + 2 * nu:], in_trial)
        if not np.all(np.isfinite(out)):
            raise NumericalFailure(self._not_finite(out))
        if setpoint is not None:
            # The step's error is the loop's s - y - n; the law sees the task error r - y - n.
            e_m = reference - y - n
        return TrialRecord(y=y, e=reference - y, e_measured=e_m, u_ff=u_ff.copy(), u_fb=u_fb,
                           u_applied=None if self.actuator is None and setpoint is None else applied,
                           setpoint=setpoint, in_trial=recorded)

    def _not_finite(self, out: np.ndarray) -> str:
        """The message of a trial whose simulated signals are not finite: from which sample, and the loop's poles."""
        sample = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
        why = "the loop is unstable, or RK4 is unstable at this sample time"
        try:
            from optilc.models.lifted import poles_text, unstable_poles

            poles = unstable_poles(self.feedforward_system())
            why = (f"the closed loop is unstable: {poles_text(poles)}" if poles.size else
                   "the loop is stable, so the inputs are too large for float64")
        except (SpecError, ValueError, np.linalg.LinAlgError):  # a non-linear loop: no poles to name
            pass
        return (f"the trial simulation of the loop around {getattr(self.plant, 'name', 'the plant')!s} is not finite "
                f"from sample {sample} on (float64 overflow): {why}; nothing is reported")

    def initial_state(self, in_trial=None, in_trial_state: np.ndarray | None = None) -> np.ndarray:
        """(nz,) state of the loop at the start of every trial: plant x0, controller and
        actuator at rest, then the in-trial states of a law (``in_trial_state``)."""
        nk = 0 if self.feedback is None else self.feedback.nx
        na = 0 if self.actuator is None else self.nu
        parts = [self.plant.x0, np.zeros(nk), np.zeros(na)]
        if in_trial is not None:
            state = np.zeros(in_trial.states) if in_trial_state is None else \
                np.asarray(in_trial_state, dtype=float).reshape(-1)
            if state.size != in_trial.states:
                raise DimensionError(f"in_trial_state: expected {in_trial.states} values, got {state.size}")
            parts.append(state)
        return np.concatenate(parts)


def _recorded(columns: np.ndarray, in_trial) -> dict | None:
    """Split the in-trial term's recorded columns (N, total) by its ``recorded`` (name, size) pairs."""
    if in_trial is None:
        return None
    out, start = {}, 0
    for name, size in in_trial.recorded:
        out[name] = columns[:, start:start + size]
        start += size
    return out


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
