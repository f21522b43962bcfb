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

__all__ = ["GeneralisationResult", "generalisation"]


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
