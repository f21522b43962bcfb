"""Studies run after a design: the learned feed-forward applied to other tasks, without learning.

Also re-exported here: the assumed-delay study (:mod:`optilc.studies.delay`), the Monte Carlo
batch under non-repetitive noise and disturbances (:mod:`optilc.studies.monte_carlo`) and the delay /
Markov estimate from one excited trial (:mod:`optilc.studies.identification`).

:func:`generalisation` takes the parameters theta a parameterised law learned and applies
``u_ff = Psi' theta`` to the same spec with the reference scaled by a factor, or with other
task-variable values (plant and scheduled regressors rebuilt for them), and simulates one trial.
For a linear plant and regressors built from the reference, scaling the reference scales the
feed-forward with it, so the error scales too: a parameterised feed-forward generalises where a
per-sample one learned for one task would not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc import design as design_module

__all__ = ["GeneralisationResult", "NoiseStudy", "generalisation", "noise_study"]


@dataclass(frozen=True)
class GeneralisationResult:
    """One task the learned feed-forward was applied to.

    Attributes
    ----------
    label : str
    reference_scale : float
    variables : dict of str to float
        Task-variable values of this case.
    error_norm, error_rms, error_max : float
        Of the trial with the learned feed-forward (no further learning).
    baseline_error_norm : float
        The same trial without feed-forward (feedback alone), for comparison.
    """

    label: str
    reference_scale: float
    variables: dict
    error_norm: float
    error_rms: float
    error_max: float
    baseline_error_norm: float


def generalisation(spec, theta: np.ndarray, *, scales=(), variables: dict | None = None, allow_dirs=()):
    """Apply a learned theta to scaled references and to other task-variable values.

    Parameters
    ----------
    spec : DesignSpec
        The spec the parameters were learned on (its law must be ``parameterised``).
    theta : (p,) ndarray
        Learned parameters (the last trial's).
    scales : sequence of float
        Reference scale factors.
    variables : dict of str to float, optional
        Other task-variable values (one further case).
    allow_dirs : sequence of path-like
        Folders besides the spec's own that its files may come from (as for ``design.build``).

    Returns
    -------
    tuple of GeneralisationResult
    """
    cases = [(f"reference x {s:g}", float(s), None) for s in scales]
    if variables:
        text = ", ".join(f"{k} = {v:g}" for k, v in variables.items())
        cases.append((f"task variables {text}", 1.0, dict(variables)))
    results = []
    for label, scale, values in cases:
        built = design_module.build(spec, variables=values, reference_scale=scale, allow_dirs=allow_dirs)
        u_ff = (built.law.Psi @ theta)[:, None]
        kwargs = dict(output_disturbance=built.disturbances.output, input_disturbance=built.disturbances.input)
        trial = built.loop.simulate(u_ff, built.reference, **kwargs)
        baseline = built.loop.simulate(np.zeros_like(u_ff), built.reference, **kwargs)
        e = trial.e.reshape(-1)
        results.append(GeneralisationResult(
            label=label, reference_scale=scale, variables={**spec.task.variables, **(values or {})},
            error_norm=float(np.linalg.norm(e)), error_rms=float(np.sqrt(np.mean(e ** 2))),
            error_max=float(np.max(np.abs(e))), baseline_error_norm=float(np.linalg.norm(baseline.e))))
    return tuple(results)


@dataclass(frozen=True)
class NoiseStudy:
    """Monte Carlo batch of noisy trials against the predicted stationary covariance.

    Attributes
    ----------
    runs : int
        Seeded runs (seeds ``seed + 1 ... seed + runs``).
    measured_rms_mean, measured_rms_low, measured_rms_high : (trials+1,) ndarray
        Per trial, the mean and the 5 % / 95 % quantiles over the runs of the RMS of the
        *measured* error over the learning window (what the law sees).
    predicted_rms : float
        ``sqrt(trace(Sigma_e) / n)`` from :func:`optilc.analysis.noise.noise_covariance`, with the noise
        as it reaches the measured error, ``W = std^2 S_w S_w'`` (S_w the window rows of the
        lifted sensitivity ``(I + G K)^{-1}``; ``S = I`` without feedback).
    noise_free_rms : (trials+1,) ndarray
        The same RMS without noise (the repetitive part, which learning removes).
    amplification : float
        ``trace(Sigma_e) / trace(W)``.
    """

    runs: int
    measured_rms_mean: np.ndarray
    measured_rms_low: np.ndarray
    measured_rms_high: np.ndarray
    predicted_rms: float
    noise_free_rms: np.ndarray
    amplification: float


def noise_study(built, *, runs: int) -> NoiseStudy:
    """Run ``runs`` seeded noisy experiments and predict their stationary error covariance.

    The measured error obeys ``e_k = e_0 - H u_k + w_k`` with ``w_k = -S n_k`` for measurement
    noise ``n_k`` (std ``verify.noise.output_std``, new every trial), which is ILC-NOTES
    section 5's model with ``W = std^2 S_w S_w'``. This is the measured-error part of
    :func:`optilc.studies.monte_carlo.monte_carlo_study` (which also covers trial-varying disturbances,
    the true error and per-sample variance profiles), with the same seeds and numbers.
    """
    from optilc.studies.monte_carlo import monte_carlo_study

    study = monte_carlo_study(built, runs=runs)
    return NoiseStudy(runs=study.runs, measured_rms_mean=study.measured_rms_mean,
                      measured_rms_low=study.measured_rms_low, measured_rms_high=study.measured_rms_high,
                      predicted_rms=study.predicted_rms, noise_free_rms=study.noise_free_rms,
                      amplification=study.amplification)
