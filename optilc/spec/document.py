"""The whole design spec, :class:`DesignSpec`, and the map of its sections.

Besides the top-level model, the tables the error messages need: which discriminator value
(``kind``, ``law``) selects which section model, which keys hold a discriminated union and
which hold one nested section.
"""

from __future__ import annotations

import re
import typing
from pathlib import Path
from typing import Annotated, Literal, Optional

from pydantic import BeforeValidator, Field, WithJsonSchema
from pydantic_core import PydanticCustomError

from optilc.spec.fields import SpecModel
from optilc.spec.learning import (
    InputRange,
    LearningSpec,
    ParameterisedSpec,
    QFilterOptions,
    TargetDesignSpec,
)
from optilc.spec.plant import (
    ActuatorSpec,
    FeedbackModel,
    PlantModel,
    PrefilterSpec,
    StribeckSpec,
)
from optilc.spec.regressors import BoundsSpec, RangeSpec, _Regressor
from optilc.spec.task import AnyTask, DisturbanceSpec, RobotTaskSpec, TaskSpec
from optilc.spec.verify import (
    DelayStudySpec,
    GeneralisationSpec,
    IdentificationSpec,
    NoiseSpec,
    PublishedSpec,
    UncertaintySpec,
    VerifySpec,
    VertexSet,
)

__all__ = ["DesignSpec", "UnitsSpec"]

_UNIT = re.compile(r"^[A-Za-z0-9 /^*.%()_-]{1,20}$")


def _unit(value):
    """A unit as text for an axis label: ``m``, ``rad/s``, ``N m``, ``degC``."""
    if not isinstance(value, str) or not _UNIT.match(value):
        raise PydanticCustomError("unit", "expected a unit of 1-20 letters, digits, spaces or / ^ * . % ( ) _ -")
    return value


def _units(value):
    """One unit for every channel (text), or a list of units, one per channel: a tuple either way."""
    if value is None:
        return None
    values = [value] if isinstance(value, str) else value
    if not isinstance(values, (list, tuple)) or not values:
        raise PydanticCustomError("unit", "expected a unit, or a list of units (one per channel)")
    return tuple(_unit(v) for v in values)


UnitText = Annotated[str, BeforeValidator(_unit)]
Units = Annotated[Optional[tuple[str, ...]], BeforeValidator(_units), WithJsonSchema({
    "description": "one unit for every channel, or a list of one per channel",
    "anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}, "minItems": 1}, {"type": "null"}]})]


class UnitsSpec(SpecModel):
    """Units on the report's axes: labels only, optilc computes with the numbers as given."""

    #: The unit of dt and t (the spec's times are in this unit).
    time: UnitText = "s"
    #: One unit for every output, or one per output channel.
    outputs: Units = None
    #: One unit for every plant input, or one per input channel.
    inputs: Units = None

    def labels(self, kind: str, channels: int) -> list[str] | None:
        """Axis labels ``["output [m]"]`` / ``["input 1 [N]", "input 2 [N m]"]``, or None without units."""
        units = self.outputs if kind == "output" else self.inputs
        if units is None:
            return None
        units = units * channels if len(units) == 1 else units
        names = [kind] if channels == 1 else [f"{kind} {j + 1}" for j in range(channels)]
        return [f"{name} [{unit}]" for name, unit in zip(names, units)]


# ---------------------------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------------------------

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
    #: Units on the report's axes (labels only).
    units: UnitsSpec = UnitsSpec()

    # Provenance, filled by load(): not spec keys.
    source_path: str = Field(default="<string>", exclude=True)
    sha256: str = Field(default="", exclude=True)
    #: The YAML text as it was read (embedded in the report, so the page alone reproduces its design).
    source_text: str = Field(default="", exclude=True)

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


# ---------------------------------------------------------------------------------------------
# Section map
# ---------------------------------------------------------------------------------------------

def _members(annotation) -> list[type[SpecModel]]:
    """The section models of a (possibly Optional, Annotated, tuple-of) discriminated union, in order."""
    if isinstance(annotation, type) and issubclass(annotation, SpecModel):
        return [annotation]
    found = []
    for argument in typing.get_args(annotation):
        for model in _members(argument):
            if model not in found:
                found.append(model)
    return found


def _tag(model: type[SpecModel]) -> tuple[str, str]:
    """``(discriminator key, value)`` of a section model: ``("kind", "ode")``, ``("law", "p_type")``."""
    key = "kind" if "kind" in model.model_fields else "law"
    (value,) = typing.get_args(model.model_fields[key].annotation)
    return key, value


#: Keys holding a discriminated union (``plants``: the vertices of an uncertainty set).
_UNIONS = {"plant": PlantModel, "feedback": FeedbackModel, "actual": VerifySpec.model_fields["actual"].annotation,
           "learning": LearningSpec, "target": ParameterisedSpec.model_fields["target"].annotation,
           "uncertainty": UncertaintySpec, "plants": VertexSet.model_fields["plants"].annotation}
#: Keys holding a discriminated union, with the discriminator key and its valid values, read off
#: the unions themselves: a plant kind or a law added to its union needs no edit here.
_UNION_KEYS = {key: (_tag(_members(union)[0])[0], [_tag(model)[1] for model in _members(union)])
               for key, union in _UNIONS.items()}
#: Discriminator values and the sections they select; pydantic puts the tag into error
#: locations right after the key holding the union.
_TAG_MODELS = {_tag(model)[1]: model for union in _UNIONS.values() for model in _members(union)}
_TAG_MODELS.update({"signal_task": TaskSpec, "robot_task": RobotTaskSpec})
_REGRESSOR_TAGS = {model.model_fields["kind"].annotation.__args__[0]: model
                   for model in _Regressor.__subclasses__()}
_TAGS = set(_TAG_MODELS) | set(_REGRESSOR_TAGS) | {"signal", "signal_list", "number", "expression", "csv"}
_SIGNAL_KEYS = {"reference", "output", "input"}
#: Keys whose value is one nested section model.
_SECTION_MODELS = {"task": TaskSpec, "friction": StribeckSpec, "disturbance": DisturbanceSpec, "verify": VerifySpec,
                   "noise": NoiseSpec, "q_filter": QFilterOptions, "bounds": BoundsSpec, "theta": RangeSpec,
                   "u": RangeSpec, "generalisation": GeneralisationSpec, "published": PublishedSpec,
                   "design": TargetDesignSpec, "u_ff": InputRange, "total": InputRange,
                   "delay_study": DelayStudySpec, "identification": IdentificationSpec,
                   "actuator": ActuatorSpec, "prefilter": PrefilterSpec}
# Every section of verify (a study's section added to VerifySpec needs no edit here).
_SECTION_MODELS.update({name: models[0] for name, field in VerifySpec.model_fields.items()
                        if len(models := _members(field.annotation)) == 1 and name not in _SECTION_MODELS})
