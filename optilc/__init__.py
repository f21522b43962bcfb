"""optilc: optimisation-based iterative learning control design.

The public API, re-exported here (DESIGN.md data flow)::

    spec.load -> design.build -> lift / certify -> run -> assess -> report.build / report.write

Heavy libraries (python-control, CasADi, matplotlib) are imported where they are needed, so
``import optilc`` stays cheap.
"""

__version__ = "0.1.0"

from .analysis import (Assessment, Certificate, Convergence, EtaRange, assess, certify,
                       condition_number, convergence, deadbeat_gain, eta_range, fixed_point)
from .errors import DimensionError, InfeasibleDesign, OptilcError, SolverFailure, SpecError
from .ilc import Disturbances, History, LearningProblem, run
from .laws import (LearningLaw, LiftedMatrix, LinearLearning, NewtonIlc, PreviousFeedback, PType, QFilter,
                   ZeroPhaseLowPass)
from .lifted import LiftedSystem, lift, markov_parameters
from .nonlinear import GainBounds, NewtonCertificate, TrialMap, gain_bounds, newton_certificate
from .plants import LinearPlant, OdePlant
from .prefilter import DiscretePrefilter, LeadLagPrefilter
from .sim import Actuator, TrialRecord, TwoDofLoop

__all__ = [
    "Actuator", "Assessment", "Certificate", "Convergence", "DimensionError", "DiscretePrefilter", "Disturbances", "EtaRange",
    "GainBounds", "History", "InfeasibleDesign", "LeadLagPrefilter", "LearningLaw", "LearningProblem", "LiftedMatrix", "LiftedSystem",
    "LinearLearning", "LinearPlant", "NewtonCertificate", "NewtonIlc", "OdePlant", "OptilcError", "PType", "PreviousFeedback", "QFilter",
    "SolverFailure", "SpecError", "TrialMap", "TrialRecord", "TwoDofLoop", "ZeroPhaseLowPass", "__version__",
    "assess", "certify", "condition_number", "convergence", "deadbeat_gain", "eta_range", "gain_bounds",
    "fixed_point", "lift", "markov_parameters", "newton_certificate", "run",
]
