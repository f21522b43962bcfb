"""Robot studies on the trials of the generic experiment: trial energy V^j and step halving.

Both read what :func:`optilc.simulation.experiment.run` recorded for a robot law (the learned
torque ``u_l = u_ff``, the in-trial ``z`` and ``theta_hat``); the step-halving check repeats one
trial with twice the RK4 sub-steps. ILC-NOTES section 9 and :mod:`optilc.laws.adaptive` give the
energy argument::

    V^j = dt/(2 beta) sum_k u~_k' L^-1 u~_k + theta~(0)' Gamma^-1 theta~(0)/2,   u~ = u_l* - u_l^j

with ``u_l*`` the learned torque that would make ``z = 0``: the disturbance ``d`` for ailc (its
compensation cancels the rest), the inverse dynamics along the reference plus ``d`` otherwise.
The parameter term is left out for a non-adaptive law and for parameters with Gamma_i = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from optilc.models.manipulator import STEP_TOLERANCE  # the check's tolerance (also used by substeps: auto)

__all__ = ["STEP_TOLERANCE", "RobotEnergy", "RobotStudy", "StepCheck", "ideal_learning_input", "robot_study", "step_halving",
           "trial_energies"]


@dataclass(frozen=True)
class RobotEnergy:
    """The composite energy of every trial of one robot law.

    Attributes
    ----------
    energy : (trials+1,) ndarray
        V^j at the start of trial j.
    dissipation : (trials+1,) ndarray
        ``int z'Lz dt`` over trial j.
    theta_true : (3n,) ndarray
        The friction parameters of the arm the trials ran on.
    theta_start : (trials+1, 3n) ndarray or None
        theta_hat at the start of each trial (adaptive laws).
    theta_end : (trials+1, 3n) ndarray or None
        theta_hat at the last sample of each trial (adaptive laws).
    """

    energy: np.ndarray
    dissipation: np.ndarray
    theta_true: np.ndarray
    theta_start: np.ndarray | None
    theta_end: np.ndarray | None

    @property
    def non_increasing(self) -> bool:
        """V^{j+1} <= V^j for every trial (to 1e-12 relative to V^0)."""
        return bool(np.all(np.diff(self.energy) <= 1e-12 * max(1.0, self.energy[0])))


def ideal_learning_input(arm, law, *, reference, reference_rate, reference_acceleration,
                         torque: np.ndarray | None) -> np.ndarray:
    """(N, n) u_l*: ``d`` for the proposed law; the inverse dynamics along q_d plus ``d`` otherwise."""
    samples, n = reference.shape
    d = np.zeros((samples, n)) if torque is None else np.asarray(torque, dtype=float)
    if law.compensation == "model":
        return d.copy()
    inverse = _inverse_dynamics_map(arm, samples)
    return inverse(reference.T, reference_rate.T, reference_acceleration.T).full().T + d


@lru_cache(maxsize=8)
def _inverse_dynamics_map(arm, samples: int):
    import casadi as ca

    q, qd, qdd = (ca.SX.sym(name, arm.n) for name in ("q", "qd", "qdd"))
    one = ca.Function("inverse_dynamics", [q, qd, qdd], [arm.inverse_dynamics(q, qd, qdd)])
    return one.map(samples)


def trial_energies(history, law, loop, *, reference_rate, reference_acceleration,
                   torque: np.ndarray | None) -> RobotEnergy:
    """V^j and the dissipation of every trial of a robot law's History on ``loop`` (its arm and L).

    Parameters
    ----------
    history : History
        Trials of ``law`` (``trials[j].in_trial`` holds ``z`` and, adaptive, ``theta``;
        ``params[j]["theta_hat"]`` the estimate at the start of trial j).
    law : RobotLaw
    loop : TwoDofLoop
        The loop the trials ran on: its arm gives u_l* and theta, its PD feedback L.
    reference_rate, reference_acceleration : (N, n) ndarray
    torque : (N, n) ndarray or None
        The repetitive disturbance torque ``d`` of ``M q'' + ... + d = u`` (the loop's input
        disturbance is ``-d``, :mod:`optilc.design.robot`).
    """
    arm, L, dt = loop.plant.arm, loop.feedback.L, loop.dt
    ideal = ideal_learning_input(arm, law, reference=history.reference, reference_rate=reference_rate,
                                 reference_acceleration=reference_acceleration, torque=torque)
    theta_true = arm.theta
    gamma = law.gamma_vector(theta_true.size)
    used = gamma > 0
    energies, dissipations, starts, ends = [], [], [], []
    for index, trial in enumerate(history.trials):
        residual = ideal - trial.u_ff
        learning = dt / (2 * law.beta) * float(np.sum(residual * np.linalg.solve(L, residual.T).T))
        adaptation = 0.0
        if law.adaptive:
            start = np.asarray(history.params[index]["theta_hat"], dtype=float)
            error = theta_true - start
            adaptation = 0.5 * float(np.sum(error[used] ** 2 / gamma[used]))
            starts.append(start)
            ends.append(trial.in_trial["theta"][-1])
        z = trial.in_trial["z"]
        energies.append(learning + adaptation)
        dissipations.append(dt * float(np.sum(z * (z @ L.T))))
    return RobotEnergy(energy=np.array(energies), dissipation=np.array(dissipations), theta_true=theta_true,
                       theta_start=np.array(starts) if law.adaptive else None,
                       theta_end=np.array(ends) if law.adaptive else None)


@dataclass(frozen=True)
class StepCheck:
    """Step-halving check of the integration: max |q(h) - q(h/2)| over a whole trial."""

    substeps: int
    dt: float
    max_change: float
    tolerance: float = STEP_TOLERANCE

    @property
    def passed(self) -> bool:
        return self.max_change < self.tolerance

    @property
    def step(self) -> float:
        """RK4 step, s."""
        return self.dt / self.substeps


def step_halving(built, law, history) -> StepCheck:
    """Repeat the last trial of ``history`` with 2 x the RK4 sub-steps (same inputs); the largest change of q.

    The trial is repeated without measurement noise or trial-varying disturbances; when the
    design has none, the last trial's own q is the coarse one.
    """
    loop, problem = built.loop, built.problem()
    quiet = built.disturbances.repetitive()
    in_trial = law.in_trial(problem)
    last = history.trials[-1]
    state = history.params[-1]["theta_hat"] if law.adaptive else np.zeros(0)
    signals = {"output_disturbance": quiet.output, "input_disturbance": quiet.input,
               "reference_rate": built.reference_rate, "reference_acceleration": built.reference_acceleration,
               "in_trial": in_trial, "in_trial_state": state}
    if not built.disturbances.varies_per_trial:
        coarse = last.y
    else:
        coarse = loop.simulate(last.u_ff, built.reference, **signals).y
    fine_loop = loop.with_plant(loop.plant.with_substeps(2 * loop.plant.substeps))
    fine = fine_loop.simulate(last.u_ff, built.reference, **signals).y
    return StepCheck(substeps=loop.plant.substeps, dt=loop.dt, max_change=float(np.max(np.abs(coarse - fine))))


@dataclass(frozen=True)
class RobotStudy:
    """The robot studies of one design: every law's trial energy and the integration check.

    Attributes
    ----------
    energies : dict of str to RobotEnergy
        Per law name (the primary law first, then the ``compare`` laws), on the design arm.
    step_check : StepCheck
        The primary law's last trial repeated with twice the RK4 sub-steps.
    trial_seconds : float
        Mean wall-clock time of one trial of the primary law on the design arm, s, without the
        native code's one-time compile or cache load (``compilation.seconds``).
    compilation : Compilation or None
        How the primary law's trial on the design arm ran (:mod:`optilc.models.compiled`):
        native code, compiled now or loaded from the cache, or the CasADi virtual machine and why.
    """

    energies: dict
    step_check: StepCheck
    trial_seconds: float
    compilation: object | None = None


def robot_study(built, history, schemes=None, *, trial_seconds: float) -> RobotStudy:
    """Energies of the primary law's ``history`` (and of every scheme's) and the step-halving check."""
    torque = None if built.disturbances.input is None else -built.disturbances.input
    laws = [(built.law, history)] + [(scheme.law, scheme.history) for scheme in (schemes or ())[1:]]
    energies = {law.name: trial_energies(trials, law, built.loop, reference_rate=built.reference_rate,
                                         reference_acceleration=built.reference_acceleration, torque=torque)
                for law, trials in laws}
    compilation = built.loop.trial_compilation(built.samples, built.law.in_trial(built.problem()))
    if compilation is not None and compilation.native:  # the first trial paid the one-time compile or load
        trial_seconds = max(float(trial_seconds) - compilation.seconds / (built.trials + 1), 0.0)
    return RobotStudy(energies=energies, step_check=step_halving(built, built.law, history),
                      trial_seconds=float(trial_seconds), compilation=compilation)
