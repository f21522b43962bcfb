"""LTI plants and controllers from python-control, as CasADi dynamics.

A :class:`LinearPlant` wraps a *discrete* python-control ``StateSpace`` and exposes the two
CasADi functions the simulator needs: ``transition(x, u) -> x_next`` and ``output(x, u) -> y``.
Continuous models are discretised at ``dt`` (zero-order hold unless another method is given).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.spec.expressions import from_roots

__all__ = ["LinearPlant", "coefficients", "discretise", "from_roots", "from_state_space", "from_transfer_function"]

#: Discretisation methods accepted by control.sample_system.
DISCRETISATION_METHODS = ("zoh", "foh", "tustin", "bilinear", "backward_diff", "euler", "impulse")


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """A discrete LTI system ready for CasADi simulation.

    Attributes
    ----------
    system : control.StateSpace
        Discrete-time realisation with sample time ``dt``.
    name : str
        What it is (for reports).
    description : str
        How it was given (e.g. the continuous transfer function before discretisation).
    """

    system: object
    name: str = "plant"
    description: str = ""
    continuous: object = field(default=None, repr=False)

    def __post_init__(self):
        if not self.system.isdtime(strict=True) or self.system.dt is True:
            raise SpecError(f"{self.name}: expected a discrete system with a numeric sample time")

    @property
    def dt(self) -> float:
        """Sample time in seconds."""
        return float(self.system.dt)

    @classmethod
    def from_spec(cls, model, *, dt: float, continuous: bool, name: str, path: str,
                  variables: dict[str, float]) -> LinearPlant:
        """From a ``transfer_function`` or ``state_space`` section (text coefficients: task variables)."""
        if model.kind == "transfer_function":
            num = coefficients(model.num, variables, path=f"{path}.num")
            den = coefficients(model.den, variables, path=f"{path}.den")
            return from_transfer_function(num, den, dt=dt, continuous=continuous, method=model.method, name=name,
                                          path=path)
        return from_state_space(model.A, model.B, model.C, model.D, dt=dt, continuous=continuous,
                                method=model.method, name=name, path=path)

    @property
    def nx(self) -> int:
        return int(self.system.nstates)

    @property
    def nu(self) -> int:
        return int(self.system.ninputs)

    @property
    def ny(self) -> int:
        return int(self.system.noutputs)

    @property
    def x0(self) -> np.ndarray:
        """(nx,) initial state of every trial (zero: the plant starts at rest)."""
        return np.zeros(self.nx)

    @property
    def feedthrough(self) -> bool:
        """True when D is non-zero: the output at t depends on the input at t."""
        return bool(np.any(np.asarray(self.system.D) != 0))

    @cached_property
    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) as float arrays."""
        s = self.system
        return tuple(np.asarray(m, dtype=float).reshape(shape) for m, shape in (
            (s.A, (self.nx, self.nx)), (s.B, (self.nx, self.nu)),
            (s.C, (self.ny, self.nx)), (s.D, (self.ny, self.nu))))

    @cached_property
    def transition(self):
        """CasADi Function ``(x, u) -> A x + B u``."""
        import casadi as ca

        a, b, _, _ = self.matrices
        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu)
        return ca.Function(f"{self.name}_transition", [x, u], [ca.mtimes(ca.DM(a), x) + ca.mtimes(ca.DM(b), u)],
                           ["x", "u"], ["x_next"])

    @cached_property
    def output(self):
        """CasADi Function ``(x, u) -> C x + D u``."""
        import casadi as ca

        _, _, c, d = self.matrices
        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu)
        return ca.Function(f"{self.name}_output", [x, u], [ca.mtimes(ca.DM(c), x) + ca.mtimes(ca.DM(d), u)],
                           ["x", "u"], ["y"])


def discretise(system, dt: float, *, method: str = "zoh", path: str = "plant"):
    """Discretise a continuous python-control system at sample time ``dt`` seconds."""
    import control

    if method not in DISCRETISATION_METHODS:
        raise SpecError(f"expected one of {', '.join(DISCRETISATION_METHODS)}, got {method!r}",
                        path=f"{path}.method")
    return control.sample_system(system, dt, method=method)


def from_transfer_function(num, den, *, dt: float, continuous: bool, method: str = "zoh",
                           name: str = "plant", path: str | None = None) -> LinearPlant:
    """Build a SISO :class:`LinearPlant` from polynomial coefficients (highest power first).

    Parameters
    ----------
    num, den : (n,) array_like
        Numerator and denominator coefficients in s (continuous) or z (discrete).
    dt : float
        Sample time in seconds.
    continuous : bool
        If True the polynomials are in s and the system is discretised at ``dt``.
    """
    import control

    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if np.all(den == 0):
        raise SpecError("denominator is zero", path=f"{path or name}.den")
    lead = np.flatnonzero(den)[0]
    num_lead = np.flatnonzero(num)[0] if np.any(num) else len(num) - 1
    if len(num) - num_lead > len(den) - lead:
        raise SpecError(
            f"expected a proper transfer function (numerator degree <= denominator degree), got "
            f"degrees {len(num) - num_lead - 1} and {len(den) - lead - 1}", path=path or name)
    var = "s" if continuous else "z"
    text = f"{_factor_text(num, var)} / {_factor_text(den, var)}"
    if continuous:
        tf = control.tf(num, den)
        discrete = discretise(control.ss(tf), dt, method=method, path=path or name)
        return LinearPlant(discrete, name=name, description=f"{text}, {method} at dt = {dt:g} s",
                           continuous=tf)
    tf = control.tf(num, den, dt)
    return LinearPlant(control.ss(tf), name=name, description=f"{text}, dt = {dt:g} s")


def from_state_space(A, B, C, D, *, dt: float, continuous: bool, method: str = "zoh",
                     name: str = "plant", path: str | None = None) -> LinearPlant:
    """Build a (MIMO) :class:`LinearPlant` from state-space matrices."""
    import control

    A, B, C = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C))
    nx = A.shape[0]
    if A.shape != (nx, nx):
        raise DimensionError(f"{path or name}.A: expected a square matrix, got shape {A.shape}")
    if B.shape[0] != nx:
        raise DimensionError(f"{path or name}.B: expected {nx} rows (one per state), got shape {B.shape}")
    if C.shape[1] != nx:
        raise DimensionError(f"{path or name}.C: expected {nx} columns (one per state), got shape {C.shape}")
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
    if D.shape != (C.shape[0], B.shape[1]):
        raise DimensionError(f"{path or name}.D: expected shape {(C.shape[0], B.shape[1])}, got {D.shape}")
    if continuous:
        sys = control.ss(A, B, C, D)
        return LinearPlant(discretise(sys, dt, method=method, path=path or name), name=name,
                           description=f"continuous state space ({nx} states), {method} at dt = {dt:g} s",
                           continuous=sys)
    return LinearPlant(control.ss(A, B, C, D, dt), name=name,
                       description=f"discrete state space ({nx} states), dt = {dt:g} s")


def _factor_text(coefficients: np.ndarray, var: str) -> str:
    """A polynomial as a factor of a fraction: ``1.8``, ``s``, or ``(s^2 + 3 s + 2)`` in parentheses."""
    text = _poly_text(coefficients, var)
    return f"({text})" if (" + " in text or " - " in text) else text


def _poly_text(coefficients: np.ndarray, var: str) -> str:
    degree = len(coefficients) - 1
    terms = []
    for power, c in zip(range(degree, -1, -1), coefficients):
        if c == 0:
            continue
        mono = "" if power == 0 else (var if power == 1 else f"{var}^{power}")
        coef = f"{c:.6g}" if (mono == "" or abs(c) != 1) else ("-" if c < 0 else "")
        terms.append(f"{coef} {mono}" if coef not in ("", "-") and mono else f"{coef}{mono}")
    return " + ".join(terms).replace("+ -", "- ") or "0"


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
