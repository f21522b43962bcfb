"""PID feedback controllers: a continuous K(s) from its gains, discretised at the loop's dt.

Two forms (the spec's ``feedback: {kind: pid, form: ...}``)::

    parallel:  K(s) = kp + ki/s + kd s/(tf s + 1)
    series:    K(s) = kp (1 + 1/(ti s)) (1 + td s)/(1 + (td/n) s)

The parallel form is MATLAB's ``pid(Kp, Ki, Kd, Tf)``; the series (interacting) form is the
textbook one of Åström and Hägglund, *Advanced PID Control* (ISA, 2006), section 3.4, with the
derivative filter on the derivative factor. Every series controller is a parallel one with the
same filter, tf = td/n, ki = kp/ti, kp' = kp (ti + td - tf)/ti and kd = kp td - kp' tf (expand
both over s (tf s + 1)); the converse needs real zeros.

K(s) is built as one rational function with no terms that are absent (ki = 0 gives no
integrator state, kd = 0 no filter state) and then discretised exactly like a continuous
``transfer_function`` section (:func:`optilc.models.linear.from_transfer_function`, the
section's ``method``, default zero-order hold), so the result is a :class:`LinearPlant` like
every other feedback and equals the same K(s) written as a transfer function.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from optilc.errors import SpecError
from optilc.models.linear import LinearPlant, from_transfer_function

__all__ = ["FORMS", "from_pid_spec", "parallel_pid", "series_pid"]

#: Spec keys of each form (the others are refused in it).
FORMS = {"parallel": ("kp", "ki", "kd", "tf"), "series": ("kp", "ti", "td", "n")}


def _finite(value: float, key: str, path: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise SpecError(f"expected a finite number, got {value!r}", path=f"{path}.{key}")
    return value


def _add(left: tuple[np.ndarray, np.ndarray], right: tuple[np.ndarray, np.ndarray]):
    """n1/d1 + n2/d2 = (n1 d2 + n2 d1)/(d1 d2), polynomials highest power first."""
    (n1, d1), (n2, d2) = left, right
    return np.polyadd(np.polymul(n1, d2), np.polymul(n2, d1)), np.polymul(d1, d2)


def parallel_pid(*, kp: float = 0.0, ki: float = 0.0, kd: float = 0.0, tf: float = 0.0,
                 path: str = "feedback") -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator in s of K(s) = kp + ki/s + kd s/(tf s + 1).

    Parameters
    ----------
    kp, ki, kd : float
        Proportional, integral (1/s) and derivative (s) gains; finite, not all zero. A zero gain
        drops its term (and its state).
    tf : float
        Derivative filter time constant, s; > 0 when kd != 0 (K proper), ignored when kd = 0.
    path : str
        Key path of the section, for errors.

    Returns
    -------
    num, den : (m,) ndarray, (n,) ndarray
        Coefficients highest power first: ``[kp tf + kd, kp + ki tf, ki] / [tf, 1, 0]`` with all
        three terms.

    Raises
    ------
    SpecError
        ``{path}.tf`` when kd != 0 without a filter; ``{path}.kp`` when every gain is zero.
    """
    kp, ki, kd, tf = (_finite(v, key, path) for v, key in ((kp, "kp"), (ki, "ki"), (kd, "kd"), (tf, "tf")))
    if tf < 0:
        raise SpecError(f"expected a filter time constant tf >= 0 s, got {tf:g}", path=f"{path}.tf")
    if kd != 0 and tf == 0:
        raise SpecError(f"expected tf > 0 (s): kd = {kd:g} needs a derivative filter kd s/(tf s + 1), a pure "
                        "derivative kd s is improper (e.g. tf = kd/(10 kp), or a tenth of the time constant the "
                        "derivative should act on)", path=f"{path}.tf")
    if kp == 0 and ki == 0 and kd == 0:
        raise SpecError("expected at least one non-zero gain of kp, ki, kd, got all zero (no feedback: leave "
                        "feedback out)", path=f"{path}.kp")
    fraction = (np.array([kp]), np.array([1.0]))
    if ki != 0:
        fraction = _add(fraction, (np.array([ki]), np.array([1.0, 0.0])))
    if kd != 0:
        fraction = _add(fraction, (np.array([kd, 0.0]), np.array([tf, 1.0])))
    return fraction


def series_pid(*, kp: float, ti: float | None = None, td: float = 0.0, n: float | None = None,
               path: str = "feedback") -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator in s of K(s) = kp (1 + 1/(ti s)) (1 + td s)/(1 + (td/n) s).

    Parameters
    ----------
    kp : float
        Gain; finite and non-zero.
    ti : float or None
        Integral time, s (> 0); None: no integral factor.
    td : float
        Derivative time, s (>= 0); 0: no derivative factor.
    n : float or None
        Derivative filter ratio (> 0; the filter time constant is td/n); required when td > 0.

    Returns
    -------
    num, den : (m,) ndarray, (n,) ndarray
        ``kp (ti s + 1)(td s + 1) / (ti s ((td/n) s + 1))`` with both factors.

    Raises
    ------
    SpecError
        ``{path}.kp`` for kp = 0, ``{path}.ti`` / ``{path}.td`` out of range, ``{path}.n`` when
        td > 0 has no filter ratio.
    """
    kp, td = _finite(kp, "kp", path), _finite(td, "td", path)
    if kp == 0:
        raise SpecError("expected a non-zero gain kp (the series form multiplies every term by kp), got 0",
                        path=f"{path}.kp")
    if td < 0:
        raise SpecError(f"expected a derivative time td >= 0 s, got {td:g}", path=f"{path}.td")
    num, den = np.array([kp]), np.array([1.0])
    if ti is not None:
        ti = _finite(ti, "ti", path)
        if ti <= 0:
            raise SpecError(f"expected an integral time ti > 0 s (or no ti: no integral action), got {ti:g}",
                            path=f"{path}.ti")
        num, den = np.polymul(num, [ti, 1.0]), np.polymul(den, [ti, 0.0])
    if td > 0:
        if n is None or not (math.isfinite(float(n)) and float(n) > 0):
            got = "none" if n is None else f"{n!r}"
            raise SpecError(f"expected a filter ratio n > 0: td = {td:g} s needs the derivative filter "
                            f"(1 + td s)/(1 + (td/n) s), a pure derivative is improper (n = 10 is usual), got {got}",
                            path=f"{path}.n")
        num, den = np.polymul(num, [td, 1.0]), np.polymul(den, [td / float(n), 1.0])
    return num, den


def from_pid_spec(model, *, dt: float, name: str, path: str) -> LinearPlant:
    """A ``feedback: {kind: pid, ...}`` section as a discrete :class:`LinearPlant` at ``dt`` (its ``method``)."""
    form = model.form
    for other, keys in FORMS.items():
        for key in keys:
            if other != form and key not in FORMS[form] and getattr(model, key) is not None:
                raise SpecError(f"{key} is a key of form: {other}; form: {form} takes "
                                f"{', '.join(FORMS[form])}", path=f"{path}.{key}")
    given = {key: getattr(model, key) for key in FORMS[form] if getattr(model, key) is not None}
    if form == "parallel":
        num, den = parallel_pid(**given, path=path)
        formula = "kp + ki/s + kd s/(tf s + 1)"
    else:
        if "kp" not in given:
            raise SpecError("expected the gain kp of the series form kp (1 + 1/(ti s)) (1 + td s)/(1 + (td/n) s), "
                            "got none", path=f"{path}.kp")
        num, den = series_pid(**given, path=path)
        formula = "kp (1 + 1/(ti s)) (1 + td s)/(1 + (td/n) s)"
    plant = from_transfer_function(num, den, dt=dt, continuous=True, method=model.method, name=name, path=path)
    values = ", ".join(f"{key} = {value:g}" for key, value in given.items())
    return dataclasses.replace(plant, description=f"PID ({form}) K(s) = {formula}, {values}; {plant.description}")
