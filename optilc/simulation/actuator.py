"""Actuator limits between the controller and the plant: rate limit, then saturation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError

__all__ = ['Actuator']


@dataclass(frozen=True)
class Actuator:
    """Actuator limits between the controller and the plant (a non-linear loop element).

    Per sample k, with the commanded input ``c(k) = u_ff(k) + u_fb(k)``::

        a(k) = a(k-1) + clip(c(k) - a(k-1), -rate*dt, rate*dt)     (rate limit, a(-1) = 0)
        u(k) = clip(a(k), lower, upper)                            (saturation)

    The rate limiter's state is the previous limited command ``a(k-1)``, which starts every
    trial at zero (the loop at rest).

    Attributes
    ----------
    lower, upper : (nu,) ndarray or None
        Saturation limits of the applied input (None: unbounded on that side).
    rate : (nu,) ndarray or None
        Largest rate of change of the input, in input units per second (None: no rate limit).
    """

    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    rate: np.ndarray | None = None

    def __post_init__(self):
        for name in ("lower", "upper", "rate"):
            value = getattr(self, name)
            if value is not None:
                array = np.atleast_1d(np.asarray(value, dtype=float))
                if array.ndim != 1 or not np.all(np.isfinite(array)):
                    raise SpecError(f"expected finite numbers (one per input or one for all), got {value!r}",
                                    path=f"actuator.{name}")
                object.__setattr__(self, name, array)
        if self.rate is not None and np.any(self.rate <= 0):
            raise SpecError(f"expected a positive rate limit, got {self.rate.tolist()}", path="actuator.rate")
        if self.lower is not None and self.upper is not None and 1 not in (self.lower.size, self.upper.size) \
                and self.lower.size != self.upper.size:
            raise SpecError(f"expected lower and upper of the same length (or one value), got "
                            f"{self.lower.size} and {self.upper.size} values", path="actuator")
        if self.lower is not None and self.upper is not None and np.any(self.lower >= self.upper):
            raise SpecError(f"expected lower < upper, got lower {self.lower.tolist()} and upper "
                            f"{self.upper.tolist()}", path="actuator")

    def check(self, nu: int) -> None:
        """Refuse limits whose length is neither 1 nor the number of plant inputs."""
        for name in ("lower", "upper", "rate"):
            value = getattr(self, name)
            if value is not None and value.size not in (1, nu):
                expected = "1 value (the plant has one input)" if nu == 1 else f"1 or {nu} values (one per plant input)"
                raise DimensionError(f"actuator.{name}: expected {expected}, got {value.size}")

    def apply(self, command, previous, dt: float):
        """CasADi expressions ``(applied input, new rate-limiter state)`` for one sample.

        The limits are written with ``if_else`` so that a command exactly at a limit counts as
        inside: its derivative is 1 there (``fmin``/``fmax`` would give 1/2 at the tie, which
        halves the Jacobian of a trial that starts at ``u = 0`` on a limit of 0).
        """
        import casadi as ca

        size = command.shape[0]

        def clip(value, low, high):
            if low is not None:
                value = ca.if_else(value < low, low, value)
            if high is not None:
                value = ca.if_else(value > high, high, value)
            return value

        def per_input(values):
            return None if values is None else ca.DM(np.broadcast_to(values, (size,)).copy())

        limited = command
        if self.rate is not None:
            step = per_input(self.rate * dt)
            limited = previous + clip(command - previous, -step, step)
        applied = clip(limited, per_input(self.lower), per_input(self.upper))
        return applied, limited

    def limit_signal(self, command: np.ndarray, dt: float) -> np.ndarray:
        """The input this actuator makes of ``command`` alone, over a whole trial (numpy in, numpy out).

        The same recursion as :meth:`apply` (a CasADi ``mapaccum`` of it, from ``a(-1) = 0``): what
        a machine can apply of a feed-forward played without feedback. ``optilc learn`` issues its
        next input through it, so it never asks for more than the actuator gives.

        Parameters
        ----------
        command : (N, nu) ndarray
        dt : float
            Sample time, s (for the rate limit).

        Returns
        -------
        (N, nu) ndarray
        """
        import casadi as ca

        command = np.asarray(command, dtype=float)
        size = command.shape[1]
        c, previous = ca.SX.sym("c", size), ca.SX.sym("a", size)
        applied, limited = self.apply(c, previous, dt)
        step = ca.Function("actuator_step", [previous, c], [limited, applied])
        trial = step.mapaccum("actuator_trial", command.shape[0])
        _, outputs = trial(np.zeros(size), command.T)
        return np.asarray(outputs, dtype=float).T.reshape(command.shape)

    @property
    def description(self) -> str:
        parts = []
        if self.lower is not None or self.upper is not None:
            low = "-inf" if self.lower is None else ", ".join(f"{v:g}" for v in self.lower)
            high = "inf" if self.upper is None else ", ".join(f"{v:g}" for v in self.upper)
            parts.append(f"saturation [{low}] .. [{high}]")
        if self.rate is not None:
            parts.append(f"rate limit {', '.join(f'{v:g}' for v in self.rate)} per s")
        return "; ".join(parts) or "none"
