"""Every shipped design's report in a real browser: headless Chromium driven by playwright.

Each designs/*.yaml is designed once with the real CLI (the session fixture ``shipped_reports`` of
conftest.py) and its report.html opened from its file:// URL at a desktop (1400 x 900) and a phone
(390 x 844) viewport. Per report and width the test asserts

- no console error and no uncaught page error;
- no request other than the report's own file:// URL (every other one is aborted and named): the
  page is self-contained, so it reads the same offline and in a mail attachment;
- the verdict box ``#verdict`` is visible without scrolling: its bounding box lies inside the
  first viewport;
- no horizontal page overflow: ``document.scrollingElement.scrollWidth <= window.innerWidth``
  (tables scroll inside their ``.table-wrap``, figures are SVGs at width 100%); on failure the
  widest elements are named;
- every figure (``figure svg``) has a non-zero rendered width and height.

A full-page screenshot of each report at each width is saved under the test's tmp folder and, when
the environment variable ``OPTILC_SCREENSHOTS=DIR`` is set, into DIR (``STEM-WIDTH.png``), for a
person to look at.

The browser is Debian's ``chromium`` package (``.ci/run`` installs it), launched by playwright from
PyPI with ``executable_path``; ``playwright install`` (a download) is never needed. Without chromium
or playwright the test is skipped, except under CI (``CI=true``), where it fails.
"""

from __future__ import annotations

import base64
import os
import shutil
from pathlib import Path

import pytest

from tests.conftest import SHIPPED

VIEWPORTS = {1400: 900, 390: 844}  # width: height (a desktop window; a phone, iPhone 12-14 size)
CHROMIUM = shutil.which("chromium")

# The elements wider than the viewport, for the failure message of the overflow check.
_WIDEST = """() => {
  const width = window.innerWidth;
  const out = [];
  for (const el of document.querySelectorAll('body *')) {
    const box = el.getBoundingClientRect();
    if (box.right > width + 0.5 && !el.closest('.table-wrap, pre')) {
      const cls = (el.getAttribute('class') || '').trim().replace(/\\s+/g, '.');
      out.push(`${el.tagName.toLowerCase()}${el.id ? '#' + el.id : ''}${cls ? '.' + cls : ''} right=${Math.round(box.right)}`);
    }
  }
  return out.slice(0, 8);
}"""


def _browser_missing_reason() -> str | None:
    """Why the browser test cannot run here, or None when it can."""
    if CHROMIUM is None:
        return "no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[test]')"
    return None


@pytest.fixture(scope="session")
def chromium_executable() -> str:
    """The system's chromium; skips without it (or without playwright), fails instead under ``CI=true``.

    Session-scoped so that pytest sets it up before the session fixture ``shipped_reports``: a
    missing browser skips or fails at once, before minutes of designs.
    """
    reason = _browser_missing_reason()
    if reason is not None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but the browser test cannot run: {reason}")
        pytest.skip(reason)
    return CHROMIUM


@pytest.fixture(scope="module")
def browser(chromium_executable):
    """Headless Chromium (the system's ``chromium``) under playwright, for the whole module."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=chromium_executable, headless=True)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="module")
def screenshot_dirs(tmp_path_factory) -> list[Path]:
    """The pytest tmp folder for the screenshots, and ``$OPTILC_SCREENSHOTS`` when it is set."""
    dirs = [tmp_path_factory.mktemp("screenshots")]
    if os.environ.get("OPTILC_SCREENSHOTS"):
        dirs.append(Path(os.environ["OPTILC_SCREENSHOTS"]))
        dirs[-1].mkdir(parents=True, exist_ok=True)
    return dirs


def _open(browser, url: str, width: int):
    """A fresh page of ``width`` x VIEWPORTS[width] at ``url``; returns (page, errors, foreign request URLs)."""
    context = browser.new_context(viewport={"width": width, "height": VIEWPORTS[width]})
    errors: list[str] = []
    foreign: set[str] = set()  # every URL but the report's: aborted by the route, seen by the request event

    def route(request_route):
        if request_route.request.url == url:
            request_route.continue_()
        else:
            foreign.add(request_route.request.url)
            request_route.abort()

    context.route("**/*", route)
    page = context.new_page()
    page.on("console", lambda message: errors.append(f"console {message.type}: {message.text}")
            if message.type == "error" else None)
    page.on("pageerror", lambda error: errors.append(f"page error: {error}"))
    page.on("request", lambda request: None if request.url == url else foreign.add(request.url))
    page.goto(url, wait_until="load")
    return page, errors, foreign


def _screenshot(page, paths: list[Path]) -> None:
    """A full-page PNG of ``page`` into every path.

    Chromium's own capture (CDP ``Page.captureScreenshot`` with ``optimizeForSpeed``) takes about
    half the time of playwright's ``page.screenshot(full_page=True)`` on these 8,000-16,000 px pages.
    """
    size = page.evaluate("[document.scrollingElement.scrollWidth, document.scrollingElement.scrollHeight]")
    session = page.context.new_cdp_session(page)
    shot = session.send("Page.captureScreenshot", {
        "format": "png", "captureBeyondViewport": True, "optimizeForSpeed": True,
        "clip": {"x": 0, "y": 0, "width": size[0], "height": size[1], "scale": 1}})
    data = base64.b64decode(shot["data"])
    for path in paths:
        path.write_bytes(data)


@pytest.mark.slow
@pytest.mark.parametrize("stem", SHIPPED)
def test_the_report_reads_in_a_browser(stem, chromium_executable, browser, screenshot_dirs, shipped_reports):
    assert shipped_reports.codes[stem] in (0, 3), (
        f"{stem}: optilc design exited {shipped_reports.codes[stem]}: {shipped_reports.stderr[stem]}")
    problems = _page_problems(browser, shipped_reports[stem] / "report.html", stem, screenshot_dirs)
    assert not problems, "\n".join(problems)


@pytest.mark.slow
def test_the_report_of_measured_trials_reads_in_a_browser(chromium_executable, browser, screenshot_dirs,
                                                          shipped_reports, tmp_path):
    """``optilc report LAW_DIR`` (issue 12) uses the same page: the same checks on three logged trials."""
    import shutil
    import subprocess
    import sys

    from optilc.machine.artifact import load_law
    from optilc.machine.trial_files import signals_csv_text

    law = tmp_path / "law"
    shutil.copytree(shipped_reports["example_5_1"] / "law", law)
    artifact = load_law(law)
    optilc = str(Path(sys.executable).parent / "optilc")
    for k in range(3):
        trial = tmp_path / f"trial{k}.csv"
        trial.write_text(signals_csv_text(artifact.t, {"y": artifact.reference - artifact.arrays["trials.e_measured"][k],
                                                       "u_ff": artifact.arrays["trials.u_ff"][k]}))
        made = subprocess.run([optilc, "learn", str(law), "--trial", str(trial)], capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
    made = subprocess.run([optilc, "report", str(law)], capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    problems = _page_problems(browser, law / "report" / "report.html", "measured-example_5_1", screenshot_dirs)
    assert not problems, "\n".join(problems)


def _page_problems(browser, report: Path, stem: str, screenshot_dirs) -> list[str]:
    """What is wrong with one report page at each viewport width (empty: nothing)."""
    url = report.resolve().as_uri()
    problems = []
    for width in VIEWPORTS:
        page, errors, foreign = _open(browser, url, width)
        try:
            where = f"{stem} at {width} px"
            problems += [f"{where}: {error}" for error in errors]
            problems += [f"{where}: a request left the file: {request}" for request in sorted(foreign)]
            geometry = page.evaluate("""() => ({
                inner: [window.innerWidth, window.innerHeight], scrollY: window.scrollY,
                scrollWidth: document.scrollingElement.scrollWidth})""")
            inner_width, inner_height = geometry["inner"]
            verdict = page.locator("#verdict")
            box = verdict.bounding_box() if verdict.count() == 1 else None
            if box is None or not verdict.is_visible():
                problems.append(f"{where}: no visible #verdict box")
            elif not (geometry["scrollY"] == 0 and box["x"] >= 0 and box["y"] >= 0
                      and box["x"] + box["width"] <= inner_width and box["y"] + box["height"] <= inner_height):
                problems.append(f"{where}: #verdict is not inside the first viewport ({inner_width} x {inner_height}): "
                                f"x {box['x']:.0f}..{box['x'] + box['width']:.0f}, "
                                f"y {box['y']:.0f}..{box['y'] + box['height']:.0f}")
            if geometry["scrollWidth"] > inner_width:
                problems.append(f"{where}: the page overflows horizontally (scrollWidth {geometry['scrollWidth']} > "
                                f"{inner_width}); widest: {page.evaluate(_WIDEST)}")
            sizes = page.evaluate("""() => Array.from(document.querySelectorAll('figure svg'), svg => {
                const box = svg.getBoundingClientRect(); return [box.width, box.height]; })""")
            if not sizes:
                problems.append(f"{where}: no figure")
            for index, (figure_width, figure_height) in enumerate(sizes):
                if not (figure_width > 0 and figure_height > 0):
                    problems.append(f"{where}: figure {index + 1} of {len(sizes)} has no rendered size "
                                    f"({figure_width} x {figure_height})")
            _screenshot(page, [folder / f"{stem}-{width}.png" for folder in screenshot_dirs])
        finally:
            page.context.close()
    return problems
