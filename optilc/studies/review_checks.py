"""The checks of the design review (:mod:`optilc.studies.design_review`), one function per check.

Each returns :class:`~optilc.studies.design_review.Finding` objects; none simulates or solves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optilc.studies.review_signals import alternation, high_frequency_share, observed_rate, stall_point

__all__ = ["Finding", "Thresholds", "chatter_findings", "convergence_findings", "feedback_findings", "growth_finding", "oscillation_findings",
           "peak_findings", "rate_finding", "stall_finding", "zero_findings"]


#: Laws that invert the design map (their input follows its zeros).
INVERTING_LAWS = frozenset({"lifted", "norm_optimal", "constrained", "target", "fir", "newton", "parameterised",
                            "model_inverse"})
#: SISO laws with one gain per sample, whose iteration I - H A has the eigenvalues 1 - lambda(H A).
PER_SAMPLE_LAWS = frozenset({"p_type", "robust_eta"})


@dataclass(frozen=True)
class Thresholds:
    """What the checks hold the design against (docs/review.md explains each).

    Attributes
    ----------
    growth_warn, growth_fail : float
        ``max_k ||e_k|| / ||e_0||`` above which the transient growth warns / fails.
    rate_margin : float
        Observed per-trial rate above the certified figure by more than this (absolute) warns.
    stall_fraction : float
        The error stalls when it stops falling (last ratio above ``stall_ratio``) above this
        fraction of trial 0.
    stall_ratio : float
    chatter_share_warn, chatter_share_fail : float
        Share of the learned or total input's energy above half the Nyquist frequency.
    alternation_fail : float
        Share of samples where the input's slope changes sign; with ``chatter_share_fail`` a fail.
    feedback_growth_warn, feedback_growth_fail : float
        Final feedback-input 2-norm over trial 0's.
    peak_warn, peak_fail : float
        Final plant-input peak over trial 0's.
    limit_fraction : float
        A peak within this fraction of an actuator limit counts as reaching it.
    near_unit_circle : float
        A zero with ``|z|`` at least this is near the unit circle.
    """

    growth_warn: float = 1.05
    growth_fail: float = 10.0
    rate_margin: float = 0.25
    stall_fraction: float = 0.05
    stall_ratio: float = 0.9
    chatter_share_warn: float = 0.25
    chatter_share_fail: float = 0.5
    alternation_fail: float = 0.5
    feedback_growth_warn: float = 2.0
    feedback_growth_fail: float = 10.0
    peak_warn: float = 3.0
    peak_fail: float = 10.0
    limit_fraction: float = 0.99
    near_unit_circle: float = 0.9


@dataclass(frozen=True)
class Finding:
    """One check's result.

    Attributes
    ----------
    check : str
        ``convergence``, ``transient_growth``, ``observed_rate``, ``stall``, ``input_chatter``,
        ``feedback_growth``, ``input_peak``, ``zeros`` or ``oscillatory_learning``.
    severity : str
        ``pass``, ``warn`` or ``fail``.
    value : float or None
        What was measured (None: not computed, and the message says why).
    threshold : float or None
        What it was held against.
    model : str
        The model the value belongs to (``design model``, ``actual plant``, ``plant set
        (worst of 5)``, ``worst drawn plant``).
    message : str
        What it means, in one or two sentences, with advice where there is something to do.
    """

    check: str
    severity: str
    value: float | None
    threshold: float | None
    model: str
    message: str


def _finding(check, severity, value, threshold, model, message):
    def number(x):
        return None if x is None or not math.isfinite(float(x)) else float(x)

    return Finding(check=check, severity=severity, value=number(value), threshold=number(threshold), model=model,
                   message=message)


def _g(x: float) -> str:
    return "not computed" if x is None or not math.isfinite(x) else f"{x:.3g}"


# --- convergence -------------------------------------------------------------------------------

def convergence_findings(certificate) -> list:
    """Asymptotic (rho < 1) and monotone (||M||_2 < 1) proof on the design model and on the plant set."""
    c = certificate.convergence
    if c.domain == "energy":
        if c.method == "composite energy":
            return [_finding("convergence", "pass", None, None, "design model",
                             f"{certificate.law}: no lifted model, so rho and ||M||_2 are not computed; the "
                             "composite-energy argument holds under its stated assumptions and the trials check V^j.")]
        return [_finding("convergence", "warn", None, None, "design model",
                         f"{certificate.law} has no convergence certificate: only the trials show what happens.")]
    if c.method == "monotone argument":
        return [_finding("convergence", "pass", None, None, "design model",
                         f"{certificate.law}: the error 2-norm never increases on the design model (the step minimises "
                         "the predicted next error norm); no iteration matrix, so rho and ||M||_2 are not computed."),
                _finding("convergence", "warn", None, 1.0, "design model",
                         "The asymptotic rate was not computed (the iteration is not linear): how fast the error "
                         "falls is what the trials show.")]
    nominal = certificate.nominal or c
    findings = _proof_pair(nominal.spectral_radius, nominal.max_singular_value, nominal.transient_peak,
                           "design model", signal="input" if c.domain == "input" else "error",
                           estimate=getattr(nominal, "norm_is_estimate", False))
    if certificate.per_plant:
        model = f"plant set (worst of {certificate.plants})"
        findings += _proof_pair(c.spectral_radius, c.max_singular_value, float("nan"), model,
                                signal="input" if c.domain == "input" else "error",
                                estimate=getattr(c, "norm_is_estimate", False))
    return findings


def proven_norm(convergence) -> float:
    """``||M||_2`` when it is proven (dense, a bound, or the law's theory); NaN for a Lanczos estimate alone."""
    return float("nan") if getattr(convergence, "norm_is_estimate", False) else convergence.max_singular_value


def _proof_pair(rho: float, sigma: float, peak: float, model: str, *, signal: str, estimate: bool = False) -> list:
    if not math.isfinite(rho):
        asymptotic = _finding("convergence", "warn", None, 1.0, model,
                              "The spectral radius was not computed: convergence is not proven.")
    elif rho < 1:
        asymptotic = _finding("convergence", "pass", rho, 1.0, model,
                              f"Asymptotic convergence proven: spectral radius {rho:.4g} < 1.")
    else:
        asymptotic = _finding("convergence", "fail", rho, 1.0, model,
                              f"The iteration does not converge: spectral radius {rho:.4g} >= 1. Lower the gain, "
                              "add a Q-filter or redesign the law; do not run it.")
    if estimate and math.isfinite(sigma):
        monotone = _finding("convergence", "warn", sigma, 1.0, model,
                            f"||M||_2 was estimated by Lanczos as {sigma:.4g}, a value that approaches it from below "
                            "with no proven bound beside it: a monotone decrease of the 2-norm is not proven.")
    elif not math.isfinite(sigma):
        monotone = _finding("convergence", "warn", None, 1.0, model,
                            "||M||_2 was not computed: a monotone decrease of the 2-norm is not proven.")
    elif sigma < 1:
        monotone = _finding("convergence", "pass", sigma, 1.0, model,
                            f"Monotone decrease of the {signal} 2-norm proven: ||M||_2 = {sigma:.4g} < 1 bounds "
                            "every trial's ratio.")
    else:
        extra = f" (the transient can grow up to {peak:.3g} x)" if math.isfinite(peak) and peak > 1 else ""
        monotone = _finding("convergence", "warn", sigma, 1.0, model,
                            f"Monotone decrease not proven: ||M||_2 = {sigma:.4g} >= 1{extra}; the {signal} 2-norm "
                            "may grow before it decays (see transient_growth).")
    return [asymptotic, monotone]


# --- trials ------------------------------------------------------------------------------------

def growth_finding(norms: np.ndarray, model: str, t) -> object:
    """transient_growth: the largest error norm over the trials against trial 0."""
    if not np.all(np.isfinite(norms)):
        return _finding("transient_growth", "fail", None, t.growth_warn, model,
                        "The simulated error is not finite (it overflowed): the loop or the learning diverges.")
    if norms[0] <= 0:
        return _finding("transient_growth", "pass", None, t.growth_warn, model,
                        "Trial 0 has no error: growth relative to it is not defined.")
    growth = float(np.max(norms) / norms[0])
    worst = int(np.argmax(norms))
    if growth <= t.growth_warn:
        return _finding("transient_growth", "pass", growth, t.growth_warn, model,
                        f"The error norm never exceeds trial 0's (largest ratio {growth:.3g}).")
    severity = "fail" if growth > t.growth_fail else "warn"
    return _finding("transient_growth", severity, growth, t.growth_warn, model,
                    f"The error norm grows to {growth:.3g} x trial 0's (trial {worst}) before it falls: on a machine "
                    "that transient may hit limits or damage; lower the gain or use a law with a monotone certificate.")


def rate_finding(norms: np.ndarray, model: str, certified: tuple, t) -> object:
    """observed_rate: the measured per-trial decay against the certified figure for that model."""
    rho, sigma, certified_model = certified
    rate = observed_rate(norms)
    bound = sigma if math.isfinite(sigma) and sigma < 1 else None
    figure = bound if bound is not None else (rho if math.isfinite(rho) else None)
    what = (f"certified bound ||M||_2 = {sigma:.3g}" if bound is not None else
            f"asymptotic rate rho = {rho:.3g} (not a bound)" if figure is not None else "no certified rate")
    label = f"{what} on the {certified_model}" if figure is not None else f"{what} ({certified_model})"
    if not math.isfinite(rate):
        return _finding("observed_rate", "fail" if not np.all(np.isfinite(norms)) else "pass", None, figure, model,
                        "The rate was not computed: " + ("the error is not finite." if not np.all(np.isfinite(norms))
                                                         else "too few trials."))
    if rate >= 1:
        return _finding("observed_rate", "fail", rate, figure, model,
                        f"The error does not decay (observed {rate:.3g} per trial; {label}).")
    if figure is not None and rate > figure + t.rate_margin:
        return _finding("observed_rate", "warn", rate, figure, model,
                        f"Observed decay {rate:.3g} per trial, much slower than the {label}: plan the number of "
                        "trials with the observed rate" + (" (the model does not describe these trials)."
                                                           if bound is not None else "."))
    return _finding("observed_rate", "pass", rate, figure, model,
                    f"Observed decay {rate:.3g} per trial ({label}).")


def stall_finding(norms: np.ndarray, model: str, history, assessment, certificate, t, *, noisy: bool) -> object:
    """stall: the error stops falling above ``stall_fraction`` of trial 0; where, and why when known."""
    if not np.all(np.isfinite(norms)) or norms[0] <= 0:
        return _finding("stall", "pass" if np.all(np.isfinite(norms)) else "fail", None, t.stall_fraction, model,
                        "Not computed: " + ("the error is not finite." if not np.all(np.isfinite(norms))
                                            else "trial 0 has no error."))
    final = float(norms[-1] / norms[0])
    at = stall_point(norms, t.stall_ratio)
    if at is None:
        return _finding("stall", "pass", final, t.stall_fraction, model,
                        f"The last trial's error is {final:.3g} of trial 0's and still falling.")
    reason, severity = _stall_reason(norms, history, assessment, certificate, noisy=noisy)
    if final <= t.stall_fraction:
        return _finding("stall", "pass", final, t.stall_fraction, model,
                        f"The error stopped falling from trial {at} at {final:.3g} of trial 0's (norm "
                        f"{norms[-1]:.4g}), below the {t.stall_fraction:.0%} threshold: {reason}")
    return _finding("stall", severity, final, t.stall_fraction, model,
                    f"The error stalls at {final:.3g} of trial 0's (norm {norms[-1]:.4g}) from trial {at}: {reason}")


def _stall_reason(norms, history, assessment, certificate, *, noisy: bool) -> tuple:
    """Why the error stops falling, when optilc knows, and the severity that follows."""
    final = norms[-1]
    limit = getattr(assessment, "limit_error_norm", float("nan"))
    e0 = history.trials[0].e
    unlearnable = float(np.linalg.norm(e0[:certificate.delay])) if certificate.delay else 0.0
    active = [p.get("active") for p in history.params if isinstance(p, dict) and p.get("active")]
    if noisy:
        return ("the measurement noise / trial-varying disturbances set this floor; learning cannot remove "
                "them (see the noise study).", "pass")
    if active:
        return ("input or rate bounds are active in the last updates: the constrained law has reached what the "
                "bounds allow; relax them if the error matters more.", "warn")
    if certificate.convergence.domain == "input":
        return (f"the Q-filter's fixed point (predicted limit norm {_g(limit)}): raise the Q-filter's cutoff "
                "if a smaller error is needed.", "warn")
    if certificate.parameter_iteration is not None:
        return (f"the best the feed-forward basis can do with this law (predicted limit norm {_g(limit)}): "
                "enlarge the basis if a smaller error is needed.", "warn")
    if math.isfinite(limit) and limit > 1e-9 * norms[0]:
        return (f"the law's predicted fixed point (limit norm {_g(limit)}): directions of the error that the "
                "law learns with a rate near 1 (small singular values of H, weights) stay.", "warn")
    if unlearnable > 0.5 * final:
        return (f"the first {certificate.delay} samples (before the delay) cannot be changed by learning "
                f"(their error norm is {unlearnable:.4g}).", "warn")
    return "optilc does not know why.", "warn"


# --- inputs ------------------------------------------------------------------------------------

def chatter_findings(history, zeros, certificate, t) -> list:
    """input_chatter of the learned signal and the total plant input in the last design-model trial."""
    last = history.trials[-1]
    signals = [("learned", last.u_ff), ("plant input", last.u)]
    shares = {name: (high_frequency_share(u), alternation(u)) for name, u in signals if np.any(u)}
    if not shares:
        return [_finding("input_chatter", "pass", 0.0, t.chatter_share_warn, "design model",
                         "The last trial's inputs are zero.")]
    name = max(shares, key=lambda k: shares[k][0])
    share, flips = shares[name]
    if share > t.chatter_share_fail and flips > t.alternation_fail:
        severity = "fail"
    elif share > t.chatter_share_warn:
        severity = "warn"
    else:
        return [_finding("input_chatter", "pass", share, t.chatter_share_warn, "design model",
                         f"{share:.1%} of the {name} signal's energy lies above half the Nyquist frequency "
                         f"(slope changes sign at {flips:.0%} of samples).")]
    cause = _chatter_cause(zeros, certificate)
    return [_finding("input_chatter", severity, share, t.chatter_share_warn, "design model",
                     f"{share:.0%} of the {name} signal's energy lies above half the Nyquist frequency and its slope "
                     f"changes sign at {flips:.0%} of samples: {cause} Remedies: a Q-filter (low-pass) on the "
                     "update, a longer assumed delay, or a lower target bandwidth / larger input weight.")]


def _chatter_cause(zeros, certificate) -> str:
    """The likely cause of a chattering input: the assumed delay, a sampling zero, a non-minimum-phase zero."""
    if certificate.delay > certificate.relative_degree:
        return (f"the assumed delay {certificate.delay} exceeds the relative degree {certificate.relative_degree}, "
                "so the law learns from samples the input does not reach first.")
    if zeros is None or not zeros.computed:
        return "the law likely inverts a zero of the design map (its zeros were not computed)."
    real = [z for z in zeros.zeros if abs(z.imag) <= 1e-9 * max(1.0, abs(z))]
    sampling = [z for z in real if z.real < 0 and abs(z) >= 0.5]
    outside = [z for z in zeros.zeros if abs(z) > 1]
    if sampling:
        return f"the law inverts the sampling zero at z = {_z(sampling[0])} of the discrete design map."
    if outside:
        return f"the law inverts the non-minimum-phase zero at z = {_z(outside[0])}."
    return "the law amplifies the design map's high-frequency gain (no zero near z = -1 or outside the circle)."


def _z(z: complex) -> str:
    """A zero as ``-0.967`` or ``0.5 + 0.2j``."""
    z = complex(z)
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return f"{z.real:.3g}"
    return f"{z.real:.3g} {'-' if z.imag < 0 else '+'} {abs(z.imag):.3g}j"


def feedback_findings(history, t) -> list:
    """feedback_growth: the last trial's feedback-input norm against trial 0's."""
    norms = np.asarray(history.feedback_norm, dtype=float)
    if norms.size == 0 or not norms[0] > 0:
        return [_finding("feedback_growth", "pass", None, t.feedback_growth_warn, "design model",
                         "Not applicable: the loop has no feedback input in trial 0.")]
    growth = float(norms[-1] / norms[0])
    if not math.isfinite(growth):
        return [_finding("feedback_growth", "fail", None, t.feedback_growth_warn, "design model",
                         "The feedback input is not finite.")]
    if growth <= t.feedback_growth_warn:
        return [_finding("feedback_growth", "pass", growth, t.feedback_growth_warn, "design model",
                         f"The feedback input's norm ends at {growth:.3g} x trial 0's.")]
    severity = "fail" if growth > t.feedback_growth_fail else "warn"
    return [_finding("feedback_growth", severity, growth, t.feedback_growth_warn, "design model",
                     f"The feedback input grows to {growth:.3g} x trial 0's: learning works against the feedback "
                     "instead of relieving it (check the structure, the delay and the learned signal).")]


def peak_findings(history, actuator, t, zeros=None) -> list:
    """input_peak: the last trial's plant-input peak against trial 0's (or, when trial 0 applies no
    input, against the static input ``pinv(G(1)) r`` that holds the reference) and the actuator limits."""
    first = float(np.max(np.abs(history.trials[0].u))) if history.trials[0].u.size else 0.0
    last = float(np.max(np.abs(history.trials[-1].u)))
    findings = []
    if not math.isfinite(last):
        return [_finding("input_peak", "fail", None, t.peak_warn, "design model", "The plant input is not finite.")]
    static = _static_input_peak(history, zeros)
    scale, against = (first, "trial 0's") if first > 0 else (static, "the static input pinv(G(1)) r that holds "
                                                                      "the reference")
    if scale is not None and scale > 0:
        ratio = last / scale
        severity = "pass" if ratio <= t.peak_warn else ("fail" if ratio > t.peak_fail else "warn")
        advice = "" if severity == "pass" else ": check the actuator can deliver it, or penalise the input"
        findings.append(_finding("input_peak", severity, ratio, t.peak_warn, "design model",
                                 f"The plant input's peak is {last:.4g} in the last trial, {ratio:.3g} x {against} "
                                 f"({scale:.4g}){advice}."))
    else:
        findings.append(_finding("input_peak", "pass", None, t.peak_warn, "design model",
                                 f"Not computed: trial 0 applies no input and the plant's static gain is not known; "
                                 f"the last trial's peak is {last:.4g}."))
    last_trial = history.trials[-1]
    reach = _limit_reach(last_trial.u, actuator)
    if reach is not None:
        clipped = _clipped_share(last_trial)
        if clipped is not None and clipped > 0:
            findings.append(_finding("input_peak", "warn", clipped, 0.0, "design model",
                                     f"The actuator clipped the commanded input on {clipped:.1%} of the last trial's "
                                     "samples: it saturates there, and the linear certificate does not hold; lower "
                                     "the gain or give the law the limits (a constrained law)."))
        else:
            severity = "warn" if clipped is None and reach >= t.limit_fraction else "pass"
            findings.append(_finding("input_peak", severity, reach, t.limit_fraction, "design model",
                                     f"The last trial's input reaches {reach:.0%} of the actuator's range"
                                     + (" and is never clipped." if clipped == 0 else
                                        ": it may saturate." if severity == "warn" else ".")))
    return findings


def _clipped_share(trial) -> float | None:
    """Share of samples where the actuator's output differs from the command (None: not recorded)."""
    applied = getattr(trial, "u_applied", None)
    if applied is None or trial.setpoint is not None:
        return None
    commanded = trial.u_ff + trial.u_fb
    scale = max(float(np.max(np.abs(commanded))), 1e-300)
    return float(np.mean(np.any(np.abs(commanded - applied) > 1e-9 * scale, axis=1)))


def _limit_reach(u: np.ndarray, actuator) -> float | None:
    """How far into the actuator's range the input goes: 1 at a limit (None without limits).

    Measured from the middle of [lower, upper] (or from 0 towards a one-sided limit), per channel:
    ``|u - m| / half-width``, the largest over samples and channels.
    """
    if actuator is None or (actuator.lower is None and actuator.upper is None):
        return None
    u = np.asarray(u, dtype=float)
    nu = u.shape[1]
    lower = None if actuator.lower is None else np.broadcast_to(np.asarray(actuator.lower, dtype=float), (nu,))
    upper = None if actuator.upper is None else np.broadcast_to(np.asarray(actuator.upper, dtype=float), (nu,))
    if lower is not None and upper is not None:
        middle, half = (upper + lower) / 2, (upper - lower) / 2
        return float(np.max(np.abs(u - middle) / half))
    reach = []
    if upper is not None:
        reach.append(np.where(upper > 0, np.max(u, axis=0) / np.where(upper > 0, upper, 1.0),
                              np.where(np.max(u, axis=0) >= upper, 1.0, 0.0)))
    if lower is not None:
        reach.append(np.where(lower < 0, np.min(u, axis=0) / np.where(lower < 0, lower, 1.0),
                              np.where(np.min(u, axis=0) <= lower, 1.0, 0.0)))
    return float(np.max(reach))


def _static_input_peak(history, zeros) -> float | None:
    """``max_t |pinv(G(1)) r(t)|``, or None when the plant's static gain is not known."""
    gain = None if zeros is None else zeros.plant_static_gain
    if gain is None or not np.any(gain):
        return None
    return float(np.max(np.abs(history.reference @ np.linalg.pinv(gain).T)))


# --- model -------------------------------------------------------------------------------------

def zero_findings(zeros, law: str, t, *, chattered: bool | None = None) -> list:
    """zeros: the design map's zeros outside or near the unit circle, reported before any trial.

    ``chattered``: whether the design-model trials' input chattered (None: before the trials). A
    zero an inverting law inverts warns, unless the trials showed no chatter.
    """
    if zeros is None or not zeros.computed:
        reason = "not computed" if zeros is None else f"not computed: {zeros.reason}"
        return [_finding("zeros", "pass", None, t.near_unit_circle, "design model", f"Zeros of the design map {reason}.")]
    if zeros.zeros.size == 0:
        return [_finding("zeros", "pass", 0.0, t.near_unit_circle, "design model", "The design map has no finite zeros.")]
    largest = zeros.largest_magnitude
    listed = ", ".join(_z(z) for z in zeros.zeros[np.argsort(-np.abs(zeros.zeros))][:4])
    if largest < t.near_unit_circle:
        return [_finding("zeros", "pass", largest, t.near_unit_circle, "design model",
                         f"Zeros of the design map ({listed}) lie well inside the unit circle.")]
    kinds = []
    if any(abs(z) > 1 and z.real < 0 and abs(z.imag) < 1e-9 for z in zeros.zeros):
        kinds.append("a negative real zero outside the circle (typically a sampling zero of the hold)")
    elif any(abs(z) > 1 for z in zeros.zeros):
        kinds.append("a non-minimum-phase zero")
    if any(t.near_unit_circle <= abs(z) <= 1 and z.real < 0 for z in zeros.zeros):
        kinds.append("a zero near z = -1 (a sampling zero)")
    inverting = law in INVERTING_LAWS
    what = " and ".join(kinds) or "a zero near the unit circle"
    if not inverting:
        consequence = "this law does not invert the map; the slow components of the error near that zero learn slowly."
    elif chattered is False:
        consequence = ("this law inverts the design map, but the learned input of these trials does not chatter "
                       "(input_chatter passed); a rougher reference would bring it out.")
    else:
        consequence = ("this law inverts the design map, so its input may alternate or grow along the trial (see "
                       "input_chatter).")
    severity = "warn" if inverting and chattered is not False else "pass"
    return [_finding("zeros", severity, largest, t.near_unit_circle, "design model",
                     f"The design map has {what} ({listed}): {consequence}")]


def oscillation_findings(certificate) -> list:
    """oscillatory_learning: eigenvalues of H A of a SISO per-sample law complex or outside (0, 1]."""
    c = certificate.convergence
    siso = np.size(certificate.first_markov) == 1
    if certificate.law not in PER_SAMPLE_LAWS or not siso or c.domain != "error" or c.eigenvalues.size == 0:
        return []
    lam = 1.0 - np.asarray((certificate.nominal or c).eigenvalues, dtype=complex)
    complex_part = float(np.max(np.abs(lam.imag)))
    outside = lam[(lam.real <= 0) | (lam.real > 1)]
    if complex_part <= 1e-9 * max(1.0, float(np.max(np.abs(lam)))) and outside.size == 0:
        return [_finding("oscillatory_learning", "pass", float(np.max(lam.real)), 1.0, "design model",
                         f"The eigenvalues of H A are real in (0, 1] (largest {np.max(lam.real):.3g}): every error "
                         "component decays without changing sign from trial to trial.")]
    worst = lam[np.argmax(np.abs(1.0 - lam))]
    return [_finding("oscillatory_learning", "warn", float(abs(1.0 - worst)), 1.0, "design model",
                     f"Eigenvalues of H A are {'complex' if complex_part > 1e-9 else 'outside (0, 1]'} (e.g. "
                     f"{_z(complex(worst))}): error components change sign or oscillate from trial to trial; a "
                     "smaller gain or the true delay makes the learning monotone in each component.")]
