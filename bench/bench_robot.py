"""Benchmark (not a test): one robot trial as a compiled CasADi call vs a plain Python/scipy loop.

Arm, motion, feedback and law: designs/robot_ailc_3dof.yaml (3 links, Stribeck friction, 16 s at
1 ms = 16,001 samples, the proposed adaptive ILC, RK4 with the design's sub-steps). The CasADi
column is one trial of :class:`optilc.simulation.loop.TwoDofLoop` with the law's in-trial dynamics
(mapaccum of the loop step, CasADi virtual machine, no JIT); the
scipy column is the same sampled loop written as a user without CasADi would: a Python loop over
samples, the controller in numpy, the arm integrated over each sample by
``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8) with the torque held. The scipy loop runs on the
first ``SCIPY_SECONDS`` of the motion and is scaled to the whole trial (it is linear in N).

Run: ``python bench/bench_robot.py``
"""

from __future__ import annotations

import time
import timeit
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from optilc import design, spec

DESIGN = Path(__file__).resolve().parents[1] / "designs" / "robot_ailc_3dof.yaml"
SCIPY_SECONDS = 1.0


def scipy_trial(built, law, samples: int):
    """The proposed law's sampled loop in numpy + solve_ivp, over the first ``samples``."""
    arm, ref, L, a = built.loop.plant.arm, built.trajectory, built.loop.feedback.L, built.loop.feedback.a
    torque = -built.disturbances.input
    n, dt = arm.n, ref.dt
    gamma = law.gamma_vector(arm.n_theta)
    x = np.concatenate([ref.q[0], ref.qd[0]])
    theta = law.initial_theta(arm.n_theta)
    q = np.zeros((samples, n))
    for k in range(samples):
        q[k] = x[:n]
        e, ed = ref.q[k] - x[:n], ref.qd[k] - x[n:]
        z = ed + a * e
        M, C, Y = arm.mass_matrix(x[:n]), arm.coriolis(x[:n], x[n:]), arm.friction_regressor(x[n:])
        u = L @ z + M @ ref.qdd[k] + C @ ref.qd[k] + a * (M @ ed + C @ e) + Y @ theta
        theta = theta + dt * gamma * (Y.T @ z)
        d = torque[k]
        x = solve_ivp(lambda _t, s: np.concatenate([s[n:], arm.forward_dynamics(s[:n], s[n:], u, d)]),
                      (0.0, dt), x, rtol=1e-8, atol=1e-10).y[:, -1]
    return q


def main() -> None:
    built = design.build(spec.load(DESIGN))
    law, plant = built.law, built.loop.plant
    N, n = built.trajectory.samples, plant.arm.n
    in_trial = law.in_trial(built.problem())
    print(f"{'substeps':>8} {'build [s]':>10} {'casadi trial [s]':>17} {'scipy loop, whole trial [s]':>28} "
          f"{'speed-up':>9} {'max |dq| first ' + str(SCIPY_SECONDS) + ' s [rad]':>28}")
    for substeps in (plant.substeps, 2 * plant.substeps, 10):
        loop = built.loop.with_plant(plant.with_substeps(substeps))
        u_l, theta0 = np.zeros((N, n)), law.initial_theta(plant.arm.n_theta)

        def trial():
            return loop.simulate(u_l, built.reference, input_disturbance=built.disturbances.input,
                                 reference_rate=built.reference_rate,
                                 reference_acceleration=built.reference_acceleration, in_trial=in_trial,
                                 in_trial_state=theta0)

        started = time.perf_counter()
        record = trial()
        build_time = time.perf_counter() - started
        casadi_time = min(timeit.repeat(trial, number=1, repeat=3))
        part = round(SCIPY_SECONDS / built.trajectory.dt)
        started = time.perf_counter()
        q = scipy_trial(built, law, part)
        scipy_time = (time.perf_counter() - started) * N / part
        print(f"{substeps:>8} {build_time - casadi_time:>10.2f} {casadi_time:>17.3f} {scipy_time:>28.1f} "
              f"{scipy_time / casadi_time:>9.0f} {np.max(np.abs(q - record.y[:part])):>28.1e}")


if __name__ == "__main__":
    main()
