"""Learning laws behind one interface: ``init(problem) -> workspace``, ``update(workspace, u, e)``."""

from .adaptive import Ailc, AilcBaseline, PdIlc, RobotLaw
from .base import LearningLaw, LinearLearning, Workspace
from .lifted_matrix import LiftedMatrix
from .newton import NewtonIlc
from .p_type import PreviousFeedback, PType
from .q_filter import QFilter, ZeroPhaseLowPass

__all__ = ["Ailc", "AilcBaseline", "LearningLaw", "LiftedMatrix", "LinearLearning", "NewtonIlc", "PType", "PdIlc",
           "PreviousFeedback", "QFilter", "RobotLaw", "Workspace", "ZeroPhaseLowPass"]
