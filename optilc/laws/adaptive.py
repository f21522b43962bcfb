"""Robot learning laws of [LSWT] (ILC-NOTES section 9): PD-type ILC, adaptive ILC, baseline.

All three run inside the loop ``u = u_f + u_c + u_l`` with the PD feedback ``u_f = L z``,
``z = e' + a e``, ``e = q_d - q`` (:class:`optilc.models.pd_feedback.PdFeedback` around a
:class:`optilc.models.manipulator.ManipulatorPlant`); they differ in the compensation ``u_c`` and
in what is carried from trial j to trial j+1. ``u_c`` and the adaptation are the laws' *in-trial
dynamics*: :meth:`RobotLaw.in_trial` gives the term the loop compiles into its CasADi step
(:mod:`optilc.simulation.loop`), with ``theta_hat`` as its state; ``u_l`` is the learned
feed-forward the generic experiment (:func:`optilc.simulation.experiment.run`) updates between
trials:

- ``pd_ilc``: ``u_c = 0``; ``u_l^{j+1} = Q(u_l^j + beta L z^j)`` (Q a zero-phase low-pass, or
  the identity);
- ``ailc`` (proposed): ``u_c = M(q) q_d'' + C(q, q') q_d' + G(q) + a (M(q) e' + C(q, q') e) +
  Y(q') theta_hat`` (M, C, G known, friction adapted), ``u_l^{j+1} = u_l^j + beta L z^j``,
  ``theta_hat' = Gamma Y(q')' z`` within the trial and ``theta_hat^{j+1}(0) = theta_hat^j(T)``;
- ``ailc_baseline`` (Choi and Lee 2000): ``u_c = (M(q) - M(q_d)) q_d'' + (C(q, q') -
  C(q_d, q_d')) q_d' + G(q) - G(q_d) + (Y(q') - Y(q_d')) theta_hat + a (M(q) e' + C(q, q') e)``,
  adapted with the regressor ``Y_e = Y(q') - Y(q_d')``; the learned ``u_l`` has to supply the
  whole inverse dynamics along the reference.

Sign of the adaptation (our derivation, checked by the tests). With the plant
``M q'' + C q' + G + Y theta + d = u`` and ``z = e' + a e``::

    M z' = M q_d'' + a M e' - M q''
         = M q_d'' + a M e' + C q' + G + Y theta + d - u,    C q' = C q_d' + a C e - C z,

so for the proposed ``u_c`` the closed loop is ``M z' + C z + L z = Y theta~ + d - u_l`` with
``theta~ = theta - theta_hat``. For ``W = z'Mz/2 + theta~' Gamma^{-1} theta~/2`` and
``M' - 2C`` skew-symmetric::

    W' = z'(M z' + M' z/2) - theta~' Gamma^{-1} theta_hat'
       = -z'Lz + z'(d - u_l) + theta~'(Y'z - Gamma^{-1} theta_hat'),

which the choice ``theta_hat' = + Gamma Y' z`` reduces to ``W' = -z'Lz + z'(d - u_l)``.
Across trials, with ``u~^j = u_l* - u_l^j`` (``u_l* = d`` for ailc) and
``u_l^{j+1} = u_l^j + beta L z^j``, the composite energy::

    V^j = 1/(2 beta) int_0^T u~^j' L^{-1} u~^j dt + theta~^j(0)' Gamma^{-1} theta~^j(0) / 2

changes by ``V^{j+1} - V^j = -(1 - beta/2) int z'Lz dt - z^j(T)'M z^j(T)/2 <= 0`` when
``z^j(0) = 0`` (each trial starts on the reference), ``L = L' > 0`` and ``0 < beta < 2``
(here ``0 < beta <= 1``). The argument is in continuous time; the loop runs at a 1 ms
sample time (zero-order hold), where it holds to O(dt); the tests check V^j on the designs.
For the baseline the same bookkeeping holds with ``u_l* = M(q_d) q_d'' + C(q_d, q_d') q_d' +
G(q_d) + F(q_d') + d`` up to the term ``(Y(q') - Y(q_d')) theta~``, which is what the baseline's
adaptation cancels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optilc.errors import SpecError
from optilc.laws.base import LearningLaw, Workspace
from optilc.laws.q_filter import ZeroPhaseLowPass

__all__ = ["LYAPUNOV_ARGUMENT", "Ailc", "AilcBaseline", "PdIlc", "RobotInTrial", "RobotLaw"]

#: The composite-energy argument of [LSWT] in one line (report and summary.json).
LYAPUNOV_ARGUMENT = (
    "W = z'Mz/2 + theta~' Gamma^-1 theta~/2 gives W' = -z'Lz + z'(u_l* - u_l) with theta_hat' = Gamma Y' z; "
    "with u_l^{j+1} = u_l^j + beta L z^j the composite energy V^j = 1/(2 beta) int (u_l* - u_l^j)' L^-1 "
    "(u_l* - u_l^j) dt + theta~^j(0)' Gamma^-1 theta~^j(0)/2 satisfies V^{j+1} - V^j <= -(1 - beta/2) int z'Lz dt")


@dataclass(frozen=True, eq=False)
class RobotInTrial:
    """In-trial dynamics of a robot law: the compensation ``u_c`` and ``theta_hat' = Gamma Y_a' z``.

    Compiled into the loop's step (:mod:`optilc.simulation.loop`); per sample, with the plant
    state ``x = [q; q']`` of the arm and the reference ``r = q_d``, ``r' = q_d'``, ``r'' = q_d''``::

        z = e' + a e,   u_c (see the module docstring),   theta_hat(k+1) = theta_hat(k) + dt Gamma Y_a' z

    The model terms ``M, C, G, Y`` are those of the *design* arm (what the controller knows);
    the trial integrates whichever arm the loop holds (an "actual" arm differs).

    The term sees the plant state (joint angles and rates as encoders and their differentiation
    give them) without measurement noise: noise enters the error ``e`` of z, not the model terms
    or ``e'``.

    Two terms of the same law object on the same arm, PD corner and sample time are equal, so a
    loop compiles their trial once (its cache is keyed by the term).

    Attributes
    ----------
    arm : PlanarManipulator
        The design arm.
    law : RobotLaw
    a : float
        Corner of the PD feedback, 1/s.
    dt : float
        Sample time, s.
    """

    arm: object
    law: RobotLaw
    a: float
    dt: float

    def _key(self) -> tuple:
        return id(self.arm), id(self.law), self.a, self.dt

    def __eq__(self, other) -> bool:
        return isinstance(other, RobotInTrial) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def states(self) -> int:
        """theta_hat (3n) for an adaptive law, none otherwise."""
        return self.arm.n_theta if self.law.adaptive else 0

    @property
    def recorded(self) -> tuple[tuple[str, int], ...]:
        """Per-sample signals the trial records: z, u_c and (adaptive laws) theta_hat."""
        n = self.arm.n
        return (("z", n), ("u_c", n)) + ((("theta", self.arm.n_theta),) if self.law.adaptive else ())

    def step(self, *, x, e, e_rate, r, r_rate, r_acc, s):
        """CasADi ``(u_c, theta_hat(k+1), [z; u_c; theta_hat(k)])`` of one sample."""
        import casadi as ca

        arm, law, n = self.arm, self.law, self.arm.n
        q, qd = x[:n], x[n:]
        z = e_rate + self.a * e
        if law.compensation == "none":
            return ca.SX.zeros(n), s, ca.vertcat(z, ca.SX.zeros(n), s)
        M, C, G, Y = arm.mass_matrix(q), arm.coriolis(q, qd), arm.gravity_torque(q), arm.friction_regressor(qd)
        if law.compensation == "model":
            u_c = M @ r_acc + C @ r_rate + G + self.a * (M @ e_rate + C @ e) + Y @ s
            Y_a = Y
        else:
            Md, Cd, Gd, Yd = (arm.mass_matrix(r), arm.coriolis(r, r_rate), arm.gravity_torque(r),
                              arm.friction_regressor(r_rate))
            Y_a = Y - Yd
            u_c = (M - Md) @ r_acc + (C - Cd) @ r_rate + G - Gd + Y_a @ s + self.a * (M @ e_rate + C @ e)
        gamma = ca.DM(law.gamma_vector(arm.n_theta))
        s_next = s + self.dt * gamma * (Y_a.T @ z)
        return u_c, s_next, ca.vertcat(z, u_c, s)


@dataclass(frozen=True)
class RobotLaw(LearningLaw):
    """A robot learning law: the cross-trial update of ``u_l`` and ``theta_hat``, and its in-trial dynamics.

    Parameters
    ----------
    beta : float
        Learning gain in (0, 1]: ``u_l^{j+1} = u_l^j + beta L z^j``.
    gamma : (p,) ndarray or None
        Diagonal of the adaptation gain Gamma (p = 3n friction parameters); None without
        adaptation.
    theta0 : (p,) ndarray or None
        theta_hat of trial 0 at t = 0 (default zeros).
    q_filter : ZeroPhaseLowPass or None
        Zero-phase low-pass applied to the updated learning input.
    """

    beta: float
    gamma: np.ndarray | None = None
    theta0: np.ndarray | None = None
    q_filter: ZeroPhaseLowPass | None = None

    #: Law name as in specs and summary.json.
    name = "robot"
    #: "none", "model" (proposed) or "baseline": which u_c the trial computes.
    compensation = "none"
    #: The convergence argument (None: the law has none) and what it assumes.
    argument: ClassVar[str | None] = None
    assumptions: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_spec(cls, section) -> RobotLaw:
        """From a ``learning: {law: pd_ilc | ailc | ailc_baseline, beta, gamma, theta0, q_filter}`` section."""
        q = None
        if section.q_filter is not None:
            q = ZeroPhaseLowPass(cutoff=section.q_filter.cutoff, order=section.q_filter.order)
        if not hasattr(section, "gamma"):  # pd_ilc: no adaptation
            return cls(beta=section.beta, q_filter=q)
        gamma = np.atleast_1d(np.asarray(section.gamma, dtype=float))
        theta0 = None if section.theta0 is None else np.asarray(section.theta0, dtype=float)
        return cls(beta=section.beta, gamma=gamma, theta0=theta0, q_filter=q)

    def __post_init__(self):
        if not (np.isfinite(self.beta) and 0 < self.beta <= 1):
            raise SpecError(f"expected a learning gain in (0, 1], got {self.beta!r}", path="learning.beta")
        if self.gamma is not None:
            gamma = np.asarray(self.gamma, dtype=float).reshape(-1)
            if not np.all(np.isfinite(gamma)) or np.any(gamma < 0):
                raise SpecError(f"expected adaptation gains >= 0, got {gamma.tolist()}", path="learning.gamma")
            object.__setattr__(self, "gamma", gamma)
        if self.theta0 is not None:
            object.__setattr__(self, "theta0", np.asarray(self.theta0, dtype=float).reshape(-1))

    @property
    def adaptive(self) -> bool:
        return self.gamma is not None

    def initial_theta(self, p: int) -> np.ndarray:
        """(p,) theta_hat^0(0)."""
        if self.theta0 is None:
            return np.zeros(p)
        if self.theta0.size != p:
            raise SpecError(f"expected {p} initial estimates (3 per joint), got {self.theta0.size}",
                            path="learning.theta0")
        return self.theta0.copy()

    def gamma_vector(self, p: int) -> np.ndarray:
        """(p,) diagonal of Gamma (zeros without adaptation)."""
        if self.gamma is None:
            return np.zeros(p)
        if self.gamma.size == 1:
            return np.full(p, self.gamma[0])
        if self.gamma.size == 3 and p % 3 == 0:
            return np.tile(self.gamma, p // 3)
        if self.gamma.size != p:
            raise SpecError(f"expected 1, 3 or {p} adaptation gains, got {self.gamma.size}", path="learning.gamma")
        return self.gamma.copy()

    def next_learning_input(self, u_l: np.ndarray, z: np.ndarray, L: np.ndarray) -> np.ndarray:
        """(N, n) ``u_l^{j+1} = Q(u_l^j + beta L z^j)`` from (N, n) u_l^j and z^j."""
        updated = u_l + self.beta * z @ np.asarray(L).T
        return self.q_filter.apply(updated) if self.q_filter is not None else updated

    def next_theta(self, theta_end: np.ndarray) -> np.ndarray:
        """theta_hat^{j+1}(0) = theta_hat^j(T)."""
        return np.array(theta_end, dtype=float)

    # -----------------------------------------------------------------------------------------
    # The learning-law interface of the generic experiment
    # -----------------------------------------------------------------------------------------

    #: No lifted model: the certificate is the composite-energy argument (energy_certificate).
    nonlinear = True
    energy_certificate = True

    def init(self, problem) -> Workspace:
        """Check the loop (an arm under PD feedback) and start ``theta_hat`` at ``theta0``."""
        loop = problem.loop
        arm = getattr(loop.plant, "arm", None)
        if arm is None or not loop.uses_error_rate:
            raise SpecError(f"{self.name} learning needs a planar manipulator (plant.kind: planar_manipulator) "
                            "under PD feedback (feedback: {L, a})", path="learning.law")
        if problem.reference_rate is None or problem.reference_acceleration is None:
            raise SpecError(f"{self.name} learning needs the reference rate and acceleration of the motion",
                            path="task")
        self.gamma_vector(arm.n_theta)
        workspace = Workspace(samples=problem.samples, delay=0, window=problem.samples)
        workspace.data.update(theta0=self.initial_theta(arm.n_theta), L=loop.feedback.L)
        return workspace

    def in_trial(self, problem) -> RobotInTrial:
        """The in-trial dynamics on the design arm of ``problem``."""
        loop = problem.loop
        return RobotInTrial(arm=loop.plant.arm, law=self, a=loop.feedback.a, dt=loop.dt)

    def in_trial_state(self, workspace: Workspace) -> np.ndarray:
        """theta_hat at the start of the next trial (empty for a non-adaptive law)."""
        return workspace.data["theta0"] if self.adaptive else np.zeros(0)

    def update(self, workspace: Workspace, u: np.ndarray, e: np.ndarray, *, trial=None) -> np.ndarray:
        """``u_l^{j+1} = Q(u_l^j + beta L z^j)``; ``theta_hat^{j+1}(0) = theta_hat^j(T)``.

        Needs the trial record (``trial.in_trial``: ``z`` and ``theta`` of the in-trial dynamics).
        """
        if trial is None or trial.in_trial is None:
            raise SpecError(f"{self.name} learning updates from z = e' + a e of the trial: pass the trial record",
                            path="learning.law")
        if self.adaptive:
            workspace.data["theta0"] = self.next_theta(trial.in_trial["theta"][-1])
        return self.next_learning_input(u, trial.in_trial["z"], workspace.data["L"])

    def state(self, workspace: Workspace) -> dict | None:
        """theta_hat at the start of the trial about to run (adaptive laws)."""
        return {"theta_hat": workspace.data["theta0"].copy()} if self.adaptive else None

    def linear_model(self, problem):
        raise SpecError(f"{self.name} learning has no lifted linear model: its convergence argument is the "
                        "composite energy V^j (ILC-NOTES section 9)", path="learning.law")

    def parameters(self) -> dict:
        """The law's parameters as plain data (summary.json)."""
        out = {"beta": float(self.beta)}
        if self.gamma is not None:
            out["gamma"] = self.gamma.tolist()
        if self.theta0 is not None:
            out["theta0"] = self.theta0.tolist()
        if self.q_filter is not None:
            out["q_filter"] = {"cutoff": self.q_filter.cutoff, "order": self.q_filter.order}
        return out


@dataclass(frozen=True)
class PdIlc(RobotLaw):
    """Standard PD-type ILC with a Q-filter: ``u_l <- Q(u_l + beta L z)``, no compensation."""

    name = "pd_ilc"
    compensation = "none"
    assumptions = ("no adaptation: friction F(q') enters u_l* only along the reference; the state-dependent "
                   "difference F(q') - F(q_d') is not covered by a certificate", "L = L' > 0, 0 < beta <= 1")

    def __post_init__(self):
        if self.gamma is not None:
            raise SpecError("PD-type ILC does not adapt: expected no gamma", path="learning.gamma")
        super().__post_init__()


@dataclass(frozen=True)
class Ailc(RobotLaw):
    """Proposed adaptive ILC of [LSWT]: known M, C (and G), adapted friction, learned u_l."""

    name = "ailc"
    compensation = "model"
    argument = LYAPUNOV_ARGUMENT
    assumptions = ("M(q), C(q, q') (and G) known exactly; only the friction parameters theta are unknown",
                   "vst and vcoul known (friction linear in theta)", "d(t) repetitive (the same every trial)",
                   "every trial starts on the reference (z(0) = 0)", "L = L' > 0, 0 < beta <= 1",
                   "continuous-time argument; the loop runs sampled (zero-order hold), where it holds to O(dt)")

    def __post_init__(self):
        if self.gamma is None:
            object.__setattr__(self, "gamma", np.array([1.0]))
        super().__post_init__()


@dataclass(frozen=True)
class AilcBaseline(RobotLaw):
    """Baseline adaptive input of Choi and Lee (2000), [LSWT] appendix."""

    name = "ailc_baseline"
    compensation = "baseline"
    argument = LYAPUNOV_ARGUMENT
    assumptions = ("M, C known; u_l* = M(q_d) q_d'' + C(q_d, q_d') q_d' + G(q_d) + F(q_d') + d is repetitive",
                   "the argument needs the term (Y(q') - Y(q_d')) theta~ to be cancelled by the adaptation",
                   "every trial starts on the reference (z(0) = 0)", "L = L' > 0, 0 < beta <= 1")

    def __post_init__(self):
        if self.gamma is None:
            object.__setattr__(self, "gamma", np.array([1.0]))
        super().__post_init__()
