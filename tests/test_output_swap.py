"""The output directory holds a complete report pair at every instant (optilc.report.output_dir).

Writers are killed at random moments (seeded), SIGKILL included, readers look at the directory
while it is replaced, two runs replace it at once; each time the pair in place must be whole and
from one run, and the litter of killed runs must go with the next run.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from optilc.report import output_dir

REPO = Path(__file__).resolve().parents[1]
SHORT = (REPO / "designs" / "example_5_1.yaml").read_text().replace("trials: 20", "trials: 2")

pytestmark = pytest.mark.skipif(not output_dir.ATOMIC_EXCHANGE, reason="renameat2(RENAME_EXCHANGE) not available")


def _pair(index: int) -> dict:
    return {"report.html": f"<html>run {index}</html>\n" + "x" * 50_000, "summary.json": json.dumps({"run": index})}


def _writer(target: str, start: int, keep_old: bool = False) -> None:
    """Replace the pair forever (until killed), numbering the runs.

    ``keep_old``: the replaced directories are kept instead of deleted, so a reader holding one
    open can still read the pair it saw (the test of what the path showed at one instant).
    """
    if keep_old:
        output_dir.shutil.rmtree = lambda path, ignore_errors=False: None
    for index in range(start, start + 10**9):
        output_dir.replace_directory(Path(target), _pair(index))


def _read_pair(target: Path) -> tuple[int, int]:
    """The run numbers of report.html and summary.json, read through one directory descriptor.

    The descriptor is the directory the path named at the instant it was opened, so both files
    come from that instant's directory even if it is exchanged while they are read.
    """
    directory = os.open(target, os.O_RDONLY)
    try:
        def read(name):
            fd = os.open(name, os.O_RDONLY, dir_fd=directory)
            with os.fdopen(fd, encoding="utf-8") as handle:
                return handle.read()
        html, summary = read("report.html"), read("summary.json")
    finally:
        os.close(directory)
    assert html.endswith("x" * 50_000), "report.html is not complete"
    return int(html.split("run ")[1].split("<")[0]), json.loads(summary)["run"]


def _siblings(target: Path) -> list[str]:
    return [p.name for p in target.parent.iterdir() if ".optilc-" in p.name]


def test_the_pair_is_whole_and_from_one_run_at_every_instant(tmp_path):
    target = tmp_path / "out"
    output_dir.replace_directory(target, _pair(0))
    (target / "notes.txt").write_text("kept")
    writer = multiprocessing.get_context("fork").Process(target=_writer, args=(str(target), 1, True))
    writer.start()
    seen, reads, deadline = set(), 0, time.perf_counter() + 1.5
    try:
        while time.perf_counter() < deadline:
            report, summary = _read_pair(target)
            assert report == summary
            seen.add(report)
            reads += 1
    finally:
        writer.kill()
        writer.join()
    assert reads > 100 and len(seen) > 10  # the directory really was replaced while it was read
    assert (target / "notes.txt").read_text() == "kept"


def test_sigkill_at_random_moments_leaves_a_whole_pair_and_the_next_run_cleans_up(tmp_path):
    rng = np.random.default_rng(15)
    target = tmp_path / "out"
    output_dir.replace_directory(target, _pair(0))
    for kill in range(20):
        writer = multiprocessing.get_context("fork").Process(target=_writer, args=(str(target), 1000 * (kill + 1)))
        writer.start()
        time.sleep(rng.uniform(0.0, 0.05))
        os.kill(writer.pid, signal.SIGKILL)
        writer.join()
        report, summary = _read_pair(target)
        assert report == summary
    output_dir.replace_directory(target, _pair(1))  # the next run removes the dead runs' siblings
    assert _siblings(target) == []
    assert _read_pair(target) == (1, 1)


def test_two_writers_at_once_both_succeed(tmp_path):
    target = tmp_path / "out"
    context = multiprocessing.get_context("fork")

    def write_many(start):
        for index in range(start, start + 40):
            output_dir.replace_directory(target, _pair(index))

    writers = [context.Process(target=write_many, args=(start,)) for start in (0, 100)]
    for writer in writers:
        writer.start()
    for writer in writers:
        writer.join(60)
    assert [writer.exitcode for writer in writers] == [0, 0]
    report, summary = _read_pair(target)
    assert report == summary and report in (39, 139)
    assert _siblings(target) == []


def test_litter_of_the_earlier_file_by_file_writer_is_cleaned_and_a_stranded_report_restored(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    dead = 2**22 + 12345  # above the default pid_max of 2**22: no such process
    (target / f".report.html.{dead}.old").write_text("<html>old</html>")
    (target / f".summary.json.{dead}.new").write_text("{half")
    (target / "summary.json").write_text('{"run": 7}')
    removed = output_dir.clean_litter(target)
    assert sorted(p.name for p in removed) == sorted([f".report.html.{dead}.old", f".summary.json.{dead}.new"])
    assert (target / "report.html").read_text() == "<html>old</html>"  # put back, not deleted
    assert sorted(p.name for p in target.iterdir()) == ["report.html", "summary.json"]


def _design(out: Path, spec: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "optilc.cli", "design", str(spec), "--out", str(out), "--force",
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _whole_report_pair(out: Path) -> str:
    """The date both files carry (they come from one run), after checking both are complete."""
    summary = json.loads((out / "summary.json").read_text())
    page = (out / "report.html").read_text()
    assert page.rstrip().endswith("</html>")
    assert summary["date"] in page
    return summary["date"]


def test_the_real_command_killed_at_random_moments(tmp_path):
    spec = tmp_path / "short.yaml"
    spec.write_text(SHORT)
    out = tmp_path / "OUT"
    started = time.perf_counter()
    first = _design(out, spec)
    assert first.wait(120) == 0, first.stderr.read()
    duration = time.perf_counter() - started
    dates = {_whole_report_pair(out)}
    rng = np.random.default_rng(7)
    signals = [signal.SIGKILL, signal.SIGTERM, signal.SIGINT]
    for kill in range(5):
        run = _design(out, spec)
        time.sleep(rng.uniform(0.3, 1.1) * duration)
        chosen = signals[kill % 3]
        run.send_signal(chosen)
        code = run.wait(120)
        err = run.stderr.read()
        # 130 / 143: the CLI's own exit; -15 / -2: the signal came after main() returned (the run was done).
        assert code in (0, -signal.SIGKILL, 130, 143, -signal.SIGTERM, -signal.SIGINT), (chosen, code, err)
        assert "Traceback" not in err
        if code in (-signal.SIGTERM, -signal.SIGINT):
            assert "optilc: verdict:" in err
        dates.add(_whole_report_pair(out))
    last = _design(out, spec)
    assert last.wait(120) == 0
    _whole_report_pair(out)
    assert not [p.name for p in tmp_path.iterdir() if ".optilc-" in p.name]


def test_two_concurrent_force_runs_of_the_real_command_both_succeed(tmp_path):
    spec = tmp_path / "short.yaml"
    spec.write_text(SHORT)
    out = tmp_path / "OUT"
    runs = [_design(out, spec), _design(out, spec)]
    codes = [run.wait(180) for run in runs]
    assert codes == [0, 0], [run.stderr.read() for run in runs]
    _whole_report_pair(out)
