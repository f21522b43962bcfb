"""Non-linear learning tools (ILC-NOTES section 7, [SA] 5.4.2): trial maps, gains, Jacobians.

A causal loop with a non-linear plant maps the feed-forward of a whole trial to its output,
``y = f_H(u_ff)``. Its Jacobian ``J = d f_H / d u_ff`` is block lower triangular; with delay
``m`` (the first lag at which ``y`` depends on ``u_ff`` at all) its delayed diagonal is the
*instantaneous gain*

    g(t) = d y(t + m) / d u_ff(t)          (ny, nu) block, one per sample t.

Everything here comes from CasADi automatic differentiation of the compiled trial function of
:class:`optilc.simulation.loop.TwoDofLoop`, never from finite differences:

- :class:`TrialMap`: ``u_ff -> y`` of one trial with its reference and repetitive disturbances,
  the products ``J v`` (forward mode) and ``J' w`` (reverse mode) without forming ``J``, and the
  dense ``J`` only for small trials (reference and analysis).
- :func:`gain_bounds`: ``g(t)`` along the trajectories trials visited, from per-sample
  Jacobians of ``m`` loop steps mapped over the trial (one compiled call, no ``N x N`` matrix),
  and the bounds ``g_l <= g(t) <= g_h`` of the SISO P-type condition ``0 < eta < 2 / g_h``.
- :func:`newton_sweep_function`: the exact solution of ``J_w du = e`` (``J_w`` the square
  window of ``J``) by a causal forward sweep of the linearised loop, the core of Newton ILC
  (:class:`optilc.laws.newton.NewtonIlc`).

Flattening is time-major, as in :mod:`optilc.models.lifted`: sample 0's channels first.

Why the sweep is exact. Write the loop as ``z(t+1) = F(z(t), w(t))``, ``y(t) = G(z(t), w(t))``
with ``u_ff(t)`` inside ``w(t)``. Perturbing ``u_ff`` by ``du`` along a trajectory perturbs the
state by ``dz``; because ``y(t+m)`` depends on no ``u_ff(s)`` with ``s > t`` (definition of
``m``), the linearised output at ``t+m`` is

    dy(t+m) = P(t) dz(t) + g(t) du(t),     P(t) = d y(t+m) / d z(t),

so ``du(t) = g(t)^{-1} (e(t+m) - P(t) dz(t))`` and ``dz(t+1) = F_z dz(t) + F_u du(t)``: a causal
recursion, compiled as one CasADi ``mapaccum`` over the window (O(N), no iterative solver).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from optilc.errors import DimensionError, SolverFailure, SpecError
from optilc.models.lifted import DENSE_LIMIT
from optilc.simulation.loop import TwoDofLoop, _as_signal

__all__ = ['TrialMap', 'newton_sweep_function', 'structural_delay']

#: CasADi functions per loop: {loop: {key: Function}}; weak, so a dropped loop frees them.
_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cached(loop: TwoDofLoop, key, build):
    functions = _CACHE.setdefault(loop, {})
    if key not in functions:
        functions[key] = build()
    return functions[key]


def _step(loop: TwoDofLoop):
    """The loop's one-sample CasADi Function ``(z, w) -> (z_next, out)``, built once per loop."""
    return _cached(loop, "step", loop._step_function)


def _sizes(loop: TwoDofLoop) -> tuple[int, int, int, int]:
    """(nz, nw, nl, ny): loop state, exogenous column ``[u_ff; r; v; d; n]``, learned channels, outputs."""
    step = _step(loop)
    return step.size1_in(0), step.size1_in(1), _learned(loop), loop.ny


def _learned(loop: TwoDofLoop) -> int:
    """Channels of the learned signal: nu (feed-forward u_ff) or ny (pre-filter set-point rho)."""
    return getattr(loop, "learned_channels", loop.nu)


def _offset(loop: TwoDofLoop) -> int:
    """Row of the learned signal in the exogenous column: u_ff (row 0), or the set-point r (row nu)."""
    return loop.nu if getattr(loop, "structure", "feedforward") == "prefilter" else 0


def _symbols(loop: TwoDofLoop):
    """SX symbols, or MX when the loop's step is an MX graph (a CVODES plant)."""
    import casadi as ca

    return ca.SX if _step(loop).is_a("SXFunction") else ca.MX


def _ahead(loop: TwoDofLoop, delay: int):
    """``(z, s0, rest, y, first)``: the loop started at ``z``, ``y = y(delay)`` as an expression.

    ``s0`` is the learned signal at sample 0 (nl channels; a separate symbol so CasADi can
    differentiate by it, also in MX); ``rest`` is the column ``[w(0) without s0; w(1); ...;
    w(delay)]`` of the other exogenous inputs, see :func:`_windows`; ``first`` is ``w(0)``
    reassembled from ``s0`` and ``rest``.
    """
    import casadi as ca

    nz, nw, nl, ny = _sizes(loop)
    kind, offset = _symbols(loop), _offset(loop)
    step = _step(loop)
    z, s0 = kind.sym("z", nz), kind.sym("s0", nl)
    rest = kind.sym("w", nw * (delay + 1) - nl)
    first = ca.vertcat(rest[:offset], s0, rest[offset:nw - nl])
    state = z
    for j in range(delay + 1):
        column = first if j == 0 else rest[nw - nl + (j - 1) * nw: nw - nl + j * nw]
        if j == delay:
            y = step(state, column)[1][:ny]
        else:
            state = step(state, column)[0]
    return z, s0, rest, y, first


def structural_delay(loop: TwoDofLoop) -> int:
    """Delay ``m`` of the loop's map ``u_ff -> y``: the first lag at which ``y`` depends on ``u_ff``.

    Read from the CasADi expression graph (structural dependence, not a numerical threshold),
    so a gain that vanishes at some operating points (a dead zone) does not change it. For an
    LTI loop it is the relative degree of the Markov parameters (generic coefficients).

    Returns
    -------
    int
        ``m`` with ``0 <= m <= nz`` (a dependence, if any, shows within ``nz`` steps).

    Raises
    ------
    SpecError
        If no output depends on ``u_ff`` within ``nz`` samples (it never will).
    """
    import casadi as ca

    def search():
        nz = _sizes(loop)[0]
        for delay in range(nz + 1):
            _, s0, _, y, _ = _ahead(loop, delay)
            if ca.depends_on(y, s0):
                return delay
        raise SpecError("the loop's output does not depend on the learned input at any lag: "
                        "nothing can be learned; check the plant's inputs and outputs", path="plant")

    return _cached(loop, "delay", search)


def _gain_function(loop: TwoDofLoop, delay: int):
    """Function ``(z, s0, rest) -> vec(g)``, ``g = d y(delay) / d s0`` (ny, nl), column-major."""
    import casadi as ca

    def build():
        z, s0, rest, y, _ = _ahead(loop, delay)
        return ca.Function("instantaneous_gain", [z, s0, rest], [ca.vec(ca.jacobian(y, s0))],
                           ["z", "s0", "w"], ["g"])

    return _cached(loop, ("gain", delay), build)


def _windows(loop: TwoDofLoop, W: np.ndarray, delay: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Inputs of the per-sample functions for t = 0 .. count-1, from the (nw, N) exogenous columns.

    Returns ``S0`` (nl, count), the learned signal's entries of ``w(t)``, and ``REST``
    (nw*(delay+1) - nl, count), the column ``[w(t) without them; w(t+1); ...; w(t+delay)]``.
    """
    nl, offset = _learned(loop), _offset(loop)
    first = W[:, :count]
    learned = first[offset:offset + nl]
    rest = [np.delete(first, np.s_[offset:offset + nl], axis=0)]
    rest += [W[:, j:j + count] for j in range(1, delay + 1)]
    return learned, np.vstack(rest)


def newton_sweep_function(loop: TwoDofLoop, delay: int, window: int):
    """Compiled ``(dz0, Z, S0, REST, E) -> (dz_end, DU)``: solve ``J_w du = e`` by a forward sweep.

    Parameters of the returned CasADi Function (one ``mapaccum`` over ``window`` samples):

    dz0 : (nz, 1)
        State perturbation at t = 0 (zero: trials start from the same state).
    Z : (nz, window)
        Nominal loop states ``z(0 .. window-1)`` of the trajectory linearised about.
    S0, REST : see :func:`_windows`
        Exogenous inputs of that trajectory.
    E : (ny, window)
        Right-hand side ``e(delay .. delay+window-1)``.

    Returns ``DU`` (nl, window) with ``J_w vec(DU) = vec(E)``, ``J_w`` the window of the exact
    trial Jacobian (``y(delay + i)`` against the learned input at ``j``, ``i, j < window``), for
    ``delay`` equal to the structural delay. Requires square, invertible ``g(t)`` (nl == ny);
    a singular ``g(t)`` gives non-finite values, which the caller checks.
    """
    import casadi as ca

    def build():
        nz, nw, nl, ny = _sizes(loop)
        if nl != ny:
            raise SpecError(f"Newton ILC's exact step needs as many learned inputs as outputs (got {nl} "
                            f"inputs, {ny} outputs); use method: gauss_newton", path="learning.method")
        kind = _symbols(loop)
        step = _step(loop)
        z, s0, rest, y, first = _ahead(loop, delay)
        g = ca.jacobian(y, s0)
        P = ca.jacobian(y, z)
        dz, e = kind.sym("dz", nz), kind.sym("e", ny)
        rhs = e - ca.mtimes(P, dz)
        du = rhs / g if nl == 1 else ca.solve(g, rhs)
        z_next = step(z, first)[0]
        dz_next = ca.mtimes(ca.jacobian(z_next, z), dz) + ca.mtimes(ca.jacobian(z_next, s0), du)
        one = ca.Function("newton_sweep_step", [dz, z, s0, rest, e], [dz_next, du],
                          ["dz", "z", "s0", "w", "e"], ["dz_next", "du"])
        return one.mapaccum("newton_sweep", window)

    return _cached(loop, ("sweep", delay, window), build)


@dataclass(frozen=True, eq=False)
class TrialMap:
    """The map ``u_ff -> y`` of one trial of a loop, with exact derivatives from CasADi AD.

    Parameters
    ----------
    loop : TwoDofLoop
        The loop (any plant the simulator accepts: linear or :class:`~optilc.models.ode.OdePlant`).
    reference : (N, ny) ndarray
        Reference of the trial; fixes ``N = samples``.
    output_disturbance, noise : (N, ny) ndarray, optional
        Output disturbance and measurement noise (the map is deterministic: a noise record is
        a given signal here, e.g. to re-trace a trial that ran with noise).
    input_disturbance : (N, nu) ndarray, optional

    Notes
    -----
    All signals are (N, channels), sample i at time ``i * dt``; vectors of derivatives are
    flattened time-major (``v.reshape(N, nu)`` gives sample rows). ``outputs``, ``jvp`` and
    ``vjp`` are each one call of a compiled CasADi Function over the whole trial (built once,
    on first use): ``jvp`` is forward-mode, ``vjp`` reverse-mode AD of the trial function, at
    about the cost of one or two simulations and without forming ``J``.
    """

    loop: TwoDofLoop
    reference: np.ndarray
    output_disturbance: np.ndarray | None = None
    input_disturbance: np.ndarray | None = None
    noise: np.ndarray | None = None

    def __post_init__(self):
        reference = _as_signal(self.reference, None, self.loop.ny, "reference")
        samples = reference.shape[0]
        if samples < 1:
            raise DimensionError("reference: expected at least one sample")
        object.__setattr__(self, "reference", reference)
        for name, channels in (("output_disturbance", self.loop.ny), ("input_disturbance", self.loop.nu),
                               ("noise", self.loop.ny)):
            object.__setattr__(self, name, _as_signal(getattr(self, name), samples, channels, name))

    @classmethod
    def for_problem(cls, problem) -> TrialMap:
        """The design model's trial map of a :class:`~optilc.simulation.experiment.LearningProblem` (noise-free).

        Raises
        ------
        SpecError
            If the problem carries no reference (``ilc.run`` passes it).
        """
        if getattr(problem, "reference", None) is None:
            raise SpecError("non-linear learning needs the task's reference to build the design model's "
                            "trial map; LearningProblem.reference is None (optilc.simulation.experiment.run passes it)",
                            path="task.reference")
        disturbances = getattr(problem, "disturbances", None)
        return cls(loop=problem.loop, reference=problem.reference,
                   output_disturbance=None if disturbances is None else disturbances.output,
                   input_disturbance=None if disturbances is None else disturbances.input)

    @property
    def samples(self) -> int:
        """Trial length N."""
        return self.reference.shape[0]

    @property
    def nu(self) -> int:
        """Channels of the learned signal: the loop's nu, or ny in the pre-filter structure."""
        return _learned(self.loop)

    @property
    def ny(self) -> int:
        return self.loop.ny

    @cached_property
    def z0(self) -> np.ndarray:
        """(nz,) loop state at the start of every trial (plant x0, controller at rest)."""
        if hasattr(self.loop, "initial_state"):
            return np.asarray(self.loop.initial_state(), dtype=float)
        nz = _sizes(self.loop)[0]
        return np.concatenate([self.loop.plant.x0, np.zeros(nz - self.loop.plant.nx)])

    @cached_property
    def _setpoint_base(self) -> np.ndarray | None:
        """Pre-filter structure: (N, ny) filtered reference ``Q r`` the learned rho is added to."""
        if _offset(self.loop) == 0:
            return None
        return np.asarray(self.loop.prefilter.apply(self.reference), dtype=float)

    def _columns(self, learned):
        """Exogenous columns with the learned signal (numpy (nl, N) or CasADi) in its place."""
        import casadi as ca

        N, nu = self.samples, self.loop.nu
        others = np.hstack([self.output_disturbance, self.input_disturbance, self.noise]).T
        if self._setpoint_base is None:
            parts = (learned, self.reference.T, others)
        else:
            parts = (np.zeros((nu, N)), self._setpoint_base.T + learned, others)
        if isinstance(learned, np.ndarray):
            return np.vstack(parts)
        return ca.vertcat(*(ca.DM(p) if isinstance(p, np.ndarray) else p for p in parts))

    def exogenous(self, u_ff: np.ndarray) -> np.ndarray:
        """(nw, N) columns ``[u_ff; r; v; d; n]`` of the loop's trial function.

        In the pre-filter structure the learned signal rho enters as the set-point
        ``r = Q r_task + rho`` and the ``u_ff`` rows are zero, as in ``TwoDofLoop.simulate``.
        """
        return self._columns(self._input(u_ff).T)

    @cached_property
    def _functions(self):
        """(map, jvp, vjp) CasADi Functions of (nu, N) matrices, built once."""
        import casadi as ca

        N, nu, ny = self.samples, self.nu, self.ny
        U = ca.MX.sym("u_ff", nu, N)
        Z, out = self.loop.trial_function(N)(self.z0, self._columns(U))
        Y = out[:ny, :]
        trial = ca.Function("trial_map", [U], [Y, Z], ["u_ff"], ["y", "z_next"])
        outputs = ca.Function("trial_outputs", [U], [Y])
        forward, reverse = outputs.forward(1), outputs.reverse(1)
        V, Wadj = ca.MX.sym("v", nu, N), ca.MX.sym("w", ny, N)
        jvp = ca.Function("trial_jvp", [U, V], [forward(U, Y, V)], ["u_ff", "v"], ["jv"])
        vjp = ca.Function("trial_vjp", [U, Wadj], [reverse(U, Y, Wadj)], ["u_ff", "w"], ["jtw"])
        return trial, jvp, vjp

    def _input(self, u_ff) -> np.ndarray:
        return _as_signal(u_ff, self.samples, self.nu, "u_ff")

    def outputs(self, u_ff: np.ndarray) -> np.ndarray:
        """(N, ny) output ``y`` of the trial with feed-forward ``u_ff`` (N, nu); one compiled call."""
        y, _ = self._functions[0](self._input(u_ff).T)
        return _finite(_dense(y).T, "the trial simulation")

    def states(self, u_ff: np.ndarray) -> np.ndarray:
        """(nz, N) loop states ``z(0 .. N-1)`` visited with feed-forward ``u_ff`` (start state first)."""
        _, z_next = self._functions[0](self._input(u_ff).T)
        z_next = _finite(_dense(z_next), "the trial simulation")
        return np.hstack([self.z0[:, None], z_next[:, :-1]])

    def jvp(self, u_ff: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Forward-mode product ``J(u_ff) v``.

        Parameters
        ----------
        u_ff : (N, nu) ndarray
            Linearisation point.
        v : (N, nu) or (N*nu,) ndarray
            Direction (time-major when flat).

        Returns
        -------
        (N, ny) ndarray
            ``dy`` for the input change ``v``.
        """
        v = np.asarray(v, dtype=float).reshape(self.samples, self.nu)
        jv = self._functions[1](self._input(u_ff).T, v.T)
        return _finite(_dense(jv).T, "the forward derivative")

    def vjp(self, u_ff: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Reverse-mode product ``J(u_ff)' w``.

        Parameters
        ----------
        u_ff : (N, nu) ndarray
        w : (N, ny) or (N*ny,) ndarray
            Output weights (time-major when flat).

        Returns
        -------
        (N, nu) ndarray
        """
        w = np.asarray(w, dtype=float).reshape(self.samples, self.ny)
        jtw = self._functions[2](self._input(u_ff).T, w.T)
        return _finite(_dense(jtw).T, "the reverse derivative")

    def jacobian(self, u_ff: np.ndarray) -> np.ndarray:
        """Dense ``J = d vec(y) / d vec(u_ff)``, (N*ny, N*nu), time-major: small trials only.

        Raises
        ------
        SpecError
            If ``N * max(ny, nu)`` exceeds ``optilc.analysis.DENSE_LIMIT``: use ``jvp``/``vjp``.
        """
        import casadi as ca

        size = self.samples * max(self.ny, self.nu)
        if size > DENSE_LIMIT:
            raise SpecError(f"the dense trial Jacobian is limited to {DENSE_LIMIT} samples x channels, got "
                            f"{size}; use TrialMap.jvp / vjp (matrix-free) on long trials", path="task.samples")
        if "_jacobian_function" not in self.__dict__:
            U = ca.MX.sym("u_ff", self.nu, self.samples)
            Y = self._functions[0](U)[0]
            self.__dict__["_jacobian_function"] = ca.Function("trial_jacobian", [U], [ca.jacobian(ca.vec(Y), U)])
        J = self.__dict__["_jacobian_function"](self._input(u_ff).T)
        return _finite(_dense(J), "the trial Jacobian")

    def gains(self, u_ff: np.ndarray, delay: int | None = None) -> np.ndarray:
        """(N - m, ny, nu) instantaneous gains ``g(t) = d y(t+m) / d u_ff(t)`` along this trial.

        One compiled call of per-sample Jacobians of ``m`` loop steps, mapped over the
        trajectory; ``m`` defaults to :func:`structural_delay`.
        """
        m = structural_delay(self.loop) if delay is None else delay
        count = self.samples - m
        if count < 1:
            raise SpecError(f"expected a delay shorter than the trial ({self.samples} samples), got {m}",
                            path="learning.delay")
        Z, W = self.states(u_ff), self.exogenous(u_ff)
        mapped = _cached(self.loop, ("gain_map", m, count), lambda: _gain_function(self.loop, m).map(count))
        g = _dense(mapped(Z[:, :count], *_windows(self.loop, W, m, count)))
        # Each column is vec(g(t)) column-major: reshape to (ny, nu) with Fortran order.
        return _finite(g.T.reshape(count, self.nu, self.ny).transpose(0, 2, 1), "the instantaneous gains")


def _dense(value) -> np.ndarray:
    """A CasADi DM result as a dense float ndarray (``DM.full``; np.asarray of a DM is deprecated)."""
    return value.full() if hasattr(value, "full") else np.asarray(value, dtype=float)


def _finite(array: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(array)):
        raise SolverFailure(f"{what} produced non-finite values (unstable loop, or RK4 unstable at this "
                            "step size: raise plant.substeps)")
    return array
