"""The design spec: YAML -> a validated, frozen :class:`DesignSpec` (schema by section, safe expressions,
loading). It imports nothing else of optilc but its errors."""

from optilc.spec import expressions
from optilc.spec.document import DesignSpec
from optilc.spec.fields import CsvSignal, SpecModel
from optilc.spec.learning import (
    AilcBaselineSpec,
    AilcSpec,
    ConstrainedSpec,
    ConstraintSpec,
    FirSpec,
    InputRange,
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
from optilc.spec.loading import load, loads
from optilc.spec.plant import (
    ActuatorSpec,
    ManipulatorModel,
    OdeModel,
    PdFeedbackSpec,
    PrefilterSpec,
    StateSpaceModel,
    StribeckSpec,
    TransferFunctionModel,
)
from optilc.spec.regressors import (
    BoundsSpec,
    BSplineRegressor,
    ConstantRegressor,
    ExponentialRegressor,
    ExpressionRegressor,
    FilterRegressorSpec,
    FourierRegressor,
    GaussianRegressor,
    PolynomialRegressor,
    PowerExponentialRegressor,
    RangeSpec,
    ReferenceRegressor,
)
from optilc.spec.task import DisturbanceSpec, RobotTaskSpec, TaskSpec
from optilc.spec.verify import (
    DelayStudySpec,
    GeneralisationSpec,
    IdentificationSpec,
    IntervalSet,
    MultiplicativeSet,
    NoiseSpec,
    PublishedSpec,
    VerifySpec,
    VertexSet,
)

__all__ = ["expressions", 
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
