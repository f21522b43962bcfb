"""The report as plain data: ``ReportModel`` (HTML context + summary.json) built from results.

The report draws from the History, the Certificate and the Assessment (never from a controller
object); figures are rendered here to inline SVG so the model holds only text and numbers.
"""


from __future__ import annotations

import datetime as _datetime
import math
from dataclasses import dataclass
from importlib import metadata

import numpy as np

from optilc._version import __version__
from optilc.report.certificate_section import certificate_section
from optilc.report.design_sections import (
    _active_constraints,
    _design_section,
    _drawn_section,
    _drawn_summary,
    _noise_section,
    _parameterised_section,
    _plant_set_section,
    _prefilter_section,
    _synthesis_section,
    _synthesis_summary,
    _verification_section,
)
from optilc.report.sections import section as _section

__all__ = ["ReportModel", "build", "library_versions"]

#: Libraries whose versions the report header records.
LIBRARIES = ("numpy", "scipy", "control", "casadi", "cvxpy", "osqp", "clarabel", "matplotlib",
             "pyyaml", "pydantic", "jinja2")


@dataclass(frozen=True)
class ReportModel:
    """What the renderer writes: the HTML context and the summary.json object."""

    context: dict
    summary: dict


def library_versions() -> dict[str, str]:
    """Installed versions of the libraries optilc uses (without importing them)."""
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


@dataclass(frozen=True)
class Verification:
    """One verification run for the report: a label, its History and Assessment."""

    label: str
    history: object
    assessment: object


def build(design, certificate, runs: list[Verification], *, date: str | None = None,
          generalisation: tuple = (), drawn: tuple = (), noise=None, delay_study=None,
          identification=None, schemes=None, gain_bounds=None, trajectory_iterations=None,
          robot=None, review=None, frequency=None, measured: dict | None = None) -> ReportModel:
    """Assemble the report of one design.

    Parameters
    ----------
    design : optilc.design.Design
    certificate : optilc.analysis.Certificate
    runs : list of Verification
        The run on the design model first, then the run on the actual plant, if any.
    date : str, optional
        ISO timestamp for the header (default now, UTC).
    generalisation : tuple of GeneralisationResult
        The learned feed-forward applied to other tasks (parameterised laws).
    drawn : tuple of History
        Trials on plants drawn from the uncertainty set (seeded).
    noise : NoiseStudy, MonteCarloStudy or None
        Monte Carlo batch against the predicted stationary covariance (a MonteCarloStudy of
        :mod:`optilc.studies.monte_carlo` also covers trial-varying disturbances and variance profiles).
    delay_study : DelayStudy or None
        Gain sweeps per assumed delay (:mod:`optilc.studies.delay`).
    identification : IdentificationStudy or None
        Delay and Markov estimate from one excited trial (:mod:`optilc.studies.identification`).
    schemes : tuple of Scheme or None
        Comparison mode (``compare:``): every law's certificate and trials, primary first
        (:mod:`optilc.studies.comparison`); summary.json gets ``schemes`` keyed by law name.
    gain_bounds : GainBounds or None
        Instantaneous-gain bounds along the design-model trials of a non-linear loop
        (:func:`optilc.analysis.nonlinear_gains.gain_bounds`).
    robot : RobotStudy or None
        A robot design's trial energies and step-halving check (:mod:`optilc.studies.robot`): adds
        the robot sections and, in summary.json, the energy and joint-error series of every law
        and the keys ``arm``, ``task`` and ``integration``.
    trajectory_iterations : TrajectoryIterations or None
        The linear law's iteration linearised along those trials
        (:func:`optilc.analysis.along_trials.trajectory_iterations`).
    frequency : FrequencyView or None
        ``|Q (1 - L P)|`` of a SISO LTI law on the design model and the drawn plants
        (:func:`optilc.analysis.frequency_view`): a figure in the certificate section and
        ``design.certificate.frequency_view`` in summary.json (None: not computed).
    review : Review or None
        The design review (:func:`optilc.studies.review_design`): the verdict box at the top, the
        findings section, and ``review`` in summary.json. None: the page says the design was not
        reviewed and summary.json's ``review`` is null.
    measured : dict or None
        A report of trials measured on a machine (``optilc report LAW_DIR``): ``label`` (the run of
        ``runs`` that holds them), ``source`` (the trial log) and ``trials``; the title, the
        headline and summary.json's ``measured`` say so. None: a design report.
    """
    spec = design.spec
    date = date or _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")
    versions = library_versions()
    summary = _summary(design, certificate, runs, date=date, versions=versions)
    from optilc.report import figures

    sections = [
        _design_section(design, actual=None if measured is None else
                        f"the machine: {measured['trials']} measured trials ({measured['source']})"),
        certificate_section(design, certificate, figures, frequency=frequency),
        *[_verification_section(design, certificate, run, figures, index) for index, run in enumerate(runs)],
    ]
    summary["design"]["structure"] = design.loop.structure
    summary["design"]["certificate"]["frequency_view"] = plain(None if frequency is None else frequency.summary())
    if design.loop.structure == "prefilter":
        prefilter = _prefilter_summary(design)
        summary["design"]["prefilter"] = plain(prefilter)
        sections.insert(1, _prefilter_section(design, prefilter, runs[0].history, figures))
    if design.synthesis is not None:
        summary["design"]["synthesis"] = plain(_synthesis_summary(design.synthesis))
        sections.insert(2, _synthesis_section(design.synthesis))
    if certificate.per_plant:
        summary["design"]["certificate"]["per_plant"] = plain(
            [{"plant": label, "spectral_radius": rho, "max_singular_value": sigma}
             for label, rho, sigma in certificate.per_plant])
        summary["design"]["certificate"]["set"] = certificate.set_description
        sections.insert(2, _plant_set_section(certificate, figures))
    from optilc.report import study_sections

    if delay_study is not None:
        summary["verification"]["delay_study"] = plain(study_sections.delay_study_summary(delay_study))
        sections.append(study_sections.delay_study_section(delay_study, figures))
    if identification is not None:
        summary["verification"]["identification"] = plain(study_sections.identification_summary(identification))
        sections.append(study_sections.identification_section(identification, figures))
    if noise is not None and hasattr(noise, "prediction"):
        summary["verification"]["noise"] = plain(study_sections.monte_carlo_summary(noise))
        sections.append(study_sections.monte_carlo_section(
            noise, figures, spec, linearised=design.loop.nonlinear_plant))
    elif noise is not None:
        summary["verification"]["noise"] = plain({
            "runs": noise.runs, "measured_rms_mean": noise.measured_rms_mean, "measured_rms_low": noise.measured_rms_low,
            "measured_rms_high": noise.measured_rms_high, "predicted_rms": noise.predicted_rms,
            "noise_free_rms": noise.noise_free_rms, "amplification": noise.amplification})
        sections.append(_noise_section(noise, figures))
    if gain_bounds is not None:
        from optilc.report.nonlinear_section import gain_bounds_section, gain_bounds_summary

        summary["design"]["gain_bounds"] = plain(gain_bounds_summary(gain_bounds, design.law))
        sections.insert(2, gain_bounds_section(gain_bounds, design.law, figures, _section,
                                               along=trajectory_iterations))
    if trajectory_iterations is not None:
        summary["design"]["trajectory_iterations"] = plain({
            "trials": list(trajectory_iterations.trials),
            "spectral_radius": trajectory_iterations.spectral_radius,
            "max_singular_value": trajectory_iterations.max_singular_value,
            "statement": trajectory_iterations.statement})
    if schemes:
        from optilc.report.comparison_section import comparison_section, schemes_summary

        summary["schemes"] = plain(schemes_summary(schemes))
        sections.append(comparison_section(schemes, figures, _section))
    if drawn:
        summary["verification"]["set"] = plain(_drawn_summary(drawn))
        sections.append(_drawn_section(drawn, certificate, figures))
    if certificate.parameter_iteration is not None:
        parameterised = _parameterised_summary(design, certificate, runs[0], generalisation)
        summary["design"]["parameterised"] = plain(parameterised["design"])
        summary["verification"].update(plain(parameterised["verification"]))
        sections.insert(2, _parameterised_section(design, certificate, runs[0], generalisation, parameterised))
    nominal = runs[0].history
    if robot is not None:
        _add_robot(summary, sections, design, runs[0].history, schemes, robot, figures)
        energy = robot.energies[design.law.name]
        argument = ("composite-energy argument" if design.law.argument else "no convergence certificate")
        summary_line = (f"{certificate.law} learning on the {design.loop.plant.arm.n}-link arm ({argument}; "
                        f"V^j {'non-increasing' if energy.non_increasing else 'NOT non-increasing'} over the trials): "
                        f"over {len(nominal.trials) - 1} simulated trials the joint error 2-norm went from "
                        f"{nominal.error_norm[0]:.4g} to {nominal.error_norm[-1]:.4g} rad.")
    else:
        summary_line = _summary_line(certificate, nominal, review)
    title = f"optilc design report: {spec.name}"
    if measured is not None:
        summary["measured"] = plain(measured)
        title = f"optilc report of measured trials: {spec.name}"
        summary_line += " " + _measured_line(runs, measured)
    from optilc.report.review_section import review_headline, review_section

    summary["review"] = None if review is None else plain(review.summary())
    if review is not None:
        sections.insert(0, review_section(review))
    context = {
        "timings": _timings(design, robot),
        "title": title,
        "review": None if review is None else review_headline(review),
        "header": {"optilc_version": __version__, "date": date, "spec_name": spec.name,
                   "spec_sha256": spec.sha256, "spec_path": spec.source_path, "libraries": versions,
                   "spec_text": spec.source_text or "not recorded (the spec was built in Python, not read from YAML)"},
        "summary_line": summary_line,
        "sections": sections,
    }
    return ReportModel(context=context, summary=summary)


def _measured_line(runs, measured: dict) -> str:
    """The machine's trials in the headline: how many, from where to where, and whether they stalled."""
    history = next(run.history for run in runs if run.label == measured["label"])
    norms = np.asarray(history.error_norm, dtype=float)
    line = (f"On the machine, in {len(norms)} measured trials the error 2-norm went from {norms[0]:.4g} (trial 0) to "
            f"{norms[-1]:.4g} (trial {len(norms) - 1})")
    from optilc.studies import Thresholds
    from optilc.studies.review_signals import stall_point

    at = stall_point(norms, Thresholds().stall_ratio)
    if at is not None and norms[0] > 0:
        line += f", no longer falling from trial {at} at {norms[-1] / norms[0]:.3g} of trial 0"
    return line + "."


def _timings(design, robot) -> list:
    """``[[what, duration text]]``: the only numbers of the page that change from run to run (with the date)."""
    rows = []
    solve_time = getattr(design.synthesis, "solve_time", None)
    if solve_time is not None:
        rows.append(["synthesis solver", f"{solve_time:.3g} s"])
    if robot is not None:
        rows.append(["mean time per trial of the primary law", f"{robot.trial_seconds:.3g} s"])
        compilation = getattr(robot, "compilation", None)
        if compilation is not None and compilation.native:
            how = "compiled in this run" if compilation.origin == "compiled" else "loaded from the cache"
            rows.append([f"native trial function ({how})", f"{compilation.seconds:.3g} s"])
    return rows


def _summary_line(certificate, history, review) -> str:
    """The headline under the verdict: what is proven on which model, and what the trials did."""
    nominal = certificate.nominal or certificate.convergence
    proof = ("asymptotic convergence proven" if nominal.asymptotic else
             "NOT convergent" if np.isfinite(nominal.spectral_radius) else "convergence not proven")
    radius = f"{nominal.spectral_radius:.4g}" if np.isfinite(nominal.spectral_radius) else "not computed"
    parts = [f"{certificate.law} learning: on the design model spectral radius {radius}, "
             f"||M||_2 {nominal.max_singular_value:.4g} ({proof}"
             + ("; monotone" if nominal.monotone else "; monotone decrease not proven") + ")"]
    if certificate.per_plant:
        worst = certificate.convergence
        worst_radius = f"{worst.spectral_radius:.4g}" if np.isfinite(worst.spectral_radius) else "not computed"
        parts.append(f"over the plant set (worst of {certificate.plants}) spectral radius {worst_radius}, "
                     f"||M||_2 {worst.max_singular_value:.4g}")
    probes = history.experiments - len(history.trials)
    trials = (f"over {len(history.trials) - 1} simulated trials"
              + (f" (and {probes} probe experiments measuring G'e)" if probes else "")
              + f" on the design model the error 2-norm went from {history.error_norm[0]:.4g} to "
              f"{history.error_norm[-1]:.4g}")
    rate = None if review is None else next((f for f in review.findings if f.check == "observed_rate"
                                              and f.model == "design model"), None)
    if rate is not None and rate.value is not None:
        trials += f" (observed rate {rate.value:.3g} per trial)"
    from optilc.studies import Thresholds
    from optilc.studies.review_signals import stall_point

    at = stall_point(np.asarray(history.error_norm, dtype=float), Thresholds().stall_ratio)
    if at is not None and history.error_norm[0] > 0:
        trials += f", no longer falling from trial {at} at {history.error_norm[-1] / history.error_norm[0]:.3g} of trial 0"
    return "; ".join(parts) + "; " + trials + "."


def _add_robot(summary: dict, sections: list, design, history, schemes, robot, figures) -> None:
    """The robot sections, and their data in summary.json (per law: top level and ``schemes``)."""
    from optilc.report.robot_section import robot_sections, robot_summary

    extra = plain(robot_summary(design, history, schemes, robot))
    laws = extra.pop("laws")
    entries = [(design.law.name, summary)] + [(name, scheme) for name, scheme in summary.get("schemes", {}).items()
                                              if name != design.law.name]
    if "schemes" in summary and design.law.name in summary["schemes"]:
        entries.append((design.law.name, summary["schemes"][design.law.name]))
    for name, target in entries:
        target["design"]["certificate"].update(laws[name]["certificate"])
        target["design"]["feedback"] = laws[name]["feedback"]
        target["verification"].update(laws[name]["verification"])
    summary.update(extra)
    sections.extend(robot_sections(design, history, schemes, robot, figures))


# ---------------------------------------------------------------------------------------------
# summary.json
# ---------------------------------------------------------------------------------------------

def plain(value):
    """JSON-ready copy: arrays to lists, NaN/inf to None, complex to [re, im]."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (complex, np.complexfloating)):
        return [plain(value.real), plain(value.imag)]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value


def _range(r):
    return None if r is None or r.empty else [r.low, r.high]


def _certificate_summary(certificate) -> dict:
    c = certificate.convergence
    return {
        "spectral_radius": c.spectral_radius,
        "max_singular_value": c.max_singular_value,
        "transient_peak": c.transient_peak,
        "asymptotic": c.asymptotic,
        "monotone": c.monotone,
        "domain": c.domain,
        "method": c.method,
        "frequency_bound": getattr(c, "frequency_bound", None),
        "frequency_bounds_norm": getattr(c, "frequency_bounds_norm", None),
        "norm_tolerance": getattr(c, "norm_tolerance", None),
        "lanczos_products": getattr(c, "products", None),
        "eigenvalue_method": getattr(c, "eigenvalue_method", None),
        "spectral_radius_is_bound": getattr(c, "spectral_radius_is_bound", False),
        "norm_is_estimate": getattr(c, "norm_is_estimate", False),
        "norm_bound": getattr(c, "norm_bound", None),
        "robust": certificate.robust,
        "plants": certificate.plants,
        "delay": certificate.delay,
        "relative_degree": certificate.relative_degree,
        "window": certificate.window,
        "first_markov": certificate.first_markov,
        "eta_range_asymptotic": _range(certificate.eta_range_asymptotic),
        "eta_range_monotone": _range(certificate.eta_range_monotone),
        "eta_range_not_computed": certificate.eta_range_not_computed,
        "deadbeat_gain": certificate.deadbeat_gain,
        "condition_number": certificate.condition_number,
        "statement": certificate.statement,
    }


def _run_summary(run: Verification) -> dict:
    h, a = run.history, run.assessment
    probes = {"probe_experiments": h.experiments - len(h.trials)} if h.probes else {}
    return probes | {
        "active_constraints": _active_constraints(h),
        "plant": run.label,
        "trials": len(h.trials) - 1,
        "error_norm": h.error_norm,
        "error_rms": h.error_rms,
        "error_max": h.error_max,
        "feedback_norm": h.feedback_norm,
        "predicted_error_norm": a.predicted_error_norm,
        "error_ratio": a.ratios,
        "prediction_deviation": a.prediction_deviation,
        "limit_error_norm": a.limit_error_norm,
        "feedback_reduction": a.feedback_reduction,
    }


def _summary(design, certificate, runs, *, date: str, versions: dict) -> dict:
    spec = design.spec
    verification = _run_summary(runs[0])
    verification["actual"] = _run_summary(runs[1]) if len(runs) > 1 else None
    return plain({
        "optilc_version": __version__,
        "spec_name": spec.name,
        "spec_sha256": spec.sha256,
        "spec_path": spec.source_path,
        "date": date,
        "design": {"law": spec.learning.law, "path": "learning", **({"implemented_as": design.law.name}
                                                 if design.law.name != spec.learning.law else {}),
                   **design.law.parameters(),
                   "certificate": _certificate_summary(certificate)},
        "verification": verification,
        "libraries": versions,
    })


def _prefilter_summary(design) -> dict:
    """Pre-filter Q, the loop's position error and the conditioning of the two lifted maps."""
    from optilc.analysis.prefilter import conditioning

    q = design.loop.prefilter
    return {"alpha": q.alpha, "beta": q.beta, "gain": list(q.gain), "gain_source": q.gain_source,
            "position_error": list(q.position_error), "method": q.method,
            **conditioning(design.loop, design.t.size)}


def error_measures(error: np.ndarray) -> dict:
    """The three error measures a report states exactly, of one trial's error (N, ny)."""
    e = np.asarray(error).reshape(-1)
    return {"sum_of_squares": float(np.sum(e ** 2)), "mean_square": float(np.mean(e ** 2)),
            "norm": float(np.linalg.norm(e))}


def _parameterised_summary(design, certificate, run: Verification, generalisation) -> dict:
    from optilc.simulation.problem import LearningProblem

    law, history = design.law, run.history
    iteration = certificate.parameter_iteration
    lifted = LearningProblem(loop=design.loop, samples=design.t.size).lifted(certificate.delay)
    d, n = lifted.delay, lifted.samples
    e0 = history.trials[0].e
    best = np.linalg.lstsq(lifted.H @ law.Psi[:n], e0[d:d + n, 0], rcond=None)[0]
    best_error = np.hypot(np.linalg.norm(e0[:d]), np.linalg.norm(e0[d:d + n, 0] - lifted.H @ (law.Psi[:n] @ best)))
    thetas = [p["theta"] for p in history.params] if history.params else []
    final = error_measures(history.trials[-1].e)
    published = design.spec.verify.published
    design_part = {
        "basis": law.names,
        "theta": thetas[-1] if thetas else None,
        "basis_rank": iteration.basis_rank,
        "basis_columns": iteration.basis_columns,
        "basis_condition_number": iteration.basis_condition_number,
        "parameter_spectral_radius": iteration.convergence.spectral_radius,
        "parameter_max_singular_value": iteration.convergence.max_singular_value,
        "predicted_limit_error_norm": run.assessment.limit_error_norm,
        "best_reachable_error_norm": float(best_error),
    }
    verification_part = {
        "theta": thetas,
        "active_constraints": [p.get("active", {}) for p in history.params] if history.params else [],
        "final_error": final,
        "published": None if published is None else {
            "source": published.source, "final_error": published.final_error, "measure": published.measure,
            "ratio_to_sum_of_squares": published.final_error / final["sum_of_squares"]
            if final["sum_of_squares"] > 0 else None},
        "generalisation": [
            {"label": g.label, "reference_scale": g.reference_scale, "variables": g.variables,
             "error_norm": g.error_norm, "error_rms": g.error_rms, "error_max": g.error_max,
             "baseline_error_norm": g.baseline_error_norm} for g in generalisation],
    }
    return {"design": design_part, "verification": verification_part}
