"""Spec sections of the loop: plants, feedback controllers, actuator and set-point pre-filter.

LTI plants (transfer function, state space), non-linear plants from text expressions (``ode``),
the planar manipulator with Stribeck friction, the robot PD feedback, the actuator limits and
the pre-filter Q(s) of the pre-filter structure.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BeforeValidator, Field
from pydantic_core import PydanticCustomError

from optilc.spec.fields import BoundValue, Gain, Matrix, PerJoint, Polynomial, Signals, SpecModel, _integer, _number
from optilc.spec.task import Variables

__all__ = [
    "ActuatorSpec", "ManipulatorModel", "OdeModel", "PdFeedbackSpec", "PrefilterSpec", "StateSpaceModel",
    "StribeckSpec", "TransferFunctionModel",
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
    A: Matrix
    B: Matrix
    C: Matrix
    D: Matrix | None = None
    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
    domain: Domain | None = None
    method: Method = "zoh"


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
PlantModel = Annotated[Union[TransferFunctionModel, StateSpaceModel, OdeModel, ManipulatorModel],
                       Field(discriminator="kind")]


class PdFeedbackSpec(SpecModel):
    """Robot PD feedback u_f = L z, z = e' + a e (L in N m s/rad, a in 1/s)."""

    kind: Literal["pd"]
    L: Gain
    a: Annotated[float, Field(gt=0), BeforeValidator(_number)]


FeedbackModel = Annotated[Union[TransferFunctionModel, StateSpaceModel, PdFeedbackSpec], Field(discriminator="kind")]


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
