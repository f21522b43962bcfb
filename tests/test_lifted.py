"""lift(): the lifted Toeplitz model against time-domain simulation and closed forms."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.signal import dlsim

from optilc import lift
from optilc.errors import DimensionError, SpecError
from tests.conftest import zoh_markov


def test_example_first_markov_matches_book_and_scipy(example_plant):
    # [SA] Example 5.1: h_1 = 0.0535 (3 digits in the book); scipy's ZOH is the exact reference.
    lifted = lift(example_plant.system, 59)
    reference = zoh_markov([1.8], np.poly([-1, -2, -9.5]), 1.5, 62)
    assert lifted.relative_degree == 1 and lifted.delay == 1
    np.testing.assert_allclose(lifted.markov[:62, 0, 0], reference, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(lifted.first_markov[0, 0], 0.0535, atol=5e-5)


@pytest.mark.parametrize("representation", ["ss", "tf"])
def test_H_times_u_equals_time_domain_simulation(example_plant, representation):
    # Identity: y(d .. d+N-1) = H u(0 .. N-1) with zero initial state (ILC-NOTES 5.10-5.14).
    system = example_plant.system if representation == "ss" else control.ss2tf(example_plant.system)
    N = 40
    lifted = lift(system, N)
    u = np.random.default_rng(1).standard_normal(N)
    a, b, c, d = (np.asarray(m) for m in (example_plant.system.A, example_plant.system.B,
                                           example_plant.system.C, example_plant.system.D))
    _, y, _ = dlsim((a, b, c, d, 1.5), np.concatenate([u, np.zeros(1)]))
    np.testing.assert_allclose(lifted.H @ u, y[1:N + 1, 0], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(lifted.apply(u[:, None])[:, 0], lifted.H @ u, rtol=1e-12, atol=1e-15)


def test_mimo_time_major_stacking_matches_simulation():
    rng = np.random.default_rng(3)
    a = np.diag([0.5, -0.3, 0.8])
    b, c = rng.standard_normal((3, 2)), rng.standard_normal((2, 3))
    system = control.ss(a, b, c, np.zeros((2, 2)), 0.1)
    N = 12
    lifted = lift(system, N)
    assert lifted.H.shape == (N * 2, N * 2)
    u = rng.standard_normal((N, 2))
    _, y, _ = dlsim((a, b, c, np.zeros((2, 2)), 0.1), np.vstack([u, np.zeros((1, 2))]))
    # Time-major: rows [y1(1), y2(1), y1(2), ...], columns [u1(0), u2(0), u1(1), ...].
    np.testing.assert_allclose(lifted.H @ u.reshape(-1), y[1:N + 1].reshape(-1), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(lifted.H[:2, :2], c @ b, rtol=1e-12)


def test_markov_data_siso_and_assumed_delay_layout():
    # h = [0, 0, 0.1, 0.5, 0.2]: relative degree 2. Assumed delay 3 puts h_2 above the diagonal:
    # H'_{ij} = h_{3+i-j} (ILC-NOTES section 2).
    h = np.array([0.0, 0.0, 0.1, 0.5, 0.2])
    true = lift(h, 4)
    assert true.relative_degree == 2 and true.delay == 2
    np.testing.assert_allclose(np.diag(true.H), 0.1)
    np.testing.assert_allclose(np.triu(true.H, 1), 0.0)
    longer = lift(h, 4, delay=3)
    expected = np.array([[0.5, 0.1, 0, 0], [0.2, 0.5, 0.1, 0], [0, 0.2, 0.5, 0.1], [0, 0, 0.2, 0.5]])
    np.testing.assert_allclose(longer.H, expected, atol=0)
    shorter = lift(h, 4, delay=1)
    np.testing.assert_allclose(np.diag(shorter.H), 0.0)
    assert longer.relative_degree == shorter.relative_degree == 2


def test_round_off_markov_parameter_is_not_the_relative_degree():
    # ss -> tf conversions leave ~1e-17 entries (ILC-NOTES pitfall): they must not count.
    h = np.array([1e-17, 0.2, 0.1])
    assert lift(h, 3).relative_degree == 1


def test_continuous_system_is_rejected_with_hint():
    with pytest.raises(SpecError, match="continuous: give dt"):
        lift(control.tf([1], [1, 1]), 10)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((3, 2)), "shape"),
    (np.zeros((2, 1, 1, 1)), "shape"),
])
def test_markov_data_with_wrong_shape(bad, match):
    with pytest.raises(DimensionError, match=match):
        lift(bad, 3)


@pytest.mark.parametrize("kwargs, match", [
    ({"samples": 0}, "samples: expected a positive integer"),
    ({"samples": 3, "delay": -1}, "delay: expected a non-negative integer"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(SpecError, match=match):
        lift(np.array([0.0, 1.0]), **kwargs)


def test_all_zero_markov_parameters():
    with pytest.raises(SpecError, match="all Markov parameters are zero"):
        lift(np.zeros(4), 3)


def test_relative_degree_of_an_unstable_system_is_read_from_its_first_parameters():
    # Pole at z = 3: h_k = 3^(k-1) grows past 1e10 h_1 within the lifted window; the early,
    # small but exact h_1 must still count (Cayley-Hamilton: only h_0 .. h_n decide).
    system = control.ss([[3.0]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    lifted = lift(system, 40)
    assert lifted.relative_degree == 1
    np.testing.assert_allclose(lifted.markov[1:6, 0, 0], 3.0 ** np.arange(5), rtol=1e-15)
