"""Benchmark (not a test): the structured (Riccati) norm-optimal update against the dense one (issue 13, item 8).

Prints one table, every number measured in this run, on the plant of designs/fir_long_trial.yaml
(G(s) = 40 / (s^2 + 4 s + 40), zero-order hold at 20 ms) with qe = 1, s = 0.01, r = 0, for
N = 500, 2000, 10^4 and 10^5 samples:

- *dense*, the way a dense implementation updates: the lifted T of the window, and every trial
  ``solve(qe T'T + (s + r) I, qe T'e - r u)`` (``numpy.linalg.solve``, no factor kept between
  trials), only where T fits (N <= 5000);
- *dense, factor kept*: one Cholesky factor per experiment, one ``cho_solve`` per trial (what
  optilc's dense path does below 1500 samples);
- *Riccati*: ``riccati_gains`` once per experiment, ``riccati_step`` per trial
  (:mod:`optilc.laws.norm_optimal_riccati`), no lifted matrix.

Columns: setup time (T, or the factor, or the gains), time per update, the ratio of the dense
update to the Riccati update, and the largest relative difference between the updates (the
check that they solve the same problem). One run each (``--repeats`` takes the fastest); the
machine is shared, so only ratios measured together mean anything. BLAS runs on one thread
(threadpoolctl), as optilc's dense algebra does.

Run: ``python bench/bench_norm_optimal_long.py [--sizes 500 2000 10000 100000] [--repeats 1]``.
"""

from __future__ import annotations

import argparse
import time

import control
import numpy as np
from scipy.linalg import cho_factor, cho_solve
from threadpoolctl import threadpool_limits

from optilc.laws.norm_optimal_riccati import riccati_gains, riccati_step
from optilc.models.lifted import markov_parameters, toeplitz_blocks

DENSE_MAX = 5000
QE, S, R = 1.0, 0.01, 0.0


def _best(function, repeats: int) -> tuple[float, object]:
    best, value = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - started)
    return best, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    system = control.ss(control.c2d(control.tf([40.0], [1.0, 4.0, 40.0]), 0.02))
    delay = 1
    rng = np.random.default_rng(0)
    header = (f"{'N':>7}  {'dense setup':>11}  {'dense/update':>12}  {'kept setup':>10}  {'kept/update':>11}  "
              f"{'Riccati setup':>13}  {'Riccati/update':>14}  {'dense : Riccati':>15}  {'max rel diff':>12}")
    print(header)
    with threadpool_limits(limits=1, user_api="blas"):
        for samples in args.sizes:
            window = samples - delay
            e, u = rng.normal(size=(samples, 1)), np.zeros((samples, 1))
            setup, gains = _best(lambda: riccati_gains(system, samples=samples, delay=delay, qe=QE, s=S, r=R),
                                 args.repeats)
            step_time, step = _best(lambda: riccati_step(gains, e, u), args.repeats)
            row = {"dense setup": "-", "dense/update": "-", "kept setup": "-", "kept/update": "-", "ratio": "-",
                   "diff": "-"}
            if samples <= DENSE_MAX:
                t_setup, T = _best(lambda: toeplitz_blocks(markov_parameters(system, samples + 1), window,
                                                           offset=delay), args.repeats)
                rhs = QE * T.T @ e[delay:].reshape(-1) - R * u[:window].reshape(-1)
                dense_time, dense = _best(lambda: np.linalg.solve(QE * T.T @ T + (S + R) * np.eye(window), rhs),
                                          args.repeats)
                kept_setup, factor = _best(lambda: cho_factor(QE * T.T @ T + (S + R) * np.eye(window)), args.repeats)
                kept_time, _ = _best(lambda: cho_solve(factor, QE * T.T @ e[delay:].reshape(-1)), args.repeats)
                difference = float(np.max(np.abs(step[:, 0] - dense)) / np.max(np.abs(dense)))
                row.update({"dense setup": f"{t_setup:.3f} s", "dense/update": f"{dense_time:.3f} s",
                            "kept setup": f"{kept_setup:.3f} s", "kept/update": f"{kept_time:.4f} s",
                            "ratio": f"{dense_time / step_time:.1f}x", "diff": f"{difference:.1e}"})
            print(f"{samples:>7}  {row['dense setup']:>11}  {row['dense/update']:>12}  {row['kept setup']:>10}  "
                  f"{row['kept/update']:>11}  {setup:>11.3f} s  {step_time:>12.3f} s  {row['ratio']:>15}  "
                  f"{row['diff']:>12}", flush=True)


if __name__ == "__main__":
    main()
