"""Tests of optilc.report.figures (inline SVG) and optilc.report.html (self-contained page)."""

from __future__ import annotations

import copy
import re
import xml.etree.ElementTree as ET

import jinja2
import numpy as np
import pytest

from optilc.errors import DimensionError
from optilc.report import figures
from optilc.report.html import format_cell, render_html, trusted_svg

_XMLNS = re.compile(r'xmlns(:\w+)?="[^"]*"')

N = 40
T = np.arange(N) * 0.01  # s
TRIALS = np.arange(21)


def _signal(channels: int) -> np.ndarray:
    """A smooth (N, channels) test signal, or (N,) for channels == 0."""
    columns = [np.sin(2.0 * np.pi * (j + 1) * T) for j in range(max(channels, 1))]
    return columns[0] if channels == 0 else np.column_stack(columns)


def _figure_calls(channels: int) -> dict[str, object]:
    """One call of every figure function, with (N, channels) signals (channels 0: (N,))."""
    r = _signal(channels)
    gains = np.linspace(0.0, 20.0, 41)
    return {
        "error_norm": lambda: figures.error_norm_figure(
            {"measured": 2.0 * 0.5**TRIALS, "nominal": 2.0 * 0.45**TRIALS}, rate=0.508166
        ),
        "tracking": lambda: figures.tracking_figure(
            T, r, {"trial 0": 0.0 * r, "trial 20": 0.98 * r}, time_unit="s"
        ),
        "inputs": lambda: figures.inputs_figure(
            T, {"u_ff (final)": r, "u_fb (final)": 0.1 * r}, ylabel="force [N]"
        ),
        "eigenvalues": lambda: figures.eigenvalue_figure(
            np.array([0.3 + 0.4j, 0.3 - 0.4j, -0.2, 0.0])
        ),
        "gain_sweep": lambda: figures.gain_sweep_figure(
            gains,
            {"spectral radius": np.abs(1 - gains / 18.7), "max singular value": 1 + 0 * gains},
            marks={"design eta": 9.2, "deadbeat": 18.7},
        ),
    }


def _assert_inline_svg(svg: str) -> ET.Element:
    """The contract of figures.figure_to_svg: bare, parseable, link-free <svg>."""
    root = ET.fromstring(svg)
    assert root.tag.endswith("svg")
    assert "<!DOCTYPE" not in svg
    assert "<?xml" not in svg
    assert "<metadata" not in svg
    assert "http" not in _XMLNS.sub("", svg)
    return root


def _text(root: ET.Element) -> str:
    """All text content of an SVG tree (labels are <text> with svg.fonttype none)."""
    return " ".join("".join(element.itertext()) for element in root.iter())


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("channels", [0, 1, 2], ids=["vector", "siso", "two-channel"])
@pytest.mark.parametrize("name", ["tracking", "inputs"])
def test_signal_figure_is_inline_svg(name: str, channels: int) -> None:
    _assert_inline_svg(_figure_calls(channels)[name]())


@pytest.mark.parametrize("name", ["eigenvalues", "gain_sweep"])
def test_figure_is_inline_svg(name: str) -> None:
    _assert_inline_svg(_figure_calls(1)[name]())


@pytest.mark.parametrize("name", ["tracking", "error_norm"])
def test_figure_is_deterministic(name: str) -> None:
    call = _figure_calls(2)[name]
    first = call()
    assert first == call()
    _assert_inline_svg(first)


def test_two_channel_figure_has_one_panel_per_channel() -> None:
    r = _signal(2)
    root = _assert_inline_svg(figures.tracking_figure(T, r, {"trial 0": r},
                                                     channel_names=["x [m]", "y [m]"]))
    text = _text(root)
    assert "x [m]" in text and "y [m]" in text and "time [s]" in text


def test_eigenvalue_multiplicity_is_annotated() -> None:
    eigenvalues = np.r_[np.full(59, 0.49 + 0.0j), [0.1 + 0.2j, 0.1 - 0.2j]]
    text = _text(_assert_inline_svg(figures.eigenvalue_figure(eigenvalues)))
    assert "59" in text


def test_group_eigenvalues_merges_to_relative_tolerance() -> None:
    values = np.r_[np.full(3, 0.5 + 0.0j), 0.5 + 1e-12, 0.25 + 0.0j]
    centres, counts = figures.group_eigenvalues(values)
    np.testing.assert_array_equal(counts, [4, 1])
    np.testing.assert_allclose(centres, [0.5, 0.25], rtol=0, atol=1e-11)


def test_error_norm_with_zero_and_nan_does_not_raise() -> None:
    norms = 2.0 * 0.5**TRIALS
    norms[-1] = 0.0  # exact convergence: not representable on a log axis
    with_gap = norms.copy()
    with_gap[3] = np.nan
    _assert_inline_svg(figures.error_norm_figure({"zero": norms, "gap": with_gap}, rate=0.0))
    _assert_inline_svg(figures.error_norm_figure({"all zero": np.zeros(3)}))


def test_rate_line_is_labelled() -> None:
    svg = figures.error_norm_figure({"measured": 2.0 * 0.5**TRIALS[:4]}, rate=0.508166)
    assert "theory: rate 0.508 per trial" in _text(_assert_inline_svg(svg))


def test_ids_differ_between_figures() -> None:
    calls = _figure_calls(1)
    ids = [set(re.findall(r'\bid="([^"]+)"', calls[name]())) for name in ("tracking", "inputs")]
    assert ids[0] and ids[1] and not ids[0] & ids[1]


def test_shape_mismatch_is_reported() -> None:
    with pytest.raises(DimensionError, match=r"signals\['trial 0'\].*\(40, n\)"):
        figures.tracking_figure(T, _signal(1), {"trial 0": np.zeros((N - 1, 1))})
    with pytest.raises(DimensionError, match="channels"):
        figures.tracking_figure(T, _signal(2), {"trial 0": _signal(1)})
    with pytest.raises(DimensionError, match="channel_names: expected 2 names, got 1"):
        figures.inputs_figure(T, {"u": _signal(2)}, channel_names=["u [N]"])
    with pytest.raises(ValueError, match="series: expected at least one series"):
        figures.error_norm_figure({})


# --------------------------------------------------------------------------------------------
# html
# --------------------------------------------------------------------------------------------
SVG = figures.eigenvalue_figure(np.array([0.5, -0.25]))


def _context() -> dict:
    """A small but complete report context."""
    return {
        "title": "optilc report: demo",
        "header": {
            "optilc_version": "0.1.0",
            "date": "2024-01-02T03:04:05Z",
            "spec_name": "demo",
            "spec_sha256": "ab" * 32,
            "spec_path": "designs/demo.toml",
            "libraries": {"numpy": "2.0.0", "scipy": "1.14.0"},
            "spec_text": "name: demo\nplant: {kind: transfer_function}\n",
        },
        "timings": [["synthesis solver", "0.3 s"]],
        "review": {"verdict": "warn", "word": "WARN", "meaning": "read the findings",
                   "deciding": ["stall (design model): the error stalls at 0.1 of trial 0's"]},
        "summary_line": "Converges monotonically: rate 0.5082 per trial.",
        "sections": [
            {
                "id": "convergence",
                "title": "Convergence certificate",
                "paragraphs": ["<script>alert(1)</script>", "rho < 1 & sigma < 1"],
                "tables": [{
                    "caption": "measures",
                    "columns": ["measure", "value", "ok", "count"],
                    "rows": [["spectral radius", 0.508166, True, 59],
                             ["transient peak", None, False, np.int64(3)]],
                }],
                "figures": [{"title": "eigenvalues", "svg": SVG, "caption": "unit circle"}],
                "notes": ["mismatch not modelled"],
            },
            {"id": "simulation", "title": "Simulated trials", "paragraphs": [], "tables": [],
             "figures": [], "notes": []},
        ],
    }


def test_render_html_contents() -> None:
    html = render_html(_context())
    assert html.startswith("<!DOCTYPE html>")
    for text in ("Convergence certificate", "Simulated trials", "ab" * 32, "designs/demo.toml",
                 'href="#convergence"', 'id="simulation"', "<details>", "scipy", "1.14.0",
                 "mismatch not modelled"):
        assert text in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "rho &lt; 1 &amp; sigma &lt; 1" in html
    assert SVG in html


def test_render_html_is_self_contained() -> None:
    html = render_html(_context())
    lowered = html.lower()
    assert "<script" not in lowered
    assert "<link" not in lowered
    assert 'src="http' not in lowered
    assert "@import" not in lowered
    assert "http" not in _XMLNS.sub("", html)


def test_table_cells_are_formatted() -> None:
    html = render_html(_context())
    assert ">0.5082<" in html  # 0.508166 to 4 significant digits
    assert ">\u2014<" in html  # None
    assert ">yes<" in html and ">no<" in html
    assert ">59<" in html and ">3<" in html


@pytest.mark.parametrize(
    ("value", "text"),
    [(0.508166, "0.5082"), (np.float64(12345.678), "1.235e+04"), (7, "7"), (True, "yes"),
     (np.bool_(False), "no"), (None, "\u2014"), ("eta", "eta"), (float("nan"), "nan")],
)
def test_format_cell(value: object, text: str) -> None:
    assert format_cell(value) == text


@pytest.mark.parametrize(
    ("remove", "match"),
    [(("header", "spec_sha256"), "spec_sha256"), (("sections", 0, "notes"), "notes"),
     (("sections", 0, "figures", 0, "svg"), "svg"), (("summary_line",), "summary_line")],
)
def test_missing_key_raises(remove: tuple, match: str) -> None:
    context = copy.deepcopy(_context())
    parent = context
    for key in remove[:-1]:
        parent = parent[key]
    del parent[remove[-1]]
    with pytest.raises(jinja2.UndefinedError, match=match):
        render_html(context)


@pytest.mark.parametrize(
    "markup",
    ["<p>not svg</p>", '<svg><script>alert(1)</script></svg>',
     '<svg><rect onload="alert(1)"/></svg>', '<svg><image href="http://example.org/x.png"/></svg>'],
)
def test_untrusted_svg_is_rejected(markup: str) -> None:
    with pytest.raises(ValueError, match="figure svg"):
        trusted_svg(markup)


# --------------------------------------------------------------------------------------------
# figures of the delay, identification and Monte Carlo studies (issue 4, items 4-5)
# --------------------------------------------------------------------------------------------
def _study_figure_calls() -> dict[str, object]:
    gains = np.geomspace(0.1, 100.0, 31)
    rho = {"d = 1": np.abs(1 - gains / 18.7), "d = 0": 1 + 0 * gains}
    sigma = {"d = 1": 1 + gains / 50, "d = 0": 1 + gains}
    k = np.arange(8)
    h = 0.5 ** k
    return {
        "delay_sweep": lambda: figures.delay_sweep_figure(
            gains, rho, sigma, ranges={"d = 1": ((0.0, 37.4), None), "d = 0": (None, None)},
            marks={"simulated eta": 9.2}, log_gains=True),
        "variance_profile": lambda: figures.variance_profile_figure(
            0.1 * np.arange(50), {"Monte Carlo": 1e-3 * (1 + 0.1 * np.sin(np.arange(50)))}, 1e-3 * np.ones(50),
            band=(0.8e-3 * np.ones(50), 1.2e-3 * np.ones(50)), stationary=1.05e-3 * np.ones(50)),
        "markov_estimate": lambda: figures.markov_estimate_figure(h, h + 0.01, h - 0.02, h + 0.04,
                                                                  threshold=0.03 * np.ones(8)),
    }


@pytest.mark.parametrize("name", ["delay_sweep", "variance_profile", "markov_estimate"])
def test_study_figure_is_inline_deterministic_svg(name: str) -> None:
    call = _study_figure_calls()[name]
    first = call()
    assert first == call()
    root = _assert_inline_svg(first)
    if name == "delay_sweep":
        text = _text(root)
        assert "d = 1" in text and "simulated eta = 9.2" in text


def test_delay_sweep_shape_mismatch_is_reported() -> None:
    gains = np.linspace(0, 1, 5)
    with pytest.raises(DimensionError, match=r"curves\['d = 1'\]: expected shape \(5,\) to match gains, got \(4,\)"):
        figures.delay_sweep_figure(gains, {"d = 1": np.ones(4)}, {"d = 1": np.ones(5)})


def test_variance_profile_shape_mismatch_is_reported() -> None:
    with pytest.raises(DimensionError, match=r"predicted: expected shape \(5,\) to match times, got \(4,\)"):
        figures.variance_profile_figure(np.arange(5.0), {"Monte Carlo": np.ones(5)}, np.ones(4))
