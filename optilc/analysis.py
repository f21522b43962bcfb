"""Convergence analysis of linear learning laws in the trial domain (ILC-NOTES section 4).

With a repetitive disturbance the trial error obeys ``e_{k+1} = (I - H A) e_k``, so learning
converges asymptotically iff ``rho(I - H A) < 1`` and monotonically in the 2-norm for every
initial error iff ``||I - H A||_2 < 1``. With a Q-filter, ``u_{k+1} = Q (u_k + A e_k)``, the
input obeys ``u_{k+1} = Q (I - A H) u_k + Q A e_0`` and the same tests apply to ``Q (I - A H)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .errors import DimensionError, SpecError
from .lifted import LiftedSystem

__all__ = [
    "Convergence",
    "EtaRange",
    "condition_number",
    "convergence",
    "deadbeat_gain",
    "eta_range",
    "expand_gain",
    "fixed_point",
    "parameter_iteration",
]

#: Number of trials over which the transient peak max_k ||M^k||_2 is searched.
TRANSIENT_TRIALS = 200

#: Largest iteration matrix whose transient peak is searched (200 dense 2-norms cost minutes at
#: n = 1500); beyond it the peak is NaN unless ||M||_2 < 1, which makes it exactly 1.
TRANSIENT_LIMIT = 400

#: Largest lifted window (samples x channels) analysed with dense matrices. Longer trials get
#: the structured certificate of a per-sample gain (:func:`long_trial_convergence`), which
#: never forms H (DESIGN.md numerical rules).
DENSE_LIMIT = 1500

#: Oversampling of the frequency grid of the long-trial singular-value bound.
FREQUENCY_OVERSAMPLING = 16


@dataclass(frozen=True)
class Convergence:
    """Convergence certificate of a linear learning iteration ``x_{k+1} = M x_k``.

    Attributes
    ----------
    iteration_matrix : (n, n) ndarray or None
        ``M = I - H A`` (error iteration), or ``Q (I - A H)`` with a Q-filter (input iteration);
        None for the long-trial certificate, which never forms it.
    eigenvalues : (n,) complex ndarray
        Eigenvalues of ``M`` (exact diagonal blocks when ``M`` is block triangular).
    spectral_radius : float
        ``max |lambda(M)|``; ``< 1`` proves asymptotic convergence.
    max_singular_value : float
        ``||M||_2``; ``< 1`` proves monotone decrease of the 2-norm.
    transient_peak : float
        ``max_{0 <= k <= 200} ||M^k||_2``: how much the norm can grow before it decays
        (1 when ``||M||_2 < 1``; NaN when not computed: ``n > TRANSIENT_LIMIT``).
    domain : str
        ``"error"`` (no Q-filter) or ``"input"`` (Q-filtered law).
    method : str
        ``"dense"`` (exact lifted matrices) or ``"frequency bound"`` (long trials: exact
        eigenvalues, ``max_singular_value`` an upper bound from the frequency response).
    """

    iteration_matrix: np.ndarray | None
    eigenvalues: np.ndarray
    spectral_radius: float
    max_singular_value: float
    transient_peak: float
    domain: str
    method: str = "dense"

    @property
    def asymptotic(self) -> bool:
        """True when the spectral radius is below one."""
        return bool(self.spectral_radius < 1.0)

    @property
    def monotone(self) -> bool:
        """True when the largest singular value is below one."""
        return bool(self.max_singular_value < 1.0)


class EtaRange(NamedTuple):
    """Open interval ``(low, high)`` of scalar gains ``eta`` for which the criterion holds.

    Both ends are NaN when no gain works (e.g. an assumed delay shorter than the plant's).
    """

    low: float
    high: float

    @property
    def empty(self) -> bool:
        """True when no scalar gain satisfies the criterion."""
        return bool(np.isnan(self.low))


def expand_gain(A, *, rows: int, cols: int, block: tuple[int, int]) -> np.ndarray:
    """Lifted learning matrix from a scalar, a per-sample (nu, ny) block, or a full matrix.

    Parameters
    ----------
    A : float, (nu, ny) array_like or (N*nu, N*ny) array_like
        Scalar ``eta`` (``A = eta I``), per-sample gain block (``A = I_N kron eta``) or the
        lifted matrix itself.
    rows, cols : int
        Shape of the lifted A, ``(N*nu, N*ny)``.
    block : (int, int)
        ``(nu, ny)``.

    Returns
    -------
    (rows, cols) ndarray
    """
    A = np.asarray(A, dtype=float)
    nu, ny = block
    if A.ndim == 0:
        if rows != cols:
            raise DimensionError(
                f"a scalar gain needs as many inputs as outputs; H has {cols} rows and {rows} columns"
            )
        return float(A) * np.eye(rows)
    if A.shape == (rows, cols):
        return A
    if A.shape == (nu, ny) and rows % nu == 0:
        return np.kron(np.eye(rows // nu), A)
    raise DimensionError(
        f"learning gain has shape {A.shape}; expected a scalar, a per-sample block {(nu, ny)} "
        f"or a lifted matrix {(rows, cols)}"
    )


def convergence(H, A, *, Q=None, block: tuple[int, int] | None = None) -> Convergence:
    """Spectral radius, largest singular value and transient peak of a learning iteration.

    Parameters
    ----------
    H : (N*ny, N*nu) ndarray or LiftedSystem
        Lifted plant (for a LiftedSystem its ``H``).
    A : float, (nu, ny) ndarray or (N*nu, N*ny) ndarray
        Learning gain: ``eta`` (A = eta I), a per-sample block (block-diagonal A) or the full
        lifted learning matrix.
    Q : (N*nu, N*nu) ndarray, optional
        Lifted Q-filter; then the input iteration ``Q (I - A H)`` is analysed.
    block : (nu, ny), optional
        Channel counts; taken from a LiftedSystem, else assumed SISO-compatible from A's shape.

    Returns
    -------
    Convergence
    """
    if isinstance(H, LiftedSystem):
        block = (H.nu, H.ny)
        H = H.H
    H = np.asarray(H, dtype=float)
    if H.ndim != 2:
        raise DimensionError(f"H: expected a 2-D lifted matrix, got shape {H.shape}")
    if block is None:
        a_shape = np.shape(A)
        block = a_shape if len(a_shape) == 2 and a_shape[0] < H.shape[1] else (1, 1)
    nu, ny = block
    A_full = expand_gain(A, rows=H.shape[1], cols=H.shape[0], block=(nu, ny))
    if Q is None:
        M = np.eye(H.shape[0]) - H @ A_full
        domain, size = "error", ny
    else:
        Q = np.asarray(Q, dtype=float)
        if Q.shape != (H.shape[1], H.shape[1]):
            raise DimensionError(f"Q: expected shape {(H.shape[1], H.shape[1])}, got {Q.shape}")
        M = Q @ (np.eye(H.shape[1]) - A_full @ H)
        domain, size = "input", nu
    eigenvalues = block_triangular_eigenvalues(M, size)
    sigma = float(np.linalg.norm(M, 2))
    if sigma < 1:
        peak = 1.0  # ||M^k|| <= ||M||^k < 1 for k >= 1
    elif M.shape[0] <= TRANSIENT_LIMIT:
        peak = transient_peak(M)
    else:
        peak = float("nan")
    return Convergence(
        iteration_matrix=M,
        eigenvalues=eigenvalues,
        spectral_radius=float(np.max(np.abs(eigenvalues))),
        max_singular_value=sigma,
        transient_peak=peak,
        domain=domain,
    )


def long_trial_convergence(lifted: LiftedSystem, gain) -> Convergence:
    """Certificate of a per-sample gain ``A = I kron eta`` on a long window, without forming H.

    Parameters
    ----------
    lifted : LiftedSystem
        Lifted model whose assumed delay equals its relative degree (H block triangular).
    gain : float or (nu, ny) array_like
        The per-sample gain ``eta``.

    Returns
    -------
    Convergence
        Exact eigenvalues (those of ``I - h_d eta``, each N times) and, as
        ``max_singular_value``, the bound ``||I - H A||_2 <= max_w sigma_max(I - G(w) eta)``
        with ``G(w) = sum_{k<N} h_{d+k} e^{-jwk}``: a block Toeplitz section is never larger
        than the supremum of its symbol. The supremum is taken on a grid of
        ``16 * 2^ceil(log2 N)`` frequencies (FFT), so it is a sampled value of that bound.
    """
    if lifted.delay != lifted.relative_degree:
        raise SpecError(
            f"the long-trial certificate needs the assumed delay to equal the relative degree "
            f"({lifted.relative_degree}), got {lifted.delay}; assumed-delay studies use the dense "
            f"lifted model, limited to {DENSE_LIMIT} samples x channels", path="learning.delay")
    eta = np.asarray(gain, dtype=float)
    eta = eta * np.eye(lifted.nu) if eta.ndim == 0 else eta
    n, d = lifted.samples, lifted.delay
    block = np.eye(lifted.ny) - lifted.first_markov @ eta
    eigenvalues = np.tile(np.linalg.eigvals(block), n)
    kernel = lifted.markov_range(d, n)
    length = FREQUENCY_OVERSAMPLING * 2 ** int(np.ceil(np.log2(n)))
    symbol = np.fft.fft(kernel, n=length, axis=0)  # (L, ny, nu): G(w_l)
    bound = float(np.max(np.linalg.svd(np.eye(lifted.ny) - symbol @ eta, compute_uv=False)))
    rho = float(np.max(np.abs(eigenvalues)))
    return Convergence(iteration_matrix=None, eigenvalues=eigenvalues, spectral_radius=rho,
                       max_singular_value=bound, transient_peak=1.0 if bound < 1 else float("nan"),
                       domain="error", method="frequency bound")


def frequency_condition(law, lifted: LiftedSystem) -> Convergence:
    """Frequency-domain convergence condition of an FIR law on a long trial (no dense H).

    ``max_w |Q(e^{jw}) (1 - L(e^{jw}) P(e^{jw}))|`` with ``P(e^{jw}) = sum_{k<N} h_{d+k} e^{-jwk}``
    on an FFT grid of ``16 * 2^ceil(log2 N)`` frequencies: the condition of the infinite-length
    trial, which the lifted finite-N iteration approaches for long trials. It is reported as both
    the spectral radius and the largest singular value (``method = "frequency condition"``) and
    is not a finite-N proof; no eigenvalues are computed.
    """
    from scipy.signal import freqz

    n, d = lifted.samples, lifted.delay
    length = FREQUENCY_OVERSAMPLING * 2 ** int(np.ceil(np.log2(n)))
    symbol = np.fft.fft(lifted.markov_range(d, n)[:, 0, 0], n=length)[: length // 2 + 1]
    frequencies = np.linspace(0.0, np.pi, length // 2 + 1)
    magnitude = 1.0
    if law.q is not None:
        b, a = law.q.coefficients
        magnitude = np.abs(freqz(b, a, worN=frequencies)[1]) ** 2
    bound = float(np.max(np.abs(magnitude * (1.0 - law.frequency_response(frequencies) * symbol))))
    return Convergence(iteration_matrix=None, eigenvalues=np.zeros(0, dtype=complex), spectral_radius=bound,
                       max_singular_value=bound, transient_peak=1.0 if bound < 1 else float("nan"),
                       domain="input" if law.q is not None else "error", method="frequency condition")


def _law_convergence(law, linear_or_none, lifted: LiftedSystem) -> Convergence:
    """The law's iteration on one lifted plant: dense, structured, or the frequency condition."""
    if is_long(lifted) and getattr(law, "name", "") == "fir":
        return frequency_condition(law, lifted)
    if is_long(lifted):
        return long_trial_convergence(lifted, linear_or_none.A)
    return convergence(lifted, linear_or_none.A, Q=linear_or_none.Q)


def is_long(lifted: LiftedSystem) -> bool:
    """True when the lifted window is too long for dense analysis (see DENSE_LIMIT)."""
    return lifted.samples * max(lifted.ny, lifted.nu) > DENSE_LIMIT


def block_triangular_eigenvalues(M: np.ndarray, size: int) -> np.ndarray:
    """Eigenvalues of M, read from its diagonal blocks when M is block lower triangular.

    The lifted matrices of causal laws are block triangular Toeplitz: their eigenvalues are
    those of the diagonal block, each N times, but a general eigensolver returns them spread
    on a circle of radius ~ eps^(1/N) (a Jordan block). Reading the blocks keeps them exact.
    """
    n = M.shape[0]
    if size >= 1 and n % size == 0:
        block_of = np.arange(n) // size
        if not np.any(M[block_of[:, None] < block_of[None, :]]):
            return np.concatenate(
                [np.linalg.eigvals(M[i : i + size, i : i + size]) for i in range(0, n, size)]
            )
    return np.linalg.eigvals(M)


def transient_peak(M: np.ndarray, trials: int = TRANSIENT_TRIALS) -> float:
    """``max_{0 <= k <= trials} ||M^k||_2`` (1 for k = 0): the worst transient growth."""
    peak = 1.0
    power = np.eye(M.shape[0])
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(trials):
            power = power @ M
            if not np.all(np.isfinite(power)):
                return float("inf")
            norm = float(np.linalg.norm(power, 2))
            peak = max(peak, norm)
            if norm < 1e-8:
                break
    return peak


def eta_range(lifted: LiftedSystem | np.ndarray, *, criterion: str = "spectral_radius") -> EtaRange:
    """Open interval of scalar gains ``eta`` (A = eta I) that make learning converge.

    Parameters
    ----------
    lifted : LiftedSystem or (n, n) ndarray
        Lifted plant for the assumed delay (square: as many inputs as outputs).
    criterion : {"spectral_radius", "singular_value"}
        ``rho(I - eta H) < 1`` (asymptotic) or ``||I - eta H||_2 < 1`` (monotone).

    Returns
    -------
    EtaRange
        ``(low, high)``; NaNs when no gain works.

    Notes
    -----
    Asymptotic: each eigenvalue ``lambda`` of H needs ``|1 - eta lambda| < 1``, i.e. eta
    between 0 and ``2 Re(lambda) / |lambda|^2``; the range is the intersection over all
    eigenvalues, computed from the numerical spectrum so it is right for non-triangular H
    (assumed delay longer than the true one). Monotone: ``||I - eta H||_2`` is convex in eta
    and equals 1 at eta = 0, so its sublevel set is an interval with 0 at one end, found by
    a scalar minimisation and a bracketed root search.
    """
    H = lifted.H if isinstance(lifted, LiftedSystem) else np.asarray(lifted, dtype=float)
    if H.ndim != 2 or H.shape[0] != H.shape[1]:
        raise DimensionError(f"eta_range needs a square lifted matrix, got shape {H.shape}")
    if criterion == "spectral_radius":
        size = lifted.ny if isinstance(lifted, LiftedSystem) else 1
        return _asymptotic_range(block_triangular_eigenvalues(H, size))
    if criterion == "singular_value":
        return _monotone_range(H)
    raise SpecError(
        f"criterion: expected one of 'spectral_radius', 'singular_value', got {criterion!r}"
    )


def _asymptotic_range(eigenvalues: np.ndarray) -> EtaRange:
    real = eigenvalues.real
    scale = np.max(np.abs(eigenvalues))
    if scale == 0 or np.any(np.abs(real) <= 1e-12 * scale) or not (np.all(real > 0) or np.all(real < 0)):
        return EtaRange(float("nan"), float("nan"))
    limits = 2.0 * real / np.abs(eigenvalues) ** 2
    if np.all(real > 0):
        return EtaRange(0.0, float(np.min(limits)))
    return EtaRange(float(np.max(limits)), 0.0)


def _monotone_range(H: np.ndarray) -> EtaRange:
    from scipy.optimize import brentq, minimize_scalar

    identity = np.eye(H.shape[0])

    def excess(eta: float) -> float:
        return float(np.linalg.norm(identity - eta * H, 2)) - 1.0

    sigma = np.linalg.norm(H, 2)
    if sigma == 0:
        return EtaRange(float("nan"), float("nan"))
    bound = 4.0 / sigma
    best = None
    for side in (1.0, -1.0):
        result = minimize_scalar(excess, bounds=sorted((0.0, side * bound)), method="bounded",
                                 options={"xatol": 1e-12 * bound})
        if result.fun < -1e-12 and (best is None or result.fun < best.fun):
            best = result
    if best is None:
        return EtaRange(float("nan"), float("nan"))
    far = 2.0 * best.x
    while excess(far) <= 0:
        far *= 2.0
    edge = brentq(excess, best.x, far, xtol=1e-14 * abs(far))
    return EtaRange(0.0, float(edge)) if edge > 0 else EtaRange(float(edge), 0.0)


def deadbeat_gain(lifted: LiftedSystem) -> np.ndarray | float:
    """Deadbeat gain ``h_d^{-1}`` of the assumed delay d (``1/h_d`` for SISO).

    With a triangular H (d equal to the relative degree) it puts every eigenvalue of
    ``I - H A`` at 0; for a non-triangular H (d too long) it need not even converge.

    Raises
    ------
    SpecError
        When ``h_d`` is zero or singular (assumed delay shorter than the relative degree).
    """
    block = lifted.first_markov
    scale = np.linalg.norm(lifted.markov.reshape(lifted.markov.shape[0], -1), axis=1).max()
    if block.shape[0] != block.shape[1] or np.linalg.matrix_rank(block, tol=1e-10 * scale) < block.shape[0]:
        raise SpecError(
            f"no deadbeat gain: the Markov block h_{lifted.delay} of the assumed delay is "
            f"singular or not square (relative degree {lifted.relative_degree})"
        )
    inverse = np.linalg.inv(block)
    return float(inverse[0, 0]) if inverse.shape == (1, 1) else inverse


def condition_number(lifted: LiftedSystem | np.ndarray) -> float:
    """2-norm condition number of the lifted matrix (large for unstable plants)."""
    H = lifted.H if isinstance(lifted, LiftedSystem) else np.asarray(lifted, dtype=float)
    return float(np.linalg.cond(H))


def fixed_point(H: np.ndarray, A: np.ndarray, Q: np.ndarray | None, initial_error: np.ndarray):
    """Limit of a converging linear iteration started from ``u_0 = 0``.

    ``u_{k+1} = Q (u_k + A e_k)``, ``e_k = e_0 - H u_k`` has the fixed point
    ``u* = (I - Q (I - A H))^{-1} Q A e_0`` and ``e* = e_0 - H u*`` (``Q = I`` without filter).

    Parameters
    ----------
    H : (n_y, n_u) ndarray
    A : (n_u, n_y) ndarray
    Q : (n_u, n_u) ndarray or None
    initial_error : (n_y,) ndarray

    Returns
    -------
    (u_star, e_star) : tuple of ndarray
    """
    n_u = H.shape[1]
    Q = np.eye(n_u) if Q is None else Q
    u_star = np.linalg.solve(np.eye(n_u) - Q @ (np.eye(n_u) - A @ H), Q @ A @ initial_error)
    return u_star, initial_error - H @ u_star


# ---------------------------------------------------------------------------------------------
# Certificates of a law on a design model, and the assessment of a verification run
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParameterIteration:
    """The iteration of a parameterised feed-forward in its parameters (ILC-NOTES 5.4.3).

    ``theta_{k+1} = M theta_k + c`` with ``M = L [Q (I - A H) Psi_w ; Psi_t]`` and
    ``c = L [Q A e_0 ; 0]``, where ``L = (Psi'Psi + lam I)^{-1} Psi'`` (``Psi^+`` when
    ``lam = 0``), ``Psi_w`` the window rows of Psi and ``Psi_t`` the last ``d`` rows. With
    ``Q = I`` this is ``M = I - Psi^+ A H Psi``.

    Attributes
    ----------
    convergence : Convergence
        Spectral radius and largest singular value of M (p x p; ``domain = "parameters"``).
    fit_operator : (p, N) ndarray
        L, the least-squares operator.
    input_gain : (p, n) ndarray
        ``L_w Q A`` (L's window columns times Q A): ``c = input_gain @ e_0``.
    basis_rank, basis_columns : int
    basis_condition_number : float
        2-norm condition number of Psi (inf when rank-deficient).
    """

    convergence: Convergence
    fit_operator: np.ndarray
    input_gain: np.ndarray
    basis_rank: int
    basis_columns: int
    basis_condition_number: float

    def fixed_point(self, H: np.ndarray, Psi_window: np.ndarray, initial_error: np.ndarray):
        """``(theta*, e*)`` of the iteration started at theta = 0 from the window error e_0.

        Returns
        -------
        theta_star : (p,) ndarray
        error_star : (n,) ndarray
            ``e_0 - H Psi_w theta*``.
        """
        M = self.convergence.iteration_matrix
        theta = np.linalg.solve(np.eye(M.shape[0]) - M, self.input_gain @ initial_error)
        return theta, initial_error - H @ (Psi_window @ theta)


def parameter_iteration(law, problem) -> ParameterIteration:
    """Lifted analysis of a parameterised law's unconstrained parameter iteration.

    Parameters
    ----------
    law : optilc.laws.Parameterised
    problem : LearningProblem

    Returns
    -------
    ParameterIteration
    """
    linear = law.linear_model(problem)
    lifted = linear.lifted
    H, n = lifted.H, lifted.samples
    Psi = law.Psi
    p = Psi.shape[1]
    A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(lifted.nu, lifted.ny))
    Q = np.eye(n) if linear.Q is None else linear.Q
    if law.regularisation > 0:
        L = np.linalg.solve(Psi.T @ Psi + law.regularisation * np.eye(p), Psi.T)
    else:
        L = np.linalg.pinv(Psi)
    Psi_w, Psi_t = Psi[:n], Psi[n:]
    M = L[:, :n] @ (Q @ (np.eye(n) - A @ H) @ Psi_w) + L[:, n:] @ Psi_t
    eigenvalues = np.linalg.eigvals(M)
    singular = np.linalg.svd(Psi, compute_uv=False)
    rank = int(np.linalg.matrix_rank(Psi))
    return ParameterIteration(
        convergence=Convergence(iteration_matrix=M, eigenvalues=eigenvalues,
                                spectral_radius=float(np.max(np.abs(eigenvalues))),
                                max_singular_value=float(np.linalg.norm(M, 2)),
                                transient_peak=transient_peak(M), domain="parameters"),
        fit_operator=L, input_gain=L[:, :n] @ Q @ A, basis_rank=rank, basis_columns=p,
        basis_condition_number=float(singular[0] / singular[-1]) if rank == p else float("inf"))


@dataclass(frozen=True)
class Certificate:
    """What is proven about a linear law on its design model, recomputed from the lifted model.

    Attributes
    ----------
    law : str
        Name of the law.
    convergence : Convergence
        Spectral radius, largest singular value and transient peak of the iteration.
    delay : int
        Assumed delay of the lifted window.
    relative_degree : int
        True delay of the design map ``u_ff -> y``.
    window : int
        Samples in the lifted window (trial length minus delay).
    first_markov : (ny, nu) ndarray
        ``h_d``, the diagonal block of the lifted H.
    eta_range_asymptotic, eta_range_monotone : EtaRange or None
        Scalar gains ``A = eta I`` with ``rho < 1`` / ``||.||_2 < 1`` (square plants).
    deadbeat_gain : float, (nu, ny) ndarray or None
        ``h_d^{-1}``, when ``h_d`` is invertible.
    condition_number : float
        Of the lifted H.
    robust : bool or None
        Whether a plant set is covered (None: one design model only).
    plants : int
        How many plants the certificate covers.
    statement : str
        What is proven, in words.
    """

    law: str
    convergence: Convergence
    delay: int
    relative_degree: int
    window: int
    first_markov: np.ndarray
    eta_range_asymptotic: EtaRange | None
    eta_range_monotone: EtaRange | None
    deadbeat_gain: object
    condition_number: float
    robust: bool | None
    plants: int
    statement: str
    parameter_iteration: ParameterIteration | None = None
    per_plant: tuple = ()
    set_description: str | None = None
    nominal: Convergence | None = None

    @property
    def spectral_radius(self) -> float:
        return self.convergence.spectral_radius

    @property
    def max_singular_value(self) -> float:
        return self.convergence.max_singular_value


def certify(law, problem, *, plant_set=None) -> Certificate:
    """Certificate of a linear learning law on the design loop, and on a plant set.

    Parameters
    ----------
    law : LearningLaw
        A law with ``linear_model(problem)``.
    problem : LearningProblem
        Design loop and trial length.
    plant_set : PlantSet, optional
        Plants the certificate must also cover (``optilc.plant_sets``). The law is fixed (it
        was designed on the design model or the set); its iteration is recomputed on every
        covered plant, and the certificate's spectral radius and largest singular value are
        the worst over the design model and those plants.

    Returns
    -------
    Certificate
    """
    if getattr(law, "nonlinear", False):
        if plant_set is not None:
            raise SpecError(f"{law.name} learning is certified locally on the design model only; plant sets "
                            "(uncertainty) need a linear law", path="uncertainty")
        return _linearisation_caveats(_newton_certificate(law, problem), problem.loop)
    nominal = _linearisation_caveats(_certify_one(law, problem), problem.loop)
    if plant_set is None:
        return nominal
    return _certify_set(law, problem, nominal, plant_set)


def _newton_certificate(law, problem) -> Certificate:
    """Newton ILC's local certificate (:func:`optilc.nonlinear.newton_certificate`) as a Certificate.

    The iteration is the linearised error iteration at trial 0, ``M = I - beta J J^{-1}``
    (``(1 - beta) I`` on the design model for Newton with the structural delay, whose
    eigenvalues are then known exactly); the lifted fields (first Markov block, condition
    number) are those of the trial Jacobian, not of a lifted LTI model.
    """
    from .nonlinear import newton_certificate

    local = newton_certificate(law, problem)
    lifted = problem.lifted(local.delay)
    exact = law.method == "newton" and local.delay == lifted.relative_degree and np.isfinite(local.spectral_radius)
    eigenvalues = (np.full(local.window * problem.ny, 1.0 - float(law.beta), dtype=complex) if exact
                   else np.array([], dtype=complex))
    sigma = local.max_singular_value
    result = Convergence(iteration_matrix=None, eigenvalues=eigenvalues, spectral_radius=local.spectral_radius,
                         max_singular_value=sigma,
                         transient_peak=1.0 if np.isfinite(sigma) and sigma < 1 else float("nan"),
                         domain="error", method="local Jacobian (Newton)")
    return _single_plant_certificate(law, lifted, result, local.statement, eta_ranges=(None, None),
                                     deadbeat=None, condition=local.condition_number)


def _linearisation_caveats(certificate: Certificate, loop) -> Certificate:
    """Say what a certificate computed on a linear model leaves out of a non-linear loop."""
    import dataclasses

    notes = []
    if loop.nonlinear_plant and certificate.convergence.method.startswith("local Jacobian"):
        notes.append("The plant is non-linear: the analysis below uses the exact Jacobian of its trial map "
                     "at trial 0; the trials run the non-linear plant.")
    elif loop.nonlinear_plant:
        notes.append("The plant is non-linear: this certificate is for its linearisation at the initial "
                     "state with zero input (exact Jacobians of the one-sample map), a local result; "
                     "the trials run the non-linear plant.")
    if getattr(loop, "actuator", None) is not None:
        notes.append(f"Actuator limits ({loop.actuator.description}) are not covered: the linear analysis "
                     "holds while they do not bind.")
    if not notes:
        return certificate
    return dataclasses.replace(certificate, statement=" ".join([*notes, certificate.statement]))


def _certify_set(law, problem, nominal: Certificate, plant_set) -> Certificate:
    from dataclasses import replace

    from .ilc import LearningProblem

    if nominal.parameter_iteration is not None:
        raise SpecError("uncertainty sets are not supported with the parameterised law yet (its parameter "
                        "iteration is certified on the design model only)", path="uncertainty")
    rows = [("design model", nominal.spectral_radius, nominal.max_singular_value)]
    # The law's matrices are those of the design model (built once); each plant's lifted H changes.
    frequency_only = law.name == "fir" and nominal.convergence.method == "frequency condition"
    linear = None if frequency_only else law.linear_model(problem)
    for index, loop in enumerate(plant_set.covered):
        lifted = LearningProblem(loop=loop, samples=problem.samples).lifted(nominal.delay)
        result = _law_convergence(law, linear, lifted)
        rows.append((f"plant {index + 1}: {loop.plant.description}", result.spectral_radius,
                     result.max_singular_value))
    rho = max(r[1] for r in rows)
    sigma = max(r[2] for r in rows)
    worst = Convergence(iteration_matrix=nominal.convergence.iteration_matrix,
                        eigenvalues=nominal.convergence.eigenvalues, spectral_radius=rho, max_singular_value=sigma,
                        transient_peak=nominal.convergence.transient_peak, domain=nominal.convergence.domain,
                        method=nominal.convergence.method)
    kind = "covering the whole set" if plant_set.proof else "a sampled set: not a proof for every plant in it"
    statement = (f"Over the plant set ({plant_set.description}; {kind}) and the design model, {len(rows)} plants: "
                 f"worst spectral radius {rho:.4g}, worst largest singular value {sigma:.4g}: "
                 + ("asymptotic convergence on every covered plant" if rho < 1 else
                    "NOT convergent on every covered plant")
                 + ("; monotone decrease of the 2-norm on every covered plant." if sigma < 1 else
                    "; monotone decrease not proven on every covered plant.")
                 + " On the design model alone: " + nominal.statement.replace(
                     " No plant-model mismatch is covered by this certificate.", ""))
    return replace(nominal, convergence=worst, robust=bool(rho < 1), plants=len(rows), per_plant=tuple(rows),
                   set_description=plant_set.description, nominal=nominal.convergence, statement=statement)


def _single_plant_certificate(law, lifted: LiftedSystem, result: Convergence, statement: str, *,
                              eta_ranges: tuple, deadbeat, condition: float, **extra) -> Certificate:
    """A design-model-only Certificate; the fields derived from ``lifted`` are filled here."""
    return Certificate(
        law=law.name, convergence=result, delay=lifted.delay, relative_degree=lifted.relative_degree,
        window=lifted.samples, first_markov=lifted.first_markov, eta_range_asymptotic=eta_ranges[0],
        eta_range_monotone=eta_ranges[1], deadbeat_gain=deadbeat, condition_number=condition, robust=None,
        plants=1, statement=statement, **extra)


def _fir_long_certificate(law, lifted: LiftedSystem) -> Certificate:
    result = frequency_condition(law, lifted)
    statement = (f"Long trial ({lifted.samples}-sample window, beyond the dense limit of {DENSE_LIMIT}): the FIR "
                 f"law's frequency condition max_w |Q (1 - L P)| on the design model is {result.spectral_radius:.4g}"
                 + (" < 1" if result.spectral_radius < 1 else " >= 1")
                 + ". This is the condition of the infinite-length trial, not a finite-N proof; no lifted "
                   "eigenvalues or singular values were computed. No plant-model mismatch is covered by this "
                   "certificate.")
    return _single_plant_certificate(
        law, lifted, result, statement, eta_ranges=(_asymptotic_range(np.linalg.eigvals(lifted.first_markov)), None),
        deadbeat=None, condition=float("nan"))


def _certify_one(law, problem) -> Certificate:
    if getattr(law, "name", "") == "fir":
        lifted = problem.lifted(law.init(problem).delay)
        if is_long(lifted):
            return _fir_long_certificate(law, lifted)
    linear = law.linear_model(problem)
    lifted = linear.lifted
    square = lifted.ny == lifted.nu
    try:
        deadbeat = deadbeat_gain(lifted)
    except SpecError:
        deadbeat = None
    if getattr(law, "name", "") == "parameterised":
        return _parameterised_certificate(law, problem, linear, deadbeat)
    if is_long(lifted):
        return _long_certificate(law, linear, deadbeat)
    result = convergence(lifted, linear.A, Q=linear.Q)
    return _single_plant_certificate(law, lifted, result, _statement(result, lifted),
                                     eta_ranges=_eta_ranges(lifted) if square else (None, None),
                                     deadbeat=deadbeat, condition=condition_number(lifted))


def _eta_ranges(lifted: LiftedSystem) -> tuple:
    """(asymptotic, monotone) admissible scalar gains of a square lifted model."""
    return eta_range(lifted), eta_range(lifted, criterion="singular_value")


def _parameterised_certificate(law, problem, linear, deadbeat) -> Certificate:
    lifted = linear.lifted
    if is_long(lifted):
        raise SpecError(f"the parameterised law's certificate uses the dense lifted model, limited to "
                        f"{DENSE_LIMIT} samples x channels; got a {lifted.samples}-sample window",
                        path="task.samples")
    iteration = parameter_iteration(law, problem)
    result = iteration.convergence
    statement = (
        f"On the design model (one plant, assumed delay {lifted.delay}, {lifted.samples}-sample window), "
        f"the unconstrained parameter iteration theta_(k+1) = M theta_k + c of the "
        f"{iteration.basis_columns}-parameter feed-forward has spectral radius {result.spectral_radius:.4g} "
        f"and ||M||_2 = {result.max_singular_value:.4g}: the parameters "
        + ("converge (rho < 1)" if result.asymptotic else "do NOT converge (rho >= 1)")
        + ", to the fixed point whose error is the limit the basis allows with this target law. "
        "Bounds on theta, u_ff or its rate are not covered by this linear analysis. "
        "No plant-model mismatch is covered by this certificate.")
    return _single_plant_certificate(law, lifted, result, statement,
                                     eta_ranges=_eta_ranges(lifted) if lifted.ny == lifted.nu else (None, None),
                                     deadbeat=deadbeat, condition=condition_number(lifted),
                                     parameter_iteration=iteration)


def _long_certificate(law, linear, deadbeat) -> Certificate:
    lifted = linear.lifted
    if linear.Q is not None or np.ndim(linear.A) == 2 and np.shape(linear.A) != (lifted.nu, lifted.ny):
        raise SpecError(
            f"{law.name} learning on a {lifted.samples}-sample window needs the dense lifted "
            f"certificate, limited to {DENSE_LIMIT} samples x channels; long-trial certificates "
            "exist so far only for per-sample gains (p_type): shorten the task or use p_type",
            path="task.samples")
    result = long_trial_convergence(lifted, linear.A)
    square = lifted.ny == lifted.nu
    asymptotic = _asymptotic_range(np.linalg.eigvals(lifted.first_markov)) if square else None
    return _single_plant_certificate(law, lifted, result, _statement(result, lifted), eta_ranges=(asymptotic, None),
                                     deadbeat=deadbeat, condition=float("nan"))


def _statement(result: Convergence, lifted: LiftedSystem) -> str:
    matrix = "I - H A" if result.domain == "error" else "Q (I - A H)"
    signal = "error" if result.domain == "error" else "feed-forward input"
    parts = [f"On the design model (one plant, assumed delay {lifted.delay}, relative degree "
             f"{lifted.relative_degree}, {lifted.samples}-sample window), the trial-to-trial iteration "
             f"matrix {matrix} has spectral radius {result.spectral_radius:.4g} and largest singular "
             f"value {result.max_singular_value:.4g}."]
    if result.asymptotic:
        parts.append(f"The {signal} converges asymptotically (rho < 1) for any repetitive disturbance.")
    else:
        parts.append(f"The {signal} does NOT converge asymptotically (rho >= 1).")
    if result.monotone:
        parts.append(f"Its 2-norm decreases monotonically, at least by the factor "
                     f"{result.max_singular_value:.4g} per trial.")
    else:
        parts.append(f"Monotone decrease of the 2-norm is not proven (||M||_2 >= 1); the norm may grow "
                     f"by up to {result.transient_peak:.4g} before it decays.")
    if result.domain == "input":
        parts.append("With a Q-filter the error converges to a non-zero limit (the fixed point).")
    if lifted.delay > lifted.relative_degree:
        parts.append("The assumed delay exceeds the relative degree, so H' is not triangular and its "
                     "eigenvalues (hence rho) can be ill-conditioned: rounding-level changes of the Markov "
                     "parameters may move them; the largest singular value is the robust figure "
                     "(see verify.delay_study).")
    if result.method == "frequency bound":
        parts.append("(Long trial: the eigenvalues are exact; the singular value is the frequency-"
                     "response bound sampled on an FFT grid, not the lifted matrix's own norm.)")
    parts.append("No plant-model mismatch is covered by this certificate.")
    return " ".join(parts)


@dataclass(frozen=True)
class Assessment:
    """Simulated trials against what the lifted model predicts.

    Attributes
    ----------
    predicted_error_norm : (trials+1,) ndarray
        Error 2-norms the lifted design model predicts from the simulated trial-0 error.
    simulated_error_norm : (trials+1,) ndarray
    ratios : (trials,) ndarray
        Simulated ``||e_{k+1}|| / ||e_k||``.
    prediction_deviation : float
        ``max_k |simulated - predicted| / ||e_0||`` (0 up to round-off on the design model
        without noise; large on a mismatched plant).
    limit_error_norm : float
        Error 2-norm of the predicted fixed point (0 without a Q-filter).
    feedback_reduction : float
        ``||u_fb,final|| / ||u_fb,0||`` (NaN without feedback).
    """

    predicted_error_norm: np.ndarray
    simulated_error_norm: np.ndarray
    ratios: np.ndarray
    prediction_deviation: float
    limit_error_norm: float
    feedback_reduction: float


def assess(history, law, problem) -> Assessment:
    """Compare a History with the lifted model's prediction of the same trials.

    The prediction iterates ``u_{k+1} = Q (u_k + A e_k)``, ``e_k = e_0 - H u_k`` on the lifted
    window from the simulated trial-0 error; samples before the window (``t < d``) cannot be
    changed by learning and are carried unchanged.
    """
    if getattr(law, "nonlinear", False):
        return _assess_on_design_model(history, law, problem)
    delay = law.init(problem).delay
    lifted = problem.lifted(delay)
    d, n = lifted.delay, lifted.samples
    e0 = history.trials[0].e
    before = np.linalg.norm(e0[:d])
    inside0 = e0[d:d + n]
    if getattr(law, "name", "") == "parameterised":
        predicted, limit = _predict_parameterised(law, problem, lifted, inside0.reshape(-1),
                                                  len(history.trials))
    elif is_long(lifted):
        predicted, limit = _predict_matrix_free(law, problem, lifted, e0, len(history.trials))
    else:
        linear = law.linear_model(problem)
        predicted, limit = _predict_dense(lifted, linear, inside0.reshape(-1), len(history.trials))
    return _assessment(history, np.hypot(before, predicted), float(np.hypot(before, limit)))


def _assessment(history, predicted: np.ndarray, limit: float) -> Assessment:
    """The simulated trials of ``history`` against the ``predicted`` error norms and limit."""
    simulated = history.error_norm
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = simulated[1:] / simulated[:-1]
    feedback = history.feedback_norm
    return Assessment(
        predicted_error_norm=predicted,
        simulated_error_norm=simulated,
        ratios=ratios,
        prediction_deviation=float(np.max(np.abs(simulated - predicted)) / max(simulated[0], 1e-300)),
        limit_error_norm=limit,
        feedback_reduction=float(feedback[-1] / feedback[0]) if feedback[0] > 0 else float("nan"),
    )



def _assess_on_design_model(history, law, problem) -> Assessment:
    """A non-linear law (Newton ILC) has no lifted model: its prediction is the design model itself.

    The same law runs the same number of trials on the non-linear design loop (the problem's
    reference and repetitive disturbances, no noise); on the design model the prediction equals
    the simulation, on an actual plant the deviation measures the mismatch. No limit is
    predicted (NaN).
    """
    from .ilc import Disturbances, run

    if problem.reference is None:
        raise SpecError(f"assessing {law.name} learning needs the task's reference in the LearningProblem",
                        path="task.reference")
    quiet = None if problem.disturbances is None else Disturbances(output=problem.disturbances.output,
                                                                   input=problem.disturbances.input)
    model = run(problem.loop, law, reference=problem.reference, trials=len(history.trials) - 1, disturbances=quiet)
    return _assessment(history, model.error_norm, float("nan"))


def _predict_dense(lifted, linear, inside0, count):
    """Error norms of ``u <- Q (u + A e)``, ``e = e_0 - H u`` with dense lifted matrices."""
    H = lifted.H
    A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(lifted.nu, lifted.ny))
    Q = np.eye(H.shape[1]) if linear.Q is None else linear.Q
    u = np.zeros(H.shape[1])
    norms = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(count):
            e = inside0 - H @ u
            norms.append(np.linalg.norm(e))
            u = Q @ (u + A @ e)
    try:
        _, e_star = fixed_point(H, A, linear.Q, inside0)
        limit = np.linalg.norm(e_star)
    except np.linalg.LinAlgError:
        limit = float("nan")
    return np.asarray(norms), limit


def _predict_parameterised(law, problem, lifted, inside0, count):
    """Error norms of the unconstrained parameter iteration, and of its fixed point."""
    iteration = parameter_iteration(law, problem)
    H, Psi_w = lifted.H, law.Psi[:lifted.samples]
    M, c = iteration.convergence.iteration_matrix, iteration.input_gain @ inside0
    theta = np.zeros(M.shape[0])
    norms = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(count):
            norms.append(np.linalg.norm(inside0 - H @ (Psi_w @ theta)))
            theta = M @ theta + c
    try:
        _, error_star = iteration.fixed_point(H, Psi_w, inside0)
        limit = np.linalg.norm(error_star)
    except np.linalg.LinAlgError:
        limit = float("nan")
    return np.asarray(norms), limit


def _predict_matrix_free(law, problem, lifted, e0, count):
    """Error norms the design model predicts, applying H by convolution and the law's own update.

    ``e_k = e_0 - H u_k`` on the window (``lifted.apply``), ``u_{k+1} = law.update(u_k, e_k)``:
    no dense matrix, so it works for long trials. The limit is not computed (NaN).
    """
    workspace = law.init(problem)
    d, n = lifted.delay, lifted.samples
    u = np.zeros((problem.samples, problem.nu))
    inside0 = e0[d:d + n]
    norms = []
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(count):
            window = inside0 - lifted.apply(u[:n])
            norms.append(np.linalg.norm(window))
            error = np.array(e0, dtype=float, copy=True)
            error[d:d + n] = window
            u = law.update(workspace, u, error)
    return np.asarray(norms), float("nan")