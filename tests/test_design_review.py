"""The design review (optilc.studies.design_review): its measures against closed forms, its checks on
designs an engineer would or would not run, and its verdict in summary.json, the report and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from optilc import analysis, cli, design, spec, studies
from optilc.report.model import Verification
from optilc.studies.review_signals import alternation, high_frequency_share, observed_rate, stall_point
from tests.conftest import SHIPPED

DESIGNS = Path(__file__).resolve().parents[1] / "designs"
FINDING_KEYS = {"check", "severity", "value", "threshold", "model", "message"}


# -- the measures ---------------------------------------------------------------------------------

def test_observed_rate_of_a_geometric_decay_is_its_ratio():
    # ||e_k|| = 3 * 0.4^k: the excess over the last trial decays by 0.4 exactly while it is large.
    norms = 3.0 * 0.4 ** np.arange(12)
    assert observed_rate(norms) == pytest.approx(0.4, rel=1e-3)  # the floor 0.4^11 bends the last step


def test_observed_rate_ignores_the_floor():
    # A stall at 0.2: 0.2 + 0.5^k. The excess over the floor decays at 0.5 (up to the floor's own 0.5^K).
    norms = 0.2 + 0.5 ** np.arange(20)
    assert observed_rate(norms) == pytest.approx(0.5, rel=1e-4)
    # (0.2 + 0.5^(k+1)) / (0.2 + 0.5^k): 0.881 at k = 4, 0.932 at k = 5, rising towards 1 after.
    assert stall_point(norms, 0.9) == 5


def test_observed_rate_of_growth_is_at_least_one():
    assert observed_rate(np.array([1.0, 2.0, 4.0])) == pytest.approx(2.0)
    assert np.isnan(observed_rate(np.array([1.0])))
    assert np.isnan(observed_rate(np.array([1.0, np.inf])))


def test_chatter_measures_of_an_alternating_and_a_smooth_signal():
    k = np.arange(200)
    zigzag = ((-1.0) ** k)[:, None]
    smooth = np.sin(2 * np.pi * k / 200)[:, None]
    # (-1)^k is the Nyquist frequency: all its energy lies above half of it, its slope flips every sample.
    assert high_frequency_share(zigzag) == pytest.approx(1.0)
    assert alternation(zigzag) == pytest.approx(1.0)
    # One period over the trial: no energy above f_s/4 (to round-off); the slope flips twice in 198 pairs.
    assert high_frequency_share(smooth) < 1e-20
    assert alternation(smooth) == pytest.approx(2 / 198)
    assert high_frequency_share(np.ones((50, 1))) == 0.0


# -- the checks on designs ----------------------------------------------------------------------

def _review(text: str):
    built = design.build(spec.loads(text))
    problem = built.problem()
    certificate = analysis.certify(built.law, problem, plant_set=built.plant_set)
    history = built.run()
    run = Verification(label="design model", history=history, assessment=studies.assess(history, built.law, problem))
    return studies.review_design(certificate, [run], zeros=analysis.design_zeros(built.loop))


def _severity(review, check, model="design model"):
    return {f.severity for f in review.findings if f.check == check and f.model == model}


def test_a_gain_that_diverges_is_rejected_with_its_spectral_radius():
    # Example 5.1 with eta = 45 (the book's divergent case): rho = |1 - 45 h_d| = |1 - 45 * 0.05346| = 1.406.
    text = (DESIGNS / "example_5_1.yaml").read_text().replace("eta: 9.2", "eta: 45")
    review = _review(text)
    assert review.verdict == "reject"
    asymptotic = next(f for f in review.findings if f.check == "convergence" and f.threshold == 1.0)
    assert asymptotic.severity == "fail" and asymptotic.value == pytest.approx(abs(1 - 45 * 0.0534601956473511))
    assert "does not converge" in asymptotic.message
    assert "fail" in _severity(review, "transient_growth")


def test_example_5_1_passes_convergence_rate_and_oscillation():
    review = _review((DESIGNS / "example_5_1.yaml").read_text())
    assert _severity(review, "convergence") == {"pass"}
    rate = next(f for f in review.findings if f.check == "observed_rate")
    # Certified bound ||I - H A||_2 = 0.5728 (summary.json); the trials decay at 0.488 per trial.
    assert rate.severity == "pass" and rate.value < rate.threshold == pytest.approx(0.5728, rel=1e-3)
    oscillation = next(f for f in review.findings if f.check == "oscillatory_learning")
    # p_type on a SISO plant: H A = eta H has the single eigenvalue eta h_d = 9.2 * 0.05346 = 0.4918 in (0, 1].
    assert oscillation.severity == "pass" and oscillation.value == pytest.approx(9.2 * 0.0534601956473511)


def test_a_norm_optimal_inverse_of_a_fast_sampled_third_order_plant_is_not_accepted():
    # Example 5.1's plant at dt = 0.02 s: the hold adds the sampling zeros of relative degree 3, one near
    # -3.5 (outside the circle); norm-optimal ILC with a tiny input-change weight inverts it.
    text = """
name: norm-optimal-fast-third-order
plant: {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 0.02}
task: {samples: 200, reference: "sin(2*t) + square(1.2*t)"}
learning: {law: norm_optimal, qe: 1.0, s: 1.0e-6, r: 0.0}
verify: {trials: 4}
"""
    review = _review(text)
    assert review.verdict != "accept"
    zeros = next(f for f in review.findings if f.check == "zeros")
    assert zeros.value > 3 and "outside the circle" in zeros.message
    peak = next(f for f in review.findings if f.check == "input_peak")
    assert peak.severity == "fail" and "static input" in peak.message


# -- the verdict in summary.json, the report and the CLI -----------------------------------------

@pytest.fixture(scope="module")
def counterexample(shipped_reports):
    """(exit code, out dir) of ``optilc design designs/counterexample_prefilter_chatter.yaml --quiet --strict``.

    Designed once per session with the other shipped designs (conftest.py ``shipped_reports``).
    """
    stem = "counterexample_prefilter_chatter"
    return shipped_reports.codes[stem], shipped_reports[stem]


def test_the_counterexample_is_rejected_and_strict_exits_3(counterexample):
    code, out = counterexample
    assert code == cli.EXIT_REJECTED == 3
    review = json.loads((out / "summary.json").read_text())["review"]
    assert review["verdict"] == "reject"
    assert all(set(f) == FINDING_KEYS for f in review["findings"])
    failed = {f["check"] for f in review["findings"] if f["severity"] == "fail"}
    assert {"input_chatter", "feedback_growth"} <= failed
    chatter = next(f for f in review["findings"] if f["check"] == "input_chatter")
    assert chatter["value"] > 0.9 and "sampling zero at z = -0.967" in chatter["message"]
    growth = next(f for f in review["findings"] if f["check"] == "feedback_growth")
    assert growth["value"] == pytest.approx(12.46, rel=1e-3)  # ||u_fb,15|| / ||u_fb,0|| of the shipped run


def test_the_counterexample_report_leads_with_a_red_verdict(counterexample):
    _, out = counterexample
    page = (out / "report.html").read_text()
    verdict = page.index('id="verdict"')
    assert 'class="verdict verdict-reject"' in page and "REJECT" in page[verdict:verdict + 300]
    assert verdict < page.index('class="summary"') < page.index("<main>")
    assert '<section id="review">' in page


def test_the_shipped_prefilter_design_is_not_rejected(shipped_reports):
    # optilc design designs/prefilter_unstable.yaml --quiet --strict, once per session (conftest.py).
    out = shipped_reports["prefilter_unstable"]
    assert shipped_reports.codes["prefilter_unstable"] == 0, shipped_reports.stderr["prefilter_unstable"]
    assert shipped_reports.stderr["prefilter_unstable"].strip().splitlines()[-1].startswith("optilc: verdict: ")
    review = json.loads((out / "summary.json").read_text())["review"]
    assert review["verdict"] in ("accept", "warn")
    assert {f["severity"] for f in review["findings"] if f["check"] == "input_chatter"} == {"pass"}


def test_the_page_holds_no_python_reprs_and_embeds_its_spec(counterexample):
    import html
    import re

    _, out = counterexample
    page = (out / "report.html").read_text()
    text = html.unescape(re.sub(r"<[^>]+>", " ", re.sub(r"<svg.*?</svg>", "", page, flags=re.S)))
    spec_text = (DESIGNS / "counterexample_prefilter_chatter.yaml").read_text()
    assert spec_text.strip() in html.unescape(page)  # the YAML, collapsed in a <details>
    body = text.replace(spec_text, "")
    for pattern in (r"\bNone\b", r"\bnan\b", r"array\(", r"\{'", r"\[\[", r"\d\.\d{9,}", r"n/a"):
        assert not re.search(pattern, body), f"{pattern} in the page: {re.search(pattern, body)}"
    assert "1 / (s^2 + 2 s - 3)" in body  # transfer functions with parentheses


def test_frequency_view_is_the_symbol_of_the_lifted_iteration():
    # For a Toeplitz iteration I - eta H the symbol's peak max_w |1 - eta P(e^jw)| bounds ||I - eta H||_2 from
    # above (a finite section of a Toeplitz operator) and approaches it as N grows: Example 5.1 (N = 59)
    # has ||M||_2 = 0.5728 (summary.json) and a peak within 0.1 % of it.
    from optilc.analysis.frequency_view import frequency_view

    built = design.build(spec.load(DESIGNS / "example_5_1.yaml"))
    problem = built.problem()
    view = frequency_view(built.law, problem)
    sigma = analysis.certify(built.law, problem).max_singular_value
    assert view.computed and sigma <= view.peak["design model"] + 1e-12
    assert view.peak["design model"] == pytest.approx(sigma, rel=1e-3)
    # At w = 0 the factor is |1 - eta sum_k h_{d+k}|, the trial's DC gain read from the Markov parameters.
    lifted = problem.lifted(1)
    dc = abs(1 - 9.2 * lifted.markov_range(1, lifted.samples)[:, 0, 0].sum())
    assert view.curves["design model"][0] == pytest.approx(dc, rel=1e-12)


def test_frequency_view_of_a_mimo_law_is_the_largest_singular_value_per_frequency():
    # Since issue 13 the MIMO symbol is certified: max_w sigma_max(I - P(e^jw) eta) (the per-sample gain matrix),
    # which bounds ||I - H A||_2 of every window (a block Toeplitz section of its symbol).
    from optilc.analysis.frequency_view import frequency_view

    built = design.build(spec.load(DESIGNS / "robust_mimo_2x2.yaml"))
    problem = built.problem()
    view = frequency_view(built.law, problem)
    assert view.computed and view.quantity == "sigma_max(I - P L)"
    assert view.peak["design model"] >= analysis.certify(built.law, problem).max_singular_value - 1e-9


def test_units_label_the_axes_and_a_wrong_count_is_refused():
    from optilc.errors import SpecError
    from optilc.report.design_sections import _axis_names

    built = design.build(spec.load(DESIGNS / "prefilter_unstable.yaml"))  # units: {time: s, outputs: m, inputs: N}
    history = built.run()
    names = _axis_names(built, history)
    assert names["output"] == ["output [m]"] and names["error"] == ["error e [m]"]
    assert names["norm"] == "error 2-norm [m]" and names["time"] == "s"
    assert names["input"] is None  # pre-filter: rho (m) and u (N) share the axes
    text = (DESIGNS / "example_5_1.yaml").read_text() + "units: {outputs: m, inputs: [N, N m]}\n"
    with pytest.raises(SpecError, match=r"^units\.inputs: expected one unit, or a list of 1 .*got a list of 2"):
        design.build(spec.loads(text))
    with pytest.raises(SpecError, match=r"^units\.outputs: expected a unit of 1-20 letters"):
        spec.loads((DESIGNS / "example_5_1.yaml").read_text() + "units: {outputs: '<b>m</b>'}\n")


MODEL_WORDS = ("design model", "plant", "arm", "simulated loop", "synthesis")


@pytest.mark.parametrize("stem", SHIPPED)
def test_every_shipped_report_states_only_true_plain_statements(stem, shipped_reports):
    """Each shipped design's page: the verdict first, no Python reprs, every figure names its model."""
    import html
    import re

    out = shipped_reports[stem]
    page = (out / "report.html").read_text()
    summary = json.loads((out / "summary.json").read_text())
    review = summary["review"]
    assert review["verdict"] in ("accept", "warn", "reject")
    assert all(set(f) == FINDING_KEYS and f["severity"] in ("pass", "warn", "fail") for f in review["findings"])
    assert page.index('id="verdict"') < page.index('class="summary"') < page.index("<main>")
    assert f'class="verdict verdict-{review["verdict"]}"' in page
    body = re.sub(r'<pre class="spec-text">.*?</pre>', "", re.sub(r"<svg.*?</svg>", "", page, flags=re.S), flags=re.S)
    text = html.unescape(re.sub(r"<[^>]+>", " ", body))
    for pattern in (r"\bNone\b", r"\bnan\b", r"\bNaN\b", r"array\(", r"\{'", r"\[\[", r"\d\.\d{9,}", r"n/a", r"\bTrue\b",
                    r"\bFalse\b"):
        found = re.search(pattern, text)
        assert not found, f"{stem}: {pattern!r} in the page: ...{text[max(0, found.start() - 60):found.end() + 20]}..."
    titles = re.findall(r"<figure>\s*<h3>(.*?)</h3>", page, flags=re.S)
    assert titles, f"{stem}: no figures"
    for title in titles:
        assert any(word in title for word in MODEL_WORDS), f"{stem}: the figure {title!r} does not name its model"


def test_an_actuator_that_clips_the_command_is_a_warning():
    # Example 5.1's last-trial input peaks at 30.6 (input_peak above); limits of +-20 clip it.
    text = (DESIGNS / "example_5_1.yaml").read_text() + "actuator: {lower: -20, upper: 20}\n"
    built = design.build(spec.loads(text))
    problem = built.problem()
    history = built.run()
    run = Verification(label="design model", history=history, assessment=studies.assess(history, built.law, problem))
    review = studies.review_design(analysis.certify(built.law, problem), [run], actuator=built.loop.actuator)
    clipped = next(f for f in review.findings if f.check == "input_peak" and f.threshold == 0.0)
    last = history.trials[-1]
    share = np.mean(np.any(np.abs(last.u_ff + last.u_fb - last.u_applied) > 0, axis=1))
    assert clipped.severity == "warn" and clipped.value == pytest.approx(share) and share > 0
    assert "clipped" in clipped.message and review.verdict != "accept"
