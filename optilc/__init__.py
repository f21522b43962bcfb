"""optilc: optimisation-based iterative learning control design.

The public API, re-exported here (DESIGN.md data flow; docs/architecture.md for the layers)::

    spec.load -> design.build -> lift / certify -> run -> assess -> review -> report.build / report.write

Heavy libraries (python-control, CasADi, matplotlib) are imported where they are needed, so
``import optilc`` stays cheap.
"""

from optilc import _deprecated
from optilc._version import __version__
from optilc.analysis.certificate import Certificate, certify
from optilc.analysis.lifted_iteration import (
    Convergence,
    EtaRange,
    condition_number,
    convergence,
    deadbeat_gain,
    eta_range,
    fixed_point,
)
from optilc.analysis.newton import NewtonCertificate, newton_certificate
from optilc.analysis.noise import NoiseCovariance, noise_covariance
from optilc.analysis.nonlinear_gains import GainBounds, gain_bounds
from optilc.errors import DimensionError, InfeasibleDesign, NumericalFailure, OptilcError, SolverFailure, SpecError
from optilc.laws import (
    LearningLaw,
    LiftedMatrix,
    LinearLearning,
    NewtonIlc,
    NormOptimal,
    PreviousFeedback,
    PType,
    QFilter,
    ZeroPhaseLowPass,
)
from optilc.machine import LawArtifact, Learner, Measured, load_law
from optilc.models import LinearPlant, OdePlant, PlanarManipulator
from optilc.models.lifted import LiftedSystem, lift, markov_parameters
from optilc.models.prefilter import DiscretePrefilter, LeadLagPrefilter
from optilc.simulation.actuator import Actuator
from optilc.simulation.experiment import Disturbances, History, run
from optilc.simulation.loop import TrialRecord, TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.simulation.trial_map import TrialMap
from optilc.studies.assessment import Assessment, assess

_deprecated.install()

__all__ = [
    "Actuator", "Assessment", "Certificate", "Convergence", "DimensionError", "DiscretePrefilter", "Disturbances", "EtaRange",
    "GainBounds", "History", "InfeasibleDesign", "LeadLagPrefilter", "LearningLaw", "LearningProblem", "LiftedMatrix", "LiftedSystem",
    "LawArtifact", "Learner", "LinearLearning", "LinearPlant", "Measured", "NewtonCertificate", "NewtonIlc", "NoiseCovariance", "NormOptimal", "NumericalFailure", "OdePlant", "OptilcError", "PType", "PlanarManipulator", "PreviousFeedback", "QFilter",
    "SolverFailure", "SpecError", "TrialMap", "TrialRecord", "TwoDofLoop", "ZeroPhaseLowPass", "__version__",
    "assess", "certify", "condition_number", "convergence", "deadbeat_gain", "eta_range", "gain_bounds",
    "fixed_point", "lift", "load_law", "markov_parameters", "newton_certificate", "noise_covariance", "run",
]


def __getattr__(name: str):
    # optilc.sim, optilc.ilc, ... (the modules before the layered packages) as attributes.
    if f"{__name__}.{name}" in _deprecated.MOVED_MODULES:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
