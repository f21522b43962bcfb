"""A repetitive machine that optilc does not know: the stand-in for real hardware in the end-to-end test.

It runs one closed-loop trial of the task of ``designs/example_5_1.yaml`` (Example 5.1 of [SA],
ILC-NOTES section 8) on its own plant, which is **not** the design model:

    design model   G(s)   = 1.8 / ((s + 1)(s + 2)(s + 9.5))
    this machine   G_m(s) = 1.15 * 1.8 / ((s + 0.85)(s + 2)(s + 9.5))

that is, the DC gain of the design model times 1.15 and its slowest pole moved from -1 to -0.85
(time constant 1 s -> 1/0.85 = 1.18 s; DC gain 1.8/19 -> 2.07/16.15, x1.35 in all). Zero-order hold
at ``dt = 1.5 s``. The feedback is the spec's ``K(z) = (9.55 z - 3.55) / z``, i.e.
``u_fb(k) = 9.55 e_m(k) - 3.55 e_m(k-1)``. One sample, from rest at every trial (a repetitive
machine: nothing is carried from one call to the next except the files)::

    y(k)    = G_m x(k) + v(k) + n(k)      measured output (output disturbance v, noise n)
    e_m(k)  = r(k) - y(k)
    u(k)    = u_ff(k) + 9.55 e_m(k) - 3.55 e_m(k-1)
    x(k+1)  = A x(k) + B u(k)

with the spec's reference ``r(t) = sin(0.16 t) + square(0.2 t)``, where optilc's ``square(x)``
is ``sign(sin(x))`` (optilc/spec/expression_backends.py; square(0) = 0), the output disturbance
``v(t) = 0.4 sin(0.96 t)`` and white Gaussian measurement noise ``n`` of standard deviation
:data:`NOISE_STD`, drawn from ``numpy.random.default_rng([seed, trial])`` (so a trial is
reproducible from its number and the machine's seed, and trials have independent noise).

The plant is simulated in modal form, each pole ``p_i`` discretised exactly
(``a_i = exp(p_i dt)``, ``b_i = (a_i - 1) / p_i``), not with the state-space ZOH optilc uses;
the test computes the same plant's Markov parameters with scipy (``cont2discrete``) to check it.

Usage::

    python tests/machine_program.py --input NEXT.csv --output TRIAL.csv --trial K --seed S

``NEXT.csv`` holds ``t,u_ff`` (``t = k*dt``, 60 rows); ``TRIAL.csv`` gets ``t,y,u_ff`` with
``repr`` floats (the shortest text that reads back to the same float), written atomically.
Exit 0 on success, 2 on a bad input file or argument (the message on stderr). This file imports
numpy and the standard library only (never optilc).

References
----------
[SA] The source of Example 5.1 in ILC-NOTES section 8 (plant, feedback, task).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Sample time, s (the spec's ``plant.dt``).
DT = 1.5
#: Samples of one trial (the spec's ``task.samples``).
SAMPLES = 60
#: The machine's plant: gain and poles (rad/s) of G_m(s) = GAIN / prod(s - p_i). Design: 1.8, (-1, -2, -9.5).
PLANT_GAIN = 1.8 * 1.15
PLANT_POLES = (-0.85, -2.0, -9.5)
#: K(z) = (9.55 z - 3.55) / z: u_fb(k) = 9.55 e(k) - 3.55 e(k-1).
FEEDBACK_TAPS = (9.55, -3.55)
#: Standard deviation of the measurement noise on y (output units).
NOISE_STD = 0.005
#: The machine's clock: a feed-forward sample time may differ from k*dt by this much (relative to dt).
CLOCK_TOLERANCE = 1e-9


class BadInput(ValueError):
    """An input file or argument the machine cannot run (exit 2)."""


def reference(t: np.ndarray) -> np.ndarray:
    """(N,) ``r(t) = sin(0.16 t) + square(0.2 t)``, with optilc's ``square(x) = sign(sin(x))``."""
    return np.sin(0.16 * t) + np.sign(np.sin(0.2 * t))


def output_disturbance(t: np.ndarray) -> np.ndarray:
    """(N,) ``v(t) = 0.4 sin(0.96 t)``, added to the plant output (the spec's ``disturbance.output``)."""
    return 0.4 * np.sin(0.96 * t)


def modal_zoh(gain: float = PLANT_GAIN, poles=PLANT_POLES, dt: float = DT):
    """Exact ZOH of ``gain / prod(s - p_i)`` with distinct real poles, one first-order mode per pole.

    Returns
    -------
    a, b, c : (n,) ndarray
        ``x_i(k+1) = a_i x_i(k) + b_i u(k)``, ``y(k) = sum_i c_i x_i(k)``: ``a_i = exp(p_i dt)``,
        ``b_i = (a_i - 1) / p_i`` (the integral of ``exp(p_i s)`` over one sample), and the
        partial-fraction residues ``c_i = gain / prod_{j != i} (p_i - p_j)``.
    """
    p = np.asarray(poles, dtype=float)
    if len(set(p.tolist())) != p.size or np.any(p == 0):
        raise ValueError(f"expected distinct non-zero real poles, got {poles}")
    a = np.exp(p * dt)
    b = (a - 1.0) / p
    c = np.array([gain / np.prod([p[i] - p[j] for j in range(p.size) if j != i]) for i in range(p.size)])
    return a, b, c


def run_trial(u_ff: np.ndarray, *, noise: np.ndarray) -> np.ndarray:
    """(N,) measured output of one closed-loop trial from rest, for (N,) ``u_ff`` and (N,) noise."""
    a, b, c = modal_zoh()
    t = DT * np.arange(SAMPLES)
    r, v = reference(t), output_disturbance(t)
    x = np.zeros_like(a)
    previous_error = 0.0
    y = np.empty(SAMPLES)
    for k in range(SAMPLES):
        y[k] = float(c @ x) + v[k] + noise[k]
        error = r[k] - y[k]
        u = u_ff[k] + FEEDBACK_TAPS[0] * error + FEEDBACK_TAPS[1] * previous_error
        x = a * x + b * u
        previous_error = error
    return y


def read_feedforward(path: Path) -> np.ndarray:
    """(N,) ``u_ff`` of a ``t,u_ff`` file on this machine's clock ``t = k*dt``."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise BadInput(f"{path}: cannot read the feed-forward file: {error}") from None
    rows = [row for row in csv.reader(text.splitlines()) if row]
    if not rows or [cell.strip() for cell in rows[0]] != ["t", "u_ff"]:
        raise BadInput(f"{path}: expected the header 't,u_ff', got {','.join(rows[0]) if rows else 'an empty file'}")
    if len(rows) - 1 != SAMPLES:
        raise BadInput(f"{path}: expected {SAMPLES} samples (this machine's trial), got {len(rows) - 1}")
    try:
        table = np.array([[float(cell) for cell in row] for row in rows[1:]])
    except ValueError:
        raise BadInput(f"{path}: expected two numbers in every row after the header") from None
    if table.shape != (SAMPLES, 2) or not np.all(np.isfinite(table)):
        raise BadInput(f"{path}: expected {SAMPLES} rows of two finite numbers, got shape {table.shape}")
    clock = DT * np.arange(SAMPLES)
    if np.max(np.abs(table[:, 0] - clock)) > CLOCK_TOLERANCE * DT:
        raise BadInput(f"{path}: expected the times k*{DT:g} s (this machine's clock), got a time off by "
                       f"{np.max(np.abs(table[:, 0] - clock)):.3g} s")
    return table[:, 1]


def write_trial(path: Path, y: np.ndarray, u_ff: np.ndarray) -> None:
    """``t,y,u_ff`` with repr floats, through a temporary file renamed into place."""
    lines = ["t,y,u_ff"]
    lines += [f"{DT * k!r},{float(y[k])!r},{float(u_ff[k])!r}" for k in range(SAMPLES)]
    descriptor, staged = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(descriptor, "w", encoding="utf-8", newline="\n") as handle:
        handle.write("\n".join(lines) + "\n")
    os.replace(staged, path)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description="Run one trial of the test machine (example 5.1, off-model plant).")
    parser.add_argument("--input", required=True, type=Path, help="the feed-forward to play (t,u_ff)")
    parser.add_argument("--output", required=True, type=Path, help="the trial file to write (t,y,u_ff)")
    parser.add_argument("--trial", required=True, type=int, help="the trial's number (selects its noise)")
    parser.add_argument("--seed", required=True, type=int, help="the machine's noise seed")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.trial < 0 or args.seed < 0:
            raise BadInput(f"expected a trial number and a seed >= 0, got --trial {args.trial} --seed {args.seed}")
        u_ff = read_feedforward(args.input)
        noise = NOISE_STD * np.random.default_rng([args.seed, args.trial]).standard_normal(SAMPLES)
        y = run_trial(u_ff, noise=noise)
        if not all(map(math.isfinite, y)):
            raise BadInput("the trial diverged (non-finite output)")
        write_trial(args.output, y, u_ff)
    except BadInput as error:
        print(f"machine: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
