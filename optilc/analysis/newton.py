"""The local certificate of Newton ILC from the exact trial Jacobian."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.models.lifted import DENSE_LIMIT
from optilc.simulation.loop import TwoDofLoop, _as_signal
from optilc.simulation.trial_map import TrialMap

__all__ = ['NewtonCertificate', 'newton_certificate']


@dataclass(frozen=True)
class NewtonCertificate:
    """Local convergence of Newton / Gauss-Newton ILC about one feed-forward, from exact Jacobians.

    Near a feed-forward ``u`` the trial error obeys ``e_{k+1} ~= M e_k`` with

        M = I - beta J_plant (J_model)^{-1}                        (Newton)
        M = I - beta J_plant (J_model' J_model + reg I)^{-1} J_model'   (Gauss-Newton)

    on the learning window; with plant = model and Newton, ``M = (1 - beta) I``.

    Attributes
    ----------
    law : str
    method : str
    beta : float
    delay, window : int
        Assumed delay and window length ``n = N - delay``.
    plants : int
        1 (design model only) or 2 (design model and the given actual loop).
    gain_range : (float, float)
        Smallest and largest singular value of the model's ``g(t)`` at ``u`` (SISO: ``|g|``).
    gain_range_actual : (float, float) or None
        The same for the actual loop.
    spectral_radius : float
        ``rho(M)``: exact from the diagonal blocks for Newton with the structural delay (``M``
        is block lower triangular), from the dense ``M`` for small windows otherwise, else NaN.
    max_singular_value : float
        ``||M||_2`` from the dense window Jacobians (small windows only; NaN beyond
        ``DENSE_LIMIT``), or ``|1 - beta|`` exactly on the design model with Newton.
    condition_number : float
        Of the model's window Jacobian (small windows only; NaN otherwise).
    robust : None
        Always None: no plant set is covered.
    statement : str
        What this shows, and what it does not.
    """

    law: str
    method: str
    beta: float
    delay: int
    window: int
    plants: int
    gain_range: tuple[float, float]
    gain_range_actual: tuple[float, float] | None
    spectral_radius: float
    max_singular_value: float
    condition_number: float
    robust: None
    statement: str


def newton_certificate(law, problem, *, u_ff: np.ndarray | None = None,
                       actual: TwoDofLoop | None = None) -> NewtonCertificate:
    """Local convergence certificate of a :class:`~optilc.laws.newton.NewtonIlc` law.

    Parameters
    ----------
    law : NewtonIlc
    problem : LearningProblem
        With ``reference`` (and ``disturbances``), as :func:`optilc.simulation.experiment.run` builds it.
    u_ff : (N, nl) ndarray, optional
        Feed-forward to linearise about (default zero, trial 0).
    actual : TwoDofLoop, optional
        A plant other than the design model, to check the local mismatch iteration.

    Returns
    -------
    NewtonCertificate
    """
    workspace = law.init(problem)
    model = workspace.data["trial_map"]
    d, n, N = workspace.delay, workspace.window, workspace.samples
    u = np.zeros((N, model.nu)) if u_ff is None else _as_signal(u_ff, N, model.nu, "u_ff")
    structural = workspace.data["structural_delay"]
    plant = model if actual is None else TrialMap(loop=actual, reference=model.reference,
                                                  output_disturbance=model.output_disturbance,
                                                  input_disturbance=model.input_disturbance)

    def sigma_range(gains):
        s = np.linalg.svd(gains, compute_uv=False)
        return float(s.min()), float(s.max())

    g_model = model.gains(u, structural)
    g_plant = None if actual is None else plant.gains(u, structural)
    small = N * max(model.nu, model.ny) <= DENSE_LIMIT
    beta = float(law.beta)
    rho = sigma_max = condition = math.nan
    newton_exact = law.method == "newton" and d == structural
    if newton_exact:
        if actual is None:
            rho = sigma_max = abs(1 - beta)
        else:
            # M is block lower triangular: its eigenvalues are those of I - beta g_plant(t) g_model(t)^-1.
            blocks = np.eye(model.ny) - beta * g_plant @ np.linalg.inv(g_model)
            rho = float(np.max(np.abs(np.linalg.eigvals(blocks))))
    if small:
        rows, cols = slice(d * model.ny, (d + n) * model.ny), slice(0, n * model.nu)
        Jm = model.jacobian(u)[rows, cols]
        Jp = Jm if actual is None else plant.jacobian(u)[rows, cols]
        singular = np.linalg.svd(Jm, compute_uv=False)
        condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
        if law.method == "newton":
            inverse = np.linalg.solve(Jm.T, Jp.T).T  # Jp Jm^-1
        else:
            inverse = Jp @ np.linalg.solve(Jm.T @ Jm + law.regularisation * np.eye(Jm.shape[1]), Jm.T)
        M = np.eye(Jm.shape[0]) - beta * inverse
        if actual is not None or not newton_exact:
            sigma_max = float(np.linalg.norm(M, 2))
        if not newton_exact:
            rho = float(np.max(np.abs(np.linalg.eigvals(M))))
    where = "at u_ff = 0 (trial 0)" if u_ff is None else "at the given feed-forward"
    parts = [f"Local analysis of {law.method} ILC (beta = {beta:g}, delay {d}, {n}-sample window) {where}: "
             f"the model's instantaneous gain |g(t)| lies in [{sigma_range(g_model)[0]:.4g}, "
             f"{sigma_range(g_model)[1]:.4g}]"
             + (f", the window Jacobian's condition number is {condition:.4g}" if small else "")
             + "."]
    if actual is None:
        parts.append(f"On the design model the linearised error iteration has spectral radius {rho:.4g}"
                     + (f" and norm {sigma_max:.4g}" if np.isfinite(sigma_max) else "")
                     + (": with beta = 1 the error converges locally quadratically (Newton's method, J invertible "
                        "and Lipschitz near the solution)" if newton_exact and beta == 1 else
                        f": locally linear convergence at rate {rho:.4g} per trial" if rho < 1 else
                        ": NOT locally convergent")
                     + ".")
    else:
        parts.append(f"On the actual loop the linearised iteration e <- (I - beta J_plant J_model^-1) e has spectral "
                     f"radius {rho:.4g}" + (f" and norm {sigma_max:.4g}" if np.isfinite(sigma_max) else "")
                     + (": locally convergent" if rho < 1 else ": NOT locally convergent") + ".")
    parts.append("This is a local statement about one linearisation point, not a proof for every trial: far from "
                 "it the full step may overshoot (use beta < 1), and a gain that vanishes makes the step fail.")
    return NewtonCertificate(law=law.name, method=law.method, beta=beta, delay=d, window=n,
                             plants=1 if actual is None else 2, gain_range=sigma_range(g_model),
                             gain_range_actual=None if g_plant is None else sigma_range(g_plant),
                             spectral_radius=float(rho), max_singular_value=float(sigma_max),
                             condition_number=condition, robust=None, statement=" ".join(parts))
