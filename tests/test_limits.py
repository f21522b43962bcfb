"""Issue 15, item 3 and its messages: size limits checked on the spec before anything is allocated.

Hostile specs (derived from designs/*.yaml) through the real command, in process: exit 2, the key
path, the estimate and the option in the message, no traceback, nothing written, refused in well
under a second (after the first call has imported optilc).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from optilc import cli, design, spec
from optilc.design import limits
from optilc.errors import SpecError

REPO = Path(__file__).resolve().parents[1]
DESIGNS = REPO / "designs"
EXAMPLE = (DESIGNS / "example_5_1.yaml").read_text(encoding="utf-8")
FIR = (DESIGNS / "fir_long_trial.yaml").read_text(encoding="utf-8")
ROBOT = (DESIGNS / "robot_ailc_3dof.yaml").read_text(encoding="utf-8")
#: A refusal's wall time (in process, optilc imported): the check reads the spec, builds nothing.
FAST = 1.0


def edit(text: str, *pairs: tuple[str, str]) -> str:
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new)
    return text


def refused(tmp_path: Path, capsys, text: str, *options: str, command: str = "validate") -> tuple[str, float]:
    """Run ``optilc COMMAND spec.yaml --out OUT`` in process; assert exit 2, no traceback, nothing written."""
    path = tmp_path / "spec.yaml"
    path.write_text(text, encoding="utf-8")
    argv = [command, str(path), *options] + (["--out", str(tmp_path / "OUT"), "--quiet"] if command == "design" else [])
    cli.main(["validate", str(DESIGNS / "example_5_1.yaml")])  # warm: imports, once per test
    capsys.readouterr()
    started = time.perf_counter()
    code = cli.main(argv)
    seconds = time.perf_counter() - started
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("optilc: error: ") and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.yaml"]
    return err, seconds


@pytest.mark.parametrize("samples", ["1000000000", "10000000", str(2 ** 63)], ids=["1e9", "1e7", "2**63"])
def test_huge_trial_refused_at_once(tmp_path, capsys, samples):
    err, seconds = refused(tmp_path, capsys, edit(EXAMPLE, ("samples: 60", f"samples: {samples}")))
    assert f"task.samples: {samples} samples x 1 run(s) of 21 trials" in err
    assert "need an estimated" in err and "GiB of memory" in err and "--max-memory GIB" in err
    assert "got 0" not in err
    assert seconds < FAST


def test_design_refuses_what_validate_refuses(tmp_path, capsys):
    text = edit(EXAMPLE, ("samples: 60", "samples: 1000000000"))
    validate_err, _ = refused(tmp_path, capsys, text)
    design_err, seconds = refused(tmp_path, capsys, text, command="design")
    machine = re.compile(r"of the [0-9.]+ GiB this machine")  # the available memory moves between the runs
    assert machine.sub("", design_err) == machine.sub("", validate_err) and seconds < FAST


def test_memory_budget_option(tmp_path, capsys):
    text = edit(EXAMPLE, ("samples: 60", "samples: 200000"))  # ~0.5 GiB of histories: fits the machine's budget
    path = tmp_path / "spec.yaml"
    path.write_text(text, encoding="utf-8")
    estimate = design.estimate(spec.load(path))
    assert 0.1 * limits.GIB < estimate.memory < 2 * limits.GIB
    err, _ = refused(tmp_path, capsys, text, "--max-memory", "0.05")
    assert "the memory budget is 51 MiB (--max-memory 0.05)" in err


def test_time_budget_option(tmp_path, capsys):
    err, seconds = refused(tmp_path, capsys, edit(FIR, ("taps_after: 6", "taps_after: 500")))
    assert "learning.taps_after: the FIR program: 3 plant(s) x 2048 frequencies x 503 taps need an estimated" in err
    assert "the time budget is 5 min (the default)" in err and "--max-time MINUTES" in err
    assert seconds < FAST
    err, _ = refused(tmp_path, capsys, edit(FIR, ("frequencies: 2048", "frequencies: 20000")), "--max-time", "0.2")
    assert "learning.frequencies: the FIR program: 3 plant(s) x 20000 frequencies x 9 taps" in err
    assert "(--max-time 0.2)" in err


def test_robot_with_a_tiny_sample_time(tmp_path, capsys):
    err, seconds = refused(tmp_path, capsys, edit(ROBOT, ("dt: 0.001 ", "dt: 0.0000001 ")))
    assert "task.dt: 160000001 samples (16 s at dt = 1e-07 s) x 3 run(s) of 6 trials" in err
    assert seconds < FAST


def test_monte_carlo_runs(tmp_path, capsys):
    text = edit(EXAMPLE, ("samples: 60", "samples: 1500"), ("trials: 20", "trials: 100000"),
                ("noise: {output_std: 0, seed: 0}", "noise: {output_std: 0.1, seed: 0, runs: 1000}"))
    err, seconds = refused(tmp_path, capsys, text)
    assert err.startswith("optilc: error: verify.noise.runs: 1000 Monte Carlo runs of 100001 trials x 1500 samples")
    assert seconds < FAST


def test_interval_grid(tmp_path, capsys):
    text = edit(EXAMPLE, ("num: [1.8]", "num: ['1.8*a']"), ("samples: 60\n", "samples: 60\n  variables: {a: 1, b: 1, c: 1, d: 1, e1: 1, f: 1}\n"))
    text += "uncertainty: {kind: interval, grid: 20, parameters: {a: [1, 2], b: [1, 2], c: [1, 2], d: [1, 2], e1: [1, 2], f: [1, 2]}}\n"
    err, _ = refused(tmp_path, capsys, text)
    assert "uncertainty.grid: 64000000 plant(s) the certificate covers need an estimated" in err


def test_plant_order_refused(tmp_path, capsys):
    # The 300 roots (an IndexError before); 30,000 are refused the same way, after pyyaml's
    # pure-Python parser has read them (seconds: that is YAML parsing, not optilc's check).
    roots = ", ".join(str(-1 - 0.001 * i) for i in range(300))
    err, seconds = refused(tmp_path, capsys, edit(EXAMPLE, ("{roots: [-1, -2, -9.5]}", f"{{roots: [{roots}]}}")))
    assert "plant.den: roots: expected at most 200 roots (the plant-order limit), got 300; give a reduced model" in err
    assert seconds < FAST
    states = ", ".join(f"x{i}: '-x{i} + u'" for i in range(201))
    text = edit(EXAMPLE, ("{kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}",
                          f"{{kind: ode, states: {{{states}}}, inputs: [u], outputs: {{y: x0}}, dt: 1.5}}"))
    err, seconds = refused(tmp_path, capsys, text)
    assert "plant.states: expected a model of at most 200 states" in err and "got 201" in err
    assert seconds < FAST


def test_shipped_designs_fit_with_a_margin():
    """Every shipped design fits the default budget with room: at most a minute and 1 GiB."""
    for path in sorted(DESIGNS.glob("*.yaml")):
        found = limits.check(spec.load(path), limits.Budget(memory=limits.GIB, seconds=60.0))
        assert found.seconds < 60 and found.memory < limits.GIB, path.name


def test_budget_follows_the_machine():
    available = limits.available_memory()
    assert available is not None and available > 0
    budget = limits.Budget.of()
    assert budget.memory == pytest.approx(limits.MEMORY_FRACTION * available, rel=0.2)
    assert "this machine has available" in budget.memory_source
    assert limits.Budget.of(max_memory_gib=2, max_minutes=1) == limits.Budget(
        memory=2 * limits.GIB, seconds=60.0, memory_source="--max-memory 2", time_source="--max-time 1")


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "lots"])
def test_bad_budget_option(capsys, value):
    assert cli.main(["validate", str(DESIGNS / "example_5_1.yaml"), "--max-memory", value]) == 2
    assert "--max-memory: expected a number > 0" in capsys.readouterr().err


# -- messages ----------------------------------------------------------------------------------

def _message(text: str) -> str:
    with pytest.raises(SpecError) as raised:
        spec.loads(text, source_path=str(DESIGNS / "x.yaml"))
    return str(raised.value)


def test_empty_key_is_named():
    assert _message(EXAMPLE + '"": 1\n').startswith('<top level>: an empty key ("") is not a key (valid keys: name,')
    assert _message(edit(EXAMPLE, ("{law: p_type,", '{"": 2, law: p_type,'))).startswith(
        'learning: an empty key ("") is not a key (valid keys: law, eta, delay)')


def test_key_paths_hold_no_internal_names():
    message = _message(edit(ROBOT, ('- "0.3*sin(0.8*t)"', '- "0.3*sin(0.8*t"')))
    assert message.startswith("plant.disturbance[0]: expected an expression") and "signal_list" not in message
    assert _message(edit(ROBOT, ('- "0.3*sin(0.8*t)"', "- {csv: 4}"))).startswith("plant.disturbance[0].csv: ")


def test_a_long_sum_is_not_deep():
    terms = " + ".join(["t"] * 60)
    loaded = spec.loads(edit(EXAMPLE, ('"sin(0.16*t) + square(0.2*t)"', f'"{terms} - 2*t/3 - t"')),
                        source_path=str(DESIGNS / "x.yaml"))
    reference = loaded.task.reference
    import numpy as np

    t = np.arange(5.0)
    np.testing.assert_array_equal(reference.evaluate(t=t, k=t), sum([t] * 60) - 2 * t / 3 - t)
    many = "+".join(["t"] * 999)  # 1997 characters: far deeper than the recursion limit as a binary tree
    assert spec.loads(edit(EXAMPLE, ('"sin(0.16*t) + square(0.2*t)"', f'"{many}"')),
                      source_path=str(DESIGNS / "x.yaml")).task.reference.evaluate(t=t, k=t)[1] == 999
    deep = "sin(" * 51 + "t" + ")" * 51
    assert "nested more than 50 levels deep" in _message(edit(EXAMPLE, ('"sin(0.16*t) + square(0.2*t)"', f'"{deep}"')))
