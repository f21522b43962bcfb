"""Zeros of the discrete design map (the learned signal to ``y``), found before any trial runs.

An ILC law that inverts the design map (deadbeat, norm-optimal with a small input weight, a
long FIR filter, a lifted target) inverts its zeros too. A zero outside the unit circle
(non-minimum phase) makes the inverse grow along the trial; a zero near ``z = -1``, typical of
the sampling zeros a zero-order hold adds to a plant of relative degree two or more, makes the
learned input alternate in sign from sample to sample. Both are told apart here and the design
review (:mod:`optilc.studies.review`) says what they mean for the law at hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DesignZeros", "design_zeros"]

@dataclass(frozen=True)
class DesignZeros:
    """Zeros of the design map of a loop.

    Attributes
    ----------
    zeros : (m,) complex ndarray
        Invariant (transmission) zeros of the discrete map the law learns through: ``u_ff -> y``
        in the feed-forward structure, ``rho -> y`` (the complementary sensitivity) in the
        pre-filter one. Empty when not computed.
    computed : bool
    reason : str or None
        Why the zeros were not computed (a non-linear plant, a non-square MIMO map, ...).
    model : str
        The model they belong to (``"design model"``).
    plant_static_gain : (ny, nu) ndarray or None
        ``G(1)``, the plant's own DC gain (not the loop's): ``pinv(G(1)) r`` is the plant input
        that holds a slow reference, the scale the review holds the learned input against.
        None when the plant has no linear model or an integrator (infinite DC gain).
    """

    zeros: np.ndarray
    computed: bool
    reason: str | None = None
    model: str = "design model"
    plant_static_gain: np.ndarray | None = None

    @property
    def largest_magnitude(self) -> float:
        """``max |z|`` (NaN when not computed, 0 for a map without zeros)."""
        if not self.computed:
            return float("nan")
        return float(np.max(np.abs(self.zeros))) if self.zeros.size else 0.0


def design_zeros(loop) -> DesignZeros:
    """Invariant zeros of a loop's discrete design map.

    Parameters
    ----------
    loop : TwoDofLoop
        The design loop; its ``feedforward_system()`` is the python-control model of the map
        the law learns through.

    Returns
    -------
    DesignZeros
        ``computed`` is False (with the reason) for loops without a linear design map (ODE
        plants, robot arms), continuous maps and non-square MIMO maps, whose zeros python-control
        computes only with Slycot.
    """
    static = _static_gain(loop)
    if loop.nonlinear_plant or loop.uses_error_rate or not hasattr(loop.plant, "system"):
        return DesignZeros(np.array([], dtype=complex), False,
                           "the plant has no linear design map (a non-linear plant or a PD loop on measured "
                           "rates); the analysis uses a linearisation")
    system = loop.feedforward_system()
    if system.ninputs != system.noutputs:
        return DesignZeros(np.array([], dtype=complex), False,
                           f"the design map is {system.noutputs} x {system.ninputs} (not square): its "
                           "transmission zeros need Slycot, which is not installed", plant_static_gain=static)
    import control

    zeros = np.asarray(control.ss(system).zeros(), dtype=complex)
    finite = zeros[np.isfinite(zeros)]
    return DesignZeros(np.sort_complex(finite), True, plant_static_gain=static)


def _static_gain(loop) -> np.ndarray | None:
    """The plant's DC gain ``G(1)`` (ny, nu), or None without a linear model or when it is not finite."""
    system = getattr(loop.plant, "system", None)
    if system is None:
        return None
    import control

    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.asarray(control.dcgain(system), dtype=float).reshape(system.noutputs, system.ninputs)
    return gain if np.all(np.isfinite(gain)) else None
