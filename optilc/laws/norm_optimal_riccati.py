"""The norm-optimal update of long trials by a Riccati recursion on the state-space model, no lifted H.

The norm-optimal step (:class:`~optilc.laws.norm_optimal.NormOptimal`) minimises over the
change ``v = u_{k+1} - u_k`` of the window ``u(0 .. n-1)``

    J(v) = qe ||e_k - H v||^2 + s ||v||^2 + r ||u_k + v||^2,

with H the window's lifted model: ``y(d .. N-1)`` of the design map ``x_{t+1} = A x_t + B v_t``,
``y_t = C x_t + D v_t``, ``x_0 = 0``, driven by ``v`` on ``t < n`` and by nothing after. That is a
finite-horizon linear-quadratic problem with time-varying weights (the error counts from ``t = d``,
the input exists up to ``t = n - 1``), so with ``V_t(x) = x' P_t x - 2 p_t' x + const``:

    G_t = R_t + B' P_{t+1} B,    L_t = S_t' + B' P_{t+1} A,    K_t = G_t^{-1} L_t
    P_t = Q_t + A' P_{t+1} A - L_t' K_t                          (t < n; Q_t + A' P A after)
    p_t = q_t + A' p_{t+1} - L_t' k_t,  k_t = G_t^{-1} (rho_t + B' p_{t+1})
    v_t = -K_t x_t + k_t,               x_{t+1} = A x_t + B v_t

with ``Q_t = qe C'C``, ``S_t = qe C'D``, ``R_t = (s + r) I + qe D'D``, ``q_t = qe C' e_k(t)``,
``rho_t = qe D' e_k(t) - r u_k(t)`` for ``t >= d`` (no error terms before). ``P``, ``G`` and ``K``
do not depend on the trial: :func:`riccati_gains` computes them once per experiment, O(N n_x^3)
time and O(N n_x^2) memory; each update is then two linear recursions, O(N n_x^2). The result is
the dense closed form ``v = (qe H'H + (s + r) I)^{-1} (qe H' e_k - r u_k)`` (tested to 1e-9).

Reference: N. Amann, D. H. Owens, E. Rogers, "Iterative learning control for discrete-time
systems with exponential rate of convergence", IEE Proc. Control Theory Appl. 143 (1996) 217-224
(the Riccati form of norm-optimal ILC); ILC-NOTES section 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RiccatiGains", "riccati_gains", "riccati_step"]


@dataclass(frozen=True)
class RiccatiGains:
    """The trial-independent part of the structured norm-optimal solve.

    Attributes
    ----------
    A, B, C, D : ndarray
        The design map's discrete state-space matrices.
    G_inv : (n, nu, nu) ndarray
        ``G_t^{-1}`` on the window.
    K : (n, nu, nx) ndarray
        State feedback of the optimal change, ``v_t = -K_t x_t + k_t``.
    L : (n, nu, nx) ndarray
        ``L_t = S_t' + B' P_{t+1} A``.
    samples, window, delay : int
    qe, s, r : float
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    G_inv: np.ndarray
    K: np.ndarray
    L: np.ndarray
    samples: int
    window: int
    delay: int
    qe: float
    s: float
    r: float


def riccati_gains(system, *, samples: int, delay: int, qe: float, s: float, r: float) -> RiccatiGains:
    """Backward Riccati recursion of the window's LQ problem (module docstring), once per experiment.

    Parameters
    ----------
    system : python-control discrete system
        The design map u_ff -> y.
    samples : int
        Trial length N.
    delay : int
        Assumed delay d (the window is ``n = N - d`` inputs).
    qe, s, r : float
        The weights; ``s + r > 0`` or ``qe D'D`` positive definite makes every ``G_t`` invertible.
    """
    import control

    ss = control.ss(system)
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ss.A, ss.B, ss.C, ss.D))
    nx, nu = B.shape
    window = samples - delay
    P = np.zeros((nx, nx))
    Q_error, S_error, R_error = qe * C.T @ C, qe * C.T @ D, qe * D.T @ D
    G_inv = np.empty((window, nu, nu))
    K = np.empty((window, nu, nx))
    L_all = np.empty((window, nu, nx))
    identity = np.eye(nu)
    for t in range(samples - 1, -1, -1):
        counted = t >= delay
        Q = Q_error if counted else 0.0
        if t >= window:  # no input: the state only carries the error cost back
            P = Q + A.T @ P @ A
            continue
        R = (s + r) * identity + (R_error if counted else 0.0)
        S = S_error if counted else np.zeros((nx, nu))
        G = R + B.T @ P @ B
        L = S.T + B.T @ P @ A
        G_inv[t] = np.linalg.inv(G)
        K[t] = G_inv[t] @ L
        L_all[t] = L
        P = Q + A.T @ P @ A - L.T @ K[t]
        P = 0.5 * (P + P.T)  # keep it symmetric against round-off over long horizons
    return RiccatiGains(A=A, B=B, C=C, D=D, G_inv=G_inv, K=K, L=L_all, samples=samples, window=window,
                        delay=delay, qe=float(qe), s=float(s), r=float(r))


def riccati_step(gains: RiccatiGains, e: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The optimal change ``v`` (n, nu) of the window for this trial's error ``e`` (N, ny) and input ``u`` (N, nu).

    Two linear recursions over the trial (the costate ``p`` backward, the state forward).
    """
    A, B, C, D = gains.A, gains.B, gains.C, gains.D
    N, n, d = gains.samples, gains.window, gains.delay
    qe, r = gains.qe, gains.r
    nx = A.shape[0]
    e = np.asarray(e, dtype=float).reshape(N, -1)
    u = np.asarray(u, dtype=float).reshape(N, -1)
    q = np.zeros((N, nx))
    q[d:] = qe * e[d:] @ C  # rows: (C' e_t)'
    rho = -r * u[:n].copy()
    counted = np.arange(n) >= d
    rho[counted] += qe * e[:n][counted] @ D
    p = np.zeros(nx)
    k = np.empty((n, B.shape[1]))
    for t in range(N - 1, -1, -1):
        if t >= n:
            p = q[t] + A.T @ p
            continue
        k[t] = gains.G_inv[t] @ (rho[t] + B.T @ p)
        p = q[t] + A.T @ p - gains.L[t].T @ k[t]
    v = np.empty_like(k)
    x = np.zeros(nx)
    for t in range(n):
        v[t] = -gains.K[t] @ x + k[t]
        x = A @ x + B @ v[t]
    return v
