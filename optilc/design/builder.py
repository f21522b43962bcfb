"""From a validated spec to the objects of one design: loop, actual loop, law and task signals.

This is the composition step the CLI runs after :func:`optilc.spec.load`; ``optilc validate``
stops after it, so every check that needs the built plants (channel counts, CSV lengths,
expression values) happens here, with the key path of the offending entry.
"""

from __future__ import annotations

import numpy as np

import optilc.laws
from optilc.design import limits, plants, robot
from optilc.design.built import Design
from optilc.design.input_files import InputFiles
from optilc.design.limits import Budget
from optilc.design.signals import _read_csv_matrix, signal_array
from optilc.errors import SpecError
from optilc.laws import LearningLaw, LiftedMatrix, PType
from optilc.simulation.experiment import Disturbances
from optilc.simulation.loop import TwoDofLoop

__all__ = ["build", "build_law", "compared_laws", "law_of", "synthesise_law"]


def build(spec, *, variables: dict[str, float] | None = None, reference_scale: float = 1.0,
          allow_dirs=(), budget: Budget | None = None) -> Design:
    """Build plants, loop, law and signals of a validated :class:`~optilc.spec.DesignSpec`.

    Parameters
    ----------
    spec : DesignSpec
    variables : dict of str to float, optional
        Task-variable values replacing some of ``task.variables`` (generalisation studies).
    reference_scale : float
        Factor on the reference (generalisation studies; 1 for the design itself).
    allow_dirs : sequence of path-like
        Folders besides the spec's own that its CSV files may come from
        (:class:`~optilc.design.input_files.InputFiles`; the CLI's ``--allow-dir``).
    budget : Budget, optional
        Memory and time the design may plan to use (default: :meth:`Budget.of` this machine);
        a spec whose :func:`~optilc.design.limits.estimate` passes it is refused before anything
        is allocated (the CLI's ``--max-memory`` and ``--max-time``).

    Raises
    ------
    SpecError
        With the key path, for anything that only shows once the parts are built, and for a
        spec above the size limits.
    """
    limits.check(spec, budget)
    if spec.plant.kind == "planar_manipulator":
        if variables or reference_scale != 1.0:
            raise SpecError("generalisation studies are for parameterised laws, not robot designs",
                            path="verify.generalisation")
        return robot.build(spec, allow_dirs=allow_dirs)
    dt = spec.dt
    values = {**spec.task.variables, **(variables or {})}
    unknown = set(variables or {}) - set(spec.task.variables)
    if unknown:
        raise SpecError(f"expected variables declared in task.variables ({', '.join(spec.task.variables) or 'none'}), "
                        f"got {', '.join(sorted(unknown))}", path="verify.generalisation.variables")
    files = InputFiles.of(spec, allow_dirs)
    plant = plants.build(spec.plant, dt=dt, path="plant", default_domain="continuous", variables=values, files=files)
    feedback = (None if spec.feedback is None else
                plants.build(spec.feedback, dt=dt, path="feedback", default_domain="discrete", variables=values))
    actuator = None
    if spec.actuator is not None:
        from optilc.simulation.actuator import Actuator

        actuator = Actuator(lower=spec.actuator.lower, upper=spec.actuator.upper, rate=spec.actuator.rate)
    try:
        loop = TwoDofLoop(plant=plant, feedback=feedback, structure=spec.structure, actuator=actuator,
                          prefilter=_prefilter(spec))
    except SpecError:
        raise
    except ValueError as error:
        message = str(error)
        raise (SpecError(message) if message.startswith("actuator") else
               SpecError(message, path="feedback")) from None
    actual_loop = None
    if spec.verify.actual is not None:
        actual = plants.build(spec.verify.actual, dt=dt, path="verify.actual", default_domain="continuous",
                              variables=values, files=files)
        if (actual.nu, actual.ny) != (plant.nu, plant.ny):
            raise SpecError(f"expected a plant with {plant.nu} input(s) and {plant.ny} output(s) like "
                            f"the design model, got {actual.nu} and {actual.ny}", path="verify.actual")
        actual_loop = loop.with_plant(actual)
    samples = spec.task.samples
    t = dt * np.arange(samples)
    reference = reference_scale * signal_array(spec.task.reference, t=t, channels=plant.ny, path="task.reference",
                                               files=files)
    disturbance = spec.task.disturbance
    disturbances = Disturbances(
        output=None if disturbance.output is None else signal_array(
            disturbance.output, t=t, channels=plant.ny, path="task.disturbance.output", files=files),
        input=None if disturbance.input is None else signal_array(
            disturbance.input, t=t, channels=plant.nu, path="task.disturbance.input", files=files),
        noise_std=spec.verify.noise.output_std, seed=spec.verify.noise.seed,
        output_varying_std=spec.verify.noise.output_disturbance_std,
        input_varying_std=spec.verify.noise.input_disturbance_std,
        varying_pole=spec.verify.noise.disturbance_pole)
    from optilc.design.plant_sets import build_plant_set

    plant_set = build_plant_set(spec, loop, variables=values, files=files)
    law, synthesis = law_of(spec.learning, spec=spec, loop=loop, plant_set=plant_set, t=t, reference=reference, files=files,
                            variables=values, disturbances=disturbances)
    return Design(spec=spec, loop=loop, actual_loop=actual_loop, law=law, t=t, reference=reference,
                  disturbances=disturbances, plant_set=plant_set, synthesis=synthesis, files=files)


def law_of(learning, *, spec, loop: TwoDofLoop, plant_set, t: np.ndarray, reference: np.ndarray,
           files: InputFiles | None = None,
           variables: dict[str, float], disturbances: Disturbances | None = None, path: str = "learning"):
    """The law of one learning section, synthesised or built, checked on the design loop.

    Parameters
    ----------
    learning : LearningSpec
        ``spec.learning`` or one entry of ``spec.compare``.
    path : str
        Key path of the section (``"learning"`` or ``"compare[1]"``): errors are reported there.

    Returns
    -------
    (LearningLaw, result or None)
        The law and its synthesis result (None for laws that are given, not synthesised).
    """
    samples = t.size
    law_class = optilc.laws.law_class(learning.law)
    if law_class is not None and issubclass(law_class, optilc.laws.RobotLaw):
        return robot.checked_law(learning, arm_model=loop.plant.arm, path=path), None
    try:
        synthesis = None
        if _synthesised(learning):
            try:
                law, synthesis = synthesise_law(learning, loop=loop, plant_set=plant_set, samples=samples)
            except SpecError as error:
                if error.path:
                    raise
                raise SpecError(error.message, path="learning") from None
        else:
            law = build_law(learning, files=files or InputFiles.of(spec), t=t, dt=spec.dt, reference=reference,
                            variables=variables)
        _check_law(law, loop, samples, reference=reference, disturbances=disturbances)
    except SpecError as error:
        if path == "learning":
            raise
        if (error.path or "").startswith("learning"):
            raise SpecError(error.message, path=path + error.path[len("learning"):]) from None
        if error.path is None and error.message.startswith("learning."):  # the path is in the message
            raise SpecError(path + error.message[len("learning"):]) from None
        raise
    return law, synthesis


def compared_laws(built) -> list[tuple[str, object, LearningLaw, object]]:
    """``(path, section, law, synthesis)`` of every ``compare`` entry, built on the design loop.

    Errors carry the entry's path (``compare[i]...``); ``validate`` and the comparison study both
    build the compared laws here.
    """
    spec = built.spec
    out = []
    for index, learning in enumerate(spec.compare or ()):
        path = f"compare[{index}]"
        law, synthesis = law_of(learning, spec=spec, loop=built.loop, plant_set=built.plant_set, t=built.t,
                                reference=built.reference, variables=dict(getattr(spec.task, "variables", {})),
                                disturbances=built.disturbances, files=built.files, path=path)
        out.append((path, learning, law, synthesis))
    return out


def _prefilter(spec):
    """The spec's set-point pre-filter (None: the loop's default, or the feed-forward structure)."""
    if spec.prefilter is None:
        return None
    from optilc.models.prefilter import LeadLagPrefilter

    q = spec.prefilter
    return LeadLagPrefilter(alpha=q.alpha, beta=q.beta, gain=q.gain, method=q.method)


def _synthesised(learning) -> bool:
    """Laws whose gains come from a convex program (or a closed form) on the design model or set."""
    return (learning.law in ("robust_eta", "target", "fir", "model_inverse")
            or (learning.law == "lifted" and learning.structure is not None))


def synthesise_law(learning, *, loop: TwoDofLoop, plant_set, samples: int):
    """Synthesise the law a ``learning`` section asks for, on the design loop and the plant set.

    Returns
    -------
    (LearningLaw, result)
        The law and the synthesis result.
    """
    from optilc.simulation.problem import LearningProblem

    nominal = LearningProblem(loop=loop, samples=samples)
    if learning.law == "model_inverse":  # the inverse of the design map only (no delay key: it is the map's own)
        return _model_inverse(learning, nominal), None
    delay = nominal.relative_degree if learning.delay is None else learning.delay
    covered = [] if plant_set is None else [LearningProblem(loop=other, samples=samples) for other in plant_set.covered]
    problems = [nominal, *covered]
    law_name = learning.law
    if law_name == "robust_eta":
        from optilc.synthesis.robust import robust_eta

        vertices = [problem.lifted(delay).first_markov for problem in problems]
        result = robust_eta(vertices, objective=learning.objective)
        return PType(eta=np.asarray(result.eta), delay=learning.delay), result
    if law_name == "target":
        from optilc.synthesis.target_dynamics import design_target, eta_from_target

        hhat = nominal.lifted(delay).first_markov
        sigma_m = 0.0 if plant_set is None or plant_set.sigma_m is None else plant_set.sigma_m
        if learning.F is not None:
            F = np.asarray(learning.F, dtype=float) * (np.eye(hhat.shape[0]) if np.ndim(learning.F) == 0 else 1)
            result = eta_from_target(hhat, F, sigma_m=sigma_m)
        else:
            result = design_target(hhat, sigma_m=sigma_m, noise_weight=learning.design.noise_weight,
                                   structure=learning.design.structure)
        return PType(eta=np.asarray(result.eta), delay=learning.delay), result
    if law_name == "lifted":
        from optilc.laws import LiftedMatrix
        from optilc.synthesis.lifted import lifted_matrix

        lifted = [problem.lifted(delay) for problem in problems]
        result = lifted_matrix([item.H for item in lifted], structure=learning.structure,
                               bandwidth=learning.bandwidth, noise_weight=learning.noise_weight,
                               block=(loop.learned_channels, loop.ny))
        return LiftedMatrix(A=np.asarray(result.A), delay=learning.delay), result
    if law_name == "fir":
        from optilc.laws.fir import FirLaw
        from optilc.laws.q_filter import ZeroPhaseLowPass
        from optilc.synthesis.fir import fir_filter

        q = None if learning.q_filter is None else ZeroPhaseLowPass(cutoff=learning.q_filter.cutoff,
                                                                     order=learning.q_filter.order)
        result = fir_filter([problem.lifted(delay) for problem in problems], taps_before=learning.taps_before,
                            taps_after=learning.taps_after, frequencies=learning.frequencies, q_filter=q)
        return FirLaw(taps=np.asarray(result.taps), taps_before=result.taps_before, q=q, delay=learning.delay), result
    raise SpecError(f"unknown synthesised law {law_name!r}", path="learning.law")


def _model_inverse(learning, problem):
    """The model-inverse law of a ``learning: {law: model_inverse, ...}`` section, factored on the design loop."""
    from optilc.laws.model_inverse import QTransfer, model_inverse

    q = None
    if learning.q is not None:
        section = learning.q
        if section.cutoff is not None:
            q = QTransfer.butterworth(section.cutoff, 2 if section.order is None else section.order)
        else:
            q = QTransfer(num=section.num, den=(1.0,) if section.den is None else section.den)
    return model_inverse(problem, alpha=learning.alpha, inversion=learning.inversion, q=q, q_apply=learning.q_apply,
                         at=learning.at, zero_margin=learning.zero_margin)


def _check_law(law: LearningLaw, loop: TwoDofLoop, samples: int, *, reference: np.ndarray | None = None,
               disturbances: Disturbances | None = None) -> None:
    """Initialise the law once on the design loop, so ``validate`` catches what ``design`` would."""
    from optilc.errors import DimensionError
    from optilc.simulation.problem import LearningProblem

    problem = LearningProblem(loop=loop, samples=samples, reference=reference, disturbances=disturbances)
    if problem.relative_degree >= samples:
        raise SpecError(f"expected more samples than the loop's relative degree "
                        f"{problem.relative_degree}, got {samples}", path="task.samples")
    try:
        law.init(problem)
    except DimensionError as error:
        message = str(error)
        raise (SpecError(message) if message.startswith("learning.") else
               SpecError(message, path="learning")) from None


def build_law(learning, *, files: InputFiles, t: np.ndarray | None = None, dt: float | None = None,
              reference: np.ndarray | None = None, variables: dict[str, float] | None = None) -> LearningLaw:
    """The learning law a ``learning:`` section names.

    ``t``, ``dt``, ``reference`` (N, ny) and ``variables`` are the task the basis regressors of a
    parameterised law are built on (unused by the other laws).
    """
    if learning.law == "parameterised":
        return _parameterised_law(learning, files=files, t=t, dt=dt, reference=reference,
                                  variables=variables or {})
    if learning.law == "lifted":
        if isinstance(learning.A, tuple):
            A = np.asarray(learning.A, dtype=float)
        else:
            A = _read_csv_matrix(learning.A, files=files, path="learning.A")
        return LiftedMatrix(A=A, delay=learning.delay)
    cls = optilc.laws.law_class(learning.law)
    if cls is None:
        raise SpecError(f"unknown law {learning.law!r}", path="learning.law")
    return cls.from_spec(learning)


def _parameterised_law(learning, *, files, t, dt, reference, variables) -> LearningLaw:
    from optilc.laws.fit_bounds import FitBounds
    from optilc.laws.parameterised import Parameterised
    from optilc.models import basis

    target = build_law(learning.target, files=files)
    regressors = tuple(_regressor(entry, path=f"learning.basis[{i}]") for i, entry in enumerate(learning.basis))
    context = basis.BasisContext(t=t, dt=dt, reference=reference[:, 0], variables=dict(variables))
    columns = 0
    for index, regressor in enumerate(regressors):  # one by one, so an error names its entry
        try:
            columns += basis.basis_matrix([regressor], context).shape[1]
        except SpecError as error:
            raise SpecError(error.message, path=error.path or f"learning.basis[{index}]") from None
    bounds = None
    b = learning.bounds
    if b is not None and (b.theta is not None or b.u is not None or b.rate is not None):
        bounds = FitBounds(
            theta_lower=_bound(b.theta.lower if b.theta else None, columns),
            theta_upper=_bound(b.theta.upper if b.theta else None, columns),
            u_lower=None if b.u is None else _plain_bound(b.u.lower),
            u_upper=None if b.u is None else _plain_bound(b.u.upper),
            rate_max=b.rate, dt=dt)
        if not bounds.groups():
            bounds = None
    return Parameterised(target=target, regressors=regressors, context=context, bounds=bounds,
                         regularisation=learning.regularisation)


def _bound(value, size: int):
    if value is None:
        return None
    array = np.broadcast_to(np.asarray(value, dtype=float), (size,)) if np.ndim(value) == 0 else np.asarray(value)
    if array.shape != (size,):
        raise SpecError(f"expected one bound per basis column ({size}), got {array.size}",
                        path="learning.bounds.theta")
    return np.array(array, dtype=float)


def _plain_bound(value):
    return None if value is None else np.asarray(value, dtype=float)


#: Spec regressor kind -> (basis class name, spec field -> constructor keyword).
_REGRESSORS = {
    "constant": ("Constant", {}),
    "polynomial": ("Polynomial", {"degree": "degree", "include_constant": "include_constant"}),
    "exponential": ("Exponential", {"rate": "rate"}),
    "power_exponential": ("PowerExponential", {"power": "power", "rate": "rate"}),
    "gaussian": ("Gaussian", {"centres": "centres", "width": "width"}),
    "bspline": ("BSpline", {"knots": "knots", "degree": "degree"}),
    "fourier": ("Fourier", {"frequencies": "frequencies"}),
    "reference": ("Reference", {"derivative": "derivative"}),
    "expression": ("UserExpression", {"expression": "text"}),
    "filter": ("FilterRegressor", {"poles": "poles", "numerator_order": "numerator_order"}),
}


def _regressor(entry, *, path: str):
    from optilc.models import basis

    class_name, fields = _REGRESSORS[entry.kind]
    arguments = {keyword: getattr(entry, field) for field, keyword in fields.items()}
    try:
        if entry.kind == "filter":
            arguments["poles"] = tuple(complex(p.replace(" ", "")) if isinstance(p, str) else p
                                       for p in entry.poles)
        return getattr(basis, class_name)(**arguments, scale_by=entry.scale_by)
    except SpecError as error:
        raise SpecError(error.message, path=path) from None
    except ValueError as error:
        raise SpecError(str(error), path=path) from None

