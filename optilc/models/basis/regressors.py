"""Regressors in closed form of time: :class:`Constant`, :class:`Polynomial`,
:class:`Exponential`, :class:`PowerExponential`, :class:`Gaussian`, :class:`BSpline`,
:class:`Fourier`, and :class:`UserExpression` (a safe expression of t, k and the task variables)."""

from __future__ import annotations

import ast
from dataclasses import dataclass, field

import numpy as np

from optilc.errors import SpecError
from optilc.models.basis.context import (
    BasisContext,
    Regressor,
    _exp_text,
    _g,
    _integer,
    _positive,
    _real,
    _reals,
)
from optilc.spec.expressions import CONSTANTS, FUNCTIONS, MAX_LENGTH, parse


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
class UserExpression(Regressor):
    """A column given as a safe expression of ``t`` (s), ``k`` (sample index) and the task
    variables, e.g. ``"mass * (1 - exp(-t/2))"``.

    The text is checked with :func:`optilc.spec.expressions.parse` (a whitelist of operators, functions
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


@dataclass(frozen=True, eq=False)
class Columns(Regressor):
    """Columns given as a table, e.g. the basis matrix Psi stored in a law artifact.

    A law loaded from ``DIR/law/`` (:mod:`optilc.machine.artifact`) rebuilds its basis from the
    stored Psi with this regressor instead of re-evaluating the spec's regressors, so the loaded
    law fits with exactly the matrix the design used.

    Parameters
    ----------
    values : (N, m) array_like
        The columns, sample i in row i.
    labels : tuple of str
        One name per column.
    """

    values: np.ndarray
    labels: tuple

    def _validate(self) -> None:
        values = np.array(self.values, dtype=float)
        if values.ndim != 2 or values.shape[1] != len(self.labels) or values.shape[1] == 0:
            raise SpecError(f"Columns: expected an (N, {len(self.labels)}) table (one column per label), got "
                            f"shape {values.shape}")
        values.setflags(write=False)
        self._set("values", values)
        self._set("labels", tuple(str(label) for label in self.labels))

    def columns(self, context: BasisContext) -> np.ndarray:
        """(N, m) the stored columns (N must be the context's number of samples)."""
        return np.array(self.values)

    def names(self) -> list[str]:
        return list(self.labels)


def _parse(text: str, variables: tuple[str, ...]):
    """:func:`optilc.spec.expressions.parse` with the message prefixed by 'UserExpression' (no key path)."""
    try:
        return parse(text, variables=variables)
    except SpecError as error:
        raise SpecError(f"UserExpression: {error.message}") from None


def _free_names(text: str) -> tuple[str, ...]:
    """Names used in ``text`` other than t, k, functions and constants (callees excluded).

    ``ast.parse`` only builds a syntax tree (no code runs). Text that does not parse gives no
    names; :func:`optilc.spec.expressions.parse` then reports the problem itself.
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
