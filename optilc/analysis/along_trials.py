"""A linear law's iteration linearised along the trials of a non-linear loop (exact trial Jacobians)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError
from optilc.models.lifted import DENSE_LIMIT
from optilc.simulation.trial_map import TrialMap

__all__ = ['TrajectoryIterations', 'trajectory_iterations']


@dataclass(frozen=True)
class TrajectoryIterations:
    """A linear law's trial-to-trial iteration, linearised along trials of a non-linear loop.

    Near the feed-forward ``u_k`` of trial k the error obeys ``e_{k+1} ~= M_k e_k`` with

        M_k = I - J_k A              (no Q-filter; error domain)
        M_k = Q (I - A J_k)          (Q-filtered laws; input domain)

    where ``J_k`` is the exact Jacobian of the trial map ``u_ff -> y`` at ``u_k`` on the
    learning window (an LTV lifted model, from CasADi AD), and ``A``, ``Q`` are the law's
    lifted gain and filter. For an LTI loop ``J_k = H`` for every k and this is the certificate.

    Attributes
    ----------
    trials : tuple of int
        The trials evaluated (first, last and a few in between).
    spectral_radius, max_singular_value : (len(trials),) ndarray
        ``rho(M_k)`` and ``||M_k||_2``.
    statement : str
        What these numbers say, and what they do not.
    """

    trials: tuple[int, ...]
    spectral_radius: np.ndarray
    max_singular_value: np.ndarray
    statement: str


def trajectory_iterations(law, problem, history, *, picks: int = 6) -> TrajectoryIterations | None:
    """Linearise a linear law's iteration along the trials of ``history`` (None when not affordable).

    Parameters
    ----------
    law : LearningLaw
        A linear law (``law.linear_model(problem)``).
    problem : LearningProblem
        The design loop with the task's ``reference`` and ``disturbances``.
    history : History
        Trials whose feed-forward inputs are the linearisation points.
    picks : int
        How many trials to evaluate at most (evenly spaced, first and last included).

    Returns
    -------
    TrajectoryIterations or None
        None when the window exceeds ``DENSE_LIMIT`` samples x channels (dense Jacobians).
    """
    from optilc.analysis.lifted_iteration import block_triangular_eigenvalues, expand_gain

    if problem.reference is None:
        raise SpecError("the trajectory linearisation needs the task's reference", path="task.reference")
    linear = law.linear_model(problem)
    lifted = linear.lifted
    d, n, ny, nu = lifted.delay, lifted.samples, lifted.ny, lifted.nu
    if problem.samples * max(ny, nu) > DENSE_LIMIT:
        return None
    disturbances = problem.disturbances
    trial_map = TrialMap(loop=problem.loop, reference=problem.reference,
                         output_disturbance=None if disturbances is None else disturbances.output,
                         input_disturbance=None if disturbances is None else disturbances.input)
    A = expand_gain(linear.A, rows=n * nu, cols=n * ny, block=(nu, ny))
    count = len(history.trials)
    chosen = tuple(sorted({int(i) for i in np.linspace(0, count - 1, min(picks, count)).round()}))
    rho, sigma = [], []
    for k in chosen:
        J = trial_map.jacobian(history.trials[k].u_ff)[d * ny:(d + n) * ny, :n * nu]
        if linear.Q is None:
            M = np.eye(n * ny) - J @ A
        else:
            M = linear.Q @ (np.eye(n * nu) - A @ J)
        # Causal laws keep M block triangular: its eigenvalues are read from the diagonal blocks.
        eigenvalues = block_triangular_eigenvalues(M, ny if linear.Q is None else nu)
        rho.append(float(np.max(np.abs(eigenvalues))))
        sigma.append(float(np.linalg.norm(M, 2)))
    rho, sigma = np.array(rho), np.array(sigma)
    statement = (f"Linearised along trials {', '.join(map(str, chosen))} of the non-linear loop (exact trial "
                 f"Jacobians J_k at each trial's feed-forward, an LTV lifted model), the iteration "
                 f"{'I - J_k A' if linear.Q is None else 'Q (I - A J_k)'} has spectral radius from "
                 f"{rho.min():.4g} to {rho.max():.4g} and largest singular value from {sigma.min():.4g} to "
                 f"{sigma.max():.4g}. "
                 + ("Every evaluated linearisation contracts in the 2-norm (local monotone convergence there). "
                    if np.all(sigma < 1) else
                    "Not every evaluated linearisation contracts in the 2-norm. " if np.all(rho < 1) else
                    "Some evaluated linearisation is not convergent (rho >= 1). ")
                 + "These are local statements at the evaluated trials, not a proof for the non-linear loop.")
    return TrajectoryIterations(trials=chosen, spectral_radius=rho, max_singular_value=sigma, statement=statement)
