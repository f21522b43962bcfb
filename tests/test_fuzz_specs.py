"""A fuzzer of the shipped specs (issue 15, item 7): mutated specs never crash, hang or escape optilc.

hypothesis mutates every spec in designs/ (a value's type, NaN and infinities, huge and negative
sizes, file paths out of the folder, expressions that try to run code or blow up, YAML structure:
keys removed, unknown keys, lists for mappings) with a fixed seed (``derandomize``) and a bounded
number of cases, and runs ``optilc validate`` on each (in this process), and a smaller sample
through ``optilc design`` (in a subprocess with a memory limit and a timeout). Each run must end
with exit 0 (a mutation the schema accepts), 1 or 2 with an ``optilc:`` message and no traceback,
write nothing but what ``design`` writes, and execute nothing (no canary file appears).
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from optilc import cli
from optilc.spec import safe_yaml
from tests.conftest import DESIGNS, SHIPPED

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

#: Cases: validate runs in this process (fast); design runs in a subprocess.
VALIDATE_CASES = 1500
DESIGN_CASES = 16
#: Bounds of one case (a refusal must be quick; a design that is accepted may take its time).
VALIDATE_SECONDS = 20.0
DESIGN_SECONDS = 240.0
DESIGN_MEMORY = 6 * 2**30
CANARY = "optilc_fuzz_canary"

#: Replacement values: wrong types, non-finite and extreme numbers, sizes, paths, expressions.
HOSTILE = [
    None, True, False, 0, -1, 1, 2**63, -(2**63), 10**400, 1e308, -1e308, 1e-320, float("nan"), float("inf"),
    float("-inf"), 1e9, 1e7, 3.5, "", " ", "x", "1e-4", "nan", "inf", "__import__('os')",
    f"__import__('os').system('touch {CANARY}')", f"open('{CANARY}', 'w')", "().__class__.__bases__[0]",
    "exp(1e308)", "t**t**t**t", "1/0", "sin(" * 60 + "t" + ")" * 60, "+".join(["t"] * 500), "a" * 10_000,
    "../../../../etc/passwd", "/proc/self/environ", "/dev/zero", "/proc/self/mem", "nul\x00byte",
    {"csv": "../../../../etc/shadow"}, {"csv": "/etc/passwd", "column": "x"}, {"csv": "missing.csv", "skip_header": 1e20},
    [], [[]], {}, {"roots": [1] * 400}, {"roots": [1e12]}, [1e12], [0], [[1, 2], [3]], list(range(300)),
    "!!python/object/apply:os.system ['true']", {"kind": "nope"}, {"law": "nope"},
]
SIZE_KEYS = ("samples", "trials", "taps_before", "taps_after", "frequencies", "runs", "samples_per_trial", "dt",
             "substeps", "skip_header", "grid")


def _paths(tree, prefix=()):
    """Every (path, value) in a parsed spec, mappings and lists alike."""
    yield prefix, tree
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(tree, list):
        for index, value in enumerate(tree):
            yield from _paths(value, (*prefix, index))


def _set(tree, path, value):
    node = tree
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value


def _node(tree, path):
    for step in path:
        tree = tree[step]
    return tree


def _delete(tree, path):
    node = tree
    for step in path[:-1]:
        node = node[step]
    del node[path[-1]]


BASES = {stem: safe_yaml.parse((DESIGNS / f"{stem}.yaml").read_text(encoding="utf-8"), stem) for stem in SHIPPED}


ALL_ACTIONS = ("replace", "replace", "scale", "scale", "size", "delete", "unknown", "wrap")
#: design runs mostly specs that still validate: numbers scaled, one value replaced now and then.
DESIGN_ACTIONS = ("scale", "scale", "scale", "replace")


@st.composite
def mutated_spec(draw, actions=ALL_ACTIONS, most=3, cut=True) -> str:
    """YAML text of a shipped spec with one to ``most`` mutations (and, with ``cut``, maybe cut short)."""
    stem = draw(st.sampled_from(SHIPPED))
    tree = copy.deepcopy(BASES[stem])
    for _ in range(draw(st.integers(1, most))):
        paths = [p for p, _ in _paths(tree) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(actions))
        if action == "scale":  # a number made larger, smaller, negative or zero: deeper into the design
            numbers = [p for p, v in _paths(tree) if p and isinstance(v, (int, float)) and not isinstance(v, bool)]
            if not numbers:
                continue
            path = draw(st.sampled_from(numbers))
            _set(tree, path, _node(tree, path) * draw(st.sampled_from([-1, 0, 1e-6, 0.5, 2, 1e3, 1e6, 1e12])))
            continue
        if action in ("size", "unknown") and not isinstance(_node(tree, path[:-1]), dict):
            action = "replace"  # keys are added to mappings only
        if action == "replace":
            _set(tree, path, copy.deepcopy(draw(st.sampled_from(HOSTILE))))
        elif action == "size":
            key = draw(st.sampled_from(SIZE_KEYS))
            parent = path[:-1]
            _set(tree, (*parent, key) if parent else (key,), draw(st.sampled_from([0, -5, 1, 10**9, 1e7, 2.5, 10**30])))
        elif action == "delete":
            _delete(tree, path)
        elif action == "unknown":
            _set(tree, (*path[:-1], draw(st.sampled_from(["", "etaa", "__class__", "x" * 300]))), 1)
        else:  # a list where a mapping or a value was, or a mapping of it
            old = draw(st.sampled_from([lambda v: [v], lambda v: {"value": v}, lambda v: [v, v]]))
            node = tree
            for step in path[:-1]:
                node = node[step]
            node[path[-1]] = old(node[path[-1]])
    text = yaml.safe_dump(tree, sort_keys=False, allow_unicode=False)
    if cut and draw(st.booleans()) and len(text) > 20:  # a YAML-level cut: half a document
        text = text[: draw(st.integers(1, len(text) - 1))]
    return text


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


@settings(max_examples=VALIDATE_CASES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(text=mutated_spec())
def test_validate_never_crashes_on_a_mutated_spec(text, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    spec = folder / "spec.yaml"
    spec.write_text(text, encoding="utf-8")
    before = _files(folder)
    stderr = io.StringIO()
    started = time.perf_counter()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stderr(stderr):
            code = cli.main(["validate", str(spec)])  # any exception here is a crash (a traceback)
    finally:
        os.chdir(cwd)
    took = time.perf_counter() - started
    message = stderr.getvalue()
    hypothesis.event(f"validate exit {code}")
    assert code in (0, 1, 2), (code, message)
    assert message.startswith("optilc: ") and "Traceback" not in message, message
    assert _files(folder) == before, "validate wrote a file"
    assert not (folder / CANARY).exists() and not Path(CANARY).exists(), "an expression was executed"
    assert took < VALIDATE_SECONDS, f"validate took {took:.1f} s"
    assert math.isfinite(took)


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (DESIGN_MEMORY, DESIGN_MEMORY))


@settings(max_examples=DESIGN_CASES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture])
@given(text=mutated_spec(actions=DESIGN_ACTIONS, most=1, cut=False))
def test_design_never_crashes_on_a_mutated_spec(text, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz_design")
    spec = folder / "spec.yaml"
    spec.write_text(text, encoding="utf-8")
    before = _files(folder)
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "optilc.cli", "design", str(spec), "--out", str(folder / "out"),
                             "--quiet"], cwd=folder, capture_output=True, text=True, timeout=DESIGN_SECONDS,
                            preexec_fn=_limit_memory)
    took = time.perf_counter() - started
    hypothesis.event(f"design exit {result.returncode}")
    assert result.returncode in (0, 1, 2), (result.returncode, result.stderr[-2000:])
    assert "Traceback" not in result.stderr and result.stderr.startswith("optilc: "), result.stderr[-2000:]
    written = _files(folder) - before
    if result.returncode == 0:
        assert written == {"out", "out/report.html", "out/summary.json", "out/law", "out/law/law.json",
                           "out/law/law.npz", "out/law/u_ff.csv"}
    else:
        assert written == set(), f"a failed design wrote {written}"
    assert not (folder / CANARY).exists(), "an expression was executed"
    assert took < DESIGN_SECONDS
