"""The two formulations of the constrained norm-optimal QP (module docstring of
:mod:`optilc.laws.constrained`): :class:`_CondensedQP` (dense, variable u_ff alone) and
:class:`_SparseQP` (non-condensed, on the closed loop's state space), and the closed-loop
models they are built from (:func:`input_sensitivity`, :func:`closed_loop_matrices`)."""

from __future__ import annotations

import numpy as np

from optilc.laws.constrained_qp import _QP, _filled, _Rows


class _CondensedQP(_QP):
    """Variables ``v`` alone: dense ``P = 2 (qe H'H + (s + r) I)`` and total rows ``T_u``."""

    formulation = "condensed"

    def _build(self, problem):
        import scipy.sparse as sparse

        self.H = problem.lifted(self.delay).H
        self.size = self.window_size
        qe, s, r = float(self.law.qe), float(self.law.s), float(self.law.r)
        return sparse.csc_matrix(2.0 * (qe * (self.H.T @ self.H) + (s + r) * np.eye(self.size)))

    def _linear_cost(self, u_window, e_window):
        # qe||e + H u_k - H v||^2 + s||v - u_k||^2 + r||v||^2 = v'Pv/2 + q'v + const.
        qe, s = float(self.law.qe), float(self.law.s)
        return -2.0 * (qe * (self.H.T @ (e_window + self.H @ u_window)) + s * u_window)

    def _predicted_error(self, x, u_window, e_window):
        return e_window - self.H @ (x - u_window)

    def _total_rows(self, problem) -> _Rows:
        import scipy.sparse as sparse

        from optilc.models.lifted import markov_parameters, toeplitz_blocks

        markov = markov_parameters(input_sensitivity(problem.loop), self.samples)
        self.T = toeplitz_blocks(markov, self.samples)[:, : self.window_size]  # (N nu, n nu)
        return _Rows(sparse.csr_matrix(self.T),
                     *_filled(self.law.total_lower, self.law.total_upper, self.T.shape[0]))

    def _total_offset(self, u_window, base):
        return base - self.T @ u_window


class _SparseQP(_QP):
    """Non-condensed: v, the closed loop's state deviations and the predicted error as variables.

    With ``dz(t)`` the change of the closed-loop state ``z = [x_plant; x_controller]`` that
    ``du`` causes (``dz(0) = 0``) and ``p(t)`` the predicted error at ``t = d .. N-1``::

        dz(t+1) = A_cl dz(t) + B_cl du(t)           (equalities, t = 0 .. N-2)
        p(t)    = e_k(t) - C_y dz(t) - D_y du(t)    (equalities, t = d .. N-1)
        u_tot,k+1(t) = u_tot,k(t) + C_u dz(t) + du(t)

    with ``du(t) = v(t) - u_k(t)`` on the window and 0 on the last d samples. The cost is
    ``qe ||p||^2 + s ||v - u_k||^2 + r ||v||^2``: P is diagonal and every matrix has O(N)
    non-zeros, so the QP grows linearly with the trial (DESIGN.md, OSQP facts). Only ``q`` and
    the equality right-hand sides change between trials.
    """

    formulation = "sparse"

    def _build(self, problem):
        import scipy.sparse as sparse

        N, n, d, ny = self.samples, self.window, self.delay, self.ny
        A, B, Cy, Dy, Cu = closed_loop_matrices(problem.loop)
        nz = A.shape[0]
        self.nz = nz
        self.B, self.Dy, self.Cu = B, Dy, Cu
        self.z_size, self.p_size = (N - 1) * nz, n * ny
        self.size = self.window_size + self.z_size + self.p_size
        shift = sparse.eye(N - 1, N - 1, k=-1)
        # Dynamics rows (block t for dz(t+1)): dz(t+1) - A dz(t) - B v(t) = -B u_k(t).
        dynamics = sparse.hstack([
            -sparse.kron(sparse.eye(N - 1, n), B),
            sparse.kron(sparse.eye(N - 1), sparse.eye(nz)) - sparse.kron(shift, A),
            sparse.csr_matrix((self.z_size, self.p_size))])
        # Output rows (block i for t = d + i): p(t) + C_y dz(t) + D_y v(t) = e_k(t) + D_y u_k(t).
        outputs = sparse.hstack([
            sparse.kron(sparse.eye(n, n, k=d), Dy),
            sparse.kron(sparse.eye(n, N - 1, k=d - 1), Cy),
            sparse.eye(self.p_size)])
        self.equality = sparse.vstack([dynamics, outputs], format="csr")
        qe, s, r = float(self.law.qe), float(self.law.s), float(self.law.r)
        return sparse.diags(np.concatenate([np.full(self.window_size, 2.0 * (s + r)), np.zeros(self.z_size),
                                            np.full(self.p_size, 2.0 * qe)]), format="csc")

    def _linear_cost(self, u_window, e_window):
        q = np.zeros(self.size)
        q[: self.window_size] = -2.0 * float(self.law.s) * u_window
        return q

    def _equality_rhs(self, u_window, e_window):
        n, nu, N = self.window, self.nu, self.samples
        u = u_window.reshape(n, nu)
        dynamics = np.zeros((N - 1, self.nz))
        rows = min(n, N - 1)
        dynamics[:rows] = -u[:rows] @ self.B.T
        outputs = e_window.reshape(n, self.ny).copy()
        d = self.delay
        if n > d:  # v(t) appears in output row i = t - d for t < n
            outputs[: n - d] += u[d:] @ self.Dy.T
        return np.concatenate([dynamics.reshape(-1), outputs.reshape(-1)])

    def _predicted_error(self, x, u_window, e_window):
        return x[self.window_size + self.z_size:]

    def _total_rows(self, problem) -> _Rows:
        import scipy.sparse as sparse

        N, nu = self.samples, self.nu
        z_part = sparse.vstack([sparse.csr_matrix((nu, self.z_size)), sparse.kron(sparse.eye(N - 1), self.Cu)])
        matrix = sparse.hstack([sparse.eye(N * nu, self.window_size), z_part,
                                sparse.csr_matrix((N * nu, self.p_size))], format="csr")
        return _Rows(matrix, *_filled(self.law.total_lower, self.law.total_upper, N * nu))

    def _total_offset(self, u_window, base):
        offset = base.copy()
        offset[: self.window_size] -= u_window
        return offset


def input_sensitivity(loop):
    """python-control system from u_ff to the total controller output ``u_ff + u_fb``.

    ``S_i = (I + K G)^{-1}`` (module docstring), or ``I`` for a loop without feedback.

    Parameters
    ----------
    loop : TwoDofLoop

    Returns
    -------
    control.StateSpace
        Discrete, nu inputs and nu outputs, sample time ``loop.dt``.
    """
    import control

    nu = loop.nu
    identity = control.ss(np.zeros((0, 0)), np.zeros((0, nu)), np.zeros((nu, 0)), np.eye(nu), loop.dt)
    if loop.feedback is None:
        return identity
    open_loop = control.ss(loop.feedback.system) * control.ss(loop.plant.system)  # K G: u -> u_fb - K r
    return control.feedback(identity, open_loop, sign=-1)


def closed_loop_matrices(loop):
    """State-space matrices of the design loop from u_ff to the output and the total input.

    With the plant ``(A_p, B_p, C_p, D_p)``, the controller ``(A_k, B_k, C_k, D_k)`` (from the
    error ``e = -y`` of the deviation loop) and ``z = [x_p; x_k]``, and ``D_k D_p = 0`` (the loop
    refuses feedthrough in both)::

        u_tot = u_ff + C_k x_k - D_k C_p x_p  =  C_u z + u_ff
        y     = C_p x_p + D_p u_tot           =  C_y z + D_y u_ff,   C_y = [C_p, 0] + D_p C_u
        z+    = [A_p x_p + B_p u_tot; A_k x_k - B_k y]  =  A_cl z + B_cl u_ff

    Returns
    -------
    A_cl : (nz, nz) ndarray
    B_cl : (nz, nu) ndarray
    C_y : (ny, nz) ndarray
    D_y : (ny, nu) ndarray
    C_u : (nu, nz) ndarray
    """
    import control

    plant = control.ss(loop.plant.system)
    Ap, Bp, Cp, Dp = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (plant.A, plant.B, plant.C, plant.D))
    nx, nu, ny = plant.nstates, loop.nu, loop.ny
    Ap, Bp, Cp = Ap.reshape(nx, nx), Bp.reshape(nx, nu), Cp.reshape(ny, nx)
    Dp = Dp.reshape(ny, nu)
    if loop.feedback is None:
        Ak, Bk, Ck, Dk = np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0)), np.zeros((nu, ny))
    else:
        k = control.ss(loop.feedback.system)
        nk = k.nstates
        Ak, Bk, Ck, Dk = (np.asarray(m, dtype=float).reshape(shape) for m, shape in (
            (k.A, (nk, nk)), (k.B, (nk, ny)), (k.C, (nu, nk)), (k.D, (nu, ny))))
    Cu = np.hstack([-Dk @ Cp, Ck])
    Cy = np.hstack([Cp, np.zeros((ny, Ak.shape[0]))]) + Dp @ Cu
    Dy = Dp
    nz = nx + Ak.shape[0]
    A = np.zeros((nz, nz))
    A[:nx, :nx], A[nx:, nx:] = Ap, Ak
    A += np.vstack([Bp, np.zeros((Ak.shape[0], nu))]) @ Cu - np.vstack([np.zeros((nx, ny)), Bk]) @ Cy
    B = np.vstack([Bp, -Bk @ Dp])
    return A, B, Cy, Dy, Cu
