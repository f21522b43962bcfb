"""PlanarManipulator: model identities against closed forms and an independent integrator.

References: the 1- and 2-link inertia matrices are the textbook closed forms (Spong, Hutchinson,
Vidyasagar, *Robot Modeling and Control*, section 7.4.2 two-link planar arm); the Stribeck
friction is (L.2) of [LSWT] written out in numpy; energy conservation is checked with scipy's
DOP853 (an integrator independent of the CasADi code) at rtol 1e-11.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from optilc.errors import SpecError
from optilc.models.manipulator import PlanarManipulator, StribeckFriction

FRICTION = [dict(fbrk=4.0, fc=3.0, f=2.0, vst=0.1, vcoul=0.05), dict(fbrk=3.0, fc=2.0, f=1.5, vst=0.2, vcoul=0.05),
            dict(fbrk=1.5, fc=1.0, f=0.5, vst=0.1, vcoul=0.02)]


@pytest.fixture(scope="module")
def arm3():
    return PlanarManipulator(masses=[5.0, 3.0, 1.0], lengths=[0.35, 0.30, 0.20], com=[0.15, 0.12, 0.08],
                             inertia=[0.06, 0.03, 0.004], rotor_inertia=[0.8, 0.4, 0.1], friction=FRICTION)


def _mass_matrix_derivative(arm, q, qd, h=1e-6):
    """dM/dt = sum_i dM/dq_i qd_i by central differences (truncation ~h^2)."""
    return (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_mdot_minus_2c_is_skew_symmetric(arm3, gravity):
    arm = arm3 if gravity == 0 else PlanarManipulator(masses=[5.0, 3.0, 1.0], lengths=[0.35, 0.30, 0.20],
                                                     gravity=gravity)
    rng = np.random.default_rng(6)
    for _ in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)
        S = _mass_matrix_derivative(arm, q, qd) - 2 * arm.coriolis(q, qd)
        # Central difference error ~1e-12 on entries of order 1: 1e-8 is far above it and far
        # below a wrong Christoffel index (entries of order 0.1).
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-8)
        M = arm.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0


def test_coriolis_matches_the_lagrangian():
    """C q' = dM/dt q' - d/dq (q'M q'/2) (Euler-Lagrange), by finite differences."""
    arm = PlanarManipulator(masses=[2.0, 1.0, 0.5], lengths=[0.4, 0.3, 0.2])
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
    h = 1e-6
    grad = np.array([(qd @ arm.mass_matrix(q + h * e) @ qd - qd @ arm.mass_matrix(q - h * e) @ qd) / (4 * h)
                     for e in np.eye(3)])
    expected = _mass_matrix_derivative(arm, q, qd) @ qd - grad
    np.testing.assert_allclose(arm.coriolis(q, qd) @ qd, expected, rtol=1e-7, atol=1e-9)


def test_two_link_mass_matrix_closed_form():
    m1, m2, l1, l2, c1, c2, I1, I2 = 2.0, 1.5, 0.5, 0.4, 0.2, 0.15, 0.03, 0.02
    arm = PlanarManipulator(masses=[m1, m2], lengths=[l1, l2], com=[c1, c2], inertia=[I1, I2])
    for q2 in (-1.0, 0.0, 0.7, 2.5):
        q = np.array([0.3, q2])
        m11 = m1 * c1 ** 2 + m2 * (l1 ** 2 + c2 ** 2 + 2 * l1 * c2 * np.cos(q2)) + I1 + I2
        m12 = m2 * (c2 ** 2 + l1 * c2 * np.cos(q2)) + I2
        m22 = m2 * c2 ** 2 + I2
        np.testing.assert_allclose(arm.mass_matrix(q), [[m11, m12], [m12, m22]], rtol=1e-13)
        # C of the same source: h = -m2 l1 c2 sin q2, C = [[h q2', h (q1' + q2')], [-h q1', 0]].
        qd = np.array([0.8, -1.3])
        hh = -m2 * l1 * c2 * np.sin(q2)
        np.testing.assert_allclose(arm.coriolis(q, qd), [[hh * qd[1], hh * qd.sum()], [-hh * qd[0], 0.0]],
                                   atol=1e-13)


def test_one_link_arm_against_its_closed_form():
    m, l, J = 2.0, 0.5, 0.2
    fr = StribeckFriction(fbrk=2.0, fc=1.5, f=0.8, vst=0.1, vcoul=0.05)
    arm = PlanarManipulator(masses=[m], lengths=[l], rotor_inertia=[J], friction=[fr])
    inertia = m * (l / 2) ** 2 + m * l ** 2 / 12 + J  # m c^2 + m l^2/12 + J_rotor = m l^2/3 + J
    np.testing.assert_allclose(arm.mass_matrix([0.4]), [[inertia]], rtol=1e-14)
    np.testing.assert_allclose(arm.coriolis([0.4], [2.0]), [[0.0]], atol=1e-15)
    for v, u in ((0.03, 1.0), (-0.5, 2.0), (1.7, -0.3)):
        F = np.sqrt(2 * np.e) * (2.0 - 1.5) * np.exp(-(v / 0.1) ** 2) * v / 0.1 + 1.5 * np.tanh(v / 0.05) + 0.8 * v
        np.testing.assert_allclose(arm.forward_dynamics([0.4], [v], [u]), [(u - F) / inertia], rtol=1e-12)
    # Vertical plane: G = m g c cos(q) (potential m g c sin q).
    vertical = PlanarManipulator(masses=[m], lengths=[l], gravity=9.81)
    np.testing.assert_allclose(vertical.gravity_torque([0.4]), [m * 9.81 * l / 2 * np.cos(0.4)], rtol=1e-13)


def test_friction_regressor_identity(arm3):
    rng = np.random.default_rng(2)
    theta = arm3.theta
    for _ in range(20):
        qd = rng.normal(scale=0.3, size=3)
        Y = arm3.friction_regressor(qd)
        assert Y.shape == (3, 9)
        np.testing.assert_allclose(Y @ theta, arm3.friction(qd), rtol=1e-13, atol=1e-14)
        expected = [np.sqrt(2 * np.e) * (p["fbrk"] - p["fc"]) * np.exp(-(v / p["vst"]) ** 2) * v / p["vst"]
                    + p["fc"] * np.tanh(v / p["vcoul"]) + p["f"] * v for v, p in zip(qd, FRICTION)]
        np.testing.assert_allclose(arm3.friction(qd), expected, rtol=1e-13, atol=1e-14)
        # Block diagonal: joint i's friction depends on qd_i only.
        mask = np.kron(np.eye(3), np.ones((1, 3))) == 0
        assert np.all(Y[mask] == 0)


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_energy_is_conserved_without_friction_and_torque(gravity):
    arm = PlanarManipulator(masses=[5.0, 3.0, 1.0], lengths=[0.35, 0.30, 0.20], rotor_inertia=[0.1, 0.05, 0.01],
                            gravity=gravity)
    x0 = np.array([0.3, -0.5, 0.8, 1.5, -2.0, 3.0])

    def rhs(_, x):
        return np.concatenate([x[3:], arm.forward_dynamics(x[:3], x[3:], np.zeros(3))])

    sol = solve_ivp(rhs, (0.0, 3.0), x0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=False,
                    t_eval=np.linspace(0, 3, 31))
    assert sol.success
    energies = np.array([arm.energy(x[:3], x[3:]) for x in sol.y.T])
    # DOP853 at rtol 1e-11 drifts ~1e-10 relative over 3 s; a wrong C (not from the Christoffel
    # symbols) or a sign error in G changes the energy at the 1e-2 level.
    np.testing.assert_allclose(energies, energies[0], rtol=1e-8)


def test_casadi_dynamics_function_matches_numpy(arm3):
    rng = np.random.default_rng(3)
    x, u, d = rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
    xdot = np.array(arm3.dynamics(x, u, d)).reshape(-1)
    np.testing.assert_allclose(xdot[:3], x[3:])
    np.testing.assert_allclose(xdot[3:], arm3.forward_dynamics(x[:3], x[3:], u, d), rtol=1e-12)
    qdd = xdot[3:]
    np.testing.assert_allclose(arm3.inverse_dynamics(x[:3], x[3:], qdd, d), u, rtol=1e-10, atol=1e-12)


def test_defaults_are_uniform_rods_without_friction():
    arm = PlanarManipulator(masses=[2.0, 1.0], lengths=[0.4, 0.3])
    assert arm.com == (0.2, 0.15)
    np.testing.assert_allclose(arm.inertia, [2.0 * 0.16 / 12, 1.0 * 0.09 / 12])
    np.testing.assert_allclose(arm.friction([0.5, -1.0]), 0.0)
    assert arm.n == 2 and arm.n_theta == 6


def test_arm_is_immutable():
    arm = PlanarManipulator(masses=[1.0], lengths=[0.5])
    with pytest.raises(AttributeError, match="immutable"):
        arm.masses = (2.0,)


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(masses=[1.0, 2.0], lengths=[0.5]), "lengths: expected 2 values"),
    (dict(masses=[1.0, -2.0], lengths=[0.5, 0.4]), "masses: expected numbers > 0"),
    (dict(masses=[1.0], lengths=[0.5], inertia=[-0.1]), "inertia: expected numbers >= 0"),
    (dict(masses=[1.0], lengths=[0.5], friction=[{}, {}]), "friction: expected 1 StribeckFriction"),
    (dict(masses=[1.0], lengths=[0.5], gravity=-9.81), "gravity: expected a number >= 0"),
    (dict(masses=[1.0], lengths=[0.5], friction=[dict(vcoul=0.0)]), "vcoul: expected a number > 0"),
])
def test_bad_arguments_name_the_parameter(kwargs, pattern):
    with pytest.raises(SpecError, match=pattern):
        PlanarManipulator(**kwargs)
