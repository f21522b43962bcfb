"""Shared value types of the spec schema and the base of its sections.

Validators of the plain values every section uses (numbers, integers, number lists, matrices,
gains, polynomials given by coefficients or roots, bounds, booleans, per-joint lists), the
:class:`SpecModel` base of every section (frozen, unknown keys forbidden), and signals.

Signals are text expressions of ``t`` and ``k`` checked by :mod:`optilc.spec.expressions` (never
``eval``), numbers, or CSV files relative to the spec. docs/spec.md documents every key.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, Tag, WithJsonSchema, model_validator
from pydantic_core import PydanticCustomError

from optilc.errors import SpecError
from optilc.spec import expressions as expr
from optilc.spec.expressions import from_roots
from optilc.spec.sizes import MAX_ORDER

__all__ = ["CsvSignal", "ExpressionMatrix", "SpecModel"]


# ---------------------------------------------------------------------------------------------
# Shared value types
# ---------------------------------------------------------------------------------------------

def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PydanticCustomError("number", "expected a number")
    try:  # float(), not np.isfinite: an integer beyond int64 (10**30) is a number too
        number = float(value)
    except OverflowError:  # beyond float64
        raise PydanticCustomError("number", "expected a finite number") from None
    if not math.isfinite(number):
        raise PydanticCustomError("number", "expected a finite number")
    return number


def _integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise PydanticCustomError("integer", "expected an integer")
    return value


def _number_list(value: Any) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise PydanticCustomError("number_list", "expected a non-empty list of numbers")
    return tuple(_number(v) for v in value)


def _matrix(value: Any) -> tuple[tuple[float, ...], ...]:
    """A matrix as a list of rows; a plain number is a 1x1 matrix, a flat list one row."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return ((_number(value),),)
    if not isinstance(value, (list, tuple)) or not value:
        raise PydanticCustomError("matrix", "expected a matrix as a list of rows, e.g. [[1, 0], [0, 1]]")
    rows = value if isinstance(value[0], (list, tuple)) else [value]
    matrix = tuple(_number_list(row) for row in rows)
    if len({len(row) for row in matrix}) != 1:
        raise PydanticCustomError("matrix", "expected rows of equal length")
    return matrix


def _expression_matrix(value: Any) -> tuple[tuple[float | str, ...], ...]:
    """A state-space matrix: like :func:`_matrix`, an entry may be text (an expression of task variables).

    Text is checked when the plant is built (:func:`optilc.models.linear.matrix_entries`), with
    the entry's key path, e.g. ``plant.A[1][0]``.
    """
    if isinstance(value, str) or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return ((_matrix_entry(value, 0, 0),),)
    if not isinstance(value, (list, tuple)) or not value:
        raise PydanticCustomError("matrix", "expected a matrix as a list of rows, e.g. [[1, 0], [0, 1]] (an entry "
                                  "a number or an expression of task variables as text)")
    rows = value if isinstance(value[0], (list, tuple)) else [value]
    matrix = []
    for i, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or not row:
            raise PydanticCustomError("matrix", "expected row [{row}] a non-empty list of entries, got {value}",
                                      {"row": i, "value": repr(row)})
        matrix.append(tuple(_matrix_entry(entry, i, j) for j, entry in enumerate(row)))
    if len({len(row) for row in matrix}) != 1:
        raise PydanticCustomError("matrix", "expected rows of equal length")
    return tuple(matrix)


def _matrix_entry(value: Any, row: int, column: int) -> float | str:
    if isinstance(value, str):
        if not value.strip():
            raise PydanticCustomError("matrix", "expected entry [{row}][{column}] a number or an expression of "
                                      "task variables, got ''", {"row": row, "column": column})
        return value
    try:
        return _number(value)
    except PydanticCustomError as error:
        raise PydanticCustomError("matrix", "expected entry [{row}][{column}] a finite number or an expression of "
                                  "task variables as text, got {value} ({message})",
                                  {"row": row, "column": column, "value": repr(value),
                                   "message": error.message()}) from None


def _gain(value: Any) -> float | tuple[tuple[float, ...], ...]:
    if isinstance(value, (list, tuple)):
        return _matrix(value)
    return _number(value)


def _polynomial(value: Any) -> tuple[float, ...]:
    """Coefficients (highest power first), or ``{roots: [...], gain: g}``."""
    if isinstance(value, dict):
        unknown = set(value) - {"roots", "gain"}
        if unknown or "roots" not in value:
            raise PydanticCustomError(
                "polynomial", "expected a coefficient list or {form}", {"form": "{roots: [...], gain: number}"})
        roots = value["roots"]
        if not isinstance(roots, (list, tuple)):
            raise PydanticCustomError("polynomial", "roots: expected a list of numbers")
        if len(roots) > MAX_ORDER:
            raise PydanticCustomError("order", "roots: expected at most {limit} roots (the plant-order limit), "
                                      "got {count}; give a reduced model", {"limit": MAX_ORDER, "count": len(roots)})
        parsed = []
        for root in roots:
            if isinstance(root, str):
                try:
                    parsed.append(complex(root.replace(" ", "")))
                except ValueError:
                    raise PydanticCustomError("polynomial", "roots: expected numbers or complex "
                                              "numbers written like '-1+2j'") from None
            else:
                parsed.append(_number(root))
        gain = _number(value.get("gain", 1.0))
        if gain == 0:
            raise PydanticCustomError("polynomial", "expected a non-zero gain")
        try:
            return tuple(from_roots(parsed, gain=gain))
        except SpecError as error:
            raise PydanticCustomError("polynomial", str(error)) from None
    if not isinstance(value, (list, tuple)) or not value:
        raise PydanticCustomError("polynomial", "expected a non-empty list of coefficients or {form}",
                                  {"form": "{roots: [...], gain: number}"})
    if len(value) > MAX_ORDER + 1:
        raise PydanticCustomError("order", "expected at most {limit} coefficients (the plant-order limit {order}), "
                                  "got {count}; give a reduced model",
                                  {"limit": MAX_ORDER + 1, "order": MAX_ORDER, "count": len(value)})
    coefficients = tuple(_coefficient(v) for v in value)
    if not any(isinstance(c, str) or c != 0 for c in coefficients):
        raise PydanticCustomError("polynomial", "expected at least one non-zero coefficient")
    return coefficients


def _coefficient(value: Any) -> float | str:
    """A number, or text: an expression of the task variables, checked when the plant is built."""
    if isinstance(value, str):
        if not value.strip():
            raise PydanticCustomError("polynomial", "expected a number or an expression of task variables")
        return value
    return _number(value)


Number = Annotated[float, BeforeValidator(_number)]
Integer = Annotated[int, BeforeValidator(_integer)]
#: Coefficients highest power first; an entry may be text, an expression of task.variables.
Polynomial = Annotated[tuple[Union[float, str], ...], BeforeValidator(_polynomial), WithJsonSchema({
    "description": "coefficients, highest power first (numbers, or expressions of task variables), or "
                   "{roots: [...], gain: number}",
    "anyOf": [{"type": "array", "minItems": 1, "items": {"type": ["number", "string"]}},
              {"type": "object", "required": ["roots"], "additionalProperties": False,
               "properties": {"roots": {"type": "array", "items": {"type": ["number", "string"]}},
                              "gain": {"type": "number"}}}]})]
_MATRIX_SCHEMA = [{"type": "array", "items": {"type": "number"}},
                  {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}]
Matrix = Annotated[tuple[tuple[float, ...], ...], BeforeValidator(_matrix), WithJsonSchema({
    "description": "a matrix: a list of rows (a flat list is one row)", "anyOf": _MATRIX_SCHEMA})]
_ENTRY = {"type": ["number", "string"]}
#: A state-space matrix: an entry may be text, an expression of task.variables (checked when the plant is built).
ExpressionMatrix = Annotated[tuple[tuple[Union[float, str], ...], ...], BeforeValidator(_expression_matrix),
                             WithJsonSchema({
    "description": "a matrix: a list of rows (a flat list is one row); an entry is a number or an expression of "
                   "task variables (text)",
    "anyOf": [_ENTRY, {"type": "array", "items": _ENTRY},
              {"type": "array", "items": {"type": "array", "items": _ENTRY}}]})]
Gain = Annotated[Union[float, tuple[tuple[float, ...], ...]], BeforeValidator(_gain), WithJsonSchema({
    "description": "a number, or a matrix (a list of rows; a flat list is one row)",
    "anyOf": [{"type": "number"}, *_MATRIX_SCHEMA]})]


Positive = Annotated[float, Field(gt=0), BeforeValidator(_number)]
NumberTuple = Annotated[tuple[float, ...], BeforeValidator(_number_list)]


def _bound_value(value: Any):
    """A number or a list of numbers (no quoted numbers, no booleans)."""
    if isinstance(value, (list, tuple)):
        return _number_list(value)
    return _number(value)


BoundValue = Annotated[Union[float, tuple[float, ...]], BeforeValidator(_bound_value)]


def _boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise PydanticCustomError("boolean", "expected true or false")
    return value


Boolean = Annotated[bool, BeforeValidator(_boolean)]


def _per_joint_numbers(value: Any) -> tuple[float, ...]:
    return _number_list(value)


PerJoint = Annotated[tuple[float, ...], BeforeValidator(_per_joint_numbers)]


#: Fields of DesignSpec filled by load() (where the spec came from): not spec keys.
_PROVENANCE = {"source_path", "sha256"}


class SpecModel(BaseModel):
    """Base of every spec section: frozen; an unknown key is an error with a suggestion.

    Unknown keys are pydantic's own ``extra_forbidden`` errors, so every unknown key and every
    other problem is reported together; :func:`_format_one` adds the closest valid key.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)

    @model_validator(mode="before")
    @classmethod
    def _mapping(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            raise PydanticCustomError("mapping", "expected a mapping of keys to values")
        return data

    @classmethod
    def spec_keys(cls) -> list[str]:
        """Keys a user may write in this section."""
        return [name for name in cls.model_fields if name not in _PROVENANCE]


# ---------------------------------------------------------------------------------------------
# Signals
# ---------------------------------------------------------------------------------------------

class CsvSignal(SpecModel):
    """A signal read from a CSV file (path relative to the spec), one value per sample."""

    csv: str
    column: Integer | str = 0
    skip_header: Annotated[int, Field(ge=0, le=1_000_000), BeforeValidator(_integer)] = 0


def _signal(value: Any) -> Any:
    if isinstance(value, dict):
        return value
    if isinstance(value, str):
        try:
            return expr.parse(value)
        except SpecError as error:
            raise PydanticCustomError("expression", "{message}", {"message": error.message}) from None
    return _number(value)


def _signal_kind(value: Any) -> str:
    if isinstance(value, expr.Expression):
        return "expression"
    return "csv" if isinstance(value, dict) else "number"


Signal = Annotated[
    Union[Annotated[float, Tag("number")], Annotated[expr.Expression, Tag("expression")],
          Annotated[CsvSignal, Tag("csv")]],
    Discriminator(_signal_kind),
    BeforeValidator(_signal),
    WithJsonSchema({"description": "a number, an expression of t and k (docs/spec.md, Signals), or a CSV column",
                    "anyOf": [{"type": "number"}, {"type": "string"},
                              {"type": "object", "required": ["csv"], "additionalProperties": False,
                               "properties": {"csv": {"type": "string"}, "column": {"type": ["integer", "string"]},
                                              "skip_header": {"type": "integer", "minimum": 0}}}]}),
]
#: One signal, or one per channel (a list) for MIMO loops.
Signals = Annotated[
    Union[Annotated[Signal, Tag("signal")], Annotated[tuple[Signal, ...], Tag("signal_list")]],
    Discriminator(lambda value: "signal_list" if isinstance(value, list) else "signal"),
]
