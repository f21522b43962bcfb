"""Models of the plant and the task: LTI (python-control), ode and manipulator plants, the lifted Toeplitz
model, trajectories, the set-point pre-filter and the feed-forward basis. They know no simulation."""

from optilc.models.basis import (
    BasisConditioning,
    BasisContext,
    BSpline,
    Constant,
    Exponential,
    FilterRegressor,
    Fourier,
    Gaussian,
    Polynomial,
    PowerExponential,
    Reference,
    Regressor,
    UserExpression,
    basis_matrix,
    basis_names,
    conditioning,
)
from optilc.models.lifted import DENSE_LIMIT, LiftedSystem, is_long, lift, markov_parameters, toeplitz_blocks
from optilc.models.linear import LinearPlant, discretise, from_roots, from_state_space, from_transfer_function
from optilc.models.manipulator import THETA_PER_JOINT, PlanarManipulator, StribeckFriction
from optilc.models.ode import INTEGRATORS, OdePlant
from optilc.models.prefilter import DiscretePrefilter, LeadLagPrefilter, closed_loop_dc_gain, complementary_sensitivity
from optilc.models.trajectories import JointTrajectory, minimum_jerk

__all__ = [
    "BSpline", "BasisConditioning", "BasisContext", "Constant", "DENSE_LIMIT", "DiscretePrefilter",
    "Exponential", "FilterRegressor", "Fourier", "Gaussian", "INTEGRATORS", "JointTrajectory",
    "LeadLagPrefilter", "LiftedSystem", "LinearPlant", "OdePlant", "PlanarManipulator", "Polynomial",
    "PowerExponential", "Reference", "Regressor", "StribeckFriction", "THETA_PER_JOINT", "UserExpression",
    "basis_matrix", "basis_names", "closed_loop_dc_gain", "complementary_sensitivity", "conditioning",
    "discretise", "from_roots", "from_state_space", "from_transfer_function", "is_long", "lift",
    "markov_parameters", "minimum_jerk", "toeplitz_blocks"
]
