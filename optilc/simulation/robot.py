"""The robot experiment: trials of a planar arm under PD feedback, compensation and learning.

One trial is one call of a compiled CasADi Function (``mapaccum`` over the samples, no Python
loop over samples). Per sample k (1 kHz controller, zero-order hold, t_k = k dt)::

    e_k = q_d(t_k) - q_k,  z_k = e'_k + a e_k,  u_f = L z_k,  u = u_f + u_c + u_l[k]
    theta_hat_{k+1} = theta_hat_k + dt Gamma Y_a(.)' z_k          (theta_hat' = Gamma Y' z)
    x_{k+1} = RK4 of the arm with u + (held) over `substeps` steps of dt/substeps,

with ``u_c`` and the adaptation regressor ``Y_a`` of the law (:mod:`optilc.laws.adaptive`).
theta_hat is a state of the simulation; :func:`run_schemes` carries it across trials
(``theta_hat^{j+1}(0) = theta_hat^j(T)``) and updates ``u_l`` between trials.

Stribeck friction with a small Coulomb velocity is stiff (ILC-NOTES section 9):
:func:`step_halving` repeats a trial with twice the sub-steps and reports the largest change
of q, which must stay below 1e-5 rad.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from optilc.errors import SolverFailure, SpecError
from optilc.models.manipulator import PlanarManipulator
from optilc.models.trajectories import JointTrajectory

if TYPE_CHECKING:  # the law is used through its attributes; simulation imports no law
    from optilc.laws.adaptive import RobotLaw

__all__ = ['RobotTrial', 'SchemeResult', 'StepCheck', 'TrialSimulator', 'TrialSummary', 'ideal_learning_input', 'run_scheme', 'run_schemes', 'step_halving', 'trial_energy']

#: Largest change of q (rad) allowed when the integration step is halved.
STEP_TOLERANCE = 1e-5


def _as_matrix(gain, n: int, path: str) -> np.ndarray:
    """A scalar, a per-joint list (diagonal) or an (n, n) matrix -> (n, n) ndarray."""
    array = np.asarray(gain, dtype=float)
    if array.ndim == 0:
        array = np.eye(n) * float(array)
    elif array.ndim == 1 or (array.ndim == 2 and array.shape[0] == 1 and n > 1):
        array = array.reshape(-1)
        if array.size != n:
            raise SpecError(f"expected 1, {n} or {n}x{n} gains, got {array.size}", path=path)
        array = np.diag(array)
    if array.shape != (n, n):
        raise SpecError(f"expected an {n}x{n} gain matrix, got shape {array.shape}", path=path)
    if not np.allclose(array, array.T) or np.linalg.eigvalsh(array).min() <= 0:
        raise SpecError(f"expected a symmetric positive definite gain (L > 0), got {array.tolist()}", path=path)
    return array


@dataclass(frozen=True, eq=False)
class TrialSimulator:
    """The compiled trial of one law on one arm and reference.

    Parameters
    ----------
    plant : PlanarManipulator
    trajectory : JointTrajectory
        Reference q_d, q_d', q_d'' (N, n) at the sample times.
    law : RobotLaw
        Selects u_c and the adaptation (the gains Gamma are read from it).
    L : (n, n) ndarray
        Feedback gain, N m s/rad (symmetric positive definite).
    a : float
        z = e' + a e, 1/s (> 0).
    substeps : int
        RK4 steps per sample.
    """

    plant: PlanarManipulator
    trajectory: JointTrajectory
    law: RobotLaw
    L: np.ndarray
    a: float
    substeps: int = 1
    function: ca.Function = field(init=False, repr=False)
    build_time: float = field(init=False)

    def __post_init__(self):
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise SpecError(f"expected an integer >= 1, got {self.substeps!r}", path="task.substeps")
        if not self.a > 0:
            raise SpecError(f"expected a > 0 (1/s), got {self.a!r}", path="feedback.a")
        started = time.perf_counter()
        object.__setattr__(self, "function", _trial_function(self))
        object.__setattr__(self, "build_time", time.perf_counter() - started)

    def run(self, u_l: np.ndarray, theta0: np.ndarray, disturbance: np.ndarray | None = None) -> "RobotTrial":
        """Simulate one trial.

        Parameters
        ----------
        u_l : (N, n) ndarray
            Learned input per sample, N m.
        theta0 : (3n,) ndarray
            theta_hat at t = 0.
        disturbance : (N, n) ndarray or None
            Repetitive disturbance torque d(t_k), N m (held over each sample).

        Returns
        -------
        RobotTrial
        """
        ref = self.trajectory
        n, N = self.plant.n, ref.samples
        d = np.zeros((N, n)) if disturbance is None else np.asarray(disturbance, dtype=float)
        columns = np.hstack([ref.q, ref.qd, ref.qdd, np.asarray(u_l, dtype=float), d]).T
        x0 = np.concatenate([ref.q[0], ref.qd[0], np.asarray(theta0, dtype=float)])
        started = time.perf_counter()
        _, out = self.function(x0, columns)
        elapsed = time.perf_counter() - started
        out = np.asarray(out).T
        p = self.plant.n_theta
        q, qd, z = out[:, :n], out[:, n:2 * n], out[:, 2 * n:3 * n]
        u_f, u_c, theta = out[:, 3 * n:4 * n], out[:, 4 * n:5 * n], out[:, 5 * n:5 * n + p]
        if not np.all(np.isfinite(out)):
            raise SolverFailure(f"the {self.law.name} trial diverged (non-finite state) with {self.substeps} RK4 "
                                f"sub-step(s) per {ref.dt:g} s sample: raise task.substeps")
        return RobotTrial(q=q, qd=qd, e=ref.q - q, z=z, u_f=u_f, u_c=u_c, u_l=np.array(u_l, dtype=float),
                          theta=theta, dt=ref.dt, seconds=elapsed)


def _trial_function(sim: TrialSimulator) -> ca.Function:
    """``(x0, inputs (5n, N)) -> (x_end, outputs (5n + p, N))`` compiled over the whole trial."""
    plant, law = sim.plant, sim.law
    n, p, dt = plant.n, plant.n_theta, sim.trajectory.dt
    L = ca.DM(sim.L)
    gamma = ca.DM(law.gamma_vector(p))
    x = ca.SX.sym("x", 2 * n + p)
    w = ca.SX.sym("w", 5 * n)
    q, qd, theta = x[:n], x[n:2 * n], x[2 * n:]
    qr, qdr, qddr, u_l, d = (w[i * n:(i + 1) * n] for i in range(5))
    e, ed = qr - q, qdr - qd
    z = ed + sim.a * e
    u_f = L @ z
    M, C, G, Y = plant.mass_matrix(q), plant.coriolis(q, qd), plant.gravity_torque(q), plant.friction_regressor(qd)
    if law.compensation == "model":
        u_c = M @ qddr + C @ qdr + G + sim.a * (M @ ed + C @ e) + Y @ theta
        Y_a = Y
    elif law.compensation == "baseline":
        Md, Cd, Gd, Yd = (plant.mass_matrix(qr), plant.coriolis(qr, qdr), plant.gravity_torque(qr),
                          plant.friction_regressor(qdr))
        Y_a = Y - Yd
        u_c = (M - Md) @ qddr + (C - Cd) @ qdr + G - Gd + Y_a @ theta + sim.a * (M @ ed + C @ e)
    else:
        u_c = ca.SX.zeros(n)
        Y_a = ca.SX.zeros(n, p)
    u = u_f + u_c + u_l
    theta_next = theta + dt * gamma * (Y_a.T @ z)
    # Plant: RK4 sub-steps with the torque held over the sample (zero-order hold).
    state = ca.vertcat(q, qd)
    h = dt / sim.substeps
    xdot = plant.dynamics
    for _ in range(sim.substeps):
        k1 = xdot(state, u, d)
        k2 = xdot(state + h / 2 * k1, u, d)
        k3 = xdot(state + h / 2 * k2, u, d)
        k4 = xdot(state + h * k3, u, d)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("robot_step", [x, w], [ca.vertcat(state, theta_next), ca.vertcat(q, qd, z, u_f, u_c, theta)])
    return step.mapaccum("robot_trial", sim.trajectory.samples)


@dataclass(frozen=True, eq=False)
class RobotTrial:
    """Record of one trial, per sample k = 0..N-1 (SI units).

    Attributes
    ----------
    q, qd : (N, n) ndarray
        Joint angles (rad) and velocities (rad/s) at t_k.
    e, z : (N, n) ndarray
        Tracking error q_d - q (rad) and z = e' + a e (rad/s).
    u_f, u_c, u_l : (N, n) ndarray
        Feedback, compensation (adaptive) and learned torques, N m.
    theta : (N, 3n) ndarray
        theta_hat(t_k).
    dt : float
        Sample time, s.
    seconds : float
        Wall-clock time of the compiled trial call.
    """

    q: np.ndarray
    qd: np.ndarray
    e: np.ndarray
    z: np.ndarray
    u_f: np.ndarray
    u_c: np.ndarray
    u_l: np.ndarray
    theta: np.ndarray
    dt: float
    seconds: float

    @property
    def error_norm(self) -> float:
        """2-norm of the (N n) error vector over all joints, rad."""
        return float(np.linalg.norm(self.e))

    @property
    def error_rms(self) -> float:
        return float(np.sqrt(np.mean(self.e ** 2)))

    @property
    def error_max(self) -> float:
        return float(np.max(np.abs(self.e)))

    @property
    def feedback_norm(self) -> float:
        """2-norm of the feedback torque over all samples and joints, N m."""
        return float(np.linalg.norm(self.u_f))

    @property
    def joint_error_max(self) -> np.ndarray:
        """(n,) largest |e_i| per joint, rad."""
        return np.max(np.abs(self.e), axis=0)

    @property
    def joint_error_rms(self) -> np.ndarray:
        return np.sqrt(np.mean(self.e ** 2, axis=0))


@dataclass(frozen=True, eq=False)
class TrialSummary:
    """Scalars of trial j: error measures, trial energy V^j and the estimates at both ends."""

    trial: int
    error_norm: float
    error_rms: float
    error_max: float
    feedback_norm: float
    joint_error_max: tuple
    energy: float
    dissipation: float
    theta_start: tuple
    theta_end: tuple
    seconds: float


@dataclass(frozen=True, eq=False)
class SchemeResult:
    """All trials of one law: per-trial summaries and the first and last full records.

    Attributes
    ----------
    law : RobotLaw
    trials : tuple of TrialSummary
        Trial 0 (before any learning) to trial K.
    first, last : RobotTrial
        Records of trial 0 and trial K.
    theta_true : (3n,) ndarray
        True friction parameters of the arm.
    ideal_input : (N, n) ndarray
        u_l*, the learned input the energy V^j measures against (see laws.adaptive).
    build_time : float
        Seconds spent building the CasADi trial function.
    """

    law: RobotLaw
    trials: tuple
    first: RobotTrial
    last: RobotTrial
    theta_true: np.ndarray
    ideal_input: np.ndarray
    build_time: float

    def series(self, name: str) -> np.ndarray:
        """(K+1,) per-trial values of a TrialSummary field."""
        return np.array([getattr(t, name) for t in self.trials], dtype=float)


def ideal_learning_input(plant: PlanarManipulator, trajectory: JointTrajectory, law: RobotLaw,
                         disturbance: np.ndarray | None) -> np.ndarray:
    """(N, n) u_l*: d for the proposed law; the inverse dynamics along q_d plus d otherwise."""
    N, n = trajectory.samples, plant.n
    d = np.zeros((N, n)) if disturbance is None else np.asarray(disturbance, dtype=float)
    if law.compensation == "model":
        return d.copy()
    return _inverse_dynamics_map(plant, N)(trajectory.q.T, trajectory.qd.T, trajectory.qdd.T).full().T + d


@lru_cache(maxsize=8)
def _inverse_dynamics_map(plant: PlanarManipulator, samples: int) -> ca.Function:
    q, qd, qdd = (ca.SX.sym(name, plant.n) for name in ("q", "qd", "qdd"))
    one = ca.Function("inverse_dynamics", [q, qd, qdd], [plant.inverse_dynamics(q, qd, qdd)])
    return one.map(samples)


def trial_energy(trial: RobotTrial, *, law: RobotLaw, L: np.ndarray, ideal: np.ndarray,
                 theta_true: np.ndarray, theta_start: np.ndarray) -> tuple[float, float]:
    """Composite energy V^j and dissipation int z'Lz dt of one trial (laws.adaptive docstring).

    ``V^j = dt/(2 beta) sum_k u~_k' L^-1 u~_k + theta~(0)' Gamma^-1 theta~(0)/2`` with
    ``u~ = u_l* - u_l^j``; the parameter term is left out for a non-adaptive law and for
    parameters with Gamma_i = 0.
    """
    residual = ideal - trial.u_l
    learning = trial.dt / (2 * law.beta) * float(np.sum(residual * np.linalg.solve(L, residual.T).T))
    adaptation = 0.0
    if law.adaptive:
        gamma = law.gamma_vector(theta_true.size)
        error = theta_true - theta_start
        used = gamma > 0
        adaptation = 0.5 * float(np.sum(error[used] ** 2 / gamma[used]))
    dissipation = trial.dt * float(np.sum(trial.z * (trial.z @ L.T)))
    return learning + adaptation, dissipation


def run_scheme(plant: PlanarManipulator, trajectory: JointTrajectory, law: RobotLaw, *, L, a: float,
               trials: int, substeps: int = 1, disturbance: np.ndarray | None = None,
               progress=None) -> SchemeResult:
    """Run trials 0..K of one law (trial 0 with u_l = 0 and theta_hat = theta0).

    Parameters
    ----------
    plant, trajectory, law
        The arm, the reference and the law.
    L : float, (n,) or (n, n) array_like
        Feedback gain, N m s/rad.
    a : float
        z = e' + a e, 1/s.
    trials : int
        K, the number of learning trials after trial 0.
    substeps : int
        RK4 steps per sample.
    disturbance : (N, n) ndarray or None
        Repetitive disturbance torque, N m.
    progress : callable or None
        Called with a message after each trial.

    Returns
    -------
    SchemeResult
    """
    L = _as_matrix(L, plant.n, "feedback.L")
    sim = TrialSimulator(plant=plant, trajectory=trajectory, law=law, L=L, a=float(a), substeps=substeps)
    N, n, p = trajectory.samples, plant.n, plant.n_theta
    ideal = ideal_learning_input(plant, trajectory, law, disturbance)
    u_l, theta0 = np.zeros((N, n)), law.initial_theta(p)
    summaries, first, trial = [], None, None
    for j in range(trials + 1):
        trial = sim.run(u_l, theta0, disturbance)
        first = trial if first is None else first
        energy, dissipation = trial_energy(trial, law=law, L=L, ideal=ideal, theta_true=plant.theta,
                                           theta_start=theta0)
        summaries.append(TrialSummary(
            trial=j, error_norm=trial.error_norm, error_rms=trial.error_rms, error_max=trial.error_max,
            feedback_norm=trial.feedback_norm, joint_error_max=tuple(trial.joint_error_max.tolist()),
            energy=energy, dissipation=dissipation, theta_start=tuple(theta0.tolist()),
            theta_end=tuple(trial.theta[-1].tolist()), seconds=trial.seconds))
        if progress is not None:
            progress(f"{law.name} trial {j}: error 2-norm {trial.error_norm:.4g} rad, max {trial.error_max:.3g} rad, "
                     f"V {energy:.4g} ({trial.seconds:.2f} s)")
        if j < trials:
            u_l = law.next_learning_input(u_l, trial.z, L)
            theta0 = law.next_theta(trial.theta[-1]) if law.adaptive else theta0
    return SchemeResult(law=law, trials=tuple(summaries), first=first, last=trial, theta_true=plant.theta,
                        ideal_input=ideal, build_time=sim.build_time)


def run_schemes(plant: PlanarManipulator, trajectory: JointTrajectory, laws, *, L, a: float, trials: int,
                substeps: int = 1, disturbance: np.ndarray | None = None, progress=None) -> tuple:
    """:func:`run_scheme` for each law on the same arm, reference and disturbance.

    Returns
    -------
    tuple of SchemeResult
        In the order of ``laws``.
    """
    return tuple(run_scheme(plant, trajectory, law, L=L, a=a, trials=trials, substeps=substeps,
                            disturbance=disturbance, progress=progress) for law in laws)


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


def step_halving(plant: PlanarManipulator, trajectory: JointTrajectory, law: RobotLaw, *, L, a: float,
                 substeps: int, u_l: np.ndarray | None = None, theta0: np.ndarray | None = None,
                 disturbance: np.ndarray | None = None, coarse_q: np.ndarray | None = None) -> StepCheck:
    """Repeat one trial with 2 x substeps (same inputs) and report the largest change of q, rad.

    ``coarse_q`` (N, n), the q of the trial already run with ``substeps`` and these inputs,
    saves simulating it again.
    """
    L = _as_matrix(L, plant.n, "feedback.L")
    N = trajectory.samples
    u_l = np.zeros((N, plant.n)) if u_l is None else u_l
    theta0 = law.initial_theta(plant.n_theta) if theta0 is None else theta0
    if coarse_q is None:
        coarse = TrialSimulator(plant=plant, trajectory=trajectory, law=law, L=L, a=a, substeps=substeps)
        coarse_q = coarse.run(u_l, theta0, disturbance).q
    fine = TrialSimulator(plant=plant, trajectory=trajectory, law=law, L=L, a=a, substeps=2 * substeps)
    q_fine = fine.run(u_l, theta0, disturbance).q
    return StepCheck(substeps=substeps, dt=trajectory.dt, max_change=float(np.max(np.abs(coarse_q - q_fine))))
