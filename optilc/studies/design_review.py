"""The design review: what an engineer would say about a design before running it on a machine.

It reads the certificate, the assessments, the simulated histories and the zeros of the design
map, and never simulates or solves. Each check gives a :class:`Finding` (severity ``pass``,
``warn`` or ``fail``, the measured value, the threshold it was held against, the model it
belongs to, one sentence of advice); the verdict is ``reject`` when any finding fails, ``warn``
when any warns, ``accept`` otherwise. The thresholds are :class:`Thresholds`, documented in
docs/review.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from optilc.studies.review_checks import (
    Finding,
    Thresholds,
    chatter_findings,
    convergence_findings,
    feedback_findings,
    growth_finding,
    oscillation_findings,
    peak_findings,
    proven_norm,
    rate_finding,
    stall_finding,
    zero_findings,
)
from optilc.studies.review_signals import observed_rate

__all__ = ["Finding", "Review", "Thresholds", "review_design", "SEVERITIES", "VERDICTS"]

SEVERITIES = ("pass", "warn", "fail")
VERDICTS = {"pass": "accept", "warn": "warn", "fail": "reject"}


@dataclass(frozen=True)
class Review:
    """Findings and the verdict they give.

    Attributes
    ----------
    verdict : str
        ``accept``, ``warn`` or ``reject``.
    findings : tuple of Finding
    """

    verdict: str
    findings: tuple

    @property
    def deciding(self) -> tuple:
        """The one or two findings that decide the verdict (the first of the worst severity)."""
        worst = {"accept": "pass", "warn": "warn", "reject": "fail"}[self.verdict]
        if worst == "pass":
            return ()
        return tuple(f for f in self.findings if f.severity == worst)[:2]

    def summary(self) -> dict:
        """summary.json's ``review``: ``{verdict, findings: [{check, severity, value, threshold, model, message}]}``."""
        return {"verdict": self.verdict, "findings": [asdict(f) for f in self.findings]}


def review_design(certificate, runs, *, drawn=(), zeros=None, actuator=None, noisy: bool = False,
                  thresholds: Thresholds = Thresholds()) -> Review:
    """Review a design from what was computed about it.

    Parameters
    ----------
    certificate : optilc.analysis.Certificate
    runs : sequence
        Verification runs, each with ``label`` (``"design model"``, ``"actual plant"``),
        ``history`` (History) and ``assessment`` (Assessment); the design model first.
    drawn : tuple of History
        Trials on plants drawn from the uncertainty set.
    zeros : optilc.analysis.zeros.DesignZeros or None
        Zeros of the design map (None: not computed).
    actuator : optilc.Actuator or None
        Saturation limits the plant input is held against.
    noisy : bool
        The trials carry measurement noise or trial-varying disturbances (a noise floor).
    thresholds : Thresholds

    Returns
    -------
    Review
    """
    t = thresholds
    nominal = runs[0].history
    chatter = chatter_findings(nominal, zeros, certificate, t)
    chattered = any(f.severity != "pass" for f in chatter)
    findings = [*convergence_findings(certificate), *zero_findings(zeros, certificate.law, t, chattered=chattered)]
    for run in runs:
        findings += _trial_findings(run.label, run.history, run.assessment, certificate, t, noisy=noisy)
    if drawn:
        findings += _drawn_findings(drawn, certificate, t, noisy=noisy)
    findings += chatter
    findings += feedback_findings(nominal, t)
    findings += peak_findings(nominal, actuator, t, zeros)
    findings += oscillation_findings(certificate)
    worst = max((SEVERITIES.index(f.severity) for f in findings), default=0)
    return Review(verdict=VERDICTS[SEVERITIES[worst]], findings=tuple(findings))


def _trial_findings(label, history, assessment, certificate, t: Thresholds, *, noisy: bool) -> list:
    """transient_growth, observed_rate and stall of one run."""
    norms = np.asarray(history.error_norm, dtype=float)
    certified = _certified_for(label, certificate)
    return [growth_finding(norms, label, t), rate_finding(norms, label, certified, t),
            stall_finding(norms, label, history, assessment, certificate, t, noisy=noisy)]


def _drawn_findings(drawn, certificate, t: Thresholds, *, noisy: bool) -> list:
    """transient_growth and observed_rate of the worst drawn plant (the slowest observed rate)."""
    rates = [observed_rate(np.asarray(h.error_norm, dtype=float)) for h in drawn]
    worst = int(np.nanargmax([r if np.isfinite(r) else np.inf for r in rates]))
    norms = np.asarray(drawn[worst].error_norm, dtype=float)
    growth = max(range(len(drawn)), key=lambda i: float(np.nanmax(drawn[i].error_norm) / drawn[i].error_norm[0]))
    label = f"worst of {len(drawn)} drawn plants (plant {worst + 1})"
    certified = _certified_for("plant set", certificate)
    return [growth_finding(np.asarray(drawn[growth].error_norm, dtype=float),
                           f"worst of {len(drawn)} drawn plants (plant {growth + 1})", t),
            rate_finding(norms, label, certified, t)]


def _certified_for(label: str, certificate) -> tuple:
    """``(rho, sigma, model)`` that the trials of ``label`` are held against."""
    c = certificate.convergence
    if label == "design model":
        nominal = certificate.nominal or c
        return nominal.spectral_radius, proven_norm(nominal), "design model"
    if certificate.per_plant:
        return c.spectral_radius, proven_norm(c), f"plant set (worst of {certificate.plants})"
    return float("nan"), float("nan"), "not covered by the certificate"

