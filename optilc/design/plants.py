"""CasADi plants: LTI ones from python-control, and non-linear ones from text ODEs (kind ode).

:func:`build` turns a validated spec section into a plant object.
"""

from __future__ import annotations

import re

from optilc.errors import SpecError
from optilc.models.linear import LinearPlant, from_state_space, from_transfer_function
from optilc.models.ode import OdePlant

__all__ = ["build", "coefficients"]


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
    continuous = (model.domain or default_domain) == "continuous"
    # CasADi function names: letters, digits and single underscores.
    name = re.sub(r"[^A-Za-z0-9]+", "_", path).strip("_")
    try:
        if model.kind == "transfer_function":
            num = coefficients(model.num, variables or {}, path=f"{path}.num")
            den = coefficients(model.den, variables or {}, path=f"{path}.den")
            return from_transfer_function(num, den, dt=dt, continuous=continuous,
                                          method=model.method, name=name, path=path)
        if model.kind == "state_space":
            return from_state_space(model.A, model.B, model.C, model.D, dt=dt, continuous=continuous,
                                    method=model.method, name=name, path=path)
        if model.kind == "ode":
            return OdePlant.from_expressions(
                states=dict(model.states), inputs=list(model.inputs), outputs=dict(model.outputs),
                parameters=dict(model.parameters), initial_state=dict(model.initial_state), dt=dt,
                continuous=continuous, substeps=model.substeps, integrator=model.integrator,
                tolerance=model.tolerance, name=name, path=path)
    except SpecError as error:
        if error.path:
            raise
        raise SpecError(error.message, path=path) from None
    except ValueError as error:  # DimensionError and python-control's own checks
        message = str(error)
        raise (SpecError(message) if message.startswith(path) else SpecError(message, path=path)) from None
    raise SpecError(f"expected kind transfer_function, state_space or ode, got {model.kind!r}", path=f"{path}.kind")


def coefficients(values, variables: dict[str, float], *, path: str) -> list[float]:
    """Polynomial coefficients with text entries evaluated as expressions of task variables."""
    from optilc.spec.expressions import parse

    out = []
    for index, value in enumerate(values):
        if isinstance(value, str):
            expression = parse(value, variables=tuple(variables), path=f"{path}[{index}]")
            value = float(expression.evaluate(**{name: variables[name] for name in expression.names}))
        out.append(value)
    return out
