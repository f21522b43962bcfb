"""Benchmark (not a test): time per Newton ILC update, matrix-free, against a dense solve.

Plant: the damped pendulum of tests/test_nonlinear.py (OdePlant, RK4 with 10 sub-steps per
0.5 s sample) under proportional feedback. One update of :class:`optilc.laws.newton.NewtonIlc`
simulates the design model once (states), runs the compiled forward sweep that solves
``J_w du = e`` exactly and checks the residual with one ``J v`` product; Gauss-Newton runs LSQR on
``J v`` / ``J' w``. The dense column builds the full ``N x N`` CasADi Jacobian and solves with
numpy (only where N is within optilc.analysis.DENSE_LIMIT).

Run: ``python bench/bench_newton.py``
"""

from __future__ import annotations

import time
import timeit

import numpy as np

from optilc.laws.newton import NewtonIlc
from optilc.models.linear import from_transfer_function
from optilc.models.ode import OdePlant
from optilc.simulation.experiment import LearningProblem
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.trial_map import TrialMap

DT = 0.5  # s


def pendulum_loop() -> TwoDofLoop:
    plant = OdePlant.from_expressions(
        states={"th": "w", "w": "-g/l*sin(th) - c*w + u/(m*l**2)"}, inputs=["u"], outputs={"th": "th"},
        parameters={"g": 9.81, "l": 0.5, "m": 0.2, "c": 10.0}, dt=DT, substeps=10, name="pendulum")
    feedback = from_transfer_function([0.5], [1.0], dt=DT, continuous=False, name="feedback")
    return TwoDofLoop(plant=plant, feedback=feedback)


def best_of(function, repeats: int = 5) -> float:
    """Fastest of ``repeats`` single calls, in seconds."""
    return min(timeit.repeat(function, number=1, repeat=repeats))


def main() -> None:
    print(f"{'N':>6} {'build+1st [ms]':>15} {'newton [ms]':>12} {'jvp [ms]':>9} {'vjp [ms]':>9} "
          f"{'gauss-newton [ms]':>18} {'lsqr its':>9} {'dense J+solve [ms]':>19} {'residual':>9}")
    for samples in (500, 2000):
        loop = pendulum_loop()
        t = np.arange(samples) * DT
        reference = (np.sin(np.pi * t / (samples * DT)) ** 2)[:, None]
        problem = LearningProblem(loop=loop, samples=samples, reference=reference)
        u = np.zeros((samples, 1))
        trial_map = TrialMap(loop=loop, reference=reference)
        e = reference - trial_map.outputs(u)
        law = NewtonIlc()
        start = time.perf_counter()
        workspace = law.init(problem)
        law.update(workspace, u, e)
        first = time.perf_counter() - start
        newton = best_of(lambda: law.update(workspace, u, e))
        residual = law.state(workspace)["residual"]
        v = np.ones((samples, 1))
        trial_map.jvp(u, v), trial_map.vjp(u, v)
        jvp = best_of(lambda: trial_map.jvp(u, v))
        vjp = best_of(lambda: trial_map.vjp(u, v))
        gauss = NewtonIlc(method="gauss_newton", regularisation=1e-8, max_iterations=2000)
        gauss_workspace = gauss.init(problem)
        gauss_time = best_of(lambda: gauss.update(gauss_workspace, u, e), repeats=2)
        iterations = gauss.state(gauss_workspace)["iterations"]
        if samples <= 1500:
            def dense():
                J = trial_map.jacobian(u)
                return np.linalg.solve(J[1:, :-1], e[1:, 0])

            dense_time = f"{best_of(dense, repeats=2) * 1e3:.1f}"
        else:
            dense_time = "refused"
        print(f"{samples:>6} {first * 1e3:>15.1f} {newton * 1e3:>12.2f} {jvp * 1e3:>9.2f} {vjp * 1e3:>9.2f} "
              f"{gauss_time * 1e3:>18.1f} {iterations:>9d} {dense_time:>19} {residual:>9.1e}")


if __name__ == "__main__":
    main()
