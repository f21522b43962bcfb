"""Report sections and summary.json parts of the verification studies of issue 4 (items 4, 5).

- the assumed-delay study (:mod:`optilc.studies.delay`): gain sweeps per assumed delay;
- the delay / Markov estimate from one excited trial (:mod:`optilc.studies.identification`);
- the Monte Carlo batch under non-repetitive noise and disturbances (:mod:`optilc.studies.monte_carlo`).

Each ``*_summary`` returns plain data for summary.json ``verification``; each ``*_section`` a
report section (the dict of :func:`optilc.report.model._section`) with its figures.
"""

from __future__ import annotations

import numpy as np

from optilc.report.sections import section as _section

__all__ = ["delay_study_section", "delay_study_summary", "identification_section", "identification_summary",
           "monte_carlo_section", "monte_carlo_summary"]


def _pair(r):
    return None if r is None or r.empty else [r.low, r.high]


def _range_text(r) -> str:
    return "none" if r.empty else f"({r.low:.4g}, {r.high:.4g})"


def _scalar(value):
    array = np.asarray(value, dtype=float)
    return float(array.reshape(-1)[0]) if array.size == 1 else array.tolist()


# ---------------------------------------------------------------------------------------------
# Delay study
# ---------------------------------------------------------------------------------------------

def delay_study_summary(study) -> dict:
    """summary.json ``verification.delay_study``."""
    return {
        "eta": study.eta, "relative_degree": study.relative_degree, "samples": study.samples,
        "trials": study.trials, "spacing": study.spacing, "gains": study.gains,
        "cases": [{
            "delay": c.delay, "too_short": c.too_short, "triangular": c.triangular,
            "first_markov": _scalar(c.first_markov),
            "eta_range_asymptotic": _pair(c.eta_range_asymptotic), "eta_range_monotone": _pair(c.eta_range_monotone),
            "asymptotic_far_end_spread": list(c.asymptotic_spread), "ill_conditioned": c.ill_conditioned,
            "deadbeat_gain": c.deadbeat_gain, "deadbeat_spectral_radius": c.deadbeat_spectral_radius,
            "deadbeat_max_singular_value": c.deadbeat_max_singular_value, "deadbeat_converges": c.deadbeat_converges,
            "spectral_radius_at_eta": c.eta_spectral_radius, "max_singular_value_at_eta": c.eta_max_singular_value,
            "error_norm": c.error_norm, "predicted_error_norm": c.predicted_error_norm,
            "feedforward_start": c.feedforward_start[:, 0] if c.feedforward_start.size else [],
            "spectral_radius": c.spectral_radius, "max_singular_value": c.max_singular_value,
            "statement": c.statement,
        } for c in study.cases],
    }


def delay_study_section(study, figures) -> dict:
    m = study.relative_degree
    rows = []
    for c in study.cases:
        kind = ("too short" if c.too_short else "true delay" if c.delay == m else "longer (H' not triangular)")
        verdict = ("no gain converges" if c.eta_range_asymptotic.empty else
                   "deadbeat converges" if c.deadbeat_converges else
                   "deadbeat diverges" if c.deadbeat_gain is not None else "-")
        spread = (f"{c.asymptotic_spread[0]:.4g} .. {c.asymptotic_spread[1]:.4g}" if c.ill_conditioned else
                  "well conditioned" if not c.eta_range_asymptotic.empty else "-")
        rows.append([c.delay, kind, _scalar(c.first_markov), _range_text(c.eta_range_asymptotic), spread,
                     _range_text(c.eta_range_monotone), c.deadbeat_gain,
                     None if c.deadbeat_gain is None else c.deadbeat_spectral_radius,
                     None if c.deadbeat_gain is None else c.deadbeat_max_singular_value, verdict])
    tables = [{"caption": f"Per assumed delay d (true relative degree m = {m}; window N - d of N = {study.samples})",
               "columns": ["d", "kind", "h_d", "rho < 1 for eta in", "far end under round-off", "||.||_2 < 1 for eta in",
                           "deadbeat 1/h_d", "rho at 1/h_d", "||.||_2 at 1/h_d", "verdict"], "rows": rows}]
    simulated = [c for c in study.cases if c.error_norm.size]
    if simulated:
        trial_rows = []
        for k in range(study.trials + 1):
            row = [k]
            for c in simulated:
                row += [c.error_norm[k], c.predicted_error_norm[k]]
            trial_rows.append(row)
        columns = ["trial"] + [f"{label} d = {c.delay}" for c in simulated for label in ("simulated", "lifted")]
        tables.append({"caption": f"Error 2-norm of P-type trials at eta = {study.eta:.4g} for each assumed delay "
                                  "(simulated loop and lifted-model prediction)", "columns": columns, "rows": trial_rows})
        ramps = [c for c in simulated if c.too_short]
        if ramps:
            tables.append({"caption": "u_ff(0) per trial for the too-short delays: it ramps by eta e_0(d) per trial, "
                                      "since no input reaches e(d)",
                           "columns": ["trial"] + [f"d = {c.delay}" for c in ramps],
                           "rows": [[k] + [float(c.feedforward_start[k, 0]) for c in ramps]
                                    for k in range(study.trials + 1)]})
    rho = {f"d = {c.delay}": c.spectral_radius for c in study.cases}
    sigma = {f"d = {c.delay}": c.max_singular_value for c in study.cases}
    ranges = {f"d = {c.delay}": (_pair(c.eta_range_asymptotic), _pair(c.eta_range_monotone)) for c in study.cases}
    figs = [{"title": "Gain sweep per assumed delay (design model)",
             "svg": figures.delay_sweep_figure(study.gains, rho, sigma, ranges=ranges, marks={"simulated eta": study.eta},
                                               log_gains=study.spacing == "log"),
             "caption": "Spectral radius (top) and largest singular value (bottom) of I - eta H' for each assumed "
                        "delay; the bars above the bound 1 mark each delay's admissible range (rho < 1 top, "
                        "||.||_2 < 1 bottom)."}]
    paragraphs = [
        "A P-type law that assumes delay d pairs u(t) with e(t + d), so it learns through H'_{ij} = h_{d+i-j} "
        "(ILC-NOTES section 2). Too short a delay leaves H' a zero diagonal and every eigenvalue of I - eta H' "
        "exactly 1; a longer one puts the first Markov parameters above the diagonal, and the admissible range "
        "must be computed from the spectrum of the non-triangular H'."]
    paragraphs += [c.statement[0].upper() + c.statement[1:] + "." for c in study.cases]
    notes = []
    if any(c.ill_conditioned for c in study.cases):
        notes.append("The spectrum of a non-triangular H' (a non-normal Toeplitz matrix) can be very sensitive: "
                     "round-off-level perturbations of H' (relative 1e-13, seeded, and its transpose) move the "
                     "far end of the rho < 1 range as the table shows. Only the singular-value range is a robust "
                     "statement there; a gain inside the rho range but outside the ||.||_2 range may grow a lot "
                     "before it converges.")
    return _section("delay-study", "Assumed-delay study", paragraphs=paragraphs, tables=tables, figures=figs,
                    notes=notes)


# ---------------------------------------------------------------------------------------------
# Identification from one trial
# ---------------------------------------------------------------------------------------------

def identification_summary(study) -> dict:
    """summary.json ``verification.identification``."""
    e = study.estimate
    return {
        "plant": study.plant, "excitation": study.excitation, "noise_std": study.noise_std, "seed": study.seed,
        "parameters": e.parameters, "confidence": e.confidence, "estimated_delay": e.delay,
        "true_delay": study.true_delay, "markov": e.markov, "standard_errors": e.standard_errors,
        "true_markov": study.true_markov, "interval_low": study.interval_low, "interval_high": study.interval_high,
        "covered": study.covered, "coverage": study.coverage, "significant": e.significant,
        "noise_std_estimated": e.noise_std, "condition_number": e.condition_number,
        "deadbeat_gain": study.deadbeat_gain, "deadbeat_standard_error": study.deadbeat_standard_error,
        "coloured_noise": study.coloured, "coloured_standard_errors": study.coloured_standard_errors,
        "coloured_delay": study.coloured_delay, "statement": study.statement,
    }


def identification_section(study, figures) -> dict:
    e = study.estimate
    rows = []
    siso = e.markov.shape[1:] == (1, 1)
    coloured = study.coloured_standard_errors
    for k in range(e.parameters):
        for o in range(e.markov.shape[1]):
            for i in range(e.markov.shape[2]):
                name = f"h_{k}" if siso else f"h_{k}[{o}, {i}]"
                row = [name, float(study.true_markov[k, o, i]), float(e.markov[k, o, i]),
                       float(e.standard_errors[k, o, i])]
                if coloured is not None:
                    row.append(float(coloured[k, o, i]))
                rows.append(row + [float(study.interval_low[k, o, i]), float(study.interval_high[k, o, i]),
                                   "yes" if e.significant[k, o, i] else "no",
                                   "yes" if study.covered[k, o, i] else "NO"])
    columns = ["parameter", "true", "estimate", "se (white noise)"] + (
        ["se (noise S n)"] if coloured is not None else []) + ["low", "high", "significant", "truth inside"]
    paragraphs = [study.statement, e.statement + "."]
    if study.deadbeat_gain is not None:
        paragraphs.append(f"The deadbeat gain of the estimated delay would be 1/h_{e.delay} = "
                          f"{study.deadbeat_gain:.4g} +/- {study.deadbeat_standard_error:.2g} (1 se, delta method), "
                          f"and P-type learning with that delay would need 0 < eta < 2/h_{e.delay} = "
                          f"{2 * study.deadbeat_gain:.4g} if H' were triangular.")
    notes = []
    if study.coloured and coloured is not None:
        notes.append("The loop has feedback: the noise reaching the measured output is S n (S the output "
                     "sensitivity), which is coloured. The intervals use the standard errors for that noise, "
                     "computed with the design model's S; the white-noise ones of least squares are shown beside.")
    elif study.coloured:
        notes.append("The loop has feedback: the noise reaching the measured output is S n (S the output "
                     "sensitivity), which is coloured, so the white-noise standard errors are approximate "
                     "(the coloured correction is computed for SISO loops only).")
    tables = [{"caption": f"Markov parameters of u_ff -> y: truth, estimate and {100 * e.confidence:.3g} % interval "
                          f"(estimate +/- {e.z:.3g} se)", "columns": columns, "rows": rows}]
    figs = []
    if siso:
        se = study.interval_standard_errors[:, 0, 0]
        figs.append({"title": "Estimated Markov parameters (one excited trial of the simulated loop)", "svg": figures.markov_estimate_figure(
            study.true_markov[:, 0, 0], e.markov[:, 0, 0], study.interval_low[:, 0, 0], study.interval_high[:, 0, 0],
            threshold=e.z * se),
            "caption": f"Estimate with its {100 * e.confidence:.3g} % interval and the true h_k; inside the grey band a "
                       "coefficient is not distinguishable from zero (it may be a small parameter hidden by the noise)."})
    return _section("identification", "Delay and Markov parameters from one recorded trial", paragraphs=paragraphs,
                    tables=tables, notes=notes, figures=figs)


# ---------------------------------------------------------------------------------------------
# Monte Carlo noise / disturbance study
# ---------------------------------------------------------------------------------------------

def monte_carlo_summary(study) -> dict:
    """summary.json ``verification.noise`` (the earlier keys first, then the new ones)."""
    p = study.prediction
    return {
        "runs": study.runs, "measured_rms_mean": study.measured_rms_mean, "measured_rms_low": study.measured_rms_low,
        "measured_rms_high": study.measured_rms_high, "predicted_rms": study.predicted_rms,
        "noise_free_rms": study.noise_free_rms, "amplification": study.amplification,
        "true_rms_mean": study.true_rms_mean, "predicted_true_rms": study.predicted_true_rms,
        "sources": p.sources, "measured_variance": study.measured_variance, "true_variance": study.true_variance,
        "predicted_variance": study.predicted_variance, "predicted_true_variance": study.predicted_true_variance,
        "stationary_variance": study.stationary_variance, "stationary_true_variance": study.stationary_true_variance,
        "band_low": study.band_low, "band_high": study.band_high, "band_coverage": study.band_coverage,
        "mean_measured_variance": float(np.mean(study.measured_variance)),
        "mean_predicted_variance": float(np.mean(study.predicted_variance)),
        "mean_true_variance": float(np.mean(study.true_variance)),
        "mean_predicted_true_variance": float(np.mean(study.predicted_true_variance)),
    }


def monte_carlo_section(study, figures, spec, *, linearised: bool = False) -> dict:
    p = study.prediction
    noise = spec.verify.noise
    sources = [f"measurement noise std {noise.output_std:g}"] if noise.output_std > 0 else []
    colour = "white" if noise.disturbance_pole == 0 else f"first-order, pole {noise.disturbance_pole:g}"
    if noise.output_disturbance_std > 0:
        sources.append(f"output disturbance std {noise.output_disturbance_std:g} ({colour})")
    if noise.input_disturbance_std > 0:
        sources.append(f"input disturbance std {noise.input_disturbance_std:g} ({colour})")
    trials = study.measured_rms_mean.size
    last = trials - 1
    paragraphs = [
        f"{study.runs} seeded runs of {last} learning trials with {', '.join(sources)}, new in every trial. "
        f"The measured error the law sees settles at an RMS of {study.measured_rms_mean[-1]:.4g} (mean over runs, "
        f"last trial; 90 % band {study.measured_rms_low[-1]:.4g} to {study.measured_rms_high[-1]:.4g}) against the "
        f"predicted stationary {study.predicted_rms:.4g}; the true error r - y at {study.true_rms_mean[-1]:.4g} "
        f"against {study.predicted_true_rms:.4g}. Learning amplifies the measured-error variance by "
        f"{study.amplification:.3g} (trace ratio); lower gains amplify less and converge slower.",
        "Prediction (ILC-NOTES section 5): the measured error carries w_m = -S (v + G d + n) (S the output "
        "sensitivity, G the plant, v, d the trial-varying disturbances, n the sensor noise), the true error "
        "w_t = -S (v + G d) + (I - S) n. With W_m, W_t their covariances on the window, Sigma_u = M Sigma_u M' + "
        "B W_m B' (M = Q (I - A H), B = Q A), Sigma_m = H Sigma_u H' + W_m and Sigma_t = H Sigma_u H' + W_t. "
        f"The profile below uses the covariance after the {last} trials (the transient sum), the dashed line the "
        "stationary one.",
        f"Variance profile of the last trial, mean over the window: measured error {np.mean(study.measured_variance):.4g} "
        f"against predicted {np.mean(study.predicted_variance):.4g}; true error {np.mean(study.true_variance):.4g} "
        f"against {np.mean(study.predicted_true_variance):.4g}. {100 * study.band_coverage:.3g} % of the window "
        f"samples fall in the {100 * 0.9:.3g} % chi-square band.",
    ]
    rows = [[name, value] for name, value in p.sources.items()]
    rows += [["trace W_m (measured)", float(np.trace(p.W_measured))], ["trace W_t (true)", float(np.trace(p.W_true))],
             ["spectral radius of the iteration", p.spectral_radius]]
    predicted = np.full(trials, study.predicted_rms)
    figs = [
        {"title": "Error RMS per trial (design model, Monte Carlo runs)", "svg": figures.error_norm_figure(
            {"measured, Monte Carlo mean": study.measured_rms_mean, "measured, 95 % quantile": study.measured_rms_high,
             "measured, 5 % quantile": study.measured_rms_low, "measured, predicted stationary": predicted,
             "true error r - y, Monte Carlo mean": study.true_rms_mean,
             "true, predicted stationary": np.full(trials, study.predicted_true_rms),
             "without noise": study.noise_free_rms}, ylabel="error RMS over the window"),
         "caption": "The repetitive error is learned away; what remains is the floor the covariance predicts."},
        {"title": "Variance profile of the measured error (design model, last trial)", "svg": figures.variance_profile_figure(
            study.window_times, {"Monte Carlo, measured error": study.measured_variance}, study.predicted_variance,
            band=(study.band_low, study.band_high), stationary=study.stationary_variance,
            ylabel="variance of e_measured(t)"),
         "caption": "Per-sample variance over the runs (about the noise-free run) against diag(Sigma_m); the "
                    "shaded band holds the estimate with 90 % probability per sample if the prediction is right."},
        {"title": "Variance profile of the true error (design model, last trial)", "svg": figures.variance_profile_figure(
            study.window_times, {"Monte Carlo, true error": study.true_variance}, study.predicted_true_variance,
            stationary=study.stationary_true_variance, ylabel="variance of e(t) = r(t) - y(t)"),
         "caption": "The true error differs from the measured one by the sensor noise n: its covariance has "
                    "W_t in place of W_m."},
    ]
    notes = []
    if linearised:
        notes.append("The plant is non-linear: the prediction is that of its linearisation at the initial state, "
                     "so it holds only as far as the trials stay near it.")
    return _section("noise", "Non-repetitive noise and disturbances: prediction and Monte Carlo",
                    paragraphs=paragraphs, figures=figs, notes=notes,
                    tables=[{"caption": "Sources as they reach the measured error (trace over the window)",
                             "columns": ["quantity", "value"], "rows": rows}])
