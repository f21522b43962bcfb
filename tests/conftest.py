"""Shared fixtures: the plant and loop of Example 5.1 of [SA] (ILC-NOTES section 8), and the reports of
every shipped design (``shipped_reports``, designed once per test session)."""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

#: Native trial code (optilc/models/compiled.py) is cached in a folder of this session, removed at
#: exit, so the tests neither read nor fill the user's ~/.cache/optilc; the CLI subprocesses inherit
#: it. An OPTILC_CACHE_DIR set by the caller is kept.
if "OPTILC_CACHE_DIR" not in os.environ:
    os.environ["OPTILC_CACHE_DIR"] = tempfile.mkdtemp(prefix="optilc-test-cache-")
    atexit.register(shutil.rmtree, os.environ["OPTILC_CACHE_DIR"], ignore_errors=True)

REPO = Path(__file__).resolve().parents[1]
DESIGNS = REPO / "designs"
#: The stems of the shipped designs, designs/*.yaml, sorted (for parametrising over them).
SHIPPED = tuple(sorted(path.stem for path in DESIGNS.glob("*.yaml")))


class ShippedReports(dict):
    """``{stem: out_dir}`` of the shipped designs, with what the CLI said about each.

    Attributes
    ----------
    codes : dict of str to int
        The exit code of ``optilc design SPEC --out DIR --quiet --strict``: 0, or 3
        (``cli.EXIT_REJECTED``) when the design review rejects the design (the report is written).
    stdout : dict of str to str
    stderr : dict of str to str
        What the CLI printed on stderr (with ``--quiet``: the verdict line, or the error).
    seconds : dict of str to float
        Wall time of each design.
    """

    def __init__(self):
        super().__init__()
        self.codes: dict[str, int | None] = {}
        self.stderr: dict[str, str] = {}
        self.stdout: dict[str, str] = {}
        self.seconds: dict[str, float] = {}


@pytest.fixture(scope="session")
def shipped_reports(tmp_path_factory) -> ShippedReports:
    """Every shipped design, designs/*.yaml, designed once with the real CLI into a temporary folder.

    Runs the real console command ``optilc design designs/STEM.yaml --out TMP/STEM --quiet
    --strict`` (a subprocess; about 3-5 minutes for all of them on two cores), so a test that only
    reads a shipped design's ``summary.json`` or ``report.html`` does not design it again.
    ``--strict`` changes nothing but the exit code of a rejected design (3 instead of 0).

    Returns
    -------
    ShippedReports
        ``{stem: out_dir}`` for every spec; ``out_dir`` holds ``report.html`` and ``summary.json``
        when the design succeeded. The exit codes and stderr are in ``.codes`` and ``.stderr``.
        A design that fails is recorded, not raised: the tests that read it fail, the others run.
    """
    optilc = str(Path(sys.executable).parent / "optilc")  # the console script pip installed
    root = tmp_path_factory.mktemp("shipped")
    reports = ShippedReports()
    for stem in SHIPPED:
        out = root / stem
        started = time.perf_counter()
        made = subprocess.run([optilc, "design", str(DESIGNS / f"{stem}.yaml"), "--out", str(out), "--quiet",
                               "--strict"], capture_output=True, text=True, timeout=600)
        reports.seconds[stem] = time.perf_counter() - started
        reports[stem], reports.codes[stem], reports.stderr[stem] = out, made.returncode, made.stderr
        reports.stdout[stem] = made.stdout
    return reports


@pytest.fixture(scope="session")
def example_plant():
    """G(s) = 1.8 / ((s+1)(s+2)(s+9.5)), zero-order hold at T = 1.5 s."""
    from optilc.models.linear import from_roots, from_transfer_function

    return from_transfer_function([1.8], from_roots([-1, -2, -9.5]), dt=1.5, continuous=True)


@pytest.fixture(scope="session")
def example_feedback():
    """K(z) = (9.55 z - 3.55) / z."""
    from optilc.models.linear import from_transfer_function

    return from_transfer_function([9.55, -3.55], [1, 0], dt=1.5, continuous=False, name="feedback")


@pytest.fixture(scope="session")
def example_loop(example_plant, example_feedback):
    from optilc.simulation.loop import TwoDofLoop

    return TwoDofLoop(plant=example_plant, feedback=example_feedback)


@pytest.fixture(scope="session")
def example_signals():
    """t, r(t) = sin(0.16 t) + square(0.2 t) (square(0) = 0), v(t) = 0.4 sin(0.96 t); N = 60."""
    t = 1.5 * np.arange(60)
    reference = np.sin(0.16 * t) + np.sign(np.sin(0.2 * t))
    disturbance = 0.4 * np.sin(0.96 * t)
    return t, reference[:, None], disturbance[:, None]


def zoh_markov(num, den, dt, count):
    """Markov parameters of a continuous SISO tf discretised with ZOH, via scipy (independent)."""
    from scipy.signal import cont2discrete, dimpulse, tf2ss

    a, b, c, d, _ = cont2discrete(tf2ss(num, den), dt, method="zoh")
    _, (h,) = dimpulse((a, b, c, d, dt), n=count)
    return h[:, 0]
