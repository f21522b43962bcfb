"""Design specs: YAML text -> validated, frozen :class:`DesignSpec` (the schema is the truth).

The schema is written as pydantic models (frozen, unknown keys forbidden); :func:`load` turns
every validation problem into one :class:`~optilc.errors.SpecError` whose lines each name the
key path, what was expected and the value found, e.g.::

    plant.dt: expected a number > 0.0, got -1.0
    plant.nmu: unknown key; did you mean 'num'? (valid keys: kind, num, den, dt, domain, method)

Signals are text expressions of ``t`` and ``k`` checked by :mod:`optilc.expr` (never
``eval``), numbers, or CSV files relative to the spec. docs/spec.md documents every key.
"""

from __future__ import annotations

import difflib
import hashlib
import keyword
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from optilc.errors import SpecError
from optilc.spec import expressions as expr
from optilc.spec.expressions import from_roots

__all__ = [
    "ActuatorSpec", "AilcBaselineSpec", "AilcSpec", "BSplineRegressor", "BoundsSpec", "ConstantRegressor",
    "ConstrainedSpec", "ConstraintSpec", "CsvSignal", "DelayStudySpec", "DesignSpec", "DisturbanceSpec",
    "ExponentialRegressor", "ExpressionRegressor", "FilterRegressorSpec", "FirSpec", "FourierRegressor",
    "GaussianRegressor", "GeneralisationSpec", "IdentificationSpec", "InputRange", "IntervalSet", "LiftedSpec",
    "ManipulatorModel", "MultiplicativeSet", "NewtonSpec", "NoiseSpec", "NormOptimalSpec", "OdeModel",
    "PTypeSpec", "ParameterisedSpec", "PdFeedbackSpec", "PdIlcSpec", "PolynomialRegressor",
    "PowerExponentialRegressor", "PrefilterSpec", "PreviousFeedbackSpec", "PublishedSpec", "QFilterOptions",
    "QFilterSpec", "RangeSpec", "ReferenceRegressor", "RobotTaskSpec", "RobustEtaSpec", "SpecModel",
    "StateSpaceModel", "StribeckSpec", "TargetDesignSpec", "TargetSpec_", "TaskSpec", "TransferFunctionModel",
    "VerifySpec", "VertexSet", "load", "loads"
]


# ---------------------------------------------------------------------------------------------
# Shared value types
# ---------------------------------------------------------------------------------------------

def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PydanticCustomError("number", "expected a number")
    if not np.isfinite(value):
        raise PydanticCustomError("number", "expected a finite number")
    return float(value)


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
Polynomial = Annotated[tuple[Union[float, str], ...], BeforeValidator(_polynomial)]
Matrix = Annotated[tuple[tuple[float, ...], ...], BeforeValidator(_matrix)]
Gain = Annotated[Union[float, tuple[tuple[float, ...], ...]], BeforeValidator(_gain)]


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
    skip_header: Integer = 0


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
]
#: One signal, or one per channel (a list) for MIMO loops.
Signals = Annotated[
    Union[Annotated[Signal, Tag("signal")], Annotated[tuple[Signal, ...], Tag("signal_list")]],
    Discriminator(lambda value: "signal_list" if isinstance(value, list) else "signal"),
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


def _per_joint_numbers(value: Any) -> tuple[float, ...]:
    return _number_list(value)


PerJoint = Annotated[tuple[float, ...], BeforeValidator(_per_joint_numbers)]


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


# ---------------------------------------------------------------------------------------------
# Task, learning, verification
# ---------------------------------------------------------------------------------------------

class DisturbanceSpec(SpecModel):
    """Repetitive disturbances (the same in every trial)."""

    output: Signals | None = None
    input: Signals | None = None


def _variables(value: Any) -> dict[str, float]:
    if not isinstance(value, dict):
        raise PydanticCustomError("variables", "expected a mapping of variable names to numbers, such as  mass: 1.0")
    out = {}
    for name, number in value.items():
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name) or name in ("t", "k") \
                or name in expr.FUNCTIONS or name in expr.CONSTANTS:
            raise PydanticCustomError("variables", "expected a variable name (letters, digits, _; not t, k, a "
                                      "Python keyword or a function or constant name), got {name}",
                                      {"name": repr(name)})
        out[name] = _number(number)
    return out


Variables = Annotated[dict[str, float], BeforeValidator(_variables)]


class TaskSpec(SpecModel):
    samples: Annotated[int, Field(ge=2), BeforeValidator(_integer)]
    reference: Signals
    disturbance: DisturbanceSpec = DisturbanceSpec()
    #: Measured task variables (a payload mass, ...): usable in plant coefficients, user
    #: regressors and ``scale_by`` of parameterised feed-forward.
    variables: Variables = {}


Delay = Annotated[int, Field(ge=0), BeforeValidator(_integer)] | None


def _nonzero_gain(value: Any):
    gain = _gain(value)
    if not np.any(np.asarray(gain)):
        raise PydanticCustomError("gain", "expected a non-zero learning gain")
    return gain


class PTypeSpec(SpecModel):
    law: Literal["p_type"]
    eta: Annotated[Union[float, tuple[tuple[float, ...], ...]], BeforeValidator(_nonzero_gain)]
    delay: Delay = None


class PreviousFeedbackSpec(SpecModel):
    law: Literal["previous_feedback"]
    gain: Number = 1.0
    shift: Delay = None
    delay: Delay = None


class QFilterOptions(SpecModel):
    cutoff: Annotated[float, Field(gt=0, lt=1), BeforeValidator(_number)]
    order: Annotated[int, Field(ge=1, le=10), BeforeValidator(_integer)] = 2


class QFilterSpec(SpecModel):
    law: Literal["q_filter"]
    q_filter: QFilterOptions
    gp: Gain
    gd: Gain = 0.0
    delay: Delay = None


class LiftedSpec(SpecModel):
    """A lifted learning matrix: given (``A``) or synthesised by an SDP (``structure``)."""

    law: Literal["lifted"]
    A: Matrix | CsvSignal | None = None
    structure: Literal["full", "causal", "banded", "toeplitz"] | None = None
    bandwidth: Annotated[int, Field(ge=0), BeforeValidator(_integer)] | None = None
    noise_weight: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    delay: Delay = None

    @model_validator(mode="after")
    def _one_source(self):
        if (self.A is None) == (self.structure is None):
            raise PydanticCustomError("lifted", "expected exactly one of A (a given matrix) or structure "
                                      "(synthesise A: full, causal, banded or toeplitz)")
        if self.structure in ("banded", "toeplitz") and self.bandwidth is None:
            raise PydanticCustomError("lifted", "structure {structure} needs a bandwidth",
                                      {"structure": self.structure})
        return self


class RobustEtaSpec(SpecModel):
    """Per-sample MIMO gain minimising the robust rate over the plant set (LMI / SDP)."""

    law: Literal["robust_eta"]
    objective: Literal["spectral_radius", "singular_value"] = "spectral_radius"
    delay: Delay = None


class TargetDesignSpec(SpecModel):
    structure: Literal["scalar", "diagonal", "symmetric"] = "scalar"
    noise_weight: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0


class TargetSpec_(SpecModel):
    """eta = hhat^-1 (I - F) for target per-sample iteration dynamics F (5.22)-(5.24)."""

    law: Literal["target"]
    F: Gain | None = None
    design: TargetDesignSpec | None = None
    delay: Delay = None

    @model_validator(mode="after")
    def _one_source(self):
        if (self.F is None) == (self.design is None):
            raise PydanticCustomError("target", "expected exactly one of F (the target dynamics) or design "
                                      "(choose F trading robust rate against noise)")
        return self


class FirSpec(SpecModel):
    """Non-causal FIR learning filter designed on a frequency grid (SOCP): long trials."""

    law: Literal["fir"]
    taps_before: Annotated[int, Field(ge=0, le=500), BeforeValidator(_integer)]
    taps_after: Annotated[int, Field(ge=0, le=500), BeforeValidator(_integer)]
    frequencies: Annotated[int, Field(ge=16, le=20000), BeforeValidator(_integer)] = 512
    q_filter: QFilterOptions | None = None
    delay: Delay = None


class NormOptimalSpec(SpecModel):
    """u_{k+1} minimising ||e_{k+1}||_Qe^2 + ||u_{k+1} - u_k||_S^2 + ||u_{k+1}||_R^2."""

    law: Literal["norm_optimal"]
    qe: Positive = 1.0
    s: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    r: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    delay: Delay = None


class InputRange(SpecModel):
    lower: Number | None = None
    upper: Number | None = None


class ConstraintSpec(SpecModel):
    u_ff: InputRange | None = None
    rate: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
    total: InputRange | None = None


class ConstrainedSpec(SpecModel):
    """Norm-optimal update as a QP with bounds on u_ff, its rate and the total input (OSQP)."""

    law: Literal["constrained"]
    qe: Positive = 1.0
    s: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    r: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    bounds: ConstraintSpec
    delay: Delay = None


TargetSpec = Annotated[Union[PTypeSpec, PreviousFeedbackSpec, QFilterSpec, LiftedSpec, RobustEtaSpec,
                             TargetSpec_, FirSpec, NormOptimalSpec],
                       Field(discriminator="law")]


# ---------------------------------------------------------------------------------------------
# Parameterised feed-forward (basis regressors)
# ---------------------------------------------------------------------------------------------

Positive = Annotated[float, Field(gt=0), BeforeValidator(_number)]
NumberTuple = Annotated[tuple[float, ...], BeforeValidator(_number_list)]


class _Regressor(SpecModel):
    scale_by: str | None = None


class ConstantRegressor(_Regressor):
    kind: Literal["constant"]


class PolynomialRegressor(_Regressor):
    kind: Literal["polynomial"]
    degree: Annotated[int, Field(ge=1, le=20), BeforeValidator(_integer)]
    include_constant: Boolean = False


class ExponentialRegressor(_Regressor):
    kind: Literal["exponential"]
    rate: Number


class PowerExponentialRegressor(_Regressor):
    kind: Literal["power_exponential"]
    power: Annotated[int, Field(ge=1, le=20), BeforeValidator(_integer)]
    rate: Number


class GaussianRegressor(_Regressor):
    kind: Literal["gaussian"]
    centres: NumberTuple
    width: Positive


class BSplineRegressor(_Regressor):
    kind: Literal["bspline"]
    knots: NumberTuple
    degree: Annotated[int, Field(ge=1, le=5), BeforeValidator(_integer)] = 3


class FourierRegressor(_Regressor):
    kind: Literal["fourier"]
    frequencies: NumberTuple


class ReferenceRegressor(_Regressor):
    kind: Literal["reference"]
    derivative: Annotated[int, Field(ge=0, le=3), BeforeValidator(_integer)] = 0


class ExpressionRegressor(_Regressor):
    kind: Literal["expression"]
    expression: str


class FilterRegressorSpec(_Regressor):
    kind: Literal["filter"]
    poles: tuple[Union[float, str], ...]
    numerator_order: Annotated[int, Field(ge=0), BeforeValidator(_integer)]


RegressorSpec = Annotated[
    Union[ConstantRegressor, PolynomialRegressor, ExponentialRegressor, PowerExponentialRegressor,
          GaussianRegressor, BSplineRegressor, FourierRegressor, ReferenceRegressor, ExpressionRegressor,
          FilterRegressorSpec],
    Field(discriminator="kind")]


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


class RangeSpec(SpecModel):
    lower: BoundValue | None = None
    upper: BoundValue | None = None


class BoundsSpec(SpecModel):
    theta: RangeSpec | None = None
    u: RangeSpec | None = None
    rate: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None


#: Laws a parameterised feed-forward can fit to (fixed gains, built without synthesis).
FitTargetSpec = Annotated[Union[PTypeSpec, PreviousFeedbackSpec, QFilterSpec, LiftedSpec], Field(discriminator="law")]


class ParameterisedSpec(SpecModel):
    law: Literal["parameterised"]
    target: FitTargetSpec
    basis: Annotated[tuple[RegressorSpec, ...], Field(min_length=1)]
    bounds: BoundsSpec | None = None
    regularisation: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0


class PdIlcSpec(SpecModel):
    """PD-type ILC of a robot, u_l <- Q(u_l + beta L z) ([LSWT], ILC-NOTES section 9)."""

    law: Literal["pd_ilc"]
    beta: Annotated[float, Field(gt=0, le=1), BeforeValidator(_number)] = 1.0
    q_filter: QFilterOptions | None = None


def _gamma(value: Any):
    return _bound_value(value)


class AilcSpec(SpecModel):
    """Proposed adaptive ILC of [LSWT]: known M, C; friction adapted with theta_hat' = Gamma Y' z."""

    law: Literal["ailc"]
    beta: Annotated[float, Field(gt=0, le=1), BeforeValidator(_number)] = 1.0
    gamma: Annotated[Union[float, tuple[float, ...]], BeforeValidator(_gamma)] = 1.0
    theta0: PerJoint | None = None
    q_filter: QFilterOptions | None = None


class AilcBaselineSpec(SpecModel):
    """Baseline adaptive ILC of Choi and Lee (2000), [LSWT] appendix."""

    law: Literal["ailc_baseline"]
    beta: Annotated[float, Field(gt=0, le=1), BeforeValidator(_number)] = 1.0
    gamma: Annotated[Union[float, tuple[float, ...]], BeforeValidator(_gamma)] = 1.0
    theta0: PerJoint | None = None
    q_filter: QFilterOptions | None = None


#: Laws of the robot experiment (planar_manipulator plants only).
ROBOT_LAWS = ("pd_ilc", "ailc", "ailc_baseline")


class NewtonSpec(SpecModel):
    """Newton / Gauss-Newton ILC with the exact model Jacobian (ILC-NOTES section 7)."""

    law: Literal["newton"]
    beta: Annotated[float, Field(gt=0, le=1), BeforeValidator(_number)] = 1.0
    method: Literal["newton", "gauss_newton"] = "newton"
    regularisation: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    tolerance: Annotated[float, Field(gt=0, lt=1), BeforeValidator(_number)] = 1e-10
    max_iterations: Annotated[int, Field(ge=1, le=100_000), BeforeValidator(_integer)] = 200
    delay: Delay = None


LearningSpec = Annotated[Union[PTypeSpec, PreviousFeedbackSpec, QFilterSpec, LiftedSpec, RobustEtaSpec,
                               TargetSpec_, FirSpec, NormOptimalSpec, ConstrainedSpec, ParameterisedSpec,
                               NewtonSpec, PdIlcSpec, AilcSpec, AilcBaselineSpec],
                         Field(discriminator="law")]


# ---------------------------------------------------------------------------------------------
# Plant sets
# ---------------------------------------------------------------------------------------------

class VertexSet(SpecModel):
    """The plant set is the convex hull of a list of vertex plants (the design plant apart)."""

    kind: Literal["vertices"]
    plants: Annotated[tuple[LtiModel, ...], Field(min_length=1)]
    samples: Annotated[int, Field(ge=0, le=200), BeforeValidator(_integer)] = 10
    seed: Annotated[int, Field(ge=0), BeforeValidator(_integer)] = 0


def _intervals(value: Any) -> dict[str, tuple[float, float]]:
    if not isinstance(value, dict) or not value:
        raise PydanticCustomError("intervals", "expected a mapping of task variables to [low, high]")
    out = {}
    for name, pair in value.items():
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise PydanticCustomError("intervals", "expected [low, high] for {name}", {"name": name})
        low, high = _number(pair[0]), _number(pair[1])
        if not low <= high:
            raise PydanticCustomError("intervals", "expected low <= high for {name}, got [{low}, {high}]",
                                      {"name": name, "low": low, "high": high})
        out[str(name)] = (low, high)
    return out


class IntervalSet(SpecModel):
    """Interval parameters (task variables in plant coefficients), gridded for the certificate."""

    kind: Literal["interval"]
    parameters: Annotated[dict[str, tuple[float, float]], BeforeValidator(_intervals)]
    grid: Annotated[int, Field(ge=2, le=20), BeforeValidator(_integer)] = 3
    samples: Annotated[int, Field(ge=0, le=200), BeforeValidator(_integer)] = 10
    seed: Annotated[int, Field(ge=0), BeforeValidator(_integer)] = 0


class MultiplicativeSet(SpecModel):
    """h_m = (I + Delta) hhat_m with ||Delta||_2 <= sigma_m (output multiplicative, (5.23))."""

    kind: Literal["multiplicative"]
    sigma_m: Annotated[float, Field(ge=0, lt=1), BeforeValidator(_number)]
    samples: Annotated[int, Field(ge=0, le=200), BeforeValidator(_integer)] = 10
    seed: Annotated[int, Field(ge=0), BeforeValidator(_integer)] = 0


UncertaintySpec = Annotated[Union[VertexSet, IntervalSet, MultiplicativeSet], Field(discriminator="kind")]


class NoiseSpec(SpecModel):
    output_std: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    seed: Annotated[int, Field(ge=0), BeforeValidator(_integer)] = 0
    #: Monte Carlo batch: this many further seeded runs, compared with the predicted covariance.
    runs: Annotated[int, Field(ge=0, le=1000), BeforeValidator(_integer)] = 0
    #: Non-repetitive (trial-varying) disturbances, new every trial, drawn after the noise.
    output_disturbance_std: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    input_disturbance_std: Annotated[float, Field(ge=0), BeforeValidator(_number)] = 0.0
    #: Colour of those disturbances: first-order (AR(1)) pole, 0 for white.
    disturbance_pole: Annotated[float, Field(ge=0, lt=1), BeforeValidator(_number)] = 0.0


def _nonzero_number(value: Any) -> float:
    number = _number(value)
    if number == 0:
        raise PydanticCustomError("number", "expected a non-zero number")
    return number


def _delay_list(value: Any) -> tuple[int, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise PydanticCustomError("delay_list", "expected a non-empty list of non-negative integers")
    out = []
    for item in value:
        if isinstance(item, bool) or not isinstance(item, int) or item < 0:
            raise PydanticCustomError("delay_list", "expected a non-empty list of non-negative integers")
        if item in out:
            raise PydanticCustomError("delay_list", "expected distinct delays")
        out.append(item)
    return tuple(out)


def _gain_range(value: Any) -> tuple[float, float]:
    values = _number_list(value)
    if len(values) != 2 or not values[0] < values[1]:
        raise PydanticCustomError("gain_range", "expected [low, high] with low < high")
    return values


class DelayStudySpec(SpecModel):
    """Gain sweeps of the P-type law for several assumed delays (ILC-NOTES section 2)."""

    delays: Annotated[tuple[int, ...], BeforeValidator(_delay_list)]
    gains: Annotated[int, Field(ge=2, le=2001), BeforeValidator(_integer)] = 121
    gain_range: Annotated[tuple[float, float], BeforeValidator(_gain_range)] | None = None
    spacing: Literal["linear", "log"] = "linear"
    eta: Annotated[float, BeforeValidator(_nonzero_number)] | None = None
    trials: Annotated[int, Field(ge=0, le=100), BeforeValidator(_integer)] = 5


class IdentificationSpec(SpecModel):
    """Delay and Markov parameters estimated from one recorded, excited trial."""

    noise_std: Annotated[float, Field(ge=0), BeforeValidator(_number)] | None = None
    parameters: Annotated[int, Field(ge=1, le=500), BeforeValidator(_integer)] = 20
    seed: Annotated[int, Field(ge=0), BeforeValidator(_integer)] = 0
    excitation: Annotated[float, Field(gt=0), BeforeValidator(_number)] = 1.0
    confidence: Annotated[float, Field(gt=0, lt=1), BeforeValidator(_number)] = 0.99


class GeneralisationSpec(SpecModel):
    """Apply the learned feed-forward, without learning, to other tasks."""

    scales: NumberTuple | None = None
    variables: Variables | None = None


class PublishedSpec(SpecModel):
    """A published result to show beside the simulated one (e.g. a book's final error)."""

    source: str
    final_error: Number
    measure: str = "not stated"
    note: str = ""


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


class VerifySpec(SpecModel):
    trials: Annotated[int, Field(ge=0, le=100_000), BeforeValidator(_integer)] = 20
    actual: PlantModel | None = None
    noise: NoiseSpec = NoiseSpec()
    generalisation: GeneralisationSpec | None = None
    published: PublishedSpec | None = None
    delay_study: DelayStudySpec | None = None
    identification: IdentificationSpec | None = None


class RobotTaskSpec(SpecModel):
    """A robot motion: minimum-jerk moves between waypoints (rad) with dwell times (s)."""

    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] = 0.001
    waypoints: Matrix
    move_times: Annotated[tuple[float, ...], BeforeValidator(_number_list)]
    dwell_times: BoundValue = 0.0
    #: Integration of the arm: RK4 steps per sample (checked by step halving).
    substeps: Annotated[int, Field(ge=1, le=1000), BeforeValidator(_integer)] = 1
    integrator: Literal["rk4"] = "rk4"


def _task_kind(value: Any) -> str:
    return "robot_task" if isinstance(value, dict) and "waypoints" in value else "signal_task"


#: A task: reference signals over samples, or a robot motion (given by its waypoints).
AnyTask = Annotated[Union[Annotated[TaskSpec, Tag("signal_task")], Annotated[RobotTaskSpec, Tag("robot_task")]],
                    Discriminator(_task_kind)]


class PdFeedbackSpec(SpecModel):
    """Robot PD feedback u_f = L z, z = e' + a e (L in N m s/rad, a in 1/s)."""

    kind: Literal["pd"]
    L: Gain
    a: Annotated[float, Field(gt=0), BeforeValidator(_number)]


FeedbackModel = Annotated[Union[TransferFunctionModel, StateSpaceModel, PdFeedbackSpec], Field(discriminator="kind")]


class DesignSpec(SpecModel):
    """A whole design: what to track, in which loop, with which law, verified how."""

    name: Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
    description: str = ""
    plant: PlantModel
    feedback: FeedbackModel | None = None
    actuator: ActuatorSpec | None = None
    structure: Literal["feedforward", "prefilter"] = "feedforward"
    #: Only with structure prefilter (default there: a pure gain Ke = 1 / (1 - e_p)).
    prefilter: PrefilterSpec | None = None
    task: AnyTask
    learning: LearningSpec
    #: Comparison mode: further learning sections run on the same plant and task.
    compare: tuple[LearningSpec, ...] | None = None
    uncertainty: UncertaintySpec | None = None
    verify: VerifySpec = VerifySpec()

    # Provenance, filled by load(): not spec keys.
    source_path: str = Field(default="<string>", exclude=True)
    sha256: str = Field(default="", exclude=True)

    @property
    def dt(self) -> float:
        """Sample time of the loop in seconds: the plant's dt (a robot motion's ``task.dt``)."""
        if self.plant.kind == "planar_manipulator":
            return float(self.task.dt)
        return float(self.plant.dt)

    @property
    def base_dir(self) -> Path:
        """Directory relative to which CSV paths are read."""
        return Path(self.source_path).parent if self.source_path != "<string>" else Path.cwd()


_PROVENANCE = {"source_path", "sha256"}
#: Custom error kinds whose message already shows the offending value.
_SELF_CONTAINED = {"expression", "variables", "intervals", "lifted", "target", "prefilter_gain", "expressions", "names"}


def _tag_models() -> dict[str, type[SpecModel]]:
    """Discriminator value -> section model (``transfer_function`` -> TransferFunctionModel)."""
    tags = {}
    for model in (TransferFunctionModel, StateSpaceModel, OdeModel, PTypeSpec, PreviousFeedbackSpec, QFilterSpec,
                  LiftedSpec, ParameterisedSpec, RobustEtaSpec, TargetSpec_, FirSpec, NormOptimalSpec,
                  ConstrainedSpec, NewtonSpec, VertexSet, IntervalSet, MultiplicativeSet, ManipulatorModel, PdFeedbackSpec,
                  PdIlcSpec, AilcSpec, AilcBaselineSpec):
        key = "kind" if "kind" in model.model_fields else "law"
        (value,) = model.model_fields[key].annotation.__args__
        tags[value] = model
    return tags


#: Discriminator values and the sections they select; pydantic puts the tag into error
#: locations right after the key holding the union.
_TAG_MODELS = _tag_models()
_TAG_MODELS.update({"signal_task": TaskSpec, "robot_task": RobotTaskSpec})
_REGRESSOR_TAGS = {model.model_fields["kind"].annotation.__args__[0]: model
                   for model in _Regressor.__subclasses__()}
_TAGS = set(_TAG_MODELS) | set(_REGRESSOR_TAGS) | {"signal", "signal_list", "number", "expression", "csv"}
#: Keys holding a discriminated union, with the discriminator key and its valid values.
_UNION_KEYS = {
    "plant": ("kind", ["transfer_function", "state_space", "ode", "planar_manipulator"]),
    "feedback": ("kind", ["transfer_function", "state_space", "pd"]),
    "actual": ("kind", ["transfer_function", "state_space", "ode"]),
    "learning": ("law", ["p_type", "previous_feedback", "q_filter", "lifted", "robust_eta", "target", "fir",
                         "norm_optimal", "constrained", "parameterised", "newton", "pd_ilc", "ailc",
                         "ailc_baseline"]),
    "target": ("law", ["p_type", "previous_feedback", "q_filter", "lifted"]),
    "uncertainty": ("kind", ["vertices", "interval", "multiplicative"]),
}
_SIGNAL_KEYS = {"reference", "output", "input"}
#: Keys whose value is one nested section model.
_SECTION_MODELS = {"task": TaskSpec, "friction": StribeckSpec, "disturbance": DisturbanceSpec, "verify": VerifySpec,
                   "noise": NoiseSpec, "q_filter": QFilterOptions, "bounds": BoundsSpec, "theta": RangeSpec,
                   "u": RangeSpec, "generalisation": GeneralisationSpec, "published": PublishedSpec,
                   "design": TargetDesignSpec, "u_ff": InputRange, "total": InputRange,
                   "delay_study": DelayStudySpec, "identification": IdentificationSpec,
                   "actuator": ActuatorSpec, "prefilter": PrefilterSpec}


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------

def load(path: str | Path) -> DesignSpec:
    """Read and validate a YAML design spec.

    Raises
    ------
    SpecError
        Unreadable file, invalid YAML, or any schema violation (every problem listed).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise SpecError(f"no such spec file: {path}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise SpecError(f"cannot read spec file {path}: {error}") from None
    return loads(text, source_path=str(path), sha256=hashlib.sha256(raw).hexdigest())


def loads(text: str, *, source_path: str = "<string>", sha256: str | None = None) -> DesignSpec:
    """Validate a spec given as YAML text.

    Parameters
    ----------
    text : str
        The YAML document.
    source_path : str
        Where it came from; relative CSV paths are read from its directory.
    sha256 : str, optional
        Hash to record (default: SHA-256 of ``text`` encoded as UTF-8; :func:`load` passes
        the hash of the file's bytes).
    """
    data = _parse_yaml(text, source_path)
    if not isinstance(data, dict):
        raise SpecError(f"{source_path}: expected a mapping of top-level keys (name, plant, task, "
                        f"learning, ...), got {type(data).__name__}")
    for key in _PROVENANCE & set(data):
        raise SpecError(f"unknown key {key!r}", path=key)
    sha256 = sha256 or hashlib.sha256(text.encode("utf-8")).hexdigest()
    try:
        spec = DesignSpec.model_validate({**data, "source_path": source_path, "sha256": sha256})
    except ValidationError as error:
        raise SpecError(_format_errors(error)) from None
    _check_semantics(spec)
    return spec


class _UniqueKeyLoader:
    """Build a yaml SafeLoader subclass that rejects duplicate keys (pyyaml keeps the last)."""

    @staticmethod
    def make():
        import yaml

        class Loader(yaml.SafeLoader):
            pass

        def construct_mapping(loader, node, deep=False):
            seen = {}
            for key_node, _ in node.value:
                key = loader.construct_object(key_node, deep=deep)
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first at line {seen[key] + 1})",
                        key_node.start_mark)
                seen[key] = key_node.start_mark.line
            return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

        Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
        return Loader


def _parse_yaml(text: str, source_path: str):
    import yaml

    try:
        return yaml.load(text, Loader=_UniqueKeyLoader.make())  # noqa: S506 (SafeLoader subclass)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or str(error)
        raise SpecError(f"{source_path}: invalid YAML{where}: {problem}") from None


def _format_errors(error: ValidationError) -> str:
    lines = [_format_one(item) for item in error.errors(include_url=False)]
    unique = list(dict.fromkeys(lines))
    if len(unique) == 1:
        return unique[0]
    return f"{len(unique)} problems in the spec:\n" + "\n".join(f"  {line}" for line in unique)


def _is_tag(loc: tuple, index: int) -> bool:
    """True when ``loc[index]`` is a union tag pydantic inserted, not a key of the spec."""
    item = loc[index]
    if not isinstance(item, str) or index == 0:
        return False
    previous = loc[index - 1]
    if item in _TAGS and (previous in _UNION_KEYS or previous in _SIGNAL_KEYS or isinstance(previous, int)
                          or previous in ("signal", "signal_list")):
        return True
    if item in _REGRESSOR_TAGS and isinstance(previous, int):
        return True
    if previous == "task" and item in ("signal_task", "robot_task"):
        return True
    # Members of plain unions (a signal's float | Expression | CsvSignal) and pydantic's helpers.
    return item.startswith(("function-", "is-instance[")) or item in ("float", "CsvSignal") or "[" in item


def _location(loc: tuple) -> str:
    parts = []
    for index, item in enumerate(loc):
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif not _is_tag(loc, index):
            parts.append(("." if parts else "") + item)
    return "".join(parts) or "<top level>"


def _section_model(loc: tuple) -> type[SpecModel] | None:
    """The section model that holds the last key of ``loc`` (for unknown-key suggestions)."""
    if len(loc) == 1:
        return DesignSpec
    parent = loc[-2]
    if isinstance(parent, str) and _is_tag(loc, len(loc) - 2):
        return CsvSignal if parent == "csv" else _TAG_MODELS.get(parent) or _REGRESSOR_TAGS.get(parent)
    return _SECTION_MODELS.get(parent) if isinstance(parent, str) else None


def _format_one(item: dict) -> str:
    kind, ctx, value = item["type"], item.get("ctx", {}), item.get("input")
    loc = item["loc"]
    path = _location(loc)
    if kind == "missing":
        return f"{path}: required key is missing"
    if kind in ("union_tag_not_found", "union_tag_invalid"):
        key, valid = _UNION_KEYS.get(loc[-1], ("kind", sorted(_REGRESSOR_TAGS) if isinstance(loc[-1], int) else []))
        if len(loc) >= 2 and loc[-2] == "compare":  # compare: a list of learning sections
            key, valid = _UNION_KEYS["learning"]
        got = ctx.get("tag")
        close = difflib.get_close_matches(str(got), valid, n=1) if got is not None else []
        hint = f"; did you mean {close[0]!r}?" if close else ""
        found = f"got {got!r}" if got is not None else "got none"
        return f"{path}.{key}: expected one of {', '.join(map(repr, valid))}, {found}{hint}"
    if kind == "extra_forbidden":
        model = _section_model(loc)
        valid = model.spec_keys() if model is not None else []
        close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        listing = f" (valid keys: {', '.join(valid)})" if valid else ""
        return f"{path}: unknown key{hint}{listing}"
    if kind in _SELF_CONTAINED:
        return f"{path}: {item['msg']}"
    return f"{path}: {_expected(kind, ctx, item['msg'])}, got {_shown(value)}"


def _expected(kind: str, ctx: dict, message: str) -> str:
    table = {
        "greater_than": "expected a number > {gt}",
        "greater_than_equal": "expected a number >= {ge}",
        "less_than": "expected a number < {lt}",
        "less_than_equal": "expected a number <= {le}",
        "literal_error": "expected one of {expected}",
        "string_type": "expected text",
        "string_too_short": "expected at least {min_length} character(s)",
        "string_too_long": "expected at most {max_length} characters",
        "string_pattern_mismatch": "expected a name of letters, digits, '_', '.', '-'",
        "list_type": "expected a list",
        "tuple_type": "expected a list",
        "model_type": "expected a mapping of keys to values",
        "dict_type": "expected a mapping of keys to values",
    }
    if kind in table:
        return table[kind].format(**ctx)
    return message[0].lower() + message[1:] if message else kind


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _check_distinct_laws(laws) -> None:
    """Comparison schemes are keyed by law name: each law may appear once."""
    names = [law.law for _, law in laws]
    for index, name in enumerate(names[1:]):
        if name in names[:index + 1]:
            raise SpecError(f"expected each law once in learning and compare, got {name!r} twice",
                            path=f"compare[{index}].law")


def _check_semantics(spec: DesignSpec) -> None:
    """Checks across keys that the schema cannot express (each names its key path)."""
    if _check_robot(spec):
        return
    if spec.plant.dt is None:
        raise SpecError("expected the sample time of the loop in seconds (e.g. dt: 1.5), got none",
                        path="plant.dt")
    if spec.feedback is not None and spec.feedback.dt is not None and abs(spec.feedback.dt - spec.dt) > 1e-12:
        raise SpecError(f"expected the plant's sample time {spec.dt:g} s or none, got {spec.feedback.dt:g}",
                        path="feedback.dt")
    actual = spec.verify.actual
    if actual is not None and actual.dt is not None and abs(actual.dt - spec.dt) > 1e-12:
        raise SpecError(f"expected the plant's sample time {spec.dt:g} s or none, got {actual.dt:g}",
                        path="verify.actual.dt")
    if spec.plant.kind == "ode" and spec.uncertainty is not None:
        raise SpecError("plant sets (uncertainty) are sets of LTI plants around an LTI design model; the plant is "
                        "kind ode: verify on a mismatched non-linear plant with verify.actual instead",
                        path="uncertainty")
    _check_prefilter(spec)
    if spec.verify.generalisation is not None and spec.learning.law != "parameterised":
        raise SpecError("a generalisation study applies learned parameters to other tasks: it needs "
                        f"learning.law: parameterised, got {spec.learning.law!r}", path="verify.generalisation")
    if spec.learning.law == "parameterised" and spec.learning.target.law == "lifted" \
            and spec.learning.target.structure is not None:
        raise SpecError("a parameterised law fits to a given lifted matrix A, not a synthesised one",
                        path="learning.target.structure")
    if spec.learning.law == "target" and spec.uncertainty is not None and spec.uncertainty.kind != "multiplicative":
        raise SpecError(f"the target law's bound (5.24) is for an output-multiplicative set: expected uncertainty "
                        f"kind multiplicative (sigma_m), got {spec.uncertainty.kind!r}", path="uncertainty.kind")
    if spec.verify.noise.runs > 0 and spec.learning.law == "parameterised":
        raise SpecError("the noise study's covariance prediction is for per-sample laws; the parameterised law's "
                        "is not implemented yet", path="verify.noise.runs")
    study = spec.verify.generalisation
    if study is not None and study.variables:
        unknown = sorted(set(study.variables) - set(spec.task.variables))
        if unknown:
            raise SpecError(f"expected variables declared in task.variables "
                            f"({', '.join(spec.task.variables) or 'none'}), got {', '.join(unknown)}",
                            path="verify.generalisation.variables")
    delay = getattr(spec.learning, "delay", None)
    if delay is not None and delay >= spec.task.samples:
        raise SpecError(f"expected a delay shorter than task.samples = {spec.task.samples}, got {delay}",
                        path="learning.delay")
    _check_verify_studies(spec)


def _check_verify_studies(spec: DesignSpec) -> None:
    """verify.delay_study / verify.identification against the task (issue 4, items 4-5)."""
    studies = spec.verify.delay_study
    if studies is not None:
        for index, assumed in enumerate(studies.delays):
            if assumed >= spec.task.samples:
                raise SpecError(f"expected a delay shorter than task.samples = {spec.task.samples}, got {assumed}",
                                path=f"verify.delay_study.delays[{index}]")
        law = spec.learning
        if studies.eta is None and not (law.law == "p_type" and isinstance(law.eta, float)):
            raise SpecError(f"expected a gain for the simulated trials: the law ({law.law}) has no scalar eta to "
                            "take", path="verify.delay_study.eta")
        if studies.spacing == "log" and studies.gain_range is not None and studies.gain_range[0] <= 0:
            raise SpecError(f"a log-spaced sweep needs 0 < low, got {studies.gain_range[0]:g}",
                            path="verify.delay_study.gain_range")
    identification = spec.verify.identification
    if identification is not None and identification.parameters >= spec.task.samples:
        raise SpecError(f"expected fewer Markov parameters than task.samples = {spec.task.samples}, got "
                        f"{identification.parameters}", path="verify.identification.parameters")


def _check_prefilter(spec: DesignSpec) -> None:
    """The pre-filter structure's cross-key rules (ILC-NOTES section 6)."""
    if spec.structure != "prefilter":
        if spec.prefilter is not None:
            raise SpecError("a prefilter section is used only in the pre-filter structure: expected structure: "
                            f"prefilter, got {spec.structure!r}", path="prefilter")
        return
    if spec.feedback is None:
        raise SpecError("the pre-filter structure learns the set-point of a feedback loop: it needs a feedback "
                        "controller K (the plant input is K applied to the loop error), got none", path="feedback")
    q = spec.prefilter
    if q is not None and q.alpha > 0 and q.beta == 0:
        raise SpecError(f"Q(s) = Ke (alpha s + 1) / (beta s + 1) with alpha = {q.alpha:g} and beta = 0 is improper "
                        "(a pure derivative); expected beta > 0", path="prefilter.beta")
    law = spec.learning.law
    target = getattr(spec.learning, "target", None)
    if law in ("previous_feedback", "constrained") or getattr(target, "law", None) == "previous_feedback":
        raise SpecError(f"the {law} law acts on the plant input (it uses u_fb or bounds u_ff + u_fb), but in the "
                        "pre-filter structure the learned signal is the set-point correction rho: use p_type, "
                        "q_filter, lifted, fir, norm_optimal or a synthesised gain", path="learning.law")


def _check_robot(spec: DesignSpec) -> bool:
    """Robot specs (planar_manipulator): robot task, PD feedback and robot laws only.

    Returns True for a robot spec (checked here), False for the others, which must not use
    the robot sections.
    """
    robot = spec.plant.kind == "planar_manipulator"
    laws = [("learning.law", spec.learning)] + [(f"compare[{i}].law", item) for i, item in enumerate(spec.compare or ())]
    if not robot:
        for path, law in laws:
            if law.law in ROBOT_LAWS:
                raise SpecError(f"the robot law {law.law!r} needs plant.kind: planar_manipulator, got "
                                f"{spec.plant.kind!r}", path=path)
        if spec.task.__class__ is RobotTaskSpec:
            raise SpecError("a robot motion (waypoints) needs plant.kind: planar_manipulator, got "
                            f"{spec.plant.kind!r}", path="task.waypoints")
        if spec.feedback is not None and spec.feedback.kind == "pd":
            raise SpecError(f"the robot PD feedback (kind pd) needs plant.kind: planar_manipulator, got "
                            f"{spec.plant.kind!r}", path="feedback.kind")
        if spec.learning.law == "newton" and spec.uncertainty is not None:
            raise SpecError("newton learning is certified locally on the design model only; plant sets "
                            "(uncertainty) need a linear law", path="uncertainty")
        _check_distinct_laws(laws)
        return False
    for path, law in laws:
        if law.law not in ROBOT_LAWS:
            raise SpecError(f"a planar_manipulator plant needs a robot law ({', '.join(ROBOT_LAWS)}), "
                            f"got {law.law!r}", path=path)
    _check_distinct_laws(laws)
    if spec.task.__class__ is not RobotTaskSpec:
        raise SpecError("a planar_manipulator plant needs a robot motion: expected task.waypoints, "
                        "task.move_times (and dwell_times, dt)", path="task.waypoints")
    if spec.feedback is None or spec.feedback.kind != "pd":
        found = "none" if spec.feedback is None else repr(spec.feedback.kind)
        raise SpecError(f"a planar_manipulator plant needs PD feedback: expected {{kind: pd, L: ..., a: ...}}, "
                        f"got {found}", path="feedback" if spec.feedback is None else "feedback.kind")
    n = len(spec.plant.masses)
    for key in ("lengths", "com", "inertia", "rotor_inertia", "friction"):
        values = getattr(spec.plant, key)
        if values is not None and len(values) != n:
            raise SpecError(f"expected {n} entries, one per link (plant.masses has {n}), got {len(values)}",
                            path=f"plant.{key}")
    for index, item in enumerate(spec.plant.friction or ()):
        if item.fbrk < item.fc:
            raise SpecError(f"expected a breakaway torque fbrk >= fc = {item.fc:g} N m, got {item.fbrk:g}",
                            path=f"plant.friction[{index}].fbrk")
    widths = {len(row) for row in spec.task.waypoints}
    if widths != {n}:
        raise SpecError(f"expected waypoints of {n} joint angles each (rad), got rows of {sorted(widths)}",
                        path="task.waypoints")
    for path, law in laws:
        theta0 = getattr(law, "theta0", None)
        if theta0 is not None and len(theta0) != 3 * n:
            raise SpecError(f"expected {3 * n} initial estimates (3 per joint), got {len(theta0)}",
                            path=path.replace(".law", ".theta0"))
        gamma = getattr(law, "gamma", None)
        if isinstance(gamma, tuple) and len(gamma) not in (1, 3, 3 * n):
            raise SpecError(f"expected 1, 3 or {3 * n} adaptation gains, got {len(gamma)}",
                            path=path.replace(".law", ".gamma"))
    if spec.verify.actual is not None or spec.uncertainty is not None:
        raise SpecError("verify.actual and uncertainty are not implemented for planar_manipulator plants; "
                        "edit the plant section instead", path="verify.actual" if spec.verify.actual else "uncertainty")
    return True
