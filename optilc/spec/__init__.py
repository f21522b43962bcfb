"""The design spec: YAML -> a validated, frozen :class:`DesignSpec` (schema by section, safe expressions,
loading). It imports nothing else of optilc but its errors.

The schema's names are imported on first use (PEP 562): the plant models import
``optilc.spec.expressions`` without loading pydantic and the whole schema (DESIGN.md, start-up).
"""

from optilc.spec import expressions

#: Public name -> the module of optilc.spec that defines it.
_EXPORTS = {
    "ActuatorSpec": "plant",
    "ManipulatorModel": "plant",
    "OdeModel": "plant",
    "PdFeedbackSpec": "plant",
    "PidFeedbackSpec": "plant",
    "PrefilterSpec": "plant",
    "StateSpaceModel": "plant",
    "StribeckSpec": "plant",
    "TransferFunctionModel": "plant",
    "AilcBaselineSpec": "learning",
    "AilcSpec": "learning",
    "ConstrainedSpec": "learning",
    "ConstraintSpec": "learning",
    "FirSpec": "learning",
    "InputRange": "learning",
    "LiftedSpec": "learning",
    "NewtonSpec": "learning",
    "NormOptimalSpec": "learning",
    "PTypeSpec": "learning",
    "ParameterisedSpec": "learning",
    "PdIlcSpec": "learning",
    "PreviousFeedbackSpec": "learning",
    "QFilterOptions": "learning",
    "QFilterSpec": "learning",
    "RobustEtaSpec": "learning",
    "TargetDesignSpec": "learning",
    "TargetSpec_": "learning",
    "BSplineRegressor": "regressors",
    "BoundsSpec": "regressors",
    "ConstantRegressor": "regressors",
    "ExponentialRegressor": "regressors",
    "ExpressionRegressor": "regressors",
    "FilterRegressorSpec": "regressors",
    "FourierRegressor": "regressors",
    "GaussianRegressor": "regressors",
    "PolynomialRegressor": "regressors",
    "PowerExponentialRegressor": "regressors",
    "RangeSpec": "regressors",
    "ReferenceRegressor": "regressors",
    "CsvSignal": "fields",
    "SpecModel": "fields",
    "DelayStudySpec": "verify",
    "GeneralisationSpec": "verify",
    "IdentificationSpec": "verify",
    "IntervalSet": "verify",
    "MultiplicativeSet": "verify",
    "NoiseSpec": "verify",
    "PublishedSpec": "verify",
    "VerifySpec": "verify",
    "VertexSet": "verify",
    "DesignSpec": "document",
    "DisturbanceSpec": "task",
    "RobotTaskSpec": "task",
    "TaskSpec": "task",
    "load": "loading",
    "loads": "loading",
}

__all__ = ["expressions", *sorted(_EXPORTS)]


def __getattr__(name: str):
    if name in _EXPORTS:
        from importlib import import_module

        value = getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
