"""Delay and first Markov parameters of the loop, estimated from one simulated, excited trial.

``verify.identification`` asks: had the learning law's model not been known, what would one
recorded trial have told? One trial of the loop (the actual plant's if the spec has one, else
the design model's) runs from rest with zero reference and no repetitive disturbance, the learned
input excited by seeded white Gaussian noise of std ``excitation`` and the output measured with
white noise of std ``noise_std``::

    u_ff(t) = excitation * w(t),       y_measured(t) = y(t) + n(t)

:func:`optilc.analysis.markov_estimation.estimate_markov` then fits ``y_measured = T(u_ff) h`` by least
squares (the map the learning law learns through, ``u_ff -> y``), and the study compares the
estimate, its standard errors and confidence intervals with the true Markov parameters of the
simulated loop, and states the delay a design would then assume.

With feedback the noise reaching the measured output is ``S n`` (S the output sensitivity),
which is coloured, so the white-noise standard errors of least squares are then only
approximate. For a SISO loop the study also computes the covariance for that coloured noise
from the *design model's* lifted S (what the engineer knows; the actual plant's S may differ)::

    cov(h) = s^2 P T' S S' T P,     P = (T'T)^-1,     s^2 = |y - T h|^2 / trace((I - T P T') S S')

(the residual is ``(I - T P T') S n``, so ``E |r|^2 = sigma^2 trace((I - T P T') S S')``). The
intervals, the coverage and a second delay estimate then use these standard errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.markov_estimation import MarkovEstimate, estimate_markov
from optilc.errors import SpecError
from optilc.models.lifted import ZERO_MARKOV_RELATIVE_TOLERANCE

__all__ = ["IdentificationStudy", "identification_study"]


@dataclass(frozen=True)
class IdentificationStudy:
    """One excited trial, its Markov estimate, and the truth it is compared with.

    Attributes
    ----------
    estimate : MarkovEstimate
    true_markov : (K, ny, nu) ndarray
        Markov parameters of the simulated loop's ``u_ff -> y`` map.
    true_delay : int
        Its relative degree.
    plant : str
        ``"actual plant"`` or ``"design model"``.
    excitation, noise_std : float
        Standard deviations of the excitation and of the measurement noise.
    seed : int
    u : (N, nu) ndarray
        Recorded (excited) learned input.
    y : (N, ny) ndarray
        Recorded measured output ``y + n``.
    interval_low, interval_high : (K, ny, nu) ndarray
        ``markov -/+ z se`` at the estimate's confidence.
    covered : (K, ny, nu) ndarray of bool
        True Markov parameter inside its interval.
    coloured : bool
        True with feedback: the output noise is ``S n``, not white.
    coloured_standard_errors : (K, ny, nu) ndarray or None
        Standard errors for the coloured noise ``S n`` (design model's S; SISO loops with
        feedback and at most ``DENSE_LIMIT`` samples only), used for the intervals when present.
    coloured_delay : int or None
        First lag significant against ``z * coloured_standard_errors`` (None without them).
    statement : str
    """

    estimate: MarkovEstimate
    true_markov: np.ndarray
    true_delay: int
    plant: str
    excitation: float
    noise_std: float
    seed: int
    u: np.ndarray
    y: np.ndarray
    interval_low: np.ndarray
    interval_high: np.ndarray
    covered: np.ndarray
    coloured: bool
    coloured_standard_errors: np.ndarray | None
    coloured_delay: int | None
    statement: str

    @property
    def interval_standard_errors(self) -> np.ndarray:
        """The standard errors the intervals use: coloured ones when present, else least squares'."""
        if self.coloured_standard_errors is not None:
            return self.coloured_standard_errors
        return self.estimate.standard_errors

    @property
    def z_scores(self) -> np.ndarray:
        """(K, ny, nu) ``(estimate - truth) / se`` (NaN where se is 0)."""
        se = self.interval_standard_errors
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(se > 0, (self.estimate.markov - self.true_markov) / se, np.nan)

    @property
    def coverage(self) -> float:
        """Fraction of the K*ny*nu true parameters inside their intervals."""
        return float(np.mean(self.covered))

    @property
    def deadbeat_gain(self) -> float | None:
        """``1/h_dhat`` of the estimated delay (SISO), the gain a design would start from."""
        first = self.estimate.first_markov
        return float(1.0 / first[0, 0]) if first.shape == (1, 1) and first[0, 0] != 0 else None

    @property
    def deadbeat_standard_error(self) -> float | None:
        """Delta-method standard error of ``1/h_dhat``: ``se(h) / h^2``."""
        first = self.estimate.first_markov
        if first.shape != (1, 1) or first[0, 0] == 0:
            return None
        return float(self.interval_standard_errors[self.estimate.delay][0, 0] / first[0, 0] ** 2)


def identification_study(built) -> IdentificationStudy:
    """Simulate the excited trial of ``verify.identification`` and estimate the Markov parameters.

    Parameters
    ----------
    built : optilc.design.Design
        A built design whose spec has ``verify.identification``.

    Returns
    -------
    IdentificationStudy

    Raises
    ------
    SpecError
        When the spec has no identification section, or from the estimate (input not exciting,
        delay undetermined), with the path ``verify.identification``.
    """
    from optilc.simulation.problem import LearningProblem

    options = built.spec.verify.identification
    if options is None:
        raise SpecError("the spec has no identification study", path="verify.identification")
    loop = built.actual_loop or built.loop
    label = "actual plant" if built.actual_loop is not None else "design model"
    samples = built.t.size
    channels = getattr(loop, "learned_channels", loop.nu)
    noise_std = built.spec.verify.noise.output_std if options.noise_std is None else options.noise_std
    rng = np.random.default_rng(options.seed)
    u = options.excitation * rng.standard_normal((samples, channels))
    noise = noise_std * rng.standard_normal((samples, loop.ny)) if noise_std > 0 else None
    trial = loop.simulate(u, np.zeros((samples, loop.ny)), noise=noise)
    y = trial.y + (0.0 if noise is None else noise)
    try:
        estimate = estimate_markov(u, y, parameters=options.parameters, confidence=options.confidence)
    except SpecError as error:
        raise SpecError(error.message, path="verify.identification") from None
    problem = LearningProblem(loop=loop, samples=samples)
    true = problem.markov[:options.parameters]
    coloured_se = coloured_delay = None
    from optilc.models.lifted import DENSE_LIMIT

    # The coloured covariance needs the dense (N, N) lifted S: analysis-sized records only.
    if built.loop.feedback is not None and (loop.ny, channels) == (1, 1) and samples <= DENSE_LIMIT:
        coloured_se = _coloured_standard_errors(u, y, estimate, _sensitivity(built.loop, samples))
        floor = ZERO_MARKOV_RELATIVE_TOLERANCE * float(np.max(np.abs(estimate.markov)))
        significant = np.abs(estimate.markov) > np.maximum(estimate.z * coloured_se, floor)
        lags = np.flatnonzero(significant.reshape(estimate.parameters, -1).any(axis=1))
        coloured_delay = int(lags[0]) if lags.size else None
    half = estimate.z * (estimate.standard_errors if coloured_se is None else coloured_se)
    low, high = estimate.markov - half, estimate.markov + half
    covered = (true >= low) & (true <= high)
    study = dict(estimate=estimate, true_markov=true, true_delay=problem.relative_degree, plant=label,
                 excitation=options.excitation, noise_std=float(noise_std), seed=options.seed, u=u, y=y,
                 interval_low=low, interval_high=high, covered=covered, coloured=loop.feedback is not None,
                 coloured_standard_errors=coloured_se, coloured_delay=coloured_delay)
    return IdentificationStudy(**study, statement=_statement(study, built))


def _sensitivity(loop, samples: int) -> np.ndarray:
    """(N, N) lifted output sensitivity (I + G K)^-1 of a SISO design loop (delay 0)."""
    import control

    from optilc.models.lifted import lift

    system = control.feedback(control.ss([], [], [], [[1.0]], loop.dt), loop.plant.system * loop.feedback.system)
    return lift(system, samples, delay=0).H


def _coloured_standard_errors(u, y, estimate: MarkovEstimate, S: np.ndarray) -> np.ndarray:
    """(K, 1, 1) standard errors of the least-squares Markov estimate for output noise S n (SISO)."""
    from optilc.analysis.markov_estimation import convolution_regressor

    T = convolution_regressor(np.asarray(u, dtype=float).reshape(-1, 1), estimate.parameters)
    P = np.linalg.pinv(T.T @ T)
    residual = np.asarray(y, dtype=float).reshape(-1) - T @ estimate.markov[:, 0, 0]
    SS = S @ S.T
    projection = T @ P @ T.T
    scale = float(np.trace(SS) - np.trace(projection @ SS))
    variance = float(residual @ residual) / scale
    covariance = variance * P @ T.T @ SS @ T @ P
    return np.sqrt(np.maximum(np.diag(covariance), 0.0)).reshape(-1, 1, 1)


def _statement(study: dict, built) -> str:
    estimate = study["estimate"]
    m, d = study["true_delay"], estimate.delay
    text = (f"From one excited trial of the {study['plant']} (excitation std {study['excitation']:g}, "
            f"measurement noise std {study['noise_std']:g}) the estimated delay is {d} samples (true relative "
            f"degree {m}); {int(np.sum(study['covered']))} of {study['covered'].size} true Markov parameters lie "
            f"in their {100 * estimate.confidence:.3g} % intervals.")
    law_delay = getattr(built.law, "delay", None)
    if d > m:
        text += (f" The first {d - m} Markov parameter(s) are hidden by the noise, so a design from this "
                 f"record would assume delay {d}, longer than the true one (ILC-NOTES section 2).")
    elif d < m:
        text += f" Noise made a zero Markov parameter look significant: a design would assume too short a delay {d}."
    else:
        text += f" A design from this record would assume the true delay {d}."
    if study["coloured_standard_errors"] is not None:
        text += (" With feedback the output noise is S n (coloured): the intervals use standard errors for that "
                 "noise, computed with the design model's S")
        if study["coloured_delay"] is not None and study["coloured_delay"] != d:
            text += f", against which the first significant lag is {study['coloured_delay']}"
        text += "."
    if law_delay is not None:
        text += f" The spec's law assumes delay {law_delay}."
    return text
