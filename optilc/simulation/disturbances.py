"""Exogenous signals of the trials: repetitive disturbances, seeded measurement noise and trial-varying
(white or first-order AR(1)) disturbances drawn per trial."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError

__all__ = ['Disturbances', 'coloured_noise']


def coloured_noise(rng: np.random.Generator, samples: int, channels: int, *, std: float,
                   pole: float = 0.0) -> np.ndarray:
    """Stationary first-order (AR(1)) Gaussian noise, independent per channel.

    ``d(0) ~ N(0, std^2)`` and ``d(t) = pole d(t-1) + sqrt(1 - pole^2) std w(t)`` with white
    ``w ~ N(0, 1)``, so every sample has variance ``std^2`` and the covariance is
    ``std^2 pole^|i - j|`` (:func:`ar1_covariance`); ``pole = 0`` is white noise.

    Parameters
    ----------
    rng : numpy.random.Generator
        Seeded generator; ``samples * channels`` normal draws are taken from it (time-major).
    samples, channels : int
    std : float
        Stationary standard deviation (>= 0).
    pole : float
        AR(1) pole in [0, 1).

    Returns
    -------
    (samples, channels) ndarray
    """
    if not (std >= 0 and np.isfinite(std)):
        raise SpecError(f"expected a non-negative standard deviation, got {std!r}")
    if not 0.0 <= pole < 1.0:
        raise SpecError(f"expected a pole in [0, 1), got {pole!r}")
    white = rng.standard_normal((samples, channels))
    if pole == 0.0:
        return std * white
    from scipy.signal import lfilter

    out = np.empty((samples, channels))
    out[0] = std * white[0]
    if samples > 1:
        gain = std * np.sqrt(1.0 - pole ** 2)
        out[1:] = lfilter([gain], [1.0, -pole], white[1:], axis=0, zi=pole * out[:1])[0]
    return out


@dataclass(frozen=True)
class Disturbances:
    """Exogenous signals of the trials.

    Attributes
    ----------
    output : (N, ny) ndarray or None
        Repetitive output disturbance v (the same every trial).
    input : (N, nu) ndarray or None
        Repetitive input disturbance d.
    noise_std : float
        Standard deviation of white measurement noise, new every trial.
    seed : int
        Seed of ``numpy.random.default_rng`` for the noise.
    output_varying_std, input_varying_std : float
        Standard deviation of non-repetitive output / input disturbances, new every trial
        (stationary first-order noise, :func:`optilc.simulation.disturbances.coloured_noise`), added to the
        repetitive ones. Drawn after the measurement noise of the same trial, output first.
    varying_pole : float
        AR(1) pole of those disturbances in [0, 1) (0: white).
    """

    output: np.ndarray | None = None
    input: np.ndarray | None = None
    noise_std: float = 0.0
    seed: int = 0
    output_varying_std: float = 0.0
    input_varying_std: float = 0.0
    varying_pole: float = 0.0

    @property
    def varies_per_trial(self) -> bool:
        """True when a trial draws new signals (measurement noise or trial-varying disturbances)."""
        return max(self.noise_std, self.output_varying_std, self.input_varying_std) > 0

    def repetitive(self) -> Disturbances:
        """The repetitive part only: the same disturbances without noise or trial-varying parts."""
        return Disturbances(output=self.output, input=self.input)

    def trial_signals(self, rng, samples: int, ny: int, nu: int):
        """(noise, output disturbance, input disturbance) of one trial; None where zero.

        Draw order (fixed, so seeded runs are reproducible): noise, output, input.
        """
        noise = self.noise_std * rng.standard_normal((samples, ny)) if self.noise_std > 0 else None
        output, inputs = self.output, self.input
        if self.output_varying_std > 0:
            varying = coloured_noise(rng, samples, ny, std=self.output_varying_std, pole=self.varying_pole)
            output = varying if output is None else output + varying
        if self.input_varying_std > 0:
            varying = coloured_noise(rng, samples, nu, std=self.input_varying_std, pole=self.varying_pole)
            inputs = varying if inputs is None else inputs + varying
        return noise, output, inputs
