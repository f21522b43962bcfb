"""Gradient ILC (ILC-NOTES section 10): ``u_{k+1} = u_k + beta G' e_k`` without forming H.

G is the design map ``u_ff -> y`` on the learning window (``problem.loop.feedforward_system()``,
window convention of :mod:`optilc.laws.base`). ``G u`` is a forward simulation of its state-space
model and ``G' e`` a time-reversed simulation of the dual system ``(A', C', B', D')``, so one
update costs O(N nx^2) time and O(N) memory whatever the trial length (DESIGN.md numerical
rules); the dense lifted H is formed only by :meth:`Gradient.linear_model`, for the certificate
of moderate windows.

The model-free variant (``model_free=True``, SISO LTI loops) measures ``G' e`` instead of
simulating it: for a SISO LTI map the window matrix H is lower-triangular Toeplitz, so
``H' = J H J`` with J the time reversal, and ``H' e = J H (J e)`` is the reversed response of the
plant to the reversed error. One extra experiment per update plays ``u_k + c J e_k`` and
differences its measured error against trial k's: the reference, the repetitive disturbances and
the plant's free response cancel, leaving ``-c H J e_k`` (plus the two trials' noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.errors import NumericalFailure, SpecError
from optilc.laws.base import LearningLaw, LinearLearning, Workspace, shift_back
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import is_long
from optilc.models.recursions import state_response

__all__ = ["Gradient", "WindowOperator", "frequency_norm", "max_singular_value", "window_operator"]

#: Step rules of the gradient law.
STEPS = ("fixed", "steepest")

#: Frequencies on [0, pi] of the grid :func:`frequency_norm` takes the peak gain over.
FREQUENCIES = 8192

#: Windows (samples x inputs) up to this size get ||G||_2 from the explicit normal matrix G'G,
#: built column by column with the simulations (ARPACK's Lanczos needs a larger dimension).
SMALL_NORMAL = 20


@dataclass(frozen=True)
class WindowOperator:
    """The design map on the learning window, applied by simulation (never as a matrix).

    ``apply(u) = H u`` and ``adjoint(e) = H' e`` with H the lifted window matrix of
    ``problem.lifted(delay)``: block Toeplitz ``H_ij = h_{d+i-j}`` (``n x n`` blocks).

    Attributes
    ----------
    A, B, C, D : ndarray
        Discrete state-space realisation of the design map, (nx, nx), (nx, nu), (ny, nx), (ny, nu).
    samples : int
        Trial length N.
    delay : int
        Assumed delay d; the window has ``n = N - d`` samples.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    samples: int
    delay: int

    @property
    def window(self) -> int:
        return self.samples - self.delay

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        return self.C.shape[0]

    def apply(self, u: np.ndarray) -> np.ndarray:
        """``H u``: the window outputs ``y(d .. d+n-1)`` of the window inputs ``u(0 .. n-1)``.

        Parameters
        ----------
        u : (n, nu) ndarray

        Returns
        -------
        (n, ny) ndarray
            One forward simulation over the N samples from zero state, inputs past the window zero.
        """
        n, d = self.window, self.delay
        full = np.zeros((self.samples, self.nu))
        full[:n] = np.asarray(u, dtype=float).reshape(n, self.nu)
        return state_response(self.A, self.B, self.C, self.D, full)[d:d + n]

    def adjoint(self, e: np.ndarray) -> np.ndarray:
        """``H' e`` by a time-reversed simulation of the dual system ``(A', C', B', D')``.

        With ``E(t) = e(t - d)`` on ``t = d .. N-1`` (the window error at its trial times) and
        ``E(t) = 0`` before, ``(H'e)(j) = sum_i h_{d+i-j}' e(i) = sum_{t >= j} h_{t-j}' E(t)``:
        an anti-causal convolution with the transposed Markov blocks ``h_k' = B' (A')^{k-1} C'``
        (``h_0' = D'``), i.e. the causal response of the dual system to ``E`` reversed in time,
        reversed back. The first ``n`` samples of that response are the window's.

        Parameters
        ----------
        e : (n, ny) ndarray
            Window error ``e(d .. d+n-1)``.

        Returns
        -------
        (n, nu) ndarray
        """
        n, d = self.window, self.delay
        full = np.zeros((self.samples, self.ny))
        full[d:] = np.asarray(e, dtype=float).reshape(n, self.ny)
        response = state_response(self.A.T, self.C.T, self.B.T, self.D.T, full[::-1])
        return response[::-1][:n]

    def normal(self, u: np.ndarray) -> np.ndarray:
        """``H'H u``: one forward and one adjoint simulation."""
        return self.adjoint(self.apply(u))


def window_operator(problem, delay: int) -> WindowOperator:
    """The design map ``problem.loop.feedforward_system()`` on the window of ``delay``, as a simulation."""
    import control

    system = control.ss(problem.loop.feedforward_system())
    matrices = [np.atleast_2d(np.asarray(m, dtype=float)) for m in (system.A, system.B, system.C, system.D)]
    A, B, C, D = matrices
    if system.nstates == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0))
    if not all(np.all(np.isfinite(m)) for m in (A, B, C, D)):
        raise NumericalFailure("the design map's state-space realisation has non-finite entries (check the model)")
    return WindowOperator(A=A, B=B, C=C, D=D, samples=problem.samples, delay=delay)


def max_singular_value(operator: WindowOperator, *, tol: float = 1e-12, seed: int = 0) -> float:
    """``||H||_2`` of the window without forming H: Lanczos on ``H'H`` applied by two simulations.

    Parameters
    ----------
    operator : WindowOperator
    tol : float
        Relative accuracy asked of ARPACK for the largest eigenvalue of ``H'H``.
    seed : int
        Seed of the Lanczos start vector (``numpy.random.default_rng``): the result is reproducible.

    Returns
    -------
    float
        The largest singular value of H (``sqrt`` of the largest eigenvalue of ``H'H``).

    Notes
    -----
    A Ritz value approaches the eigenvalue from below, so the estimate is at most the true norm
    (by the tolerance). Windows of at most :data:`SMALL_NORMAL` unknowns build ``H'H`` column by
    column and take its exact eigenvalues. Each Lanczos step is one forward and one adjoint
    simulation of N samples.
    """
    from scipy.sparse.linalg import ArpackError, ArpackNoConvergence, LinearOperator, eigsh

    size = operator.window * operator.nu
    shape = (operator.window, operator.nu)
    if size <= SMALL_NORMAL:
        columns = [operator.normal(column.reshape(shape)).reshape(-1) for column in np.eye(size)]
        normal = np.array(columns).T
        largest = float(np.linalg.eigvalsh(0.5 * (normal + normal.T))[-1])
    else:
        matvec = LinearOperator((size, size), dtype=float,
                                matvec=lambda v: operator.normal(np.asarray(v).reshape(shape)).reshape(-1))
        start = np.random.default_rng(seed).standard_normal(size)
        try:
            values = eigsh(matvec, k=1, which="LA", tol=tol, v0=start, return_eigenvectors=False,
                           maxiter=max(1000, 10 * size))
        except (ArpackNoConvergence, ArpackError) as error:
            raise NumericalFailure(f"the Lanczos estimate of ||G||_2 did not converge ({error}): the window's "
                                   "largest singular values are too close; loosen tol") from None
        largest = float(values[0])
    if not math.isfinite(largest) or largest < 0:
        raise NumericalFailure(f"the estimate of ||G||_2^2 is {largest!r}: the design model is beyond float64 "
                               "(an unstable or badly scaled loop)")
    return math.sqrt(largest)


def frequency_norm(operator: WindowOperator, *, frequencies: int = FREQUENCIES) -> float:
    """Peak gain ``max_w sigma_max(G(e^jw))`` of a stable design map on a frequency grid (its H-infinity norm).

    Every window's H is a finite section of the Laurent operator of ``z^d G(z)``, so
    ``||H||_2 <= ||G||_inf`` for every trial length and delay, with equality approached as N grows:
    the bound the fixed step is checked against on windows too long for Lanczos to converge
    (clustered top singular values). The grid value is below the true peak by the grid's
    resolution (a sharp resonance between grid points is missed).

    Raises
    ------
    SpecError
        For an unstable design map (no finite H-infinity norm: use ``step: steepest``).
    """
    A, B, C, D = operator.A, operator.B, operator.C, operator.D
    if A.size and np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        raise SpecError("the fixed step's range on a long window is checked against the design map's peak gain "
                        "||G||_inf, which an unstable design map does not have: stabilise the loop or use "
                        "step: steepest", path="learning.step")
    z = np.exp(1j * np.linspace(0.0, np.pi, frequencies))
    identity = np.eye(A.shape[0])
    # G(z) = C (z I - A)^{-1} B + D at every grid point, (F, ny, nu).
    resolvent = np.linalg.solve(z[:, None, None] * identity - A, np.broadcast_to(B, (z.size,) + B.shape))
    response = C @ resolvent + D
    peak = float(np.linalg.svd(response, compute_uv=False).max())
    if not math.isfinite(peak):
        raise NumericalFailure(f"the design map's peak gain is {peak!r}: the model is beyond float64")
    return peak


@dataclass(frozen=True)
class Gradient(LearningLaw):
    """Gradient ILC: ``u_{k+1} = u_k + beta_k H' e_k`` on the window, H' applied by adjoint simulation.

    On the window ``u(0 .. n-1)``, ``e(d .. d+n-1)`` (``n = N - d``) with H the design map's
    lifted window matrix (never formed by the update)::

        fixed:     beta_k = beta,                        0 < beta < 2 / ||H||_2^2
        steepest:  beta_k = ||H'e_k||^2 / ||H H'e_k||^2

    The last ``d`` inputs reach no output inside the trial and are left unchanged.

    Parameters
    ----------
    beta : float or None
        Fixed step, ``> 0``; None (the default) is 0.5 for ``step="fixed"``. ``step="steepest"``
        computes its own step and refuses a given beta.
    step : {"fixed", "steepest"}
    delay : int or None
        Assumed delay ``d``; None takes the design model's relative degree.

    Notes
    -----
    On the model, ``e_{k+1} = (I - beta H H') e_k``; its eigenvalues are ``1 - beta sigma_i^2``,
    so ``||e||_2`` decreases monotonically for every error iff ``0 < beta < 2/||H||_2^2``
    (ILC-NOTES section 10). :meth:`init` refuses a fixed beta outside that range, with the bound
    it computed. Windows up to ``DENSE_LIMIT`` samples x channels get ``||H||_2`` from Lanczos on
    ``H'H`` (:func:`max_singular_value`, which approaches the norm from below to about 1e-12
    relative, so a beta within that of the bound may pass). Longer windows, where Lanczos needs
    thousands of simulations (measured: 7831 products for tol 1e-6 at N = 10^4), are checked
    against the peak gain ``||G||_inf >= ||H||_2`` on a frequency grid (:func:`frequency_norm`:
    conservative but for a resonance sharper than the grid; an unstable design map is refused).
    Errors in the null space of H' (possible when ``d`` exceeds the true delay) are not learned.

    With ``model_free=True`` the gradient is measured, not simulated (module docstring): each
    update runs one probe experiment ``u_k + probe_gain J e_k`` on whatever plant the trials run
    on (two with the steepest step, whose second probe measures ``H g``), so the law learns from
    the real plant's H, not the model's; the probes are counted in the History
    (``History.probes``). On an LTI loop without noise the measured gradient equals ``H' e``
    exactly, so the law and its certificate on the design model are those of the model-based
    law; the monotone range is still checked on the design model (the only H known before the
    first trial). Refused for MIMO and non-linear loops (``H' != J H J`` there).

    Steepest descent minimises the predicted next error ``||e_k - beta H H'e_k||^2`` over beta,
    which gives ``||e_{k+1}||^2 = ||e_k||^2 - ||H'e_k||^4 / ||H H'e_k||^2`` on the model: never an
    increase. It costs one extra forward simulation per update and is not linear in e, so it has
    no lifted certificate (:meth:`linear_model` says so); ``state`` records each ``beta_k``.

    References
    ----------
    D. H. Owens, *Iterative Learning Control: An Optimization Paradigm*, Springer 2016, ch. 7
    (gradient and steepest-descent ILC).
    """

    beta: float | None = None
    step: str = "fixed"
    delay: int | None = None
    model_free: bool = False
    probe_gain: float = 1.0
    name = "gradient"

    @classmethod
    def from_spec(cls, section) -> Gradient:
        """From a ``learning: {law: gradient, beta, step, delay, model_free, probe_gain}`` section."""
        return cls(beta=section.beta, step=section.step, delay=section.delay, model_free=section.model_free,
                   probe_gain=section.probe_gain)

    @property
    def probes(self) -> int:
        """Probe experiments per update: 0 (model-based), 1 (model-free fixed), 2 (model-free steepest)."""
        if not self.model_free:
            return 0
        return 1 if self.step == "fixed" else 2

    def __post_init__(self):
        if not isinstance(self.step, str) or self.step not in STEPS:
            raise SpecError(f"expected one of {', '.join(repr(s) for s in STEPS)}, got {self.step!r}",
                            path="learning.step")
        if self.beta is not None:
            if isinstance(self.beta, bool) or not isinstance(self.beta, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(self.beta) or self.beta <= 0:
                raise SpecError(f"expected a positive number, got {self.beta!r}", path="learning.beta")
            if self.step == "steepest":
                raise SpecError(f"the steepest step computes beta_k = ||G'e||^2 / ||G G'e||^2 every trial; expected "
                                f"no beta with step: steepest, got {self.beta!r}", path="learning.beta")
        if self.delay is not None and (isinstance(self.delay, bool) or not isinstance(self.delay, (int, np.integer))
                                       or self.delay < 0):
            raise SpecError(f"expected a non-negative integer or null, got {self.delay!r}", path="learning.delay")
        if not isinstance(self.model_free, (bool, np.bool_)):
            raise SpecError(f"expected true or false, got {self.model_free!r}", path="learning.model_free")
        if isinstance(self.probe_gain, bool) or not isinstance(self.probe_gain, (int, float, np.integer, np.floating)) \
                or not math.isfinite(self.probe_gain) or self.probe_gain <= 0:
            raise SpecError(f"expected a positive number, got {self.probe_gain!r}", path="learning.probe_gain")

    @property
    def fixed_beta(self) -> float | None:
        """The fixed step used (0.5 when none is given), or None for steepest descent."""
        if self.step != "fixed":
            return None
        return 0.5 if self.beta is None else float(self.beta)

    @property
    def linear(self) -> bool:
        """False for the steepest step: beta_k depends on the error, so the update is not a linear map."""
        return self.step == "fixed"

    def init(self, problem) -> Workspace:
        workspace = self._workspace(problem, self.delay)
        if self.model_free:
            _check_model_free(problem)
        operator = window_operator(problem, workspace.delay)
        workspace.data["operator"] = operator
        workspace.data["steps"] = []
        if self.step == "fixed":
            long = workspace.window * max(problem.nu, problem.ny) > lifted_model.DENSE_LIMIT
            norm = frequency_norm(operator) if long else max_singular_value(operator)
            self._check_beta(norm, window=workspace.window,
                             what="||G||_inf (peak gain, bounds every window)" if long else "||G||_2")
            workspace.data["norm"] = norm
        return workspace

    def update(self, workspace, u, e, *, trial=None, measure=None):
        """The next input; ``measure(u_probe) -> TrialRecord`` runs a probe experiment (model-free only).

        Raises
        ------
        SpecError
            A model-free law updated without ``measure`` (nothing can run its probe experiment).
        """
        d, n = workspace.delay, workspace.window
        operator = workspace.data["operator"]
        e_window = shift_back(np.asarray(e, dtype=float), d, n)
        if self.model_free:
            if measure is None:
                raise SpecError("model-free gradient learning measures G'e with a probe experiment after every trial, "
                                "and this caller cannot run one (optilc learn does not schedule probe experiments "
                                "yet); use model_free: false", path="learning.model_free")
            probe = _Probe(u=np.asarray(u, dtype=float), e=np.asarray(e, dtype=float), delay=d, window=n,
                           gain=self.probe_gain, measure=measure)
            gradient = probe.response(e_window[::-1])[::-1]
        else:
            gradient = operator.adjoint(e_window)
        if self.step == "fixed":
            beta = self.fixed_beta
        else:
            image = probe.response(gradient) if self.model_free else operator.apply(gradient)
            beta = _steepest_step(gradient, image)
        workspace.data["steps"].append(beta)
        u_next = np.array(u, dtype=float, copy=True)
        u_next[:n] += beta * gradient
        return u_next

    def linear_model(self, problem) -> LinearLearning:
        if self.step == "steepest":
            raise SpecError("steepest-descent gradient learning is not linear (beta_k depends on the error), so it "
                            "has no lifted certificate u <- u + A e: its certificate is the monotone-decrease "
                            "argument, ||e_{k+1}||^2 = ||e_k||^2 - ||G'e_k||^4 / ||G G'e_k||^2 on the design model "
                            "(the predicted error norm never increases); use step: fixed for a lifted certificate",
                            path="learning.step")
        workspace = self._workspace(problem, self.delay)
        lifted = problem.lifted(workspace.delay)
        if is_long(lifted):
            raise SpecError(
                f"the dense lifted certificate of gradient learning is limited to {lifted_model.DENSE_LIMIT} "
                f"samples x channels; got a {lifted.samples}-sample window ({lifted.nu} inputs, {lifted.ny} "
                "outputs). The law itself runs on long trials (it never forms H); its monotone range "
                "0 < beta < 2/||G||^2 is checked when it starts", path="task.samples")
        H = lifted.H
        self._check_beta(float(np.linalg.norm(H, 2)), window=workspace.window, what="||G||_2")
        return LinearLearning(lifted=lifted, A=self.fixed_beta * H.T)

    def parameters(self) -> dict:
        parameters = {"beta": self.fixed_beta, "step": self.step, "delay": self.delay}
        if self.model_free:
            parameters.update(model_free=True, probe_gain=float(self.probe_gain))
        return parameters

    def state(self, workspace) -> dict | None:
        """``{"beta": beta_k}``: the step that made this trial's input (None before the first update)."""
        steps = workspace.data.get("steps", [])
        return {"beta": steps[-1] if steps else None}

    def _check_beta(self, norm: float, *, window: int, what: str) -> None:
        """Refuse a fixed beta outside the monotone range ``0 < beta < 2 / ||G||_2^2``."""
        if norm == 0.0:
            raise SpecError(f"the design map is zero on the {window}-sample window (||G||_2 = 0): gradient learning "
                            "learns nothing; check learning.delay", path="learning.delay")
        bound = 2.0 / norm**2
        if not self.fixed_beta < bound:
            raise SpecError(f"expected 0 < beta < 2/||G||^2 = {bound:.6g} ({what} = {norm:.6g} on the "
                            f"{window}-sample window) for a monotone decrease of the error norm, got "
                            f"{self.fixed_beta!r}", path="learning.beta")


def _steepest_step(gradient: np.ndarray, image: np.ndarray) -> float:
    """``||g||^2 / ||G g||^2``, 0 when the gradient or its image vanishes (nothing left to learn)."""
    numerator = float(np.sum(gradient * gradient))
    denominator = float(np.sum(image * image))
    if numerator == 0.0 or denominator == 0.0:
        return 0.0
    step = numerator / denominator
    if not math.isfinite(step):
        raise NumericalFailure(f"the steepest-descent step ||G'e||^2 / ||G G'e||^2 is {step!r}: the design model "
                               "is beyond float64")
    return step


def _check_model_free(problem) -> None:
    """Refuse the model-free variant where ``H' = J H J`` does not hold (MIMO or non-linear loops)."""
    if problem.ny != 1 or problem.loop.learned_channels != 1:
        raise SpecError(f"model-free gradient learning measures G'e as the reversed response to the reversed "
                        f"error, which holds for SISO loops only; got {problem.loop.learned_channels} learned "
                        f"channels and {problem.ny} outputs", path="learning.model_free")
    if problem.loop.nonlinear:
        raise SpecError("model-free gradient learning needs a linear (LTI) loop: the difference of two trials is "
                        "H times the probe only then; the design loop is non-linear", path="learning.model_free")


@dataclass(frozen=True)
class _Probe:
    """One trial's signals and the experiment that measures ``H v`` around it.

    ``response(v)`` plays ``u + gain * v`` (v on the window inputs ``u(0 .. n-1)``) and returns
    ``-(e_probe - e)(d .. d+n-1) / gain = H v`` (exact on an LTI loop without noise).
    """

    u: np.ndarray
    e: np.ndarray
    delay: int
    window: int
    gain: float
    measure: object

    def response(self, v: np.ndarray) -> np.ndarray:
        d, n = self.delay, self.window
        played = np.array(self.u, dtype=float, copy=True)
        played[:n] += self.gain * np.asarray(v, dtype=float).reshape(n, played.shape[1])
        record = self.measure(played)
        change = np.asarray(record.e_measured, dtype=float) - self.e
        return -change[d:d + n] / self.gain
