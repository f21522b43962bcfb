"""Benchmark (not a test): a non-linear 2000-sample trial as one compiled CasADi call vs scipy.

Plant: a damped pendulum (optilc.models.ode.OdePlant from safe expressions), sampled at 10 ms,
fixed-step RK4 with 4 sub-steps compiled into one ``mapaccum`` function per trial. Reference: a
plain Python loop over samples calling ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8) with the
input held over each sample, as a user without CasADi would write it. The CVODES column is the
same plant with ``integrator="cvodes"`` (tolerance 1e-10) inside the same compiled ``mapaccum``.

Run: ``python bench/bench_ode.py``
"""

from __future__ import annotations

import time
import timeit

import numpy as np
from scipy.integrate import solve_ivp

from optilc.models.ode import OdePlant

PARAMETERS = {"g": 9.81, "l": 0.5, "m": 0.2, "c": 1.0}  # m/s^2, m, kg, 1/s
DT = 0.01  # s


def pendulum(substeps: int) -> OdePlant:
    return OdePlant.from_expressions(
        states={"th": "w", "w": "-g/l*sin(th) - c*w + u/(m*l**2)"}, inputs=["u"], outputs={"y": "th"},
        parameters=PARAMETERS, dt=DT, substeps=substeps, name="pendulum")


def scipy_trial(u: np.ndarray) -> np.ndarray:
    p = PARAMETERS
    state = np.zeros(2)
    y = np.zeros(len(u))
    for k, torque in enumerate(u):
        y[k] = state[0]

        def field(_t, z, torque=torque):
            return [z[1], -p["g"] / p["l"] * np.sin(z[0]) - p["c"] * z[1] + torque / (p["m"] * p["l"] ** 2)]

        state = solve_ivp(field, (0.0, DT), state, rtol=1e-8, atol=1e-10).y[:, -1]
    return y


def best_of(function, repeats: int = 5) -> float:
    """Fastest of ``repeats`` single calls, in seconds."""
    return min(timeit.repeat(function, number=1, repeat=repeats))


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{'N':>6} {'casadi build+1st [ms]':>22} {'casadi RK4 [ms]':>16} {'casadi CVODES [ms]':>19} "
          f"{'scipy loop [ms]':>16} {'max |dy| RK4 [rad]':>19} {'max |dy| CVODES':>16}")
    for samples in (500, 2000, 8000):
        u = 0.05 * np.sin(np.arange(samples) * DT) + 0.01 * rng.standard_normal(samples)
        plant = pendulum(4)
        start = time.perf_counter()
        y = plant.simulate(u[:, None])[:, 0]
        first = time.perf_counter() - start
        later = best_of(lambda: plant.simulate(u[:, None]), 5)
        stiff = plant.with_integrator("cvodes", tolerance=1e-10)
        y_cvodes = stiff.simulate(u[:, None])[:, 0]
        adaptive = best_of(lambda: stiff.simulate(u[:, None]), 3)
        start = time.perf_counter()
        reference = scipy_trial(u)
        loop = time.perf_counter() - start
        print(f"{samples:>6} {first * 1e3:>22.1f} {later * 1e3:>16.2f} {adaptive * 1e3:>19.1f} {loop * 1e3:>16.0f} "
              f"{np.max(np.abs(y - reference)):>19.1e} {np.max(np.abs(y_cvodes - reference)):>16.1e}")


if __name__ == "__main__":
    main()
