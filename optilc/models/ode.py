"""Non-linear plants given as ODE (or difference-equation) right-hand sides in text.

An :class:`OdePlant` is built from named states, inputs, outputs and parameters whose
right-hand sides are expressions parsed safely by :mod:`optilc.spec.expressions` (never ``eval``) and
built into CasADi SX graphs. It exposes the plant interface the simulator uses
(``nx, nu, ny, dt, x0, feedthrough, transition, output``), so it works inside
:class:`optilc.simulation.loop.TwoDofLoop` like a :class:`~optilc.models.linear.LinearPlant`.

Continuous plants ``x' = f(x, u)`` are integrated over one sample with ``substeps`` fixed
steps of the classical fourth-order Runge-Kutta method (RK4), the input held constant over
the sample (zero-order hold)::

    h = dt / substeps
    k1 = f(x, u), k2 = f(x + h/2 k1, u), k3 = f(x + h/2 k2, u), k4 = f(x + h k3, u)
    x <- x + h/6 (k1 + 2 k2 + 2 k3 + k4)          (repeated substeps times)

The global error is O(h^4) for smooth f (Hairer, Norsett & Wanner, *Solving Ordinary
Differential Equations I*, section II.1). Caveat: RK4 is explicit; a stiff plant (fast modes
with |lambda| h beyond about 2.8) is unstable under it: raise ``substeps``. Right-hand sides
with non-smooth functions (``abs``, ``sign``, ``min``, ``max``, ``floor``, ...) lose the
fourth order near their kinks.

``integrator="cvodes"`` replaces the fixed steps by SUNDIALS CVODES (adaptive order and step,
BDF, through ``casadi.integrator``) over each sample, for stiff plants; it is slower (100 to
150 times per trial here, bench/bench_ode.py) and is a checked option: the tests compare it with RK4.

Discrete plants (``continuous=False``) read the right-hand sides as ``x(k+1)``.

The lifted analysis of the learning laws needs a linear model: :meth:`OdePlant.linearise`
gives the exact Jacobians of the one-sample map (RK4 or CVODES, by automatic differentiation)
at a state and input, and :attr:`OdePlant.system` is that linearisation at the initial state
with zero input, as a python-control discrete state-space system. It describes small
deviations around the initial state only; the non-linear trial map is what the trials run.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType

import numpy as np

from optilc.errors import DimensionError, SolverFailure, SpecError

__all__ = ["INTEGRATORS", "OdePlant"]

#: Integration of continuous plants over one sample.
INTEGRATORS = ("rk4", "cvodes")


@dataclass(frozen=True, eq=False)
class OdePlant:
    """A non-linear plant from text right-hand sides, ready for CasADi simulation.

    Build one with :meth:`from_expressions`; the fields hold the checked parts.

    Attributes
    ----------
    state_names, input_names, output_names : tuple of str
        Names in the order of the state, input and output vectors.
    rhs : tuple of Expression
        One per state: ``x'`` (continuous) or ``x(k+1)`` (discrete), of states, inputs and
        parameters.
    output_expressions : tuple of Expression
        One per output, of states, inputs and parameters.
    parameters : mapping of str to float
        Parameter values, built into the graphs as constants.
    initial_state : (nx,) ndarray
        State at the start of every trial.
    dt : float
        Sample time in seconds.
    continuous : bool
        True: ``rhs`` are time derivatives, integrated by RK4; False: next-state maps.
    substeps : int
        RK4 steps per sample (continuous plants only; ignored for discrete ones).
    integrator : {"rk4", "cvodes"}
        Fixed-step RK4 with ``substeps`` (default), or adaptive CVODES with relative and
        absolute tolerances ``tolerance`` (continuous plants only).
    tolerance : float
        CVODES relative and absolute tolerance (``integrator="cvodes"`` only).
    name : str
        What it is (for reports and CasADi function names).
    """

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    rhs: tuple = field(repr=False)
    output_expressions: tuple = field(repr=False)
    parameters: Mapping[str, float] = field(default_factory=dict)
    initial_state: np.ndarray = field(default=None, repr=False)
    dt: float = 1.0
    continuous: bool = True
    substeps: int = 4
    integrator: str = "rk4"
    tolerance: float = 1e-10
    name: str = "plant"
    path: str | None = field(default=None, repr=False)
    _trial_functions: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        path = self.path or self.name
        _check_dt(self.dt, path=f"{path}.dt")
        _check_substeps(self.substeps, path=f"{path}.substeps")
        if self.integrator not in INTEGRATORS:
            raise SpecError(f"expected one of {', '.join(INTEGRATORS)}, got {self.integrator!r}",
                            path=f"{path}.integrator")
        if self.integrator == "cvodes" and not self.continuous:
            raise SpecError("the cvodes integrator integrates continuous plants; a discrete plant "
                            "(domain: discrete) has no integrator", path=f"{path}.integrator")
        if not (isinstance(self.tolerance, numbers.Real) and 0 < self.tolerance < 1):
            raise SpecError(f"expected a tolerance in (0, 1), got {self.tolerance!r}", path=f"{path}.tolerance")
        x0 = np.zeros(self.nx) if self.initial_state is None else np.asarray(self.initial_state, dtype=float)
        if x0.shape != (self.nx,):
            raise DimensionError(f"{path}.initial_state: expected shape ({self.nx},), got {x0.shape}")
        x0 = x0.copy()
        x0.setflags(write=False)
        object.__setattr__(self, "initial_state", x0)
        object.__setattr__(self, "parameters", MappingProxyType(dict(self.parameters)))

    # ----------------------------------------------------------------------------------------
    # Construction from text
    # ----------------------------------------------------------------------------------------

    @classmethod
    def from_expressions(cls, *, states: dict[str, str], inputs: list[str], outputs: dict[str, str],
                         parameters: dict[str, float] | None = None,
                         initial_state: dict[str, float] | None = None, dt: float,
                         continuous: bool = True, substeps: int = 4, integrator: str = "rk4",
                         tolerance: float = 1e-10, name: str = "plant",
                         path: str | None = None) -> OdePlant:
        """Build a plant from right-hand sides and output equations given as text.

        Parameters
        ----------
        states : dict of str to str
            State name -> right-hand side, e.g. ``{"th": "w", "w": "-g/l*sin(th) + u"}``:
            ``x'`` if ``continuous``, else ``x(k+1)``. The order fixes the state vector.
        inputs : list of str
            Input names, in the order of the input vector; each must be used somewhere.
        outputs : dict of str to str
            Output name -> expression of states, inputs and parameters.
        parameters : dict of str to float, optional
            Named constants the expressions may use.
        initial_state : dict of str to float, optional
            State name -> value at the start of every trial (missing states start at 0).
        dt : float
            Sample time in seconds, > 0.
        continuous : bool
            True: ODE integrated by RK4 with ``substeps`` steps per sample, zero-order-hold
            input; False: difference equation.
        substeps : int
            RK4 steps per sample, >= 1.
        integrator : {"rk4", "cvodes"}
            Integration over one sample of a continuous plant (see the module docstring).
        tolerance : float
            CVODES relative and absolute tolerance.
        name : str
            Plant name; CasADi function names derive from it.
        path : str, optional
            Spec key path prefixed to error messages (default: ``name``), e.g. errors in the
            right-hand side of state ``x2`` read ``plant.states.x2: ...``.

        Returns
        -------
        OdePlant

        Raises
        ------
        SpecError
            On unknown or clashing names, invalid expressions (with the key path), an unused
            input, a non-finite parameter or initial value, ``dt <= 0`` or ``substeps < 1``.
        """
        from optilc.spec.expressions import CONSTANTS, FUNCTIONS, parse

        path = path or name
        parameters = dict(parameters or {})
        initial_state = dict(initial_state or {})
        state_names = _names(states, kind="states", path=f"{path}.states", mapping=True)
        input_names = _names(inputs, kind="inputs", path=f"{path}.inputs", mapping=False)
        output_names = _names(outputs, kind="outputs", path=f"{path}.outputs", mapping=True)
        parameter_names = _names(parameters, kind="parameters", path=f"{path}.parameters",
                                 mapping=True, allow_empty=True)
        _check_dt(dt, path=f"{path}.dt")
        _check_substeps(substeps, path=f"{path}.substeps")

        # Each name is one variable of the expressions: it must be an identifier, distinct
        # across states, inputs and parameters, and not a function or constant of expr.py.
        owner: dict[str, str] = {}
        for kind, names in (("states", state_names), ("inputs", input_names), ("parameters", parameter_names)):
            for variable in names:
                where = f"{path}.{kind}"
                if not variable.isidentifier():
                    raise SpecError(f"expected a name (letters, digits, _), got {variable!r}", path=where)
                if variable in FUNCTIONS or variable in CONSTANTS:
                    raise SpecError(f"name {variable!r} clashes with a function or constant of expressions; "
                                    "choose another name", path=where)
                if variable in owner:
                    raise SpecError(f"name {variable!r} is used both in {owner[variable]} and in {kind}; "
                                    "names must be distinct", path=where)
                owner[variable] = kind

        values = {}
        for key, value in parameters.items():
            values[key] = _finite(value, path=f"{path}.parameters.{key}")
        unknown = sorted(set(initial_state) - set(state_names))
        if unknown:
            raise SpecError(f"initial values for {', '.join(map(repr, unknown))}, which are not states "
                            f"(states: {', '.join(state_names)})", path=f"{path}.initial_state")
        x0 = [_finite(initial_state.get(s, 0.0), path=f"{path}.initial_state.{s}") for s in state_names]

        variables = (*state_names, *input_names, *parameter_names)
        rhs = tuple(parse(_text(states[s], path=f"{path}.states.{s}"), variables=variables,
                          path=f"{path}.states.{s}") for s in state_names)
        output_expressions = tuple(parse(_text(outputs[y], path=f"{path}.outputs.{y}"), variables=variables,
                                         path=f"{path}.outputs.{y}") for y in output_names)
        used = set().union(*(e.names for e in (*rhs, *output_expressions)))
        unused = [u for u in input_names if u not in used]
        if unused:
            raise SpecError(f"input {', '.join(map(repr, unused))} is used in no right-hand side or output "
                            "expression, so it cannot act on the plant; use it or remove it",
                            path=f"{path}.inputs")
        return cls(state_names=state_names, input_names=input_names, output_names=output_names,
                   rhs=rhs, output_expressions=output_expressions, parameters=values,
                   initial_state=np.array(x0), dt=float(dt), continuous=bool(continuous),
                   substeps=substeps, integrator=integrator, tolerance=float(tolerance), name=name, path=path)

    @classmethod
    def from_spec(cls, model, *, dt: float, continuous: bool, name: str, path: str,
                  variables: dict[str, float]) -> OdePlant:
        """From an ``ode`` section (``variables`` unused: ode plants name their own parameters)."""
        return cls.from_expressions(
            states=dict(model.states), inputs=list(model.inputs), outputs=dict(model.outputs),
            parameters=dict(model.parameters), initial_state=dict(model.initial_state), dt=dt, continuous=continuous,
            substeps=model.substeps, integrator=model.integrator, tolerance=model.tolerance, name=name, path=path)

    def with_substeps(self, substeps: int) -> OdePlant:
        """The same plant integrated with ``substeps`` RK4 steps per sample."""
        return dataclasses.replace(self, substeps=substeps, _trial_functions={})

    # ----------------------------------------------------------------------------------------
    # The plant interface of the simulator
    # ----------------------------------------------------------------------------------------

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    @property
    def ny(self) -> int:
        return len(self.output_names)

    @property
    def x0(self) -> np.ndarray:
        """(nx,) initial state of every trial."""
        return self.initial_state.copy()

    def with_integrator(self, integrator: str, *, tolerance: float | None = None) -> OdePlant:
        """The same plant integrated by ``integrator`` ("rk4" or "cvodes")."""
        return dataclasses.replace(self, integrator=integrator,
                                   tolerance=self.tolerance if tolerance is None else tolerance,
                                   _trial_functions={})

    @property
    def symbolic(self) -> str:
        """CasADi symbol type the simulator must use: "SX", or "MX" when CVODES is in the graph."""
        return "MX" if self.continuous and self.integrator == "cvodes" else "SX"

    @property
    def description(self) -> str:
        how = ("difference equation" if not self.continuous else
               f"continuous ODE, CVODES (tolerance {self.tolerance:g}) over each sample"
               if self.integrator == "cvodes" else f"continuous ODE, RK4 with {self.substeps} sub-steps per sample")
        return f"non-linear plant ({self.nx} states), {how}, dt = {self.dt:g} s"

    @cached_property
    def _symbols(self):
        """(x, u, f(x, u), h(x, u)): SX state and input and the built expressions."""
        import casadi as ca

        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu)
        values = {**self.parameters,
                  **{s: x[i] for i, s in enumerate(self.state_names)},
                  **{s: u[i] for i, s in enumerate(self.input_names)}}

        def build(expression):
            return ca.SX(expression.to_casadi(**{n: values[n] for n in expression.names}))

        f = ca.vertcat(*(build(e) for e in self.rhs))
        h = ca.vertcat(*(build(e) for e in self.output_expressions))
        return x, u, f, h

    @property
    def feedthrough(self) -> bool:
        """True when an output depends on the input at the same sample (checked in CasADi)."""
        import casadi as ca

        _, u, _, h = self._symbols
        return bool(ca.depends_on(h, u))

    @cached_property
    def vector_field(self):
        """CasADi Function ``(x, u) -> f(x, u)``: ``x'`` (continuous) or ``x(k+1)`` (discrete)."""
        import casadi as ca

        x, u, f, _ = self._symbols
        return ca.Function(f"{self.name}_rhs", [x, u], [f], ["x", "u"], ["f"])

    @cached_property
    def transition(self):
        """CasADi Function ``(x, u) -> x_next`` over one sample (RK4 with zero-order hold)."""
        import casadi as ca

        x, u, f, _ = self._symbols
        if not self.continuous:
            return ca.Function(f"{self.name}_transition", [x, u], [f], ["x", "u"], ["x_next"])
        if self.integrator == "cvodes":
            return self._cvodes_transition()
        rhs = self.vector_field
        h = self.dt / self.substeps
        # Calling SX functions on SX symbols inlines them: the transition is one flat SX graph
        # (fastest to evaluate, DESIGN.md), growing linearly with substeps.
        xs = ca.SX.sym("xs", self.nx)
        k1 = rhs(xs, u)
        k2 = rhs(xs + h / 2 * k1, u)
        k3 = rhs(xs + h / 2 * k2, u)
        k4 = rhs(xs + h * k3, u)
        step = ca.Function(f"{self.name}_rk4", [xs, u], [xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        x_next = x
        for _ in range(self.substeps):
            x_next = step(x_next, u)
        return ca.Function(f"{self.name}_transition", [x, u], [x_next], ["x", "u"], ["x_next"])

    def _cvodes_transition(self):
        """CasADi Function ``(x, u) -> x_next``: CVODES over one sample, input held (MX graph)."""
        import casadi as ca

        x, u, f, _ = self._symbols
        options = {"abstol": self.tolerance, "reltol": self.tolerance, "max_num_steps": 100_000}
        sample = ca.integrator(f"{self.name}_cvodes", "cvodes", {"x": x, "p": u, "ode": f}, 0.0, self.dt, options)
        xm, um = ca.MX.sym("x", self.nx), ca.MX.sym("u", self.nu)
        return ca.Function(f"{self.name}_transition", [xm, um], [sample(x0=xm, p=um)["xf"]], ["x", "u"], ["x_next"])

    def linearise(self, x: np.ndarray | None = None, u: np.ndarray | None = None):
        """Exact Jacobians of the one-sample map and of the output at ``(x, u)``.

        Returns ``(A, B, C, D)`` with ``A = d x_next / d x``, ``B = d x_next / d u``,
        ``C = d y / d x``, ``D = d y / d u``, from CasADi automatic differentiation of the
        transition the simulator runs (so the RK4 sub-steps or CVODES are included, not the
        continuous vector field discretised a second way).

        Parameters
        ----------
        x : (nx,) ndarray, optional
            State (default: the initial state).
        u : (nu,) ndarray, optional
            Input (default: zero).

        Returns
        -------
        A : (nx, nx) ndarray
        B : (nx, nu) ndarray
        C : (ny, nx) ndarray
        D : (ny, nu) ndarray
        """
        import casadi as ca

        x = self.initial_state if x is None else np.asarray(x, dtype=float).reshape(self.nx)
        u = np.zeros(self.nu) if u is None else np.asarray(u, dtype=float).reshape(self.nu)
        kind = ca.MX if self.symbolic == "MX" else ca.SX
        xs, us = kind.sym("x", self.nx), kind.sym("u", self.nu)
        x_next, y = self.transition(xs, us), self.output(xs, us)
        jacobians = ca.Function("jacobians", [xs, us], [ca.jacobian(x_next, xs), ca.jacobian(x_next, us),
                                                         ca.jacobian(y, xs), ca.jacobian(y, us)])
        A, B, C, D = (np.asarray(m, dtype=float) for m in jacobians(x, u))
        for name, matrix in zip("ABCD", (A, B, C, D)):
            if not np.all(np.isfinite(matrix)):
                raise SolverFailure(f"{self.name}: the linearisation's {name} matrix at the initial state "
                                    "is not finite")
        return A, B, C, D

    @cached_property
    def system(self):
        """python-control discrete system: the linearisation at the initial state, zero input.

        This is the model the lifted analysis (Markov parameters, certificates) of a non-linear
        plant uses; it is exact only for small deviations from the initial state.
        """
        import control

        return control.ss(*self.linearise(), self.dt)

    @cached_property
    def output(self):
        """CasADi Function ``(x, u) -> y``."""
        import casadi as ca

        x, u, _, h = self._symbols
        return ca.Function(f"{self.name}_output", [x, u], [h], ["x", "u"], ["y"])

    # ----------------------------------------------------------------------------------------
    # Open-loop simulation
    # ----------------------------------------------------------------------------------------

    def trial_function(self, samples: int):
        """Compiled CasADi function ``(x0, U) -> (X_next, Y)`` over ``samples`` samples (cached).

        ``U`` is (nu, N); ``Y`` is (ny, N) with ``Y[:, k] = output(x(k), u(k))``. A long trial of
        a fixed-step plant is native code (:func:`optilc.models.compiled.native_function`: when
        instructions x samples reach its threshold, cached on disk); CVODES stays on the VM.
        """
        import casadi as ca

        if samples not in self._trial_functions:
            from optilc.models.compiled import native_function, trial_work

            kind = ca.MX if self.symbolic == "MX" else ca.SX
            x, u = kind.sym("x", self.nx), kind.sym("u", self.nu)
            step = ca.Function(f"{self.name}_sample", [x, u], [self.transition(x, u), self.output(x, u)],
                               ["x", "u"], ["x_next", "y"])
            trial = step.mapaccum(f"{self.name}_trial", samples)
            if self.symbolic != "MX":
                trial, _ = native_function(trial, work=trial_work(step, samples))
            self._trial_functions[samples] = trial
        return self._trial_functions[samples]

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Open-loop response from ``x0`` in one compiled call (no Python loop over samples).

        Parameters
        ----------
        u : (N, nu) ndarray
            Input, held constant over each sample; (N,) is accepted when nu == 1.

        Returns
        -------
        (N, ny) ndarray
            Output ``y(k) = h(x(k), u(k))``, sample k at time k*dt.

        Raises
        ------
        DimensionError
            If ``u`` does not have nu columns.
        SolverFailure
            If the simulation gives non-finite values (an unstable plant, or RK4 unstable at
            this step size: raise ``substeps``).
        """
        u = np.asarray(u, dtype=float)
        if u.ndim == 1 and self.nu == 1:
            u = u[:, None]
        if u.ndim != 2 or u.shape[1] != self.nu:
            raise DimensionError(f"u: expected shape (N, {self.nu}), got {u.shape}")
        _, y = self.trial_function(u.shape[0])(self.initial_state, u.T)
        y = np.asarray(y, dtype=float).reshape(self.ny, u.shape[0]).T
        if not np.all(np.isfinite(y)):
            raise SolverFailure(f"{self.name}: the open-loop simulation produced non-finite values "
                                f"(unstable plant, or RK4 unstable at {self.substeps} sub-steps per "
                                "sample: raise substeps)")
        return y


# --------------------------------------------------------------------------------------------
# Checkers
# --------------------------------------------------------------------------------------------


def _names(collection, *, kind: str, path: str, mapping: bool, allow_empty: bool = False) -> tuple[str, ...]:
    expected = "a mapping of name to expression" if mapping and kind != "parameters" else (
        "a mapping of name to number" if mapping else "a list of names")
    if mapping and not isinstance(collection, Mapping):
        raise SpecError(f"expected {expected}, got {type(collection).__name__} {collection!r}", path=path)
    if not mapping and (isinstance(collection, (str, Mapping)) or not hasattr(collection, "__iter__")):
        raise SpecError(f"expected {expected}, got {type(collection).__name__} {collection!r}", path=path)
    names = tuple(collection)
    if not names and not allow_empty:
        raise SpecError(f"expected at least one entry in {kind}, got none", path=path)
    for name in names:
        if not isinstance(name, str):
            raise SpecError(f"expected names as strings, got {type(name).__name__} {name!r}", path=path)
    if len(set(names)) != len(names):
        duplicates = sorted({n for n in names if names.count(n) > 1})
        raise SpecError(f"names must be distinct, got {', '.join(map(repr, duplicates))} more than once",
                        path=path)
    return names


def _text(value, *, path: str) -> str:
    """Expression text; a plain number stands for a constant expression."""
    if isinstance(value, str):
        return value
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        return repr(_finite(value, path=path))
    raise SpecError(f"expected an expression as a string (or a number), got {type(value).__name__} {value!r}",
                    path=path)


def _finite(value, *, path: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise SpecError(f"expected a finite number, got {value!r}", path=path)
    return float(value)


def _check_dt(dt, *, path: str) -> None:
    if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, numbers.Real) or not math.isfinite(dt) or dt <= 0:
        raise SpecError(f"expected a positive sample time in seconds, got {dt!r}", path=path)


def _check_substeps(substeps, *, path: str) -> None:
    if isinstance(substeps, (bool, np.bool_)) or not isinstance(substeps, numbers.Integral) or substeps < 1:
        raise SpecError(f"expected an integer number of RK4 sub-steps >= 1, got {substeps!r}", path=path)
