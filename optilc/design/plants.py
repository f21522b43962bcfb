"""A plant or controller section of a spec turned into a plant object.

:func:`build` looks the section's ``kind`` up in :data:`optilc.models.PLANT_KINDS` and calls that
class's ``from_spec``; the arm of a robot design (``planar_manipulator``) is built with its motion
by :mod:`optilc.design.robot`.
"""

from __future__ import annotations

import re

from optilc.errors import SpecError
from optilc.models.linear import LinearPlant
from optilc.models.ode import OdePlant

__all__ = ["build"]


def build(model, *, dt: float, path: str, default_domain: str,
          variables: dict[str, float] | None = None) -> LinearPlant | OdePlant:
    """Build a plant or controller from its spec section.

    Parameters
    ----------
    model : TransferFunctionModel, StateSpaceModel or OdeModel
        Validated spec section (``optilc.spec``).
    dt : float
        Sample time of the loop in seconds.
    path : str
        Key path of the section, for error messages (``"plant"``, ``"feedback"``, ...).
    default_domain : {"continuous", "discrete"}
        Domain when the section does not say (plants: continuous, controllers: discrete).
    variables : dict of str to float, optional
        Task variables that transfer-function coefficients given as text may use.

    Returns
    -------
    LinearPlant or OdePlant
    """
    from optilc.models import PLANT_KINDS

    if model.kind not in PLANT_KINDS or model.kind == "planar_manipulator":
        raise SpecError(f"expected kind {', '.join(kind for kind in PLANT_KINDS if kind != 'planar_manipulator')}, "
                        f"got {model.kind!r}", path=f"{path}.kind")
    continuous = (model.domain or default_domain) == "continuous"
    # CasADi function names: letters, digits and single underscores.
    name = re.sub(r"[^A-Za-z0-9]+", "_", path).strip("_")
    try:
        return PLANT_KINDS[model.kind].from_spec(model, dt=dt, continuous=continuous, name=name, path=path,
                                                 variables=variables or {})
    except SpecError as error:
        if error.path:
            raise
        raise SpecError(error.message, path=path) from None
    except ValueError as error:  # DimensionError and python-control's own checks
        message = str(error)
        raise (SpecError(message) if message.startswith(path) else SpecError(message, path=path)) from None
