"""Checks of a validated spec across keys, which the schema cannot express.

Sample times of plant, feedback and actual plant; the pre-filter structure; the verification
studies against the task; robot specs (planar manipulator, robot task, PD feedback, robot laws).
Each problem is a :class:`~optilc.errors.SpecError` naming its key path.
"""

from __future__ import annotations

from optilc.errors import SpecError
from optilc.spec.document import DesignSpec
from optilc.spec.learning import ROBOT_LAWS
from optilc.spec.task import RobotTaskSpec

# ---------------------------------------------------------------------------------------------
# Semantic checks
# ---------------------------------------------------------------------------------------------


def _check_distinct_laws(laws) -> None:
    """Comparison schemes are keyed by law name: each law may appear once."""
    names = [law.law for _, law in laws]
    for index, name in enumerate(names[1:]):
        if name in names[:index + 1]:
            raise SpecError(f"expected each law once in learning and compare, got {name!r} twice",
                            path=f"compare[{index}].law")


def _check_semantics(spec: DesignSpec) -> None:
    """Checks across keys that the schema cannot express (each names its key path)."""
    if _check_robot(spec):
        return
    if spec.plant.dt is None:
        raise SpecError("expected the sample time of the loop in seconds (e.g. dt: 1.5), got none",
                        path="plant.dt")
    feedback_dt = getattr(spec.feedback, "dt", None)  # a pid section has no dt: it runs at the plant's
    if feedback_dt is not None and abs(feedback_dt - spec.dt) > 1e-12:
        raise SpecError(f"expected the plant's sample time {spec.dt:g} s or none, got {spec.feedback.dt:g}",
                        path="feedback.dt")
    actual = spec.verify.actual
    if actual is not None and actual.dt is not None and abs(actual.dt - spec.dt) > 1e-12:
        raise SpecError(f"expected the plant's sample time {spec.dt:g} s or none, got {actual.dt:g}",
                        path="verify.actual.dt")
    if spec.plant.kind == "ode" and spec.uncertainty is not None:
        raise SpecError("plant sets (uncertainty) are sets of LTI plants around an LTI design model; the plant is "
                        "kind ode: verify on a mismatched non-linear plant with verify.actual instead",
                        path="uncertainty")
    _check_prefilter(spec)
    if spec.verify.generalisation is not None and spec.learning.law != "parameterised":
        raise SpecError("a generalisation study applies learned parameters to other tasks: it needs "
                        f"learning.law: parameterised, got {spec.learning.law!r}", path="verify.generalisation")
    if spec.learning.law == "parameterised" and spec.learning.target.law == "lifted" \
            and spec.learning.target.structure is not None:
        raise SpecError("a parameterised law fits to a given lifted matrix A, not a synthesised one",
                        path="learning.target.structure")
    if spec.learning.law == "target" and spec.uncertainty is not None and spec.uncertainty.kind != "multiplicative":
        raise SpecError(f"the target law's bound (5.24) is for an output-multiplicative set: expected uncertainty "
                        f"kind multiplicative (sigma_m), got {spec.uncertainty.kind!r}", path="uncertainty.kind")
    if spec.verify.noise.runs > 0 and spec.learning.law == "parameterised":
        raise SpecError("the noise study's covariance prediction is for per-sample laws; the parameterised law's "
                        "is not implemented yet", path="verify.noise.runs")
    study = spec.verify.generalisation
    if study is not None and study.variables:
        unknown = sorted(set(study.variables) - set(spec.task.variables))
        if unknown:
            raise SpecError(f"expected variables declared in task.variables "
                            f"({', '.join(spec.task.variables) or 'none'}), got {', '.join(unknown)}",
                            path="verify.generalisation.variables")
    delay = getattr(spec.learning, "delay", None)
    if delay is not None and delay >= spec.task.samples:
        raise SpecError(f"expected a delay shorter than task.samples = {spec.task.samples}, got {delay}",
                        path="learning.delay")
    _check_verify_studies(spec)


def _check_verify_studies(spec: DesignSpec) -> None:
    """verify.delay_study / verify.identification against the task (issue 4, items 4-5)."""
    studies = spec.verify.delay_study
    if studies is not None:
        for index, assumed in enumerate(studies.delays):
            if assumed >= spec.task.samples:
                raise SpecError(f"expected a delay shorter than task.samples = {spec.task.samples}, got {assumed}",
                                path=f"verify.delay_study.delays[{index}]")
        law = spec.learning
        if studies.eta is None and not (law.law == "p_type" and isinstance(law.eta, float)):
            raise SpecError(f"expected a gain for the simulated trials: the law ({law.law}) has no scalar eta to "
                            "take", path="verify.delay_study.eta")
        if studies.spacing == "log" and studies.gain_range is not None and studies.gain_range[0] <= 0:
            raise SpecError(f"a log-spaced sweep needs 0 < low, got {studies.gain_range[0]:g}",
                            path="verify.delay_study.gain_range")
    identification = spec.verify.identification
    if identification is not None and identification.parameters >= spec.task.samples:
        raise SpecError(f"expected fewer Markov parameters than task.samples = {spec.task.samples}, got "
                        f"{identification.parameters}", path="verify.identification.parameters")


def _check_prefilter(spec: DesignSpec) -> None:
    """The pre-filter structure's cross-key rules (ILC-NOTES section 6)."""
    if spec.structure != "prefilter":
        if spec.prefilter is not None:
            raise SpecError("a prefilter section is used only in the pre-filter structure: expected structure: "
                            f"prefilter, got {spec.structure!r}", path="prefilter")
        return
    if spec.feedback is None:
        raise SpecError("the pre-filter structure learns the set-point of a feedback loop: it needs a feedback "
                        "controller K (the plant input is K applied to the loop error), got none", path="feedback")
    q = spec.prefilter
    if q is not None and q.alpha > 0 and q.beta == 0:
        raise SpecError(f"Q(s) = Ke (alpha s + 1) / (beta s + 1) with alpha = {q.alpha:g} and beta = 0 is improper "
                        "(a pure derivative); expected beta > 0", path="prefilter.beta")
    law = spec.learning.law
    target = getattr(spec.learning, "target", None)
    if law in ("previous_feedback", "constrained") or getattr(target, "law", None) == "previous_feedback":
        raise SpecError(f"the {law} law acts on the plant input (it uses u_fb or bounds u_ff + u_fb), but in the "
                        "pre-filter structure the learned signal is the set-point correction rho: use p_type, "
                        "q_filter, lifted, fir, norm_optimal or a synthesised gain", path="learning.law")


def _check_robot(spec: DesignSpec) -> bool:
    """Robot specs (planar_manipulator): robot task, PD feedback and robot laws only.

    Returns True for a robot spec (checked here), False for the others, which must not use
    the robot sections.
    """
    robot = spec.plant.kind == "planar_manipulator"
    laws = [("learning.law", spec.learning)] + [(f"compare[{i}].law", item) for i, item in enumerate(spec.compare or ())]
    if not robot:
        for path, law in laws:
            if law.law in ROBOT_LAWS:
                raise SpecError(f"the robot law {law.law!r} needs plant.kind: planar_manipulator, got "
                                f"{spec.plant.kind!r}", path=path)
        if spec.task.__class__ is RobotTaskSpec:
            raise SpecError("a robot motion (waypoints) needs plant.kind: planar_manipulator, got "
                            f"{spec.plant.kind!r}", path="task.waypoints")
        if spec.feedback is not None and spec.feedback.kind == "pd":
            raise SpecError(f"the robot PD feedback (kind pd) needs plant.kind: planar_manipulator, got "
                            f"{spec.plant.kind!r}", path="feedback.kind")
        arms = [("verify.actual", spec.verify.actual)] if spec.verify.actual is not None else []
        if spec.uncertainty is not None and spec.uncertainty.kind == "vertices":
            arms += [(f"uncertainty.plants[{i}]", item) for i, item in enumerate(spec.uncertainty.plants)]
        for path, model in arms:
            if model.kind == "planar_manipulator":
                raise SpecError(f"an arm (kind planar_manipulator) needs a planar_manipulator design plant, got "
                                f"{spec.plant.kind!r}", path=f"{path}.kind")
        if spec.learning.law == "newton" and spec.uncertainty is not None:
            raise SpecError("newton learning is certified locally on the design model only; plant sets "
                            "(uncertainty) need a linear law", path="uncertainty")
        _check_distinct_laws(laws)
        return False
    for path, law in laws:
        if law.law not in ROBOT_LAWS:
            raise SpecError(f"a planar_manipulator plant needs a robot law ({', '.join(ROBOT_LAWS)}), "
                            f"got {law.law!r}", path=path)
    _check_distinct_laws(laws)
    if spec.task.__class__ is not RobotTaskSpec:
        raise SpecError("a planar_manipulator plant needs a robot motion: expected task.waypoints, "
                        "task.move_times (and dwell_times, dt)", path="task.waypoints")
    if spec.feedback is None or spec.feedback.kind != "pd":
        found = "none" if spec.feedback is None else repr(spec.feedback.kind)
        raise SpecError(f"a planar_manipulator plant needs PD feedback: expected {{kind: pd, L: ..., a: ...}}, "
                        f"got {found}", path="feedback" if spec.feedback is None else "feedback.kind")
    n = len(spec.plant.masses)
    for key in ("lengths", "com", "inertia", "rotor_inertia", "friction"):
        values = getattr(spec.plant, key)
        if values is not None and len(values) != n:
            raise SpecError(f"expected {n} entries, one per link (plant.masses has {n}), got {len(values)}",
                            path=f"plant.{key}")
    for index, item in enumerate(spec.plant.friction or ()):
        if item.fbrk < item.fc:
            raise SpecError(f"expected a breakaway torque fbrk >= fc = {item.fc:g} N m, got {item.fbrk:g}",
                            path=f"plant.friction[{index}].fbrk")
    widths = {len(row) for row in spec.task.waypoints}
    if widths != {n}:
        raise SpecError(f"expected waypoints of {n} joint angles each (rad), got rows of {sorted(widths)}",
                        path="task.waypoints")
    for path, law in laws:
        theta0 = getattr(law, "theta0", None)
        if theta0 is not None and len(theta0) != 3 * n:
            raise SpecError(f"expected {3 * n} initial estimates (3 per joint), got {len(theta0)}",
                            path=path.replace(".law", ".theta0"))
        gamma = getattr(law, "gamma", None)
        if isinstance(gamma, tuple) and len(gamma) not in (1, 3, 3 * n):
            raise SpecError(f"expected 1, 3 or {3 * n} adaptation gains, got {len(gamma)}",
                            path=path.replace(".law", ".gamma"))
    if spec.structure != "feedforward" or spec.prefilter is not None:
        raise SpecError("a robot learns the feed-forward torque u_l (structure feedforward); the set-point "
                        "pre-filter structure is for LTI loops", path="structure" if spec.structure != "feedforward"
                        else "prefilter")
    _check_robot_plants(spec, n)
    _check_robot_studies(spec)
    return True


def _check_robot_plants(spec: DesignSpec, n: int) -> None:
    """verify.actual and the vertices of an uncertainty set of a robot design are arms of n links."""
    arms = [("verify.actual", spec.verify.actual)] if spec.verify.actual is not None else []
    uncertainty = spec.uncertainty
    if uncertainty is not None:
        if uncertainty.kind != "vertices":
            raise SpecError(f"the plant set of a planar_manipulator design is a list of arms: expected uncertainty "
                            f"kind vertices, got {uncertainty.kind!r}", path="uncertainty.kind")
        arms += [(f"uncertainty.plants[{i}]", item) for i, item in enumerate(uncertainty.plants)]
    for path, model in arms:
        if model.kind != "planar_manipulator":
            raise SpecError(f"expected an arm (kind planar_manipulator) like the design plant, got {model.kind!r}",
                            path=f"{path}.kind")
        if model.disturbance is not None:
            raise SpecError("the torque disturbance belongs to the task: give it once, in plant.disturbance",
                            path=f"{path}.disturbance")
        for key in ("masses", "lengths", "com", "inertia", "rotor_inertia", "friction"):
            values = getattr(model, key)
            if values is not None and len(values) != n:
                raise SpecError(f"expected {n} entries, one per link of the design arm, got {len(values)}",
                                path=f"{path}.{key}")
        for index, item in enumerate(model.friction or ()):
            if item.fbrk < item.fc:
                raise SpecError(f"expected a breakaway torque fbrk >= fc = {item.fc:g} N m, got {item.fbrk:g}",
                                path=f"{path}.friction[{index}].fbrk")


def _check_robot_studies(spec: DesignSpec) -> None:
    """The studies that need a linear law's lifted model are refused for the robot laws."""
    verify = spec.verify
    studies = [("verify.noise.runs", verify.noise.runs > 0), ("verify.delay_study", verify.delay_study is not None),
               ("verify.identification", verify.identification is not None),
               ("verify.generalisation", verify.generalisation is not None)]
    for path, used in studies:
        if used:
            raise SpecError("this study predicts with a linear law's lifted model, which the robot laws do not have "
                            "(their argument is the composite energy); measurement noise alone (verify.noise."
                            "output_std with runs: 0) is simulated", path=path)
