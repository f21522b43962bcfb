"""Models of the plant and the task: LTI (python-control), ode and manipulator plants, the lifted Toeplitz
model, trajectories, the set-point pre-filter, PD feedback and the feed-forward basis. They know no
simulation.

:data:`PLANT_KINDS` maps a spec's ``plant.kind`` to the class whose ``from_spec`` builds it
(:func:`optilc.design.plants.build`); :mod:`optilc.plants` exports every class listed there.
"""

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
from optilc.models.linear import (
    LinearPlant,
    coefficients,
    discretise,
    from_markov,
    from_roots,
    from_state_space,
    from_transfer_function,
)
from optilc.models.manipulator import THETA_PER_JOINT, ManipulatorPlant, PlanarManipulator, StribeckFriction
from optilc.models.ode import INTEGRATORS, OdePlant
from optilc.models.pd_feedback import PdFeedback
from optilc.models.prefilter import DiscretePrefilter, LeadLagPrefilter, closed_loop_dc_gain, complementary_sensitivity
from optilc.models.trajectories import JointTrajectory, minimum_jerk

#: A spec's plant kind -> its class (``from_spec``); the arm is built with its motion (optilc.design.robot).
PLANT_KINDS = {"transfer_function": LinearPlant, "state_space": LinearPlant, "markov": LinearPlant, "ode": OdePlant,
               "planar_manipulator": PlanarManipulator}

__all__ = [
    "PLANT_KINDS", "ManipulatorPlant", "PdFeedback", "coefficients",     "BSpline", "BasisConditioning", "BasisContext", "Constant", "DENSE_LIMIT", "DiscretePrefilter",
    "Exponential", "FilterRegressor", "Fourier", "Gaussian", "INTEGRATORS", "JointTrajectory",
    "LeadLagPrefilter", "LiftedSystem", "LinearPlant", "OdePlant", "PlanarManipulator", "Polynomial",
    "PowerExponential", "Reference", "Regressor", "StribeckFriction", "THETA_PER_JOINT", "UserExpression",
    "basis_matrix", "basis_names", "closed_loop_dc_gain", "complementary_sensitivity", "conditioning",
    "discretise", "from_markov", "from_roots", "from_state_space", "from_transfer_function", "is_long", "lift",
    "markov_parameters", "minimum_jerk", "toeplitz_blocks"
]
