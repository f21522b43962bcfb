"""Minimum-jerk joint references: waypoints, rest at the ends, derivatives, errors.

The derivatives are checked against numerical differentiation of q (central differences at
dt = 1 ms: error ~ dt^2 |q'''|, below 1e-4 here); the blend's closed form is
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (Flash and Hogan 1985).
"""

from __future__ import annotations

import numpy as np
import pytest

from optilc.errors import SpecError
from optilc.models.trajectories import minimum_jerk

WAYPOINTS = [[0.0, 0.0, 0.0], [0.9, -1.8, 0.9], [0.0, 0.0, 0.0], [-0.9, 1.8, -0.9], [0.0, 0.0, 0.0]]
MOVES = [3, 3, 3, 3]
DWELLS = [0.5, 1.0, 0.75, 1.0, 0.75]


@pytest.fixture(scope="module")
def wafer():
    return minimum_jerk(WAYPOINTS, MOVES, DWELLS, dt=0.001)


def test_samples_and_duration(wafer):
    assert wafer.samples == 16001 and wafer.q.shape == (16001, 3)
    assert wafer.duration == pytest.approx(16.0)
    assert wafer.dt == pytest.approx(0.001)


def test_passes_the_waypoints_at_rest(wafer):
    arrivals = np.cumsum(np.array(DWELLS[:-1]) + np.array(MOVES))  # end of each move, s
    for k, t_arrive in enumerate(arrivals):
        i = round(t_arrive / 0.001)
        np.testing.assert_allclose(wafer.q[i], WAYPOINTS[k + 1], atol=1e-12)
        np.testing.assert_allclose(wafer.qd[i], 0.0, atol=1e-12)
        np.testing.assert_allclose(wafer.qdd[i], 0.0, atol=1e-9)
    np.testing.assert_allclose(wafer.q[0], WAYPOINTS[0])
    np.testing.assert_allclose(wafer.q[-1], WAYPOINTS[-1], atol=1e-12)


def test_derivatives_match_finite_differences(wafer):
    dt = wafer.dt
    np.testing.assert_allclose(np.gradient(wafer.q, dt, axis=0)[1:-1], wafer.qd[1:-1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(wafer.qd, dt, axis=0)[1:-1], wafer.qdd[1:-1], atol=1e-3)


def test_blend_closed_form_and_peak_velocity():
    traj = minimum_jerk([[0.0], [2.0]], [4.0], 0.0, dt=0.01)
    tau = traj.t / 4.0
    np.testing.assert_allclose(traj.q[:, 0], 2.0 * (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5), atol=1e-12)
    # Peak velocity of a minimum-jerk move: 15/8 * distance / time, at mid-move.
    assert traj.qd[:, 0].max() == pytest.approx(15 / 8 * 2.0 / 4.0, rel=1e-12)


def test_at_evaluates_between_samples(wafer):
    q, qd, qdd = wafer.at(wafer.t[:50] + 0.0)
    np.testing.assert_allclose(q, wafer.q[:50])
    q_half, _, _ = wafer.at(np.array([2.0005]))
    assert wafer.q[2000, 0] < q_half[0, 0] < wafer.q[2001, 0]


def test_one_dwell_number_is_used_everywhere():
    traj = minimum_jerk([[0.0], [1.0], [0.0]], [1.0, 1.0], 0.5, dt=0.001)
    assert traj.dwell_times == (0.5, 0.5, 0.5)
    assert traj.duration == pytest.approx(3.5)


@pytest.mark.parametrize("args, pattern", [
    (([[0.0]], [1.0], 0.0), r"task\.waypoints: expected at least two waypoints"),
    (([[0.0], [1.0]], [1.0, 2.0], 0.0), r"task\.move_times: expected 1 move times"),
    (([[0.0], [1.0]], [-1.0], 0.0), r"task\.move_times: expected move times > 0"),
    (([[0.0], [1.0]], [1.0], [0.1, 0.2, 0.3]), r"task\.dwell_times: expected one dwell time or 2"),
    (([[0.0], [1.0]], [1.0], [-0.1, 0.0]), r"task\.dwell_times: expected dwell times >= 0"),
    (([[0.0], [1.0]], [1.0005], 0.0), r"task\.dt: expected a total duration"),
])
def test_bad_motion_names_its_key(args, pattern):
    with pytest.raises(SpecError, match=pattern):
        minimum_jerk(*args, dt=0.001)
