"""Every plant kind, in one place: LTI plants (python-control), non-linear ODE plants and planar manipulators.

The classes live in :mod:`optilc.models`: every class of :data:`optilc.models.PLANT_KINDS` is
exported here (a kind added there needs no edit here), with the arm's sampled form and its
Stribeck friction. :func:`build` (a spec section -> a plant) is :func:`optilc.design.plants.build`.
The old submodules ``optilc.plants.linear``, ``.ode`` and ``.manipulator`` still import, with a
DeprecationWarning, until optilc 0.3.
"""

from optilc.design.plants import build
from optilc.models import PLANT_KINDS, LinearPlant, ManipulatorPlant, OdePlant, PlanarManipulator, StribeckFriction
from optilc.models.linear import (
    coefficients,
    discretise,
    from_markov,
    from_roots,
    from_state_space,
    from_transfer_function,
)

__all__ = ["LinearPlant", "ManipulatorPlant", "OdePlant", "PlanarManipulator", "StribeckFriction", "build",
           "coefficients", "discretise", "from_markov", "from_roots", "from_state_space", "from_transfer_function"]

for _kind in PLANT_KINDS.values():
    if _kind.__name__ not in __all__:
        globals()[_kind.__name__] = _kind
        __all__.append(_kind.__name__)
