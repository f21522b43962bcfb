"""Benchmark (not a test): the whole ``optilc design`` command at N = 10^4 for four laws.

Each row is one ``optilc design SPEC --out DIR`` run as a subprocess (what a user types: the
interpreter start, the imports, the synthesis, the certificate, 10 simulated trials, the
review, the figures, the report, summary.json and the law artifact), timed by the wall clock.
The loop is the lightly damped positioning loop of ``designs/fir_long_trial.yaml`` sampled at
5 ms, a 50 s task of 10^4 samples. The last column is the time over the issue's 5 s target, and
the phase times are the ``[... s]`` marks the command prints on stderr. All rows run in one
invocation, one after the other (these machines are shared: compare the rows of one table).

Run: ``python bench/bench_design_long.py [--samples N] [--repeat R]``
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The issue's target for each N = 10^4 design command, seconds.
TARGET = 5.0

LAWS = {
    "p_type": "{law: p_type, eta: 0.5, delay: 1}",
    "fir": "{law: fir, taps_before: 2, taps_after: 6, frequencies: 2048, q_filter: {cutoff: 0.2, order: 2}}",
    "norm_optimal": "{law: norm_optimal, qe: 1.0, s: 0.01, r: 0.0}",
    "constrained": "{law: constrained, qe: 1.0, s: 0.01, r: 0.0, bounds: {u_ff: {lower: -2.0, upper: 2.0}}}",
}

SPEC = """name: long-{law}
plant:    {{kind: transfer_function, num: [40], den: [1, 4, 40], dt: 0.005}}
feedback: {{kind: transfer_function, num: [4.5, -2.5], den: [1, 0]}}
task:
  samples: {samples}
  reference: "sin(0.5*t) + 0.5*sin(1.3*t)"
learning: {learning}
verify:
  trials: 10
"""


def design_seconds(spec: Path, out: Path) -> tuple[float, str]:
    """Wall time of one ``optilc design`` and its stderr."""
    command = [str(Path(sys.executable).parent / "optilc"), "design", str(spec), "--out", str(out), "--force"]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{spec.name}: optilc design exited {done.returncode}:\n{done.stderr}")
    return seconds, done.stderr


def phases(stderr: str) -> str:
    """The phase marks ``[x s]`` of the command's stderr, joined."""
    marks = []
    for line in stderr.splitlines():
        found = re.search(r"\[(\d+(?:\.\d+)?) s\]\s*$", line)
        if found:
            what = line.removeprefix("optilc: ").split(":")[0][:22]
            marks.append(f"{what} {found.group(1)}")
    return "; ".join(marks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=1, help="runs per law; the table shows the fastest")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        rows = []
        for law, learning in LAWS.items():
            spec = root / f"{law}.yaml"
            spec.write_text(SPEC.format(law=law, samples=arguments.samples, learning=learning))
            runs = [design_seconds(spec, root / f"out_{law}") for _ in range(arguments.repeat)]
            seconds, stderr = min(runs, key=lambda run: run[0])
            verdict = re.search(r"verdict: (\w+)", stderr)
            rows.append((law, seconds, verdict.group(1) if verdict else "?", phases(stderr)))
    print(f"optilc design at N = {arguments.samples} (10 trials, report, summary.json, law artifact); "
          f"fastest of {arguments.repeat}")
    print(f"{'law':<14}{'seconds':>9}{'/ 5 s':>8}  {'verdict':<8} phases (s)")
    for law, seconds, verdict, marks in rows:
        print(f"{law:<14}{seconds:>9.2f}{seconds / TARGET:>8.2f}  {verdict:<8} {marks}")


if __name__ == "__main__":
    main()
