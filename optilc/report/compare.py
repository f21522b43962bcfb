"""Comparison report of robot learning schemes (plain data + inline SVG), from a RobotStudy.

:func:`build` turns a :class:`optilc.studies.robot.RobotStudy` into a
:class:`~optilc.report.model.ReportModel` rendered with ``templates/compare.html.j2`` (the
design report's page with a scheme overview table on top). summary.json keeps the DESIGN.md
top-level keys for the primary law (``learning``) and adds ``schemes``, keyed by law name, each
with its own ``design`` and ``verification`` (docs/cli.md). The report draws from the trial
records only, never from a controller object.
"""

from __future__ import annotations

import datetime as _datetime

import numpy as np

from optilc._version import __version__
from optilc.report.model import ReportModel, library_versions, plain

__all__ = ["build", "TEMPLATE"]

#: Template of the comparison page (extends report.html.j2).
TEMPLATE = "compare.html.j2"
#: At most this many points per curve in the time plots (the records have 16,000+).
MAX_POINTS = 2000
_COMPONENTS = (("u_f", "feedback u_f"), ("u_c", "adaptive / compensation u_c"), ("u_l", "iterative u_l"))
_THETA_NAMES = ("sqrt(2e)(Fbrk-Fc)", "Fc", "f")
_THETA_UNITS = ("N m", "N m", "N m s/rad")

LYAPUNOV_ARGUMENT = (
    "W = z'Mz/2 + theta~' Gamma^-1 theta~/2 gives W' = -z'Lz + z'(u_l* - u_l) with theta_hat' = Gamma Y' z; "
    "with u_l^{j+1} = u_l^j + beta L z^j the composite energy V^j = 1/(2 beta) int (u_l* - u_l^j)' L^-1 "
    "(u_l* - u_l^j) dt + theta~^j(0)' Gamma^-1 theta~^j(0)/2 satisfies V^{j+1} - V^j <= -(1 - beta/2) int z'Lz dt")
ASSUMPTIONS = {
    "ailc": ["M(q), C(q, q') (and G) known exactly; only the friction parameters theta are unknown",
             "vst and vcoul known (friction linear in theta)", "d(t) repetitive (the same every trial)",
             "every trial starts on the reference (z(0) = 0)", "L = L' > 0, 0 < beta <= 1",
             "continuous-time argument; the loop runs sampled (zero-order hold), where it holds to O(dt)"],
    "ailc_baseline": ["M, C known; u_l* = M(q_d) q_d'' + C(q_d, q_d') q_d' + G(q_d) + F(q_d') + d is repetitive",
                      "the argument needs the term (Y(q') - Y(q_d')) theta~ to be cancelled by the adaptation",
                      "every trial starts on the reference (z(0) = 0)", "L = L' > 0, 0 < beta <= 1"],
    "pd_ilc": ["no adaptation: friction F(q') enters u_l* only along the reference; the state-dependent "
               "difference F(q') - F(q_d') is not covered by a certificate", "L = L' > 0, 0 < beta <= 1"],
}


def _decimate(t: np.ndarray, *arrays: np.ndarray):
    step = max(1, int(np.ceil(t.size / MAX_POINTS)))
    return (t[::step],) + tuple(a[::step] for a in arrays)


def _panels(rows: int, *, height: float = 1.9):
    from matplotlib.figure import Figure

    from optilc.report.figure_common import FIGSIZE

    fig = Figure(figsize=(FIGSIZE[0], 0.8 + height * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _per_joint_figure(t: np.ndarray, series: dict[str, np.ndarray], ylabel: str) -> str:
    """Signals (N, n) of several curves against time, one panel per joint (``ylabel`` has ``{i}``)."""
    from optilc.report.figure_common import figure_to_svg

    n = next(iter(series.values())).shape[1]
    fig, axes = _panels(n)
    for name, values in series.items():
        ts, vs = _decimate(t, values)
        for i, ax in enumerate(axes):
            ax.plot(ts, vs[:, i], linewidth=1.0, label=name)
    for i, ax in enumerate(axes):
        ax.set_ylabel(ylabel.format(i=i + 1))
        ax.grid(True, alpha=0.5)
    axes[0].legend(fontsize="small", ncol=len(series))
    axes[-1].set_xlabel("t (s)")
    return figure_to_svg(fig)


def joint_error_figure(t: np.ndarray, errors: dict[str, np.ndarray]) -> str:
    """Final-trial joint errors e_i(t) (rad) of every scheme, one panel per joint."""
    return _per_joint_figure(t, errors, "e{i} (rad)")


def torque_figure(t: np.ndarray, components: dict[str, np.ndarray]) -> str:
    """Torque components (N m) of one trial, one panel per joint."""
    return _per_joint_figure(t, components, "joint {i} (N m)")


def estimates_figure(series: dict[str, np.ndarray], truth: np.ndarray) -> str:
    """theta_hat at the end of each trial against the true values (dashed), one panel per kind."""
    from matplotlib.ticker import MaxNLocator

    from optilc.report.figure_common import SERIES_MARKERS, figure_to_svg

    fig, axes = _panels(3, height=1.7)
    n = truth.size // 3
    for s, (name, values) in enumerate(series.items()):
        trials = np.arange(values.shape[0])
        for kind, ax in enumerate(axes):
            for joint in range(n):
                ax.plot(trials, values[:, 3 * joint + kind], marker=SERIES_MARKERS[s % len(SERIES_MARKERS)],
                        markersize=4, linewidth=1.0, color=f"C{joint}", linestyle="-" if s == 0 else ":",
                        label=f"{name}, joint {joint + 1}")
    for kind, ax in enumerate(axes):
        for joint in range(n):
            ax.axhline(truth[3 * joint + kind], color=f"C{joint}", linestyle="--", linewidth=0.8)
        ax.set_ylabel(f"{_THETA_NAMES[kind]}\n({_THETA_UNITS[kind]})", fontsize="small")
        ax.grid(True, alpha=0.5)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].legend(fontsize="x-small", ncol=2)
    axes[-1].set_xlabel("trial j (estimate at the end of the trial; dashed: true value)")
    return figure_to_svg(fig)


def _scheme_summary(result, study, path: str) -> dict:
    law = result.law
    certificate = {"spectral_radius": None, "max_singular_value": None, "robust": None, "plants": 1,
                   "kind": "lyapunov" if law.adaptive or law.name != "pd_ilc" else "none",
                   "argument": LYAPUNOV_ARGUMENT if law.name != "pd_ilc" else None,
                   "assumptions": ASSUMPTIONS[law.name],
                   "energy_non_increasing": bool(np.all(np.diff(result.series("energy")) <= 1e-12 *
                                                        max(1.0, result.series("energy")[0])))}
    design = {"law": law.name, "path": path, **law.parameters(), "feedback": {"L": study.design.L.tolist(), "a": study.design.a},
              "certificate": certificate}
    verification = {
        "trials": len(result.trials) - 1,
        "error_norm": result.series("error_norm"), "error_rms": result.series("error_rms"),
        "error_max": result.series("error_max"), "feedback_norm": result.series("feedback_norm"),
        "joint_error_max": [list(t.joint_error_max) for t in result.trials],
        "trial_energy": result.series("energy"), "dissipation": result.series("dissipation"),
        "trial_seconds": result.series("seconds"),
        "final_joint_error_max": result.last.joint_error_max, "final_joint_error_rms": result.last.joint_error_rms,
    }
    if law.adaptive:
        verification["theta_end"] = [list(t.theta_end) for t in result.trials]
        verification["theta_true"] = result.theta_true
    return {"design": plain(design), "verification": plain(verification)}


def _arm_table(plant) -> dict:
    return {"caption": "Arm parameters (per link; joint angles relative, horizontal plane unless gravity > 0)",
            "columns": ["link", "mass (kg)", "length (m)", "centre of mass (m)", "inertia about c.o.m. (kg m^2)",
                        "rotor inertia (kg m^2)", "Fbrk (N m)", "Fc (N m)", "f (N m s/rad)", "vst (rad/s)",
                        "vcoul (rad/s)"],
            "rows": plant.parameter_table()}


def build(study, *, date: str | None = None) -> ReportModel:
    """The comparison report of a robot study.

    Parameters
    ----------
    study : optilc.studies.robot.RobotStudy
    date : str, optional
        Shown in the header (default: now, UTC, ISO 8601).

    Returns
    -------
    ReportModel
        HTML context (template ``compare.html.j2``) and summary.json object.
    """
    from optilc.report.trial_figures import error_norm_figure

    design = study.design
    spec, plant, trajectory = design.spec, design.plant, design.trajectory
    date = date or _datetime.datetime.now(_datetime.timezone.utc).replace(microsecond=0).isoformat()
    schemes = {result.law.name: _scheme_summary(result, study, "learning" if i == 0 else f"compare[{i - 1}]")
               for i, result in enumerate(study.results)}
    primary = study.results[0]
    check = study.step_check
    integration = {"method": "rk4", "substeps": design.substeps, "step": check.step, "sample_time": trajectory.dt,
                   "step_halving_max_change": check.max_change, "tolerance": check.tolerance,
                   "passed": check.passed, "trial_seconds": study.trial_seconds,
                   "compiled": "CasADi mapaccum (virtual machine, no JIT)"}
    summary = {"optilc_version": __version__, "spec_name": spec.name, "spec_sha256": spec.sha256,
               "design": schemes[primary.law.name]["design"],
               "verification": schemes[primary.law.name]["verification"],
               "schemes": schemes,
               "arm": plain({"masses": plant.masses, "lengths": plant.lengths, "com": plant.com,
                             "inertia": plant.inertia, "rotor_inertia": plant.rotor_inertia, "gravity": plant.gravity,
                             "friction": [vars(f) for f in plant.joint_friction], "theta_true": plant.theta}),
               "task": plain({"dt": trajectory.dt, "samples": trajectory.samples, "duration": trajectory.duration,
                              "waypoints": trajectory.waypoints, "move_times": trajectory.move_times,
                              "dwell_times": trajectory.dwell_times}),
               "integration": plain(integration),
               "spec_path": spec.source_path, "date": date, "libraries": library_versions()}

    finals = {r.law.name: r.trials[-1].error_norm for r in study.results}
    best = min(finals, key=finals.get)
    others = [name for name in finals if name != best]
    ratio = ", ".join(f"{finals[name] / finals[best]:.3g}x smaller than {name}" for name in others)
    summary_line = (f"After {design.trials} trials the final-trial joint error 2-norm is "
                    + ", ".join(f"{name} {value:.4g} rad" for name, value in finals.items())
                    + (f"; {best} ends best ({ratio})." if others else "."))

    t = trajectory.t
    overview = {"caption": "Schemes at a glance (error norms over all joints, rad)",
                "columns": ["law", "trial-0 error 2-norm", "final error 2-norm", "final max |e|",
                            "V^0", "V^final", "V^j non-increasing"],
                "rows": [[r.law.name, r.trials[0].error_norm, r.trials[-1].error_norm, r.trials[-1].error_max,
                          r.trials[0].energy, r.trials[-1].energy,
                          schemes[r.law.name]["design"]["certificate"]["energy_non_increasing"]]
                         for r in study.results]}
    sections = []
    per_trial_rows = [[j] + [r.trials[j].error_norm for r in study.results] for j in range(design.trials + 1)]
    sections.append({
        "id": "errors", "title": "Error norms per trial",
        "paragraphs": [f"Each trial tracks the same {trajectory.duration:g} s motion ({trajectory.samples} samples at "
                       f"{trajectory.dt * 1e3:g} ms); the error 2-norm is over all joints and samples, in rad. "
                       "Trial 0 is before any learning (u_l = 0, theta_hat = theta0)."],
        "tables": [{"caption": "Joint error 2-norm per trial (rad)",
                    "columns": ["trial"] + [r.law.name for r in study.results], "rows": per_trial_rows}],
        "figures": [{"title": "Joint error 2-norm per trial, all schemes",
                     "svg": error_norm_figure({r.law.name: r.series("error_norm") for r in study.results},
                                              ylabel="error 2-norm (rad)"),
                     "caption": "Log axis; one curve per scheme."}],
        "notes": []})
    joint_rows = [[r.law.name] + r.last.joint_error_max.tolist() + r.last.joint_error_rms.tolist()
                  for r in study.results]
    sections.append({
        "id": "final", "title": "Final-trial joint errors",
        "paragraphs": [], "notes": [],
        "tables": [{"caption": "Final trial, per joint (rad)",
                    "columns": ["law"] + [f"max |e{i + 1}|" for i in range(plant.n)]
                    + [f"rms e{i + 1}" for i in range(plant.n)], "rows": joint_rows}],
        "figures": [{"title": "Final-trial joint errors",
                     "svg": joint_error_figure(t, {r.law.name: r.last.e for r in study.results}),
                     "caption": "e = q_d - q of the last trial of every scheme."}]})
    torque_figures, torque_rows = [], []
    for r in study.results:
        torque_figures.append({"title": f"Torque components, {r.law.name}, final trial",
                               "svg": torque_figure(t, {label: getattr(r.last, key) for key, label in _COMPONENTS}),
                               "caption": "u = u_f + u_c + u_l (N m)."})
        for trial, record in (("0", r.first), (str(design.trials), r.last)):
            torque_rows.append([r.law.name, trial] + [float(np.linalg.norm(getattr(record, key)) * np.sqrt(record.dt))
                                                      for key, _ in _COMPONENTS])
    sections.append({
        "id": "torques", "title": "Torque components",
        "paragraphs": ["Feedback u_f = L z, compensation u_c (the adaptive input of ailc and of the baseline, zero "
                       "for pd_ilc) and the iterative input u_l; the table gives the L2 norms sqrt(int |u|^2 dt) "
                       "(N m s^0.5)."],
        "tables": [{"caption": "Torque L2 norms, first and final trial",
                    "columns": ["law", "trial", "u_f", "u_c", "u_l"], "rows": torque_rows}],
        "figures": torque_figures, "notes": []})
    adaptive = [r for r in study.results if r.law.adaptive]
    if adaptive:
        truth = plant.theta
        rows = []
        for k in range(plant.n_theta):
            joint, kind = divmod(k, 3)
            rows.append([f"joint {joint + 1}: {_THETA_NAMES[kind]} ({_THETA_UNITS[kind]})", truth[k]]
                        + [r.trials[-1].theta_end[k] for r in adaptive])
        sections.append({
            "id": "estimates", "title": "Friction parameter estimates",
            "paragraphs": ["theta_i = [sqrt(2e)(Fbrk_i - Fc_i), Fc_i, f_i]; theta_hat' = Gamma Y_a' z within a trial, "
                           "theta_hat^{j+1}(0) = theta_hat^j(T) across trials."],
            "tables": [{"caption": "Estimates at the end of the final trial against the true values",
                        "columns": ["parameter", "true"] + [r.law.name for r in adaptive], "rows": rows}],
            "figures": [{"title": "Estimates per trial",
                         "svg": estimates_figure({r.law.name: np.array([tr.theta_end for tr in r.trials])
                                                  for r in adaptive}, truth),
                         "caption": "Solid: first adaptive scheme, dotted: second; colours are joints."}],
            "notes": []})
    energy_rows = [[j] + [r.trials[j].energy for r in study.results] + [r.trials[j].dissipation for r in study.results]
                   for j in range(design.trials + 1)]
    notes = [f"{r.law.name}: V^j increases from trial to trial" for r in study.results
             if not schemes[r.law.name]["design"]["certificate"]["energy_non_increasing"]]
    sections.append({
        "id": "energy", "title": "Trial energy V^j",
        "paragraphs": ["V^j = 1/(2 beta) int (u_l* - u_l^j)' L^-1 (u_l* - u_l^j) dt + theta~^j(0)' Gamma^-1 "
                       "theta~^j(0)/2 (the parameter term for adaptive laws only); u_l* is the learned input that "
                       "would make z = 0: d(t) for ailc, the inverse dynamics along q_d plus d(t) for the others. "
                       "Theory (continuous time, ailc): V^{j+1} - V^j <= -(1 - beta/2) int z'Lz dt.",
                       LYAPUNOV_ARGUMENT],
        "tables": [{"caption": "V^j and int z'Lz dt per trial",
                    "columns": ["trial"] + [f"V, {r.law.name}" for r in study.results]
                    + [f"int z'Lz, {r.law.name}" for r in study.results], "rows": energy_rows}],
        "figures": [{"title": "Trial energy V^j",
                     "svg": error_norm_figure({r.law.name: r.series("energy") for r in study.results},
                                              ylabel="V^j"),
                     "caption": "Log axis."}],
        "notes": notes})
    law_rows = [[r.law.name, r.law.beta, None if r.law.gamma is None else ", ".join(f"{g:g}" for g in r.law.gamma),
                 None if r.law.q_filter is None else f"{r.law.q_filter.cutoff:g} x Nyquist, order {r.law.q_filter.order}"]
                for r in study.results]
    sections.append({
        "id": "arm", "title": "Arm, loop and laws",
        "paragraphs": [f"{plant.n}-link planar arm, {'vertical plane, g = %g m/s^2' % plant.gravity if plant.gravity else 'horizontal plane (no gravity)'}; "
                       f"PD feedback u_f = L z, z = e' + a e with a = {design.a:g} 1/s and "
                       f"L = {np.array2string(design.L, precision=4, separator=', ')} N m s/rad; the controller runs "
                       f"at {trajectory.dt * 1e3:g} ms (zero-order hold)."],
        "tables": [_arm_table(plant),
                   {"caption": "Laws", "columns": ["law", "beta", "Gamma (diagonal)", "Q-filter"], "rows": law_rows},
                   {"caption": "Motion", "columns": ["waypoint", "joint angles (rad)", "move time to next (s)",
                                                     "dwell after arriving (s)"],
                    "rows": [[k, ", ".join(f"{v:g}" for v in trajectory.waypoints[k]),
                              trajectory.move_times[k] if k < len(trajectory.move_times) else None,
                              trajectory.dwell_times[k]] for k in range(trajectory.waypoints.shape[0])]}],
        "figures": [], "notes": []})
    sections.append({
        "id": "integration", "title": "Integration and speed",
        "paragraphs": [f"RK4 with {design.substeps} sub-step(s) per {trajectory.dt * 1e3:g} ms sample (step "
                       f"{check.step * 1e3:g} ms), torques held over the sample; one trial is one call of a CasADi "
                       f"Function (mapaccum over {trajectory.samples} samples, virtual machine, no JIT). "
                       f"Mean time per trial {study.trial_seconds:.3g} s; all trials and the check took "
                       f"{study.seconds:.3g} s."],
        "tables": [{"caption": "Step-halving check (primary law, final trial inputs)",
                    "columns": ["sub-steps", "doubled", "max |q(h) - q(h/2)| (rad)", "tolerance (rad)", "passed"],
                    "rows": [[design.substeps, 2 * design.substeps, check.max_change, check.tolerance, check.passed]]}],
        "figures": [],
        "notes": [] if check.passed else ["the step-halving check failed: raise task.substeps"]})
    context = {
        "title": f"optilc comparison report: {spec.name}",
        "header": {"optilc_version": __version__, "date": date, "spec_name": spec.name,
                   "spec_sha256": spec.sha256, "spec_path": spec.source_path, "libraries": library_versions()},
        "summary_line": summary_line,
        "overview": overview,
        "sections": sections,
    }
    return ReportModel(context=context, summary=summary, template=TEMPLATE)
