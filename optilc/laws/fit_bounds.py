"""Bounds of the constrained least-squares fit (:class:`FitBounds`) and the constraint rows
they give on ``theta``, ``u_ff = Psi theta`` and its rate, with the checks and descriptions that
name the spec keys."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError

#: Constraint groups, in the order they are stacked in the QP.
GROUPS = ("theta", "u_ff", "rate")

#: Spec keys the user sets for each group; messages name these, not the QP's rows.
SPEC_KEYS = {"theta": "learning.bounds.theta", "u_ff": "learning.bounds.u",
             "rate": "learning.bounds.rate"}


@dataclass(frozen=True, kw_only=True, eq=False)
class FitBounds:
    """Bounds on a parameterised feed-forward ``u_ff = Psi theta``; None means unbounded.

    Parameters
    ----------
    theta_lower, theta_upper : float, (p,) ndarray or None
        Bounds on the parameters; a float applies to every parameter. Entries may be -inf/+inf.
    u_lower, u_upper : float, (N,) ndarray or None
        Bounds on the feed-forward at every sample (float) or per sample ((N,) array).
    rate_max : float or None
        Bound on the rate of change of u_ff, in units of u per **second**: each step obeys
        ``|u_ff(i+1) - u_ff(i)| <= rate_max * dt``. Zero forces a constant u_ff.
    dt : float or None
        Sample time in seconds; required when ``rate_max`` is given.

    Raises
    ------
    SpecError
        A lower bound above its upper bound, a NaN, a negative ``rate_max``, a missing or
        non-positive ``dt``. The message names the bound.
    DimensionError
        A bound that is not a float or a 1-D array, or lower/upper arrays of different lengths.

    Notes
    -----
    Shapes against the basis (p parameters, N samples) are checked by
    :class:`ConstrainedLeastSquares`, which knows them.
    """

    theta_lower: np.ndarray | float | None = None
    theta_upper: np.ndarray | float | None = None
    u_lower: np.ndarray | float | None = None
    u_upper: np.ndarray | float | None = None
    rate_max: float | None = None
    dt: float | None = None

    def __post_init__(self):
        for name in ("theta_lower", "theta_upper", "u_lower", "u_upper"):
            object.__setattr__(self, name, _as_bound(getattr(self, name), name))
        _check_ordered(self.theta_lower, self.theta_upper, "theta")
        _check_ordered(self.u_lower, self.u_upper, "u")
        if self.rate_max is not None:
            rate_max = _as_number(self.rate_max, "rate_max", path=SPEC_KEYS["rate"])
            if rate_max < 0:
                raise SpecError(f"rate_max: expected a non-negative rate (units per second), "
                                f"got {self.rate_max!r}", path=SPEC_KEYS["rate"])
            object.__setattr__(self, "rate_max", rate_max)
            if self.dt is None:
                raise SpecError("dt: rate_max is given per second, so the sample time dt (s) is "
                                "needed to turn it into a bound per sample; got dt=None")
        if self.dt is not None:
            dt = _as_number(self.dt, "dt")
            if not (dt > 0 and math.isfinite(dt)):
                raise SpecError(f"dt: expected a positive, finite sample time in seconds, got {self.dt!r}")
            object.__setattr__(self, "dt", dt)

    def groups(self) -> tuple[str, ...]:
        """Constraint groups present, a sub-tuple of ``("theta", "u_ff", "rate")``."""
        present = {"theta": self.theta_lower is not None or self.theta_upper is not None,
                   "u_ff": self.u_lower is not None or self.u_upper is not None,
                   "rate": self.rate_max is not None}
        return tuple(group for group in GROUPS if present[group])

    @property
    def rate_step(self) -> float | None:
        """Largest allowed change of u_ff per sample, ``rate_max * dt`` (None without a rate bound)."""
        return None if self.rate_max is None else self.rate_max * self.dt


# -- helpers ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Rows:
    """One constraint group: ``lower <= matrix @ theta <= upper``."""

    matrix: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


_PARAMETER = "parameter, i.e. column of Psi"
_SAMPLE = "sample, i.e. row of Psi"


def _constraint_rows(Psi: np.ndarray, bounds: FitBounds) -> dict[str, _Rows]:
    """Rows of each group present, with bounds broadcast and their lengths checked."""
    samples, parameters = Psi.shape
    rows = {}
    for group in bounds.groups():
        if group == "theta":
            rows[group] = _Rows(np.eye(parameters),
                                _broadcast(bounds.theta_lower, parameters, "theta_lower", _PARAMETER, -np.inf),
                                _broadcast(bounds.theta_upper, parameters, "theta_upper", _PARAMETER, np.inf))
        elif group == "u_ff":
            rows[group] = _Rows(Psi,
                                _broadcast(bounds.u_lower, samples, "u_lower", _SAMPLE, -np.inf),
                                _broadcast(bounds.u_upper, samples, "u_upper", _SAMPLE, np.inf))
        else:
            step = bounds.rate_step
            rows[group] = _Rows(np.diff(Psi, axis=0), np.full(samples - 1, -step), np.full(samples - 1, step))
    return rows


def _broadcast(bound, size: int, name: str, what: str, default: float) -> np.ndarray:
    if bound is None:
        return np.full(size, default)
    if bound.ndim == 1 and bound.size != size:
        raise DimensionError(f"{name}: expected a float or shape ({size},) (one value per {what}), "
                             f"got shape {bound.shape}")
    return np.broadcast_to(bound, (size,)).astype(float)


def _as_bound(value, name: str) -> np.ndarray | None:
    if value is None:
        return None
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(f"{name}: expected a number or an array of numbers, got {value!r}",
                        path=_bound_key(name)) from None
    if array.ndim > 1:
        raise DimensionError(f"{name}: expected a float or a 1-D array, got shape {array.shape}")
    if np.isnan(array).any():
        raise SpecError(f"{name}: expected numbers (+-inf allowed), got NaN at "
                        f"{np.flatnonzero(np.isnan(array)).tolist() or 'the value'}", path=_bound_key(name))
    array.setflags(write=False)
    return array


def _check_ordered(lower, upper, stem: str) -> None:
    """SpecError naming the first index where the lower bound exceeds the upper one."""
    if lower is None or upper is None:
        return
    if lower.ndim == 1 and upper.ndim == 1 and lower.size != upper.size:
        raise DimensionError(f"{stem}_lower and {stem}_upper: expected the same length, got "
                             f"{lower.size} and {upper.size}")
    lower_b, upper_b = np.broadcast_arrays(np.atleast_1d(lower), np.atleast_1d(upper))
    wrong = np.flatnonzero(lower_b > upper_b)
    if wrong.size:
        i = int(wrong[0])
        at = f"[{i}]" if max(lower.ndim, upper.ndim) else ""
        raise SpecError(f"{stem}_lower{at} = {lower_b[i]:g} exceeds {stem}_upper{at} = {upper_b[i]:g} "
                        f"(expected lower <= upper; {wrong.size} entr{'ies' if wrong.size > 1 else 'y'} wrong)",
                        path=_bound_key(f"{stem}_lower"))


def _bound_key(name: str) -> str:
    return SPEC_KEYS["theta"] if name.startswith("theta") else SPEC_KEYS["u_ff"]


def _as_number(value, name: str, *, path: str | None = None) -> float:
    if isinstance(value, bool):
        raise SpecError(f"{name}: expected a number, got {value!r}", path=path)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SpecError(f"{name}: expected a number, got {value!r}", path=path) from None
    if math.isnan(number):
        raise SpecError(f"{name}: expected a number, got NaN", path=path)
    return number


def _describe_rate(bounds: FitBounds) -> str:
    return (f"the bound on the rate of u_ff ({SPEC_KEYS['rate']}: {bounds.rate_max:g} per second, "
            f"{bounds.rate_step:g} per sample at dt = {bounds.dt:g} s)")


#: User-facing description of each group, naming the spec key that sets it.
_DESCRIBE = {
    "theta": lambda bounds: f"the bounds on theta ({SPEC_KEYS['theta']})",
    "u_ff": lambda bounds: f"the bounds on u_ff ({SPEC_KEYS['u_ff']})",
    "rate": _describe_rate,
}
