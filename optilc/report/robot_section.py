"""Report sections and summary.json entries of robot designs (plant.kind: planar_manipulator).

The design report of an arm has the sections every design has (design, certificate,
verification, comparison, plant set) and these: final-trial joint errors, torque components,
friction estimates, trial energy V^j, the arm and its motion, and the integration check. They
draw from the Histories (``u_ff`` is the learned torque u_l, ``u_fb`` the PD torque u_f,
``in_trial`` the compensation u_c, z and theta_hat) and the :class:`~optilc.studies.robot.RobotStudy`.
"""

from __future__ import annotations

import numpy as np

from optilc.report.figure_common import outside_legend
from optilc.report.sections import section

__all__ = ["robot_sections", "robot_summary"]

#: At most this many points per curve in the time plots (the records have 16,000+).
MAX_POINTS = 2000
_THETA_NAMES = ("sqrt(2e)(Fbrk-Fc)", "Fc", "f")
_THETA_UNITS = ("N m", "N m", "N m s/rad")


def _laws(design, history, schemes) -> list:
    """(law, History) of the primary law, then of every compared law."""
    return [(design.law, history)] + [(scheme.law, scheme.history) for scheme in (schemes or ())[1:]]


def _components(record) -> dict:
    """Torque components of one trial: feedback u_f, compensation u_c, learned u_l (N, n), N m."""
    return {"feedback u_f": record.u_fb, "adaptive / compensation u_c": record.in_trial["u_c"],
            "iterative u_l": record.u_ff}


def _joint_errors(record) -> tuple[np.ndarray, np.ndarray]:
    return np.max(np.abs(record.e), axis=0), np.sqrt(np.mean(record.e ** 2, axis=0))


def robot_summary(design, history, schemes, study) -> dict:
    """summary.json additions: per law (name) its energy and joint-error series; the arm, motion, integration."""
    plant, trajectory, check = design.loop.plant, design.trajectory, study.step_check
    arm = plant.arm
    laws = {}
    for law, trials in _laws(design, history, schemes):
        energy = study.energies[law.name]
        final_max, final_rms = _joint_errors(trials.trials[-1])
        verification = {"joint_error_max": [_joint_errors(record)[0] for record in trials.trials],
                        "trial_energy": energy.energy, "dissipation": energy.dissipation,
                        "final_joint_error_max": final_max, "final_joint_error_rms": final_rms}
        if law.adaptive:
            verification["theta_end"] = energy.theta_end
            verification["theta_true"] = energy.theta_true
        certificate = {"kind": "lyapunov" if law.argument else "none", "argument": law.argument,
                       "assumptions": list(law.assumptions), "energy_non_increasing": energy.non_increasing}
        laws[law.name] = {"certificate": certificate, "verification": verification,
                          "feedback": {"L": design.loop.feedback.L, "a": design.loop.feedback.a}}
    return {
        "laws": laws,
        "arm": {"masses": arm.masses, "lengths": arm.lengths, "com": arm.com, "inertia": arm.inertia,
                "rotor_inertia": arm.rotor_inertia, "gravity": arm.gravity,
                "friction": [vars(f) for f in arm.joint_friction], "theta_true": arm.theta},
        "task": {"dt": trajectory.dt, "samples": trajectory.samples, "duration": trajectory.duration,
                 "waypoints": trajectory.waypoints, "move_times": trajectory.move_times,
                 "dwell_times": trajectory.dwell_times},
        "integration": {"method": "rk4", "substeps": plant.substeps,
                        "substeps_auto": getattr(design.spec.task, "substeps", None) == "auto",
                        "step": check.step, "sample_time": plant.dt,
                        "step_halving_max_change": check.max_change, "tolerance": check.tolerance,
                        "passed": check.passed, "trial_seconds": study.trial_seconds,
                        "compiled": _compiled_text(study, summary=True)},
    }


def robot_sections(design, history, schemes, study, figures) -> list[dict]:
    """The robot sections of the report, in reading order."""
    laws = _laws(design, history, schemes)
    return [_final_errors_section(design, laws, figures), _torque_section(design, laws, figures),
            *_estimates_section(design, laws, study, figures), _energy_section(design, laws, study, figures),
            _arm_section(design, laws), _integration_section(design, study)]


def _final_errors_section(design, laws, figures) -> dict:
    n = design.loop.plant.arm.n
    rows = [[law.name, *_joint_errors(trials.trials[-1])[0].tolist(), *_joint_errors(trials.trials[-1])[1].tolist()]
            for law, trials in laws]
    t = design.t
    return section(
        "robot-final", "Final-trial joint errors (design arm)",
        tables=[{"caption": "Final trial on the design arm, per joint (rad)",
                 "columns": ["law"] + [f"max |e{i + 1}|" for i in range(n)] + [f"rms e{i + 1}" for i in range(n)],
                 "rows": rows}],
        figures=[{"title": "Final-trial joint errors, design arm",
                  "svg": _per_joint_figure(figures, t, {law.name: trials.trials[-1].e for law, trials in laws},
                                           "e{i} (rad)"),
                  "caption": "e = q_d - q of the last trial of every law on the design arm."}])


def _torque_section(design, laws, figures) -> dict:
    t, last = design.t, design.trials
    figs, rows = [], []
    for law, trials in laws:
        figs.append({"title": f"Torque components, {law.name}, final trial (design arm)",
                     "svg": _per_joint_figure(figures, t, _components(trials.trials[-1]), "joint {i} (N m)"),
                     "caption": "u = u_f + u_c + u_l (N m)."})
        for trial, record in (("0", trials.trials[0]), (str(last), trials.trials[-1])):
            rows.append([law.name, trial] + [float(np.linalg.norm(value) * np.sqrt(design.loop.dt))
                                             for value in _components(record).values()])
    return section(
        "robot-torques", "Torque components (design arm)",
        paragraphs=["Feedback u_f = L z, compensation u_c (the adaptive input of ailc and of the baseline, zero "
                    "for pd_ilc) and the iterative input u_l; the table gives the L2 norms sqrt(int |u|^2 dt) "
                    "(N m s^0.5)."],
        tables=[{"caption": "Torque L2 norms, first and final trial", "columns": ["law", "trial", "u_f", "u_c", "u_l"],
                 "rows": rows}],
        figures=figs)


def _estimates_section(design, laws, study, figures) -> list[dict]:
    adaptive = [(law, trials) for law, trials in laws if law.adaptive]
    if not adaptive:
        return []
    truth = design.loop.plant.arm.theta
    rows = []
    for k in range(truth.size):
        joint, kind = divmod(k, 3)
        rows.append([f"joint {joint + 1}: {_THETA_NAMES[kind]} ({_THETA_UNITS[kind]})", truth[k]]
                    + [study.energies[law.name].theta_end[-1][k] for law, _ in adaptive])
    series = {law.name: study.energies[law.name].theta_end for law, _ in adaptive}
    return [section(
        "robot-estimates", "Friction parameter estimates (design arm)",
        paragraphs=["theta_i = [sqrt(2e)(Fbrk_i - Fc_i), Fc_i, f_i]; theta_hat' = Gamma Y_a' z within a trial, "
                    "theta_hat^{j+1}(0) = theta_hat^j(T) across trials."],
        tables=[{"caption": "Estimates at the end of the final trial against the true values",
                 "columns": ["parameter", "true"] + [law.name for law, _ in adaptive], "rows": rows}],
        figures=[{"title": "Estimates per trial (design arm)", "svg": _estimates_figure(figures, series, truth),
                  "caption": "Solid: first adaptive law, dotted: second; colours are joints."}])]


def _energy_section(design, laws, study, figures) -> dict:
    names = [law.name for law, _ in laws]
    energies = [study.energies[name] for name in names]
    rows = [[j] + [e.energy[j] for e in energies] + [e.dissipation[j] for e in energies]
            for j in range(design.trials + 1)]
    notes = [f"{name}: V^j increases from trial to trial" for name, e in zip(names, energies, strict=True)
             if not e.non_increasing]
    argument = next((law.argument for law, _ in laws if law.argument), None)
    return section(
        "robot-energy", "Trial energy V^j (design arm)",
        paragraphs=["V^j = 1/(2 beta) int (u_l* - u_l^j)' L^-1 (u_l* - u_l^j) dt + theta~^j(0)' Gamma^-1 "
                    "theta~^j(0)/2 (the parameter term for adaptive laws only); u_l* is the learned input that "
                    "would make z = 0: d(t) for ailc, the inverse dynamics along q_d plus d(t) for the others. "
                    "Theory (continuous time, ailc): V^{j+1} - V^j <= -(1 - beta/2) int z'Lz dt."]
        + ([argument] if argument else []),
        tables=[{"caption": "V^j and int z'Lz dt per trial",
                 "columns": ["trial"] + [f"V, {name}" for name in names] + [f"int z'Lz, {name}" for name in names],
                 "rows": rows}],
        figures=[{"title": "Trial energy V^j (design arm)", "svg": figures.error_norm_figure(
            {name: e.energy for name, e in zip(names, energies, strict=True)}, ylabel="V^j"),
            "caption": "Log axis."}],
        notes=notes)


def _arm_section(design, laws) -> dict:
    plant, trajectory, feedback = design.loop.plant, design.trajectory, design.loop.feedback
    arm = plant.arm
    plane = f"vertical plane, g = {arm.gravity:g} m/s^2" if arm.gravity else "horizontal plane (no gravity)"
    law_rows = [[law.name, law.beta, None if law.gamma is None else ", ".join(f"{g:g}" for g in law.gamma),
                 None if law.q_filter is None else f"{law.q_filter.cutoff:g} x Nyquist, order {law.q_filter.order}"]
                for law, _ in laws]
    motion = [[k, ", ".join(f"{v:g}" for v in trajectory.waypoints[k]),
               trajectory.move_times[k] if k < len(trajectory.move_times) else None, trajectory.dwell_times[k]]
              for k in range(trajectory.waypoints.shape[0])]
    return section(
        "robot-arm", "Arm, loop and laws",
        paragraphs=[f"{arm.n}-link planar arm, {plane}; PD feedback u_f = L z, z = e' + a e with a = {feedback.a:g} "
                    f"1/s and L = {feedback.gain_text} N m s/rad; the "
                    f"controller runs at {plant.dt * 1e3:g} ms (zero-order hold)."],
        tables=[{"caption": "Arm parameters (per link; joint angles relative, horizontal plane unless gravity > 0)",
                 "columns": ["link", "mass (kg)", "length (m)", "centre of mass (m)", "inertia about c.o.m. (kg m^2)",
                             "rotor inertia (kg m^2)", "Fbrk (N m)", "Fc (N m)", "f (N m s/rad)", "vst (rad/s)",
                             "vcoul (rad/s)"], "rows": arm.parameter_table()},
                {"caption": "Laws", "columns": ["law", "beta", "Gamma (diagonal)", "Q-filter"], "rows": law_rows},
                {"caption": "Motion", "columns": ["waypoint", "joint angles (rad)", "move time to next (s)",
                                                  "dwell after arriving (s)"], "rows": motion}])


def _compiled_text(study, *, summary: bool = False) -> str:
    """What ran the primary law's trials; the same text on every run on one machine (no path, no time).

    For summary.json (``summary=True``) a fallback's reason is left out: it may name a local folder.
    """
    compilation = getattr(study, "compilation", None)
    if compilation is None:
        return "CasADi mapaccum (how it ran was not recorded)"
    return compilation.summary_text if summary else compilation.text


def _integration_section(design, study) -> dict:
    plant, check = design.loop.plant, study.step_check
    chosen = ("" if getattr(design.spec.task, "substeps", None) != "auto" else
              " (task.substeps: auto, the smallest of 1, 2, 4, ... whose trial 0 passed the step-halving check)")
    return section(
        "robot-integration", "Integration and speed",
        paragraphs=[f"RK4 with {plant.substeps} sub-step(s){chosen} per {plant.dt * 1e3:g} ms sample (step "
                    f"{check.step * 1e3:g} ms), torques held over the sample; one trial is one call of a CasADi "
                    f"Function (mapaccum of the loop step over {design.samples} samples), run as "
                    f"{_compiled_text(study)}. The mean time per trial, and whether the native code was compiled "
                    "in this run or loaded from the cache, are listed under the run times at the top of the page."],
        tables=[{"caption": "Step-halving check (primary law, final trial inputs)",
                 "columns": ["sub-steps", "doubled", "max |q(h) - q(h/2)| (rad)", "tolerance (rad)", "passed"],
                 "rows": [[plant.substeps, 2 * plant.substeps, check.max_change, check.tolerance, check.passed]]}],
        notes=[] if check.passed else ["the step-halving check failed: raise task.substeps"])


# ---------------------------------------------------------------------------------------------
# Figures (matplotlib through optilc.report.figures)
# ---------------------------------------------------------------------------------------------

def _decimate(t: np.ndarray, *arrays: np.ndarray):
    step = max(1, int(np.ceil(t.size / MAX_POINTS)))
    return (t[::step],) + tuple(a[::step] for a in arrays)


def _panels(figures, rows: int, *, height: float = 1.9):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(figures.FIGSIZE[0], 0.8 + height * rows), layout="constrained")
    return fig, fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def _per_joint_figure(figures, t: np.ndarray, series: dict, ylabel: str) -> str:
    """Signals (N, n) of several curves against time, one panel per joint (``ylabel`` has ``{i}``)."""
    n = next(iter(series.values())).shape[1]
    fig, axes = _panels(figures, n)
    for name, values in series.items():
        ts, vs = _decimate(t, values)
        for i, ax in enumerate(axes):
            ax.plot(ts, vs[:, i], linewidth=1.0, label=name)
    for i, ax in enumerate(axes):
        ax.set_ylabel(ylabel.format(i=i + 1))
        ax.grid(True, alpha=0.5)
    outside_legend(axes[0])
    axes[-1].set_xlabel("t (s)")
    return figures.figure_to_svg(fig)


def _estimates_figure(figures, series: dict, truth: np.ndarray) -> str:
    """theta_hat at the end of each trial against the true values (dashed), one panel per kind."""
    from matplotlib.ticker import MaxNLocator

    fig, axes = _panels(figures, 3, height=1.7)
    n = truth.size // 3
    for s, (name, values) in enumerate(series.items()):
        trials = np.arange(values.shape[0])
        for kind, ax in enumerate(axes):
            for joint in range(n):
                ax.plot(trials, values[:, 3 * joint + kind],
                        marker=figures.SERIES_MARKERS[s % len(figures.SERIES_MARKERS)], markersize=4, linewidth=1.0,
                        color=f"C{joint}", linestyle="-" if s == 0 else ":", label=f"{name}, joint {joint + 1}")
    for kind, ax in enumerate(axes):
        for joint in range(n):
            ax.axhline(truth[3 * joint + kind], color=f"C{joint}", linestyle="--", linewidth=0.8)
        ax.set_ylabel(f"{_THETA_NAMES[kind]}\n({_THETA_UNITS[kind]})", fontsize="small")
        ax.grid(True, alpha=0.5)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    outside_legend(axes[0], fontsize="x-small")
    axes[-1].set_xlabel("trial j (estimate at the end of the trial; dashed: true value)")
    return figures.figure_to_svg(fig)
