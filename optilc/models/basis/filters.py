"""Regressors built from the task's reference: :class:`Reference` (r or a finite-difference
derivative of it) and :class:`FilterRegressor` (r through ``s^i / prod(s - p)``, [SA] 5.4.3)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from optilc.errors import SpecError
from optilc.models.basis.context import BasisContext, Regressor, _g, _integer

#: Highest derivative of the reference that :class:`Reference` computes.
MAX_REFERENCE_DERIVATIVE = 3

#: Relative distance under which two poles count as a conjugate pair.
_CONJUGATE_RTOL = 1e-9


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
