"""What the OSQP-based fits and laws share (:mod:`optilc.laws.least_squares`,
:mod:`optilc.laws.constrained`): silencing OSQP's C output, the tolerances of active and violated
bounds, the relative slack of a bound, and joining names into a phrase."""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np


@contextlib.contextmanager
def _silenced_c_stdout():
    """Discard what C code writes to file descriptor 1 while the block runs.

    OSQP 1.x prints "Polishing not needed - no active set detected at optimal point" on every
    solve without active constraints, whatever ``verbose`` says (osqp/osqp issue #785), which
    would flood the CLI's stdout with one line per trial. Python's own ``sys.stdout`` is
    flushed first and is unaffected.
    """
    try:
        descriptor = sys.__stdout__.fileno()
    except (AttributeError, ValueError, OSError):  # no real stdout (embedded, captured): nothing to do
        yield
        return
    sys.__stdout__.flush()
    saved = os.dup(descriptor)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), descriptor)
            try:
                yield
            finally:
                os.dup2(saved, descriptor)
    finally:
        os.close(saved)


#: A constraint counts as active when it holds with equality to within this fraction of
#: max(1, |bound|). Polished OSQP solutions meet active bounds to about 1e-12; the unpolished
#: ADMM iterate to about ``eps``, far inside this tolerance.
ACTIVE_TOLERANCE = 1e-7

#: A returned solution violating a bound by more than this fraction of max(1, |bound|) is
#: rejected as a solver failure (OSQP's own tolerance is ``eps``, 1e-9 by default).
VIOLATION_TOLERANCE = 1e-6


def _relative_gap(gap: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """Slack of each bound over max(1, |bound|); +inf where the bound is infinite."""
    finite = np.isfinite(bound)
    scale = np.maximum(1.0, np.abs(np.where(finite, bound, 0.0)))
    return np.where(finite, np.where(finite, gap, 0.0) / scale, np.inf)


def _gap(gap: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative slack of each bound and whether it is active (within ACTIVE_TOLERANCE)."""
    relative = _relative_gap(gap, bound)
    return relative, relative <= ACTIVE_TOLERANCE


def _join(parts, *, last: str = "and") -> str:
    """'a', 'a and b', 'a, b and c' (or with ``last="or"``)."""
    parts = list(parts)
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + f" {last} " + parts[-1]
