"""Studies run after a design: the learned feed-forward applied to other tasks, without learning.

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

from . import design as design_module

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


def generalisation(spec, theta: np.ndarray, *, scales=(), variables: dict | None = None):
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
        built = design_module.build(spec, variables=values, reference_scale=scale)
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
        ``sqrt(trace(Sigma_e) / n)`` from :func:`optilc.noise.noise_covariance`, with the noise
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
    section 5's model with ``W = std^2 S_w S_w'``.
    """
    import control

    from . import ilc, lifted as lifted_module
    from .analysis import expand_gain
    from .ilc import Disturbances, LearningProblem
    from .noise import noise_covariance

    problem = LearningProblem(loop=built.loop, samples=built.t.size)
    linear = built.law.linear_model(problem)
    H, d, n = linear.lifted.H, linear.lifted.delay, linear.lifted.samples
    loop = built.loop
    if loop.feedback is None:
        sensitivity_rows = np.eye(built.t.size * loop.ny)[d * loop.ny:(d + n) * loop.ny]
    else:
        sensitivity = control.feedback(control.ss([], [], [], np.eye(loop.ny), loop.dt),
                                       loop.plant.system * loop.feedback.system)
        full = lifted_module.lift(sensitivity, built.t.size, delay=0).H
        sensitivity_rows = full[d * loop.ny:(d + n) * loop.ny]
    std = built.disturbances.noise_std
    W = std ** 2 * sensitivity_rows @ sensitivity_rows.T
    A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(loop.nu, loop.ny))
    prediction = noise_covariance(H, A, W, Q=linear.Q)
    base = built.disturbances

    def window_rms(history) -> np.ndarray:
        measured = history.stack("e_measured")[:, d:d + n]
        return np.sqrt(np.mean(measured.reshape(measured.shape[0], -1) ** 2, axis=1))

    rms = []
    for run_index in range(1, runs + 1):
        noisy = Disturbances(output=base.output, input=base.input, noise_std=std, seed=base.seed + run_index)
        rms.append(window_rms(ilc.run(built.loop, built.law, reference=built.reference, trials=built.trials,
                                      disturbances=noisy)))
    rms = np.asarray(rms)
    quiet = Disturbances(output=base.output, input=base.input)
    clean = window_rms(ilc.run(built.loop, built.law, reference=built.reference, trials=built.trials,
                               disturbances=quiet))
    return NoiseStudy(runs=runs, measured_rms_mean=rms.mean(axis=0), measured_rms_low=np.quantile(rms, 0.05, axis=0),
                      measured_rms_high=np.quantile(rms, 0.95, axis=0),
                      predicted_rms=float(np.sqrt(np.trace(prediction.sigma_e) / H.shape[0])),
                      noise_free_rms=clean, amplification=float(prediction.amplification))
