"""Tests of optilc.spec: YAML text -> validated, frozen DesignSpec; every error names its key path.

Reference values come from designs/example_5_1.yaml (Example 5.1 of [SA]) and independent
computations (numpy.poly for the denominator, hashlib for the hash).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from optilc.errors import SpecError
from optilc.spec import DesignSpec, load, loads

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "designs" / "example_5_1.yaml"
TEXT = EXAMPLE.read_text(encoding="utf-8")

REFERENCE = '"sin(0.16*t) + square(0.2*t)"'
DISTURBANCE = '"0.4*sin(0.96*t)"'


def edit(*replacements: tuple[str, str], text: str = TEXT) -> str:
    """The example spec with each ``old`` replaced by ``new`` (``old`` must occur exactly once)."""
    for old, new in replacements:
        assert text.count(old) == 1, f"test bug: {old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    return text


def without_line(prefix: str, text: str = TEXT) -> str:
    lines = text.splitlines(keepends=True)
    kept = [line for line in lines if not line.startswith(prefix)]
    assert len(kept) == len(lines) - 1, f"test bug: no single line starts with {prefix!r}"
    return "".join(kept)


def spec_error(text: str, **kwargs) -> str:
    with pytest.raises(SpecError) as info:
        loads(text, source_path="spec.yaml", **kwargs)
    return str(info.value)


# --------------------------------------------------------------------------------------------
# The example spec
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def example():
    return loads(TEXT, source_path=str(EXAMPLE))


def test_example_fields(example):
    assert isinstance(example, DesignSpec)
    assert example.name == "example-5-1"
    assert example.plant.kind == "transfer_function"
    np.testing.assert_allclose(example.plant.num, [1.8], rtol=0, atol=0)
    # den given as roots: 1.8 / ((s+1)(s+2)(s+9.5)); numpy.poly is the independent expansion.
    np.testing.assert_allclose(example.plant.den, np.poly([-1.0, -2.0, -9.5]), rtol=1e-14, atol=0)
    np.testing.assert_allclose(example.plant.den, [1.0, 12.5, 30.5, 19.0], rtol=1e-14, atol=0)
    assert example.dt == 1.5
    assert example.plant.dt == 1.5
    assert example.feedback.kind == "transfer_function"
    np.testing.assert_allclose(example.feedback.num, [9.55, -3.55], rtol=0, atol=0)
    np.testing.assert_allclose(example.feedback.den, [1.0, 0.0], rtol=0, atol=0)
    assert example.feedback.dt is None
    assert example.structure == "feedforward"
    assert example.task.samples == 60
    assert example.task.reference.text == "sin(0.16*t) + square(0.2*t)"
    assert example.task.disturbance.output.text == "0.4*sin(0.96*t)"
    assert example.task.disturbance.input is None
    assert example.learning.law == "p_type"
    assert example.learning.eta == 9.2
    assert example.learning.delay == 1
    assert example.verify.trials == 20
    assert example.verify.actual is None
    assert example.verify.noise.output_std == 0.0
    assert example.verify.noise.seed == 0


def test_sha256_is_the_hash_of_the_text(example):
    assert example.sha256 == hashlib.sha256(TEXT.encode("utf-8")).hexdigest()
    other = loads(TEXT + "# a comment changes the hash\n")
    assert other.sha256 != example.sha256
    assert other.sha256 == hashlib.sha256((TEXT + "# a comment changes the hash\n").encode()).hexdigest()


def test_loads_keeps_the_source_path():
    assert loads(TEXT).source_path == "<string>"
    assert loads(TEXT, source_path="somewhere/x.yaml").source_path == "somewhere/x.yaml"
    assert loads(TEXT, source_path="somewhere/x.yaml").base_dir == Path("somewhere")


def test_load_from_a_file_sets_source_path_and_hash(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_bytes(TEXT.encode("utf-8"))
    spec = load(path)
    assert spec.source_path == str(path)
    assert spec.base_dir == tmp_path
    assert spec.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert spec.name == "example-5-1"
    # A str path works like a Path.
    assert load(str(path)).source_path == str(path)


def test_load_hashes_the_file_bytes_of_a_crlf_file(tmp_path):
    path = tmp_path / "crlf.yaml"
    path.write_bytes(TEXT.replace("\n", "\r\n").encode("utf-8"))
    assert load(path).sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("assign", [
    lambda s: setattr(s, "name", "other"),
    lambda s: setattr(s, "sha256", "0" * 64),
    lambda s: setattr(s.learning, "eta", 1.0),
    lambda s: setattr(s.plant, "dt", 2.0),
    lambda s: setattr(s.task, "samples", 10),
    lambda s: setattr(s.verify.noise, "seed", 3),
], ids=["name", "sha256", "learning.eta", "plant.dt", "task.samples", "verify.noise.seed"])
def test_spec_is_frozen(example, assign):
    with pytest.raises((AttributeError, TypeError, ValueError), match="(?i)frozen|immutable|read-only"):
        assign(example)
    assert example.name == "example-5-1"
    assert example.sha256 == hashlib.sha256(TEXT.encode("utf-8")).hexdigest()
    assert example.learning.eta == 9.2
    assert example.plant.dt == 1.5
    assert example.task.samples == 60
    assert example.verify.noise.seed == 0


def test_coefficient_lists_are_immutable(example):
    with pytest.raises(TypeError):
        example.plant.den[0] = 2.0  # tuples, not lists


def test_signal_lists_are_immutable():
    spec = loads(edit((REFERENCE, '["sin(t)", "cos(t)"]')))
    with pytest.raises((AttributeError, TypeError)):
        spec.task.reference.append(spec.task.reference[0])


# --------------------------------------------------------------------------------------------
# Values: each error names the key path, what was expected and what was found
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("old, new, pattern", [
    ("dt: 1.5", "dt: -1", r"plant\.dt: expected a number > 0(\.0)?, got -1"),
    ("dt: 1.5", "dt: 0", r"plant\.dt: expected a number > 0(\.0)?, got 0"),
    ("dt: 1.5", "dt: fast", r"plant\.dt: expected a number, got 'fast'"),
    ("dt: 1.5", "dt: .nan", r"plant\.dt: expected a finite number, got nan"),
    ("eta: 9.2", "eta: fast", r"learning\.eta: expected a number, got 'fast'"),
    ("eta: 9.2", "eta: true", r"learning\.eta: expected a number, got True"),
    ("eta: 9.2", "eta: 0", r"learning\.eta: expected a non-zero learning gain, got 0"),
    ("eta: 9.2", "eta: .inf", r"learning\.eta: expected a finite number, got inf"),
    ("samples: 60", "samples: 60.5", r"task\.samples: expected an integer, got 60\.5"),
    ("samples: 60", "samples: many", r"task\.samples: expected an integer, got 'many'"),
    ("samples: 60", "samples: 1", r"task\.samples: expected a number >= 2, got 1"),
    ("trials: 20", "trials: -1", r"verify\.trials: expected a number >= 0, got -1"),
    ("seed: 0", "seed: 0.5", r"verify\.noise\.seed: expected an integer, got 0\.5"),
    ("output_std: 0", "output_std: -0.1", r"verify\.noise\.output_std: expected a number >= 0(\.0)?, "
                                          r"got -0\.1"),
    ("name: example-5-1", "name: 'bad name!'", r"name: expected a name of letters, digits.*, got 'bad name!'"),
    ("structure:  feedforward", "structure:  sideways",
     r"structure: expected one of 'feedforward' or 'prefilter', got 'sideways'"),
    ("num: [1.8]", "num: []", r"plant\.num: expected a non-empty list of coefficients or \{roots: \[\.\.\.\], gain: number\}, got \[\]"),
    ("num: [1.8]", "num: [0]", r"plant\.num: expected at least one non-zero coefficient, got \[0\]"),
])
def test_bad_value_names_path_expected_and_found(old, new, pattern):
    message = spec_error(edit((old, new)))
    assert re.search(pattern, message), message


def test_an_integer_beyond_int64_is_a_number():
    """10**30 once reached np.isfinite, which cannot take it (a TypeError traceback from validate)."""
    from optilc.spec.fields import _number

    assert _number(10 ** 30) == 1e30
    assert loads(edit(("eta: 9.2", "eta: 1000000000000000000000000000000"))).learning.eta == 1e30
    for huge in (10 ** 400, -(10 ** 400)):
        with pytest.raises(Exception, match="expected a finite number"):
            _number(huge)


@pytest.mark.parametrize("old, new, path, suggestion, valid", [
    ("num: [1.8]", "nmu: [1.8]", "plant.nmu", "num", "kind, num, den, dt, domain, method"),
    ("trials: 20", "trails: 20", "verify.trails", "trials", "trials, actual, noise"),
    ("learning:   {", "lerning:   {", "lerning", "learning", "name, description, plant"),
    ("output_std: 0", "outptu_std: 0", "verify.noise.outptu_std", "output_std", "output_std, seed"),
    ("{output: ", "{ouptut: ", "task.disturbance.ouptut", "output", "output, input"),
    ("eta: 9.2", "etta: 9.2", "learning.etta", "eta", "law, eta, delay"),
    ("  samples: 60", "  sampels: 60", "task.sampels", "samples", "samples, reference, disturbance"),
], ids=["plant.nmu", "verify.trails", "lerning", "verify.noise", "task.disturbance", "learning.etta",
        "task.sampels"])
def test_unknown_key_suggests_the_close_one(old, new, path, suggestion, valid):
    message = spec_error(edit((old, new)))
    assert re.search(rf"(^|\s){re.escape(path)}: unknown key; did you mean '{suggestion}'\?", message), message
    assert valid in message


def test_unknown_key_without_a_close_match_lists_the_valid_keys():
    message = spec_error(edit(("num: [1.8]", "num: [1.8], zzzz: 1")))
    assert re.search(r"plant\.zzzz: unknown key", message), message
    assert "did you mean" not in message
    assert "kind, num, den, dt, domain, method" in message


def test_valid_top_level_keys_exclude_provenance():
    message = spec_error(edit(("learning:   {", "lerning:   {")))
    assert "valid keys" in message
    assert "source_path" not in message and "sha256" not in message


@pytest.mark.parametrize("key", ["sha256", "source_path"])
def test_provenance_is_not_a_spec_key(key):
    message = spec_error(TEXT + f"{key}: x\n")
    assert re.search(rf"{key}: unknown key", message), message


@pytest.mark.parametrize("old, new, path, valid, close", [
    ("kind: transfer_function, num: [1.8]", "kind: transfer_fucntion, num: [1.8]", "plant.kind",
     ("transfer_function", "state_space"), "transfer_function"),
    ("kind: transfer_function, num: [9.55", "kind: state_spce, num: [9.55", "feedback.kind",
     ("transfer_function", "state_space"), "state_space"),
    ("law: p_type", "law: ptype", "learning.law", ("p_type", "previous_feedback", "q_filter", "lifted"),
     "p_type"),
    ("law: p_type", "law: q-filter", "learning.law", ("p_type", "previous_feedback", "q_filter", "lifted"),
     "q_filter"),
])
def test_unknown_choice_lists_valid_ones_and_suggests(old, new, path, valid, close):
    found = new.split(": ")[1].split(",")[0]
    message = spec_error(edit((old, new)))
    assert message.startswith(f"{path}: expected one of"), message
    for choice in valid:
        assert f"'{choice}'" in message
    assert f"got '{found}'" in message
    assert f"did you mean '{close}'?" in message


def test_missing_kind_lists_the_valid_kinds():
    message = spec_error(edit(("kind: transfer_function, num: [1.8]", "num: [1.8]")))
    assert message.startswith("plant.kind:"), message
    assert "transfer_function" in message and "state_space" in message


@pytest.mark.parametrize("text, path", [
    (edit(("name: example-5-1\n", "")), "name"),
    (without_line("plant:"), "plant"),
    (edit(("  samples: 60\n", "")), "task.samples"),
    (edit(("eta: 9.2, ", "")), "learning.eta"),
    (edit(("  reference: " + REFERENCE + "\n", "")), "task.reference"),
    (without_line("task:", edit(("  samples: 60\n", ""), ("  reference: " + REFERENCE + "\n", ""),
                                 ("  disturbance: {output: " + DISTURBANCE + "}\n", ""))), "task"),
    (without_line("learning:"), "learning"),
])
def test_missing_required_key(text, path):
    message = spec_error(text)
    assert re.search(rf"(^|\s){re.escape(path)}: required key is missing", message), message


def test_missing_plant_dt_names_plant_dt():
    message = spec_error(edit((", dt: 1.5}", "}")))
    assert message.startswith("plant.dt: expected the sample time"), message
    assert message.count("got") == 1, message


@pytest.mark.parametrize("law, pattern", [
    ("{law: q_filter, q_filter: {cutoff: 1.0}, gp: 1}", r"^learning\.q_filter\.cutoff: expected a number < 1"),
    ("{law: q_filter, q_filter: {cutoff: 0.2, order: 11}, gp: 1}",
     r"^learning\.q_filter\.order: expected a number <= 10, got 11"),
    # The misspelt key also leaves cutoff missing: both problems are listed.
    ("{law: q_filter, q_filter: {cutof: 0.2}, gp: 1}", r"(?m)^  learning\.q_filter\.cutof: unknown key; did you "
                                                      r"mean 'cutoff'\?"),
], ids=["cutoff", "order", "unknown key"])
def test_q_filter_options_name_their_path(law, pattern):
    with pytest.raises(SpecError, match=pattern):
        loads(edit(("{law: p_type, eta: 9.2, delay: 1}", law)))


# --------------------------------------------------------------------------------------------
# YAML and the top level
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, key, line, first", [
    (TEXT + "name: again\n", "name", 11, 1),
    (edit(("dt: 1.5}", "dt: 1.5, dt: 2}")), "dt", 2, 2),
    (edit(("  samples: 60\n", "  samples: 60\n  samples: 61\n")), "samples", 7, 6),
])
def test_duplicate_keys_are_errors(text, key, line, first):
    message = spec_error(text)
    assert f"duplicate key '{key}'" in message
    assert f"line {line}" in message and f"first at line {first}" in message
    assert message.startswith("spec.yaml: invalid YAML")


@pytest.mark.parametrize("text, line", [
    (edit(("task:\n", "task: [\n")), 7),
    ("name: x\nplant: {kind: transfer_function\n", 3),
    ("name: x\n  bad indent: 1\n", 2),
])
def test_invalid_yaml_names_the_line(text, line):
    message = spec_error(text)
    assert re.match(rf"spec\.yaml: invalid YAML at line {line}\b", message), message


@pytest.mark.parametrize("text, found", [("- 1\n- 2\n", "list"), ("hello\n", "str"), ("42\n", "int"),
                                         ("", "NoneType")])
def test_top_level_must_be_a_mapping(text, found):
    message = spec_error(text)
    assert message.startswith("spec.yaml: expected a mapping of top-level keys"), message
    assert f"got {found}" in message


def test_missing_spec_file(tmp_path):
    missing = tmp_path / "nowhere" / "spec.yaml"
    with pytest.raises(SpecError, match=r"no such spec file: .*nowhere.spec\.yaml"):
        load(missing)


def test_unreadable_spec_file(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(TEXT.encode("utf-8").replace(b"example-5-1", b"exampl\xe9"))
    with pytest.raises(SpecError, match=r"cannot read spec file .*latin1\.yaml"):
        load(path)


def test_spec_error_is_a_value_error():
    with pytest.raises(ValueError, match=r"learning\.eta"):
        loads(edit(("eta: 9.2", "eta: 0")))


# --------------------------------------------------------------------------------------------
# Expressions: parsed safely, errors at the signal's key path
# --------------------------------------------------------------------------------------------

UNSAFE = [
    ("__import__('os').system('x')", r"not allowed|unknown function '__import__'"),
    ("t.real", r"\(attribute access is not allowed\)"),
    ("open('f')", r"\(unknown function 'open'\)"),
    ("lambda: 1", r"\(lambda is not allowed\)"),
    ("sine(t)", r"\(unknown function 'sine'; did you mean 'sin'\?\)"),
    ("sin(t", r""),
]


@pytest.mark.parametrize("path, placeholder", [("task.reference", REFERENCE),
                                               ("task.disturbance.output", DISTURBANCE)])
@pytest.mark.parametrize("expression, essence", UNSAFE, ids=[u[0] for u in UNSAFE])
def test_bad_expression_is_reported_at_its_key(path, placeholder, expression, essence):
    message = spec_error(edit((placeholder, json.dumps(expression))))
    assert message.startswith(f"{path}: expected an expression of t, k"), message
    assert "got " + repr(expression) in message or "got " + json.dumps(expression) in message, message
    assert re.search(essence, message), message
    assert "sin" in message and "square" in message  # the valid functions are listed


def test_bad_expression_in_a_signal_list_has_its_index():
    message = spec_error(edit((REFERENCE, '["sin(t)", "sine(t)"]')))
    assert message.startswith("task.reference[1]: expected an expression"), message
    assert "did you mean 'sin'?" in message


def test_unsafe_expression_is_not_evaluated(tmp_path, monkeypatch):
    # If the text were eval'ed, the file would appear.
    target = tmp_path / "pwned"
    expression = f"__import__('pathlib').Path({str(target)!r}).touch()"
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SpecError, match=r"task\.reference"):
        loads(edit((REFERENCE, json.dumps(expression))))
    assert not target.exists()


# --------------------------------------------------------------------------------------------
# Checks across keys
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("roots", ["['-1+2j', -2, -9.5]", "['-1+2j', '-1-3j', -9.5]"])
def test_complex_roots_must_come_in_conjugate_pairs(roots):
    message = spec_error(edit(("roots: [-1, -2, -9.5]", f"roots: {roots}")))
    assert message.startswith("plant.den: complex roots must come in conjugate pairs"), message
    assert "-1+2j" in message


def test_conjugate_pair_gives_the_real_polynomial():
    spec = loads(edit(("roots: [-1, -2, -9.5]", "roots: ['-1+2j', '-1-2j', -9.5], gain: 2")))
    # 2 (s^2 + 2 s + 5)(s + 9.5) = 2 s^3 + 23 s^2 + 48 s + 95
    np.testing.assert_allclose(spec.plant.den, [2.0, 23.0, 48.0, 95.0], rtol=1e-14, atol=1e-12)


def test_root_text_must_be_a_number():
    message = spec_error(edit(("roots: [-1, -2, -9.5]", "roots: ['abc', -2, -9.5]")))
    assert message.startswith("plant.den: roots: expected numbers or complex numbers"), message


@pytest.mark.parametrize("delay", [60, 61, 1000])
def test_delay_must_be_shorter_than_the_trial(delay):
    with pytest.raises(SpecError, match=rf"learning\.delay: expected a delay shorter than "
                                        rf"task\.samples = 60, got {delay}") as info:
        loads(edit(("delay: 1", f"delay: {delay}")))
    assert info.value.path == "learning.delay"


def test_longest_delay_is_accepted():
    assert loads(edit(("delay: 1", "delay: 59"))).learning.delay == 59


def test_negative_delay():
    message = spec_error(edit(("delay: 1", "delay: -1")))
    assert message.startswith("learning.delay: expected a number >= 0, got -1"), message


@pytest.mark.parametrize("dt, shown", [(1.0, "1"), (3.0, "3"), (1.5000001, "1.5")])
def test_feedback_dt_must_equal_the_plant_dt(dt, shown):
    with pytest.raises(SpecError, match=rf"feedback\.dt: expected the plant's sample time 1\.5 s or none, "
                                        rf"got {re.escape(shown)}") as info:
        loads(edit(("den: [1, 0]}", f"den: [1, 0], dt: {dt}}}")))
    assert info.value.path == "feedback.dt"


def test_feedback_dt_equal_to_the_plant_dt_is_accepted():
    assert loads(edit(("den: [1, 0]}", "den: [1, 0], dt: 1.5}"))).feedback.dt == 1.5


def test_actual_plant_dt_must_equal_the_plant_dt():
    actual = "actual: {kind: transfer_function, num: [2], den: [1, 1], dt: 0.5}"
    with pytest.raises(SpecError, match=r"verify\.actual\.dt: expected the plant's sample time 1\.5 s "
                                        r"or none, got 0\.5"):
        loads(edit(("actual: null", actual)))


# --------------------------------------------------------------------------------------------
# Several problems at once
# --------------------------------------------------------------------------------------------


def test_every_problem_is_listed():
    text = edit(("dt: 1.5", "dt: -1"), ("eta: 9.2", "eta: 0"), ("trials: 20", "trails: 20"),
                ("samples: 60", "samples: 6.5"))
    message = spec_error(text)
    lines = message.splitlines()
    assert lines[0] == "4 problems in the spec:"
    expected = [r"plant\.dt: expected a number > 0(\.0)?, got -1",
                r"task\.samples: expected an integer, got 6\.5",
                r"learning\.eta: expected a non-zero learning gain, got 0",
                r"verify\.trails: unknown key; did you mean 'trials'\?"]
    assert len(lines) == 1 + len(expected)
    for pattern in expected:
        assert sum(bool(re.search(pattern, line)) for line in lines[1:]) == 1, (pattern, message)


@pytest.mark.parametrize("replacements, expected", [
    ((("num: [1.8]", "nmu: [1.8]"), ("dt: 1.5", "dt: -1")), ["plant.nmu", "plant.dt"]),
    ((("num: [1.8]", "nmu: [1.8], foo: 1"),), ["plant.nmu", "plant.foo"]),
    ((("learning:   {", "lerning:   {"), ("dt: 1.5", "dt: -1")), ["lerning", "plant.dt"]),
], ids=["unknown+bad value", "two unknown keys", "top-level unknown+nested bad value"])
def test_unknown_keys_do_not_hide_other_problems(replacements, expected):
    message = spec_error(edit(*replacements))
    for path in expected:
        assert re.search(rf"(^|\s){re.escape(path)}:", message), message
