"""optilc learn / status / report LAW_DIR / export (optilc.machine): one run-to-run step per measured trial.

The machine here is the design model itself, simulated by optilc (the end-to-end test against a
machine optilc does not know is tests/test_machine_end_to_end.py): then every step must issue
exactly the feed-forward the design's own simulation used, which checks the whole chain (trial
file -> checks -> law update -> actuator -> NEXT.csv -> log) against the simulation.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from optilc import cli
from optilc.errors import SpecError
from optilc.machine import learn_step, load_law, status_text, write_measured_report
from optilc.machine.trial_files import signals_csv_text

ROOT = Path(__file__).resolve().parent.parent
OPTILC = str(Path(sys.executable).parent / "optilc")


@pytest.fixture(scope="module")
def designed(tmp_path_factory) -> Path:
    """example_5_1 designed by the real command (20 trials on the design model)."""
    out = tmp_path_factory.mktemp("learn") / "design"
    made = subprocess.run([OPTILC, "design", str(ROOT / "designs" / "example_5_1.yaml"), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    return out


@pytest.fixture
def law_dir(designed, tmp_path) -> Path:
    """A fresh copy of the artifact (no trials recorded)."""
    import shutil

    shutil.copytree(designed / "law", tmp_path / "law")
    return tmp_path / "law"


def simulated_trial(artifact, k: int, folder: Path, *, t0: float = 0.0, name: str | None = None,
                    columns: dict | None = None) -> Path:
    """Trial k of the design's simulation as a machine would log it: t, y (+ noise: r - e_measured), u_ff."""
    arrays = artifact.arrays
    signals = columns or {"y": artifact.reference - arrays["trials.e_measured"][k], "u_ff": arrays["trials.u_ff"][k]}
    path = folder / (name or f"trial{k}.csv")
    rows = len(next(iter(signals.values())))
    path.write_text(signals_csv_text((artifact.t + t0)[:rows], signals))
    return path


def read_next(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_steps_on_the_design_model_issue_the_simulations_feed_forward(law_dir, tmp_path):
    artifact = load_law(law_dir)
    simulated = artifact.simulated_u_ff()
    scale = float(np.max(np.abs(simulated)))
    for k in range(5):
        trial = simulated_trial(artifact, k, tmp_path, t0=100.0)  # a machine clock that does not start at 0
        outcome = learn_step(law_dir, trial, out=tmp_path / "next.csv")
        assert outcome.trial == k and not outcome.recovered
        np.testing.assert_allclose(outcome.error_norm, artifact.arrays["trials.error_norm"][k], rtol=1e-12)
        table = read_next(tmp_path / "next.csv")
        np.testing.assert_allclose(table[:, 0], artifact.t + 100.0, rtol=1e-15)
        np.testing.assert_allclose(table[:, 1], simulated[k + 1][:, 0], rtol=0, atol=1e-12 * scale)
    with sqlite3.connect(law_dir / "trials.sqlite") as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        rows = db.execute("SELECT trial, trial_sha256, error_norm FROM trials ORDER BY trial").fetchall()
    assert [row[0] for row in rows] == [0, 1, 2, 3, 4]
    assert rows[2][1] == hashlib.sha256((tmp_path / "trial2.csv").read_bytes()).hexdigest()
    text = status_text(law_dir)
    assert "5 trial(s) recorded" in text and f"{rows[4][2]:.4g}" in text
    assert f"{artifact.arrays['trials.error_norm'][4]:.4g}" in text  # the simulated column beside it


def test_the_cli_refuses_a_duplicate_and_an_out_of_order_trial_and_writes_nothing(law_dir, tmp_path, capsys):
    artifact = load_law(law_dir)
    out = tmp_path / "next.csv"
    for k in range(3):
        assert cli.main(["learn", str(law_dir), "--trial", str(simulated_trial(artifact, k, tmp_path)),
                         "--out", str(out)]) == 0
    before = out.read_bytes()
    assert cli.main(["learn", str(law_dir), "--trial", str(tmp_path / "trial1.csv"), "--out", str(out)]) == 2
    assert "recorded before, as trial 1" in capsys.readouterr().err
    # Trial 1's input played again, with a different measurement: out of order.
    old = simulated_trial(artifact, 1, tmp_path, name="again.csv", columns={
        "y": artifact.reference - artifact.arrays["trials.e_measured"][1] + 1e-3, "u_ff": artifact.arrays["trials.u_ff"][1]})
    assert cli.main(["learn", str(law_dir), "--trial", str(old), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "out of order: this trial played the input issued after trial 0" in err and "Traceback" not in err
    assert out.read_bytes() == before
    with sqlite3.connect(law_dir / "trials.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM trials").fetchone()[0] == 3


@pytest.mark.parametrize(("change", "match"), [
    (lambda s: {**s, "y": s["y"][:-1], "u_ff": s["u_ff"][:-1]}, "expected 60 samples"),
    (lambda s: {**s, "y": np.hstack([s["y"], s["y"]])}, r"expected 1 y column\(s\) \(y\), got 2"),
    (lambda s: {"y": s["y"]}, "u_ff"),
])
def test_a_trial_that_does_not_fit_the_law_is_refused(law_dir, tmp_path, change, match):
    artifact = load_law(law_dir)
    signals = {"y": artifact.reference - artifact.arrays["trials.e_measured"][0], "u_ff": artifact.arrays["trials.u_ff"][0]}
    trial = simulated_trial(artifact, 0, tmp_path, columns=change(signals))
    with pytest.raises(SpecError, match=match):
        learn_step(law_dir, trial, out=tmp_path / "next.csv")
    assert not (tmp_path / "next.csv").exists()


def test_a_trial_off_the_time_grid_is_refused(law_dir, tmp_path):
    artifact = load_law(law_dir)
    path = simulated_trial(artifact, 0, tmp_path)
    rows = path.read_text().splitlines()
    fields = rows[20].split(",")
    fields[0] = repr(float(fields[0]) + 0.01)  # 0.01 s late on a 1.5 s grid
    rows[20] = ",".join(fields)
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(SpecError, match=r"column 't': expected the law's time grid t0 \+ k\*1.5 s, got a time off by "
                                        r"0.01 s at sample 19"):
        learn_step(law_dir, path, out=tmp_path / "next.csv")


def test_next_csv_is_not_overwritten_unless_it_is_the_last_issued_input_or_forced(law_dir, tmp_path):
    artifact = load_law(law_dir)
    out = tmp_path / "next.csv"
    out.write_text("someone else's file\n")
    with pytest.raises(SpecError, match="exists and is neither the input this law issued last nor the one this "
                                        "trial applied; not overwritten"):
        learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=out)
    assert out.read_text() == "someone else's file\n"
    learn_step(law_dir, tmp_path / "trial0.csv", out=out, force=True)
    learn_step(law_dir, simulated_trial(artifact, 1, tmp_path), out=out)  # its own previous output: replaced
    # The file a trial played (the first trial's zeros, written by hand) may be replaced by its successor.
    played = tmp_path / "played.csv"
    played.write_text(signals_csv_text(artifact.t, {"u_ff": artifact.simulated_u_ff()[2]}))
    learn_step(law_dir, simulated_trial(artifact, 2, tmp_path), out=played)
    np.testing.assert_allclose(read_next(played)[:, 1], artifact.simulated_u_ff()[3][:, 0], rtol=0, atol=1e-11)


def test_a_step_killed_between_commit_and_rename_is_resumed_from_the_log(law_dir, tmp_path, monkeypatch):
    import os

    artifact = load_law(law_dir)
    out = tmp_path / "next.csv"
    learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=out)
    first = out.read_bytes()
    real_replace = os.replace

    def killed(source, target):
        raise KeyboardInterrupt  # the process dies right after the commit, before NEXT.csv moves

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        learn_step(law_dir, simulated_trial(artifact, 1, tmp_path), out=out)
    monkeypatch.setattr(os, "replace", real_replace)
    assert out.read_bytes() == first  # the old NEXT.csv, whole
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".next.csv")]  # the staged file is removed
    outcome = learn_step(law_dir, tmp_path / "trial1.csv", out=out)
    assert outcome.recovered and outcome.trial == 1
    np.testing.assert_allclose(read_next(out)[:, 1], artifact.simulated_u_ff()[2][:, 0], rtol=0, atol=1e-12 * 10)
    with pytest.raises(SpecError, match="recorded before, as trial 1"):  # now NEXT.csv is intact: a duplicate
        learn_step(law_dir, tmp_path / "trial1.csv", out=out)


def test_the_actuator_limits_the_issued_input(law_dir, tmp_path):
    meta = json.loads((law_dir / "law.json").read_text())
    meta["design_model"]["actuator"] = {"lower": None, "upper": [0.5], "rate": None}
    (law_dir / "law.json").write_text(json.dumps(meta))
    artifact = load_law(law_dir)
    outcome = learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=tmp_path / "next.csv")
    issued = read_next(tmp_path / "next.csv")[:, 1]
    unlimited = artifact.simulated_u_ff()[1][:, 0]
    np.testing.assert_allclose(issued, np.minimum(unlimited, 0.5), rtol=0, atol=1e-12 * 10)
    assert outcome.clipped == int(np.count_nonzero(unlimited > 0.5)) > 0


def test_a_law_optilc_learn_cannot_run_is_refused_with_its_reason(law_dir, tmp_path):
    meta = json.loads((law_dir / "law.json").read_text())
    meta["learn"] = {"supported": False, "reason": "Newton ILC simulates the non-linear design model"}
    (law_dir / "law.json").write_text(json.dumps(meta))
    with pytest.raises(SpecError, match="optilc learn cannot run this p_type law: Newton ILC simulates"):
        learn_step(law_dir, tmp_path / "any.csv")


def test_a_trial_log_of_another_law_is_refused(law_dir, tmp_path):
    artifact = load_law(law_dir)
    learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=tmp_path / "next.csv")
    meta = json.loads((law_dir / "law.json").read_text())
    meta["parameters"]["eta"] = 5.0
    (law_dir / "law.json").write_text(json.dumps(meta))
    with pytest.raises(SpecError, match="this trial log belongs to another law"):
        learn_step(law_dir, simulated_trial(artifact, 1, tmp_path), out=tmp_path / "next.csv")


def test_the_report_of_measured_trials_has_the_review_and_both_runs(law_dir, tmp_path):
    artifact = load_law(law_dir)
    with pytest.raises(SpecError, match="no trial recorded yet"):
        write_measured_report(law_dir)
    for k in range(4):
        learn_step(law_dir, simulated_trial(artifact, k, tmp_path), out=tmp_path / "next.csv")
    written = write_measured_report(law_dir)
    assert sorted(p.name for p in written) == ["report.html", "summary.json"]
    summary = json.loads((law_dir / "report" / "summary.json").read_text())
    machine = summary["verification"]["actual"]
    assert summary["measured"]["trials"] == 4 and machine["trials"] == 3 and machine["plant"] == "machine (measured)"
    np.testing.assert_allclose(machine["error_norm"], artifact.arrays["trials.error_norm"][:4], rtol=1e-12)
    # The first run is the design's own simulation on the design model, from the artifact.
    np.testing.assert_allclose(summary["verification"]["error_norm"], artifact.arrays["trials.error_norm"], rtol=1e-12)
    assert summary["review"]["verdict"] in ("accept", "warn", "reject")
    html = (law_dir / "report" / "report.html").read_text()
    assert "machine (measured)" in html and 'id="verdict"' in html
    assert "optilc report of measured trials: example-5-1" in html and "On the machine, in 4 measured trials the error 2-norm went from" in html
    with pytest.raises(SpecError, match="already holds"):
        write_measured_report(law_dir)
    write_measured_report(law_dir, force=True)


def test_export_writes_c_for_a_fixed_map_and_status_prints_an_empty_log(law_dir, tmp_path, capsys):
    assert cli.main(["status", str(law_dir)]) == 0
    assert "no trial recorded yet" in capsys.readouterr().out
    assert cli.main(["export", str(law_dir), "--c", str(tmp_path / "c")]) == 0
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["optilc_update.c", "optilc_update.h"]
    assert "p_type update of 60 samples (delay 1)" in capsys.readouterr().err


def test_the_staged_file_of_a_killed_step_is_removed_by_the_next_step(law_dir, tmp_path):
    artifact = load_law(law_dir)
    litter = tmp_path / ".next.csv.optilc-999999999-abc.tmp"  # no process has this id
    litter.write_text("half a file")
    learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=tmp_path / "next.csv")
    assert not litter.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".next.csv")]


def test_identify_writes_a_plant_section_a_spec_designs_with(tmp_path, capsys):
    """optilc identify on the shipped identification trial: the section (inline, or naming its CSV) builds a design."""
    from optilc import design, spec

    trial = ROOT / "designs" / "identified_markov_trial.csv"
    assert cli.main(["identify", str(trial)]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("# Design model identified by optilc identify") and "kind: markov" in captured.out
    assert "identified the plant u -> y" in captured.err and "delay 1" in captured.err
    for extra in ([], ["--csv", "plant.csv"]):
        out = tmp_path / ("with_csv" if extra else "inline") / "plant.yaml"
        out.parent.mkdir()
        assert cli.main(["identify", str(trial), "--out", str(out), *extra]) == 0
        section = "\n".join("  " + line for line in out.read_text().splitlines() if not line.startswith("#"))
        text = (f"name: identified\nplant:\n{section}\ntask: {{samples: 100, reference: 'sin(2*t)'}}\n"
                "learning: {law: p_type, eta: 1.0}\nverify: {trials: 2}\n")
        (out.parent / "spec.yaml").write_text(text)
        built = design.build(spec.load(out.parent / "spec.yaml"))
        assert built.loop.plant.description.startswith("FIR model of")
    assert cli.main(["identify", str(trial), "--out", str(out)]) == 2  # exists: not overwritten
    assert "exists; not overwritten (use --force)" in capsys.readouterr().err
    assert cli.main(["identify", str(trial), "--csv", "x.csv"]) == 2


def test_a_new_design_never_replaces_a_law_a_machine_learned_with(law_dir, tmp_path):
    """`optilc design --force` into a folder whose law/ holds a trial log is refused: no measured trial is lost."""
    artifact = load_law(law_dir)
    learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=tmp_path / "next.csv")
    before = (law_dir / "trials.sqlite").read_bytes()
    made = subprocess.run([OPTILC, "design", str(ROOT / "designs" / "example_5_1.yaml"), "--out", str(law_dir.parent),
                           "--force", "--quiet"], capture_output=True, text=True, timeout=300)
    assert made.returncode == 2 and "holds the trial log of a machine" in made.stderr, made.stderr
    assert (law_dir / "trials.sqlite").read_bytes() == before


def test_a_refused_first_trial_leaves_no_log_and_epoch_time_stamps_pass(law_dir, tmp_path):
    artifact = load_law(law_dir)
    signals = {"y": artifact.reference[:-1], "u_ff": artifact.arrays["trials.u_ff"][0][:-1]}
    with pytest.raises(SpecError, match="expected 60 samples"):
        learn_step(law_dir, simulated_trial(artifact, 0, tmp_path, columns=signals), out=tmp_path / "next.csv")
    assert not list(law_dir.glob("trials.sqlite*"))
    outcome = learn_step(law_dir, simulated_trial(artifact, 0, tmp_path, t0=1.7e9), out=tmp_path / "next.csv")
    assert outcome.trial == 0
    # A 1 ms grid on a clock in seconds since 1970: the stamps round to ~2e-7 s, 200x the 1e-9 s of 1e-6 dt.
    from optilc.machine.run_to_run import grid_deviation

    stamps = 1.7e9 + 1e-3 * np.arange(10_000)
    deviation, allowed, _ = grid_deviation(stamps, 1e-3)
    assert 1e-9 < deviation <= allowed
    late = stamps.copy()
    late[500] += 1e-5  # a sample 10 us late is refused
    deviation, allowed, sample = grid_deviation(late, 1e-3)
    assert deviation > allowed and sample == 500


def test_a_trial_after_an_interrupted_step_says_how_to_resume(law_dir, tmp_path, monkeypatch):
    import os

    artifact = load_law(law_dir)
    out = tmp_path / "next.csv"
    learn_step(law_dir, simulated_trial(artifact, 0, tmp_path), out=out)
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda *a: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        learn_step(law_dir, simulated_trial(artifact, 1, tmp_path), out=out)  # committed, NEXT.csv not moved
    monkeypatch.setattr(os, "replace", real_replace)
    # The machine played the stale NEXT.csv (trial 1's input) again: refused, with the way out.
    stale = simulated_trial(artifact, 1, tmp_path, name="stale.csv", columns={
        "y": artifact.reference - artifact.arrays["trials.e_measured"][1] + 1e-3, "u_ff": artifact.arrays["trials.u_ff"][1]})
    with pytest.raises(SpecError, match=r"does not hold the last issued input .* run that step again \(optilc learn "
                                        r"\.\.\. --trial .*trial1.csv\)"):
        learn_step(law_dir, stale, out=out)


def test_export_keeps_existing_c_files_without_force(law_dir, tmp_path, capsys):
    assert cli.main(["export", str(law_dir), "--c", str(tmp_path / "c")]) == 0
    assert cli.main(["export", str(law_dir), "--c", str(tmp_path / "c")]) == 2
    assert "not overwritten (use --force)" in capsys.readouterr().err
    assert cli.main(["export", str(law_dir), "--c", str(tmp_path / "c"), "--force"]) == 0
