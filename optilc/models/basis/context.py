"""What the regressors of :mod:`optilc.models.basis` share: the argument checkers (each
message says what was expected and what came), the :class:`BasisContext` they are evaluated on,
and the :class:`Regressor` base class."""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from optilc.errors import DimensionError, SpecError

#: Relative tolerance on the spacing of ``BasisContext.t`` against ``dt``.
_SPACING_RTOL = 1e-6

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
