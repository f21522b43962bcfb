"""Monte Carlo verification under non-repetitive noise and disturbances (ILC-NOTES section 5).

Three seeded sources are new in every trial (``verify.noise``): measurement noise ``n_k``
(white, std ``output_std``), an output disturbance ``v_k`` and an input disturbance ``d_k``
(stationary first-order noise of std ``output_disturbance_std`` / ``input_disturbance_std`` and
pole ``disturbance_pole``). In the feed-forward loop with lifted plant G (delay 0, whole trial),
controller K and sensitivity ``S = (I + G K)^-1``::

    e_m = r - y - n = S (r - vbar - G dbar) - H u - S (v_k + G d_k + n_k)      (measured)
    e   = r - y     = e_m + n_k                                                   (true)

(the pre-filter structure has the same disturbance terms, with H = T), so the law learns
from ``e_m`` with the non-repetitive part ``w_m = -S (v + G d + n)`` and the
true error carries ``w_t = -S (v + G d) + (I - S) n`` (``I - S`` the complementary sensitivity:
the sensor noise the feedback feeds into the plant). With ``V``, ``D``, ``N_`` the covariances of
``v_k``, ``d_k``, ``n_k`` (window rows of the lifted operators)::

    W_m = S (V + G D G' + N_) S'           W_t = S (V + G D G') S' + (I - S) N_ (I - S)'
    Sigma_u = M Sigma_u M' + B W_m B'      (M = Q (I - A H), B = Q A; noise_covariance)
    Sigma_m = H Sigma_u H' + W_m           Sigma_t = H Sigma_u H' + W_t

There is no cross term: ``u_k`` depends only on earlier trials' disturbances. After a finite
number K of trials from a deterministic start, ``Sigma_u(K) = sum_{j<K} M^j B W_m B' M'^j``
(the transient covariance), which tends to the stationary one.

:func:`monte_carlo_study` runs ``runs`` seeded experiments of the design loop, measures the
per-sample variance of both errors about the noise-free run (the exact mean, the loop being
linear) in the last trial, and the RMS per trial, against these predictions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError

__all__ = ["MonteCarloStudy", "NoisePrediction", "monte_carlo_study", "predict_noise"]

#: Two-sided probability of the chi-square band drawn around the predicted variance profile.
BAND_PROBABILITY = 0.90


@dataclass(frozen=True)
class NoisePrediction:
    """Predicted covariances of the window errors under the non-repetitive sources.

    Attributes
    ----------
    delay, window : int
        Assumed delay d and window length n (rows ``d .. d+n-1`` of a trial).
    W_measured, W_true : (n*ny, n*ny) ndarray
        Covariance of the non-repetitive part of the measured / true error of one trial.
    sigma_measured, sigma_true : (n*ny, n*ny) ndarray
        Stationary covariances ``Sigma_m``, ``Sigma_t``.
    sigma_measured_trial, sigma_true_trial : (n*ny, n*ny) ndarray
        The same after ``trials`` learning trials from a deterministic start (transient).
    trials : int
    sources : dict of str to float
        ``trace`` of each source's contribution to ``W_m`` (``noise``, ``output disturbance``,
        ``input disturbance``).
    amplification : float
        ``trace(Sigma_m) / trace(W_m)``.
    spectral_radius : float
        Of the learning iteration M.
    """

    delay: int
    window: int
    W_measured: np.ndarray
    W_true: np.ndarray
    sigma_measured: np.ndarray
    sigma_true: np.ndarray
    sigma_measured_trial: np.ndarray
    sigma_true_trial: np.ndarray
    trials: int
    sources: dict
    amplification: float
    spectral_radius: float


@dataclass(frozen=True)
class MonteCarloStudy:
    """Seeded Monte Carlo batch against :class:`NoisePrediction` (a superset of NoiseStudy).

    Attributes
    ----------
    runs : int
        Seeded runs (seeds ``seed + 1 ... seed + runs``).
    measured_rms_mean, measured_rms_low, measured_rms_high : (trials+1,) ndarray
        Per trial, the mean and 5 % / 95 % quantiles over the runs of the RMS of the measured
        error over the window (what the law sees).
    true_rms_mean : (trials+1,) ndarray
        Mean over the runs of the RMS of the true error ``r - y`` over the window.
    predicted_rms, predicted_true_rms : float
        ``sqrt(trace(Sigma) / (n ny))`` of the stationary measured / true covariance.
    noise_free_rms : (trials+1,) ndarray
        The same RMS without any non-repetitive source (what learning removes).
    amplification : float
        ``trace(Sigma_m) / trace(W_m)``.
    measured_variance, true_variance : (n*ny,) ndarray
        Per window sample, the mean over the runs of the squared deviation of the last trial's
        measured / true error from the noise-free run.
    predicted_variance, predicted_true_variance : (n*ny,) ndarray
        ``diag`` of the last trial's (transient) predicted covariances.
    stationary_variance, stationary_true_variance : (n*ny,) ndarray
        ``diag`` of the stationary covariances.
    band_low, band_high : (n*ny,) ndarray
        Central ``BAND_PROBABILITY`` chi-square band of ``measured_variance`` if the prediction
        is right: ``predicted_variance * chi2_q(runs) / runs``.
    window_times : (n,) ndarray
        Times of the window samples, s.
    prediction : NoisePrediction
    """

    runs: int
    measured_rms_mean: np.ndarray
    measured_rms_low: np.ndarray
    measured_rms_high: np.ndarray
    true_rms_mean: np.ndarray
    predicted_rms: float
    predicted_true_rms: float
    noise_free_rms: np.ndarray
    amplification: float
    measured_variance: np.ndarray
    true_variance: np.ndarray
    predicted_variance: np.ndarray
    predicted_true_variance: np.ndarray
    stationary_variance: np.ndarray
    stationary_true_variance: np.ndarray
    band_low: np.ndarray
    band_high: np.ndarray
    window_times: np.ndarray
    prediction: NoisePrediction

    @property
    def band_coverage(self) -> float:
        """Fraction of window samples whose measured variance lies inside the band."""
        inside = (self.measured_variance >= self.band_low) & (self.measured_variance <= self.band_high)
        return float(np.mean(inside))


def _lifted_full(system, samples: int) -> np.ndarray:
    from optilc.models.lifted import lift

    return lift(system, samples, delay=0).H


def predict_noise(built, *, trials: int | None = None) -> NoisePrediction:
    """Predicted stationary and trial-K covariances of the measured and true window errors.

    Parameters
    ----------
    built : optilc.design.Design
        A built design: its loop (feed-forward structure, LTI plant), law and the
        ``Disturbances`` (``noise_std``, ``output_varying_std``, ``input_varying_std``,
        ``varying_pole``).
    trials : int, optional
        K of the transient covariance (default the design's ``verify.trials``).

    Returns
    -------
    NoisePrediction

    Raises
    ------
    SpecError
        For a loop the linear prediction does not describe (actuator limits, a plant without a
        linear model) or a window above ``DENSE_LIMIT``.

    Notes
    -----
    In the pre-filter structure the learned signal is the set-point correction rho and H is
    the lifted complementary sensitivity T; the disturbances still reach the measured error
    through S (``e_m = r - T (Q r + rho - n) - S (v + G d) - n``), so the same formulas hold.
    """
    import control

    from optilc.analysis.lifted_iteration import expand_gain
    from optilc.analysis.noise import ar1_covariance, noise_covariance
    from optilc.simulation.problem import LearningProblem

    loop, source = built.loop, built.disturbances
    trials = built.trials if trials is None else int(trials)
    if getattr(loop, "actuator", None) is not None:
        raise SpecError("the noise prediction covers linear loops only: actuator limits make the loop non-linear",
                        path="verify.noise.runs")
    if not hasattr(loop.plant, "system"):
        raise SpecError("the noise prediction needs a linear plant model", path="verify.noise.runs")
    samples = built.t.size
    problem = LearningProblem(loop=loop, samples=samples)
    linear = built.law.linear_model(problem)
    lifted = linear.lifted
    H, d, n = lifted.H, lifted.delay, lifted.samples
    ny, nu = loop.ny, loop.nu
    rows = slice(d * ny, (d + n) * ny)
    G = _lifted_full(loop.plant.system, samples)
    if loop.feedback is None:
        S = np.eye(samples * ny)
    else:
        S = _lifted_full(control.feedback(control.ss([], [], [], np.eye(ny), loop.dt),
                                          loop.plant.system * loop.feedback.system), samples)
    pole = source.varying_pole
    correlation = ar1_covariance(samples, std=1.0, pole=pole)
    V = np.kron(correlation, np.eye(ny)) * source.output_varying_std ** 2
    D = np.kron(correlation, np.eye(nu)) * source.input_varying_std ** 2
    noise = source.noise_std ** 2 * np.eye(samples * ny)
    S_w = S[rows]
    parts = {"noise": S_w @ noise @ S_w.T, "output disturbance": S_w @ V @ S_w.T,
             "input disturbance": S_w @ G @ D @ G.T @ S_w.T}
    W_measured = sum(parts.values())
    complementary = (np.eye(samples * ny) - S)[rows]
    W_true = parts["output disturbance"] + parts["input disturbance"] + complementary @ noise @ complementary.T
    A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(problem.nu, ny))
    stationary = noise_covariance(H, A, W_measured, Q=linear.Q)
    Q = np.eye(H.shape[1]) if linear.Q is None else linear.Q
    M, B = Q @ (np.eye(H.shape[1]) - A @ H), Q @ A
    forcing = B @ W_measured @ B.T
    sigma_u = np.zeros_like(forcing)
    for _ in range(trials):
        sigma_u = M @ sigma_u @ M.T + forcing
    common = H @ stationary.sigma_u @ H.T
    common_trial = H @ sigma_u @ H.T
    return NoisePrediction(
        delay=d, window=n, W_measured=W_measured, W_true=W_true,
        sigma_measured=_symmetric(common + W_measured), sigma_true=_symmetric(common + W_true),
        sigma_measured_trial=_symmetric(common_trial + W_measured), sigma_true_trial=_symmetric(common_trial + W_true),
        trials=trials, sources={name: float(np.trace(part)) for name, part in parts.items()},
        amplification=float(stationary.amplification), spectral_radius=stationary.spectral_radius)


def _symmetric(matrix: np.ndarray) -> np.ndarray:
    return 0.5 * (matrix + matrix.T)


def monte_carlo_study(built, *, runs: int) -> MonteCarloStudy:
    """Run ``runs`` seeded experiments of the design loop and compare with :func:`predict_noise`.

    Run ``r`` (1-based) uses ``Disturbances`` with seed ``verify.noise.seed + r``: the same
    seeds as the measurement-noise study of earlier versions, so its numbers are unchanged when
    only ``output_std`` is set.

    Parameters
    ----------
    built : optilc.design.Design
    runs : int
        Number of runs (>= 1; the variance is taken about the noise-free run, the exact mean).

    Returns
    -------
    MonteCarloStudy
    """
    from dataclasses import replace

    from scipy.stats import chi2

    from optilc.simulation import experiment as ilc
    from optilc.simulation.experiment import Disturbances

    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise SpecError(f"expected a positive number of runs, got {runs!r}", path="verify.noise.runs")
    prediction = predict_noise(built)
    d, n = prediction.delay, prediction.window
    base = built.disturbances

    def windows(history):
        measured = history.stack("e_measured")[:, d:d + n].reshape(len(history.trials), -1)
        true = history.stack("e")[:, d:d + n].reshape(len(history.trials), -1)
        return measured, true

    def trial_run(disturbances):
        return windows(ilc.run(built.loop, built.law, reference=built.reference, trials=built.trials,
                               disturbances=disturbances))

    clean_measured, clean_true = trial_run(Disturbances(output=base.output, input=base.input))
    measured, true = [], []
    for index in range(1, runs + 1):
        m, t = trial_run(replace(base, seed=base.seed + index))
        measured.append(m)
        true.append(t)
    measured, true = np.asarray(measured), np.asarray(true)  # (runs, trials+1, n*ny)
    rms = np.sqrt(np.mean(measured ** 2, axis=2))
    true_rms = np.sqrt(np.mean(true ** 2, axis=2))
    measured_variance = np.mean((measured[:, -1] - clean_measured[-1]) ** 2, axis=0)
    true_variance = np.mean((true[:, -1] - clean_true[-1]) ** 2, axis=0)
    predicted_variance = np.diag(prediction.sigma_measured_trial).copy()
    tail = (1.0 - BAND_PROBABILITY) / 2.0
    size = prediction.sigma_measured.shape[0]
    return MonteCarloStudy(
        runs=runs, measured_rms_mean=rms.mean(axis=0), measured_rms_low=np.quantile(rms, 0.05, axis=0),
        measured_rms_high=np.quantile(rms, 0.95, axis=0), true_rms_mean=true_rms.mean(axis=0),
        predicted_rms=float(np.sqrt(np.trace(prediction.sigma_measured) / size)),
        predicted_true_rms=float(np.sqrt(np.trace(prediction.sigma_true) / size)),
        noise_free_rms=np.sqrt(np.mean(clean_measured ** 2, axis=1)), amplification=prediction.amplification,
        measured_variance=measured_variance, true_variance=true_variance, predicted_variance=predicted_variance,
        predicted_true_variance=np.diag(prediction.sigma_true_trial).copy(),
        stationary_variance=np.diag(prediction.sigma_measured).copy(),
        stationary_true_variance=np.diag(prediction.sigma_true).copy(),
        band_low=predicted_variance * chi2.ppf(tail, runs) / runs,
        band_high=predicted_variance * chi2.ppf(1.0 - tail, runs) / runs,
        window_times=built.t[d:d + n], prediction=prediction)
