"""Assessment of simulated trials: the prediction of the design model against what the trials did."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.certificate import parameter_iteration
from optilc.analysis.lifted_iteration import expand_gain, fixed_point
from optilc.errors import SpecError
from optilc.models.lifted import is_long

__all__ = ['Assessment', 'assess']


@dataclass(frozen=True)
class Assessment:
    """Simulated trials against what the lifted model predicts.

    Attributes
    ----------
    predicted_error_norm : (trials+1,) ndarray
        Error 2-norms the lifted design model predicts from the simulated trial-0 error.
    simulated_error_norm : (trials+1,) ndarray
    ratios : (trials,) ndarray
        Simulated ``||e_{k+1}|| / ||e_k||``.
    prediction_deviation : float
        ``max_k |simulated - predicted| / ||e_0||`` (0 up to round-off on the design model
        without noise; large on a mismatched plant).
    limit_error_norm : float
        Error 2-norm of the predicted fixed point (0 without a Q-filter).
    feedback_reduction : float
        ``||u_fb,final|| / ||u_fb,0||`` (NaN without feedback).
    """

    predicted_error_norm: np.ndarray
    simulated_error_norm: np.ndarray
    ratios: np.ndarray
    prediction_deviation: float
    limit_error_norm: float
    feedback_reduction: float


def assess(history, law, problem) -> Assessment:
    """Compare a History with the lifted model's prediction of the same trials.

    The prediction iterates ``u_{k+1} = Q (u_k + A e_k)``, ``e_k = e_0 - H u_k`` on the lifted
    window from the simulated trial-0 error; samples before the window (``t < d``) cannot be
    changed by learning and are carried unchanged.
    """
    if getattr(law, "nonlinear", False) or not getattr(law, "linear", True):
        return _assess_on_design_model(history, law, problem)
    delay = law.init(problem).delay
    lifted = problem.lifted(delay)
    d, n = lifted.delay, lifted.samples
    e0 = history.trials[0].e
    before = np.linalg.norm(e0[:d])
    inside0 = e0[d:d + n]
    if getattr(law, "name", "") == "parameterised":
        predicted, limit = _predict_parameterised(law, problem, lifted, inside0.reshape(-1),
                                                  len(history.trials))
    elif is_long(lifted):
        predicted, limit = _predict_matrix_free(law, problem, lifted, e0, len(history.trials))
    else:
        linear = law.linear_model(problem)
        predicted, limit = _predict_dense(lifted, linear, inside0.reshape(-1), len(history.trials))
    return _assessment(history, np.hypot(before, predicted), float(np.hypot(before, limit)))


def _assessment(history, predicted: np.ndarray, limit: float) -> Assessment:
    """The simulated trials of ``history`` against the ``predicted`` error norms and limit."""
    simulated = history.error_norm
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = simulated[1:] / simulated[:-1]
    feedback = history.feedback_norm
    return Assessment(
        predicted_error_norm=predicted,
        simulated_error_norm=simulated,
        ratios=ratios,
        prediction_deviation=float(np.max(np.abs(simulated - predicted)) / max(simulated[0], 1e-300)),
        limit_error_norm=limit,
        feedback_reduction=float(feedback[-1] / feedback[0]) if feedback[0] > 0 else float("nan"),
    )


def _assess_on_design_model(history, law, problem) -> Assessment:
    """A non-linear law (Newton ILC, steepest-descent gradient ILC) has no lifted model: its prediction is the
    design model itself.

    The same law runs the same number of trials on the non-linear design loop (the problem's
    reference and repetitive disturbances, no noise); on the design model the prediction equals
    the simulation, on an actual plant the deviation measures the mismatch. No limit is
    predicted (NaN). A history that ran on the design loop without measurement noise or
    trial-varying disturbances (taken to be the problem's own) is its own prediction: the
    second run would repeat it exactly, so it is not made.
    """
    from optilc.simulation.experiment import run

    if problem.reference is None:
        raise SpecError(f"assessing {law.name} learning needs the task's reference in the LearningProblem",
                        path="task.reference")
    deterministic = problem.disturbances is None or not problem.disturbances.varies_per_trial
    if not history.actual and deterministic:
        # The same law on the same noise-free design loop: a second run would repeat these trials exactly.
        return _assessment(history, history.error_norm, float("nan"))
    quiet = None if problem.disturbances is None else problem.disturbances.repetitive()
    model = run(problem.loop, law, reference=problem.reference, trials=len(history.trials) - 1, disturbances=quiet,
                reference_rate=problem.reference_rate, reference_acceleration=problem.reference_acceleration)
    return _assessment(history, model.error_norm, float("nan"))


def _predict_dense(lifted, linear, inside0, count):
    """Error norms of ``u <- Q (u + A e)``, ``e = e_0 - H u`` with dense lifted matrices."""
    H = lifted.H
    A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(lifted.nu, lifted.ny))
    Q = np.eye(H.shape[1]) if linear.Q is None else linear.Q
    u = np.zeros(H.shape[1])
    norms = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(count):
            e = inside0 - H @ u
            norms.append(np.linalg.norm(e))
            u = Q @ (u + A @ e)
    try:
        _, e_star = fixed_point(H, A, linear.Q, inside0)
        limit = np.linalg.norm(e_star)
    except np.linalg.LinAlgError:
        limit = float("nan")
    return np.asarray(norms), limit


def _predict_parameterised(law, problem, lifted, inside0, count):
    """Error norms of the unconstrained parameter iteration, and of its fixed point."""
    iteration = parameter_iteration(law, problem)
    H, Psi_w = lifted.H, law.Psi[:lifted.samples]
    M, c = iteration.convergence.iteration_matrix, iteration.input_gain @ inside0
    theta = np.zeros(M.shape[0])
    norms = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(count):
            norms.append(np.linalg.norm(inside0 - H @ (Psi_w @ theta)))
            theta = M @ theta + c
    try:
        _, error_star = iteration.fixed_point(H, Psi_w, inside0)
        limit = np.linalg.norm(error_star)
    except np.linalg.LinAlgError:
        limit = float("nan")
    return np.asarray(norms), limit


def _predict_matrix_free(law, problem, lifted, e0, count):
    """Error norms the design model predicts, applying H by convolution and the law's own update.

    ``e_k = e_0 - H u_k`` on the window (``lifted.apply``), ``u_{k+1} = law.update(u_k, e_k)``:
    no dense matrix, so it works for long trials. The limit is not computed (NaN).
    """
    workspace = law.init(problem)
    d, n = lifted.delay, lifted.samples
    u = np.zeros((problem.samples, problem.nu))
    inside0 = e0[d:d + n]
    norms = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(count):
            window = inside0 - lifted.apply(u[:n])
            norms.append(np.linalg.norm(window))
            error = np.array(e0, dtype=float, copy=True)
            error[d:d + n] = window
            u = law.update(workspace, u, error)
    return np.asarray(norms), float("nan")
