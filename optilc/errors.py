"""Exceptions of optilc.

Every exception subclasses a built-in, so ``except ValueError`` still catches a bad spec or a
dimension mismatch (STYLE.md, Errors).
"""

from __future__ import annotations


class OptilcError(Exception):
    """Base class of every error optilc raises on purpose."""


class SpecError(OptilcError, ValueError):
    """A design spec (or an API argument standing for one) is malformed.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    path : str or None
        Key path inside the spec, e.g. ``"learning.eta"``; prefixed to the message.
    """

    def __init__(self, message: str, *, path: str | None = None):
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


class DimensionError(OptilcError, ValueError):
    """Arrays or systems whose shapes do not fit together."""


class InfeasibleDesign(OptilcError, RuntimeError):
    """A design problem has no solution (e.g. contradictory constraints)."""


class SolverFailure(OptilcError, RuntimeError):
    """A numerical solver or simulation did not return a usable result."""


class NumericalFailure(SolverFailure):
    """A quantity of the design is not finite, or beyond what float64 holds (an unstable loop's overflow).

    A :class:`SolverFailure` (the CLI's exit 1); the message names the quantity and, for a loop,
    its poles outside the unit circle.
    """
