"""Linear state recursions over a whole trial as compiled CasADi ``mapaccum`` functions (no Python loop).

:func:`state_response` simulates a discrete LTI system from rest; :func:`linear_recursion` runs
``z_{j+1} = M_j z_j + f_j`` with a matrix per step (the costate and state passes of the Riccati
norm-optimal solve). Both are numbers in, numbers out, for laws that apply a model's response or
its adjoint without forming a lifted matrix (DESIGN.md numerical rules).
"""

from __future__ import annotations

from functools import lru_cache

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
    count, size, _ = matrices.shape
    trial = _linear_trial(size, count)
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
    samples, nx = u.shape[0], A.shape[0]
    if nx == 0 or samples < 2:
        return u @ D.T
    nu = B.shape[1]
    trial = _state_trial(nx, nu, samples - 1)
    # A and B enter as the step's constant inputs (column-major vectors), repeated over the trial.
    states = trial(np.zeros(nx), u[:-1].T, np.asarray(A, dtype=float).reshape(-1, order="F"),
                   np.asarray(B, dtype=float).reshape(-1, order="F"))
    states = np.vstack([np.zeros((1, nx)), np.asarray(states).T.reshape(samples - 1, nx)])
    return states @ C.T + u @ D.T


#: Compiled recursions kept (one per shape and length): building a mapaccum costs tens of ms,
#: and a long-trial design asks for the same one in every update.
CACHED_FUNCTIONS = 32


@lru_cache(maxsize=CACHED_FUNCTIONS)
def _linear_trial(size: int, count: int):
    """``(z_0, M columns, f columns) -> z_1 .. z_J`` for ``count`` steps of size ``size``."""
    import casadi as ca

    z, m, f = ca.SX.sym("z", size), ca.SX.sym("m", size * size), ca.SX.sym("f", size)
    step = ca.Function("linear_step", [z, m, f], [ca.reshape(m, size, size) @ z + f])
    return step.mapaccum("linear_trial", count)


@lru_cache(maxsize=CACHED_FUNCTIONS)
def _state_trial(nx: int, nu: int, count: int):
    """``(x_0, u columns, vec A, vec B) -> x_1 .. x_J``, A and B the same at every step."""
    import casadi as ca

    x, v = ca.SX.sym("x", nx), ca.SX.sym("v", nu)
    a, b = ca.SX.sym("a", nx * nx), ca.SX.sym("b", nx * nu)
    step = ca.Function("state_step", [x, v, a, b], [ca.reshape(a, nx, nx) @ x + ca.reshape(b, nx, nu) @ v])
    return step.mapaccum("state_trial", count)
