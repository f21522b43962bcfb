"""n-link planar manipulator with Stribeck joint friction (CasADi), ILC-NOTES section 9 [LSWT].

Dynamics (L.1), horizontal plane unless ``gravity`` is given (then the arm moves in the vertical
plane, gravity along -y)::

    M(q) q'' + C(q, q') q' + G(q) + F(q') + d(t) = u

- ``M(q)`` from the link Jacobians, ``M = sum_i m_i Jv_i' Jv_i + I_i Jw_i' Jw_i`` plus the
  constant reflected rotor inertia of each joint on the diagonal;
- ``C`` from the Christoffel symbols,
  ``C_kj = sum_i (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) q'_i / 2``, so ``M' - 2C`` is
  skew-symmetric;
- Stribeck friction per joint (L.2),
  ``F_i(v) = sqrt(2e) (Fbrk_i - Fc_i) exp(-(v/vst_i)^2) v/vst_i + Fc_i tanh(v/vcoul_i) + f_i v``,
  linear in ``theta_i = [sqrt(2e)(Fbrk_i - Fc_i), Fc_i, f_i]`` with the regressor
  ``Y_i = [exp(-(v/vst_i)^2) v/vst_i, tanh(v/vcoul_i), v]``.

Joint angles are relative (``q_i`` is the angle of link i to link i-1), SI units throughout:
kg, m, kg m^2, N m, rad, rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from optilc.errors import SpecError

__all__ = ["STEP_TOLERANCE", "THETA_PER_JOINT", "ManipulatorPlant", "PlanarManipulator", "StribeckFriction"]

#: Friction parameters per joint in theta: [sqrt(2e)(Fbrk - Fc), Fc, f].
THETA_PER_JOINT = 3
#: Largest change of q (rad) allowed when the integration step is halved (the step-halving check).
STEP_TOLERANCE = 1e-5
_SQRT_2E = float(np.sqrt(2.0 * np.e))


@dataclass(frozen=True)
class StribeckFriction:
    """Stribeck friction of one joint (L.2).

    Parameters
    ----------
    fbrk : float
        Breakaway friction torque, N m (>= fc).
    fc : float
        Coulomb friction torque, N m.
    f : float
        Viscous coefficient, N m s/rad.
    vst : float
        Stribeck velocity, rad/s (> 0): the breakaway peak is at v = vst / sqrt(2).
    vcoul : float
        Coulomb velocity, rad/s (> 0): width of the tanh smoothing of the Coulomb term.
    """

    fbrk: float = 0.0
    fc: float = 0.0
    f: float = 0.0
    vst: float = 0.1
    vcoul: float = 0.01

    def __post_init__(self):
        for name in ("fbrk", "fc", "f"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise SpecError(f"expected a number >= 0, got {value!r}", path=name)
        for name in ("vst", "vcoul"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise SpecError(f"expected a number > 0, got {value!r}", path=name)

    @property
    def theta(self) -> np.ndarray:
        """(3,) ndarray: [sqrt(2e)(Fbrk - Fc), Fc, f]."""
        return np.array([_SQRT_2E * (self.fbrk - self.fc), self.fc, self.f])

    @property
    def peak_slope(self) -> float:
        """Largest |dF/dv|, N m s/rad, at v = 0 (sets the stiffness of the joint)."""
        return _SQRT_2E * abs(self.fbrk - self.fc) / self.vst + self.fc / self.vcoul + self.f


def _per_joint(values, n: int, name: str, default=None) -> np.ndarray:
    if values is None:
        if default is None:
            raise SpecError(f"expected {n} values, one per link, got none", path=name)
        return np.asarray(default, dtype=float)
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size != n:
        raise SpecError(f"expected {n} values, one per link, got {array.size}", path=name)
    if not np.all(np.isfinite(array)):
        raise SpecError(f"expected finite numbers, got {array.tolist()}", path=name)
    return array


class PlanarManipulator:
    """Serial arm of n revolute joints in a plane (CasADi expressions, numpy evaluation).

    Parameters
    ----------
    masses : (n,) sequence of float
        Link masses, kg (> 0).
    lengths : (n,) sequence of float
        Link lengths (joint to joint), m (> 0).
    com : (n,) sequence of float, optional
        Distance from the link's proximal joint to its centre of mass, m (default: lengths/2).
    inertia : (n,) sequence of float, optional
        Link inertia about its centre of mass, kg m^2 (default: uniform rod, m l^2 / 12).
    rotor_inertia : (n,) sequence of float, optional
        Motor inertia reflected through the gear to each joint, kg m^2 (default 0); added to the
        diagonal of M, so M' and the skew-symmetry are unchanged.
    friction : sequence of StribeckFriction or of dicts of its fields, optional
        One per joint (default: no friction); kept as :attr:`joint_friction`.
    gravity : float
        0 for a horizontal arm (default); g in m/s^2 for an arm in the vertical plane.

    Notes
    -----
    ``q = 0`` is the arm stretched along +x. Instances are immutable. Methods take and return
    numpy arrays, or CasADi expressions when given CasADi symbols (the loop step of :class:`ManipulatorPlant` and the robot laws' in-trial dynamics).
    """

    def __init__(self, *, masses, lengths, com=None, inertia=None, rotor_inertia=None, friction=None,
                 gravity: float = 0.0):
        masses = np.asarray(masses, dtype=float).reshape(-1)
        n = masses.size
        if n < 1:
            raise SpecError("expected at least one link", path="masses")
        lengths = _per_joint(lengths, n, "lengths")
        com = _per_joint(com, n, "com", default=lengths / 2)
        inertia = _per_joint(inertia, n, "inertia", default=masses * lengths ** 2 / 12)
        rotor = _per_joint(rotor_inertia, n, "rotor_inertia", default=np.zeros(n))
        for name, values, positive in (("masses", masses, True), ("lengths", lengths, True),
                                       ("com", com, False), ("inertia", inertia, False),
                                       ("rotor_inertia", rotor, False)):
            if np.any(values <= 0) if positive else np.any(values < 0):
                raise SpecError(f"expected numbers {'>' if positive else '>='} 0, got {values.tolist()}", path=name)
        joints = tuple(StribeckFriction(**item) if isinstance(item, dict) else item for item in (friction or ())) \
            or tuple(StribeckFriction() for _ in range(n))
        if len(joints) != n or not all(isinstance(item, StribeckFriction) for item in joints):
            raise SpecError(f"expected {n} StribeckFriction entries, one per joint, got {len(joints)}",
                            path="friction")
        if not np.isfinite(gravity) or gravity < 0:
            raise SpecError(f"expected a number >= 0 (m/s^2), got {gravity!r}", path="gravity")
        values = {"masses": masses, "lengths": lengths, "com": com, "inertia": inertia, "rotor_inertia": rotor}
        for name, value in values.items():
            self.__dict__[name] = tuple(float(v) for v in value)
        self.__dict__["joint_friction"] = joints
        self.__dict__["gravity"] = float(gravity)

    def __setattr__(self, name, value):
        raise AttributeError(f"PlanarManipulator is immutable: cannot set {name!r}")

    @classmethod
    def from_spec(cls, model, *, path: str = "plant", **_loop) -> PlanarManipulator:
        """The arm of a ``planar_manipulator`` section (``plant``, ``verify.actual``, a vertex of a set).

        The loop's keywords (``dt``, ``continuous``, ...) are accepted and unused: the sampled arm
        (:class:`ManipulatorPlant`) needs the motion, and :mod:`optilc.design.robot` builds it.
        """
        friction = None
        if model.friction is not None:
            friction = [StribeckFriction(fbrk=f.fbrk, fc=f.fc, f=f.f, vst=f.vst, vcoul=f.vcoul) for f in model.friction]
        try:
            return cls(masses=model.masses, lengths=model.lengths, com=model.com, inertia=model.inertia,
                       rotor_inertia=model.rotor_inertia, friction=friction, gravity=model.gravity)
        except SpecError as error:
            raise SpecError(error.message, path=f"{path}.{error.path}" if error.path else path) from None

    def __repr__(self) -> str:
        return (f"PlanarManipulator(masses={list(self.masses)}, lengths={list(self.lengths)}, "
                f"com={list(self.com)}, inertia={list(self.inertia)}, rotor_inertia={list(self.rotor_inertia)}, "
                f"friction={list(self.joint_friction)}, gravity={self.gravity})")

    # -----------------------------------------------------------------------------------------
    # Sizes and parameters
    # -----------------------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.masses)

    @property
    def n_theta(self) -> int:
        """Number of friction parameters, 3 n."""
        return THETA_PER_JOINT * self.n

    @property
    def theta(self) -> np.ndarray:
        """(3n,) ndarray: true friction parameters, joint by joint [sqrt(2e)(Fbrk-Fc), Fc, f]."""
        return np.concatenate([item.theta for item in self.joint_friction])

    @property
    def max_friction_slope(self) -> np.ndarray:
        """(n,) ndarray: peak |dF_i/dv| per joint, N m s/rad."""
        return np.array([item.peak_slope for item in self.joint_friction])

    # -----------------------------------------------------------------------------------------
    # CasADi expressions
    # -----------------------------------------------------------------------------------------

    @cached_property
    def _symbols(self) -> dict:
        n = self.n
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        phi = ca.cumsum(q)
        # Positions of the centres of mass (x, y) and the link angles, as functions of q.
        M = ca.SX(np.diag(self.rotor_inertia))
        potential = ca.SX(0)
        joint_x, joint_y = ca.SX(0), ca.SX(0)
        for i in range(n):
            cx = joint_x + self.com[i] * ca.cos(phi[i])
            cy = joint_y + self.com[i] * ca.sin(phi[i])
            Jv = ca.jacobian(ca.vertcat(cx, cy), q)
            Jw = ca.DM(np.r_[np.ones(i + 1), np.zeros(n - i - 1)].reshape(1, n))
            M = M + self.masses[i] * (Jv.T @ Jv) + self.inertia[i] * (Jw.T @ Jw)
            potential = potential + self.masses[i] * self.gravity * cy
            joint_x = joint_x + self.lengths[i] * ca.cos(phi[i])
            joint_y = joint_y + self.lengths[i] * ca.sin(phi[i])
        M = ca.simplify(M)
        # Christoffel symbols: C_kj = sum_i c_ijk qd_i, c_ijk = (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k)/2.
        dM = [ca.jacobian(M[:, j], q) for j in range(n)]  # dM[j][k, i] = dM_kj/dq_i
        C = ca.SX(n, n)
        for k in range(n):
            for j in range(n):
                C[k, j] = sum(0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k]) * qd[i] for i in range(n))
        G = ca.gradient(potential, q) if self.gravity else ca.SX(n, 1)
        Y = ca.SX(n, self.n_theta)
        for i, item in enumerate(self.joint_friction):
            v = qd[i]
            Y[i, 3 * i] = ca.exp(-(v / item.vst) ** 2) * v / item.vst
            Y[i, 3 * i + 1] = ca.tanh(v / item.vcoul)
            Y[i, 3 * i + 2] = v
        kinetic = 0.5 * qd.T @ M @ qd
        return {"q": q, "qd": qd, "M": M, "C": C, "G": G, "Y": Y, "F": Y @ ca.DM(self.theta),
                "energy": kinetic + potential, "potential": potential}

    @cached_property
    def _functions(self) -> dict[str, ca.Function]:
        s = self._symbols
        q, qd = s["q"], s["qd"]
        return {
            "M": ca.Function("mass_matrix", [q], [s["M"]]),
            "C": ca.Function("coriolis", [q, qd], [s["C"]]),
            "G": ca.Function("gravity", [q], [s["G"]]),
            "Y": ca.Function("friction_regressor", [qd], [s["Y"]]),
            "F": ca.Function("friction", [qd], [s["F"]]),
            "E": ca.Function("energy", [q, qd], [s["energy"]]),
        }

    def _call(self, name: str, *args):
        if any(isinstance(arg, (ca.SX, ca.MX)) for arg in args):
            return self._functions[name](*args)
        return np.array(self._functions[name](*[np.asarray(a, dtype=float).reshape(-1) for a in args]))

    # -----------------------------------------------------------------------------------------
    # Public model terms (numpy in, numpy out; CasADi symbols in, CasADi expressions out)
    # -----------------------------------------------------------------------------------------

    def mass_matrix(self, q):
        """(n, n) inertia matrix M(q), kg m^2 (symmetric positive definite)."""
        return self._call("M", q)

    def coriolis(self, q, qd):
        """(n, n) Coriolis/centrifugal matrix C(q, q') from the Christoffel symbols, kg m^2/s."""
        return self._call("C", q, qd)

    def gravity_torque(self, q):
        """(n,) gravity torque G(q), N m (zero for a horizontal arm)."""
        out = self._call("G", q)
        return out if not isinstance(out, np.ndarray) else out.reshape(-1)

    def friction(self, qd):
        """(n,) Stribeck friction torque F(q'), N m."""
        out = self._call("F", qd)
        return out if not isinstance(out, np.ndarray) else out.reshape(-1)

    def friction_regressor(self, qd):
        """(n, 3n) regressor Y(q') with ``friction(qd) = Y theta`` (block diagonal)."""
        return self._call("Y", qd)

    def energy(self, q, qd) -> float:
        """Mechanical energy q'M(q)q'/2 + potential, J."""
        out = self._call("E", q, qd)
        return float(out.reshape(-1)[0]) if isinstance(out, np.ndarray) else out

    def forward_dynamics(self, q, qd, u, d=None):
        """Joint accelerations q'' = M^-1 (u - C q' - G - F - d), rad/s^2, shape (n,)."""
        if any(isinstance(arg, (ca.SX, ca.MX)) for arg in (q, qd, u, d)):
            rhs = u - self._functions["C"](q, qd) @ qd - self._functions["G"](q) - self._functions["F"](qd)
            if d is not None:
                rhs = rhs - d
            return ca.solve(self._functions["M"](q), rhs)
        d = np.zeros(self.n) if d is None else np.asarray(d, dtype=float)
        qd = np.asarray(qd, dtype=float)
        rhs = np.asarray(u, dtype=float) - self.coriolis(q, qd) @ qd - self.gravity_torque(q) - self.friction(qd) - d
        return np.linalg.solve(self.mass_matrix(q), rhs)

    def inverse_dynamics(self, q, qd, qdd, d=None):
        """Torque M q'' + C q' + G + F (+ d) that produces q'' at (q, q'), N m, shape (n,)."""
        if any(isinstance(arg, (ca.SX, ca.MX)) for arg in (q, qd, qdd, d)):
            out = self._functions["M"](q) @ qdd + self._functions["C"](q, qd) @ qd + self._functions["G"](q) \
                + self._functions["F"](qd)
            return out if d is None else out + d
        qd = np.asarray(qd, dtype=float)
        out = self.mass_matrix(q) @ qdd + self.coriolis(q, qd) @ qd + self.gravity_torque(q) + self.friction(qd)
        return out if d is None else out + np.asarray(d, dtype=float)

    @cached_property
    def dynamics(self) -> ca.Function:
        """CasADi Function ``(x, u, d) -> x'`` with x = [q; q'] (2n,), u and d (n,)."""
        q, qd = self._symbols["q"], self._symbols["qd"]
        u, d = ca.SX.sym("u", self.n), ca.SX.sym("d", self.n)
        qdd = self.forward_dynamics(q, qd, u, d)
        return ca.Function("manipulator", [ca.vertcat(q, qd), u, d], [ca.vertcat(qd, qdd)], ["x", "u", "d"], ["xdot"])

    def parameter_table(self) -> list[list]:
        """Rows [joint, m (kg), l (m), c (m), I (kg m^2), J_rotor, Fbrk, Fc, f, vst, vcoul]."""
        return [[i + 1, self.masses[i], self.lengths[i], self.com[i], self.inertia[i], self.rotor_inertia[i],
                 fr.fbrk, fr.fc, fr.f, fr.vst, fr.vcoul] for i, fr in enumerate(self.joint_friction)]


@dataclass(frozen=True, eq=False)
class ManipulatorPlant:
    """A planar arm sampled at ``dt``: the plant interface of :class:`optilc.simulation.loop.TwoDofLoop`.

    State ``x = [q; q']`` (2n,), input the joint torque ``u`` (n,) in N m held over each sample
    (zero-order hold), output ``y = q`` (n,) in rad. One sample is ``substeps`` classical RK4 steps
    of ``M q'' + C q' + G + F = u`` (the loop's input disturbance enters as part of ``u``: a
    spec's torque disturbance ``d`` of ``M q'' + ... + d = u`` is the input disturbance ``-d``).

    Parameters
    ----------
    arm : PlanarManipulator
    dt : float
        Sample time of the controller, s.
    substeps : int
        RK4 steps per sample (Stribeck friction with a small Coulomb velocity is stiff: check
        with :func:`optilc.studies.robot.step_halving`).
    initial_state : (2n,) ndarray, optional
        ``[q(0); q'(0)]`` of every trial, rad and rad/s (default: at rest at q = 0); a robot
        design starts every trial on the reference.
    name : str
        Name of the CasADi functions.

    Notes
    -----
    The plant is non-linear and has no linearisation here: it is learned with the robot laws
    (:mod:`optilc.laws.adaptive`), whose convergence argument is the composite energy of
    ILC-NOTES section 9, not a lifted model.
    """

    arm: PlanarManipulator
    dt: float
    substeps: int = 1
    initial_state: np.ndarray | None = None
    name: str = "plant"

    #: CasADi symbol type of the compiled trial.
    symbolic = "SX"
    #: Non-linear: the loop's lifted analysis does not apply (no python-control system).
    nonlinear = True

    def __post_init__(self):
        if not (isinstance(self.substeps, int) and not isinstance(self.substeps, bool) and self.substeps >= 1):
            raise SpecError(f"expected an integer >= 1, got {self.substeps!r}", path="task.substeps")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise SpecError(f"expected a sample time > 0 (s), got {self.dt!r}", path="task.dt")
        x0 = np.zeros(2 * self.arm.n) if self.initial_state is None else \
            np.asarray(self.initial_state, dtype=float).reshape(-1)
        if x0.size != 2 * self.arm.n or not np.all(np.isfinite(x0)):
            raise SpecError(f"expected {2 * self.arm.n} finite numbers [q; q'], got {x0.tolist()}",
                            path="initial_state")
        object.__setattr__(self, "initial_state", x0)

    @property
    def nx(self) -> int:
        return 2 * self.arm.n

    @property
    def nu(self) -> int:
        return self.arm.n

    @property
    def ny(self) -> int:
        return self.arm.n

    @property
    def x0(self) -> np.ndarray:
        """(2n,) ``[q(0); q'(0)]`` of every trial."""
        return self.initial_state.copy()

    @property
    def feedthrough(self) -> bool:
        return False

    @property
    def description(self) -> str:
        plane = f"vertical plane, g = {self.arm.gravity:g} m/s^2" if self.arm.gravity else "horizontal plane"
        return (f"{self.arm.n}-link planar arm ({plane}), RK4 with {self.substeps} sub-step(s) per "
                f"{self.dt * 1e3:g} ms sample")

    def with_substeps(self, substeps: int) -> ManipulatorPlant:
        """The same arm integrated with another number of RK4 sub-steps per sample."""
        return ManipulatorPlant(arm=self.arm, dt=self.dt, substeps=substeps, initial_state=self.initial_state,
                                name=self.name)

    def with_arm(self, arm: PlanarManipulator) -> ManipulatorPlant:
        """Another arm on the same sample time, sub-steps and initial state (an "actual" plant)."""
        return ManipulatorPlant(arm=arm, dt=self.dt, substeps=self.substeps, initial_state=self.initial_state,
                                name=self.name)

    @cached_property
    def transition(self) -> ca.Function:
        """CasADi Function ``(x, u) -> x(k+1)``: ``substeps`` RK4 steps with the torque held."""
        n = self.arm.n
        x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
        xdot, no_disturbance = self.arm.dynamics, ca.SX.zeros(n)
        state, h = x, self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = xdot(state, u, no_disturbance)
            k2 = xdot(state + h / 2 * k1, u, no_disturbance)
            k3 = xdot(state + h / 2 * k2, u, no_disturbance)
            k4 = xdot(state + h * k3, u, no_disturbance)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"{self.name}_transition", [x, u], [state], ["x", "u"], ["x_next"])

    @cached_property
    def output(self) -> ca.Function:
        """CasADi Function ``(x, u) -> q``."""
        n = self.arm.n
        x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
        return ca.Function(f"{self.name}_output", [x, u], [x[:n]], ["x", "u"], ["y"])

    @cached_property
    def output_rate(self) -> ca.Function:
        """CasADi Function ``x -> q'``: the measured joint rates (a PD feedback differentiates ``y``)."""
        n = self.arm.n
        x = ca.SX.sym("x", 2 * n)
        return ca.Function(f"{self.name}_output_rate", [x], [x[n:]], ["x"], ["y_rate"])
