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
from optilc.spec.sizes import MAX_MARKOV

__all__ = ["LinearPlant", "coefficients", "discretise", "from_markov", "from_roots", "from_state_space",
           "from_transfer_function", "matrix_entries"]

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
    #: Build the CasADi step from sparse matrices (a long FIR shift register: O(states) to build, not O(states^2)).
    sparse: bool = field(default=False, repr=False)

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
        """From a ``transfer_function``, ``state_space`` or inline ``markov`` section (text entries: task variables)."""
        if model.kind == "markov":
            return _inline_markov(model, dt=dt, name=name, path=path)
        if model.kind == "transfer_function":
            num = coefficients(model.num, variables, path=f"{path}.num")
            den = coefficients(model.den, variables, path=f"{path}.den")
            return from_transfer_function(num, den, dt=dt, continuous=continuous, method=model.method, name=name,
                                          path=path)
        A, B, C = (matrix_entries(getattr(model, key), variables, path=f"{path}.{key}") for key in "ABC")
        D = None if model.D is None else matrix_entries(model.D, variables, path=f"{path}.D")
        return from_state_space(A, B, C, D, dt=dt, continuous=continuous, method=model.method, name=name, path=path)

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
        matrix = self._casadi_matrix
        return ca.Function(f"{self.name}_transition", [x, u], [ca.mtimes(matrix(a), x) + ca.mtimes(matrix(b), u)],
                           ["x", "u"], ["x_next"])

    @cached_property
    def output(self):
        """CasADi Function ``(x, u) -> C x + D u``."""
        import casadi as ca

        _, _, c, d = self.matrices
        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu)
        matrix = self._casadi_matrix
        return ca.Function(f"{self.name}_output", [x, u], [ca.mtimes(matrix(c), x) + ca.mtimes(matrix(d), u)],
                           ["x", "u"], ["y"])

    def _casadi_matrix(self, values: np.ndarray):
        """A CasADi DM of ``values``: dense, or only its non-zeros when :attr:`sparse` (same expressions either way)."""
        import casadi as ca

        if not self.sparse:
            return ca.DM(values)
        from scipy.sparse import csc_matrix

        return ca.DM(csc_matrix(values))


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


def _inline_markov(model, *, dt: float, name: str, path: str) -> LinearPlant:
    """A ``markov`` section's inline parameters: a SISO list, or rows of outputs x inputs numbers (row-major)."""
    if isinstance(model.markov, str):
        raise SpecError(f"the Markov parameters are in the file {model.markov!r}: build the plant with "
                        "optilc.design.plants.build, which reads it", path=f"{path}.markov")
    ny, nu = model.outputs, model.inputs
    rows = isinstance(model.markov[0], tuple)
    width = len(model.markov[0]) if rows else 1
    if width != ny * nu:
        got = f"rows of {width} numbers" if rows else "a list of numbers (a SISO model's h_0, h_1, ...)"
        raise SpecError(f"expected one row of outputs x inputs = {ny} x {nu} = {ny * nu} numbers per lag (h_k "
                        f"row-major), got {got}", path=f"{path}.markov")
    blocks = np.asarray(model.markov, dtype=float).reshape(-1, ny, nu)
    return from_markov(blocks, dt=dt, name=name, path=path)


def from_markov(markov, *, dt: float, name: str = "plant", path: str | None = None,
                source: str | None = None) -> LinearPlant:
    """A discrete FIR :class:`LinearPlant` whose Markov parameters are ``markov``: a shift register of the input.

    For ``h_0 .. h_{K-1}`` (each ny x nu) the state holds the last ``K - 1`` inputs,

        x(k) = [u(k-1); u(k-2); ...; u(k-K+1)],    x(k+1) = S x(k) + [I; 0; ...; 0] u(k),
        y(k) = [h_1 h_2 ... h_{K-1}] x(k) + h_0 u(k),

    ``(K-1) nu`` states, all poles at z = 0, and ``D = h_0`` (feedthrough only when ``h_0 != 0``),
    so its Markov parameters are exactly the given ones and zero beyond: the lifted ``H`` of the
    plant is the block Toeplitz matrix of ``markov``. Trailing all-zero blocks are dropped from
    the realisation (not from the description); a single block ``h_0`` gets one zero lag so the
    model has a state.

    Parameters
    ----------
    markov : (K,) or (K, ny, nu) array_like
        Markov parameters ``h_0, h_1, ...``; finite, not all zero.
    dt : float
        Sample time, s.
    source : str, optional
        Where the parameters came from (a file name), for the description.

    Returns
    -------
    LinearPlant
        Its ``description`` says "FIR model of K Markov parameters"; CasADi steps built sparse.

    Raises
    ------
    DimensionError
        ``markov`` not (K,) or (K, ny, nu).
    SpecError
        At ``path``, non-finite or all-zero parameters.
    """
    import control

    where = path or name
    blocks = np.asarray(markov, dtype=float)
    blocks = blocks.reshape(-1, 1, 1) if blocks.ndim == 1 else blocks
    if blocks.ndim != 3 or 0 in blocks.shape:
        raise DimensionError(f"{where}.markov: expected Markov parameters of shape (K,) or (K, ny, nu), got "
                             f"{np.shape(markov)}")
    if not np.all(np.isfinite(blocks)):
        raise SpecError("expected finite Markov parameters, got NaN or inf", path=f"{where}.markov")
    nonzero = np.flatnonzero(np.any(blocks.reshape(blocks.shape[0], -1) != 0, axis=1))
    if nonzero.size == 0:
        raise SpecError("expected at least one non-zero Markov parameter, got only zeros", path=f"{where}.markov")
    count, ny, nu = blocks.shape
    if (count - 1) * nu > MAX_MARKOV:
        raise SpecError(f"expected an FIR model of at most {MAX_MARKOV} states ((K - 1) x inputs), got {count} "
                        f"Markov parameters of {nu} input(s), {(count - 1) * nu} states (docs/spec.md, 'Size limits')",
                        path=f"{where}.markov")
    kept = np.concatenate([blocks[: max(int(nonzero[-1]) + 1, 2)], np.zeros((max(0, 2 - count), ny, nu))])
    lags = kept.shape[0] - 1
    a = np.eye(lags * nu, k=-nu)
    b = np.zeros((lags * nu, nu))
    b[:nu] = np.eye(nu)
    c = kept[1:].transpose(1, 0, 2).reshape(ny, lags * nu)  # [h_1 h_2 ... h_{K-1}]
    d = kept[0]
    words = f"FIR model of {count} Markov parameters" + (f" ({source})" if source else "")
    channels = "" if (ny, nu) == (1, 1) else f", {ny} x {nu}"
    return LinearPlant(control.ss(a, b, c, d, dt), name=name, description=f"{words}{channels}, dt = {dt:g} s",
                       sparse=True)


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


def matrix_entries(rows, variables: dict[str, float], *, path: str) -> list[list[float]]:
    """A state-space matrix (a list of rows) with text entries evaluated as expressions of task variables.

    The key path of entry (i, j) is ``{path}[i][j]`` (e.g. ``plant.A[1][0]``), as in :func:`coefficients`.
    """
    return [coefficients(row, variables, path=f"{path}[{index}]") for index, row in enumerate(rows)]
