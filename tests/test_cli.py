"""End-to-end tests of the command line (DESIGN.md, Contracts: CLI and summary.json).

The real ``optilc`` console script and ``python -m optilc.cli`` run in a subprocess with the
test's temporary directory as the working directory. One design of Example 5.1 is shared by the
tests of its outputs (a design takes a few seconds); other runs use a short variant of the
example (20 samples, 2 trials).

Reference numbers: the spectral radius of P-type learning with the true delay 1 is
``1 - eta h_1`` (all eigenvalues of the lower-triangular I - eta H coincide; [SA] (5.19)), with
h_1 the first Markov parameter of the ZOH discretisation of 1.8/((s+1)(s+2)(s+9.5)) at 1.5 s,
recomputed here with scipy.signal.cont2discrete.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

import optilc
from optilc import cli
from tests.conftest import SHIPPED

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "designs" / "example_5_1.yaml"
TEXT = EXAMPLE.read_text(encoding="utf-8")
#: What `optilc design` writes into its output directory (law/: the law artifact of issue 12).
REPORT_FILES = ("law", "report.html", "summary.json")
#: What --quiet still prints: the design review's verdict, one line.
VERDICT_LINE = r"optilc: verdict: (accept|warn|reject) \(.*\)\n"
TIMEOUT = 120  # s, a safety net against a hung run, not a performance assertion


def console_script() -> str:
    found = shutil.which("optilc")
    if found and Path(found).resolve().parent == Path(sys.executable).resolve().parent:
        return found
    candidate = Path(sys.executable).parent / "optilc"
    if candidate.exists():
        return str(candidate)
    if found:
        return found
    pytest.fail("the optilc console script is not installed beside the test interpreter")


def run_script(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The installed ``optilc`` command."""
    return subprocess.run([console_script(), *args], cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT)


def run_module(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m optilc.cli``."""
    return subprocess.run([sys.executable, "-m", "optilc.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT)


RUNNERS = {"script": run_script, "module": run_module}


def edit(*replacements: tuple[str, str], text: str = TEXT) -> str:
    for old, new in replacements:
        assert text.count(old) == 1, f"test bug: {old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    return text


#: Example 5.1 shortened to 20 samples and 2 trials (fast; same name, example-5-1).
SHORT = edit(("samples: 60", "samples: 20"), ("trials: 20", "trials: 2"))


def write_spec(directory: Path, text: str, name: str = "spec.yaml") -> Path:
    path = directory / name
    path.write_text(text, encoding="utf-8")
    return path


def snapshot(directory: Path) -> dict[str, tuple[bytes, int]]:
    """Content and mtime of every file in a directory (and its folders, e.g. law/)."""
    return {str(p.relative_to(directory)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}


def assert_clean_failure(result: subprocess.CompletedProcess, code: int, *fragments: str) -> None:
    assert result.returncode == code, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    for fragment in fragments:
        assert fragment in result.stderr, result.stderr


def first_markov_zoh() -> float:
    num, den, _ = scipy.signal.cont2discrete(([1.8], np.poly([-1.0, -2.0, -9.5])), 1.5, method="zoh")
    impulse = np.zeros(3)
    impulse[0] = 1.0
    h = scipy.signal.lfilter(np.ravel(num), den, impulse)
    assert h[0] == 0.0
    return float(h[1])


# --------------------------------------------------------------------------------------------
# One design of Example 5.1, shared
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def design_run(tmp_path_factory):
    """``optilc design designs/example_5_1.yaml --out OUT`` with the console script, in a temp dir."""
    cwd = tmp_path_factory.mktemp("design")
    result = run_script("design", str(EXAMPLE), "--out", "OUT", cwd=cwd)
    return cwd, cwd / "OUT", result


@pytest.fixture(scope="module")
def summary(design_run):
    _, out, result = design_run
    assert result.returncode == 0, result.stderr
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def html(design_run):
    _, out, result = design_run
    assert result.returncode == 0, result.stderr
    return (out / "report.html").read_text(encoding="utf-8")


def test_design_exits_0_and_writes_the_report(design_run):
    cwd, out, result = design_run
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)
    assert all((out / name).stat().st_size > 0 for name in REPORT_FILES)
    # Nothing written outside OUT (no default reports/ directory, no temporaries).
    assert sorted(p.name for p in cwd.iterdir()) == ["OUT"]
    # Progress goes to stderr, nothing to stdout.
    assert result.stdout == ""
    assert "report.html" in result.stderr and "summary.json" in result.stderr


def test_summary_has_every_contract_key(summary):
    for key in ("optilc_version", "spec_name", "spec_sha256", "design", "verification"):
        assert key in summary
    assert summary["optilc_version"] == optilc.__version__
    assert summary["spec_name"] == "example-5-1"
    assert summary["spec_sha256"] == hashlib.sha256(EXAMPLE.read_bytes()).hexdigest()
    design = summary["design"]
    assert design["law"] == "p_type"
    assert design["eta"] == 9.2
    certificate = design["certificate"]
    for key in ("spectral_radius", "max_singular_value", "robust", "plants"):
        assert key in certificate
    assert isinstance(certificate["spectral_radius"], float)
    assert isinstance(certificate["max_singular_value"], float)
    assert certificate["robust"] is None or isinstance(certificate["robust"], bool)
    assert certificate["plants"] == 1
    verification = summary["verification"]
    assert verification["trials"] == 20
    for key in ("error_norm", "error_rms", "error_max", "feedback_norm"):
        values = verification[key]
        assert isinstance(values, list) and len(values) == verification["trials"] + 1, key
        assert all(isinstance(v, float) and np.isfinite(v) and v >= 0 for v in values), key


def test_certificate_is_one_minus_eta_h1(summary):
    h1 = first_markov_zoh()
    np.testing.assert_allclose(h1, 0.0534601956, rtol=1e-8)  # sanity of the independent value
    certificate = summary["design"]["certificate"]
    np.testing.assert_allclose(certificate["spectral_radius"], 1 - 9.2 * h1, rtol=1e-9)
    # ||I - eta H||_2 >= rho and both < 1: monotone convergence for this design.
    assert certificate["spectral_radius"] <= certificate["max_singular_value"] < 1


def test_error_norm_decreases(summary):
    verification = summary["verification"]
    norms = np.array(verification["error_norm"])
    assert np.all(np.diff(norms) < 0), norms
    assert norms[-1] < 1e-3 * norms[0]
    # Every trial's norm is bounded by ||I - eta H||_2 times the previous one (monotone certificate).
    sigma = summary["design"]["certificate"]["max_singular_value"]
    assert np.all(norms[1:] <= sigma * norms[:-1] * (1 + 1e-9))
    # The 2-norm, RMS and max of the same error vector (N = 60) are consistent.
    rms, peak = np.array(verification["error_rms"]), np.array(verification["error_max"])
    np.testing.assert_allclose(rms, norms / np.sqrt(60), rtol=1e-9)
    assert np.all(peak <= norms * (1 + 1e-12)) and np.all(peak >= rms * (1 - 1e-12))


def test_report_html_is_self_contained(html, summary):
    assert summary["spec_sha256"] in html
    assert "<svg" in html
    assert "<script" not in html.lower()
    without_xmlns = re.sub(r'\sxmlns(:\w+)?="[^"]*"', "", html)
    assert re.search(r"https?:", without_xmlns) is None, re.findall(r".{40}https?:.{40}", without_xmlns)[:3]
    assert "<link" not in html.lower()
    assert "example-5-1" in html
    assert optilc.__version__ in html


def test_second_run_is_refused_and_leaves_the_report_untouched(design_run):
    cwd, out, first = design_run
    assert first.returncode == 0, first.stderr
    before = snapshot(out)
    result = run_script("design", str(EXAMPLE), "--out", "OUT", cwd=cwd)
    assert_clean_failure(result, 2, "--force", "OUT")
    assert snapshot(out) == before  # byte-identical, same mtimes
    assert sorted(p.name for p in cwd.iterdir()) == ["OUT"]


# --------------------------------------------------------------------------------------------
# Output directories
# --------------------------------------------------------------------------------------------


def test_default_output_directory(tmp_path):
    spec = write_spec(tmp_path, SHORT)
    result = run_script("design", str(spec), "--quiet", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    out = tmp_path / "reports" / "example-5-1"
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)
    assert json.loads((out / "summary.json").read_text())["verification"]["trials"] == 2
    assert re.fullmatch(VERDICT_LINE, result.stderr)  # --quiet: the verdict line only


def test_force_replaces_the_report_and_keeps_other_files(tmp_path):
    spec = write_spec(tmp_path, SHORT)
    out = tmp_path / "OUT"
    out.mkdir()
    (out / "report.html").write_text("old report")
    (out / "summary.json").write_text('{"old": true}')
    (out / "notes.txt").write_text("mine, not the report's")
    before = snapshot(out)
    refused = run_module("design", str(spec), "--out", str(out), cwd=tmp_path)
    assert_clean_failure(refused, 2, "--force", "report.html", "summary.json")
    assert snapshot(out) == before
    forced = run_module("design", str(spec), "--out", str(out), "--force", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert (out / "report.html").read_text() != "old report"
    assert "<svg" in (out / "report.html").read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["spec_name"] == "example-5-1" and summary["verification"]["trials"] == 2
    assert (out / "notes.txt").read_bytes() == before["notes.txt"][0]
    assert (out / "notes.txt").stat().st_mtime_ns == before["notes.txt"][1]
    assert sorted(p.name for p in out.iterdir()) == sorted(["notes.txt", *REPORT_FILES])  # no temporaries


def test_out_is_an_existing_file(tmp_path):
    spec = write_spec(tmp_path, SHORT)
    (tmp_path / "taken").write_text("a file")
    result = run_module("design", str(spec), "--out", "taken", cwd=tmp_path)
    assert_clean_failure(result, 2, "--out", "taken")
    assert (tmp_path / "taken").read_text() == "a file"


# --------------------------------------------------------------------------------------------
# Bad specs and failed designs
# --------------------------------------------------------------------------------------------

BAD_SPECS = {
    "eta 0": (edit(("eta: 9.2", "eta: 0")), "learning.eta"),
    "unknown key": (edit(("num: [1.8]", "nmu: [1.8]")), "plant.nmu"),
    "missing csv": (edit(('"sin(0.16*t) + square(0.2*t)"', "{csv: absent.csv}")), "task.reference.csv"),
    "invalid yaml": (edit(("task:\n", "task: [\n")), "line 7"),
}


@pytest.mark.parametrize("text, path", BAD_SPECS.values(), ids=list(BAD_SPECS))
def test_design_of_a_bad_spec(tmp_path, text, path):
    spec = write_spec(tmp_path, text)
    result = run_module("design", str(spec), "--out", "OUT", cwd=tmp_path)
    assert_clean_failure(result, 2, path)
    assert result.stderr.startswith("optilc: error:")
    assert "\n\n" not in result.stderr.strip()  # one paragraph
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.yaml"]  # no OUT, no reports/


def test_design_of_a_missing_spec(tmp_path):
    result = run_script("design", "nowhere.yaml", cwd=tmp_path)
    assert_clean_failure(result, 2, "nowhere.yaml")
    assert list(tmp_path.iterdir()) == []


def test_design_that_cannot_be_made_exits_1(tmp_path):
    # eta = 1000: |1 - eta h_1| ~ 52 per trial, the error overflows long before trial 400.
    spec = write_spec(tmp_path, edit(("eta: 9.2", "eta: 1000"), ("trials: 2", "trials: 400"), text=SHORT))
    result = run_module("design", str(spec), "--out", "OUT", "--quiet", cwd=tmp_path)
    assert_clean_failure(result, 1, "cannot be made")
    assert not (tmp_path / "OUT").exists()


LIFTED_2X2 = "{law: lifted, A: [[1, 0], [0, 1]], delay: 1}"


def test_design_with_a_lifted_matrix_of_the_wrong_shape(tmp_path, capsys, monkeypatch):
    # In-process (the subprocess shows the same: a DimensionError traceback, exit code 1).
    monkeypatch.chdir(tmp_path)
    spec = write_spec(tmp_path, edit(("{law: p_type, eta: 9.2, delay: 1}", LIFTED_2X2)))
    assert cli.main(["design", str(spec), "--out", "OUT", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "learning.A" in err and "(59, 59)" in err
    assert not (tmp_path / "OUT").exists()


@pytest.mark.parametrize("law, path", [
    (LIFTED_2X2, "learning.A"),
    ("{law: previous_feedback}", "learning.law"),
], ids=["lifted A shape", "previous_feedback without feedback"])
def test_validate_catches_what_design_rejects(tmp_path, capsys, law, path):
    text = edit(("{law: p_type, eta: 9.2, delay: 1}", law))
    if "previous_feedback" in law:
        text = edit(("feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}\n", ""), text=text)
    assert cli.main(["validate", str(write_spec(tmp_path, text))]) == 2
    assert path in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# validate, --version, --help
# --------------------------------------------------------------------------------------------


def test_validate_the_example(tmp_path):
    result = run_script("validate", str(EXAMPLE), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "valid" in result.stderr and "example-5-1" in result.stderr
    assert list(tmp_path.iterdir()) == []  # validate writes nothing


@pytest.mark.parametrize("text, path", [BAD_SPECS["eta 0"], BAD_SPECS["missing csv"]], ids=["eta 0", "missing csv"])
def test_validate_a_bad_spec(tmp_path, text, path):
    spec = write_spec(tmp_path, text)
    result = run_script("validate", str(spec), cwd=tmp_path)
    assert_clean_failure(result, 2, path)


@pytest.mark.parametrize("runner", RUNNERS.values(), ids=list(RUNNERS))
def test_version(tmp_path, runner):
    result = runner("--version", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"optilc {optilc.__version__}"


@pytest.mark.parametrize("args, usage, mentions", [
    (["--help"], "usage: optilc ", ["design", "validate", "--version"]),
    (["design", "--help"], "usage: optilc design ", ["SPEC.yaml", "--out", "--force"]),
    (["validate", "--help"], "usage: optilc validate ", ["SPEC.yaml"]),
], ids=["optilc", "design", "validate"])
def test_help(tmp_path, args, usage, mentions):
    result = run_script(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(usage), result.stdout
    for word in mentions:
        assert word in result.stdout


@pytest.mark.parametrize("args", [[], ["design"], ["frobnicate"], ["design", "x.yaml", "--bogus"]],
                         ids=["no command", "no spec", "unknown command", "unknown option"])
def test_usage_errors_exit_2(tmp_path, args):
    result = run_module(*args, cwd=tmp_path)
    assert_clean_failure(result, 2, "usage: optilc")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# In-process: main(argv) -> int
# --------------------------------------------------------------------------------------------


def test_main_validate_returns_the_exit_codes(tmp_path, capsys):
    assert cli.main(["validate", str(EXAMPLE)]) == 0
    assert "valid" in capsys.readouterr().err
    bad = write_spec(tmp_path, BAD_SPECS["unknown key"][0])
    assert cli.main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "plant.nmu" in err and "did you mean 'num'" in err
    assert cli.main(["validate", str(tmp_path / "nowhere.yaml")]) == 2
    assert "nowhere.yaml" in capsys.readouterr().err


def test_main_design_returns_the_exit_codes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = write_spec(tmp_path, SHORT)
    assert cli.main(["design", str(spec), "--out", "OUT", "--quiet"]) == 0
    assert re.fullmatch(VERDICT_LINE, capsys.readouterr().err)
    before = snapshot(tmp_path / "OUT")
    assert cli.main(["design", str(spec), "--out", "OUT"]) == 2
    assert "--force" in capsys.readouterr().err
    assert snapshot(tmp_path / "OUT") == before
    bad = write_spec(tmp_path, edit(("eta: 9.2", "eta: 0"), text=SHORT), name="bad.yaml")
    assert cli.main(["design", str(bad), "--out", "BAD"]) == 2
    assert "learning.eta" in capsys.readouterr().err
    assert not (tmp_path / "BAD").exists()


@pytest.mark.parametrize("args, code", [(["--version"], 0), (["--help"], 0), (["design"], 2), (["frobnicate"], 2)],
                         ids=["--version", "--help", "no spec", "unknown command"])
def test_main_returns_argparse_codes(args, code, capsys):
    assert cli.main(args) == code


def test_main_without_a_command_returns_2(capsys):
    assert cli.main([]) == 2
    assert "usage: optilc" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# Interrupted writes leave no half report
# --------------------------------------------------------------------------------------------


def leftovers(out: Path) -> list[str]:
    """Report files and temporaries in out (empty when out does not exist)."""
    if not out.exists():
        return []
    return sorted(p.name for p in out.iterdir() if p.name in REPORT_FILES or p.name.startswith(".") or "tmp" in p.name)


def raised_in_report_write(info) -> bool:
    """The injected failure happened while writing the report (not earlier in the design)."""
    return any(entry.name == "write" and entry.path.parent.name == "report" for entry in info.traceback)


@pytest.fixture
def short_spec(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return write_spec(tmp_path, SHORT)


def test_failed_rendering_writes_nothing(short_spec, tmp_path, monkeypatch):
    import optilc.report.html

    def broken(context):
        raise RuntimeError("renderer crashed")

    monkeypatch.setattr(optilc.report.html, "render_html", broken)
    with pytest.raises(RuntimeError, match="renderer crashed") as info:
        cli.main(["design", str(short_spec), "--out", "OUT", "--quiet"])
    assert raised_in_report_write(info)
    assert leftovers(tmp_path / "OUT") == []


def test_failed_summary_keeps_the_old_report(short_spec, tmp_path, monkeypatch):
    import optilc.report

    out = tmp_path / "OUT"
    out.mkdir()
    (out / "report.html").write_text("old report")
    (out / "summary.json").write_text('{"old": true}')
    before = snapshot(out)

    real_dumps = optilc.report.json.dumps

    def broken(value, *args, **kwargs):  # only summary.json's serialisation fails (law.json is written first)
        if isinstance(value, dict) and "verification" in value:
            raise RuntimeError("serialiser crashed")
        return real_dumps(value, *args, **kwargs)

    monkeypatch.setattr(optilc.report.json, "dumps", broken)
    with pytest.raises(RuntimeError, match="serialiser crashed") as info:
        cli.main(["design", str(short_spec), "--out", "OUT", "--force", "--quiet"])
    assert raised_in_report_write(info)
    assert snapshot(out) == before
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "summary.json"]


def test_failed_temporary_write_leaves_no_temporary(short_spec, tmp_path, monkeypatch):
    real_write_text = Path.write_text

    def disk_full(self, data, *args, **kwargs):
        if ".optilc-" in self.parent.name and self.name == "summary.json":
            real_write_text(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError(28, "No space left on device")
        return real_write_text(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", disk_full)
    with pytest.raises(OSError, match="No space left"):
        cli.main(["design", str(short_spec), "--out", "OUT", "--quiet"])
    assert leftovers(tmp_path / "OUT") == []
    assert not [p.name for p in tmp_path.iterdir() if ".optilc-" in p.name]  # no sibling left


def test_failed_exchange_keeps_the_old_report_and_leaves_no_sibling(short_spec, tmp_path, monkeypatch):
    from optilc.report import output_dir

    out = tmp_path / "OUT"
    out.mkdir()
    (out / "report.html").write_text("old report")
    (out / "summary.json").write_text('{"old": true}')
    (out / "notes.txt").write_text("the user's own file")
    before = snapshot(out)

    def failing_exchange(a, b):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(output_dir, "_exchange", failing_exchange)
    with pytest.raises(OSError, match="Input/output error"):
        cli.main(["design", str(short_spec), "--out", "OUT", "--force", "--quiet"])
    assert snapshot(out) == before
    assert not [p.name for p in tmp_path.iterdir() if ".optilc-" in p.name]


@pytest.mark.parametrize("stem", SHIPPED)
def test_every_design_in_designs_validates_and_designs(stem, shipped_reports):
    # End to end on every documented design: the real console command (validate here; design in the
    # shipped_reports fixture, with --strict), exit 0 (3: rejected by the review), both files.
    optilc = str(Path(sys.executable).parent / "optilc")
    checked = subprocess.run([optilc, "validate", str(REPO / "designs" / f"{stem}.yaml")], capture_output=True,
                             text=True, timeout=60)
    assert checked.returncode == 0, checked.stderr
    out = shipped_reports[stem]
    summary = json.loads((out / "summary.json").read_text())
    expected = cli.EXIT_REJECTED if summary["review"]["verdict"] == "reject" else 0
    assert shipped_reports.codes[stem] == expected, shipped_reports.stderr[stem]
    assert shipped_reports.stdout[stem] == "" and re.fullmatch(VERDICT_LINE, shipped_reports.stderr[stem])
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)
    assert len(summary["verification"]["error_norm"]) == summary["verification"]["trials"] + 1
    assert summary["verification"]["error_norm"][-1] < summary["verification"]["error_norm"][0]