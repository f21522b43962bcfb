"""Shared fixtures: the plant and loop of Example 5.1 of [SA] (ILC-NOTES section 8)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DESIGNS = REPO / "designs"


@pytest.fixture(scope="session")
def example_plant():
    """G(s) = 1.8 / ((s+1)(s+2)(s+9.5)), zero-order hold at T = 1.5 s."""
    from optilc.models.linear import from_roots, from_transfer_function

    return from_transfer_function([1.8], from_roots([-1, -2, -9.5]), dt=1.5, continuous=True)


@pytest.fixture(scope="session")
def example_feedback():
    """K(z) = (9.55 z - 3.55) / z."""
    from optilc.models.linear import from_transfer_function

    return from_transfer_function([9.55, -3.55], [1, 0], dt=1.5, continuous=False, name="feedback")


@pytest.fixture(scope="session")
def example_loop(example_plant, example_feedback):
    from optilc.simulation.loop import TwoDofLoop

    return TwoDofLoop(plant=example_plant, feedback=example_feedback)


@pytest.fixture(scope="session")
def example_signals():
    """t, r(t) = sin(0.16 t) + square(0.2 t) (square(0) = 0), v(t) = 0.4 sin(0.96 t); N = 60."""
    t = 1.5 * np.arange(60)
    reference = np.sin(0.16 * t) + np.sign(np.sin(0.2 * t))
    disturbance = 0.4 * np.sin(0.96 * t)
    return t, reference[:, None], disturbance[:, None]


def zoh_markov(num, den, dt, count):
    """Markov parameters of a continuous SISO tf discretised with ZOH, via scipy (independent)."""
    from scipy.signal import cont2discrete, dimpulse, tf2ss

    a, b, c, d, _ = cont2discrete(tf2ss(num, den), dt, method="zoh")
    _, (h,) = dimpulse((a, b, c, d, dt), n=count)
    return h[:, 0]
