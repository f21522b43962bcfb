"""Spec sections of parameterised feed-forward: basis regressors and bounds.

The basis functions a parameterised law fits (constant, polynomial, exponential, Gaussian,
B-spline, Fourier, reference derivatives, user expressions, filtered), told apart by ``kind``,
and the bounds on its parameters and input.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BeforeValidator, Field

from optilc.spec.fields import Boolean, BoundValue, Number, NumberTuple, Positive, SpecModel, _integer, _number

__all__ = [
    "BSplineRegressor", "BoundsSpec", "ConstantRegressor", "ExponentialRegressor", "ExpressionRegressor",
    "FilterRegressorSpec", "FourierRegressor", "GaussianRegressor", "PolynomialRegressor",
    "PowerExponentialRegressor", "RangeSpec", "ReferenceRegressor",
]


# ---------------------------------------------------------------------------------------------
# Parameterised feed-forward (basis regressors)
# ---------------------------------------------------------------------------------------------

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


class RangeSpec(SpecModel):
    lower: BoundValue | None = None
    upper: BoundValue | None = None


class BoundsSpec(SpecModel):
    theta: RangeSpec | None = None
    u: RangeSpec | None = None
    rate: Annotated[float, Field(gt=0), BeforeValidator(_number)] | None = None
