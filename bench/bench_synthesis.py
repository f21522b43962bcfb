"""Benchmark (not a test): design time of the synthesised learning laws against the trial length N.

Prints one table row per (design, N): wall-clock design time (cvxpy compilation + solver, the
result's ``solve_time``; imports and lifting not included), the
proven bound, the solver, its status and accuracy. The plants are two first-order lags lifted
from Markov data, ``h_k = 0.5 * 0.8^(k-1)`` and ``h_k = 0.65 * 0.6^(k-1)`` (k >= 1): a robust
design over two vertices.

Each row runs in a child process with a time cap (``--cap``, seconds); a design that exceeds it
is stopped and larger N of that design are skipped. Sizes above a structure's
``SAMPLE_LIMITS`` are skipped unless ``--ignore-limits`` (that is how the limits were measured).

Run: ``python bench/bench_synthesis.py [--sizes 6 10 20 40 60] [--cap 120] [--designs full causal]``

Adding a design (e.g. the FIR filter of optilc.synthesis.fir): write a function
``design(markov, samples, solver, ignore_limits) -> dict`` with keys bound, solver, status,
accuracy, parameters and time (seconds of the design itself; default the child's wall time),
optionally a ``design.limit()`` returning the largest N, and register it in ``DESIGNS`` below.
"""

from __future__ import annotations

import argparse
import multiprocessing
import queue
import time

import numpy as np

#: Markov data of the two benchmark plants (long enough for every N benchmarked).
MARKOV_LENGTH = 2001


def benchmark_markov() -> list[np.ndarray]:
    """Markov parameters h_0, h_1, ... of the two vertex plants (h_0 = 0: one-sample delay)."""
    k = np.arange(MARKOV_LENGTH - 1)
    return [np.concatenate([[0.0], 0.5 * 0.8**k]), np.concatenate([[0.0], 0.65 * 0.6**k])]


def lifted_design(structure: str, bandwidth: int | None = None):
    """Row function for :func:`optilc.synthesis.lifted_matrix` with one structure."""

    def design(markov, samples, solver, ignore_limits):
        import optilc
        from optilc.synthesis import lifted_matrix

        plants = [optilc.lift(h, samples) for h in markov]
        result = lifted_matrix(
            plants, structure=structure, bandwidth=bandwidth, solver=solver,
            max_samples=samples if ignore_limits else None,
        )
        return {"bound": result.bound, "solver": result.solver, "status": result.status,
                "accuracy": result.accuracy, "parameters": result.parameters,
                "time": result.solve_time, "iterations": result.iterations}

    def limit():
        from optilc.synthesis.lifted import SAMPLE_LIMITS

        return SAMPLE_LIMITS[structure]

    design.limit = limit
    return design


def fir_design(taps_before: int, taps_after: int, frequencies: int = 512):
    """Row function for :func:`optilc.synthesis.fir.fir_filter`: its size does not grow with N."""

    def design(markov, samples, solver, ignore_limits):
        import optilc
        from optilc.synthesis.fir import fir_filter

        plants = [optilc.lift(h, samples) for h in markov]
        # The dense lifted re-check is skipped (lifted_limit=0): the row times the SOCP itself.
        result = fir_filter(plants, taps_before=taps_before, taps_after=taps_after, frequencies=frequencies,
                            solver=solver, lifted_limit=0)
        return {"bound": result.bound, "solver": result.solver, "status": result.status,
                "accuracy": abs(result.bound_fine_grid - result.bound_design_grid),
                "parameters": taps_before + taps_after + 1, "time": result.solve_time, "iterations": 0}

    design.limit = lambda: MARKOV_LENGTH - 1
    return design


#: Designs benchmarked, by the name shown in the table.
DESIGNS = {
    "full": lifted_design("full"),
    "causal": lifted_design("causal"),
    "banded(5)": lifted_design("banded", 5),
    "toeplitz(5)": lifted_design("toeplitz", 5),
    # FIR / frequency-grid design: accuracy column = fine-grid minus design-grid bound.
    "fir(5+10, 512 w)": fir_design(5, 10),
}


def _child(name, samples, solver, ignore_limits, results):
    start = time.perf_counter()
    try:
        row = DESIGNS[name](benchmark_markov(), samples, solver, ignore_limits)
        row.setdefault("time", time.perf_counter() - start)
    except Exception as exc:  # reported in the table, not raised: a bench keeps going
        row = {"error": f"{type(exc).__name__}: {str(exc)[:60]}", "time": time.perf_counter() - start}
    results.put(row)


def run_row(name: str, samples: int, solver: str | None, cap: float, ignore_limits: bool) -> dict:
    """One design in a child process, stopped after ``cap`` seconds."""
    results = multiprocessing.Queue()
    child = multiprocessing.Process(target=_child, args=(name, samples, solver, ignore_limits, results))
    child.start()
    try:
        row = results.get(timeout=cap)
    except queue.Empty:
        row = {"error": f"stopped after the {cap:g} s cap", "time": float("nan"), "capped": True}
    child.join(timeout=5)
    if child.is_alive():
        child.terminate()
        child.join()
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 20, 40, 60, 80, 100, 120])
    parser.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=list(DESIGNS))
    parser.add_argument("--solver", default=None, help="force a cvxpy solver (default: by size)")
    parser.add_argument("--cap", type=float, default=120.0, help="seconds per row (default 120)")
    parser.add_argument("--ignore-limits", action="store_true",
                        help="run sizes above SAMPLE_LIMITS (to measure them)")
    args = parser.parse_args(argv)
    import cvxpy  # noqa: F401  imported once here, so forked children do not pay for it

    import optilc.synthesis.lifted  # noqa: F401

    header = (f"{'design':<12} {'N':>5} {'params':>7} {'solver':<9} {'status':<19} "
              f"{'time [s]':>9} {'iters':>6} {'bound':>9} {'accuracy':>9}")
    print(header)
    print("-" * len(header))
    for name in args.designs:
        limit = DESIGNS[name].limit() if hasattr(DESIGNS[name], "limit") else None
        capped = False
        for samples in sorted(args.sizes):
            if capped:
                print(f"{name:<12} {samples:>5} {'':>7} {'skipped: a smaller N exceeded the cap'}")
                continue
            if limit is not None and samples > limit and not args.ignore_limits:
                print(f"{name:<12} {samples:>5} {'':>7} skipped: above the limit N = {limit}")
                continue
            row = run_row(name, samples, args.solver, args.cap, args.ignore_limits)
            if "error" in row:
                capped = row.get("capped", False)
                print(f"{name:<12} {samples:>5} {'':>7} {row['error']}")
                continue
            print(f"{name:<12} {samples:>5} {row['parameters']:>7} {row['solver']:<9} "
                  f"{row['status']:<19} {row['time']:>9.2f} {row.get('iterations') or '':>6} "
                  f"{row['bound']:>9.5f} {row['accuracy']:>9.1e}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
