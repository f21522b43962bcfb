"""The same spec and seed give byte-identical summary.json and report.html, apart from the date and
the durations, which stay in named places (issue 15, item 6).

Every shipped design is designed a second time and compared byte for byte with the session's
first run (``shipped_reports``) once the named places are blanked: in summary.json the keys
``VOLATILE_KEYS``, in report.html the date and the ``<details class="timings">`` block.
"""

from __future__ import annotations

import contextlib
import io
import json
import re

import pytest

from optilc import cli
from tests.conftest import DESIGNS, SHIPPED

#: summary.json keys whose values are the date or a duration (nothing else may differ).
VOLATILE_KEYS = frozenset({"date", "solve_time", "trial_seconds", "build_time", "seconds"})
_TIMINGS = re.compile(r'<details class="timings">.*?</details>', re.S)


def _blank_summary(value):
    if isinstance(value, dict):
        return {k: ("<volatile>" if k in VOLATILE_KEYS else _blank_summary(v)) for k, v in value.items()}
    if isinstance(value, list):
        return [_blank_summary(v) for v in value]
    return value


def _blank_page(page: str, date: str) -> str:
    return _TIMINGS.sub("<timings/>", page).replace(date, "<date>")


@pytest.mark.parametrize("stem", SHIPPED)
def test_a_second_run_is_byte_identical_apart_from_dates_and_durations(stem, shipped_reports, tmp_path):
    first = shipped_reports[stem]
    out = tmp_path / stem
    with contextlib.redirect_stderr(io.StringIO()):
        code = cli.main(["design", str(DESIGNS / f"{stem}.yaml"), "--out", str(out), "--quiet", "--strict"])
    assert code == shipped_reports.codes[stem]
    summaries = [json.loads((d / "summary.json").read_text()) for d in (first, out)]
    # The same keys in the same order and the same digits (json keeps both), once the volatile values are blanked.
    blanked = [json.dumps(_blank_summary(s), indent=2) for s in summaries]
    assert blanked[0] == blanked[1]
    pages = [_blank_page((d / "report.html").read_text(), s["date"]) for d, s in zip((first, out), summaries)]
    if pages[0] != pages[1]:
        lines = [p.splitlines() for p in pages]
        where = next(i for i, (a, b) in enumerate(zip(*lines)) if a != b)
        pytest.fail(f"report.html differs at line {where + 1}: {lines[0][where][:160]!r} != {lines[1][where][:160]!r}")
    # The law artifact has no date or duration at all: byte for byte (law.npz has fixed zip timestamps).
    for name in ("law.json", "law.npz", "u_ff.csv"):
        assert (first / "law" / name).read_bytes() == (out / "law" / name).read_bytes(), f"law/{name} differs"
