"""Smooth joint references: minimum-jerk (quintic) segments between waypoints, with dwell times.

A motion is a list of waypoints ``w_0, ..., w_K`` (rows of joint angles) with one move time
``T_m`` per segment and a dwell time before the first move and after every move. Each move is
the minimum-jerk quintic (zero velocity and acceleration at both ends)::

    q(t) = w_m + (w_{m+1} - w_m) s(tau),  s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,  tau = (t - t_m)/T_m

so the reference is twice continuously differentiable and the arm starts and ends at rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError

__all__ = ["JointTrajectory", "minimum_jerk"]


def _blend(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(tau), s'(tau), s''(tau) of the minimum-jerk blend on [0, 1] (clipped outside)."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = 30 * tau ** 2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


@dataclass(frozen=True)
class JointTrajectory:
    """A sampled joint reference and the motion it came from.

    Attributes
    ----------
    t : (N,) ndarray
        Sample times k dt, s (k = 0..N-1, the last one the end of the motion).
    q, qd, qdd : (N, n) ndarray
        Reference angles (rad), velocities (rad/s) and accelerations (rad/s^2).
    waypoints : (K+1, n) ndarray
        The waypoints, rad.
    move_times, dwell_times : tuple of float
        K move times and K+1 dwell times (before the first move and after each), s.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    waypoints: np.ndarray
    move_times: tuple
    dwell_times: tuple

    @property
    def dt(self) -> float:
        """Sample time, s."""
        return float(self.t[1] - self.t[0])

    @property
    def duration(self) -> float:
        """Length of the motion, s."""
        return float(self.t[-1])

    @property
    def samples(self) -> int:
        return int(self.t.size)

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference at arbitrary times t (M,): q, q', q'' each (M, n)."""
        return _evaluate(np.asarray(t, dtype=float), self.waypoints, self.move_times, self.dwell_times)


def _evaluate(t, waypoints, move_times, dwell_times):
    q = np.tile(waypoints[0], (t.size, 1)).astype(float)
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    start = dwell_times[0]
    for m, duration in enumerate(move_times):
        step = waypoints[m + 1] - waypoints[m]
        s, ds, dds = _blend((t - start) / duration)
        inside = (t >= start) & (t <= start + duration)
        q += s[:, None] * step
        qd += np.where(inside, ds, 0.0)[:, None] * step / duration
        qdd += np.where(inside, dds, 0.0)[:, None] * step / duration ** 2
        start += duration + dwell_times[m + 1]
    return q, qd, qdd


def minimum_jerk(waypoints, move_times, dwell_times, *, dt: float, path: str = "task") -> JointTrajectory:
    """Sample a minimum-jerk motion through waypoints.

    Parameters
    ----------
    waypoints : (K+1, n) array_like
        Joint angles of the waypoints, rad; K >= 1.
    move_times : (K,) array_like
        Duration of each move, s (> 0).
    dwell_times : float or (K+1,) array_like
        Rest before the first move and after each move, s (>= 0); one number for all.
    dt : float
        Sample time, s; the total duration must be a whole number of samples (to 1e-9 s).
    path : str
        Key path for error messages.

    Returns
    -------
    JointTrajectory
        q, q', q'' sampled at k dt, k = 0..N-1, N = T/dt + 1.
    """
    points = np.asarray(waypoints, dtype=float)
    if points.ndim == 1:
        points = points[:, None]
    if points.ndim != 2 or points.shape[0] < 2:
        raise SpecError(f"expected at least two waypoints (rows of joint angles), got shape {points.shape}",
                        path=f"{path}.waypoints")
    moves = np.asarray(move_times, dtype=float).reshape(-1)
    if moves.size != points.shape[0] - 1:
        raise SpecError(f"expected {points.shape[0] - 1} move times (one per segment between waypoints), "
                        f"got {moves.size}", path=f"{path}.move_times")
    if np.any(moves <= 0) or not np.all(np.isfinite(moves)):
        raise SpecError(f"expected move times > 0 s, got {moves.tolist()}", path=f"{path}.move_times")
    dwells = np.asarray(dwell_times, dtype=float).reshape(-1)
    if dwells.size == 1:
        dwells = np.full(points.shape[0], dwells[0])
    if dwells.size != points.shape[0]:
        raise SpecError(f"expected one dwell time or {points.shape[0]} (before the first move and after each), "
                        f"got {dwells.size}", path=f"{path}.dwell_times")
    if np.any(dwells < 0) or not np.all(np.isfinite(dwells)):
        raise SpecError(f"expected dwell times >= 0 s, got {dwells.tolist()}", path=f"{path}.dwell_times")
    if not dt > 0:
        raise SpecError(f"expected a sample time > 0 s, got {dt!r}", path=f"{path}.dt")
    total = float(moves.sum() + dwells.sum())
    steps = round(total / dt)
    if steps < 1 or abs(steps * dt - total) > 1e-9 * max(1.0, total):
        raise SpecError(f"expected a total duration ({total:g} s) that is a whole number of samples of "
                        f"dt = {dt:g} s", path=f"{path}.dt")
    t = np.arange(steps + 1) * dt
    q, qd, qdd = _evaluate(t, points, tuple(moves), tuple(dwells))
    return JointTrajectory(t=t, q=q, qd=qd, qdd=qdd, waypoints=points, move_times=tuple(float(m) for m in moves),
                           dwell_times=tuple(float(d) for d in dwells))
