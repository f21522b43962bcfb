"""Robot learning laws in the generic loop (optilc.laws.adaptive, optilc.studies.robot).

- The arm is a plant of the same TwoDofLoop as every other plant; the laws' compensation and
  adaptation are in-trial dynamics compiled into its step. That compiled trial equals a plain
  numpy/scipy re-simulation of the same sampled loop
  (Python loop over samples, controller in numpy, arm by solve_ivp DOP853 at rtol 1e-11).
- The adaptation sign derived in optilc.laws.adaptive: W = z'Mz/2 + theta~'Gamma^-1 theta~/2
  does not increase within a trial (d = 0, u_l = 0), and does blow up with the opposite sign.
- Estimates approach the true friction parameters on a persistently exciting 1-link motion.
- On designs/robot_ailc_3dof.yaml the proposed scheme ends clearly below the baseline and
  PD-type ILC, and its trial energy V^j does not increase (the [LSWT] claims; our arm's numbers).
- Step halving: a light arm needs many RK4 sub-steps (ILC-NOTES section 9, stiffness).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from optilc import design, spec, studies
from optilc.errors import SpecError
from optilc.laws.adaptive import Ailc, AilcBaseline, PdIlc
from optilc.laws.q_filter import ZeroPhaseLowPass
from optilc.models.manipulator import ManipulatorPlant, PlanarManipulator
from optilc.models.pd_feedback import PdFeedback
from optilc.models.trajectories import minimum_jerk
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.studies.robot import STEP_TOLERANCE

REPO = Path(__file__).resolve().parents[1]
ONE_LINK_FRICTION = dict(fbrk=2.0, fc=1.5, f=0.8, vst=0.1, vcoul=0.05)


@pytest.fixture(scope="module")
def one_link():
    return PlanarManipulator(masses=[2.0], lengths=[0.5], rotor_inertia=[0.2], friction=[ONE_LINK_FRICTION])


@pytest.fixture(scope="module")
def two_link():
    return PlanarManipulator(masses=[3.0, 1.5], lengths=[0.4, 0.3], rotor_inertia=[0.4, 0.1],
                             friction=[dict(fbrk=2.0, fc=1.5, f=1.0, vst=0.1, vcoul=0.05),
                                       dict(fbrk=1.0, fc=0.7, f=0.4, vst=0.1, vcoul=0.05)])


def _loop(arm, traj, *, L, a, substeps):
    """The arm in its PD loop, every trial starting on the motion."""
    plant = ManipulatorPlant(arm=arm, dt=traj.dt, substeps=substeps, initial_state=np.r_[traj.q[0], traj.qd[0]])
    return TwoDofLoop(plant=plant, feedback=PdFeedback(L=L, a=a, dt=traj.dt, channels=arm.n))


class _Trial:
    """One compiled trial of the loop with a law's in-trial dynamics: q, z and theta_hat per sample."""

    def __init__(self, arm, traj, law, *, L, a, substeps):
        self.loop, self.traj, self.law = _loop(arm, traj, L=L, a=a, substeps=substeps), traj, law
        problem = LearningProblem(loop=self.loop, samples=traj.samples, reference=traj.q,
                                  reference_rate=traj.qd, reference_acceleration=traj.qdd)
        self.term = law.in_trial(problem)

    def run(self, u_l, theta0, d=None):
        record = self.loop.simulate(u_l, self.traj.q, input_disturbance=None if d is None else -d,
                                    reference_rate=self.traj.qd, reference_acceleration=self.traj.qdd,
                                    in_trial=self.term, in_trial_state=theta0 if self.law.adaptive else None)
        return SimpleNamespace(q=record.y, z=record.in_trial["z"], theta=record.in_trial.get("theta"))


def _python_trial(arm, traj, law, *, L, a, u_l, theta0, d):
    """The sampled loop of optilc.simulation.robot written out in numpy, the arm integrated by scipy."""
    n, p, dt = arm.n, arm.n_theta, traj.dt
    gamma = law.gamma_vector(p)
    x = np.concatenate([traj.q[0], traj.qd[0]])
    theta = np.array(theta0, dtype=float)
    q_out = np.zeros((traj.samples, n))
    for k in range(traj.samples):
        q, qd = x[:n], x[n:]
        q_out[k] = q
        e, ed = traj.q[k] - q, traj.qd[k] - qd
        z = ed + a * e
        M, C, Y = arm.mass_matrix(q), arm.coriolis(q, qd), arm.friction_regressor(qd)
        G = arm.gravity_torque(q)
        if law.compensation == "model":
            u_c, Y_a = M @ traj.qdd[k] + C @ traj.qd[k] + G + a * (M @ ed + C @ e) + Y @ theta, Y
        elif law.compensation == "baseline":
            Md, Cd = arm.mass_matrix(traj.q[k]), arm.coriolis(traj.q[k], traj.qd[k])
            Gd = arm.gravity_torque(traj.q[k])
            Y_a = Y - arm.friction_regressor(traj.qd[k])
            u_c = (M - Md) @ traj.qdd[k] + (C - Cd) @ traj.qd[k] + G - Gd + Y_a @ theta + a * (M @ ed + C @ e)
        else:
            u_c, Y_a = np.zeros(n), np.zeros((n, p))
        u = L @ z + u_c + u_l[k]
        theta = theta + dt * gamma * (Y_a.T @ z)
        sol = solve_ivp(lambda _, s: np.concatenate([s[n:], arm.forward_dynamics(s[:n], s[n:], u, d[k])]),
                        (0.0, dt), x, method="DOP853", rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
    return q_out, theta


@pytest.mark.parametrize("gravity", [0.0, 9.81], ids=["horizontal", "vertical"])
@pytest.mark.parametrize("law", [Ailc(beta=0.5, gamma=[20.0, 10.0, 10.0]), AilcBaseline(beta=0.5, gamma=10.0),
                                 PdIlc(beta=0.5)], ids=lambda law: law.name)
def test_compiled_trial_equals_a_python_scipy_simulation(two_link, law, gravity):
    if gravity:
        two_link = PlanarManipulator(masses=[3.0, 1.5], lengths=[0.4, 0.3], rotor_inertia=[0.4, 0.1],
                                     friction=two_link.joint_friction, gravity=gravity)
    traj = minimum_jerk([[0.0, 0.0], [0.6, -0.8]], [0.3], [0.05, 0.05], dt=0.001)
    rng = np.random.default_rng(4)
    u_l = 0.2 * rng.standard_normal((traj.samples, 2))
    d = np.column_stack([0.3 * np.sin(3 * traj.t), 0.1 * np.ones(traj.samples)])
    theta0 = np.full(6, 0.5)
    L = np.diag([20.0, 8.0])
    trial = _Trial(two_link, traj, law, L=L, a=10.0, substeps=4).run(u_l, theta0, d)
    q_ref, theta_end = _python_trial(two_link, traj, law, L=L, a=10.0, u_l=u_l, theta0=theta0, d=d)
    # RK4 with 0.25 ms steps against DOP853 at 1e-11: agreement to ~1e-10 rad on this smooth
    # 0.4 s motion; a wrong sign or index in u_c or the adaptation shows at 1e-3 or more.
    np.testing.assert_allclose(trial.q, q_ref, atol=1e-8)
    # theta(T) of the record is the estimate at the last sample, the reference's one update later.
    if law.adaptive:
        assert trial.theta.shape == (traj.samples, 6)
        np.testing.assert_allclose(trial.theta[0], theta0)
        assert np.all(np.isfinite(theta_end))
    else:
        assert trial.theta is None


def _lyapunov(arm, trial, gamma):
    kinetic = np.array([0.5 * z @ arm.mass_matrix(q) @ z for z, q in zip(trial.z, trial.q)])
    return kinetic + 0.5 * np.sum((arm.theta - trial.theta) ** 2 / gamma, axis=1)


class _WrongSign(Ailc):
    """theta_hat' = -Gamma Y' z: the sign the Lyapunov argument rules out."""

    def gamma_vector(self, p):
        return -super().gamma_vector(p)


def test_adaptation_sign_makes_w_non_increasing(one_link):
    traj = minimum_jerk([[0.0], [1.0], [-0.5], [0.0]], [1.0, 1.5, 1.0], 0.2, dt=0.001)
    N = traj.samples
    law = Ailc(beta=0.5, gamma=[5.0, 20.0, 20.0])
    gamma = law.gamma_vector(3)
    sim = _Trial(one_link, traj, law, L=np.array([[5.0]]), a=10.0, substeps=2)
    W = _lyapunov(one_link, sim.run(np.zeros((N, 1)), np.zeros(3)), gamma)
    # Continuous time: W' = -z'Lz <= 0 (d = 0, u_l = 0). Sampled at 1 ms the per-sample increase
    # may be O(dt^2) positive; measured here < 1e-6 against W(0) ~ 0.2.
    assert np.max(np.diff(W)) < 1e-5 * W[0]
    assert W[-1] < 0.9 * W[0]
    wrong = _Trial(one_link, traj, _WrongSign(beta=0.5, gamma=[5.0, 20.0, 20.0]), L=np.array([[5.0]]), a=10.0,
                   substeps=2)
    W_wrong = _lyapunov(one_link, wrong.run(np.zeros((N, 1)), np.zeros(3)), gamma)
    assert W_wrong[-1] > 10 * W[0]


def test_estimates_approach_the_true_friction_on_an_exciting_motion(one_link):
    # Moves of several sizes and speeds in both directions: the Stribeck, Coulomb and viscous
    # regressors are excited independently (|v| from 0 to ~1.3 rad/s, many zero crossings).
    traj = minimum_jerk([[0.0], [0.3], [-0.2], [1.0], [-0.1], [0.15], [-1.0], [0.0]],
                        [1.0, 1.5, 2.0, 1.5, 2.0, 2.0, 1.5], 0.2, dt=0.001)
    law = Ailc(beta=0.5, gamma=[200.0, 20.0, 20.0])
    sim = _Trial(one_link, traj, law, L=np.array([[5.0]]), a=10.0, substeps=1)
    theta, errors = law.initial_theta(3), []
    for _ in range(5):
        trial = sim.run(np.zeros((traj.samples, 1)), theta)
        theta = law.next_theta(trial.theta[-1])
        errors.append(np.linalg.norm(theta - one_link.theta) / np.linalg.norm(one_link.theta))
    # Measured: 6.7 %, 3.1 %, 1.4 %, 0.7 %, 0.45 % (the sampled loop leaves a ~0.4 % bias).
    assert np.all(np.diff(errors) < 0)
    assert errors[-1] < 0.02
    np.testing.assert_allclose(theta, one_link.theta, rtol=0.03)


def test_cross_trial_updates():
    rng = np.random.default_rng(5)
    u, z = rng.standard_normal((200, 2)), rng.standard_normal((200, 2))
    L = np.array([[4.0, 1.0], [1.0, 3.0]])
    np.testing.assert_allclose(Ailc(beta=0.5).next_learning_input(u, z, L), u + 0.5 * z @ L.T)
    q = ZeroPhaseLowPass(cutoff=0.1)
    np.testing.assert_allclose(PdIlc(beta=1.0, q_filter=q).next_learning_input(u, z, L), q.apply(u + z @ L.T))
    theta_end = rng.standard_normal(6)
    np.testing.assert_array_equal(AilcBaseline(beta=1.0).next_theta(theta_end), theta_end)
    np.testing.assert_array_equal(Ailc(beta=1.0, gamma=[1.0, 2.0, 3.0]).gamma_vector(6), [1, 2, 3, 1, 2, 3])
    np.testing.assert_array_equal(Ailc(beta=1.0, gamma=2.0).gamma_vector(3), [2, 2, 2])


@pytest.mark.parametrize("make, pattern", [
    (lambda: Ailc(beta=1.5), r"learning\.beta: expected a learning gain in \(0, 1\]"),
    (lambda: PdIlc(beta=0.5, gamma=np.array([1.0])), r"learning\.gamma: PD-type ILC does not adapt"),
    (lambda: Ailc(beta=0.5, gamma=[-1.0]), r"learning\.gamma: expected adaptation gains >= 0"),
    (lambda: Ailc(beta=0.5, gamma=[1.0, 2.0]).gamma_vector(6), r"learning\.gamma: expected 1, 3 or 6"),
    (lambda: Ailc(beta=0.5, theta0=[0.0]).initial_theta(3), r"learning\.theta0: expected 3 initial estimates"),
])
def test_bad_law_parameters(make, pattern):
    with pytest.raises(SpecError, match=pattern):
        make()


def test_feedback_gain_must_be_positive_definite(one_link):
    traj = minimum_jerk([[0.0], [1.0]], [0.5], 0.0, dt=0.001)
    with pytest.raises(SpecError, match=r"feedback\.L: expected a symmetric positive definite gain"):
        _loop(one_link, traj, L=-1.0, a=10.0, substeps=1)
    with pytest.raises(SpecError, match=r"feedback\.a: expected a > 0"):
        _loop(one_link, traj, L=1.0, a=0.0, substeps=1)


def test_robot_law_needs_an_arm_under_pd_feedback(example_loop):
    with pytest.raises(SpecError, match=r"learning\.law: ailc learning needs a planar manipulator"):
        Ailc(beta=0.5).init(LearningProblem(loop=example_loop, samples=60))


def test_light_arm_needs_sub_steps():
    """ILC-NOTES section 9: a light 3-link arm, Fc = 1.5 N m, vcoul = 0.05 rad/s, is stiff.

    Measured here: 2 RK4 sub-steps per 1 ms change q by ~0.08 rad when doubled (not
    converged); 40 sub-steps change it by ~6e-9 rad.
    """
    friction = dict(fbrk=2.0, fc=1.5, f=0.1, vst=0.1, vcoul=0.05)
    light = PlanarManipulator(masses=[1.0, 0.5, 0.2], lengths=[0.3, 0.25, 0.15], friction=[friction] * 3)
    traj = minimum_jerk([[0, 0, 0], [0.5, -1.0, 0.5], [0, 0, 0]], [1, 1], 0.25, dt=0.001)
    law = Ailc(beta=0.5, gamma=1.0)
    zeros = np.zeros((traj.samples, 3))

    def change(substeps):
        q = [_Trial(light, traj, law, L=[3, 1.5, 0.5], a=10.0, substeps=k).run(zeros, np.zeros(9)).q
             for k in (substeps, 2 * substeps)]
        return np.max(np.abs(q[0] - q[1]))

    assert change(2) > 1e-3
    assert change(40) < STEP_TOLERANCE


@pytest.fixture(scope="module")
def three_link():
    """The shipped 3-link design: every law's trials on the design arm, and the robot study."""
    built = design.build(spec.load(REPO / "designs" / "robot_ailc_3dof.yaml"))
    history = built.run()
    schemes = studies.compare_laws(built, primary_certificate=None, primary_history=history)
    return built, schemes, studies.robot_study(built, history, schemes, trial_seconds=0.0)


@pytest.mark.slow
def test_three_link_design_adaptive_ilc_beats_both(three_link):
    _, schemes, _ = three_link
    finals = {scheme.name: scheme.history.error_norm[-1] for scheme in schemes}
    assert set(finals) == {"ailc", "ailc_baseline", "pd_ilc"}
    # "Clearly smaller": at least a factor 2 below each (measured ~4x and ~5.5x, 5 trials).
    assert finals["ailc"] < 0.5 * finals["ailc_baseline"]
    assert finals["ailc"] < 0.5 * finals["pd_ilc"]
    assert len(schemes[0].history.trials) == 6


@pytest.mark.slow
def test_three_link_design_trial_energy_does_not_increase(three_link):
    built, _, study = three_link
    assert built.law.name == "ailc"
    energy, dissipation = study.energies["ailc"].energy, study.energies["ailc"].dissipation
    assert np.all(np.diff(energy) <= 0), energy
    # V^{j+1} - V^j <= -(1 - beta/2) int z'Lz dt (continuous time); sampled at 1 ms the bound
    # holds to within 10 % of the dissipation term on this design.
    bound = -(1 - built.law.beta / 2) * dissipation[:-1]
    assert np.all(np.diff(energy) <= 0.9 * bound), (np.diff(energy), bound)
    assert study.energies["ailc"].non_increasing


@pytest.mark.slow
def test_three_link_design_integration_is_converged(three_link):
    check = three_link[2].step_check
    assert check.substeps == 1 and check.passed
    assert check.max_change < STEP_TOLERANCE
