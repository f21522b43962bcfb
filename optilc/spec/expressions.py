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

The whitelist and its checker are in :mod:`optilc.spec.expression_syntax`, the backends in
:mod:`optilc.spec.expression_backends`; this module holds :class:`Expression`, :func:`parse`,
:func:`evaluate_signal` and :func:`from_roots`, and re-exports the whitelist's public names.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from optilc.errors import SpecError
from optilc.spec.expression_backends import _NUMPY_BACKEND, _casadi_backend, _walk
from optilc.spec.expression_syntax import (
    CONSTANTS,
    DEFAULT_VARIABLES,
    FUNCTIONS,
    MAX_DEPTH,
    MAX_LENGTH,
    _Checker,
    _Node,
    _Rejected,
    _syntax_tree,
)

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

_SHOWN_TEXT_LENGTH = 80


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
        The checked syntax tree (private node classes of :mod:`optilc.spec.expression_syntax`).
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
