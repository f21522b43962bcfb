"""Learning laws behind one interface: ``init(problem) -> workspace``, ``update(workspace, u, e)``."""

from .base import LearningLaw, LinearLearning, Workspace
from .lifted_matrix import LiftedMatrix
from .p_type import PreviousFeedback, PType
from .q_filter import QFilter, ZeroPhaseLowPass

__all__ = ["LearningLaw", "LiftedMatrix", "LinearLearning", "PType", "PreviousFeedback", "QFilter",
           "Workspace", "ZeroPhaseLowPass"]
