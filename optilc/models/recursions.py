"""Linear state recursions over a whole trial as compiled CasADi ``mapaccum`` functions (no Python loop).

:func:`state_response` simulates a discrete LTI system from rest; :func:`linear_recursion` runs
``z_{j+1} = M_j z_j + f_j`` with a matrix per step (the costate and state passes of the Riccati
norm-optimal solve). Both are numbers in, numbers out, for laws that apply a model's response or
its adjoint without forming a lifted matrix (DESIGN.md numerical rules).
"""

from __future__ import annotations

import numpy as np

__all__ = ["linear_recursion", "state_response"]


def linear_recursion(matrices: np.ndarray, forcing: np.ndarray) -> np.ndarray:
    """``z_{j+1} = M_j z_j + f_j`` from ``z_0 = 0`` for j = 0 .. J-1; returns ``z_1 .. z_J``.

    Parameters
    ----------
    matrices : (J, n, n) ndarray
    forcing : (J, n) ndarray

    Returns
    -------
    (J, n) ndarray
    """
    import casadi as ca

    count, size, _ = matrices.shape
    z, m, f = ca.SX.sym("z", size), ca.SX.sym("m", size * size), ca.SX.sym("f", size)
    step = ca.Function("linear_step", [z, m, f], [ca.reshape(m, size, size) @ z + f])
    trial = step.mapaccum("linear_trial", count)
    # CasADi reshapes column-major: pass each M_j transposed so reshape gives M_j itself.
    columns = np.transpose(matrices, (0, 2, 1)).reshape(count, size * size).T
    return np.asarray(trial(np.zeros(size), columns, forcing.T)).T.reshape(count, size)


def state_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Response ``y(t) = C x(t) + D u(t)``, ``x(t+1) = A x(t) + B u(t)``, ``x(0) = 0``.

    Parameters
    ----------
    A, B, C, D : ndarray
        Discrete state-space matrices (``A`` may be 0 x 0: a static gain).
    u : (N, nu) ndarray

    Returns
    -------
    (N, ny) ndarray
    """
    import casadi as ca

    samples, nx = u.shape[0], A.shape[0]
    if nx == 0 or samples < 2:
        return u @ D.T
    x, v = ca.SX.sym("x", nx), ca.SX.sym("v", B.shape[1])
    step = ca.Function("state_step", [x, v], [ca.DM(A) @ x + ca.DM(B) @ v])
    trial = step.mapaccum("state_trial", samples - 1)
    states = np.vstack([np.zeros((1, nx)), np.asarray(trial(np.zeros(nx), u[:-1].T)).T.reshape(samples - 1, nx)])
    return states @ C.T + u @ D.T
