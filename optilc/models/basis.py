"""Regressors for a parameterised feed-forward ``u_ff = Psi theta`` ([SA] 5.4.3).

A parameterised feed-forward restricts the learned input to the span of a few columns,

    u_ff(t_j) = sum_i theta_i psi_i(t_j),        Psi : (N, p),  Psi[j, i] = psi_i(t_j),

and each trial refits theta by least squares to the unconstrained target
``u_des = u_k + A e_k`` (ILC-NOTES section 3, last item). Few columns smooth the learned
action and generalise to other tasks: columns built from the reference scale with it, and a
column multiplied by a task variable (``scale_by``, e.g. a payload mass) schedules the
feed-forward on that variable.

Each regressor is a frozen dataclass that validates its arguments when it is built (raising
:class:`~optilc.errors.SpecError` without a key path; the spec layer adds it) and contributes
``m`` columns on a :class:`BasisContext` (time grid, sample time, reference, task variables):

=====================  ===================================================  ==================
regressor              columns                                              m
=====================  ===================================================  ==================
:class:`Constant`      1                                                    1
:class:`Polynomial`    (t/T)^1 ... (t/T)^n, T = t[-1] (and 1)               n (+1)
:class:`Exponential`   exp(-a t)                                            1
:class:`PowerExponential`  t^n exp(-a t)                                    1
:class:`Gaussian`      exp(-(t - c)^2 / (2 w^2)) per centre c               len(centres)
:class:`BSpline`       clamped B-spline basis on the knots                  len(knots)+deg-1
:class:`Fourier`       cos(w t), sin(w t) per frequency w                   2 len(freqs)
:class:`Reference`     r, r', r'' or r''' by central differences            1
:class:`UserExpression`  a safe expression of t, k and the task variables   1
:class:`FilterRegressor`  s^i / prod(s - p) applied to r, i = 0..m          m + 1
=====================  ===================================================  ==================

:func:`basis_matrix` stacks the columns into Psi, :func:`basis_names` names them, and
:func:`conditioning` tells whether the least-squares fit is well posed (rank, condition
number, which columns depend on earlier ones).

Example 5.2 of [SA] uses ``[Exponential(0.3), Constant(), PowerExponential(1, 0.6)]`` on
``t = 1.5 k``, ``k = 0 ... 59`` (ILC-NOTES section 8).
"""

from __future__ import annotations

import ast
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.spec.expressions import CONSTANTS, FUNCTIONS, MAX_LENGTH, parse

__all__ = [
    "BSpline",
    "BasisConditioning",
    "BasisContext",
    "Constant",
    "Exponential",
    "FilterRegressor",
    "Fourier",
    "Gaussian",
    "Polynomial",
    "PowerExponential",
    "Reference",
    "Regressor",
    "UserExpression",
    "basis_matrix",
    "basis_names",
    "conditioning",
]

#: Highest derivative of the reference that :class:`Reference` computes.
MAX_REFERENCE_DERIVATIVE = 3

#: Relative tolerance on the spacing of ``BasisContext.t`` against ``dt``.
_SPACING_RTOL = 1e-6

#: Relative distance under which two poles count as a conjugate pair.
_CONJUGATE_RTOL = 1e-9


# --------------------------------------------------------------------------------------------
# Shared checkers (each message says what was expected and what came)
# --------------------------------------------------------------------------------------------


def _real(value: object, what: str) -> float:
    """A finite real number, or SpecError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise SpecError(f"{what}: expected a finite real number, got "
                        f"{type(value).__name__} {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise SpecError(f"{what}: expected a finite real number, got {value!r}")
    return number


def _positive(value: object, what: str) -> float:
    number = _real(value, what)
    if number <= 0:
        raise SpecError(f"{what}: expected a positive number, got {value!r}")
    return number


def _integer(value: object, what: str, *, minimum: int, maximum: int | None = None) -> int:
    """An int in [minimum, maximum], or SpecError (bools and floats such as 2.0 are refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise SpecError(f"{what}: expected an integer, got {type(value).__name__} {value!r}")
    number = int(value)
    if number < minimum or (maximum is not None and number > maximum):
        expected = f"an integer >= {minimum}" if maximum is None else (
            f"an integer from {minimum} to {maximum}")
        raise SpecError(f"{what}: expected {expected}, got {number}")
    return number


def _reals(values: object, what: str, *, distinct: bool = True) -> tuple[float, ...]:
    """A non-empty tuple of finite reals (optionally distinct), or SpecError."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise SpecError(f"{what}: expected a non-empty list of numbers, got "
                        f"{type(values).__name__} {values!r}")
    numbers_ = tuple(_real(value, f"{what}[{i}]") for i, value in enumerate(values))
    if not numbers_:
        raise SpecError(f"{what}: expected a non-empty list of numbers, got an empty list")
    if distinct and len(set(numbers_)) != len(numbers_):
        repeated = sorted({x for x in numbers_ if numbers_.count(x) > 1})
        raise SpecError(f"{what}: expected distinct values (a repeated value gives a repeated "
                        f"column), got {_g(repeated[0])} more than once")
    return numbers_


def _g(x: float) -> str:
    """Short number text for names: 0.3 -> '0.3', 2.0 -> '2'."""
    return f"{x:.6g}"


def _exp_text(rate: float) -> str:
    """Name of exp(-rate t): 'exp(-0.3 t)', 'exp(0.2 t)' for a negative rate, '1' for 0."""
    if rate == 0:
        return "1"
    return f"exp({_g(-rate)} t)"


# --------------------------------------------------------------------------------------------
# Context
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BasisContext:
    """What regressors are evaluated on: the task's time grid, reference and variables.

    Parameters
    ----------
    t : (N,) array_like
        Sample times in seconds, uniformly spaced by ``dt`` (typically ``dt * arange(N)``).
    dt : float
        Sample time in seconds.
    reference : (N,) or (N, 1) array_like
        The sampled reference r(t_j) of the task (stored as (N,)).
    variables : mapping of str to float
        Task variables (e.g. ``{"mass": 2.0}``) that :class:`UserExpression` may use and
        ``scale_by`` may name.

    Raises
    ------
    SpecError
        If ``dt`` is not positive, ``t`` is empty, not finite, or not spaced by ``dt``
        (relative tolerance 1e-6), the reference is not finite, or a variable is not a finite
        number or its name is not an identifier.
    DimensionError
        If ``t`` is not one-dimensional or the reference does not have one value per sample.

    Notes
    -----
    The arrays are copied and made read-only, and ``variables`` becomes a read-only mapping,
    so a context cannot change under a basis matrix built on it.
    """

    t: np.ndarray
    dt: float
    reference: np.ndarray
    variables: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        dt = _positive(self.dt, "BasisContext.dt")
        t = np.array(self.t, dtype=float)
        if t.ndim != 1:
            raise DimensionError(f"BasisContext.t: expected a one-dimensional array of times, "
                                 f"got shape {t.shape}")
        if t.size == 0:
            raise SpecError("BasisContext.t: expected at least one sample, got none")
        if not np.all(np.isfinite(t)):
            raise SpecError("BasisContext.t: expected finite times, got a non-finite value")
        if t.size > 1 and not np.allclose(np.diff(t), dt, rtol=_SPACING_RTOL, atol=0.0):
            spacing = np.diff(t)
            raise SpecError(f"BasisContext.t: expected times spaced by dt = {_g(dt)} s, got "
                            f"spacings from {_g(spacing.min())} to {_g(spacing.max())} s")
        reference = np.array(self.reference, dtype=float)
        if reference.ndim == 2 and reference.shape[1] == 1:
            reference = reference[:, 0]
        if reference.shape != t.shape:
            raise DimensionError(f"BasisContext.reference: expected shape ({t.size},) (one value "
                                 f"per sample of a single-output task), got {reference.shape}")
        if not np.all(np.isfinite(reference)):
            raise SpecError("BasisContext.reference: expected finite values, got a non-finite one")
        if not isinstance(self.variables, Mapping):
            raise SpecError(f"BasisContext.variables: expected a mapping of names to numbers, "
                            f"got {type(self.variables).__name__}")
        variables = {}
        for name, value in self.variables.items():
            if not isinstance(name, str) or not name.isidentifier():
                raise SpecError(f"BasisContext.variables: expected identifiers as names, got "
                                f"{name!r}")
            variables[name] = _real(value, f"BasisContext.variables.{name}")
        t.setflags(write=False)
        reference.setflags(write=False)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "reference", reference)
        object.__setattr__(self, "variables", MappingProxyType(variables))

    @property
    def samples(self) -> int:
        """N, the number of samples."""
        return int(self.t.shape[0])

    @property
    def k(self) -> np.ndarray:
        """(N,) sample indices 0 ... N-1."""
        return np.arange(self.samples)


# --------------------------------------------------------------------------------------------
# Regressors
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Regressor(ABC):
    """Base of the regressors: a group of columns of Psi, optionally scaled by a task variable.

    Parameters
    ----------
    scale_by : str or None
        Name of a task variable (``BasisContext.variables``) that multiplies every column of
        this regressor in :func:`basis_matrix`, e.g. ``"mass"`` to schedule the feed-forward
        on the payload. None: no scaling. Keyword-only in every subclass.
    """

    scale_by: str | None = field(default=None, kw_only=True)

    def __post_init__(self):
        if self.scale_by is not None and (
                not isinstance(self.scale_by, str) or not self.scale_by.isidentifier()):
            raise SpecError(f"{type(self).__name__}.scale_by: expected the name of a task "
                            f"variable or None, got {self.scale_by!r}")
        self._validate()

    def _validate(self) -> None:
        """Check and normalise the subclass's fields (raise SpecError)."""

    def _set(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)

    @abstractmethod
    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, m) columns on ``context``, before ``scale_by`` is applied."""

    @abstractmethod
    def names(self) -> list[str]:
        """One readable name per column (m names)."""


@dataclass(frozen=True)
class Constant(Regressor):
    """The constant column ``psi(t) = 1``.

    Returns one column of ones from :meth:`columns`.
    """

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, 1) ones."""
        return np.ones((context.samples, 1))

    def names(self) -> list[str]:
        return ["1"]


@dataclass(frozen=True)
class Polynomial(Regressor):
    """Normalised monomials ``(t/T)^n``, n = 1 ... degree, with ``T = t[-1]``.

    Parameters
    ----------
    degree : int
        Highest power, >= 1.
    include_constant : bool, keyword-only
        Also give the column 1 (first), so the columns are ``1, (t/T), ..., (t/T)^degree``.

    Notes
    -----
    Raw powers ``t^n`` on a grid up to 88.5 s (Example 5.2) span 10^{2n} in scale and make
    Psi'Psi ill-conditioned for even moderate degrees; dividing by T keeps every column in
    [0, 1] on a grid starting at 0. The span, and so the fitted feed-forward, is the same.
    Monomials are still nearly collinear for high degrees (Hilbert-like Psi'Psi); prefer
    :class:`BSpline` beyond degree 5 or so.
    """

    degree: int
    include_constant: bool = field(default=False, kw_only=True)

    def _validate(self) -> None:
        self._set("degree", _integer(self.degree, "Polynomial.degree", minimum=1))
        if not isinstance(self.include_constant, (bool, np.bool_)):
            raise SpecError(f"Polynomial.include_constant: expected true or false, got "
                            f"{self.include_constant!r}")
        self._set("include_constant", bool(self.include_constant))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, degree [+1]) columns ``[1,] (t/T)^1 ... (t/T)^degree``.

        Raises
        ------
        SpecError
            If ``T = t[-1]`` is not positive (the normalisation needs it).
        """
        horizon = context.t[-1]
        if horizon <= 0:
            raise SpecError(f"Polynomial: normalises time by T = t[-1], which must be positive; "
                            f"got T = {_g(horizon)} s")
        powers = np.arange(0 if self.include_constant else 1, self.degree + 1)
        return (context.t / horizon)[:, None] ** powers[None, :]

    def names(self) -> list[str]:
        monomials = [f"(t/T)^{n}" for n in range(1, self.degree + 1)]
        return (["1"] if self.include_constant else []) + monomials


@dataclass(frozen=True)
class Exponential(Regressor):
    """``psi(t) = exp(-rate t)``.

    Parameters
    ----------
    rate : float
        Decay rate in 1/s (finite; a negative rate gives a growing exponential, which is
        legitimate on a finite horizon but may overflow on long ones).
    """

    rate: float

    def _validate(self) -> None:
        self._set("rate", _real(self.rate, "Exponential.rate"))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, 1) column ``exp(-rate t)``."""
        return np.exp(-self.rate * context.t)[:, None]

    def names(self) -> list[str]:
        return [_exp_text(self.rate)]


@dataclass(frozen=True)
class PowerExponential(Regressor):
    """``psi(t) = t^power exp(-rate t)`` (t in seconds, not normalised).

    Parameters
    ----------
    power : int
        Power of t, >= 0 (0 is :class:`Exponential`).
    rate : float
        Decay rate in 1/s (finite). The column peaks at ``t = power / rate`` with value
        ``(power / (e rate))^power``, which is large for high powers and slow rates: the
        least-squares fit does not mind, but compare :func:`conditioning`.
    """

    power: int
    rate: float

    def _validate(self) -> None:
        self._set("power", _integer(self.power, "PowerExponential.power", minimum=0))
        self._set("rate", _real(self.rate, "PowerExponential.rate"))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, 1) column ``t^power exp(-rate t)``."""
        return (context.t ** self.power * np.exp(-self.rate * context.t))[:, None]

    def names(self) -> list[str]:
        power = f"t^{self.power}"
        return [power if self.rate == 0 else f"{power} {_exp_text(self.rate)}"]


@dataclass(frozen=True)
class Gaussian(Regressor):
    """Gaussian bumps ``psi_c(t) = exp(-(t - c)^2 / (2 width^2))``, one per centre.

    Parameters
    ----------
    centres : tuple of float
        Centres c in seconds; non-empty, distinct.
    width : float
        Standard deviation in seconds, > 0. Bumps much narrower than ``dt`` are nearly zero
        between samples and give (near-)zero columns.
    """

    centres: tuple[float, ...]
    width: float

    def _validate(self) -> None:
        self._set("centres", _reals(self.centres, "Gaussian.centres"))
        self._set("width", _positive(self.width, "Gaussian.width"))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, len(centres)) columns, in the order of ``centres``."""
        offsets = context.t[:, None] - np.asarray(self.centres)[None, :]
        return np.exp(-(offsets ** 2) / (2.0 * self.width ** 2))

    def names(self) -> list[str]:
        return [f"Gaussian at {_g(c)} s (width {_g(self.width)} s)" for c in self.centres]


@dataclass(frozen=True)
class BSpline(Regressor):
    """Clamped B-spline basis of a given degree on knots in seconds.

    With the knots ``kappa_0 < ... < kappa_q`` (q + 1 = len(knots)) the knot vector is clamped
    by repeating each end knot ``degree`` more times,

        tau = (kappa_0 x (degree+1), kappa_1, ..., kappa_{q-1}, kappa_q x (degree+1)),

    which gives ``len(knots) + degree - 1`` basis functions ``B_{i,degree}`` (Cox-de Boor),
    evaluated with :meth:`scipy.interpolate.BSpline.design_matrix`.

    Parameters
    ----------
    knots : tuple of float
        Boundary and interior knots in seconds, strictly increasing, at least 2.
    degree : int, keyword-only
        Polynomial degree of each piece, >= 1 (3: cubic, C^2 joins).

    Notes
    -----
    On the closed span ``[knots[0], knots[-1]]`` the functions are non-negative and sum to 1
    (partition of unity); the right end ``t = knots[-1]`` is included (the last function is 1
    there). Outside the span every function is 0 (a B-spline has no support there), so a
    basis whose knots do not cover the task's grid gives zero rows there, and a function
    whose support holds no sample gives a zero column (:func:`conditioning` reports it).
    """

    knots: tuple[float, ...]
    degree: int = field(default=3, kw_only=True)

    def _validate(self) -> None:
        knots = _reals(self.knots, "BSpline.knots", distinct=False)
        if len(knots) < 2:
            raise SpecError(f"BSpline.knots: expected at least 2 knots (the span's ends), got "
                            f"{len(knots)}")
        steps = np.diff(knots)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0])
            raise SpecError(f"BSpline.knots: expected strictly increasing knots, got "
                            f"{_g(knots[i])} followed by {_g(knots[i + 1])} (at index {i + 1})")
        self._set("knots", knots)
        self._set("degree", _integer(self.degree, "BSpline.degree", minimum=1))

    @property
    def count(self) -> int:
        """Number of basis functions, ``len(knots) + degree - 1``."""
        return len(self.knots) + self.degree - 1

    def knot_vector(self) -> np.ndarray:
        """(len(knots) + 2 degree,) clamped knot vector tau."""
        k = self.degree
        return np.concatenate([[self.knots[0]] * k, self.knots, [self.knots[-1]] * k])

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, len(knots) + degree - 1) basis functions at the sample times."""
        from scipy.interpolate import BSpline as ScipyBSpline

        t = context.t
        values = np.zeros((t.size, self.count))
        # design_matrix refuses points outside [tau_k, tau_n] (extrapolate=False); those rows
        # stay 0. It includes the right end knot, where the last function is 1.
        inside = (t >= self.knots[0]) & (t <= self.knots[-1])
        if np.any(inside):
            design = ScipyBSpline.design_matrix(t[inside], self.knot_vector(), self.degree)
            values[inside] = design.toarray()
        return values

    def names(self) -> list[str]:
        return [f"B-spline {i} (deg {self.degree})" for i in range(self.count)]


@dataclass(frozen=True)
class Fourier(Regressor):
    """``cos(w t), sin(w t)`` for each frequency w, in that order per frequency.

    Parameters
    ----------
    frequencies : tuple of float
        Angular frequencies w in rad/s; non-empty, distinct, > 0 (w = 0 would give a constant
        and a zero column: use :class:`Constant`). Frequencies at or above the Nyquist
        frequency ``pi / dt`` alias onto lower ones on the grid.
    """

    frequencies: tuple[float, ...]

    def _validate(self) -> None:
        frequencies = _reals(self.frequencies, "Fourier.frequencies")
        for i, w in enumerate(frequencies):
            if w <= 0:
                raise SpecError(f"Fourier.frequencies[{i}]: expected a positive frequency in "
                                f"rad/s (use Constant for w = 0), got {_g(w)}")
        self._set("frequencies", frequencies)

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, 2 len(frequencies)) columns cos(w_1 t), sin(w_1 t), cos(w_2 t), ..."""
        phase = context.t[:, None] * np.asarray(self.frequencies)[None, :]
        return np.stack([np.cos(phase), np.sin(phase)], axis=2).reshape(context.samples, -1)

    def names(self) -> list[str]:
        return [f"{f}({_g(w)} t)" for w in self.frequencies for f in ("cos", "sin")]


@dataclass(frozen=True)
class Reference(Regressor):
    """The reference or one of its derivatives, by finite differences on the samples.

    The derivative of order d is ``numpy.gradient`` applied d times with spacing ``dt`` and
    ``edge_order=2``: at interior samples the second-order central difference
    ``(r_{j+1} - r_{j-1}) / (2 dt)``, whose error is ``dt^2 / 6 r'''(xi)``; at the two end
    samples the second-order one-sided differences, e.g. ``(-3 r_0 + 4 r_1 - r_2) / (2 dt)``.
    Applying it twice gives ``(r_{j+2} - 2 r_j + r_{j-2}) / (4 dt^2)`` inside, with error
    ``dt^2 / 3 r''''(xi)``.

    Parameters
    ----------
    derivative : int, keyword-only
        Order d, 0 (r itself) to 3.

    Notes
    -----
    Only the samples of r are known, so on a coarse grid (Example 5.2: dt = 1.5 s against a
    time constant of 3.3 s) the differences are rough approximations, and a discontinuous
    reference (a square wave) gives spikes of size ~1/dt^d. When r is an expression with a
    known derivative, a :class:`UserExpression` of the analytic derivative is exact.
    """

    derivative: int = field(default=0, kw_only=True)

    def _validate(self) -> None:
        self._set("derivative", _integer(self.derivative, "Reference.derivative", minimum=0,
                                         maximum=MAX_REFERENCE_DERIVATIVE))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, 1) column r^(d).

        Raises
        ------
        SpecError
            If a derivative is asked for on fewer than 3 samples (second-order differences
            need 3).
        """
        values = np.array(context.reference, dtype=float)
        if self.derivative > 0 and context.samples < 3:
            raise SpecError(f"Reference(derivative={self.derivative}): finite differences need "
                            f"at least 3 samples, got {context.samples}")
        for _ in range(self.derivative):
            values = np.gradient(values, context.dt, edge_order=2)
        return values[:, None]

    def names(self) -> list[str]:
        if self.derivative == 0:
            return ["r (reference)"]
        primes = "'" * self.derivative
        return [f"r{primes} (reference, derivative {self.derivative})"]


@dataclass(frozen=True)
class UserExpression(Regressor):
    """A column given as a safe expression of ``t`` (s), ``k`` (sample index) and the task
    variables, e.g. ``"mass * (1 - exp(-t/2))"``.

    The text is checked with :func:`optilc.expr.parse` (a whitelist of operators, functions
    and names; nothing is ever evaluated as Python). The task variables are only known in the
    context, so construction checks everything but the names of variables (syntax, operators,
    functions), and :meth:`columns` parses again with ``("t", "k", *context.variables)`` and
    rejects an unknown name, suggesting a close one.

    Parameters
    ----------
    text : str
        The expression.
    """

    text: str

    def _validate(self) -> None:
        if not isinstance(self.text, str):
            raise SpecError(f"UserExpression.text: expected an expression as a string, got "
                            f"{type(self.text).__name__} {self.text!r}")
        # Every free name counts as a variable here: this checks all but the names.
        _parse(self.text, ("t", "k", *_free_names(self.text)))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, 1) the expression evaluated at the sample times.

        Raises
        ------
        SpecError
            If the expression uses a name that is neither t, k, a task variable, a constant
            nor a function, if a task variable is named t or k or like a function or constant,
            or if the value is not finite on the grid.
        """
        names = tuple(context.variables)
        clashes = [n for n in names if n in ("t", "k") or n in FUNCTIONS or n in CONSTANTS]
        if clashes:
            raise SpecError(f"UserExpression {self.text!r}: task variable {clashes[0]!r} clashes "
                            f"with the time t, the index k or a function or constant name; "
                            f"rename it")
        expression = _parse(self.text, ("t", "k", *names))
        values = {"t": context.t, "k": context.k}
        values.update({name: context.variables[name] for name in expression.names
                       if name in context.variables})
        try:
            column = expression.evaluate(**values)
        except SpecError as error:
            raise SpecError(f"UserExpression: {error.message}") from None
        return np.array(np.broadcast_to(column, (context.samples,)), dtype=float)[:, None]

    def names(self) -> list[str]:
        return [self.text.strip()]


def _parse(text: str, variables: tuple[str, ...]):
    """:func:`optilc.expr.parse` with the message prefixed by 'UserExpression' (no key path)."""
    try:
        return parse(text, variables=variables)
    except SpecError as error:
        raise SpecError(f"UserExpression: {error.message}") from None


def _free_names(text: str) -> tuple[str, ...]:
    """Names used in ``text`` other than t, k, functions and constants (callees excluded).

    ``ast.parse`` only builds a syntax tree (no code runs). Text that does not parse gives no
    names; :func:`optilc.expr.parse` then reports the problem itself.
    """
    if len(text) > MAX_LENGTH:
        return ()
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return ()
    callees = {id(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    used = {node.id for node in ast.walk(tree)
            if isinstance(node, ast.Name) and id(node) not in callees}
    return tuple(sorted(used - {"t", "k"} - set(FUNCTIONS) - set(CONSTANTS)))


@dataclass(frozen=True)
class FilterRegressor(Regressor):
    """The reference-model heuristic of [SA] 5.4.3: the reference through a filter linear in
    its numerator coefficients.

    The feed-forward is sought as the response of

        G(s, a) = (a_0 + a_1 s + ... + a_m s^m) / prod_i (s - p_i)

    to the task's reference r. The response is linear in a, so column i (i = 0 ... m) is the
    response of ``s^i / prod_i (s - p_i)`` to r and theta = a. Each column is simulated in
    discrete time from rest: the filter is realised in state space (``control.tf`` then
    ``control.ss``), discretised by zero-order hold at ``dt`` (``control.sample_system``) and
    driven by the samples of r held over each interval (``control.forced_response``).

    Parameters
    ----------
    poles : tuple of complex or float
        Filter poles p_i in rad/s: in the open left half-plane or exactly at 0 (an
        integrator); complex poles in conjugate pairs.
    numerator_order : int
        m, the highest power of s in the numerator, ``0 <= m < len(poles)`` (strictly proper,
        so each column is the response of a filter without direct feedthrough).

    Notes
    -----
    Because every column filter is strictly proper and starts at rest, every column is 0 at
    the first sample: this regressor cannot produce a feed-forward at t[0]. The ZOH
    discretisation is exact for a reference that is constant between samples (a step);
    for a smooth r the held samples lag it by about dt/2.
    """

    poles: tuple[complex | float, ...]
    numerator_order: int

    def _validate(self) -> None:
        self._set("poles", _check_poles(self.poles))
        self._set("numerator_order", _integer(self.numerator_order,
                                              "FilterRegressor.numerator_order", minimum=0))
        if self.numerator_order >= len(self.poles):
            raise SpecError(
                f"FilterRegressor: expected a strictly proper filter, numerator_order < number "
                f"of poles ({len(self.poles)}); got numerator_order {self.numerator_order}: add "
                f"poles or lower the numerator order")

    def denominator(self) -> np.ndarray:
        """(n+1,) real coefficients of prod (s - p_i), highest power first."""
        return np.real(np.poly(np.asarray(self.poles, dtype=complex)))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, numerator_order + 1) responses of s^i / prod(s - p_i) to r, i = 0 ... m."""
        import control

        den = self.denominator()
        grid = context.dt * np.arange(context.samples)
        columns = np.empty((context.samples, self.numerator_order + 1))
        for i in range(self.numerator_order + 1):
            numerator = np.zeros(i + 1)
            numerator[0] = 1.0  # s^i
            continuous = control.ss(control.tf(numerator, den))
            discrete = control.sample_system(continuous, context.dt, method="zoh")
            response = control.forced_response(discrete, T=grid, U=context.reference)
            columns[:, i] = np.asarray(response.outputs, dtype=float).reshape(-1)
        return columns

    def names(self) -> list[str]:
        denominator = _factored_text(self.poles)
        numerators = ["1"] + [f"s^{i}" for i in range(1, self.numerator_order + 1)]
        return [f"r filtered by {num}/{denominator}" for num in numerators]


def _check_poles(poles: object) -> tuple[complex | float, ...]:
    """Validated poles: real ones as float, complex ones as exact conjugate pairs."""
    what = "FilterRegressor.poles"
    if isinstance(poles, (str, bytes, numbers.Number)) or not isinstance(
            poles, (Sequence, np.ndarray)):
        raise SpecError(f"{what}: expected a non-empty list of poles (numbers, complex ones in "
                        f"conjugate pairs), got {type(poles).__name__} {poles!r}")
    values = []
    for i, pole in enumerate(poles):
        if isinstance(pole, (bool, np.bool_)) or not isinstance(pole, numbers.Complex):
            raise SpecError(f"{what}[{i}]: expected a real or complex number, got "
                            f"{type(pole).__name__} {pole!r}")
        value = complex(pole)
        if not (math.isfinite(value.real) and math.isfinite(value.imag)):
            raise SpecError(f"{what}[{i}]: expected a finite pole, got {pole!r}")
        if value != 0 and value.real >= 0:
            raise SpecError(
                f"{what}[{i}]: expected a stable pole (real part < 0) or an integrator (0), got "
                f"{_pole_text(value)}, whose response to the reference grows without bound")
        values.append(value)
    if not values:
        raise SpecError(f"{what}: expected at least one pole, got none")
    # Pair every pole of positive imaginary part with an unused pole near its conjugate.
    unpaired = [i for i, p in enumerate(values) if p.imag < 0]
    for i, p in enumerate(values):
        if p.imag <= 0:
            continue
        tolerance = _CONJUGATE_RTOL * max(1.0, abs(p))
        match = next((j for j in unpaired if abs(values[j] - p.conjugate()) <= tolerance), None)
        if match is None:
            raise SpecError(f"{what}[{i}]: complex poles must come in conjugate pairs; "
                            f"{_pole_text(p)} has no partner {_pole_text(p.conjugate())}")
        unpaired.remove(match)
        values[match] = p.conjugate()
    if unpaired:
        p = values[unpaired[0]]
        raise SpecError(f"{what}[{unpaired[0]}]: complex poles must come in conjugate pairs; "
                        f"{_pole_text(p)} has no partner {_pole_text(p.conjugate())}")
    return tuple(p.real if p.imag == 0 else p for p in values)


def _pole_text(p: complex) -> str:
    if p.imag == 0:
        return _g(p.real)
    sign = "+" if p.imag > 0 else "-"
    return f"{_g(p.real)}{sign}{_g(abs(p.imag))}j"


def _factored_text(poles: tuple[complex | float, ...]) -> str:
    """'(s+0.3)(s+1)', with 's' for a pole at 0 and '(s^2+2s+5)' for a conjugate pair."""
    factors = []
    for p in poles:
        p = complex(p)
        if p.imag < 0:
            continue  # written with its partner
        if p == 0:
            factors.append("s")
        elif p.imag == 0:
            factors.append(f"(s+{_g(-p.real)})")
        else:
            factors.append(f"(s^2+{_g(-2 * p.real)}s+{_g(abs(p) ** 2)})")
    return f"({''.join(factors)})" if len(factors) > 1 else factors[0]


# --------------------------------------------------------------------------------------------
# Basis matrix
# --------------------------------------------------------------------------------------------


def _describe(index: int, regressor: Regressor) -> str:
    names = regressor.names()
    shown = names[0] if len(names) == 1 else f"{names[0]}, ... ({len(names)} columns)"
    return f"regressor {index} ({type(regressor).__name__}: {shown})"


def _check_regressors(regressors: Sequence[Regressor]) -> list[Regressor]:
    regressors = list(regressors)
    if not regressors:
        raise SpecError("expected at least one regressor in the basis, got none")
    for i, regressor in enumerate(regressors):
        if not isinstance(regressor, Regressor):
            raise SpecError(f"basis entry {i}: expected a regressor of optilc.basis, got "
                            f"{type(regressor).__name__} {regressor!r}")
    return regressors


def _scale(index: int, regressor: Regressor, context: BasisContext) -> float:
    """Value of the regressor's ``scale_by`` variable (1 when unset)."""
    if regressor.scale_by is None:
        return 1.0
    if regressor.scale_by not in context.variables:
        known = ", ".join(sorted(context.variables)) or "none (the task defines no variables)"
        raise SpecError(f"{_describe(index, regressor)}: scale_by names the unknown task "
                        f"variable {regressor.scale_by!r}; known variables: {known}")
    return float(context.variables[regressor.scale_by])


def basis_matrix(regressors: Sequence[Regressor], context: BasisContext) -> np.ndarray:
    """Stack the regressors' columns into the basis matrix Psi.

    ``Psi = [s_1 C_1, s_2 C_2, ...]`` with ``C_i = regressors[i].columns(context)`` and
    ``s_i`` the value of the task variable ``regressors[i].scale_by`` (1 when None).

    Parameters
    ----------
    regressors : list of Regressor
        Non-empty; their columns appear in this order.
    context : BasisContext
        Grid, sample time, reference and task variables.

    Returns
    -------
    Psi : (N, p) ndarray
        p the total number of columns (``len(basis_names(regressors, context))``).

    Raises
    ------
    SpecError
        If the list is empty or holds something that is not a regressor, a ``scale_by`` names
        an unknown variable (the message lists the known ones), or a column is not finite
        (the message names the regressor).
    """
    regressors = _check_regressors(regressors)
    blocks = []
    for i, regressor in enumerate(regressors):
        scale = _scale(i, regressor, context)
        # Overflow (a fast growing exponential) is reported below with the regressor's name.
        with np.errstate(over="ignore", invalid="ignore"):
            block = np.asarray(regressor.columns(context), dtype=float)
        width = len(regressor.names())
        if block.shape != (context.samples, width):
            raise DimensionError(f"{_describe(i, regressor)}: expected columns of shape "
                                 f"({context.samples}, {width}), got {block.shape}")
        with np.errstate(over="ignore", invalid="ignore"):
            block = scale * block
        if not np.all(np.isfinite(block)):
            row, column = np.argwhere(~np.isfinite(block))[0]
            raise SpecError(f"{_describe(i, regressor)}: column "
                            f"{regressor.names()[column]!r} is not finite at t = "
                            f"{_g(context.t[row])} s (value {block[row, column]}); check its "
                            f"parameters against the time grid")
        blocks.append(block)
    return np.hstack(blocks)


def basis_names(regressors: Sequence[Regressor], context: BasisContext) -> list[str]:
    """One name per column of :func:`basis_matrix`, in the same order.

    A scaled regressor's names are prefixed by the variable: ``"mass * exp(-0.3 t)"``.

    Raises
    ------
    SpecError
        As :func:`basis_matrix` for an empty list or an unknown ``scale_by`` variable.
    """
    regressors = _check_regressors(regressors)
    names = []
    for i, regressor in enumerate(regressors):
        _scale(i, regressor, context)
        prefix = "" if regressor.scale_by is None else f"{regressor.scale_by} * "
        names.extend(prefix + name for name in regressor.names())
    return names


# --------------------------------------------------------------------------------------------
# Conditioning
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BasisConditioning:
    """How well a basis matrix Psi determines theta in the least-squares fit.

    Attributes
    ----------
    rank : int
        ``numpy.linalg.matrix_rank(Psi)``: singular values above ``tolerance``.
    columns : int
        p, the number of columns.
    condition_number : float
        ``sigma_max / sigma_min`` (2-norm) when Psi has full column rank, else inf. The
        least-squares theta loses about log10 of it in digits.
    singular_values : (min(N, p),) ndarray
        Singular values of Psi, descending.
    rank_deficient : bool
        ``rank < columns``: theta is not unique (some direction of theta changes nothing).
    dependent_columns : tuple of int
        Indices j of columns that are (to ``tolerance``) linear combinations of the columns
        before them that are not themselves dependent; a zero column is always one. Found by
        incremental rank checks (see :func:`conditioning`), so the *later* of two duplicates
        is reported.
    tolerance : float
        ``sigma_max * max(N, p) * eps``, numpy's default rank tolerance, used for both
        ``rank`` and ``dependent_columns``.
    """

    rank: int
    columns: int
    condition_number: float
    singular_values: np.ndarray
    rank_deficient: bool
    dependent_columns: tuple[int, ...]
    tolerance: float


def conditioning(Psi: np.ndarray) -> BasisConditioning:
    """Rank, condition number and dependent columns of a basis matrix.

    Parameters
    ----------
    Psi : (N, p) array_like
        Basis matrix, p >= 1.

    Returns
    -------
    BasisConditioning

    Raises
    ------
    DimensionError
        If Psi is not two-dimensional with at least one column.
    ValueError
        If Psi holds a non-finite value.

    Notes
    -----
    ``dependent_columns`` comes from incremental rank checks in column order: with
    ``Psi = Q R`` (reduced QR, Q with orthonormal columns, so any column subset of R has the
    singular values of the same subset of Psi), column j is dependent when appending it to
    the independent columns found so far leaves the rank (singular values above
    ``tolerance``) unchanged. In column order, unlike a pivoted QR, the reported columns are
    the ones that add nothing to those before them. The default tolerance is strict (about
    eps relative): an exact duplicate or combination is found, a merely nearly collinear
    column shows as a large ``condition_number`` instead.
    """
    matrix = np.asarray(Psi, dtype=float)
    if matrix.ndim != 2 or matrix.shape[1] == 0:
        raise DimensionError(f"Psi: expected an (N, p) matrix with p >= 1, got shape "
                             f"{matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError("Psi: expected finite values, got a non-finite one")
    rows, columns = matrix.shape
    singular = np.linalg.svd(matrix, compute_uv=False)
    tolerance = float(singular.max(initial=0.0) * max(rows, columns) * np.finfo(float).eps)
    rank = int(np.linalg.matrix_rank(matrix))
    full = rank == columns
    condition = float(singular[0] / singular[-1]) if full else math.inf

    triangular = np.linalg.qr(matrix, mode="r")
    independent: list[int] = []
    dependent: list[int] = []
    for j in range(columns):
        trial = triangular[:, independent + [j]]
        if _rank(trial, tolerance) > len(independent):
            independent.append(j)
        else:
            dependent.append(j)
    return BasisConditioning(rank=rank, columns=columns, condition_number=condition,
                             singular_values=singular, rank_deficient=not full,
                             dependent_columns=tuple(dependent), tolerance=tolerance)


def _rank(matrix: np.ndarray, tolerance: float) -> int:
    if matrix.size == 0:
        return 0
    return int(np.sum(np.linalg.svd(matrix, compute_uv=False) > tolerance))
