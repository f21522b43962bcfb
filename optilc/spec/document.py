"""The whole design spec, :class:`DesignSpec`, and the map of its sections.

Besides the top-level model, the tables the error messages need: which discriminator value
(``kind``, ``law``) selects which section model, which keys hold a discriminated union and
which hold one nested section.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from optilc.spec.fields import SpecModel
from optilc.spec.learning import (
    AilcBaselineSpec,
    AilcSpec,
    ConstrainedSpec,
    FirSpec,
    InputRange,
    LearningSpec,
    LiftedSpec,
    NewtonSpec,
    NormOptimalSpec,
    ParameterisedSpec,
    PdIlcSpec,
    PreviousFeedbackSpec,
    PTypeSpec,
    QFilterOptions,
    QFilterSpec,
    RobustEtaSpec,
    TargetDesignSpec,
    TargetSpec_,
)
from optilc.spec.plant import (
    ActuatorSpec,
    FeedbackModel,
    ManipulatorModel,
    OdeModel,
    PdFeedbackSpec,
    PlantModel,
    PrefilterSpec,
    StateSpaceModel,
    StribeckSpec,
    TransferFunctionModel,
)
from optilc.spec.regressors import BoundsSpec, RangeSpec, _Regressor
from optilc.spec.task import AnyTask, DisturbanceSpec, RobotTaskSpec, TaskSpec
from optilc.spec.verify import (
    DelayStudySpec,
    GeneralisationSpec,
    IdentificationSpec,
    IntervalSet,
    MultiplicativeSet,
    NoiseSpec,
    PublishedSpec,
    UncertaintySpec,
    VerifySpec,
    VertexSet,
)

__all__ = ["DesignSpec"]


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


# ---------------------------------------------------------------------------------------------
# Section map
# ---------------------------------------------------------------------------------------------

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
