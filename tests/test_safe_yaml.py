"""Hostile YAML is refused with the key path, fast, before values are built (optilc.spec.safe_yaml;
issue "hostile input", item 2)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from optilc import cli, spec
from optilc.errors import SpecError
from optilc.spec.safe_yaml import MAX_DEPTH, MAX_VALUES, parse

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = (REPO / "designs" / "example_5_1.yaml").read_text(encoding="utf-8")

#: Nine levels of ten aliases: 10^9 strings once expanded, a few hundred bytes of text.
LAUGHS = "\n".join(['a0: &a0 "lol"'] + [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 10)])


def test_an_alias_bomb_is_refused_at_once():
    started = time.perf_counter()
    with pytest.raises(SpecError, match=rf"^a5: expected a document of at most {MAX_VALUES} values once its "
                                        r"aliases are expanded, got more \(an alias bomb\?\)$"):
        parse(LAUGHS, "bomb.yaml")
    # Measured: a few milliseconds (the composed graph has 100 nodes); expanding it never happens.
    assert time.perf_counter() - started < 5


def test_aliases_of_a_reasonable_size_are_expanded():
    data = parse("base: &b {kind: transfer_function, num: [1]}\nplant: *b\ncopy: *b\n", "ok.yaml")
    assert data["plant"] == data["copy"] == {"kind": "transfer_function", "num": [1]}


def test_deep_nesting_is_refused_with_the_path():
    deep = "x: " + "[" * (MAX_DEPTH + 5) + "1" + "]" * (MAX_DEPTH + 5)
    with pytest.raises(SpecError, match=rf"^x(\[0\])+: expected at most {MAX_DEPTH} levels of nesting, got more$"):
        parse(deep, "deep.yaml")
    very_deep = "x: " + "[" * 5000 + "]" * 5000  # deeper than pyyaml's own recursion can compose
    with pytest.raises(SpecError, match=r"expected at most 50 levels of nesting"):
        parse(very_deep, "deeper.yaml")


def test_aliases_nesting_deeper_than_the_limit_are_refused():
    chain = "\n".join(["a0: &a0 [1]"] + [f"a{i}: &a{i} [*a{i - 1}]" for i in range(1, 200)])
    with pytest.raises(SpecError, match=r"^a\d+: expected at most 50 levels of nesting once aliases are expanded"):
        parse(chain, "chain.yaml")


@pytest.mark.parametrize("text, pattern", [
    ("plant: {[1, 2]: 3}", r"^plant: expected text keys, got a list used as a key \(line 1\)$"),
    ("plant: {{a: 1}: 3}", r"^plant: expected text keys, got a mapping used as a key"),
    ("task: {1: 2}", r"^task: expected text keys, got int 1 used as a key$"),
    ("a: &x [*x]", r"^a\[0\]: expected no alias inside its own anchor"),
    ("task: {samples: " + "9" * 400 + "}", r"^task\.samples: expected a number a float can hold \(\|x\| < 1\.8e308\), "
                                            r"got an integer of 400 digits$"),
    ("name: a\nname: b\n", r"invalid YAML at line 2, column 1: duplicate key 'name' \(first at line 1\)"),
])
def test_odd_yaml_is_a_spec_error_with_the_path(text, pattern):
    with pytest.raises(SpecError, match=pattern):
        parse(text, "odd.yaml")


def test_the_cli_reports_a_bomb_in_a_spec_without_a_traceback(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(EXAMPLE + "\n" + LAUGHS.replace("a0:", "x0:").replace("*a", "*a") + "\n", encoding="utf-8")
    started = time.perf_counter()
    assert cli.main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "expected a document of at most 100000 values" in err and "Traceback" not in err
    assert time.perf_counter() - started < 10


def test_every_shipped_design_passes_the_checks():
    for path in sorted((REPO / "designs").glob("*.yaml")):
        assert spec.load(path).name


@pytest.mark.parametrize("text, value", [
    ("x: 1e-4", 1e-4), ("x: 2e3", 2000.0), ("x: -1E5", -1e5), ("x: +3e+2", 300.0), ("x: 1.5e-3", 1.5e-3),
    ("x: .5", 0.5), ("x: 10", 10), ("x: '1e-4'", "1e-4"), ("x: 1e-4s", "1e-4s"),
])
def test_numbers_follow_the_yaml_1_2_float_rule(text, value):
    # YAML 1.1 (pyyaml's default) reads 1e-4 as the text '1e-4'; YAML 1.2 as the number. Quoted stays text.
    parsed = parse(text, "numbers.yaml")["x"]
    assert parsed == value and type(parsed) is type(value)


def test_an_exponent_without_a_dot_reaches_the_spec_as_a_number():
    text = (REPO / "designs" / "example_5_1.yaml").read_text().replace("eta: 9.2", "eta: 92e-1")
    assert spec.loads(text).learning.eta == pytest.approx(9.2)


def test_a_plant_of_order_30000_is_refused_in_seconds():
    # libyaml's C parser reads the 30,000 roots in about 0.4 s here (pure-Python pyyaml: about 15 s); the
    # plant-order limit then refuses them. The bound is a safety net, not a benchmark.
    text = (REPO / "designs" / "example_5_1.yaml").read_text().replace(
        "den: {roots: [-1, -2, -9.5]}", "den: {roots: [" + ", ".join(["-1"] * 30_000) + "]}")
    started = time.perf_counter()
    with pytest.raises(SpecError, match=r"^plant\.den: roots: expected at most 200 roots"):
        spec.loads(text)
    assert time.perf_counter() - started < 10
