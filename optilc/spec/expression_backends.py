"""Evaluation of a checked expression tree: the walker and its NumPy and CasADi backends.

One walker, :func:`_walk`, is parameterised by a backend table (:class:`_Backend`): the NumPy
backend gives arrays, the CasADi backend (built on first use) gives symbolic SX/MX expressions.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from optilc.spec.expression_syntax import _BinaryOperation, _Call, _Chain, _Node, _Number, _UnaryOperation, _Variable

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
    if isinstance(node, _Chain):  # left to right, as Python evaluates a + b - c
        value = _walk(node.first, values, backend)
        for symbol, operand in node.rest:
            value = backend.binary[symbol](value, _walk(operand, values, backend))
        return value
    if isinstance(node, _Call):
        arguments = [_walk(argument, values, backend) for argument in node.arguments]
        return backend.functions[node.function](*arguments)
    raise TypeError(f"not a node of a checked expression tree: {node!r}")
