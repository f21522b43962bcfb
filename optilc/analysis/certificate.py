"""The certificate of a learning law: what is proven about its trial iteration, and against which plants."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.blas_threads import blas_threads
from optilc.analysis.gain_ranges import GainRanges, scalar_gain_ranges
from optilc.analysis.lifted_iteration import (
    Convergence,
    EtaRange,
    _law_convergence,
    condition_number,
    convergence,
    deadbeat_gain,
    expand_gain,
    long_trial_convergence,
    transient_peak,
)
from optilc.errors import NumericalFailure, SpecError
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import LiftedSystem, is_long

__all__ = ['Certificate', 'ParameterIteration', 'certify', 'parameter_iteration']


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
        Scalar gains ``A = eta I`` with ``rho < 1`` / ``||.||_2 < 1``; computed only for a
        law with a scalar gain eta on a square model (:mod:`optilc.analysis.gain_ranges`),
        None when not computed.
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
    eta_range_not_computed : str or None
        Why an eta range that is None was not computed (None when both were).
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
    eta_range_not_computed: str | None = None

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
        Plants the certificate must also cover (``optilc.design.plant_sets``). The law is fixed (it
        was designed on the design model or the set); its iteration is recomputed on every
        covered plant, and the certificate's spectral radius and largest singular value are
        the worst over the design model and those plants.

    Returns
    -------
    Certificate

    Notes
    -----
    The dense algebra (eigenvalues, SVDs, transient peak, eta ranges) runs with one BLAS
    thread for lifted matrices up to :data:`optilc.analysis.blas_threads.SINGLE_THREAD_LIMIT`
    (:func:`optilc.analysis.blas_threads.blas_threads`); the eta ranges are computed only for
    a law with a scalar gain (:mod:`optilc.analysis.gain_ranges`).
    """
    with blas_threads(problem.samples * max(problem.ny, problem.nu)):
        return _finite(_certify(law, problem, plant_set))


def _finite(certificate: Certificate) -> Certificate:
    """Refuse a certificate whose numbers are not finite (NaN stands for "not computed", never inf).

    The transient peak may be inf: max_k ||M^k|| of a diverging iteration (a certificate that
    proves nothing, reported as such while the trials show what happens).
    """
    convergence = certificate.convergence
    bad = [name for name, value in (("spectral radius", convergence.spectral_radius),
                                    ("largest singular value", convergence.max_singular_value)) if np.isinf(value)]
    if convergence.eigenvalues is not None and not np.all(np.isfinite(convergence.eigenvalues)):
        bad.append("eigenvalues")
    if bad:
        raise NumericalFailure(f"the {certificate.law} certificate's {' and '.join(bad)} "
                               f"{'is' if len(bad) == 1 else 'are'} not finite: the lifted model is beyond float64 "
                               "(an unstable or badly scaled loop); nothing is certified")
    return certificate


def _steepest_certificate(law, problem, plant_set) -> Certificate:
    """Steepest-descent gradient ILC: the monotone-decrease argument, no iteration matrix.

    The step ``beta_k = ||G'e_k||^2 / ||G G'e_k||^2`` minimises the predicted next error norm
    ``||e_k - beta G G'e_k||`` over beta on the design model, and beta = 0 is a candidate, so
    ``||e_{k+1}|| <= ||e_k||`` on the model every trial (strictly while ``G'e_k != 0``). The
    iteration is not a fixed linear map: rho and ||M||_2 are not computed (NaN).
    """
    if plant_set is not None:
        raise SpecError("steepest-descent gradient ILC is certified on the design model only (its step is chosen on "
                        "it every trial); plant sets need a fixed step", path="uncertainty")
    workspace = law._workspace(problem, law.delay)
    lifted = problem.lifted(workspace.delay)
    result = Convergence(iteration_matrix=None, eigenvalues=np.zeros(0, dtype=complex), spectral_radius=float("nan"),
                         max_singular_value=float("nan"), transient_peak=float("nan"), domain="error",
                         method="monotone argument")
    statement = ("Steepest-descent gradient ILC is not a fixed linear iteration, so no spectral radius or singular value "
                 "is computed. Its step beta_k = ||G'e||^2 / ||G G'e||^2 minimises the predicted next error 2-norm on "
                 "the design model, so on the design model the error 2-norm never increases from trial to trial "
                 "(strictly while G'e != 0). No plant-model mismatch is covered by this argument.")
    return _single_plant_certificate(law, lifted, result, statement, eta_ranges=scalar_gain_ranges(law, lifted),
                                     deadbeat=None, condition=float("nan"))


def _certify(law, problem, plant_set) -> Certificate:
    if getattr(law, "energy_certificate", False):
        return _energy_certificate(law, problem, plant_set)
    if getattr(law, "name", "") == "gradient" and getattr(law, "step", "fixed") == "steepest":
        return _steepest_certificate(law, problem, plant_set)
    if getattr(law, "nonlinear", False):
        if plant_set is not None:
            raise SpecError(f"{law.name} learning is certified locally on the design model only; plant sets "
                            "(uncertainty) need a linear law", path="uncertainty")
        return _linearisation_caveats(_newton_certificate(law, problem), problem.loop)
    nominal = _linearisation_caveats(_certify_one(law, problem), problem.loop)
    if plant_set is None:
        return nominal
    return _certify_set(law, problem, nominal, plant_set)


def _energy_certificate(law, problem, plant_set) -> Certificate:
    """A robot law's certificate: the composite-energy argument and its assumptions, no lifted numbers.

    Nothing is computed from a lifted model (there is none for the arm under PD feedback):
    the spectral radius, the largest singular value and the Markov block are NaN ("not
    computed"). The argument holds for the arm the controller models; plants of a set are
    verified by trials, not covered (``robust`` is False).
    """
    n = problem.ny
    result = Convergence(iteration_matrix=None, eigenvalues=np.array([], dtype=complex), spectral_radius=float("nan"),
                         max_singular_value=float("nan"), transient_peak=float("nan"), domain="energy",
                         method="composite energy" if law.argument else "none")
    if law.argument:
        statement = (f"{law.name}: the composite energy V^j of the trials is non-increasing under these assumptions: "
                     + "; ".join(law.assumptions) + ". No lifted model: the spectral radius and the singular "
                     "values are not computed; the trials check V^j.")
    else:
        statement = (f"{law.name}: no convergence certificate (" + "; ".join(law.assumptions) + "); the trials show "
                     "what happens.")
    if plant_set is not None:
        statement += (f" The {len(plant_set.drawn)} arms of the uncertainty set are verified by trials, not covered: "
                      "the argument assumes the controller's M, C and G are the arm's own.")
    return Certificate(law=law.name, convergence=result, delay=0, relative_degree=0, window=problem.samples,
                       first_markov=np.full((n, n), np.nan), eta_range_asymptotic=None, eta_range_monotone=None,
                       deadbeat_gain=None, condition_number=float("nan"),
                       robust=None if plant_set is None else False, plants=1, statement=statement,
                       eta_range_not_computed=f"{law.name} is a robot law with no lifted model and no scalar gain "
                                              "eta to range")


def _newton_certificate(law, problem) -> Certificate:
    """Newton ILC's local certificate (:func:`optilc.analysis.newton.newton_certificate`) as a Certificate.

    The iteration is the linearised error iteration at trial 0, ``M = I - beta J J^{-1}``
    (``(1 - beta) I`` on the design model for Newton with the structural delay, whose
    eigenvalues are then known exactly); the lifted fields (first Markov block, condition
    number) are those of the trial Jacobian, not of a lifted LTI model.
    """
    from optilc.analysis.newton import newton_certificate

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
    return _single_plant_certificate(law, lifted, result, local.statement, eta_ranges=scalar_gain_ranges(law, lifted),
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

    from optilc.simulation.problem import LearningProblem

    if nominal.parameter_iteration is not None:
        raise SpecError("uncertainty sets are not supported with the parameterised law yet (its parameter "
                        "iteration is certified on the design model only)", path="uncertainty")
    rows = [("design model", nominal.spectral_radius, nominal.max_singular_value)]
    # The law's matrices are those of the design model (built once); each plant's lifted H changes.
    operator = nominal.convergence.method in ("Lanczos (FFT products)", "dense (operator columns)")
    frequency_only = nominal.convergence.method == "frequency condition"
    linear = None if frequency_only or operator else law.linear_model(problem)
    peaks = _frequency_peaks(law, problem, covered=plant_set.covered) if operator or frequency_only else {}
    estimated = bool(getattr(nominal.convergence, "norm_is_estimate", False))
    for index, loop in enumerate(plant_set.covered):
        lifted = LearningProblem(loop=loop, samples=problem.samples).lifted(nominal.delay)
        if operator:
            from optilc.analysis.operator_certificate import operator_convergence

            result = operator_convergence(law, problem, plant=lifted,
                                          frequency_bound=peaks.get(f"covered plant {index + 1}", float("nan")))
        elif frequency_only:  # the infinite-trial condition only: rho and ||M||_2 of the window stay not computed
            value = peaks[f"covered plant {index + 1}"]
            result = replace(nominal.convergence, frequency_bound=value)
        else:
            result = _law_convergence(law, linear, lifted)
        estimated = estimated or bool(getattr(result, "norm_is_estimate", False))
        rows.append((f"plant {index + 1}: {loop.plant.description}", result.spectral_radius,
                     result.max_singular_value))
    rhos = [r[1] for r in rows]
    rho = float("nan") if any(np.isnan(rhos)) else max(rhos)  # NaN: not computed on some plant
    sigma = max(r[2] for r in rows)
    bounds = [value for value in peaks.values() if np.isfinite(value)]
    worst = replace(nominal.convergence, spectral_radius=rho, max_singular_value=sigma,
                    frequency_bound=max(bounds) if bounds else nominal.convergence.frequency_bound,
                    norm_is_estimate=estimated)
    kind = "covering the whole set" if plant_set.proof else "a sampled set: not a proof for every plant in it"
    proven_sigma = sigma < 1 and not estimated  # a Lanczos estimate alone bounds nothing
    convergent = bool(rho < 1) if np.isfinite(rho) else bool(proven_sigma)  # rho <= ||M||_2
    statement = (f"Over the plant set ({plant_set.description}; {kind}) and the design model, {len(rows)} plants: "
                 + (f"worst spectral radius {rho:.4g}" if np.isfinite(rho) else
                    "spectral radius not computed on every plant (rho <= ||M||_2)")
                 + f", worst largest singular value {sigma:.4g}: "
                 + ("asymptotic convergence on every covered plant" if convergent else
                    "NOT convergent on every covered plant")
                 + ("; monotone decrease of the 2-norm on every covered plant." if proven_sigma else
                    "; monotone decrease not proven on every covered plant.")
                 + " On the design model alone: " + nominal.statement.replace(
                     " No plant-model mismatch is covered by this certificate.", ""))
    return replace(nominal, convergence=worst, robust=convergent, plants=len(rows), per_plant=tuple(rows),
                   set_description=plant_set.description, nominal=nominal.convergence, statement=statement)


def _single_plant_certificate(law, lifted: LiftedSystem, result: Convergence, statement: str, *,
                              eta_ranges: GainRanges, deadbeat, condition: float, **extra) -> Certificate:
    """A design-model-only Certificate; the fields derived from ``lifted`` are filled here."""
    return Certificate(
        law=law.name, convergence=result, delay=lifted.delay, relative_degree=lifted.relative_degree,
        window=lifted.samples, first_markov=lifted.first_markov, eta_range_asymptotic=eta_ranges.asymptotic,
        eta_range_monotone=eta_ranges.monotone, deadbeat_gain=deadbeat, condition_number=condition, robust=None,
        plants=1, statement=statement, eta_range_not_computed=eta_ranges.not_computed, **extra)


def _frequency_peaks(law, problem, covered=()) -> dict:
    """Model label -> ``max_w sigma_max(M(w))`` of the law's symbol (empty when it has none)."""
    from optilc.analysis.frequency_view import frequency_view

    view = frequency_view(law, problem, covered=covered)
    return view.peak if view.computed else {}


def _operator_certificate(law, problem, lifted: LiftedSystem) -> Certificate:
    """A long window's certificate from the iteration operator: Lanczos ||M||_2, exact or extreme eigenvalues,
    and the frequency bound beside them (:mod:`optilc.analysis.operator_certificate`)."""
    from optilc.analysis.operator_certificate import operator_convergence

    bound = _frequency_peaks(law, problem).get("design model", float("nan"))
    result = operator_convergence(law, problem, frequency_bound=bound)
    try:
        deadbeat = deadbeat_gain(lifted) if law.name == "p_type" else None
    except SpecError:
        deadbeat = None
    statement = _operator_statement(law, result, lifted)
    return _single_plant_certificate(law, lifted, result, statement, eta_ranges=scalar_gain_ranges(law, lifted),
                                     deadbeat=deadbeat, condition=float("nan"))


def _operator_statement(law, result: Convergence, lifted: LiftedSystem) -> str:
    matrix = "I - H A" if result.domain == "error" else "Q (I - A H)"
    signal = "error" if result.domain == "error" else "feed-forward input"
    sigma, rho = result.max_singular_value, result.spectral_radius
    parts = [f"Long trial ({lifted.samples}-sample window, beyond the dense limit of {lifted_model.DENSE_LIMIT}; no "
             f"lifted matrix formed): on the design model (assumed delay {lifted.delay}, relative degree "
             f"{lifted.relative_degree}) the iteration matrix {matrix} has ||M||_2 = {sigma:.4g} ({result.method}, "
             f"relative tolerance {result.norm_tolerance:.1g}, {result.products} products)"]
    bound = result.spectral_radius_is_bound or not np.isfinite(rho)
    if bound:
        parts[0] += f"; the eigenvalues are {result.eigenvalue_method}."
    else:
        parts[0] += f" and spectral radius {rho:.4g} (eigenvalues: {result.eigenvalue_method})."
    if rho < 1:
        parts.append(f"The {signal} converges asymptotically" + (" (rho <= ||M||_2 < 1)." if bound else " (rho < 1)."))
    else:
        parts.append("Asymptotic convergence is not proven (rho not computed, and no proven bound below 1)." if bound else
                     f"The {signal} does NOT converge asymptotically (rho >= 1).")
    if result.monotone:
        parts.append(f"Its 2-norm decreases monotonically, at least by the factor {sigma:.4g} per trial.")
    elif result.norm_is_estimate:
        parts.append(f"Monotone decrease of the 2-norm is not proven: the Lanczos value {sigma:.4g} approaches ||M||_2 "
                     "from below and no bound is known for this operator.")
    else:
        parts.append("Monotone decrease of the 2-norm is not proven (||M||_2 >= 1).")
    if np.isfinite(result.frequency_bound):
        kind = ("an upper bound of ||M||_2 on every window (M is the Toeplitz section of its symbol; sampled on the "
                "grid)" if result.frequency_bounds_norm else
                "the rate of the infinite-length trial, not a bound on this window's ||M||_2 (M differs from the "
                "Toeplitz section of its symbol near the trial's ends)")
        parts.append(f"Frequency certificate max_w sigma_max(M(e^jw)) = {result.frequency_bound:.4g}: {kind}.")
    if law.name in ("norm_optimal", "constrained"):
        weights = law.unconstrained if law.name == "constrained" else law
        s, r = float(weights.s), float(weights.r)
        parts.append(f"On every window the norm-optimal iteration is symmetric with eigenvalues s / (qe sigma_i^2 + s + r) "
                     f"(sigma_i those of H), so rho = ||M||_2 <= s / (s + r) = {s / (s + r):.4g}"
                     + (" and the error 2-norm never increases on the design model" if r == 0 else "")
                     + "; the products with M are Riccati solves of the state-space model.")
    if result.domain == "input":
        parts.append("With a Q-filter the error converges to a non-zero limit (the fixed point).")
    if law.name == "constrained":
        parts.append("It is the certificate of the unconstrained update with the same weights: the bounds of the "
                     "constrained QP are not covered.")
    parts.append("No plant-model mismatch is covered by this certificate.")
    return " ".join(parts)


def _frequency_condition_certificate(law, problem, lifted: LiftedSystem) -> Certificate:
    """A long window of a law with a symbol but no iteration operator here (model_inverse): the frequency condition."""
    from optilc.analysis.frequency_view import frequency_view

    view = frequency_view(law, problem)
    if not view.computed:
        raise SpecError(f"{law.name} learning on a {lifted.samples}-sample window: the dense certificate is limited to "
                        f"{lifted_model.DENSE_LIMIT} samples x channels and the frequency condition was not computed "
                        f"({view.reason})", path="task.samples")
    bound = view.peak["design model"]
    nan = float("nan")  # the infinite-trial condition proves nothing about this window's rho or ||M||_2
    result = Convergence(iteration_matrix=None, eigenvalues=np.zeros(0, dtype=complex), spectral_radius=nan,
                         max_singular_value=nan, transient_peak=nan, domain=view.domain, method="frequency condition",
                         frequency_bound=bound, frequency_bounds_norm=False)
    statement = (f"Long trial ({lifted.samples}-sample window, beyond the dense limit of {lifted_model.DENSE_LIMIT}): "
                 f"the {law.name} law's frequency condition max_w {view.quantity} on the design model is {bound:.4g}"
                 + (" < 1" if bound < 1 else " >= 1")
                 + ", computed from its symbols. This is the condition of the infinite-length trial, not a finite-N "
                   "proof: the spectral radius and ||M||_2 of this window are not computed (no lifted eigenvalues or "
                   "singular values; the finite trial of a model-inverse law can keep rho = 1, its docstring). No "
                   "plant-model mismatch is covered by this certificate.")
    return _single_plant_certificate(law, lifted, result, statement, eta_ranges=scalar_gain_ranges(law, lifted),
                                     deadbeat=None, condition=float("nan"))


def _operator_law(law) -> bool:
    """A law whose long-trial certificate is computed from its iteration operator (no lifted matrix)."""
    from optilc.analysis.operator_certificate import OPERATOR_LAWS

    return getattr(law, "name", "") in OPERATOR_LAWS and getattr(law, "step", "fixed") == "fixed"


def _certify_one(law, problem) -> Certificate:
    if _operator_law(law):
        lifted = problem.lifted(problem.relative_degree if law.delay is None else law.delay)
        if is_long(lifted):
            return _operator_certificate(law, problem, lifted)
    elif hasattr(law, "frequency_response") and not getattr(law, "nonlinear", False):
        lifted = problem.lifted(law.init(problem).delay)
        if is_long(lifted):
            return _frequency_condition_certificate(law, problem, lifted)
    linear = law.linear_model(problem)
    lifted = linear.lifted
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
                                     eta_ranges=scalar_gain_ranges(law, lifted),
                                     deadbeat=deadbeat, condition=condition_number(lifted))


def _parameterised_certificate(law, problem, linear, deadbeat) -> Certificate:
    lifted = linear.lifted
    if is_long(lifted):
        raise SpecError(f"the parameterised law's certificate uses the dense lifted model, limited to "
                        f"{lifted_model.DENSE_LIMIT} samples x channels; got a {lifted.samples}-sample window",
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
                                     eta_ranges=scalar_gain_ranges(law, lifted),
                                     deadbeat=deadbeat, condition=condition_number(lifted),
                                     parameter_iteration=iteration)


def _long_certificate(law, linear, deadbeat) -> Certificate:
    lifted = linear.lifted
    if linear.Q is not None or np.ndim(linear.A) == 2 and np.shape(linear.A) != (lifted.nu, lifted.ny):
        raise SpecError(
            f"{law.name} learning on a {lifted.samples}-sample window needs the dense lifted "
            f"certificate, limited to {lifted_model.DENSE_LIMIT} samples x channels; long-trial certificates "
            "(the iteration operator by FFT products) exist for p_type, previous_feedback, q_filter, fir, gradient "
            "(fixed step), norm_optimal and constrained: shorten the task or use one of them",
            path="task.samples")
    result = long_trial_convergence(lifted, linear.A)
    return _single_plant_certificate(law, lifted, result, _statement(result, lifted),
                                     eta_ranges=scalar_gain_ranges(law, lifted), deadbeat=deadbeat,
                                     condition=float("nan"))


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
