"""Tests of optilc.expr: safe parsing and evaluation of signal expressions."""

from __future__ import annotations

import ast
import builtins
import math
import re

import numpy as np
import pytest
import scipy.signal

from optilc.errors import SpecError
from optilc.spec.expressions import CONSTANTS, FUNCTIONS, MAX_DEPTH, MAX_LENGTH, Expression, evaluate_signal, parse

PATH = "reference.y"
T = 1.5 * np.arange(60)
K = np.arange(60)


def evaluate(text: str, **values) -> np.ndarray:
    return parse(text, path=PATH).evaluate(**values)


# --------------------------------------------------------------------------------------------
# Numbers against independent computations
# --------------------------------------------------------------------------------------------


def test_sum_of_sine_and_square_matches_numpy():
    result = evaluate("sin(0.16*t) + square(0.2*t)", t=T, k=K)
    expected = np.sin(0.16 * T) + np.sign(np.sin(0.2 * T))
    assert result.shape == (60,)
    np.testing.assert_allclose(result, expected, rtol=1e-12, atol=1e-14)


def test_signals_of_t_and_k():
    np.testing.assert_allclose(
        evaluate("0.4*sin(0.96*t) + k/10", t=T, k=K),
        0.4 * np.sin(0.96 * T) + K / 10,
        rtol=1e-12,
        atol=1e-14,
    )
    np.testing.assert_allclose(
        evaluate("1 - exp(-0.3*t)", t=T), 1 - np.exp(-0.3 * T), rtol=1e-12, atol=1e-14
    )


def test_square_of_zero_is_zero():
    assert evaluate("square(t)", t=0.0) == 0.0
    np.testing.assert_array_equal(evaluate("square(t)", t=[1.0, 4.0]), [1.0, -1.0])


def test_sawtooth_matches_scipy():
    x = np.linspace(-20.0, 20.0, 401) + 0.0123  # off the jumps at multiples of 2 pi
    np.testing.assert_allclose(
        evaluate("sawtooth(t)", t=x), scipy.signal.sawtooth(x, width=1), rtol=0, atol=1e-12
    )
    assert evaluate("sawtooth(t)", t=0.0) == -1.0


def test_triangle_matches_scipy():
    x = np.linspace(-20.0, 20.0, 401)
    np.testing.assert_allclose(
        evaluate("triangle(t)", t=x), scipy.signal.sawtooth(x, width=0.5), rtol=0, atol=1e-12
    )


def test_step_and_ramp():
    np.testing.assert_array_equal(evaluate("step(t)", t=[-1.0, -1e-300, 0.0, 2.0]), [0, 0, 1, 1])
    np.testing.assert_array_equal(evaluate("ramp(t - 1)", t=[-1.0, 1.0, 3.5]), [0.0, 0.0, 2.5])


def test_operator_precedence_and_modulo():
    assert evaluate("-2**2") == -4.0
    assert evaluate("2**-1") == 0.5
    assert evaluate("2**3**2") == 512.0
    assert evaluate("1 + 2*3 - 4/8") == 6.5
    assert evaluate("(1 + 2)*3") == 9.0
    assert evaluate("7 % 3") == 1.0
    assert evaluate("-7 % 3") == 2.0  # floored, like Python
    assert evaluate("+t", t=2.0) == 2.0
    np.testing.assert_allclose(evaluate("t % 2.5", t=T), T % 2.5, rtol=0, atol=1e-12)


def test_constants():
    assert evaluate("pi") == math.pi
    assert evaluate("e") == math.e
    assert evaluate("cos(2*pi)") == pytest.approx(1.0, abs=1e-15)
    assert set(CONSTANTS) == {"pi", "e"}


def test_constant_expression_broadcasts_to_the_values():
    result = evaluate("0.5", t=T, k=K)
    assert result.shape == (60,)
    np.testing.assert_array_equal(result, np.full(60, 0.5))
    assert evaluate("0.5").shape == ()


def test_values_broadcast_together():
    result = evaluate("t + k", t=np.array([0.0, 1.0])[:, None], k=np.arange(3))
    np.testing.assert_array_equal(result, [[0, 1, 2], [1, 2, 3]])
    assert result.dtype == float


def test_integer_values_give_floats():
    assert evaluate("k**-1", k=np.array([1, 2, 4])).tolist() == [1.0, 0.5, 0.25]


def test_names_and_functions_used():
    expression = parse("sin(t) + max(pi, 2) * t")
    assert isinstance(expression, Expression)
    assert expression.names == frozenset({"t"})
    assert expression.functions == frozenset({"sin", "max"})
    assert expression.text == "sin(t) + max(pi, 2) * t"


def test_extra_variables():
    expression = parse("a*sin(w*t)", variables=("t", "a", "w"))
    assert expression.names == {"t", "a", "w"}
    np.testing.assert_allclose(
        expression.evaluate(t=T, a=2.0, w=0.3), 2.0 * np.sin(0.3 * T), rtol=1e-12, atol=1e-14
    )


def test_whitespace_and_line_breaks_inside_parentheses():
    assert evaluate("  (1 +\n 2)  ") == 3.0


# --------------------------------------------------------------------------------------------
# Every whitelisted function: NumPy against a reference and against CasADi
# --------------------------------------------------------------------------------------------

#: An expression per whitelisted function, with arguments kept inside its domain and off its
#: discontinuities on the test grid, and an independent NumPy reference.
FUNCTION_CASES = {
    "abs": ("abs(t)", lambda t, k: np.abs(t)),
    "atan": ("atan(t)", lambda t, k: np.arctan(t)),
    "atan2": ("atan2(t, k - 7.5)", lambda t, k: np.arctan2(t, k - 7.5)),
    "ceil": ("ceil(t)", lambda t, k: np.ceil(t)),
    "cos": ("cos(t)", lambda t, k: np.cos(t)),
    "exp": ("exp(t)", lambda t, k: np.exp(t)),
    "floor": ("floor(t)", lambda t, k: np.floor(t)),
    "log": ("log(t + 5)", lambda t, k: np.log(t + 5)),
    "max": ("max(t, 0.1*k - 1)", lambda t, k: np.maximum(t, 0.1 * k - 1)),
    "min": ("min(t, 0.1*k - 1)", lambda t, k: np.minimum(t, 0.1 * k - 1)),
    "ramp": ("ramp(t)", lambda t, k: np.maximum(t, 0)),
    "sawtooth": ("sawtooth(3*t)", lambda t, k: scipy.signal.sawtooth(3 * t, width=1)),
    "sign": ("sign(t)", lambda t, k: np.sign(t)),
    "sin": ("sin(t)", lambda t, k: np.sin(t)),
    "sqrt": ("sqrt(t + 5)", lambda t, k: np.sqrt(t + 5)),
    "square": ("square(3*t)", lambda t, k: np.sign(np.sin(3 * t))),
    "step": ("step(t)", lambda t, k: (t >= 0).astype(float)),
    "tan": ("tan(0.3*t)", lambda t, k: np.tan(0.3 * t)),
    "tanh": ("tanh(t)", lambda t, k: np.tanh(t)),
    "triangle": ("triangle(3*t)", lambda t, k: scipy.signal.sawtooth(3 * t, width=0.5)),
}
GRID_T = np.linspace(-4.3, 4.1, 16)  # no integers, no multiples of pi/3
GRID_K = np.arange(16)


def test_function_cases_cover_the_whitelist():
    assert set(FUNCTION_CASES) == set(FUNCTIONS)


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_function_matches_numpy_reference(name):
    text, reference = FUNCTION_CASES[name]
    expression = parse(text)
    assert name in expression.functions
    np.testing.assert_allclose(
        expression.evaluate(t=GRID_T, k=GRID_K),
        reference(GRID_T, GRID_K),
        rtol=1e-12,
        atol=1e-12,
    )


def casadi_on_grid(expression: Expression, t: np.ndarray, k: np.ndarray) -> np.ndarray:
    ca = pytest.importorskip("casadi")
    t_symbol, k_symbol = ca.SX.sym("t"), ca.SX.sym("k")
    symbolic = expression.to_casadi(t=t_symbol, k=k_symbol)
    function = ca.Function("f", [t_symbol, k_symbol], [symbolic]).map(len(t))
    return np.asarray(function(t[None, :], k[None, :].astype(float))).ravel()


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_function_casadi_agrees_with_numpy(name):
    expression = parse(FUNCTION_CASES[name][0])
    np.testing.assert_allclose(
        casadi_on_grid(expression, GRID_T, GRID_K),
        expression.evaluate(t=GRID_T, k=GRID_K),
        rtol=1e-12,
        atol=1e-12,
    )


def test_casadi_agrees_on_operators_and_discontinuities():
    expression = parse("-2**2 + t**2 - t % 1.5 + 2**-k + step(t) + square(t) + sawtooth(t) / e")
    t = np.array([-2.0, -1.0, 0.0, 0.5, 3.0, 7.0])
    k = np.arange(6)
    np.testing.assert_allclose(
        casadi_on_grid(expression, t, k), expression.evaluate(t=t, k=k), rtol=1e-12, atol=1e-12
    )


def test_casadi_types():
    ca = pytest.importorskip("casadi")
    assert isinstance(parse("sin(t)").to_casadi(t=ca.MX.sym("t")), ca.MX)
    constant_sx = parse("0.5 + step(1)").to_casadi(t=ca.SX.sym("t"))
    assert isinstance(constant_sx, ca.SX)
    assert float(ca.evalf(constant_sx)) == 1.5
    assert float(parse("2*pi").to_casadi()) == pytest.approx(2 * math.pi, rel=1e-15)


def test_casadi_missing_symbol_is_a_spec_error():
    ca = pytest.importorskip("casadi")
    with pytest.raises(SpecError, match=r"^reference\.y: expression 'k\*t' uses 'k'"):
        parse("k*t", path=PATH).to_casadi(t=ca.SX.sym("t"))


# --------------------------------------------------------------------------------------------
# Rejected input
# --------------------------------------------------------------------------------------------

ALLOWED = r"expected an expression of t, k using .* the functions abs, atan, .*; got "


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("().__class__", "attribute access is not allowed"),
        ("t.real", "attribute access is not allowed"),
        ("os.system(1)", "attribute access is not allowed"),
        ("__import__('os')", "unknown function '__import__'"),
        ("open('x')", "unknown function 'open'"),
        ("lambda: 1", "lambda is not allowed"),
        ("(lambda x: x)(t)", "only whitelisted functions can be called"),
        ("t[0]", "subscripts are not allowed"),
        ("[t for t in k]", "comprehensions are not allowed"),
        ("sum(t for t in k)", "unknown function 'sum'"),
        ("max(*t)", "starred arguments are not allowed"),
        ("sin(t, x=1)", "keyword arguments are not allowed"),
        ("'t'", "strings are not allowed"),
        ("f'{t}'", "f-strings are not allowed"),
        ("True", "True is not allowed"),
        ("1j", "complex numbers are not allowed"),
        ("t < 1", "comparisons are not allowed"),
        ("t and k", "boolean operators"),
        ("not t", "'not' is not allowed"),
        ("1 if t else 0", "conditional expressions"),
        ("t // 2", "operator '//' is not allowed"),
        ("t ^ 2", r"operator '\^' is not allowed \(use \*\* for powers\)"),
        ("(t, k)", "tuples are not allowed"),
        ("(x := 1)", r"assignment \(:=\) is not allowed"),
        ("foo", "unknown name 'foo'; did you mean 'floor'"),
        ("sine(t)", "unknown function 'sine'; did you mean 'sin'"),
        ("x + t", r"unknown name 'x'\)"),
        ("sin", r"'sin' is a function; call it as sin\(\.\.\.\)"),
        ("t(2)", "'t' is not a function"),
        ("sin(t, t)", "sin takes 1 argument, got 2"),
        ("atan2(t)", "atan2 takes 2 arguments, got 1"),
        ("min()", "min takes 2 arguments, got 0"),
        ("sin(", "invalid syntax"),
        ("t +", "invalid syntax"),
        ("t\n+ 1", "invalid syntax"),
        ("", "the expression is empty"),
        ("   ", "the expression is empty"),
        ("1e400", "a number is out of the floating-point range"),
        ("9" * 400, "a number is out of the floating-point range"),
    ],
)
def test_rejected_expression(text, reason):
    with pytest.raises(SpecError, match=rf"^reference\.y: {ALLOWED}.*\({reason}") as info:
        parse(text, path=PATH)
    assert info.value.path == PATH


def test_message_names_the_extra_variables():
    with pytest.raises(SpecError, match=r"expression of t, w using .*unknown name 'omega'"):
        parse("sin(omega*t)", variables=("t", "w"))


def test_not_a_string():
    with pytest.raises(SpecError, match=r"^reference\.y: expected .*; got list \['t'\]"):
        parse(["t"], path=PATH)


def test_too_long():
    text = "+".join(["t"] * (MAX_LENGTH // 2 + 1))
    with pytest.raises(SpecError, match=rf"{len(text)} characters, more than the limit of 2000"):
        parse(text, path=PATH)


def test_nesting_limit():
    parse("sin(" * MAX_DEPTH + "t" + ")" * MAX_DEPTH)
    too_deep = "sin(" * (MAX_DEPTH + 1) + "t" + ")" * (MAX_DEPTH + 1)
    with pytest.raises(SpecError, match=r"^reference\.y: .*nested more than 50 levels deep"):
        parse(too_deep, path=PATH)
    with pytest.raises(SpecError, match="nested more than 50 levels deep"):
        parse("-" * (MAX_LENGTH - 1) + "t", path=PATH)
    with pytest.raises(SpecError, match="invalid syntax: too many nested parentheses"):
        parse("(" * 500 + "t" + ")" * 500, path=PATH)


def test_bad_variable_names_are_a_programming_error():
    with pytest.raises(ValueError, match="clashes with a function or constant"):
        parse("t", variables=("t", "sin"))
    with pytest.raises(ValueError, match="must be identifiers"):
        parse("t", variables=("t", "2x"))


# --------------------------------------------------------------------------------------------
# Evaluation errors
# --------------------------------------------------------------------------------------------


def test_missing_variable():
    with pytest.raises(SpecError, match=r"^reference\.y: expression 'sin\(k\)\*t' uses 'k'"):
        parse("sin(k)*t", path=PATH).evaluate(t=T)


def test_value_for_an_unknown_variable_is_a_type_error():
    with pytest.raises(TypeError, match="'x', which is not a variable"):
        parse("t").evaluate(t=T, x=1.0)


def test_values_that_do_not_broadcast():
    with pytest.raises(ValueError, match=r"do not broadcast together \(t: \(3,\), k: \(2,\)\)"):
        parse("t + k").evaluate(t=np.zeros(3), k=np.zeros(2))


@pytest.mark.parametrize(
    ("text", "t", "where"),
    [
        ("log(t - 5)", [6.0, 4.5, 3.0], r"\(nan\) at t=4\.5"),
        ("1/(t - 3)", [1.5, 3.0], r"\(inf\) at t=3"),
        ("exp(1000*t)", [0.0, 1.5], r"\(inf\) at t=1\.5"),
        ("sqrt(-1)", [0.0, 1.5], r"\(nan\)$"),
    ],
)
def test_non_finite_result(text, t, where):
    quoted = re.escape(repr(text))
    message = rf"^reference\.y: expression {quoted} gives a non-finite value {where}"
    with pytest.raises(SpecError, match=message):
        parse(text, path=PATH).evaluate(t=np.array(t))


# --------------------------------------------------------------------------------------------
# evaluate_signal
# --------------------------------------------------------------------------------------------


def test_evaluate_signal_number_and_text():
    np.testing.assert_array_equal(evaluate_signal(0.25, t=T, path=PATH), np.full(60, 0.25))
    np.testing.assert_array_equal(evaluate_signal(np.int64(2), t=T, path=PATH), np.full(60, 2.0))
    np.testing.assert_allclose(
        evaluate_signal("sin(t) + k", t=T, path=PATH), np.sin(T) + K, rtol=1e-12, atol=1e-14
    )
    np.testing.assert_array_equal(evaluate_signal("1", t=T, path=PATH), np.ones(60))


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (True, "expected a number or an expression of t, k as a string; got bool True"),
        (None, "got NoneType None"),
        ([1.0], r"got list \[1\.0\]"),
        (math.nan, "expected a finite number; got nan"),
        ("sin(x)", "unknown name 'x'"),
    ],
)
def test_evaluate_signal_rejects(value, message):
    with pytest.raises(SpecError, match=rf"^reference\.y: .*{message}"):
        evaluate_signal(value, t=T, path=PATH)


def test_evaluate_signal_needs_a_one_dimensional_grid():
    with pytest.raises(ValueError, match="one-dimensional"):
        evaluate_signal("t", t=np.zeros((2, 3)), path=PATH)


# --------------------------------------------------------------------------------------------
# No code execution
# --------------------------------------------------------------------------------------------


def test_parse_and_evaluate_never_eval_exec_or_compile_to_code(monkeypatch):
    real_compile = builtins.compile

    def forbidden(*args, **kwargs):
        raise AssertionError("eval/exec must not be called")

    def ast_only_compile(source, filename, mode, flags=0, *args, **kwargs):
        if not flags & ast.PyCF_ONLY_AST:
            raise AssertionError("compile to a code object must not be called")
        return real_compile(source, filename, mode, flags, *args, **kwargs)

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    monkeypatch.setattr(builtins, "compile", ast_only_compile)
    result = parse("sin(0.16*t) + square(0.2*t) + 2**-k").evaluate(t=T, k=K)
    expected = np.sin(0.16 * T) + np.sign(np.sin(0.2 * T)) + 2.0**-K
    np.testing.assert_allclose(result, expected, rtol=1e-12, atol=1e-14)
