"""Learning laws behind one interface: ``init(problem) -> workspace``, ``update(workspace, u, e)``.

A law may also have in-trial dynamics (controller states and a control term compiled into the
trial's CasADi step, beside its between-trial update): the adaptive robot laws of
:mod:`optilc.laws.adaptive`.
"""

from optilc.laws.adaptive import Ailc, AilcBaseline, PdIlc, RobotLaw
from optilc.laws.base import LearningLaw, LinearLearning, Workspace
from optilc.laws.constrained import ConstrainedNormOptimal
from optilc.laws.fir import FirLaw
from optilc.laws.gradient import Gradient
from optilc.laws.lifted_matrix import LiftedMatrix
from optilc.laws.model_inverse import ModelInverse, QTransfer
from optilc.laws.newton import NewtonIlc
from optilc.laws.norm_optimal import NormOptimal
from optilc.laws.p_type import PreviousFeedback, PType
from optilc.laws.parameterised import Parameterised
from optilc.laws.q_filter import QFilter, ZeroPhaseLowPass

__all__ = ["law_class", "Ailc", "AilcBaseline", "ConstrainedLeastSquares", "ConstrainedNormOptimal", "FirLaw", "FitBounds",
           "FitResult", "Gradient", "LearningLaw", "LiftedMatrix", "LinearLearning", "ModelInverse", "NewtonIlc",
           "NormOptimal", "PType", "Parameterised", "PdIlc", "PreviousFeedback", "QFilter", "QTransfer", "RobotLaw",
           "Workspace", "ZeroPhaseLowPass"]


#: Imported on first use (PEP 562): the constrained least squares of parameterised laws imports
#: OSQP and scipy.sparse, which ``import optilc`` need not load (DESIGN.md, start-up).
_LAZY = {"ConstrainedLeastSquares": "optilc.laws.least_squares", "FitResult": "optilc.laws.least_squares",
         "FitBounds": "optilc.laws.fit_bounds"}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def law_class(name: str) -> type | None:
    """The law class whose ``name`` is ``name`` and that a spec section builds (``from_spec``), or None.

    Looked up among the classes of ``__all__``: a law exported here is found, with no table to edit.
    """
    for exported in __all__:
        cls = globals().get(exported)
        if isinstance(cls, type) and getattr(cls, "name", None) == name and hasattr(cls, "from_spec"):
            return cls
    return None
