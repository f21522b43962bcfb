"""The HTML sections of a design report that :func:`optilc.report.model.build` assembles:
design, pre-filter, certificate, synthesis, plant set, noise, drawn plants, parameterised
feed-forward and verification runs, with the few summaries they share with summary.json."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from optilc.report.sections import section as _section

if TYPE_CHECKING:
    from optilc.report.model import Verification


# ---------------------------------------------------------------------------------------------
# HTML sections
# ---------------------------------------------------------------------------------------------


def _signal_text(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        return "; ".join(_signal_text(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    text = getattr(value, "text", None)
    return text if text is not None else f"CSV {value.csv} (column {value.column})"


def _task_rows(design) -> list:
    """Reference and disturbances: signals of t, or a robot's motion and torque disturbance."""
    spec = design.spec
    if design.trajectory is not None:
        motion = design.trajectory
        return [["reference", f"minimum-jerk motion through {motion.waypoints.shape[0]} waypoints "
                              f"({motion.duration:g} s), every trial starting on it"],
                ["output disturbance", "none"],
                ["input disturbance", "torque d(t) of M q'' + C q' + G + F + d = u: "
                                      + _signal_text(spec.plant.disturbance)]]
    return [["reference", _signal_text(spec.task.reference)],
            ["output disturbance", _signal_text(spec.task.disturbance.output)],
            ["input disturbance", _signal_text(spec.task.disturbance.input)]]


def _design_section(design, *, actual: str | None = None) -> dict:
    """What was designed; ``actual`` describes the plant the second run used when it is not a spec plant."""
    spec, loop = design.spec, design.loop
    feedback = loop.feedback.description if loop.feedback is not None else "none (open loop)"
    parameters = ", ".join(f"{k} = {_short(v)}" for k, v in design.law.parameters().items())
    rows = [
        ["plant", loop.plant.description],
        ["feedback K", feedback],
        ["structure", _structure_text(loop)],
        ["actuator", "none (input applied as commanded)" if getattr(loop, "actuator", None) is None
         else loop.actuator.description],
        ["sample time", f"{loop.dt:g} s"],
        ["trial length", f"{design.t.size} samples ({design.t[-1]:g} s)"],
        *_task_rows(design),
        ["measurement noise", f"std {spec.verify.noise.output_std:g}, seed {spec.verify.noise.seed}"],
        ["learning law", design.law.name],
        ["law parameters", parameters],
        ["verification trials", str(design.trials)],
        ["actual plant", actual or (design.actual_loop.plant.description if design.actual_loop
                                    else "none (design model only)")],
    ]
    paragraphs = [spec.description] if spec.description else []
    if loop.nonlinear_plant and hasattr(loop.plant, "rhs"):
        paragraphs.append(_ode_plant_text(loop.plant))
    return _section("design", "Design", paragraphs=paragraphs,
                    tables=[{"caption": "What was designed", "columns": ["item", "value"], "rows": rows}])


def _ode_plant_text(plant) -> str:
    """The equations of a non-linear plant as the spec gave them, and what the analysis uses."""
    states = "; ".join(f"{name}' = {expression.text}" if plant.continuous else f"{name}(k+1) = {expression.text}"
                       for name, expression in zip(plant.state_names, plant.rhs))
    outputs = "; ".join(f"{name} = {expression.text}" for name, expression in
                        zip(plant.output_names, plant.output_expressions))
    parameters = ", ".join(f"{name} = {value:g}" for name, value in plant.parameters.items()) or "none"
    return (f"Non-linear plant: {states}; outputs {outputs}; parameters {parameters}; initial state "
            f"{', '.join(f'{n} = {v:g}' for n, v in zip(plant.state_names, plant.initial_state))}. "
            "The learning laws and the certificate use its linearisation at the initial state with zero "
            "input (exact CasADi Jacobians of the one-sample map); every trial runs the non-linear plant.")


def _structure_text(loop) -> str:
    if loop.uses_error_rate:
        return "feedforward: u = u_l + u_c + L z, z = e' + a e (u_l learned between trials, u_c within)"
    if loop.structure == "prefilter":
        return "prefilter (Fig. 5.2a): s = Q r + rho, u = K (s - y); the law learns rho"
    return (f"{loop.structure}: u = u_ff + K (r - y)" if loop.feedback is not None
            else f"{loop.structure}: u = u_ff")


def _active_constraints(history) -> list | None:
    """Per trial, the bounds active in the update that produced it (laws that report them)."""
    if not history.params or not any(isinstance(p, dict) and "active" in p for p in history.params):
        return None
    return [dict(p.get("active", {})) if isinstance(p, dict) else {} for p in history.params]


def _prefilter_section(design, data: dict, history, figures) -> dict:
    """Why the pre-filter structure, what Q is, and cond(H) of G against that of T (computed)."""
    rows = [
        ["Q(s)", "Ke (alpha s + 1) / (beta s + 1)" if data["beta"] > 0 else "Ke (a pure gain)"],
        ["alpha, beta", f"{data['alpha']:g} s, {data['beta']:g} s"],
        ["discretisation", f"{data['method']} at dt = {design.loop.dt:g} s"],
        ["position error e_p = 1 - T(1)", ", ".join(f"{v:.4g}" for v in data["position_error"])],
        ["Ke", ", ".join(f"{v:.4g}" for v in data["gain"])
         + (" (auto: 1 / (1 - e_p))" if data["gain_source"] == "auto" else " (given)")],
        ["largest pole magnitude of G / of the closed loop",
         f"{data['open_loop_pole_radius']:.4g} / {data['closed_loop_pole_radius']:.4g}"],
        ["cond(H) of the open-loop plant G", _finite(data["open_loop_condition"])],
        ["cond(H) of T = (I + G K)^-1 G K (learned on)", _finite(data["learned_condition"])],
    ]
    unstable = ("The plant is open-loop unstable (a pole outside the unit circle), so its own lifted H is badly "
                "conditioned and learning on it directly would be fragile; " if data["open_loop_unstable"] else "")
    paragraphs = [
        "Structure: set-point pre-filter (Fig. 5.2a of [SA], ILC-NOTES section 6). The loop tracks the "
        "set-point s = Q r + rho, u = K (s - y - n); the law learns the reference correction rho from the task "
        "error e = r - y, through the complementary sensitivity T = (I + G K)^-1 G K.",
        unstable + "here learning acts through the stabilised loop T instead (both condition numbers below are "
        "computed on the lifted matrices of this trial length).",
        "Learned actions are tied to K: learning changes only the set-point, and the plant input is always K "
        "applied to the loop error, so u can only be what K makes of s - y. The error converges to zero only "
        "where T is invertible on the learning window (its first Markov block non-singular), and a faster or "
        "different input than K produces from the set-point cannot be learned.",
    ]
    if not data["computed"]:
        paragraphs.append("The trial is too long for dense condition numbers (DESIGN.md numerical rules): "
                          "they are not computed.")
    first, last = history.trials[0], history.trials[-1]
    k = len(history.trials) - 1
    figs = [{"title": "Reference, pre-filtered and learned set-point (design model)", "svg": figures.tracking_figure(
        history.t, history.reference, {"Q r (trial 0 set-point)": first.setpoint,
                                       f"learned set-point s = Q r + rho (trial {k})": last.setpoint,
                                       f"output y (trial {k})": last.y}),
             "caption": "The reference r (dashed), what the pre-filter makes of it, the set-point learning arrived "
                        "at, and the output it produces."}]
    return _section("prefilter", "Pre-filter structure", paragraphs=paragraphs, figures=figs,
                    tables=[{"caption": "Set-point pre-filter and conditioning", "columns": ["item", "value"],
                             "rows": rows}])


def _short(value) -> str:
    """A law parameter or synthesis value as text: 4 digits, "none", long lists collapsed, dicts flattened."""
    if value is None:
        return "none"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4g}"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, dict):
        return "{" + "; ".join(f"{k}: {_short(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple, np.ndarray)):
        items = np.asarray(value, dtype=object).reshape(-1).tolist() if np.ndim(value) > 1 else list(value)
        if len(items) > 6:
            return (f"[{', '.join(_short(v) for v in items[:3])}, ..., {_short(items[-1])}] "
                    f"({len(items)} values)")
        return "[" + ", ".join(_short(v) for v in items) + "]"
    return str(value)


def _axis_names(design, history) -> dict:
    """Axis labels with the spec's ``units``: output, error and input channel names, the norm, the time unit."""
    units = design.spec.units
    ny = history.reference.shape[1]
    outputs = units.labels("output", ny)
    single = units.outputs[0] if units.outputs is not None and len(set(units.outputs)) == 1 else None
    return {"output": outputs, "time": units.time,
            "error": None if outputs is None else [name.replace("output", "error e", 1) for name in outputs],
            # In the pre-filter structure the learned rho (output units) and u share the axes: no unit.
            "input": None if design.loop.structure == "prefilter" else units.labels("input", design.loop.nu),
            "norm": "error 2-norm" + (f" [{single}]" if single else "")}


def _error_curves(history) -> dict:
    """e(t) of trial 0, a middle trial and the last trial (fewer when there are fewer trials)."""
    last = len(history.trials) - 1
    picks = sorted({0, last // 2, last})
    return {f"trial {k}": history.trials[k].e for k in picks}


def _rate_lines(certificate, label: str, norms) -> dict:
    """The reference lines of an error-norm plot and the caption that says what they are.

    Returns ``{"lines": {label: rate}, "guides": {label: (K+1,) values}, "caption": str}``: the
    certified bound sigma^k where ||M||_2 < 1 bounds the error (dashed), rho^k as an asymptotic
    rate (dotted), and the observed rate drawn over the trials it was measured on (dash-dotted).
    """
    from optilc.studies.review_signals import decay_region, observed_rate

    nominal = certificate.nominal or certificate.convergence
    on_design = label == "design model"
    which = nominal if on_design else certificate.convergence
    model = "design model" if on_design or not certificate.per_plant else "plant set"
    lines, words = {}, []
    if on_design or certificate.per_plant:
        if which.domain == "error" and which.monotone:
            lines[f"certified bound sigma^k ({model})"] = which.max_singular_value
            words.append(f"the certified bound sigma^k of the {model} (every trial must stay under it)")
        if np.isfinite(which.spectral_radius):
            lines[f"asymptotic rate rho^k ({model}, not a bound)"] = which.spectral_radius
            words.append(f"rho^k, the asymptotic rate of the {model} (not a bound)")
    n = np.asarray(norms, dtype=float)
    guides = {}
    region = decay_region(n)
    if region is not None:
        p, q = region
        rate = observed_rate(n)
        guide = np.full(n.size, np.nan)
        guide[p:q + 1] = n[-1] + (n[p] - n[-1]) * rate ** np.arange(q - p + 1)
        guides[f"observed rate: {rate:.3g} per trial (trials {p}-{q})"] = guide
        words.append("the observed rate over the trials it was measured on")
    styles = ["dashed", "dotted", "dash-dotted"]
    caption = f"2-norm of the trial error on the {label} (log scale)" + (
        ". Grey lines, in order: " + "; ".join(f"{styles[i]}: {w}" for i, w in enumerate(words)) + "." if words
        else "; no rate was certified or measured.")
    return {"lines": lines, "guides": guides, "caption": caption}


#: Attributes of synthesis results copied into summary.json (when present).
_SYNTHESIS_FIELDS = ("eta", "rate", "bound", "objective", "lower", "solver", "status", "solve_time", "iterations",
                     "solves", "structure", "bandwidth", "noise_term", "noise_weight", "accuracy", "samples",
                     "bound_form", "robust", "sigma_m", "noise_amplification", "taps", "offsets",
                     "bound_fine_grid", "F")


def _synthesis_summary(result) -> dict:
    out = {"result": type(result).__name__}
    for name in _SYNTHESIS_FIELDS:
        value = getattr(result, name, None)
        if value is not None and (np.ndim(value) == 0 or np.size(value) <= 400):
            out[name] = value
    worst = getattr(result, "sampled_worst_case", None)
    if worst is not None:
        out["sampled_worst_case"] = {k: getattr(worst, k) for k in ("spectral_radius", "max_singular_value", "samples")
                                     if hasattr(worst, k)}
    return out


def _synthesis_section(result) -> dict:
    summary = _synthesis_summary(result)
    rows = [[name, _short(value) if np.ndim(value) == 0 else _short_matrix(value)]
            for name, value in summary.items() if name not in ("result", "taps", "offsets", "solve_time")]
    tradeoff = getattr(result, "tradeoff", None)
    paragraphs = [f"The learning gains were synthesised by {summary['result']}"
                  + (f" with {summary['solver']} (status {summary.get('status')}; its time is under the run "
                     "times at the top of the page)" if "solver" in summary else "")
                  + ". Its own bound is listed here; the certificate section recomputes the iteration "
                    "on every plant in numpy."]
    tables = [{"caption": "Synthesis result", "columns": ["quantity", "value"], "rows": rows}]
    figures_ = []
    if tradeoff:
        from optilc.report import figures

        points = np.asarray([[float(x) for x in point[:3]] for point in tradeoff])
        tables.append({"caption": "Rate / noise trade-off (target dynamics F = lambda I)",
                       "columns": ["lambda", "robust rate bound", "noise amplification"], "rows": points.tolist()})
        figures_.append({"title": "Rate against noise amplification (synthesis over the plant set)",
                         "svg": figures.gain_sweep_figure(points[:, 0], {"robust rate bound": points[:, 1],
                                                                          "noise amplification / 2": points[:, 2] / 2},
                                                          xlabel="target eigenvalue lambda"),
                         "caption": "Faster target dynamics (small lambda) amplify trial-to-trial noise more."})
    return _section("synthesis", "Synthesis", paragraphs=paragraphs, tables=tables, figures=figures_)


def _plant_set_section(certificate, figures) -> dict:
    labels = [label if len(label) < 40 else label[:37] + "..." for label, _, _ in certificate.per_plant]
    rho = np.array([row[1] for row in certificate.per_plant])
    sigma = np.array([row[2] for row in certificate.per_plant])
    rows = [[label, _finite(r), s_] for (label, r, s_) in certificate.per_plant]
    bars = {"spectral radius": rho, "max singular value": sigma} if np.all(np.isfinite(rho)) else \
        {"max singular value": sigma}  # a long trial's rho may be not computed (rho <= ||M||_2 >= 1 proves nothing)
    return _section(
        "plant-set", "Certificate over the plant set",
        paragraphs=[f"The set: {certificate.set_description}. The law's iteration is recomputed on every covered "
                    "plant; the certificate's spectral radius and singular value are the worst of these."],
        tables=[{"caption": "Per plant (recomputed in numpy)", "columns": ["plant", "spectral radius",
                                                                          "max singular value"], "rows": rows}],
        figures=[{"title": "Per-plant rates (design model and covered plants)", "svg": figures.rate_bars_figure(
            labels, bars),
            "caption": "Bars below the dashed line converge; below it for the singular value, monotonically."}])


def _noise_section(noise, figures) -> dict:
    trials = noise.measured_rms_mean.size
    predicted = np.full(trials, noise.predicted_rms)
    return _section(
        "noise", "Non-repetitive noise: prediction and Monte Carlo",
        paragraphs=[f"{noise.runs} seeded runs with new measurement noise every trial. The measured error the law "
                    f"sees settles at an RMS of {noise.measured_rms_mean[-1]:.4g} (mean over runs, last trial; 90 % "
                    f"band {noise.measured_rms_low[-1]:.4g} to {noise.measured_rms_high[-1]:.4g}) against the "
                    f"predicted stationary {noise.predicted_rms:.4g} (ILC-NOTES section 5, Sigma_u = (I - A H) "
                    f"Sigma_u (I - A H)' + A W A', Sigma_e = H Sigma_u H' + W, with W the sensor noise as it "
                    f"reaches the measured error). Learning amplifies the noise by {noise.amplification:.3g} "
                    "(trace ratio); lower gains amplify less and converge slower."],
        figures=[{"title": "Measured error RMS per trial (design model, noise runs)", "svg": figures.error_norm_figure(
            {"Monte Carlo mean": noise.measured_rms_mean, "95 % quantile": noise.measured_rms_high,
             "5 % quantile": noise.measured_rms_low, "predicted stationary": predicted,
             "without noise": noise.noise_free_rms}, ylabel="measured error RMS over the window"),
            "caption": "The repetitive error is learned away; what remains is the noise floor the covariance predicts."}])


def _drawn_summary(histories) -> dict:
    norms = np.stack([h.error_norm for h in histories])
    return {"plants": len(histories), "error_norm_min": norms.min(axis=0), "error_norm_median": np.median(norms, axis=0),
            "error_norm_max": norms.max(axis=0), "final_error_norm": norms[:, -1]}


def _drawn_section(histories, certificate, figures) -> dict:
    data = _drawn_summary(histories)
    trials = len(histories[0].trials) - 1
    ratio = (data["error_norm_max"][-1] / data["error_norm_max"][0]) ** (1 / max(trials, 1))
    rho = certificate.spectral_radius
    against = (f" against the certified worst-case spectral radius {rho:.4g}" if np.isfinite(rho) else
               " (no lifted certificate covers these plants: they are verified by the trials only)")
    return _section(
        "drawn-plants", "Verification on plants drawn from the set",
        paragraphs=[f"{data['plants']} plants drawn (seeded) from the uncertainty set, {trials} trials each. Final error "
                    f"2-norm from {data['final_error_norm'].min():.4g} to {data['final_error_norm'].max():.4g}; the "
                    f"worst plant's mean rate per trial {ratio:.4g}{against}."],
        figures=[{"title": "Spread of the error norm over the drawn plants", "svg": figures.error_norm_figure(
            {"max over plants": data["error_norm_max"], "median": data["error_norm_median"],
             "min over plants": data["error_norm_min"]}, rate=rho if np.isfinite(rho) else None,
            rate_label="worst-case spectral radius"),
            "caption": "Per-trial error 2-norm: the band of all drawn plants."}])


def _parameterised_section(design, certificate, run: Verification, generalisation, data: dict) -> dict:
    law, history = design.law, run.history
    part, verified = data["design"], data["verification"]
    iteration = certificate.parameter_iteration
    theta = part["theta"]
    basis_rows = [[i, name, None if theta is None else float(theta[i])] for i, name in enumerate(law.names)]
    iteration_rows = [
        ["spectral radius of the parameter iteration M", part["parameter_spectral_radius"]],
        ["||M||_2", part["parameter_max_singular_value"]],
        ["rank of Psi / columns", f"{part['basis_rank']} / {part['basis_columns']}"],
        ["condition number of Psi", _finite(part["basis_condition_number"])],
        ["predicted limit error 2-norm (fixed point)", part["predicted_limit_error_norm"]],
        ["best error 2-norm reachable in span(Psi)", part["best_reachable_error_norm"]],
        ["simulated final error 2-norm", history.error_norm[-1]],
    ]
    final = verified["final_error"]
    measure_rows = [["sum of squares  sum_t e(t)^2", final["sum_of_squares"]],
                    ["mean square  (1/N) sum_t e(t)^2", final["mean_square"]],
                    ["2-norm  sqrt(sum_t e(t)^2)", final["norm"]]]
    tables = [
        {"caption": "Basis regressors and the learned parameters (last trial)", "columns": ["#", "regressor", "theta"],
         "rows": basis_rows},
        {"caption": "Parameter iteration theta_(k+1) = M theta_k + c (unconstrained, design model)",
         "columns": ["quantity", "value"], "rows": iteration_rows},
        {"caption": f"Error measures of the last trial (trial {len(history.trials) - 1}; N = {design.t.size} samples)",
         "columns": ["measure", "value"], "rows": measure_rows},
    ]
    paragraphs = [
        f"The feed-forward is u_ff = Psi theta with {part['basis_columns']} regressors. Every trial the "
        f"{law.target.name} target u_des = u_k + A e_k is fitted by "
        + ("constrained least squares (OSQP, warm-started)" if law.bounds is not None else "least squares")
        + (f" with ridge weight {law.regularisation:g}" if law.regularisation > 0 else "") + "."]
    notes = []
    if iteration.basis_rank < iteration.basis_columns:
        notes.append(f"Psi is rank-deficient (rank {iteration.basis_rank} of {iteration.basis_columns} columns): "
                     "theta is not unique; the fit takes the minimum-norm solution"
                     + ("" if law.regularisation > 0 else " (set learning.regularisation to regularise)") + ".")
    published = verified["published"]
    if published is not None:
        ratio = published["ratio_to_sum_of_squares"]
        tables.append({"caption": f"Published result: {published['source']}", "columns": ["quantity", "value"],
                       "rows": [["published final error", published["final_error"]],
                                ["its measure", published["measure"]],
                                ["ours: sum of squares", final["sum_of_squares"]],
                                ["published / our sum of squares", ratio]]})
        if design.spec.verify.published.note:
            paragraphs.append(design.spec.verify.published.note)
    if law.bounds is not None and verified["active_constraints"]:
        rows = [[k, ", ".join(f"{g}: {c}" for g, c in active.items() if c) or "none"]
                for k, active in enumerate(verified["active_constraints"])]
        tables.append({"caption": "Active constraints of the fit that produced each trial's feed-forward",
                       "columns": ["trial", "active bounds (count)"], "rows": rows})
    if generalisation:
        rows = [[g.label, g.error_norm, g.error_rms, g.error_max, g.baseline_error_norm] for g in generalisation]
        tables.append({"caption": "Generalisation: the last theta applied to other tasks, without learning",
                       "columns": ["task", "error 2-norm", "error RMS", "error max", "without feed-forward"],
                       "rows": rows})
    return _section("parameterised", "Parameterised feed-forward", paragraphs=paragraphs, tables=tables, notes=notes)


def _finite(value: float):
    """A number for a table cell, or "not computed"."""
    return value if np.isfinite(value) else "not computed"


def _short_matrix(value, *, missing: str = "not computed") -> str:
    """A small matrix as ``[a, b; c, d]`` (4 digits); larger ones by their size and largest entry."""
    if value is None:
        return missing
    array = np.atleast_2d(np.asarray(value, dtype=float))
    if array.size == 1:
        return f"{array.item():.4g}"
    if array.size > 16:
        return f"{array.shape[0]} x {array.shape[1]} matrix, largest |entry| {np.max(np.abs(array)):.4g}"
    return "[" + "; ".join(", ".join(f"{x:.4g}" for x in row) for row in array) + "]"


def _input_curves(design, h, last: int) -> dict:
    """The last trial's input signals for the inputs figure, by loop structure."""
    record = h.trials[-1]
    if design.loop.structure == "prefilter":
        return {f"rho, set-point correction (trial {last})": record.u_ff,
                f"plant input u = K (s - y) (trial {last})": record.u_fb}
    curves = {f"u_ff (trial {last})": record.u_ff, f"u_fb (trial {last})": record.u_fb}
    if design.loop.actuator is not None and record.u_applied is not None:
        curves[f"applied by the actuator (trial {last})"] = record.u_applied
    return curves


def _prediction_label(law) -> str:
    """What the predicted error norms come from: the lifted model, or the non-linear design model."""
    return "design-model prediction (non-linear)" if getattr(law, "nonlinear", False) else "lifted-model prediction"


def _verification_section(design, certificate, run: Verification, figures, index: int) -> dict:
    h, a = run.history, run.assessment
    trials = np.arange(len(h.trials))
    rows = []
    for k in trials:
        rows.append([int(k), h.error_norm[k], a.predicted_error_norm[k], h.error_rms[k], h.error_max[k],
                     h.feedback_norm[k], a.ratios[k - 1] if k > 0 else None])
    # (rate is None for certificates without a lifted model: no geometric-decay line is drawn.)
    rate = certificate.spectral_radius if np.isfinite(certificate.spectral_radius) else None
    last = len(h.trials) - 1
    names = _axis_names(design, h)
    rates = _rate_lines(certificate, run.label, h.error_norm)
    figs = [
        {"title": f"Error norm per trial ({run.label})", "svg": figures.error_norm_figure(
            {f"simulated ({run.label})": h.error_norm, _prediction_label(design.law): a.predicted_error_norm},
            lines=rates["lines"], guides=rates["guides"], ylabel=names["norm"]),
         "caption": rates["caption"]},
        {"title": f"Reference and output ({run.label})", "svg": figures.tracking_figure(
            h.t, h.reference, {"trial 0": h.trials[0].y, f"trial {last}": h.trials[-1].y},
            channel_names=names["output"], time_unit=names["time"]),
         "caption": "Reference (dashed) and plant output in the first and the last trial."},
        {"title": f"Error e(t) in the first, a middle and the last trial ({run.label})",
         "svg": figures.inputs_figure(h.t, _error_curves(h), ylabel="error e = r - y", channel_names=names["error"],
                                      time_unit=names["time"]),
         "caption": f"Tracking error against time on the {run.label}: where in the trial the error is, and what "
                    "learning leaves of it (the samples before the assumed delay cannot change)."},
        {"title": f"Inputs of the last trial ({run.label})", "svg": figures.inputs_figure(
            h.t, _input_curves(design, h, last), channel_names=names["input"], time_unit=names["time"]),
         "caption": ("Learned feed-forward and remaining feedback input." if design.loop.structure != "prefilter"
                     else "Learned set-point correction rho and the plant input K makes of it.")
         + (" With actuator limits, the input the actuator applied to the plant is drawn too."
            if design.loop.actuator is not None and design.loop.structure != "prefilter" else "")},
    ]
    active = _active_constraints(h)
    tables_extra = []
    if active is not None and any(any(groups.values()) for groups in active):
        notes_extra = ["Bounds were active: the lifted-model prediction is that of the unconstrained law, so the "
                       "simulated error stalls above it where the bounds bind."]
    else:
        notes_extra = []
    if active is not None:
        tables_extra.append({"caption": "Active bounds of the update that produced each trial's feed-forward",
                             "columns": ["trial", "active bounds (count)"],
                             "rows": [[k, ", ".join(f"{g}: {c}" for g, c in groups.items() if c) or "none"]
                                      for k, groups in enumerate(active)]})
    feedback_text = ("no feedback controller" if design.loop.feedback is None else
                     f"feedback input 2-norm {h.feedback_norm[0]:.4g} -> {h.feedback_norm[-1]:.4g} "
                     f"(ratio {a.feedback_reduction:.3g})")
    paragraphs = [
        f"{last} learning trials on the {run.label}. Error 2-norm {h.error_norm[0]:.4g} in trial 0 and "
        f"{h.error_norm[-1]:.4g} in trial {last}; {feedback_text}.",
        f"Largest deviation of the simulated error norms from the {_prediction_label(design.law)}: "
        f"{a.prediction_deviation:.3g} of the trial-0 norm; predicted limit error norm "
        + (f"{a.limit_error_norm:.4g}." if np.isfinite(a.limit_error_norm) else
           "not computed (no dense lifted fixed point for this law or trial length)."),
    ]
    notes = list(notes_extra)
    eigenvalues = certificate.convergence.eigenvalues
    distinct = np.unique(np.round(eigenvalues, 9)).size if eigenvalues.size else 0
    final = a.ratios[-1] if last > 0 else float("nan")
    noisy = design.spec.verify.noise.output_std > 0
    if (last > 0 and not noisy and certificate.convergence.asymptotic and 0 < distinct < eigenvalues.size
            and final > 1.05 * rate):
        notes.append(f"The last per-trial ratio is {final:.4g} against the spectral radius {rate:.4g}: with a "
                     "block-triangular Toeplitz H each eigenvalue repeats once per sample (Jordan blocks), so the "
                     "norm ratio approaches rho only slowly, like rho (1 + p/k); the first learnable sample "
                     "contracts at rho from the first trial.")
    if noisy:
        notes.append("Measurement noise is new in every trial: the error does not go to zero but to a "
                     "noise floor, so the prediction (noise-free) and the simulation part ways there.")
    return _section(f"verification-{index}", f"Verification on the {run.label}", paragraphs=paragraphs,
                    notes=notes, figures=figs,
                    tables=[{"caption": "Per trial (trial 0: before learning)",
                             "columns": ["trial", "error 2-norm", "predicted", "error RMS", "error max",
                                         "feedback 2-norm", "ratio to previous"], "rows": rows}, *tables_extra])
