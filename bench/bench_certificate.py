"""Benchmark (not a test): the certificate's cost before and after issue 11 item 5, and the 3x target.

Prints two tables, every number measured in this run:

1. Certificate time (``optilc.analysis.certify`` alone, after the design is built) of
   ``bench/norm_optimal_471.yaml`` (norm-optimal, 471-sample window),
   ``designs/prefilter_unstable.yaml`` (FIR law, 99-sample window) and, as a law that still gets
   both eta ranges, the same 471-sample loop with P-type learning (eta = 9.2, written to a
   temporary spec), with the optilc of ``--base``
   (before: the P-type eta ranges for every law, the monotone range by a bracketed search of
   ~100 dense SVDs, OpenBLAS's default two threads) and with this checkout (after: eta ranges
   only for a scalar gain, the monotone range in closed form, one BLAS thread). Both runs get
   the same spec file; the base is checked out with ``git worktree`` into a temporary folder and
   imported from there (``PYTHONPATH``), as scripts/compare_designs.py does. The certificate's
   spectral radius and largest singular value are printed for both, to show they agree, and for
   the P-type row the relative difference of the monotone range's far end (closed form against
   the old search).
2. The issue's target: ``optilc design bench/norm_optimal_471.yaml`` end to end (a fresh process:
   imports, build, certificate, 20 trials, assessment, review, report) against
   ``bench/plain_norm_optimal.py``, the same 20 trials written plainly with python-control and
   numpy (lifted T, ``solve(T'T + s I, T'e)`` per trial); wall-clock times of the two processes,
   their ratio (target: at most 3), and the largest relative difference of their per-trial error
   norms (the check that both ran the same trials; the last trials are 1e-11 of trial 0, where
   the two simulations' rounding gives relative gaps up to ~1e-6).

Each measurement is one run in a child process (``--repeats`` takes the fastest of several); the
machine's load moves the numbers, which is why before and after are measured together.

Run: ``python bench/bench_certificate.py [--base REV] [--repeats 1]``. The default base is the
parent of the first commit of item 5 ("Issue 11, item 5: eta ranges only ...").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NORM_OPTIMAL = REPO / "bench" / "norm_optimal_471.yaml"
PREFILTER = REPO / "designs" / "prefilter_unstable.yaml"
PLAIN = REPO / "bench" / "plain_norm_optimal.py"

#: The optilc before item 5: parent of its first commit.
DEFAULT_BASE = "f059f5d^"

#: Child program: build a design, time certify() alone, print the result as JSON.
CERTIFY = """
import json, sys, time
from optilc import analysis, design, spec
built = design.build(spec.load(sys.argv[1]))
problem = built.problem()
started = time.perf_counter()
c = analysis.certify(built.law, problem, plant_set=built.plant_set)
seconds = time.perf_counter() - started
ranges = [None if r is None or r.empty else [r.low, r.high] for r in (c.eta_range_asymptotic, c.eta_range_monotone)]
print(json.dumps({"seconds": seconds, "rho": c.spectral_radius, "sigma": c.max_singular_value, "eta": ranges}))
"""


def child(args: list[str], *, source: Path) -> tuple[float, str]:
    """Run ``python args`` with optilc imported from ``source``; (wall seconds, stdout)."""
    env = dict(os.environ, PYTHONPATH=str(source))
    started = time.perf_counter()
    result = subprocess.run([sys.executable, *args], cwd=source, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:3])} failed in {source}:\n{result.stderr[-2000:]}")
    return seconds, result.stdout


def certificate_time(spec: Path, source: Path, repeats: int) -> dict:
    """The fastest of ``repeats`` certify() timings of ``spec`` with the optilc of ``source``."""
    runs = [json.loads(child(["-c", CERTIFY, str(spec)], source=source)[1].splitlines()[-1]) for _ in range(repeats)]
    return min(runs, key=lambda run: run["seconds"])


def end_to_end(repeats: int) -> tuple[float, float, float]:
    """(optilc design seconds, plain script seconds, max relative gap of the error norms)."""
    optilc_times, plain_times = [], []
    with tempfile.TemporaryDirectory(prefix="optilc-bench-") as tmp:
        for _ in range(repeats):
            seconds, _ = child(["-m", "optilc.cli", "design", str(NORM_OPTIMAL), "--out", f"{tmp}/report",
                                "--force", "--quiet"], source=REPO)
            optilc_times.append(seconds)
            seconds, out = child([str(PLAIN)], source=REPO)
            plain_times.append(seconds)
        ours = json.loads(Path(f"{tmp}/report/summary.json").read_text())["verification"]["error_norm"]
    theirs = json.loads(out.splitlines()[-1])["error_norm"]
    gap = max(abs(a - b) / abs(b) for a, b in zip(ours, theirs, strict=True))
    return min(optilc_times), min(plain_times), gap


def worktree(rev: str, folder: Path) -> Path:
    """Check ``rev`` out into ``folder`` (detached git worktree)."""
    subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(folder), rev], cwd=REPO, check=True)
    return folder


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default=DEFAULT_BASE, help=f"the optilc before (a git revision; {DEFAULT_BASE})")
    parser.add_argument("--repeats", type=int, default=1, help="runs per measurement; the fastest is shown")
    args = parser.parse_args(argv)
    base_rev = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=REPO, check=True,
                              capture_output=True, text=True).stdout.strip()
    print(f"certificate time, optilc {base_rev} (before) and this checkout (after); load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'design':<30} {'window':>6} {'before [s]':>11} {'after [s]':>10} {'speed-up':>9} "
          f"{'rho before / after':>24} {'||M|| before / after':>24}  eta ranges after")
    with tempfile.TemporaryDirectory(prefix="optilc-bench-base-") as tmp:
        base = worktree(args.base, Path(tmp) / "base")
        p_type = Path(tmp) / "p_type_471.yaml"
        p_type.write_text(NORM_OPTIMAL.read_text().replace("name: norm-optimal-471", "name: p-type-471").replace(
            "learning: {law: norm_optimal, qe: 1.0, s: 0.001, r: 0.0}", "learning: {law: p_type, eta: 9.2}"))
        try:
            for spec, window in ((NORM_OPTIMAL, 471), (PREFILTER, 99), (p_type, 471)):
                before = certificate_time(spec, base, args.repeats)
                after = certificate_time(spec, REPO, args.repeats)
                if after["eta"] == [None, None]:
                    ranges = "not computed"
                else:
                    old, new = before["eta"][1], after["eta"][1]
                    gap = abs(new[1] - old[1]) / abs(old[1]) if old and new else float("nan")
                    ranges = f"{after['eta']}, monotone far end vs before: {gap:.1e} relative"
                print(f"{spec.stem:<30} {window:>6} {before['seconds']:>11.2f} {after['seconds']:>10.3f} "
                      f"{before['seconds'] / after['seconds']:>8.0f}x {before['rho']:>11.6g} / {after['rho']:<10.6g} "
                      f"{before['sigma']:>11.6g} / {after['sigma']:<10.6g}  {ranges}")
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=REPO, check=False)
    optilc_seconds, plain_seconds, gap = end_to_end(args.repeats)
    print()
    print("target: a 471-sample norm-optimal design end to end within 3x of a plain python-control script")
    print(f"{'optilc design [s]':>18} {'plain python-control [s]':>25} {'ratio':>6} {'target':>7} "
          f"{'max rel. gap of the 21 error norms':>35}")
    print(f"{optilc_seconds:>18.2f} {plain_seconds:>25.2f} {optilc_seconds / plain_seconds:>6.2f} {'<= 3':>7} "
          f"{gap:>35.1e}")


if __name__ == "__main__":
    main()
