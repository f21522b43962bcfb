"""A robot spec (plant.kind: planar_manipulator) turned into objects: arm, reference, feedback and laws."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError
from optilc.laws.adaptive import RobotLaw
from optilc.models.manipulator import PlanarManipulator
from optilc.models.trajectories import JointTrajectory
from optilc.simulation.robot import _as_matrix

__all__ = ['RobotDesign', 'build', 'law_from_spec']

@dataclass(frozen=True, eq=False)
class RobotDesign:
    """A robot spec turned into objects: arm, reference, disturbance, feedback and laws.

    Attributes
    ----------
    spec : DesignSpec
    plant : PlanarManipulator
    trajectory : JointTrajectory
    disturbance : (N, n) ndarray
        Repetitive disturbance torque d(t_k), N m (zeros when the spec gives none).
    L : (n, n) ndarray
        PD feedback gain, N m s/rad.
    a : float
        z = e' + a e, 1/s.
    laws : tuple of RobotLaw
        The primary law (``learning``) first, then the ``compare`` laws.
    trials : int
    substeps : int
    """

    spec: object
    plant: PlanarManipulator
    trajectory: JointTrajectory
    disturbance: np.ndarray
    L: np.ndarray
    a: float
    laws: tuple
    trials: int
    substeps: int


def law_from_spec(section, *, path: str) -> RobotLaw:
    """A robot law from its spec section (PdIlcSpec, AilcSpec or AilcBaselineSpec)."""
    from optilc.laws.adaptive import Ailc, AilcBaseline, PdIlc
    from optilc.laws.q_filter import ZeroPhaseLowPass

    q = None
    if section.q_filter is not None:
        q = ZeroPhaseLowPass(cutoff=section.q_filter.cutoff, order=section.q_filter.order)
    try:
        if section.law == "pd_ilc":
            return PdIlc(beta=section.beta, q_filter=q)
        cls = Ailc if section.law == "ailc" else AilcBaseline
        gamma = np.atleast_1d(np.asarray(section.gamma, dtype=float))
        theta0 = None if section.theta0 is None else np.asarray(section.theta0, dtype=float)
        return cls(beta=section.beta, gamma=gamma, theta0=theta0, q_filter=q)
    except SpecError as error:
        raise SpecError(error.message, path=(error.path or "learning").replace("learning", path, 1)) from None


def build(spec) -> RobotDesign:
    """Build the robot design of a validated spec with ``plant.kind: planar_manipulator``.

    Raises
    ------
    SpecError
        With the key path, for values the schema cannot check (e.g. a disturbance expression
        that is not finite on the time grid).
    """
    from optilc.design.builder import signal_array
    from optilc.models.manipulator import StribeckFriction
    from optilc.models.trajectories import minimum_jerk

    model = spec.plant
    friction = None
    if model.friction is not None:
        friction = [StribeckFriction(fbrk=f.fbrk, fc=f.fc, f=f.f, vst=f.vst, vcoul=f.vcoul) for f in model.friction]
    try:
        plant = PlanarManipulator(masses=model.masses, lengths=model.lengths, com=model.com, inertia=model.inertia,
                                  rotor_inertia=model.rotor_inertia, friction=friction, gravity=model.gravity)
    except SpecError as error:
        raise SpecError(error.message, path=f"plant.{error.path}" if error.path else "plant") from None
    task = spec.task
    trajectory = minimum_jerk(task.waypoints, task.move_times, task.dwell_times, dt=task.dt, path="task")
    disturbance = np.zeros((trajectory.samples, plant.n))
    if model.disturbance is not None:
        disturbance = signal_array(model.disturbance, t=trajectory.t, channels=plant.n, path="plant.disturbance",
                                   base_dir=spec.base_dir)
        if not np.all(np.isfinite(disturbance)):
            raise SpecError("expected finite torques on the whole motion, got NaN or inf", path="plant.disturbance")
    L = _as_matrix(spec.feedback.L, plant.n, "feedback.L")
    laws = [law_from_spec(spec.learning, path="learning")]
    laws += [law_from_spec(item, path=f"compare[{i}]") for i, item in enumerate(spec.compare or ())]
    for index, law in enumerate(laws):
        where = "learning" if index == 0 else f"compare[{index - 1}]"
        try:
            law.initial_theta(plant.n_theta)
            law.gamma_vector(plant.n_theta)
        except SpecError as error:
            raise SpecError(error.message, path=error.path.replace("learning", where, 1)) from None
    return RobotDesign(spec=spec, plant=plant, trajectory=trajectory, disturbance=disturbance, L=L,
                       a=float(spec.feedback.a), laws=tuple(laws), trials=spec.verify.trials, substeps=task.substeps)
