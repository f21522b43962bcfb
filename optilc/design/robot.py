"""A robot spec (plant.kind: planar_manipulator) turned into a :class:`~optilc.design.built.Design`.

The arm becomes a :class:`~optilc.models.manipulator.ManipulatorPlant` in the same
:class:`~optilc.simulation.loop.TwoDofLoop` as every other plant, under the spec's PD feedback
(:class:`~optilc.models.pd_feedback.PdFeedback`); the reference is the minimum-jerk motion and
its rates, every trial starts on it; the torque disturbance ``d`` of ``M q'' + ... + d = u`` is
the loop's input disturbance ``-d``. ``verify.actual`` is another arm, and an ``uncertainty``
set of ``vertices`` is a list of arms (:func:`arm_set`).
"""

from __future__ import annotations

import numpy as np

from optilc.design.built import Design
from optilc.design.input_files import InputFiles
from optilc.design.signals import signal_array
from optilc.errors import SpecError
from optilc.laws.adaptive import RobotLaw
from optilc.models.manipulator import STEP_TOLERANCE, ManipulatorPlant, PlanarManipulator, StribeckFriction
from optilc.models.pd_feedback import PdFeedback
from optilc.models.trajectories import minimum_jerk
from optilc.simulation.disturbances import Disturbances
from optilc.simulation.loop import TwoDofLoop

__all__ = ["MAX_AUTO_SUBSTEPS", "arm", "arm_set", "build", "choose_substeps", "law_from_spec"]

#: The largest RK4 sub-steps per sample ``task.substeps: auto`` tries (1, 2, 4, ..., 64).
MAX_AUTO_SUBSTEPS = 64


def arm(model, *, path: str) -> PlanarManipulator:
    """The arm of a ``planar_manipulator`` section (``plant``, ``verify.actual``, a vertex)."""
    return PlanarManipulator.from_spec(model, path=path)


def law_from_spec(section, *, path: str) -> RobotLaw:
    """A robot law from its spec section (PdIlcSpec, AilcSpec or AilcBaselineSpec), errors at ``path``."""
    import optilc.laws

    cls = optilc.laws.law_class(section.law)
    try:
        return cls.from_spec(section)
    except SpecError as error:
        raise SpecError(error.message, path=(error.path or "learning").replace("learning", path, 1)) from None


def checked_law(section, *, arm_model: PlanarManipulator, path: str) -> RobotLaw:
    """:func:`law_from_spec` with gamma and theta0 checked against the arm's 3n friction parameters."""
    law = law_from_spec(section, path=path)
    try:
        law.initial_theta(arm_model.n_theta)
        law.gamma_vector(arm_model.n_theta)
    except SpecError as error:
        raise SpecError(error.message, path=error.path.replace("learning", path, 1)) from None
    return law


def build(spec, *, allow_dirs=()) -> Design:
    """The design of a validated robot spec: arm in its PD loop, motion, disturbance, law, actual arm, set.

    Raises
    ------
    SpecError
        With the key path, for values the schema cannot check (e.g. a disturbance expression
        that is not finite on the time grid).
    """
    files = InputFiles.of(spec, allow_dirs)
    design_arm = arm(spec.plant, path="plant")
    task = spec.task
    trajectory = minimum_jerk(task.waypoints, task.move_times, task.dwell_times, dt=task.dt, path="task")
    plant = ManipulatorPlant(arm=design_arm, dt=task.dt, substeps=1 if task.substeps == "auto" else task.substeps,
                             initial_state=np.concatenate([trajectory.q[0], trajectory.qd[0]]))
    feedback = PdFeedback(L=spec.feedback.L, a=spec.feedback.a, dt=task.dt, channels=design_arm.n)
    actuator = None
    if spec.actuator is not None:
        from optilc.simulation.actuator import Actuator

        actuator = Actuator(lower=spec.actuator.lower, upper=spec.actuator.upper, rate=spec.actuator.rate)
    loop = TwoDofLoop(plant=plant, feedback=feedback, actuator=actuator)
    torque = None
    if spec.plant.disturbance is not None:
        torque = signal_array(spec.plant.disturbance, t=trajectory.t, channels=design_arm.n,
                              path="plant.disturbance", files=files)
        if not np.all(np.isfinite(torque)):
            raise SpecError("expected finite torques on the whole motion, got NaN or inf", path="plant.disturbance")
    noise = spec.verify.noise
    disturbances = Disturbances(input=None if torque is None else -torque, noise_std=noise.output_std,
                                seed=noise.seed, output_varying_std=noise.output_disturbance_std,
                                input_varying_std=noise.input_disturbance_std, varying_pole=noise.disturbance_pole)
    law = checked_law(spec.learning, arm_model=design_arm, path="learning")
    if task.substeps == "auto":
        substeps, _ = choose_substeps(loop, law, trajectory=trajectory, input_disturbance=disturbances.input)
        loop = loop.with_plant(plant.with_substeps(substeps))
        plant = loop.plant
    actual_loop = None
    if spec.verify.actual is not None:
        actual_loop = loop.with_plant(plant.with_arm(arm(spec.verify.actual, path="verify.actual")))
    for index, item in enumerate(spec.compare or ()):
        checked_law(item, arm_model=design_arm, path=f"compare[{index}]")
    return Design(spec=spec, loop=loop, actual_loop=actual_loop, law=law, t=trajectory.t, reference=trajectory.q,
                  disturbances=disturbances, plant_set=arm_set(spec, loop), reference_rate=trajectory.qd,
                  reference_acceleration=trajectory.qdd, trajectory=trajectory, files=files)


def choose_substeps(loop: TwoDofLoop, law: RobotLaw, *, trajectory, input_disturbance: np.ndarray | None = None,
                    tolerance: float = STEP_TOLERANCE, largest: int = MAX_AUTO_SUBSTEPS) -> tuple[int, float]:
    """``task.substeps: auto``: the smallest s of 1, 2, 4, ... whose trial 0 passes the step-halving check.

    Trial 0 of ``law`` (learned torque u_l = 0, theta_hat at theta0, the repetitive torque
    disturbance, no noise) is simulated with s and 2s RK4 sub-steps per sample; s is taken when
    ``max |q(s) - q(2s)| < tolerance`` (the check the report repeats on the last trial), else s
    doubles. Stribeck friction with a small Coulomb velocity on an arm without rotor inertia is
    stiff: the 3-link arm of ``designs/robot_ailc_3dof.yaml`` without its rotor inertia changes q
    by 6e-3 rad from 1 to 2 sub-steps and by 8e-7 rad from 4 to 8, so auto takes 4.

    Parameters
    ----------
    loop : TwoDofLoop
        The arm (a :class:`ManipulatorPlant`, any sub-steps) under its PD feedback.
    law : RobotLaw
        The primary law (its in-trial dynamics run inside the trial).
    trajectory : JointTrajectory
        The motion: reference q, q', q''.
    input_disturbance : (N, n) ndarray, optional
        The loop's input disturbance (the spec's torque ``-d``).
    tolerance : float
        Largest change of q, rad.
    largest : int
        The largest s tried.

    Returns
    -------
    (int, float)
        s and its change of q (rad).

    Raises
    ------
    SpecError
        At ``task.substeps`` when even ``largest`` sub-steps do not pass (with the change found).
    """
    from optilc.errors import NumericalFailure
    from optilc.simulation.problem import LearningProblem

    problem = LearningProblem(loop=loop, samples=trajectory.samples, reference=trajectory.q,
                              disturbances=Disturbances(input=input_disturbance), reference_rate=trajectory.qd,
                              reference_acceleration=trajectory.qdd)
    in_trial = law.in_trial(problem)
    theta0 = law.initial_theta(loop.plant.arm.n_theta) if law.adaptive else np.zeros(0)

    def trial_q(substeps: int) -> np.ndarray | None:
        sampled = loop.with_plant(loop.plant.with_substeps(substeps))
        try:
            return sampled.simulate(np.zeros((trajectory.samples, loop.nu)), trajectory.q,
                                    input_disturbance=input_disturbance, reference_rate=trajectory.qd,
                                    reference_acceleration=trajectory.qdd, in_trial=in_trial,
                                    in_trial_state=theta0).y
        except NumericalFailure:  # RK4 unstable at this step: not finite
            return None

    substeps, coarse, change = 1, trial_q(1), float("inf")
    while substeps <= largest:
        fine = trial_q(2 * substeps)
        change = float("inf") if coarse is None or fine is None else float(np.max(np.abs(coarse - fine)))
        if change < tolerance:
            return substeps, change
        substeps, coarse = 2 * substeps, fine
    raise SpecError(f"auto: even {substeps // 2} RK4 sub-steps per sample change q by {change:.3g} rad at "
                    f"{substeps} on trial 0 (expected < {tolerance:g} rad): the arm is too stiff for RK4 at "
                    f"dt = {loop.dt:g} s; give a shorter task.dt, a larger Coulomb velocity vcoul or rotor inertia, "
                    "or an explicit task.substeps (up to 1000)", path="task.substeps")


def arm_set(spec, loop: TwoDofLoop):
    """The plant set of a robot spec's ``uncertainty: {kind: vertices, plants: [arms]}`` (None without one).

    The arms are not *covered* by a certificate (the composite-energy argument assumes the
    controller's M, C and G are the arm's own): they are verified. ``drawn`` holds the listed
    arms, then ``samples`` arms whose parameters (masses, lengths, centres of mass, inertias,
    friction) are random convex combinations of theirs (seeded).
    """
    from optilc.design.plant_sets import PlantSet

    uncertainty = spec.uncertainty
    if uncertainty is None:
        return None
    vertices = [arm(model, path=f"uncertainty.plants[{i}]") for i, model in enumerate(uncertainty.plants)]
    rng = np.random.default_rng(uncertainty.seed)
    drawn = list(vertices)
    for _ in range(uncertainty.samples):
        weights = rng.dirichlet(np.ones(len(vertices)))
        drawn.append(_combination(vertices, weights))
    loops = tuple(loop.with_plant(loop.plant.with_arm(item)) for item in drawn)
    return PlantSet(kind="vertices", description=f"{len(vertices)} listed arm(s) and {uncertainty.samples} random "
                    "convex combinations of their parameters (verified by trials; the composite-energy argument "
                    "covers only the arm the controller models)", covered=(), drawn=loops, proof=False)


def _combination(arms, weights) -> PlanarManipulator:
    """The arm whose parameters are ``sum_i w_i p_i`` of the arms' parameters."""
    def mix(values):
        return np.tensordot(weights, np.asarray(values, dtype=float), axes=1)

    keys = ("masses", "lengths", "com", "inertia", "rotor_inertia")
    parts = {key: mix([getattr(item, key) for item in arms]) for key in keys}
    friction = [StribeckFriction(**{name: float(mix([[getattr(f, name) for f in item.joint_friction][j]
                                                     for item in arms]))
                                    for name in ("fbrk", "fc", "f", "vst", "vcoul")})
                for j in range(arms[0].n)]
    return PlanarManipulator(**parts, friction=friction, gravity=float(mix([item.gravity for item in arms])))
