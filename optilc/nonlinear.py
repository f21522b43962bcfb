"""Non-linear learning tools (ILC-NOTES section 7, [SA] 5.4.2): trial maps, gains, Jacobians.

A causal loop with a non-linear plant maps the feed-forward of a whole trial to its output,
``y = f_H(u_ff)``. Its Jacobian ``J = d f_H / d u_ff`` is block lower triangular; with delay
``m`` (the first lag at which ``y`` depends on ``u_ff`` at all) its delayed diagonal is the
*instantaneous gain*

    g(t) = d y(t + m) / d u_ff(t)          (ny, nu) block, one per sample t.

Everything here comes from CasADi automatic differentiation of the compiled trial function of
:class:`optilc.sim.TwoDofLoop`, never from finite differences:

- :class:`TrialMap`: ``u_ff -> y`` of one trial with its reference and repetitive disturbances,
  the products ``J v`` (forward mode) and ``J' w`` (reverse mode) without forming ``J``, and the
  dense ``J`` only for small trials (reference and analysis).
- :func:`gain_bounds`: ``g(t)`` along the trajectories trials visited, from per-sample
  Jacobians of ``m`` loop steps mapped over the trial (one compiled call, no ``N x N`` matrix),
  and the bounds ``g_l <= g(t) <= g_h`` of the SISO P-type condition ``0 < eta < 2 / g_h``.
- :func:`newton_sweep_function`: the exact solution of ``J_w du = e`` (``J_w`` the square
  window of ``J``) by a causal forward sweep of the linearised loop, the core of Newton ILC
  (:class:`optilc.laws.newton.NewtonIlc`).

Flattening is time-major, as in :mod:`optilc.lifted`: sample 0's channels first.

Why the sweep is exact. Write the loop as ``z(t+1) = F(z(t), w(t))``, ``y(t) = G(z(t), w(t))``
with ``u_ff(t)`` inside ``w(t)``. Perturbing ``u_ff`` by ``du`` along a trajectory perturbs the
state by ``dz``; because ``y(t+m)`` depends on no ``u_ff(s)`` with ``s > t`` (definition of
``m``), the linearised output at ``t+m`` is

    dy(t+m) = P(t) dz(t) + g(t) du(t),     P(t) = d y(t+m) / d z(t),

so ``du(t) = g(t)^{-1} (e(t+m) - P(t) dz(t))`` and ``dz(t+1) = F_z dz(t) + F_u du(t)``: a causal
recursion, compiled as one CasADi ``mapaccum`` over the window (O(N), no iterative solver).
"""

from __future__ import annotations

import math
import warnings
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .analysis import DENSE_LIMIT, EtaRange
from .errors import DimensionError, SolverFailure, SpecError
from .sim import TrialRecord, TwoDofLoop, _as_signal

__all__ = ["GainBounds", "NewtonCertificate", "TrajectoryIterations", "TrialMap", "gain_bounds", "newton_certificate",
           "structural_delay", "trajectory_iterations"]


# --------------------------------------------------------------------------------------------
# Per-step derivative functions of a loop (SX, built once per loop and delay)
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# The trial map u_ff -> y and its derivatives
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrialMap:
    """The map ``u_ff -> y`` of one trial of a loop, with exact derivatives from CasADi AD.

    Parameters
    ----------
    loop : TwoDofLoop
        The loop (any plant the simulator accepts: linear or :class:`~optilc.plants.ode.OdePlant`).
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
        """The design model's trial map of a :class:`~optilc.ilc.LearningProblem` (noise-free).

        Raises
        ------
        SpecError
            If the problem carries no reference (``ilc.run`` passes it).
        """
        if getattr(problem, "reference", None) is None:
            raise SpecError("non-linear learning needs the task's reference to build the design model's "
                            "trial map; LearningProblem.reference is None (optilc.ilc.run passes it)",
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


# --------------------------------------------------------------------------------------------
# Gain bounds of the SISO P-type condition (5.4.2)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GainBounds:
    """Instantaneous gains ``g(t) = d y(t+m)/d u_ff(t)`` along visited trajectories, and their bounds.

    Attributes
    ----------
    gains : (trials, n, ny, nu) ndarray
        ``g(t)`` for t = 0 .. n-1 (``n = N - m``) along each evaluated trial.
    delay : int
        ``m``, the structural delay (or the one given).
    g_low, g_high : float or None
        SISO: ``min_t g(t)`` and ``max_t g(t)`` over all evaluated trials; None for MIMO.
    singular_value_range : (float, float)
        Smallest and largest singular value of ``g(t)`` over all samples and trials.
    eigenvalue_real_range : (float, float) or None
        Square MIMO (and SISO): smallest and largest real part of the eigenvalues of ``g(t)``.
    sign_definite : bool
        SISO: ``g(t)`` never changes sign and never vanishes. Square MIMO: every eigenvalue
        of every ``g(t)`` has real part of one strict sign.
    eta_range : EtaRange
        SISO: gains with ``0 < eta g(t) < 2`` for every evaluated t: ``(0, 2/g_h)`` when
        ``g_l > 0``, ``(2/g_l, 0)`` when ``g_h < 0``; NaN ends when the gain is not
        sign-definite, and for MIMO (where [SA] uses an approximate inverse, 5.32-5.36).
    trials : int
        How many trajectories were evaluated.
    statement : str
        What the bounds show, and what they do not.
    """

    gains: np.ndarray
    delay: int
    g_low: float | None
    g_high: float | None
    singular_value_range: tuple[float, float]
    eigenvalue_real_range: tuple[float, float] | None
    sign_definite: bool
    eta_range: EtaRange
    trials: int
    statement: str

    @property
    def admissible(self) -> bool:
        """True when a P-type gain satisfies the sampled SISO condition."""
        return not self.eta_range.empty


def _trajectories(trials, *, loop: TwoDofLoop, reference, output_disturbance, input_disturbance):
    """[(TrialMap, u_ff)] for each trial given as a History, TrialRecords or input arrays.

    A TrialRecord's measurement noise is recovered as ``e - e_measured`` so the re-traced
    trajectory is the one the trial visited (on ``loop``).
    """
    if hasattr(trials, "trials") and hasattr(trials, "reference"):  # a History
        records = list(trials.trials)
    elif isinstance(trials, (TrialRecord, np.ndarray)):
        records = [trials]
    elif isinstance(trials, Sequence) and trials:
        records = list(trials)
    else:
        raise SpecError(f"expected a History, a TrialRecord, an (N, nu) input array or a non-empty sequence "
                        f"of them, got {type(trials).__name__}")
    maps = {}
    out = []
    for record in records:
        if isinstance(record, TrialRecord):
            u_ff, noise = record.u_ff, record.e - record.e_measured
            key = noise.tobytes() if np.any(noise) else None
        else:
            u_ff, noise, key = record, None, None
        if key not in maps:
            maps[key] = TrialMap(loop=loop, reference=reference, output_disturbance=output_disturbance,
                                 input_disturbance=input_disturbance, noise=noise)
        out.append((maps[key], u_ff))
    return out


def gain_bounds(loop: TwoDofLoop, trials, *, reference: np.ndarray,
                output_disturbance: np.ndarray | None = None, input_disturbance: np.ndarray | None = None,
                delay: int | None = None, warn: bool = True) -> GainBounds:
    """Bounds ``g_l <= g(t) <= g_h`` of the instantaneous gain along visited trajectories (5.4.2).

    [SA] 5.4.2: for a causal SISO map whose instantaneous gain ``dH_d/du`` is sign-definite and
    bounded, ``0 < g_l <= g(t) <= g_h``, P-type learning ``u(t) <- u(t) + eta e(t+m)``
    converges for ``0 < eta < 2 / g_h``. Here ``g(t) = d y(t+m) / d u_ff(t)`` is computed exactly
    (CasADi AD of ``m`` loop steps, mapped over the trial: one compiled call per trajectory,
    no ``N x N`` matrix) along each given trajectory.

    Parameters
    ----------
    loop : TwoDofLoop
        The loop whose gains are wanted (the design loop, or the actual one the trials ran on).
    trials : History, TrialRecord, (N, nu) ndarray, or a sequence of them
        Trajectories to evaluate along: each record's ``u_ff`` and its measurement noise
        (``e - e_measured``) are replayed on ``loop``; arrays are feed-forward inputs.
    reference : (N, ny) ndarray
    output_disturbance : (N, ny) ndarray, optional
    input_disturbance : (N, nu) ndarray, optional
        Repetitive disturbances of the trials.
    delay : int, optional
        ``m``; default :func:`structural_delay`.
    warn : bool
        Emit a ``UserWarning`` when the gain is not sign-definite (default True).

    Returns
    -------
    GainBounds

    Warns
    -----
    UserWarning
        When ``g(t)`` changes sign or vanishes along the trajectories: no P-type gain is
        admissible by this condition.

    Notes
    -----
    The bounds are *sampled* along the trajectories evaluated, not proven for every input the
    learning may produce; later trials may visit states with gains outside ``[g_l, g_h]``.
    The condition also ignores the off-diagonal part of ``J``: for an LTI loop
    (``g(t) = h_m``) it is exactly the eigenvalue condition ``rho(I - eta H) < 1``, which says
    nothing about transient growth (ILC-NOTES section 4).
    """
    m = structural_delay(loop) if delay is None else int(delay)
    pairs = _trajectories(trials, loop=loop, reference=reference, output_disturbance=output_disturbance,
                          input_disturbance=input_disturbance)
    gains = np.stack([trial_map.gains(u_ff, m) for trial_map, u_ff in pairs])
    nl = _learned(loop)
    flat = gains.reshape(-1, loop.ny, nl)
    singular = np.linalg.svd(flat, compute_uv=False)
    sigma = (float(singular.min()), float(singular.max()))
    square = loop.ny == nl
    real = None
    if square:
        eig = np.linalg.eigvals(flat).real
        real = (float(eig.min()), float(eig.max()))
    siso = loop.ny == 1 and nl == 1
    g_low = float(flat.min()) if siso else None
    g_high = float(flat.max()) if siso else None
    sign_definite = bool(square and (real[0] > 0 or real[1] < 0))
    where = (f"along {len(pairs)} trajectory(ies) of {flat.shape[0] // len(pairs)} samples each "
             f"(delay m = {m})")
    if siso and sign_definite:
        eta = EtaRange(0.0, 2.0 / g_high) if g_low > 0 else EtaRange(2.0 / g_low, 0.0)
        statement = (f"The instantaneous gain g(t) = dy(t+{m})/du_ff(t) stays in [{g_low:.6g}, {g_high:.6g}] "
                     f"{where}: it is sign-definite, so the SISO condition of [SA] 5.4.2 admits P-type gains "
                     f"{eta.low:.6g} < eta < {eta.high:.6g}. These bounds are sampled along the evaluated "
                     "trajectories only, not proven for every input the learning may visit; later trials can "
                     "meet gains outside them. The condition ignores J's off-diagonal part (for an LTI loop it "
                     "is the eigenvalue condition rho(I - eta H) < 1, not a bound on transient growth).")
    elif siso:
        eta = EtaRange(math.nan, math.nan)
        what = "changes sign" if g_low < 0 < g_high else "vanishes"
        statement = (f"The instantaneous gain g(t) = dy(t+{m})/du_ff(t) {what} {where} (range "
                     f"[{g_low:.6g}, {g_high:.6g}]): it is not sign-definite, so no P-type gain is admissible "
                     "by the condition of [SA] 5.4.2; learning with a fixed eta may diverge where the sign "
                     "flips. Consider Newton ILC (its step uses the local Jacobian) or another operating range.")
    else:
        eta = EtaRange(math.nan, math.nan)
        shape = f"{loop.ny} x {nl}"
        statement = (f"MIMO loop: the {shape} gain blocks g(t) {where} have singular values in "
                     f"[{sigma[0]:.6g}, {sigma[1]:.6g}]"
                     + (f" and eigenvalue real parts in [{real[0]:.6g}, {real[1]:.6g}]" if square else "")
                     + ". The scalar P-type condition does not apply; [SA] 5.32-5.36 use an approximate inverse "
                     "gain with bounded relative error (Newton ILC uses the exact one). Sampled along the "
                     "evaluated trajectories only.")
    if warn and not sign_definite and square:
        warnings.warn(f"instantaneous gain not sign-definite: {statement}", UserWarning, stacklevel=2)
    return GainBounds(gains=gains, delay=m, g_low=g_low, g_high=g_high, singular_value_range=sigma,
                      eigenvalue_real_range=real, sign_definite=sign_definite, eta_range=eta,
                      trials=len(pairs), statement=statement)


# --------------------------------------------------------------------------------------------
# Local certificate of Newton ILC
# --------------------------------------------------------------------------------------------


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
        With ``reference`` (and ``disturbances``), as :func:`optilc.ilc.run` builds it.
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


# --------------------------------------------------------------------------------------------
# A linear law's iteration linearised along the visited trials (LTV lift)
# --------------------------------------------------------------------------------------------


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
    from .analysis import block_triangular_eigenvalues, expand_gain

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
