"""What a signal expression may contain, and the checker that enforces it.

The whitelist (variables by default, length and depth limits, constants, functions with their
arities, operators, and why other syntax is rejected), the checked tree of private node
classes that :func:`optilc.spec.expressions.parse` builds, and the checker that converts a
Python syntax tree into it, raising :class:`_Rejected` for anything not whitelisted.
"""

from __future__ import annotations

import ast
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

__all__ = ["CONSTANTS", "DEFAULT_VARIABLES", "FUNCTIONS", "MAX_DEPTH", "MAX_LENGTH"]


#: Names of the variables an expression may use unless the caller says otherwise.
DEFAULT_VARIABLES: tuple[str, ...] = ("t", "k")

#: Longest accepted expression text, in characters.
MAX_LENGTH = 2000

#: Deepest accepted nesting of operations and calls (parentheses alone do not count). A chain
#: of operations read left to right, ``a + b - c * d + ...``, is one level however long it is.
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


@dataclass(frozen=True)
class _Chain:
    """``first op_1 x_1 op_2 x_2 ...`` evaluated left to right: Python's left-leaning chain of binary
    operations, ``((first op_1 x_1) op_2 x_2) ...``, kept flat so a long sum is not a deep tree."""

    first: _Node
    rest: tuple[tuple[str, _Node], ...]


_Node = _Number | _Variable | _UnaryOperation | _BinaryOperation | _Call | _Chain


# --------------------------------------------------------------------------------------------
# Checking
# --------------------------------------------------------------------------------------------


class _Rejected(Exception):
    """Raised inside the checker; ``parse`` turns it into a SpecError with the full context."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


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
            spine = []  # the left-leaning chain a op b op c ...: one level of nesting
            while isinstance(node, ast.BinOp):
                spine.append((self._operator_symbol(node.op, _BINARY_OPERATORS), node.right))
                node = node.left
            first = self.convert(node, depth=depth + 1)
            rest = tuple((symbol, self.convert(right, depth=depth + 1)) for symbol, right in reversed(spine))
            if len(rest) == 1:
                return _BinaryOperation(rest[0][0], first, rest[0][1])
            return _Chain(first, rest)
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
