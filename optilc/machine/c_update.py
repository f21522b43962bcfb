"""One update step of a learning law as a CasADi Function, the input of the C export.

``update_function(law, workspace)`` writes the law's between-trial update
``u_next = update(u, e[, u_fb])`` as one CasADi ``Function`` of MX expressions, for the laws that
are fixed maps of the trial's signals (:func:`exportable` says which). Every signal is a
``(channels, N)`` matrix: CasADi stores matrices column-major, so its storage is exactly the
*time-major* flat buffer ``u[t*nu + c]`` that the generated C exchanges (sample t, channel c).

Nothing on the way scales with N squared except a law whose parameter *is* a dense window matrix
(``LiftedMatrix`` A; ``NormOptimal``'s precomputed operator, limited to the dense window of
:data:`optilc.analysis.DENSE_LIMIT` anyway): shifts are slices, the FIR convolution is a sum of
shifted slices, and the zero-phase Q-filter is the IIR recursion as a ``mapaccum`` of one step,
run backward (on the time-reversed signal) then forward, with zero initial conditions on the
window (:meth:`optilc.laws.q_filter.ZeroPhaseLowPass.apply`). The time reversal reads the
signal through indices computed at run time (a counter ``mapaccum``), so the generated code does
not hold a table of N indices either.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.laws.adaptive import RobotLaw
from optilc.laws.base import LearningLaw, Workspace
from optilc.laws.constrained import ConstrainedNormOptimal
from optilc.laws.fir import FirLaw
from optilc.laws.lifted_matrix import LiftedMatrix
from optilc.laws.newton import NewtonIlc
from optilc.laws.norm_optimal import NormOptimal
from optilc.laws.p_type import PreviousFeedback, PType
from optilc.laws.parameterised import Parameterised
from optilc.laws.q_filter import QFilter, ZeroPhaseLowPass

__all__ = ["Buffer", "ExportUnsupported", "UpdateFunction", "exportable", "update_function"]

_RUN_BESIDE = ("run `optilc learn` on a PC beside the controller between trials (it applies the same law "
               "to the measured trial)")


class ExportUnsupported(SpecError):
    """The law's update is not a fixed map of the trial's signals, so it has no C export.

    The message says why and what the engineer can do instead; ``law`` is the law's name.
    """

    def __init__(self, message: str, *, law: str = ""):
        self.law = law
        super().__init__(message, path="learning.law")


@dataclass(frozen=True)
class Buffer:
    """One argument of the exported update: a flat array of doubles.

    Attributes
    ----------
    name : str
        ``u``, ``e``, ``u_fb`` (inputs), ``u_next``, ``theta`` (outputs).
    direction : {"in", "out"}
    samples : int or None
        Time samples N of a signal (time-major, ``x[t*channels + c]``); None for ``theta``.
    channels : int
        Channels per sample (for ``theta``: the number of parameters).
    meaning : str
        What the buffer holds, in words.
    """

    name: str
    direction: str
    samples: int | None
    channels: int
    meaning: str

    @property
    def length(self) -> int:
        """Number of doubles."""
        return self.channels if self.samples is None else self.samples * self.channels


@dataclass(frozen=True, eq=False)
class UpdateFunction:
    """The update step of one law and workspace as a CasADi Function.

    Attributes
    ----------
    function : casadi.Function
        Inputs and outputs named as :attr:`buffers`, each a ``(channels, N)`` matrix (``theta``:
        ``(p, 1)``), i.e. time-major flat storage.
    law : str
        The law's name (``p_type``, ``q_filter``, ...).
    parameters : dict
        ``law.parameters()``.
    samples, delay, window : int
        N, the assumed delay d and the window ``n = N - d`` of the workspace.
    nu, ny : int
        Channels of the learned signal and of the error.
    buffers : tuple of Buffer
        Inputs in argument order, then outputs.
    formula : str
        The update in words and symbols, for the header.
    """

    function: ca.Function
    law: str
    parameters: dict
    samples: int
    delay: int
    window: int
    nu: int
    ny: int
    buffers: tuple[Buffer, ...]
    formula: str = ""

    def __call__(self, u: np.ndarray, e: np.ndarray, u_fb: np.ndarray | None = None) -> dict:
        """Evaluate in Python: (N, nu) ``u``, (N, ny) ``e`` [, (N, nu) ``u_fb``] -> ``{"u_next", "theta"}``.

        ``u_next`` is (N, nu) like ``law.update``; ``theta`` (p,) when the law has it.
        """
        signals = {"u": u, "e": e, "u_fb": u_fb}
        given = {}
        for buffer in self.buffers:
            if buffer.direction != "in":
                continue
            value = signals[buffer.name]
            if value is None:
                raise SpecError(f"this update reads {buffer.name} ({buffer.meaning}); got None")
            array = np.asarray(value, dtype=float)
            if array.shape != (buffer.samples, buffer.channels):
                raise DimensionError(f"{buffer.name}: expected shape ({buffer.samples}, {buffer.channels}), "
                                     f"got {array.shape}")
            given[buffer.name] = array.T
        out = self.function.call(given)
        result = {"u_next": np.array(out["u_next"]).T}
        if "theta" in out:
            result["theta"] = np.array(out["theta"]).reshape(-1)
        return result


def exportable(law) -> str | None:
    """None when :func:`update_function` (and the C export) can write ``law``'s update, else why not."""
    if isinstance(law, ConstrainedNormOptimal):
        return ("constrained norm-optimal learning solves a QP with OSQP in every update (bounds on u_ff, its "
                f"rate or the total input), not a fixed map that C code can hold: {_RUN_BESIDE}, or export "
                "the unbounded law norm_optimal")
    if isinstance(law, NewtonIlc):
        return ("Newton ILC simulates the design model in every update (the trial map and its Jacobian at the "
                f"current u_ff, then a linear solve), not a fixed map: {_RUN_BESIDE}")
    if isinstance(law, RobotLaw):
        return (f"the robot law {law.name} has in-trial dynamics (the compensation u_c and the adaptation of "
                "theta_hat run inside the controller's sample loop, with the PD feedback), not only an update "
                "between trials; the export writes between-trial updates only: implement the in-trial term in "
                f"the controller, or {_RUN_BESIDE}")
    if type(law) is Parameterised:
        if law.bounds is not None and law.bounds.groups():
            groups = ", ".join(law.bounds.groups())
            return (f"parameterised learning with bounds ({groups}) fits theta by a QP solved by OSQP every "
                    f"trial, not a fixed map: {_RUN_BESIDE}, or remove learning.bounds to export the "
                    "unbounded least-squares fit")
        if type(law.target) is Parameterised:
            return "a parameterised law whose target is itself parameterised is not supported by the export"
        inner = exportable(law.target)
        return None if inner is None else f"the target law of the parameterised fit cannot be exported: {inner}"
    if type(law) in _BUILDERS:
        return None
    known = ", ".join(sorted(cls.name for cls in _BUILDERS))
    kind = f"{type(law).__name__} ({law.name})" if isinstance(law, LearningLaw) else type(law).__name__
    return (f"{kind} is not a law the C export knows; it exports {known} (parameterised without bounds). "
            f"For another law, {_RUN_BESIDE}")


def update_function(law, workspace: Workspace, *, channels: tuple[int, int] | None = None,
                    function_name: str = "update") -> UpdateFunction:
    """The update step ``u_next = law.update(workspace, u, e[, trial])`` as a CasADi Function.

    Parameters
    ----------
    law : LearningLaw
        An exportable law (:func:`exportable`).
    workspace : Workspace
        What ``law.init(problem)`` returned (its precomputed gains, matrices, factors).
    channels : (nu, ny) or None
        Channels of the learned signal and of the error. Read from the workspace where it records
        them (every law but ``previous_feedback``, whose workspace holds only the shift); when
        given as well, they must agree.
    function_name : str
        Name of the CasADi Function (the generated C's entry point).

    Returns
    -------
    UpdateFunction

    Raises
    ------
    ExportUnsupported
        The law is not a fixed map (the reason and what to do instead in the message).
    SpecError, DimensionError
        A workspace that is not the law's, or channels that do not fit it.
    """
    reason = exportable(law)
    if reason is not None:
        raise ExportUnsupported(reason, law=getattr(law, "name", ""))
    _check_workspace(workspace)
    nu, ny = _resolve_channels(law, workspace, channels)
    N = workspace.samples
    symbols = {"u": ca.MX.sym("u", nu, N), "e": ca.MX.sym("e", ny, N)}
    if _reads_feedback(law):
        symbols["u_fb"] = ca.MX.sym("u_fb", nu, N)
    outputs = _BUILDERS[type(law)](law, workspace, symbols)
    buffers = [Buffer("u", "in", N, nu, "u_ff of trial k: the learned signal applied in the trial"),
               Buffer("e", "in", N, ny, "measured error e = r - y of trial k")]
    if "u_fb" in symbols:
        buffers.append(Buffer("u_fb", "in", N, nu, "feedback input u_fb of trial k (the controller's output)"))
    buffers.append(Buffer("u_next", "out", N, nu, "u_ff of trial k+1"))
    if "theta" in outputs:
        buffers.append(Buffer("theta", "out", None, outputs["theta"].shape[0],
                              "parameters theta of trial k+1 (u_next = Psi theta)"))
    inputs = [buffer.name for buffer in buffers if buffer.direction == "in"]
    names = [buffer.name for buffer in buffers if buffer.direction == "out"]
    function = ca.Function(function_name, [symbols[name] for name in inputs], [outputs[name] for name in names],
                           inputs, names)
    return UpdateFunction(function=function, law=law.name, parameters=law.parameters(), samples=N,
                          delay=workspace.delay, window=workspace.window, nu=nu, ny=ny, buffers=tuple(buffers),
                          formula=_formula(law, workspace))


def _formula(law, workspace: Workspace) -> str:
    """One line of what the update computes, t = 0 .. n-1 on the window."""
    q = "Q(...) the zero-phase Butterworth low-pass (backward then forward, zero initial conditions on the window)"
    if isinstance(law, PType):
        return "u_next(t) = u(t) + eta e(t+d)"
    if isinstance(law, PreviousFeedback):
        return (f"u_next(t) = u(t) + gain u_fb(t+{workspace.data['shift']}) (u_fb zero past the trial's end); "
                "e is not read (kept so that every export has the arguments u, e)")
    if isinstance(law, QFilter):
        return f"u_next(t) = Q(u + gp e(t+d) + gd (e(t+d) - e(t+d-1)))(t), {q}"
    if isinstance(law, FirLaw):
        filtered = f", then {q}" if law.q is not None else ""
        return f"u_next(t) = u(t) + sum_k l_k e(d+t-k), k = -taps_before .. taps_after, e zero past N-1{filtered}"
    if isinstance(law, LiftedMatrix):
        return "u_next(0..n-1) = u(0..n-1) + A e(d..N-1), A a constant (n*nu, n*ny) matrix (time-major stacking)"
    if isinstance(law, NormOptimal):
        return ("u_w += K_e e_w + K_u u_w on the window (u_w = u(0..n-1), e_w = e(d..N-1)), K_e = qe M^-1 H', "
                "K_u = -r M^-1, M = qe H'H + (s + r) I: constants precomputed from the design model H")
    target = _formula(law.target, workspace.data["target"])
    return (f"u_des = the target law {law.target.name}'s update ({target}); theta = argmin ||Psi theta - u_des||^2 + "
            "lam ||theta||^2 over all N samples (a constant (p, N) matrix: the fit without bounds); "
            "u_next = Psi theta")


# -- checks -----------------------------------------------------------------------------------

def _check_workspace(workspace) -> None:
    if not isinstance(workspace, Workspace):
        raise SpecError(f"expected the Workspace that law.init(problem) returned, got {type(workspace).__name__}")
    if workspace.window != workspace.samples - workspace.delay or workspace.window < 1:
        raise SpecError(f"expected a workspace with window = samples - delay >= 1, got samples {workspace.samples}, "
                        f"delay {workspace.delay}, window {workspace.window}")


def _data(workspace: Workspace, key: str, law) -> np.ndarray:
    if key not in workspace.data:
        raise SpecError(f"the workspace has no {key!r}: pass the workspace that {law.name} law.init(problem) "
                        f"returned (it has {sorted(workspace.data)})")
    return workspace.data[key]


def _recorded_channels(law, workspace: Workspace) -> tuple[int, int] | None:
    """(nu, ny) as the workspace records them, or None (previous_feedback records neither)."""
    n = workspace.window
    if isinstance(law, PType):
        return np.shape(_data(workspace, "eta", law))
    if isinstance(law, QFilter):
        return np.shape(_data(workspace, "gp", law))
    if isinstance(law, FirLaw):
        return (1, 1)
    if isinstance(law, LiftedMatrix):
        rows, cols = np.shape(_data(workspace, "A", law))
        return _per_sample(rows, cols, n, "A")
    if isinstance(law, NormOptimal):
        rows, cols = np.shape(_data(workspace, "H", law))
        return tuple(reversed(_per_sample(rows, cols, n, "H")))
    if isinstance(law, Parameterised):
        inner = _recorded_channels(law.target, _data(workspace, "target", law))
        return None if inner is None else (1, inner[1])
    return None


def _per_sample(rows: int, cols: int, n: int, what: str) -> tuple[int, int]:
    if rows % n or cols % n:
        raise DimensionError(f"{what}: expected a shape that is a multiple of the window of {n} samples, "
                             f"got ({rows}, {cols})")
    return rows // n, cols // n


def _resolve_channels(law, workspace, channels) -> tuple[int, int]:
    recorded = _recorded_channels(law, workspace)
    if channels is not None:
        given = tuple(int(c) for c in channels)
        if len(given) != 2 or min(given) < 1:
            raise SpecError(f"channels: expected (nu, ny), two positive integers, got {channels!r}")
        if recorded is not None and given != tuple(recorded):
            raise DimensionError(f"channels: the workspace of {law.name} has (nu, ny) = {tuple(recorded)}, "
                                 f"got {given}")
        return given
    if recorded is None:
        raise SpecError(f"the workspace of {law.name} does not record the loop's channels: pass channels=(nu, ny) "
                        "(learned inputs, measured outputs)")
    return int(recorded[0]), int(recorded[1])


def _reads_feedback(law) -> bool:
    return isinstance(law, PreviousFeedback) or (isinstance(law, Parameterised) and _reads_feedback(law.target))


# -- signal helpers: (channels, N) MX matrices ------------------------------------------------

def _shifted(x: ca.MX, shift: int, n: int) -> ca.MX:
    """``y(:, t) = x(:, t + shift)`` for ``t = 0 .. n-1``, zero where ``t + shift`` is outside x."""
    rows, cols = x.shape
    first, last = max(0, -shift), min(n, cols - shift)  # t range that reads inside x
    if last <= first:
        return ca.MX.zeros(rows, n)
    parts = [ca.MX.zeros(rows, first)] if first > 0 else []
    parts.append(x[:, first + shift:last + shift])
    if last < n:
        parts.append(ca.MX.zeros(rows, n - last))
    return ca.horzcat(*parts)


def _with_window(u: ca.MX, window: ca.MX, n: int) -> ca.MX:
    """``u`` with its first n samples replaced (the last d samples stay)."""
    return window if n == u.shape[1] else ca.horzcat(window, u[:, n:])


def _reversed_index(rows: int, cols: int) -> ca.MX:
    """(rows, cols) non-zero indices that read a (rows, cols) matrix with time reversed.

    Counted at run time by a ``mapaccum``, so the generated code holds no table of N indices.
    """
    t = ca.MX.sym("t")
    step = ca.Function("reversed_index", [t], [t + 1, rows * (cols - 1 - t) + ca.DM(np.arange(rows))])
    # An MX argument (not a number) keeps CasADi from evaluating the counter into a constant table.
    _, index = step.mapaccum("reversed_indices", cols)(ca.MX(0))
    return index


def _zero_phase(q: ZeroPhaseLowPass, x: ca.MX) -> ca.MX:
    """``T T' x`` along time with zero initial conditions: the IIR backward, then forward (as lfilter)."""
    b, a = (np.asarray(c, dtype=float) for c in q.coefficients)
    b, a = b / a[0], a / a[0]
    order = max(b.size, a.size) - 1
    b, a = np.pad(b, (0, order + 1 - b.size)), np.pad(a, (0, order + 1 - a.size))
    rows, cols = x.shape
    if order == 0:  # not a Butterworth filter (order >= 1), kept for completeness
        return float(b[0]) * (float(b[0]) * x)
    # One step of the transposed direct form II of scipy.signal.lfilter, in its operation order.
    z, sample = ca.MX.sym("z", order, rows), ca.MX.sym("x", rows, 1)
    y = z[0, :] + float(b[0]) * sample.T
    following = [z[i + 1, :] + float(b[i + 1]) * sample.T - float(a[i + 1]) * y for i in range(order - 1)]
    following.append(float(b[order]) * sample.T - float(a[order]) * y)
    one = ca.Function("q_filter_step", [z, sample], [ca.vertcat(*following), y.T])
    recursion = one.mapaccum("q_filter", cols)
    index = _reversed_index(rows, cols)
    _, backward = recursion(ca.MX.zeros(order, rows), ca.reshape(x[index], rows, cols))
    _, forward = recursion(ca.MX.zeros(order, rows), ca.reshape(backward[index], rows, cols))
    return forward


# -- the laws ---------------------------------------------------------------------------------

def _p_type(law: PType, workspace, s) -> dict:
    d, n = workspace.delay, workspace.window
    step = ca.mtimes(ca.DM(_data(workspace, "eta", law)), s["e"][:, d:d + n])
    return {"u_next": _with_window(s["u"], s["u"][:, :n] + step, n)}


def _previous_feedback(law: PreviousFeedback, workspace, s) -> dict:
    n, shift = workspace.window, int(_data(workspace, "shift", law))
    if shift < 0:
        raise SpecError(f"expected a non-negative shift of the feedback record, got {shift}", path="learning.shift")
    learned = float(law.gain) * _shifted(s["u_fb"], shift, n)
    return {"u_next": _with_window(s["u"], s["u"][:, :n] + learned, n)}


def _q_filter(law: QFilter, workspace, s) -> dict:
    d, n = workspace.delay, workspace.window
    e = s["e"]
    ahead = e[:, d:d + n]
    learned = ca.mtimes(ca.DM(_data(workspace, "gp", law)), ahead)
    gd = np.asarray(_data(workspace, "gd", law), dtype=float)
    if np.any(gd != 0):
        # e(t+d-1) for t = 0 is e(d-1), before the window (0 when d = 0), as in QFilter.update.
        before = e[:, d - 1] if d > 0 else ca.MX.zeros(e.shape[0], 1)
        previous = ca.horzcat(before, ahead[:, :n - 1])
        learned = learned + ca.mtimes(ca.DM(gd), ahead - previous)
    return {"u_next": _with_window(s["u"], _zero_phase(law.q, s["u"][:, :n] + learned), n)}


def _fir(law: FirLaw, workspace, s) -> dict:
    d, n = workspace.delay, workspace.window
    error = s["e"][:, d:d + n]
    learned = None
    # (L x)(t) = sum_j taps[j] x(t + taps_before - j), x zero outside the window (fir_apply).
    for j, tap in enumerate(law.taps):
        shift = law.taps_before - j
        if abs(shift) >= n:
            continue
        term = float(tap) * _shifted(error, shift, n)
        learned = term if learned is None else learned + term
    window = s["u"][:, :n] if learned is None else s["u"][:, :n] + learned
    if law.q is not None:
        window = _zero_phase(law.q, window)
    return {"u_next": _with_window(s["u"], window, n)}


def _lifted(law: LiftedMatrix, workspace, s) -> dict:
    d, n = workspace.delay, workspace.window
    step = ca.mtimes(ca.DM(_data(workspace, "A", law)), ca.vec(s["e"][:, d:d + n]))
    nu = s["u"].shape[0]
    return {"u_next": _with_window(s["u"], s["u"][:, :n] + ca.reshape(step, nu, n), n)}


def _norm_optimal(law: NormOptimal, workspace, s) -> dict:
    from scipy.linalg import cho_solve

    d, n = workspace.delay, workspace.window
    H, factor = _data(workspace, "H", law), _data(workspace, "factor", law)
    nu = s["u"].shape[0]
    # u_w += K_e e_w + K_u u_w, K_e = qe M^-1 H', K_u = -r M^-1, M = qe H'H + (s + r) I (the stored factor).
    step = ca.mtimes(ca.DM(cho_solve(factor, float(law.qe) * H.T)), ca.vec(s["e"][:, d:d + n]))
    if float(law.r) != 0.0:
        K_u = cho_solve(factor, -float(law.r) * np.eye(H.shape[1]))
        step = step + ca.mtimes(ca.DM(K_u), ca.vec(s["u"][:, :n]))
    return {"u_next": _with_window(s["u"], s["u"][:, :n] + ca.reshape(step, nu, n), n)}


def _parameterised(law: Parameterised, workspace, s) -> dict:
    fitter = _data(workspace, "fitter", law)
    if fitter.groups:
        raise ExportUnsupported("the workspace's fit has bounds (a QP solved by OSQP every trial): " + _RUN_BESIDE,
                                law=law.name)
    target = _data(workspace, "target", law)
    desired = _BUILDERS[type(law.target)](law.target, target, s)["u_next"]
    Psi = np.asarray(fitter.Psi, dtype=float)
    fit = _least_squares_operator(Psi, fitter.regularisation)
    theta = ca.mtimes(ca.DM(fit), desired.T)
    return {"u_next": ca.mtimes(ca.DM(Psi), theta).T, "theta": theta}


def _least_squares_operator(Psi: np.ndarray, regularisation: float) -> np.ndarray:
    """(p, N) map ``u_des -> theta`` of the unbounded fit, as ConstrainedLeastSquares solves it.

    ``numpy.linalg.lstsq`` of ``[Psi; sqrt(lam) I] theta = [u_des; 0]``: the minimum-norm solution,
    singular values below ``eps * max(shape)`` times the largest dropped, so the first N columns of
    the pseudo-inverse of the augmented matrix.
    """
    samples, parameters = Psi.shape
    augmented = np.vstack([Psi, np.sqrt(regularisation) * np.eye(parameters)]) if regularisation > 0 else Psi
    left, singular, right = np.linalg.svd(augmented, full_matrices=False)
    keep = singular > np.finfo(float).eps * max(augmented.shape) * singular[0]
    return ((right[keep].T / singular[keep]) @ left[:, keep].T)[:, :samples]


_BUILDERS = {PType: _p_type, PreviousFeedback: _previous_feedback, QFilter: _q_filter, FirLaw: _fir,
             LiftedMatrix: _lifted, NormOptimal: _norm_optimal, Parameterised: _parameterised}
