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
time and O(N n_x^2) memory; each update is then two linear recursions, O(N n_x^2). Both run as
CasADi ``mapaccum`` functions over the whole trial, not as Python loops over samples. The result is
the dense closed form ``v = (qe H'H + (s + r) I)^{-1} (qe H' e_k - r u_k)`` (tested to 1e-9).

Reference: N. Amann, D. H. Owens, E. Rogers, "Iterative learning control for discrete-time
systems with exponential rate of convergence", IEE Proc. Control Theory Appl. 143 (1996) 217-224
(the Riccati form of norm-optimal ILC); ILC-NOTES section 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.models.recursions import linear_recursion

__all__ = ["RiccatiGains", "riccati_gains", "riccati_passes", "riccati_step"]


@dataclass(frozen=True)
class RiccatiGains:
    """The trial-independent part of the structured norm-optimal solve.

    Per step t (stacked along the first axis), with ``v_t = -K_t x_t + k_t`` and
    ``k_t = G_t^{-1} rho_t + Z_t p_{t+1}``, the costate recursion ``p_t = F_t p_{t+1} + q_t - E_t rho_t``
    and the closed-loop state recursion ``x_{t+1} = Acl_t x_t + B k_t``:

    Attributes
    ----------
    A, B, C, D : ndarray
        The design map's discrete state-space matrices.
    F : (N, nx, nx) ndarray
        ``A' - L_t' G_t^{-1} B'`` on the window, ``A'`` after it.
    E : (n, nx, nu) ndarray
        ``L_t' G_t^{-1}``.
    G_inv : (n, nu, nu) ndarray
    Z : (n, nu, nx) ndarray
        ``G_t^{-1} B'``.
    K : (n, nu, nx) ndarray
    Acl : (n, nx, nx) ndarray
        ``A - B K_t``.
    samples, window, delay : int
    qe, s, r : float
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    E: np.ndarray
    G_inv: np.ndarray
    Z: np.ndarray
    K: np.ndarray
    Acl: np.ndarray
    samples: int
    window: int
    delay: int
    qe: float
    s: float
    r: float


def _riccati_function(A, B, C, D, qe: float, s: float, r: float):
    """One backward Riccati step as a CasADi function ``(P_next, counted, has_input) -> (P, Ginv, K)``."""
    import casadi as ca

    nx, nu = B.shape
    P_next = ca.SX.sym("P", nx, nx)
    counted, has_input = ca.SX.sym("counted"), ca.SX.sym("has_input")
    A_, B_, C_, D_ = (ca.DM(m) for m in (A, B, C, D))
    Q = counted * qe * (C_.T @ C_)
    S = counted * qe * (C_.T @ D_)
    R = (s + r) * ca.DM.eye(nu) + counted * qe * (D_.T @ D_)
    G = R + B_.T @ P_next @ B_
    L = S.T + B_.T @ P_next @ A_
    G_inv = ca.inv(G) if nu > 1 else 1 / G
    K = G_inv @ L
    P = Q + A_.T @ P_next @ A_ - has_input * (L.T @ K)
    P = 0.5 * (P + P.T)  # symmetric against round-off over long horizons
    return ca.Function("riccati_step", [P_next, counted, has_input], [P, G_inv, K])


def riccati_gains(system, *, samples: int, delay: int, qe: float, s: float, r: float) -> RiccatiGains:
    """Backward Riccati recursion of the window's LQ problem (module docstring), once per experiment.

    Runs as one CasADi ``mapaccum`` over the trial (no Python loop over samples).

    Parameters
    ----------
    system : python-control discrete system
        The design map u_ff -> y.
    samples : int
        Trial length N.
    delay : int
        Assumed delay d (the window is ``n = N - d`` inputs).
    qe, s, r : float
        The weights; ``s + r > 0`` makes every ``G_t`` positive definite.
    """
    import control

    ss = control.ss(system)
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ss.A, ss.B, ss.C, ss.D))
    nx, nu = B.shape
    window = samples - delay
    step = _riccati_function(A, B, C, D, float(qe), float(s), float(r))
    # Backward in time: element j of the accumulation is step t = N - 1 - j.
    t = np.arange(samples - 1, -1, -1)
    flags = np.vstack([(t >= delay).astype(float), (t < window).astype(float)])
    backward = step.mapaccum("riccati_trial", samples, [0], [0])
    _, G_inv, K = backward(np.zeros((nx, nx)), flags[0], flags[1])
    # Outputs are horizontally stacked per step: (nu, nu*N) and (nu, nx*N), time reversed.
    G_inv = np.asarray(G_inv).reshape(nu, samples, nu).transpose(1, 0, 2)[::-1][:window]
    K = np.asarray(K).reshape(nu, samples, nx).transpose(1, 0, 2)[::-1][:window]
    Z = G_inv @ B.T                                      # (n, nu, nx)
    L = np.einsum("tij,tjk->tik", np.linalg.inv(G_inv), K)  # L_t = G_t K_t
    E = np.transpose(L, (0, 2, 1)) @ G_inv               # (n, nx, nu)
    F = np.broadcast_to(A.T, (samples, nx, nx)).copy()
    F[:window] -= E @ B.T
    Acl = A[None] - B[None] @ K
    return RiccatiGains(A=A, B=B, C=C, D=D, F=F, E=E, G_inv=G_inv, Z=Z, K=K, Acl=Acl, samples=samples,
                        window=window, delay=delay, qe=float(qe), s=float(s), r=float(r))


def riccati_step(gains: RiccatiGains, e: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The optimal change ``v`` (n, nu) of the window for this trial's error ``e`` (N, ny) and input ``u`` (N, nu).

    Two linear recursions over the trial (the costate ``p`` backward, the state forward), each one
    CasADi ``mapaccum``; the rest is vectorised numpy.
    """
    C, D = gains.C, gains.D
    N, n, d = gains.samples, gains.window, gains.delay
    qe, r = gains.qe, gains.r
    nx = gains.A.shape[0]
    e = np.asarray(e, dtype=float).reshape(N, -1)
    u = np.asarray(u, dtype=float).reshape(N, -1)
    q = np.zeros((N, nx))
    q[d:] = qe * e[d:] @ C                       # rows: (C' e_t)'
    rho = -r * u[:n]
    counted = np.arange(n) >= d
    rho[counted] += qe * e[:n][counted] @ D
    return riccati_passes(gains, q, rho)


def riccati_passes(gains: RiccatiGains, q: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The window's optimal ``v`` (n, nu) for the state forcing ``q`` (N, nx) and input forcing ``rho`` (n, nu).

    The costate ``p`` backward from ``p_N = 0``, then the state forward from rest, each one
    :func:`~optilc.models.recursions.linear_recursion`. With ``q = 0`` it applies
    ``(qe H'H + (s + r) I)^{-1}`` to ``rho`` (the long-trial certificate's products).
    """
    n, nx = gains.window, gains.A.shape[0]
    forcing = np.array(q, dtype=float, copy=True)
    forcing[:n] -= np.einsum("tij,tj->ti", gains.E, rho)
    # p_t = F_t p_{t+1} + forcing_t backward from p_N = 0: in reversed time a forward recursion.
    p = linear_recursion(gains.F[::-1], forcing[::-1])[::-1]   # p_0 .. p_{N-1}
    p_next = np.vstack([p[1:], np.zeros((1, nx))])[:n]        # p_{t+1}
    k = np.einsum("tij,tj->ti", gains.G_inv, rho) + np.einsum("tij,tj->ti", gains.Z, p_next)
    x = np.vstack([np.zeros((1, nx)), linear_recursion(gains.Acl, k @ gains.B.T)[:-1]])  # x_0 .. x_{n-1}
    return -np.einsum("tij,tj->ti", gains.K, x) + k
