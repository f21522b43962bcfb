"""Spec sections of the loop: plants, feedback controllers, actuator and set-point pre-filter.

LTI plants (transfer function, state space, Markov parameters), non-linear plants from text expressions (``ode``),
the planar manipulator with Stribeck friction, the PID feedback (``pid``), the robot PD feedback, the
actuator limits and the pre-filter Q(s) of the pre-filter structure.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BeforeValidator, Field, WithJsonSchema
from pydantic_core import PydanticCustomError

from optilc.spec.fields import (
    BoundValue,
    ExpressionMatrix,
    Gain,
    PerJoint,
    Polynomial,
    Positive,
    Signals,
    SpecModel,
    _integer,
    _number,
)
from optilc.spec.sizes import MAX_MARKOV
from optilc.spec.task import Variables

__all__ = [
    "ActuatorSpec", "ManipulatorModel", "MarkovModel", "OdeModel", "PdFeedbackSpec", "PidFeedbackSpec",
    "PrefilterSpec",
    "StateSpaceModel", "StribeckSpec", "TransferFunctionModel",
]


# ---------------------------------------------------------------------------------------------
# Plants and controllers
# ---------------------------------------------------------------------------------------------

Domain = Literal["continuous", "discrete"]
Method = Literal["zoh", "foh", "tustin", "bilinear", "backward_diff", "euler", "impulse"]


class TransferFunctionModel(SpecModel):
    """SISO transfer function num(x)/den(x), x = s (continuous) or z (discrete)."""

    kind: Literal["transfer_function"]
    num: Polynomial
    den: Polynomial
    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
    domain: Domain | None = None
    method: Method = "zoh"


class StateSpaceModel(SpecModel):
    """State space x' = A x + B u, y = C x + D u (or the discrete x(k+1) = ...)."""

    kind: Literal["state_space"]
    #: Entries are numbers or text: expressions of task.variables, evaluated when the plant is built.
    A: ExpressionMatrix
    B: ExpressionMatrix
    C: ExpressionMatrix
    D: ExpressionMatrix | None = None
    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
    domain: Domain | None = None
    method: Method = "zoh"


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _markov(value: Any) -> tuple[float, ...] | tuple[tuple[float, ...], ...] | str:
    """Markov parameters h_0, h_1, ... inline, or the name of a CSV file.

    Inline: a list of numbers (SISO), or a list of rows, one per lag, each the outputs x inputs
    entries of h_k in row-major order (MIMO; the section's ``outputs`` and ``inputs`` say the shape).
    """
    if isinstance(value, str):
        if not value.strip():
            raise PydanticCustomError("markov", "expected a list of Markov parameters or a CSV file name, got ''")
        return value
    if not isinstance(value, (list, tuple)):
        raise PydanticCustomError("markov", "expected a list of Markov parameters h_0, h_1, ... (numbers, h_0 first) "
                                  "or the name of a CSV file, got {value}", {"value": _shown(value)})
    if not value:
        raise PydanticCustomError("markov", "expected at least one Markov parameter, got an empty list")
    if len(value) > MAX_MARKOV:
        raise PydanticCustomError("markov", "expected at most {limit} Markov parameters (docs/spec.md, 'Size "
                                  "limits'), got {count}; keep the lags where the impulse response has not died "
                                  "out", {"limit": MAX_MARKOV, "count": len(value)})
    if isinstance(value[0], (list, tuple)):
        rows = tuple(_markov_row(row, index, len(value[0])) for index, row in enumerate(value))
        if not any(any(row) for row in rows):
            raise PydanticCustomError("markov", "expected at least one non-zero Markov parameter, got {count} rows of "
                                      "zeros (no input reaches the output)", {"count": len(rows)})
        return rows
    parameters = tuple(_markov_number(item, f"h_{index} (entry {index})") for index, item in enumerate(value))
    if not any(parameters):
        raise PydanticCustomError("markov", "expected at least one non-zero Markov parameter, got {count} zeros "
                                  "(no input reaches the output)", {"count": len(parameters)})
    return parameters


def _markov_number(item: Any, what: str) -> float:
    try:
        return _number(item)
    except PydanticCustomError:
        raise PydanticCustomError("markov", "expected a finite number for {what}, got {value}",
                                  {"what": what, "value": _shown(item)}) from None


def _markov_row(row: Any, index: int, width: int) -> tuple[float, ...]:
    if not isinstance(row, (list, tuple)) or not row:
        raise PydanticCustomError("markov", "expected every entry a row of numbers (h_{index}: its outputs x inputs "
                                  "entries, row-major) like the first, got {value}",
                                  {"index": index, "value": _shown(row)})
    if len(row) != width:
        raise PydanticCustomError("markov", "expected rows of equal length ({width} numbers, like h_0), got "
                                  "{count} in h_{index} (entry {index})",
                                  {"width": width, "count": len(row), "index": index})
    return tuple(_markov_number(item, f"h_{index}[{column}] (entry {index}, column {column})")
                 for column, item in enumerate(row))


#: Markov parameters inline or a CSV file (docs/spec.md, kind: markov).
MarkovParameters = Annotated[Union[tuple[float, ...], tuple[tuple[float, ...], ...], str], BeforeValidator(_markov),
                             WithJsonSchema({
    "description": "Markov parameters h_0, h_1, ... (numbers, h_0 first; SISO), one row of outputs x inputs "
                   "numbers per lag (row-major; MIMO), or a CSV file relative to the spec with one row per lag",
    "anyOf": [{"type": "array", "items": {"type": "number"}, "minItems": 1, "maxItems": MAX_MARKOV},
              {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 1},
               "minItems": 1, "maxItems": MAX_MARKOV},
              {"type": "string", "minLength": 1}]})]
Channels = Annotated[int, Field(ge=1), BeforeValidator(_integer)]


class MarkovModel(SpecModel):
    """Discrete impulse response h_0 .. h_{K-1} (Markov parameters), realised as an FIR state space."""

    kind: Literal["markov"]
    markov: MarkovParameters
    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
    #: Channels of a MIMO model (its rows or CSV columns hold outputs x inputs numbers, row-major).
    outputs: Channels = 1
    inputs: Channels = 1


LtiModel = Annotated[Union[TransferFunctionModel, StateSpaceModel], Field(discriminator="kind")]


def _text_or_number(value: Any) -> str:
    """An expression given as text, or a number standing for a constant."""
    if isinstance(value, str):
        return value
    return repr(_number(value))


def _expressions(value: Any) -> dict[str, str]:
    if not isinstance(value, dict) or not value:
        raise PydanticCustomError("expressions", "expected a mapping of names to expressions (text), "
                                  "one entry per state such as  x: \"v\"  and  v: \"-c*x + u\", got {value}", {"value": repr(value)})
    return {str(key): _text_or_number(item) for key, item in value.items()}


def _names_list(value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) for v in value):
        raise PydanticCustomError("names", "expected a list of names, e.g. [u], got {value}", {"value": repr(value)})
    return tuple(value)


Expressions = Annotated[dict[str, str], BeforeValidator(_expressions)]
Names = Annotated[tuple[str, ...], BeforeValidator(_names_list)]


class OdeModel(SpecModel):
    """Non-linear plant x' = f(x, u), y = h(x, u) (or x(k+1) = f(x, u)) from text expressions."""

    kind: Literal["ode"]
    states: Expressions
    inputs: Names
    outputs: Expressions
    parameters: Variables = {}
    initial_state: Variables = {}
    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
    domain: Domain | None = None
    integrator: Literal["rk4", "cvodes"] = "rk4"
    substeps: Annotated[int, Field(ge=1, le=1000), BeforeValidator(_integer)] = 4
    tolerance: Annotated[float, Field(gt=0, lt=1), BeforeValidator(_number)] = 1e-10


class StribeckSpec(SpecModel):
    """Stribeck friction of one joint (L.2): N m, N m s/rad, rad/s."""

    fbrk: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    fc: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    f: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    vst: Annotated[float, Field(gt=0), BeforeValidator(_number)] = 0.1
    vcoul: Annotated[float, Field(gt=0), BeforeValidator(_number)] = 0.01


class ManipulatorModel(SpecModel):
    """n-link planar arm with Stribeck joint friction (ILC-NOTES section 9); lists are per link."""

    kind: Literal["planar_manipulator"]
    masses: PerJoint
    lengths: PerJoint
    com: PerJoint | None = None
    inertia: PerJoint | None = None
    rotor_inertia: PerJoint | None = None
    friction: tuple[StribeckSpec, ...] | None = None
    gravity: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    #: Repetitive disturbance torque per joint, N m: expressions of t (one per joint).
    disturbance: Signals | None = None


#: A plant: LTI or non-linear (controllers and plant-set vertices stay LTI).
PlantModel = Annotated[Union[TransferFunctionModel, StateSpaceModel, MarkovModel, OdeModel, ManipulatorModel],
                       Field(discriminator="kind")]


class PdFeedbackSpec(SpecModel):
    """Robot PD feedback u_f = L z, z = e' + a e (L in N m s/rad, a in 1/s)."""

    kind: Literal["pd"]
    L: Gain
    a: Annotated[float, Field(gt=0), BeforeValidator(_number)]


Nonnegative = Annotated[float, Field(ge=0), BeforeValidator(_number)]


class PidFeedbackSpec(SpecModel):
    """A continuous PID controller, discretised at the plant's dt (optilc.models.pid).

    ``form: parallel``: K(s) = kp + ki/s + kd s/(tf s + 1) (keys kp, ki, kd, tf).
    ``form: series``: K(s) = kp (1 + 1/(ti s)) (1 + td s)/(1 + (td/n) s) (keys kp, ti, td, n).
    The keys of the other form are refused; the cross-key rules (a filter for the derivative,
    a non-zero gain) are checked when the controller is built, with their key paths.
    """

    kind: Literal["pid"]
    form: Literal["parallel", "series"] = "parallel"
    kp: Annotated[float, BeforeValidator(_number)] | None = None
    ki: Annotated[float, BeforeValidator(_number)] | None = None
    kd: Annotated[float, BeforeValidator(_number)] | None = None
    #: Derivative filter time constant, s (parallel form).
    tf: Nonnegative | None = None
    #: Integral time, s (series form; none: no integral action).
    ti: Positive | None = None
    #: Derivative time, s (series form).
    td: Nonnegative | None = None
    #: Derivative filter ratio: the filter time constant is td/n (series form).
    n: Positive | None = None
    method: Method = "zoh"


FeedbackModel = Annotated[Union[TransferFunctionModel, StateSpaceModel, PidFeedbackSpec, PdFeedbackSpec],
                          Field(discriminator="kind")]


# ---------------------------------------------------------------------------------------------
# Actuator and pre-filter
# ---------------------------------------------------------------------------------------------

class ActuatorSpec(SpecModel):
    """Saturation and rate limits of the plant input (one value for all inputs, or one each)."""

    lower: BoundValue | None = None
    upper: BoundValue | None = None
    rate: BoundValue | None = None


def _prefilter_gain(value: Any) -> float | str:
    if isinstance(value, str):
        if value.strip() == "auto":
            return "auto"
        raise PydanticCustomError("prefilter_gain", "expected 'auto' or a non-zero number, got {value}",
                                  {"value": repr(value)})
    number = _number(value)
    if number == 0:
        raise PydanticCustomError("prefilter_gain", "expected 'auto' or a non-zero number, got 0")
    return number


class PrefilterSpec(SpecModel):
    """Set-point pre-filter Q(s) = Ke (alpha s + 1) / (beta s + 1) of the pre-filter structure."""

    alpha: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    beta: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    gain: Annotated[Union[Literal["auto"], float], BeforeValidator(_prefilter_gain)] = "auto"
    method: Literal["zoh", "foh", "tustin", "bilinear", "backward_diff", "euler"] = "zoh"
