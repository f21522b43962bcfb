"""Every plant kind, in one place: LTI plants (python-control), non-linear ODE plants and planar manipulators.

The classes live in :mod:`optilc.models`; :func:`build` (a spec section -> a plant) in
:mod:`optilc.design.plants`. The old submodules ``optilc.plants.linear``, ``.ode`` and
``.manipulator`` still import, with a DeprecationWarning, until optilc 0.3.
"""

from optilc.design.plants import build, coefficients
from optilc.models.linear import LinearPlant, discretise, from_roots, from_state_space, from_transfer_function
from optilc.models.manipulator import PlanarManipulator, StribeckFriction
from optilc.models.ode import OdePlant

__all__ = ["LinearPlant", "OdePlant", "PlanarManipulator", "StribeckFriction", "build", "coefficients",
           "discretise", "from_roots", "from_state_space", "from_transfer_function"]
