"""Spec sections of verification: plant sets, noise and the studies run after the design.

The plant sets of ``uncertainty`` (vertices, interval parameters, output multiplicative), the
noise and trial-varying disturbances, the delay study, trial identification, generalisation to
other tasks, a published result to compare with, and the ``verify`` section holding them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BeforeValidator, Field
from pydantic_core import PydanticCustomError

from optilc.spec.fields import Number, NumberTuple, SpecModel, _integer, _number, _number_list
from optilc.spec.plant import ManipulatorModel, PlantModel, StateSpaceModel, TransferFunctionModel
from optilc.spec.task import Variables

__all__ = [
    "DelayStudySpec", "GeneralisationSpec", "IdentificationSpec", "IntervalSet", "MultiplicativeSet", "NoiseSpec",
    "PublishedSpec", "VerifySpec", "VertexSet",
]


# ---------------------------------------------------------------------------------------------
# Plant sets
# ---------------------------------------------------------------------------------------------

#: A vertex of a plant set: an LTI plant, or an arm of a robot design.
VertexModel = Annotated[Union[TransferFunctionModel, StateSpaceModel, ManipulatorModel], Field(discriminator="kind")]


class VertexSet(SpecModel):
    """The plant set is the convex hull of a list of vertex plants (the design plant apart); arms for a robot."""

    kind: Literal["vertices"]
    plants: Annotated[tuple[VertexModel, ...], Field(min_length=1)]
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


# ---------------------------------------------------------------------------------------------
# Verification
# ---------------------------------------------------------------------------------------------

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


class VerifySpec(SpecModel):
    trials: Annotated[int, Field(ge=0, le=100_000), BeforeValidator(_integer)] = 20
    actual: PlantModel | None = None
    noise: NoiseSpec = NoiseSpec()
    generalisation: GeneralisationSpec | None = None
    published: PublishedSpec | None = None
    delay_study: DelayStudySpec | None = None
    identification: IdentificationSpec | None = None
