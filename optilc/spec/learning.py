"""Spec sections of the learning laws, one per ``law``.

Fixed and synthesised gains (p_type, previous_feedback, q_filter, lifted, robust_eta, target,
fir), norm-optimal, gradient, model-inverse and constrained updates, parameterised feed-forward, Newton ILC and the
robot laws (pd_ilc, ailc, ailc_baseline), and the union :data:`LearningSpec` of them all.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BeforeValidator, Field, model_validator
from pydantic_core import PydanticCustomError

from optilc.spec.fields import (
    CsvSignal,
    Gain,
    Matrix,
    Number,
    PerJoint,
    Positive,
    SpecModel,
    _bound_value,
    _gain,
    _integer,
    _number,
    _number_list,
)
from optilc.spec.regressors import BoundsSpec, RegressorSpec

__all__ = [
    "AilcBaselineSpec", "AilcSpec", "ConstrainedSpec", "ConstraintSpec", "FirSpec", "GradientSpec", "InputRange", "LiftedSpec",
    "ModelInverseQSpec", "ModelInverseSpec", "NewtonSpec", "NormOptimalSpec", "PTypeSpec", "ParameterisedSpec",
    "PdIlcSpec", "PreviousFeedbackSpec",
    "QFilterOptions", "QFilterSpec", "RobustEtaSpec", "TargetDesignSpec", "TargetSpec_",
]


# ---------------------------------------------------------------------------------------------
# Learning laws
# ---------------------------------------------------------------------------------------------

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


class GradientSpec(SpecModel):
    """u_{k+1} = u_k + beta_k G' e_k with G' applied by adjoint simulation (long trials)."""

    law: Literal["gradient"]
    beta: Positive | None = None
    step: Literal["fixed", "steepest"] = "fixed"
    delay: Delay = None
    model_free: bool = False
    probe_gain: Positive = 1.0


class ModelInverseQSpec(SpecModel):
    """Q of the model-inverse law: a Butterworth low-pass ``{cutoff, order}`` or ``{num, den}`` in powers of z^-1."""

    cutoff: Annotated[float, Field(gt=0, lt=1), BeforeValidator(_number)] | None = None
    order: Annotated[int, Field(ge=1, le=10), BeforeValidator(_integer)] | None = None
    num: Annotated[tuple[float, ...], Field(min_length=1), BeforeValidator(_number_list)] | None = None
    den: Annotated[tuple[float, ...], Field(min_length=1), BeforeValidator(_number_list)] | None = None

    @model_validator(mode="after")
    def _one_form(self):
        butterworth = self.cutoff is not None or self.order is not None
        transfer = self.num is not None or self.den is not None
        if butterworth == transfer:
            raise PydanticCustomError("q", "expected either cutoff and order (a Butterworth low-pass) or num and den "
                                      "(a transfer function in powers of z^-1), not both and not neither")
        if butterworth and self.cutoff is None:
            raise PydanticCustomError("q", "expected a cutoff (fraction of the Nyquist frequency) with order")
        if transfer and self.num is None:
            raise PydanticCustomError("q", "expected num (the numerator in powers of z^-1) with den")
        return self


class ModelInverseSpec(SpecModel):
    """u_{k+1} = Q (u_k + alpha L e_k), L the ZPETC or stable inverse of the design map (SISO)."""

    law: Literal["model_inverse"]
    alpha: Positive = 1.0
    inversion: Literal["zpetc", "stable"] = "zpetc"
    q: ModelInverseQSpec | None = None
    q_apply: Literal["zero_phase", "causal"] = "zero_phase"
    at: Literal["input", "reference"] | None = None
    zero_margin: Annotated[float, Field(gt=0, lt=0.5), BeforeValidator(_number)] = 0.01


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
                               TargetSpec_, FirSpec, NormOptimalSpec, GradientSpec, ModelInverseSpec, ConstrainedSpec,
                               ParameterisedSpec, NewtonSpec, PdIlcSpec, AilcSpec, AilcBaselineSpec],
                         Field(discriminator="law")]
