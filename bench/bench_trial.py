"""Benchmark (not a test): time per simulated trial of the 2DOF loop, CasADi vs a Python loop.

Prints a table: trial length N, the compiled CasADi mapaccum trial (first call includes the
construction of the function), later calls, and a plain Python/numpy loop over samples of the
same state-space loop. Run: ``python bench/bench_trial.py``.
"""

from __future__ import annotations

import time
import timeit

import numpy as np

from optilc import TwoDofLoop
from optilc.models.linear import from_roots, from_transfer_function


def python_loop(loop, u_ff, r):
    """Reference: the same loop stepped sample by sample in Python (numpy matrices)."""
    a, b, c, _ = loop.plant.matrices
    ak, bk, ck, dk = loop.feedback.matrices
    x, xk = np.zeros(a.shape[0]), np.zeros(ak.shape[0])
    y = np.zeros(len(u_ff))
    for i in range(len(u_ff)):
        y[i] = (c @ x)[0]
        e = r[i] - y[i]
        u = u_ff[i] + (ck @ xk + dk[:, 0] * e)[0]
        x = a @ x + b[:, 0] * u
        xk = ak @ xk + bk[:, 0] * e
    return y


def best_of(function, repeats: int = 5) -> float:
    """Fastest of ``repeats`` single calls, in seconds."""
    return min(timeit.repeat(function, number=1, repeat=repeats))


def main():
    plant = from_transfer_function([1.8], from_roots([-1, -2, -9.5]), dt=1.5, continuous=True)
    feedback = from_transfer_function([9.55, -3.55], [1, 0], dt=1.5, continuous=False, name="feedback")
    print(f"{'N':>7} {'casadi first [ms]':>18} {'casadi [ms]':>12} {'python loop [ms]':>17} {'max |dy|':>10}")
    for samples in (60, 1_000, 10_000, 100_000):
        loop = TwoDofLoop(plant=plant, feedback=feedback)
        rng = np.random.default_rng(0)
        u_ff, r = rng.standard_normal((samples, 1)), rng.standard_normal((samples, 1))
        start = time.perf_counter()
        trial = loop.simulate(u_ff, r)
        first = time.perf_counter() - start
        later = best_of(lambda: loop.simulate(u_ff, r))
        reference = python_loop(loop, u_ff[:, 0], r[:, 0])
        python = best_of(lambda: python_loop(loop, u_ff[:, 0], r[:, 0]), repeats=1)
        gap = np.max(np.abs(trial.y[:, 0] - reference))
        print(f"{samples:>7} {first * 1e3:>18.2f} {later * 1e3:>12.2f} {python * 1e3:>17.2f} {gap:>10.1e}")


if __name__ == "__main__":
    main()
