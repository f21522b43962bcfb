"""Ctrl-C and SIGTERM end a design with one line and exit 130 / 143, leaving a previous report as it
was; an output folder the report cannot be written into is refused before any computing (issue
"hostile input", item 5, first part). The real `optilc` command, on the longest shipped design."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from optilc import cli

REPO = Path(__file__).resolve().parents[1]
SLOW = REPO / "designs" / "robot_ailc_3dof.yaml"  # about 20 s: long enough to be interrupted mid-trials


def _optilc() -> list[str]:
    found = shutil.which("optilc", path=str(Path(sys.executable).parent))
    return [found] if found else [sys.executable, "-m", "optilc.cli"]


@pytest.mark.parametrize("signum, code, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
def test_a_signal_ends_the_run_in_one_line_and_keeps_the_previous_report(tmp_path, signum, code, word):
    out = tmp_path / "report"
    out.mkdir()
    (out / "report.html").write_text("previous report")
    (out / "summary.json").write_text('{"previous": true}')
    process = subprocess.Popen([*_optilc(), "design", str(SLOW), "--out", str(out), "--force"],
                               stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    first = process.stderr.readline()  # "optilc: certificate: ...": main() is running, trials follow
    assert first.startswith("optilc: "), first
    process.send_signal(signum)
    rest = process.stderr.read()
    assert process.wait(timeout=60) == code, rest
    lines = [line for line in rest.splitlines() if line.strip()]
    assert "Traceback" not in rest
    assert lines[-1].startswith(f"optilc: {word}") and "previous one is unchanged" in lines[-1]
    assert (out / "report.html").read_text() == "previous report"
    assert (out / "summary.json").read_text() == '{"previous": true}'
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "summary.json"]  # no litter


def test_an_output_under_a_file_is_refused_before_computing(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    assert cli.main(["design", str(SLOW), "--out", str(tmp_path / "file" / "report"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--out: cannot create" in err and "is a file, not a folder" in err


def test_an_unwritable_output_folder_is_refused_before_computing(tmp_path, capsys, monkeypatch):
    # As root every folder is writable for os.access, so the refusal is simulated at os.access.
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == tmp_path else real_access(path, mode))
    assert cli.main(["design", str(SLOW), "--out", str(tmp_path / "new" / "report"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"--out: cannot write the report into {tmp_path / 'new' / 'report'}: {tmp_path} is not writable" in err
    assert not (tmp_path / "new").exists()
