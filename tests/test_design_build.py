"""Tests of optilc.design.build: spec -> plants, loop, law and task signals.

Reference values: the example's signals recomputed with numpy; Markov parameters of a
first-order discrete plant in closed form (h_k = b a^(k-1)); the ZOH discretisation of a
continuous plant recomputed with scipy.signal.cont2discrete.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from optilc.design.builder import Design, build
from optilc.errors import SpecError
from optilc.laws import LiftedMatrix, PreviousFeedback, PType, QFilter
from optilc.models.lifted import markov_parameters
from optilc.simulation.experiment import LearningProblem
from optilc.spec import load, loads

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "designs" / "example_5_1.yaml"
TEXT = EXAMPLE.read_text(encoding="utf-8")

N, DT = 60, 1.5
T = DT * np.arange(N)  # s
REFERENCE = '"sin(0.16*t) + square(0.2*t)"'
DISTURBANCE = '"0.4*sin(0.96*t)"'
PLANT = "plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}"
FEEDBACK = "feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}\n"
LAW = "{law: p_type, eta: 9.2, delay: 1}"
SIGNAL_KEYS = {"task.reference": REFERENCE, "task.disturbance.output": DISTURBANCE}


def edit(*replacements: tuple[str, str], text: str = TEXT) -> str:
    """The example spec with each ``old`` replaced by ``new`` (``old`` must occur exactly once)."""
    for old, new in replacements:
        assert text.count(old) == 1, f"test bug: {old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    return text


def build_file(tmp_path: Path, text: str, files: dict[str, str] | None = None):
    """Write the spec (and its CSV files) into tmp_path, then load and build it."""
    for name, content in (files or {}).items():
        (tmp_path / name).write_text(content, encoding="utf-8")
    path = tmp_path / "spec.yaml"
    path.write_text(text, encoding="utf-8")
    return build(load(path))


def csv_lines(*columns: np.ndarray, header: str | None = None) -> str:
    rows = [",".join(repr(float(v)) for v in row) for row in zip(*columns)]
    return "\n".join(([header] if header else []) + rows) + "\n"


@pytest.fixture(scope="module")
def example():
    return build(loads(TEXT, source_path=str(EXAMPLE)))


# --------------------------------------------------------------------------------------------
# The example: signals, loop, law
# --------------------------------------------------------------------------------------------


def test_example_builds_a_design(example):
    assert isinstance(example, Design)
    assert example.trials == 20
    np.testing.assert_allclose(example.t, T, rtol=0, atol=1e-12)
    assert example.loop.dt == DT
    assert (example.loop.nu, example.loop.ny) == (1, 1)
    assert example.loop.feedback is not None
    assert example.actual_loop is None


def test_example_reference_matches_numpy(example):
    # square(x) = sign(sin(x)) (square(0) = 0), see the spec's expression functions.
    expected = np.sin(0.16 * T) + np.sign(np.sin(0.2 * T))
    assert example.reference.shape == (N, 1)
    np.testing.assert_allclose(example.reference[:, 0], expected, rtol=0, atol=1e-12)


def test_example_disturbance_matches_numpy(example):
    assert example.disturbances.output.shape == (N, 1)
    np.testing.assert_allclose(example.disturbances.output[:, 0], 0.4 * np.sin(0.96 * T), rtol=0, atol=1e-12)
    assert example.disturbances.input is None
    assert example.disturbances.noise_std == 0.0
    assert example.disturbances.seed == 0


def test_example_plant_is_the_zoh_discretisation(example):
    # Independent: scipy's ZOH of 1.8 / ((s+1)(s+2)(s+9.5)) at 1.5 s, impulse response by lfilter.
    num, den, _ = scipy.signal.cont2discrete(([1.8], np.poly([-1, -2, -9.5])), DT, method="zoh")
    impulse = np.zeros(8)
    impulse[0] = 1.0
    expected = scipy.signal.lfilter(np.ravel(num), den, impulse)
    markov = markov_parameters(example.loop.plant.system, 8)[:, 0, 0]
    np.testing.assert_allclose(markov, expected, rtol=1e-9, atol=1e-15)
    assert markov[0] == 0.0  # strictly proper: relative degree 1
    np.testing.assert_allclose(markov[1], 0.0534601956, rtol=1e-8)


def test_example_law(example):
    assert isinstance(example.law, PType)
    assert example.law.eta == 9.2
    assert example.law.delay == 1
    assert example.law.parameters() == {"eta": 9.2, "delay": 1}


def test_number_signal_is_constant(tmp_path):
    built = build_file(tmp_path, edit((REFERENCE, "0.25")))
    np.testing.assert_array_equal(built.reference, np.full((N, 1), 0.25))


def test_expression_of_the_sample_index(tmp_path):
    built = build_file(tmp_path, edit((REFERENCE, '"0.5*k + t"')))
    np.testing.assert_allclose(built.reference[:, 0], 0.5 * np.arange(N) + T, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Signals from CSV files (paths relative to the spec)
# --------------------------------------------------------------------------------------------

VALUES = np.cos(0.1 * T) + 0.01 * np.arange(N)


@pytest.mark.parametrize("path, placeholder", SIGNAL_KEYS.items(), ids=list(SIGNAL_KEYS))
@pytest.mark.parametrize("source, content", [
    ("{csv: r.csv}", csv_lines(VALUES)),
    ("{csv: r.csv, column: r}", csv_lines(T, VALUES, header="time,r")),
    ("{csv: r.csv, column: 1, skip_header: 1}", csv_lines(T, VALUES, header="time,r")),
    ("{csv: r.csv, column: 2}", csv_lines(T, -VALUES, VALUES)),
    ("{csv: sub/r.csv}", csv_lines(VALUES)),
], ids=["one column", "header name", "index, header skipped", "third column", "sub-directory"])
def test_csv_signal(tmp_path, path, placeholder, source, content):
    (tmp_path / "sub").mkdir()
    name = re.search(r"csv: ([\w/.]+)", source).group(1)
    built = build_file(tmp_path, edit((placeholder, source)), files={name: content})
    signal = built.reference if path == "task.reference" else built.disturbances.output
    np.testing.assert_allclose(signal[:, 0], VALUES, rtol=0, atol=1e-15)


def test_csv_is_relative_to_the_spec_not_the_cwd(tmp_path, monkeypatch):
    spec_dir = tmp_path / "specs"
    spec_dir.mkdir()
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    built = build_file(spec_dir, edit((REFERENCE, "{csv: r.csv}")), files={"r.csv": csv_lines(VALUES)})
    np.testing.assert_allclose(built.reference[:, 0], VALUES, rtol=0, atol=1e-15)


def assert_wrong_length(tmp_path, path, placeholder, count):
    values = np.arange(count, dtype=float)
    with pytest.raises(SpecError, match=rf"^{re.escape(path)}: expected 60 values \(task\.samples\), "
                                        rf"got {count} in r\.csv"):
        build_file(tmp_path, edit((placeholder, "{csv: r.csv}")), files={"r.csv": csv_lines(values)})


@pytest.mark.parametrize("path, placeholder", SIGNAL_KEYS.items(), ids=list(SIGNAL_KEYS))
@pytest.mark.parametrize("count", [50, 61, 2])
def test_csv_of_the_wrong_length(tmp_path, path, placeholder, count):
    assert_wrong_length(tmp_path, path, placeholder, count)


@pytest.mark.parametrize("path, placeholder", SIGNAL_KEYS.items(), ids=list(SIGNAL_KEYS))
def test_csv_with_a_single_value(tmp_path, path, placeholder):
    assert_wrong_length(tmp_path, path, placeholder, 1)


def test_empty_csv(tmp_path):
    with pytest.raises(SpecError, match=r"^task\.reference: expected 60 values "
                                                                    r"\(task\.samples\), got 0 in r\.csv"):
        build_file(tmp_path, edit((REFERENCE, "{csv: r.csv}")), files={"r.csv": ""})


@pytest.mark.parametrize("path, placeholder", SIGNAL_KEYS.items(), ids=list(SIGNAL_KEYS))
def test_missing_csv(tmp_path, path, placeholder):
    with pytest.raises(SpecError, match=rf"^{re.escape(path)}\.csv: expected a CSV file relative to the "
                                        r"spec, got 'absent\.csv' \(no such file: .*absent\.csv\)"):
        build_file(tmp_path, edit((placeholder, "{csv: absent.csv}")))


def test_csv_header_column_that_does_not_exist(tmp_path):
    with pytest.raises(SpecError, match=r"^task\.reference\.column: expected one of the CSV header's "
                                        r"columns time, r, got 'y'"):
        build_file(tmp_path, edit((REFERENCE, "{csv: r.csv, column: y}")),
                   files={"r.csv": csv_lines(T, VALUES, header="time,r")})


@pytest.mark.parametrize("column", [2, 5])
def test_csv_column_index_out_of_range(tmp_path, column):
    with pytest.raises(SpecError, match=rf"^task\.reference\.column: expected a column index from 0 to 1, "
                                        rf"got {column}"):
        build_file(tmp_path, edit((REFERENCE, f"{{csv: r.csv, column: {column}}}")),
                   files={"r.csv": csv_lines(T, VALUES)})


def test_csv_with_an_unskipped_header(tmp_path):
    with pytest.raises(SpecError, match=r"^task\.reference\.csv: expected numbers in r\.csv: line 1, column 0 is "
                                        r"not a number \('r'\)$"):
        build_file(tmp_path, edit((REFERENCE, "{csv: r.csv}")), files={"r.csv": csv_lines(VALUES[1:], header="r")})


def test_csv_with_a_non_numeric_entry(tmp_path):
    content = csv_lines(VALUES).replace(repr(float(VALUES[7])), "oops", 1)
    with pytest.raises(SpecError, match=r"^task\.reference\.csv: expected numbers in r\.csv: line 8, column 0 is "
                                        r"not a number \('oops'\)$"):
        build_file(tmp_path, edit((REFERENCE, "{csv: r.csv}")), files={"r.csv": content})


# --------------------------------------------------------------------------------------------
# Channels: one signal per channel
# --------------------------------------------------------------------------------------------

STATE_SPACE = ("plant: {kind: state_space, A: [[-1, 0.5], [0, -2]], B: [[1, 0], [0, 1]], "
               "C: [[1, 0], [0, 1]], dt: 1.5}")


def mimo(*replacements: tuple[str, str]) -> str:
    return edit((PLANT, STATE_SPACE), (FEEDBACK, ""), (LAW, "{law: p_type, eta: [[0.5, 0], [0, 0.5]], delay: 1}"),
                *replacements)


@pytest.mark.parametrize("signals, count", [('["sin(t)", "cos(t)"]', 2), ("[0.1, 0.2, 0.3]", 3), ("[]", 0)])
def test_siso_signal_list_of_the_wrong_count(tmp_path, signals, count):
    with pytest.raises(SpecError, match=rf"^task\.reference: expected 1 signal\(s\), one per channel, "
                                        rf"got a list of {count}"):
        build_file(tmp_path, edit((REFERENCE, signals)))


@pytest.mark.parametrize("path, placeholder", SIGNAL_KEYS.items(), ids=list(SIGNAL_KEYS))
@pytest.mark.parametrize("signals, count", [('["sin(t)"]', 1), ('["sin(t)", "cos(t)", "t"]', 3)])
def test_mimo_signal_list_of_the_wrong_count(tmp_path, path, placeholder, signals, count):
    other = {"task.reference": ('["sin(t)", "cos(t)"]', REFERENCE),
             "task.disturbance.output": ("[0, 0.1]", DISTURBANCE)}
    fixed = [(p, v) for v, p in other.values() if p != placeholder]
    with pytest.raises(SpecError, match=rf"^{re.escape(path)}: expected 2 signal\(s\), one per channel, "
                                        rf"got a list of {count}"):
        build_file(tmp_path, mimo((placeholder, signals), *fixed))


def test_mimo_single_expression_is_refused(tmp_path):
    with pytest.raises(SpecError, match=r"^task\.reference: expected a list of 2 signals \(one per "
                                        r"channel\), got one signal"):
        build_file(tmp_path, mimo((DISTURBANCE, "[0, 0.1]")))


def test_state_space_plant_dimensions_and_signals(tmp_path):
    built = build_file(tmp_path, mimo((REFERENCE, '["sin(t)", {csv: r.csv}]'), (DISTURBANCE, "[0, 0.1]")),
                       files={"r.csv": csv_lines(VALUES)})
    plant = built.loop.plant
    assert (plant.nx, plant.nu, plant.ny) == (2, 2, 2)
    assert (built.loop.nu, built.loop.ny) == (2, 2)
    assert built.loop.feedback is None
    a, b, c, d = plant.matrices
    assert a.shape == (2, 2) and b.shape == (2, 2) and c.shape == (2, 2)
    np.testing.assert_array_equal(d, np.zeros((2, 2)))  # D omitted: zero
    # ZOH of the continuous A: Ad = expm(A dt), recomputed with scipy.
    ad, *_ = scipy.signal.cont2discrete((np.array([[-1, 0.5], [0, -2]]), np.eye(2), np.eye(2), np.zeros((2, 2))),
                                        DT, method="zoh")
    np.testing.assert_allclose(a, ad, rtol=1e-10, atol=1e-14)
    assert built.reference.shape == (N, 2)
    np.testing.assert_allclose(built.reference[:, 0], np.sin(T), rtol=0, atol=1e-12)
    np.testing.assert_allclose(built.reference[:, 1], VALUES, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(built.disturbances.output, np.column_stack([np.zeros(N), np.full(N, 0.1)]))
    assert isinstance(built.law, PType)
    np.testing.assert_array_equal(np.asarray(built.law.eta), 0.5 * np.eye(2))


def test_mimo_number_signal_is_one_value_for_every_channel(tmp_path):
    built = build_file(tmp_path, mimo((REFERENCE, "1.0"), (DISTURBANCE, "0")))
    np.testing.assert_array_equal(built.reference, np.ones((N, 2)))


@pytest.mark.parametrize("old, new, pattern", [
    ("B: [[1, 0], [0, 1]]", "B: [[1, 0], [0, 1], [1, 1]]",
     r"^plant\.B: expected 2 rows \(one per state\), got shape \(3, 2\)"),
    ("B: [[1, 0], [0, 1]]", "B: [[1], [0], [1]]", r"^plant\.B: expected 2 rows \(one per state\), got shape \(3, 1\)"),
    ("C: [[1, 0], [0, 1]]", "C: [[1, 0, 0]]", r"^plant\.C: expected 2 columns \(one per state\), got shape \(1, 3\)"),
    ("A: [[-1, 0.5], [0, -2]]", "A: [[-1, 0.5, 0], [0, -2, 0]]",
     r"^plant\.A: expected a square matrix, got shape \(2, 3\)"),
    ("dt: 1.5}", "D: [[0, 0, 0]], dt: 1.5}", r"^plant\.D: expected shape \(2, 2\), got \(1, 3\)"),
])
def test_state_space_with_mismatched_matrices(tmp_path, old, new, pattern):
    text = mimo((REFERENCE, '["sin(t)", "cos(t)"]'), (DISTURBANCE, "[0, 0.1]"))
    with pytest.raises(SpecError, match=pattern):
        build_file(tmp_path, edit((old, new), text=text))


def test_ragged_matrix_is_a_spec_error():
    with pytest.raises(SpecError, match=r"plant\.A: expected rows of equal length"):
        loads(mimo(("A: [[-1, 0.5], [0, -2]]", "A: [[-1, 0.5], [0]]")))


# --------------------------------------------------------------------------------------------
# Continuous vs discrete plants
# --------------------------------------------------------------------------------------------

COUNT = 12


def first_order(domain: str | None, den: str) -> str:
    # Without Example 5.1's feedback: K = (9.55 z - 3.55) / z around these plants is an unstable
    # closed loop whose 123 Markov parameters overflow (refused, tests/test_numerical_guards.py).
    domain_key = "" if domain is None else f", domain: {domain}"
    return edit((PLANT, f"plant: {{kind: transfer_function, num: [0.5], den: {den}{domain_key}, dt: 1.5}}"),
                (FEEDBACK, ""))


def test_discrete_transfer_function_markov_parameters(tmp_path):
    # H(z) = 0.5 / (z - 0.5): h_0 = 0, h_k = 0.5 * 0.5^(k-1).
    built = build_file(tmp_path, first_order("discrete", "[1, -0.5]"))
    markov = markov_parameters(built.loop.plant.system, COUNT)
    assert markov.shape == (COUNT, 1, 1)
    k = np.arange(1, COUNT)
    np.testing.assert_allclose(markov[0, 0, 0], 0.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(markov[1:, 0, 0], 0.5 * 0.5 ** (k - 1), rtol=1e-12, atol=1e-15)
    assert built.loop.plant.dt == DT


@pytest.mark.parametrize("domain", ["continuous", None], ids=["continuous", "default (continuous)"])
def test_continuous_transfer_function_is_zoh_discretised(tmp_path, domain):
    # G(s) = 0.5 / (s + 0.5): ZOH gives h_k = (1 - exp(-0.5 dt)) exp(-0.5 dt (k-1)), h_0 = 0.
    built = build_file(tmp_path, first_order(domain, "[1, 0.5]"))
    markov = markov_parameters(built.loop.plant.system, COUNT)[:, 0, 0]
    pole = np.exp(-0.5 * DT)
    k = np.arange(1, COUNT)
    np.testing.assert_allclose(markov[0], 0.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(markov[1:], (1 - pole) * pole ** (k - 1), rtol=1e-10, atol=1e-15)


def test_same_polynomials_differ_between_domains(tmp_path):
    discrete = build_file(tmp_path, first_order("discrete", "[1, 0.5]"))
    continuous = build_file(tmp_path, first_order("continuous", "[1, 0.5]"))
    h_discrete = markov_parameters(discrete.loop.plant.system, 4)[:, 0, 0]
    h_continuous = markov_parameters(continuous.loop.plant.system, 4)[:, 0, 0]
    np.testing.assert_allclose(h_discrete, [0.0, 0.5, -0.25, 0.125], rtol=1e-12, atol=1e-15)
    assert not np.allclose(h_discrete, h_continuous)


@pytest.mark.parametrize("method", ["tustin", "foh", "euler"])
def test_discretisation_method_matches_scipy(tmp_path, method):
    # tustin and foh give the plant a direct feedthrough: drop the (biproper) feedback K.
    text = first_order("continuous", "[1, 0.5]")
    text = text.replace(", dt: 1.5}", f", dt: 1.5, method: {method}}}", 1)
    built = build_file(tmp_path, text)
    scipy_method = {"tustin": "bilinear", "foh": "foh", "euler": "euler"}[method]
    num, den, _ = scipy.signal.cont2discrete(([0.5], [1, 0.5]), DT, method=scipy_method)
    impulse = np.zeros(COUNT)
    impulse[0] = 1.0
    expected = scipy.signal.lfilter(np.ravel(num), den, impulse)
    markov = markov_parameters(built.loop.plant.system, COUNT)[:, 0, 0]
    np.testing.assert_allclose(markov, expected, rtol=1e-9, atol=1e-14)


def test_improper_transfer_function(tmp_path):
    with pytest.raises(SpecError, match=r"^plant: expected a proper transfer function .*got degrees 2 and 1"):
        build_file(tmp_path, edit((PLANT, "plant: {kind: transfer_function, num: [1, 0, 0], den: [1, 1], dt: 1.5}")))


def test_actual_plant_builds_with_the_design_feedback(tmp_path):
    actual = "actual: {kind: transfer_function, num: [2.0], den: {roots: [-1, -2, -9.5]}}"
    built = build_file(tmp_path, edit(("actual: null", actual)))
    assert built.actual_loop is not None
    assert built.actual_loop.feedback is built.loop.feedback
    ratio = (markov_parameters(built.actual_loop.plant.system, 5)[1:, 0, 0]
             / markov_parameters(built.loop.plant.system, 5)[1:, 0, 0])
    np.testing.assert_allclose(ratio, 2.0 / 1.8, rtol=1e-9)


def test_actual_plant_with_other_channels(tmp_path):
    actual = "actual: {kind: state_space, A: [[-1, 0], [0, -2]], B: [[1, 0], [0, 1]], C: [[1, 1]]}"
    with pytest.raises(SpecError, match=r"^verify\.actual: expected a plant with 1 input\(s\) and 1 "
                                        r"output\(s\) like the design model, got 2 and 1"):
        build_file(tmp_path, edit(("actual: null", actual)))


# --------------------------------------------------------------------------------------------
# Learning laws
# --------------------------------------------------------------------------------------------

A_WINDOW = N - 1  # the window of a lifted law with delay 1


@pytest.mark.parametrize("law, cls, parameters", [
    ("{law: p_type, eta: 9.2, delay: 1}", PType, {"eta": 9.2, "delay": 1}),
    ("{law: p_type, eta: [[4.0]]}", PType, {"eta": [[4.0]], "delay": None}),
    ("{law: previous_feedback, gain: 0.8, shift: 2}", PreviousFeedback, {"gain": 0.8, "shift": 2, "delay": None}),
    ("{law: previous_feedback}", PreviousFeedback, {"gain": 1.0, "shift": None, "delay": None}),
    ("{law: q_filter, q_filter: {cutoff: 0.3, order: 4}, gp: 5.0, gd: 1.0, delay: 1}", QFilter,
     {"gp": 5.0, "gd": 1.0, "delay": 1, "q_cutoff": 0.3, "q_order": 4}),
    ("{law: lifted, A: {csv: A.csv}, delay: 1}", LiftedMatrix, {"delay": 1, "shape": [A_WINDOW, A_WINDOW]}),
], ids=["p_type", "p_type matrix", "previous_feedback", "previous_feedback defaults", "q_filter",
        "lifted csv"])
def test_law_for_each_learning_law(tmp_path, law, cls, parameters):
    np.savetxt(tmp_path / "A.csv", 0.1 * np.eye(A_WINDOW), delimiter=",")
    built = build_file(tmp_path, edit((LAW, law)))
    assert type(built.law) is cls
    assert built.law.name == re.search(r"law: (\w+)", law).group(1)
    assert built.law.parameters() == parameters
    json.dumps(built.law.parameters())  # summary.json-ready


def test_q_filter_law_carries_its_filter(tmp_path):
    built = build_file(tmp_path, edit((LAW, "{law: q_filter, q_filter: {cutoff: 0.3}, gp: 5.0}")))
    assert built.law.q.cutoff == 0.3
    assert built.law.q.order == 2
    assert built.law.gd == 0.0


def test_lifted_law_reads_the_csv_matrix(tmp_path):
    rng = np.random.default_rng(0)
    matrix = rng.normal(size=(A_WINDOW, A_WINDOW))
    np.savetxt(tmp_path / "A.csv", matrix, delimiter=",", fmt="%.17g")
    built = build_file(tmp_path, edit((LAW, "{law: lifted, A: {csv: A.csv}, delay: 1}")))
    np.testing.assert_array_equal(built.law.A, matrix)
    workspace = built.law.init(LearningProblem(loop=built.loop, samples=N))
    np.testing.assert_array_equal(workspace.data["A"], matrix)


def test_lifted_law_csv_with_a_header_row(tmp_path):
    matrix = 0.2 * np.eye(A_WINDOW)
    content = "# learning matrix\n" + "\n".join(",".join(str(v) for v in row) for row in matrix) + "\n"
    (tmp_path / "A.csv").write_text(content)
    built = build_file(tmp_path, edit((LAW, "{law: lifted, A: {csv: A.csv, skip_header: 1}}")))
    np.testing.assert_array_equal(built.law.A, matrix)


@pytest.mark.parametrize("shape", [(2, 2), (A_WINDOW, N), (N, N)])
def test_lifted_law_shape_is_checked_when_built(tmp_path, shape):
    # design.build initialises the law once, so `optilc validate` catches the shape too.
    np.savetxt(tmp_path / "A.csv", np.ones(shape), delimiter=",")
    expected = re.escape(f"expected shape ({A_WINDOW}, {A_WINDOW})")
    with pytest.raises(SpecError, match=rf"^learning\.A: {expected} for a window of {A_WINDOW} samples "
                                        rf"\(60 samples, delay 1\), got {re.escape(str(shape))}"):
        build_file(tmp_path, edit((LAW, "{law: lifted, A: {csv: A.csv}, delay: 1}")))


def test_inline_lifted_matrix_of_the_wrong_shape(tmp_path):
    with pytest.raises(SpecError, match=r"^learning\.A: expected shape \(59, 59\)"):
        build_file(tmp_path, edit((LAW, "{law: lifted, A: [[0.5]]}")))


def test_lifted_law_missing_csv(tmp_path):
    with pytest.raises(SpecError, match=r"^learning\.A\.csv: expected a CSV file relative to the spec, "
                                        r"got 'A\.csv' \(no such file: .*A\.csv\)"):
        build_file(tmp_path, edit((LAW, "{law: lifted, A: {csv: A.csv}}")))


def test_lifted_law_non_numeric_csv(tmp_path):
    with pytest.raises(SpecError, match=r"^learning\.A: expected numbers in A\.csv: line 2, column 0 is not a number"):
        build_file(tmp_path, edit((LAW, "{law: lifted, A: {csv: A.csv}}")), files={"A.csv": "1,2\nx,4\n"})


def test_previous_feedback_needs_a_feedback_controller(tmp_path):
    with pytest.raises(SpecError, match=r"^learning\.law: previous-feedback learning needs a feedback "
                                        r"controller"):
        build_file(tmp_path, edit((FEEDBACK, ""), (LAW, "{law: previous_feedback}")))
