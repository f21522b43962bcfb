"""The design review in the report: the verdict box at the top of the page and the findings section."""

from __future__ import annotations

from optilc.report.sections import section

__all__ = ["review_headline", "review_section"]

#: Words of the verdict box.
VERDICT_WORDS = {"accept": "ACCEPT", "warn": "WARN", "reject": "REJECT"}
VERDICT_MEANING = {
    "accept": "every check passed: this design can be tried on the machine",
    "warn": "the design works in simulation, but read the findings before running it on a machine",
    "reject": "do not run this design on a machine",
}


def review_headline(review) -> dict:
    """The verdict box: ``{verdict, word, meaning, deciding: [str]}`` (the one or two deciding findings)."""
    deciding = [f"{f.check} ({f.model}): {f.message}" for f in review.deciding]
    return {"verdict": review.verdict, "word": VERDICT_WORDS[review.verdict],
            "meaning": VERDICT_MEANING[review.verdict], "deciding": deciding}


def review_section(review) -> dict:
    """Every finding, worst first, with its value, threshold and model."""
    order = {"fail": 0, "warn": 1, "pass": 2}
    findings = sorted(review.findings, key=lambda f: order[f.severity])
    rows = [[f.severity, f.check, f.model, "not computed" if f.value is None else f.value,
             "none" if f.threshold is None else f.threshold, f.message] for f in findings]
    counts = {s: sum(f.severity == s for f in review.findings) for s in ("fail", "warn", "pass")}
    paragraphs = [
        f"Verdict: {review.verdict} ({counts['fail']} failed, {counts['warn']} warned, {counts['pass']} passed). "
        "The review reads the certificate, the trials and the zeros of the design map; it runs "
        "nothing. The checks and their thresholds are documented in docs/review.md."]
    return section("review", "Design review", paragraphs=paragraphs, tables=[
        {"caption": "Findings (worst first)", "columns": ["severity", "check", "model", "value", "threshold",
                                                           "what it means"], "rows": rows}])
