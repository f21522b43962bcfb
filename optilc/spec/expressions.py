"""Safe parsing and evaluation of signal expressions written as text in a design spec.

A spec gives reference signals, disturbances and the like as text such as
``"sin(0.16*t) + square(0.2*t)"`` or ``"1 - exp(-0.3*t)"``: functions of the time ``t`` (s),
the sample index ``k`` and any further names the caller allows. The text is read with
``ast.parse(text, mode="eval")``, which only builds a syntax tree, and the tree is checked
against a whitelist and copied into a small tree of our own. Nothing of the user's text is
ever turned into a code object (no ``eval``, ``exec`` or ``compile`` to bytecode).

The checked tree is evaluated by one walker parameterised by a backend table: the NumPy
backend gives arrays, the CasADi backend gives symbolic SX/MX expressions for non-linear
plants and optimisation problems.
"""

from __future__ import annotations

import ast
import difflib
import functools
import math
import numbers
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from optilc.errors import SpecError

__all__ = ["from_roots",
    "CONSTANTS",
    "DEFAULT_VARIABLES",
    "FUNCTIONS",
    "MAX_DEPTH",
    "MAX_LENGTH",
    "Expression",
    "evaluate_signal",
    "parse",
]

#: Names of the variables an expression may use unless the caller says otherwise.
DEFAULT_VARIABLES: tuple[str, ...] = ("t", "k")

#: Longest accepted expression text, in characters.
MAX_LENGTH = 2000

#: Deepest accepted nesting of operations and calls (parentheses alone do not count).
MAX_DEPTH = 50

#: Named constants an expression may use.
CONSTANTS: Mapping[str, float] = MappingProxyType({"pi": math.pi, "e": math.e})

#: Whitelisted functions and the number of (positional) arguments each takes.
FUNCTIONS: Mapping[str, int] = MappingProxyType(
    {
        "abs": 1,
        "atan": 1,
        "atan2": 2,
        "ceil": 1,
        "cos": 1,
        "exp": 1,
        "floor": 1,
        "log": 1,
        "max": 2,
        "min": 2,
        "ramp": 1,
        "sawtooth": 1,
        "sign": 1,
        "sin": 1,
        "sqrt": 1,
        "square": 1,
        "step": 1,
        "tan": 1,
        "tanh": 1,
        "triangle": 1,
    }
)

_BINARY_OPERATORS: Mapping[type[ast.operator], str] = MappingProxyType(
    {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.Mod: "%"}
)
_UNARY_OPERATORS: Mapping[type[ast.unaryop], str] = MappingProxyType(
    {ast.UAdd: "+", ast.USub: "-"}
)
_REJECTED_OPERATORS: Mapping[type[ast.AST], str] = MappingProxyType(
    {
        ast.FloorDiv: "operator '//' is not allowed",
        ast.MatMult: "operator '@' is not allowed",
        ast.LShift: "operator '<<' is not allowed",
        ast.RShift: "operator '>>' is not allowed",
        ast.BitOr: "operator '|' is not allowed",
        ast.BitAnd: "operator '&' is not allowed",
        ast.BitXor: "operator '^' is not allowed (use ** for powers)",
        ast.Invert: "operator '~' is not allowed",
        ast.Not: "'not' is not allowed",
    }
)
#: Why a kind of syntax is rejected, for the kinds a user is likely to try.
_REJECTED_NODES: Mapping[type[ast.AST], str] = MappingProxyType(
    {
        ast.Attribute: "attribute access is not allowed",
        ast.Subscript: "subscripts are not allowed",
        ast.Lambda: "lambda is not allowed",
        ast.Compare: "comparisons are not allowed",
        ast.BoolOp: "boolean operators (and, or) are not allowed",
        ast.IfExp: "conditional expressions (a if c else b) are not allowed",
        ast.NamedExpr: "assignment (:=) is not allowed",
        ast.ListComp: "comprehensions are not allowed",
        ast.SetComp: "comprehensions are not allowed",
        ast.DictComp: "comprehensions are not allowed",
        ast.GeneratorExp: "comprehensions are not allowed",
        ast.List: "lists are not allowed",
        ast.Tuple: "tuples are not allowed",
        ast.Set: "sets are not allowed",
        ast.Dict: "dicts are not allowed",
        ast.JoinedStr: "f-strings are not allowed",
        ast.FormattedValue: "f-strings are not allowed",
        ast.Starred: "starred arguments are not allowed",
        ast.Slice: "slices are not allowed",
        ast.Await: "await is not allowed",
        ast.Yield: "yield is not allowed",
        ast.YieldFrom: "yield is not allowed",
    }
)

_SHOWN_TEXT_LENGTH = 80


# --------------------------------------------------------------------------------------------
# The checked tree
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Number:
    value: float


@dataclass(frozen=True)
class _Variable:
    name: str


@dataclass(frozen=True)
class _UnaryOperation:
    operator: str
    operand: _Node


@dataclass(frozen=True)
class _BinaryOperation:
    operator: str
    left: _Node
    right: _Node


@dataclass(frozen=True)
class _Call:
    function: str
    arguments: tuple[_Node, ...]


_Node = _Number | _Variable | _UnaryOperation | _BinaryOperation | _Call


# --------------------------------------------------------------------------------------------
# Backends
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Backend:
    """What the tree walker needs to compute with one kind of value.

    Attributes
    ----------
    constant : callable
        Turns a Python float into a value of the backend.
    unary, binary : mapping
        Operator symbol (``"-"``, ``"**"``, ...) to a function of one or two values.
    functions : mapping
        Whitelisted function name to a function of ``FUNCTIONS[name]`` values.
    """

    name: str
    constant: Callable[[float], Any]
    unary: Mapping[str, Callable[[Any], Any]]
    binary: Mapping[str, Callable[[Any, Any], Any]]
    functions: Mapping[str, Callable[..., Any]]


def _phase_fraction(x, floor):
    """Fraction ``x / (2 pi) - floor(x / (2 pi))`` in [0, 1) of the period 2 pi."""
    cycles = x / (2 * math.pi)
    return cycles - floor(cycles)


def _numpy_backend() -> _Backend:
    def sawtooth(x):
        return 2.0 * _phase_fraction(x, np.floor) - 1.0

    def triangle(x):
        return 1.0 - 4.0 * np.abs(_phase_fraction(x, np.floor) - 0.5)

    return _Backend(
        name="numpy",
        constant=np.float64,
        unary={"+": np.positive, "-": np.negative},
        binary={
            "+": np.add,
            "-": np.subtract,
            "*": np.multiply,
            "/": np.divide,
            "**": np.power,
            "%": np.mod,
        },
        functions={
            "abs": np.abs,
            "atan": np.arctan,
            "atan2": np.arctan2,
            "ceil": np.ceil,
            "cos": np.cos,
            "exp": np.exp,
            "floor": np.floor,
            "log": np.log,
            "max": np.maximum,
            "min": np.minimum,
            "ramp": lambda x: np.maximum(x, 0.0),
            "sawtooth": sawtooth,
            "sign": np.sign,
            "sin": np.sin,
            "sqrt": np.sqrt,
            "square": lambda x: np.sign(np.sin(x)),
            "step": lambda x: np.heaviside(x, 1.0),
            "tan": np.tan,
            "tanh": np.tanh,
            "triangle": triangle,
        },
    )


@functools.lru_cache(maxsize=1)
def _casadi_backend() -> _Backend:
    import casadi as ca

    def sawtooth(x):
        return 2 * _phase_fraction(x, ca.floor) - 1

    def triangle(x):
        return 1 - 4 * ca.fabs(_phase_fraction(x, ca.floor) - 0.5)

    return _Backend(
        name="casadi",
        constant=ca.DM,
        unary={"+": operator.pos, "-": operator.neg},
        binary={
            "+": operator.add,
            "-": operator.sub,
            "*": operator.mul,
            "/": operator.truediv,
            "**": operator.pow,
            "%": lambda a, b: a - b * ca.floor(a / b),  # floored, like Python and numpy
        },
        functions={
            "abs": ca.fabs,
            "atan": ca.atan,
            "atan2": ca.atan2,
            "ceil": ca.ceil,
            "cos": ca.cos,
            "exp": ca.exp,
            "floor": ca.floor,
            "log": ca.log,
            "max": ca.fmax,
            "min": ca.fmin,
            "ramp": lambda x: ca.fmax(x, 0),
            "sawtooth": sawtooth,
            "sign": ca.sign,
            "sin": ca.sin,
            "sqrt": ca.sqrt,
            "square": lambda x: ca.sign(ca.sin(x)),
            "step": lambda x: ca.if_else(x >= 0, 1, 0),
            "tan": ca.tan,
            "tanh": ca.tanh,
            "triangle": triangle,
        },
    )


_NUMPY_BACKEND = _numpy_backend()


def _walk(node: _Node, values: Mapping[str, Any], backend: _Backend):
    """Evaluate the checked tree ``node`` with ``backend``, reading variables from ``values``."""
    if isinstance(node, _Number):
        return backend.constant(node.value)
    if isinstance(node, _Variable):
        return values[node.name]
    if isinstance(node, _UnaryOperation):
        return backend.unary[node.operator](_walk(node.operand, values, backend))
    if isinstance(node, _BinaryOperation):
        left = _walk(node.left, values, backend)
        right = _walk(node.right, values, backend)
        return backend.binary[node.operator](left, right)
    if isinstance(node, _Call):
        arguments = [_walk(argument, values, backend) for argument in node.arguments]
        return backend.functions[node.function](*arguments)
    raise TypeError(f"not a node of a checked expression tree: {node!r}")


# --------------------------------------------------------------------------------------------
# Expression
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Expression:
    """A checked signal expression, ready to evaluate numerically or symbolically.

    Build one with :func:`parse`.

    Attributes
    ----------
    text : str
        The source text as given.
    tree : object
        The checked syntax tree (private node classes of this module).
    names : frozenset of str
        Variables the expression uses (a subset of ``variables``; constants excluded).
    functions : frozenset of str
        Whitelisted functions the expression calls.
    variables : tuple of str
        Variables the expression was allowed to use.
    path : str or None
        Spec key path, prefixed to error messages.
    """

    text: str
    tree: _Node = field(repr=False)
    names: frozenset[str]
    functions: frozenset[str] = field(default_factory=frozenset)
    variables: tuple[str, ...] = DEFAULT_VARIABLES
    path: str | None = None

    def evaluate(self, **values: Any) -> np.ndarray:
        """Evaluate with NumPy.

        Parameters
        ----------
        **values : array_like
            A value for each variable the expression uses (``self.names``), e.g. ``t`` of
            shape (N,) and ``k`` of shape (N,); values for other allowed variables may be
            given too. All values are broadcast together.

        Returns
        -------
        ndarray of float
            The expression, of the broadcast shape of all given values (a constant
            expression is broadcast as well; shape () when no values are given).

        Raises
        ------
        SpecError
            If a used variable has no value, or the result is not finite somewhere
            (overflow, log of a negative number, division by zero, ...).
        TypeError
            If a value is given for a name that is not one of ``self.variables``.
        ValueError
            If the values do not broadcast together.
        """
        arrays = {name: np.asarray(value, dtype=float) for name, value in values.items()}
        self._check_value_names(arrays)
        shape = _broadcast_shape(arrays)
        with np.errstate(all="ignore"):
            result = _walk(self.tree, arrays, _NUMPY_BACKEND)
        result = np.array(np.broadcast_to(result, shape), dtype=float)
        if not np.all(np.isfinite(result)):
            raise SpecError(self._non_finite_message(result, arrays, shape), path=self.path)
        return result

    def to_casadi(self, **symbols: Any):
        """Build the expression from CasADi symbols.

        Parameters
        ----------
        **symbols : casadi.SX, casadi.MX, casadi.DM or float
            A value for each variable the expression uses (``self.names``), typically
            scalar symbols such as ``t = casadi.SX.sym("t")``.

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM
            The same expression, with the operations applied elementwise. A result that does
            not depend on a symbol is converted to the symbols' type (SX or MX), or is a DM
            when no symbols are given.

        Raises
        ------
        SpecError
            If a used variable has no symbol.
        TypeError
            If a symbol is given for a name that is not one of ``self.variables``.
        """
        import casadi as ca

        self._check_value_names(symbols)
        result = _walk(self.tree, symbols, _casadi_backend())
        for symbolic_type in (ca.MX, ca.SX):
            if any(isinstance(symbol, symbolic_type) for symbol in symbols.values()):
                return result if isinstance(result, symbolic_type) else symbolic_type(result)
        return ca.DM(result)

    def _check_value_names(self, values: Mapping[str, Any]) -> None:
        unexpected = sorted(set(values) - set(self.variables))
        if unexpected:
            raise TypeError(
                f"got a value for {', '.join(map(repr, unexpected))}, which is not a variable of"
                f" expression {self.text!r} (its variables are {', '.join(self.variables)})"
            )
        missing = sorted(self.names - set(values))
        if missing:
            given = ", ".join(values) if values else "none"
            raise SpecError(
                f"expression {self.text!r} uses {', '.join(map(repr, missing))}, but no value"
                f" was given for it (given: {given})",
                path=self.path,
            )

    def _non_finite_message(
        self, result: np.ndarray, arrays: Mapping[str, np.ndarray], shape: tuple[int, ...]
    ) -> str:
        index = tuple(np.argwhere(~np.isfinite(result))[0])
        bad_value = result[index]
        message = f"expression {self.text!r} gives a non-finite value ({bad_value})"
        location = [
            f"{name}={np.broadcast_to(array, shape)[index]:.6g}"
            for name, array in arrays.items()
            if name in self.names
        ]
        if location:
            message += " at " + ", ".join(location)
        return message


def _broadcast_shape(arrays: Mapping[str, np.ndarray]) -> tuple[int, ...]:
    try:
        return np.broadcast_shapes(*(array.shape for array in arrays.values()))
    except ValueError:
        shapes = ", ".join(f"{name}: {array.shape}" for name, array in arrays.items())
        raise ValueError(f"values of an expression do not broadcast together ({shapes})") from None


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------


class _Rejected(Exception):
    """Raised inside the checker; ``parse`` turns it into a SpecError with the full context."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def parse(
    text: str, *, variables: tuple[str, ...] = DEFAULT_VARIABLES, path: str | None = None
) -> Expression:
    """Check a signal expression given as text and return it as an :class:`Expression`.

    Parameters
    ----------
    text : str
        An expression such as ``"sin(0.16*t) + square(0.2*t)"``, using numbers, the
        ``variables``, the constants ``pi`` and ``e``, unary ``+ -``, binary
        ``+ - * / ** %`` (with Python's precedence, so ``-2**2 == -4``) and calls of the
        whitelisted :data:`FUNCTIONS` with positional arguments.
    variables : tuple of str
        Names the expression may use as variables; default ``("t", "k")``.
    path : str or None
        Spec key path, prefixed to error messages (and kept for evaluation errors).

    Returns
    -------
    Expression

    Raises
    ------
    SpecError
        If ``text`` is not a string, is empty, longer than :data:`MAX_LENGTH`, nested deeper
        than :data:`MAX_DEPTH`, not valid syntax, or uses anything outside the whitelist. The
        message says what was found and what is allowed.
    ValueError
        If ``variables`` are not distinct identifiers or clash with function or constant names.
    """
    variables = tuple(variables)
    _check_variables(variables)
    if not isinstance(text, str):
        raise SpecError(
            f"{_allowed_summary(variables)}; got {type(text).__name__} {text!r}", path=path
        )
    try:
        syntax_tree = _syntax_tree(text)
        checker = _Checker(variables)
        tree = checker.convert(syntax_tree.body, depth=0)
    except _Rejected as rejected:
        raise SpecError(
            f"{_allowed_summary(variables)}; got {_shown(text)} ({rejected.reason})", path=path
        ) from None
    return Expression(
        text=text,
        tree=tree,
        names=frozenset(checker.names),
        functions=frozenset(checker.functions),
        variables=variables,
        path=path,
    )


def _syntax_tree(text: str) -> ast.Expression:
    source = text.strip()
    if not source:
        raise _Rejected("the expression is empty")
    if len(text) > MAX_LENGTH:
        raise _Rejected(f"{len(text)} characters, more than the limit of {MAX_LENGTH}")
    try:
        return ast.parse(source, mode="eval")
    except SyntaxError as error:
        raise _Rejected(f"invalid syntax: {error.msg}") from None
    except (ValueError, RecursionError, MemoryError):
        raise _Rejected("too complex to parse") from None


class _Checker:
    """Converts a Python syntax tree into the checked tree, rejecting anything not whitelisted.

    Collects the variables and functions used in ``names`` and ``functions``.
    """

    def __init__(self, variables: tuple[str, ...]):
        self.variables = variables
        self.names: set[str] = set()
        self.functions: set[str] = set()

    def convert(self, node: ast.AST, *, depth: int) -> _Node:
        if depth > MAX_DEPTH:
            raise _Rejected(f"nested more than {MAX_DEPTH} levels deep")
        if isinstance(node, ast.Constant):
            return _number(node.value)
        if isinstance(node, ast.Name):
            return self._name(node.id)
        if isinstance(node, ast.UnaryOp):
            symbol = self._operator_symbol(node.op, _UNARY_OPERATORS)
            return _UnaryOperation(symbol, self.convert(node.operand, depth=depth + 1))
        if isinstance(node, ast.BinOp):
            symbol = self._operator_symbol(node.op, _BINARY_OPERATORS)
            left = self.convert(node.left, depth=depth + 1)
            right = self.convert(node.right, depth=depth + 1)
            return _BinaryOperation(symbol, left, right)
        if isinstance(node, ast.Call):
            return self._call(node, depth=depth)
        reason = _REJECTED_NODES.get(type(node), f"{type(node).__name__} is not allowed")
        raise _Rejected(reason)

    @staticmethod
    def _operator_symbol(op: ast.AST, allowed: Mapping[type[ast.AST], str]) -> str:
        if type(op) in allowed:
            return allowed[type(op)]
        raise _Rejected(_REJECTED_OPERATORS.get(type(op), f"{type(op).__name__} is not allowed"))

    def _name(self, name: str) -> _Node:
        if name in self.variables:
            self.names.add(name)
            return _Variable(name)
        if name in CONSTANTS:
            return _Number(CONSTANTS[name])
        if name in FUNCTIONS:
            raise _Rejected(f"'{name}' is a function; call it as {name}(...)")
        candidates = [*self.variables, *CONSTANTS, *FUNCTIONS]
        raise _Rejected(f"unknown name '{name}'{_suggestion(name, candidates)}")

    def _call(self, node: ast.Call, *, depth: int) -> _Node:
        if not isinstance(node.func, ast.Name):
            if isinstance(node.func, ast.Attribute):
                raise _Rejected(_REJECTED_NODES[ast.Attribute])
            raise _Rejected("only whitelisted functions can be called, by plain name")
        name = node.func.id
        if name not in FUNCTIONS:
            if name in self.variables or name in CONSTANTS:
                raise _Rejected(f"'{name}' is not a function")
            raise _Rejected(f"unknown function '{name}'{_suggestion(name, list(FUNCTIONS))}")
        if node.keywords:
            raise _Rejected(f"keyword arguments are not allowed (in the call of {name})")
        if any(isinstance(argument, ast.Starred) for argument in node.args):
            raise _Rejected(_REJECTED_NODES[ast.Starred])
        arity = FUNCTIONS[name]
        if len(node.args) != arity:
            plural = "argument" if arity == 1 else "arguments"
            raise _Rejected(f"{name} takes {arity} {plural}, got {len(node.args)}")
        self.functions.add(name)
        arguments = tuple(self.convert(argument, depth=depth + 1) for argument in node.args)
        return _Call(name, arguments)


def _number(value: object) -> _Number:
    if isinstance(value, bool) or value is None or value is Ellipsis:
        raise _Rejected(f"{value!r} is not allowed")
    if isinstance(value, complex):
        raise _Rejected("complex numbers are not allowed")
    if isinstance(value, (str, bytes)):
        raise _Rejected("strings are not allowed")
    if not isinstance(value, (int, float)):
        raise _Rejected(f"constant {value!r} is not allowed")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise _Rejected("a number is out of the floating-point range")
    return _Number(number)


def _suggestion(name: str, candidates: list[str]) -> str:
    matches = difflib.get_close_matches(name, candidates, n=1)
    return f"; did you mean '{matches[0]}'?" if matches else ""


def _allowed_summary(variables: tuple[str, ...]) -> str:
    of = f"an expression of {', '.join(variables)}" if variables else "a constant expression"
    return (
        f"expected {of} using numbers, + - * / ** %, the constants {', '.join(CONSTANTS)}"
        f" and the functions {', '.join(sorted(FUNCTIONS))}"
    )


def _shown(text: str, limit: int = _SHOWN_TEXT_LENGTH) -> str:
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def _check_variables(variables: tuple[str, ...]) -> None:
    for name in variables:
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"expression variable names must be identifiers, got {name!r}")
        if name in FUNCTIONS or name in CONSTANTS:
            raise ValueError(f"expression variable {name!r} clashes with a function or constant")
    if len(set(variables)) != len(variables):
        raise ValueError(f"expression variable names must be distinct, got {variables!r}")


# --------------------------------------------------------------------------------------------
# Convenience
# --------------------------------------------------------------------------------------------


def evaluate_signal(text_or_number: str | float, *, t: np.ndarray, path: str) -> np.ndarray:
    """Evaluate a spec signal (a number or an expression of ``t`` and ``k``) on a time grid.

    Parameters
    ----------
    text_or_number : str or real number
        A constant, or expression text for :func:`parse` with variables ``t`` and ``k``.
    t : (N,) array_like
        Sample times in seconds; ``k`` is ``0 ... N-1``.
    path : str
        Spec key path, prefixed to error messages.

    Returns
    -------
    (N,) ndarray of float

    Raises
    ------
    SpecError
        If the value is neither a finite number nor a valid expression, or the expression is
        not finite on the grid.
    ValueError
        If ``t`` is not one-dimensional.
    """
    times = np.asarray(t, dtype=float)
    if times.ndim != 1:
        raise ValueError(f"t must be one-dimensional, got shape {times.shape}")
    if isinstance(text_or_number, str):
        expression = parse(text_or_number, variables=DEFAULT_VARIABLES, path=path)
        return expression.evaluate(t=times, k=np.arange(times.shape[0]))
    is_number = isinstance(text_or_number, numbers.Real) and not isinstance(
        text_or_number, (bool, np.bool_)
    )
    if not is_number:
        raise SpecError(
            "expected a number or an expression of t, k as a string;"
            f" got {type(text_or_number).__name__} {text_or_number!r}",
            path=path,
        )
    if not math.isfinite(float(text_or_number)):
        raise SpecError(f"expected a finite number; got {text_or_number!r}", path=path)
    return np.full(times.shape, float(text_or_number))

def from_roots(roots, *, gain: float = 1.0) -> np.ndarray:
    """Polynomial coefficients ``gain * prod (x - root)`` (complex roots in conjugate pairs)."""
    roots = np.asarray(roots, dtype=complex)
    coefficients = gain * np.poly(roots) if roots.size else np.array([gain], dtype=complex)
    if np.max(np.abs(coefficients.imag), initial=0.0) > 1e-9 * np.max(np.abs(coefficients)):
        raise SpecError("complex roots must come in conjugate pairs")
    return coefficients.real
