"""Files a spec names are read only from its folder (or allowed ones), only if regular, size-capped,
and their contents are never echoed (optilc.design.input_files; issue "hostile input", item 1)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from optilc import cli, design, spec
from optilc.design.input_files import TOKEN_CHARACTERS, InputFiles, numeric_table
from optilc.errors import SpecError

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "designs" / "example_5_1.yaml"
SAMPLES = 60
SECRET = "root:s3cr3tpassw0rd:20228"


def _spec(folder: Path, csv_name: str, *, column=0) -> Path:
    """example_5_1 with its reference read from ``csv_name``, written into ``folder``."""
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    data["task"]["reference"] = {"csv": csv_name, "column": column}
    path = folder / "spec.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _reference_csv(path: Path) -> None:
    path.write_text("\n".join(f"{np.sin(0.16 * 1.5 * k):.6f}" for k in range(SAMPLES)) + "\n", encoding="utf-8")


@pytest.fixture
def folders(tmp_path):
    inside, outside = tmp_path / "specs", tmp_path / "elsewhere"
    inside.mkdir()
    outside.mkdir()
    _reference_csv(outside / "r.csv")
    return inside, outside


@pytest.mark.parametrize("name", ["../elsewhere/r.csv", "ABSOLUTE"])
def test_a_file_outside_the_specs_folder_is_refused(folders, name):
    inside, outside = folders
    name = str(outside / "r.csv") if name == "ABSOLUTE" else name
    loaded = spec.load(_spec(inside, name))
    with pytest.raises(SpecError, match=r"^task\.reference\.csv: expected a file inside the spec's folder .*, got "
                                        r".*r\.csv', which is outside it; allow its folder with --allow-dir"):
        design.build(loaded)
    built = design.build(loaded, allow_dirs=[outside])  # allowed: read as any file of the spec's folder
    np.testing.assert_allclose(built.reference[:3, 0], [0.0, np.sin(0.24), np.sin(0.48)], atol=1e-6)


def test_a_symbolic_link_leaving_the_folder_is_refused(folders):
    inside, outside = folders
    (inside / "link.csv").symlink_to(outside / "r.csv")
    with pytest.raises(SpecError, match=r"^task\.reference\.csv: expected a file inside the spec's folder"):
        design.build(spec.load(_spec(inside, "link.csv")))
    (inside / "r.csv").write_text((outside / "r.csv").read_text())
    (inside / "inner.csv").symlink_to(inside / "r.csv")  # a link that stays inside is fine
    assert design.build(spec.load(_spec(inside, "inner.csv"))).reference.shape == (SAMPLES, 1)


@pytest.mark.parametrize("name", ["/etc/passwd", "/proc/self/environ", "../../../../../../etc/shadow"])
def test_system_files_are_refused_without_showing_their_contents(folders, name):
    inside, _ = folders
    with pytest.raises(SpecError) as raised:
        design.build(spec.load(_spec(inside, name)))
    message = str(raised.value)
    assert message.startswith("task.reference.csv: expected a file inside the spec's folder")
    assert "root:" not in message and "PATH=" not in message and "HOME=" not in message


def test_only_regular_files_are_read(folders):
    inside, _ = folders
    (inside / "folder.csv").mkdir()
    with pytest.raises(SpecError, match=r"^task\.reference\.csv: expected a regular file, got 'folder\.csv', "
                                        r"which is a directory$"):
        design.build(spec.load(_spec(inside, "folder.csv")))
    os.mkfifo(inside / "pipe.csv")  # reading a pipe would block: refused before opening
    with pytest.raises(SpecError, match=r"which is a pipe$"):
        design.build(spec.load(_spec(inside, "pipe.csv")))


def test_a_nul_character_in_the_name_is_an_error(folders):
    inside, _ = folders
    with pytest.raises(SpecError, match=r"^task\.reference\.csv: expected a file name, got one with a NUL character"):
        design.build(spec.load(_spec(inside, "r\x00.csv")))


def test_files_above_the_size_cap_are_refused(tmp_path):
    (tmp_path / "big.csv").write_text("1\n" * 1000)
    files = InputFiles(base_dir=tmp_path, max_bytes=1000)
    with pytest.raises(SpecError, match=r"^x\.csv: expected a file of at most 0\.000953674 MiB, got a larger one"):
        files.read_text("big.csv", path="x.csv")
    real, text = InputFiles(base_dir=tmp_path, max_bytes=2000).read_text("big.csv", path="x.csv")
    assert real.name == "big.csv" and len(text) == 2000


def test_a_bad_cell_is_reported_by_position_with_a_short_token(folders):
    inside, _ = folders
    lines = [f"{0.1 * k:.3f}" for k in range(SAMPLES)]
    lines[11] = SECRET
    (inside / "r.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(SpecError) as raised:
        design.build(spec.load(_spec(inside, "r.csv")))
    message = str(raised.value)
    assert message == "task.reference.csv: expected numbers in r.csv: line 12, column 0 is not a number ('root'...)"
    assert SECRET[:TOKEN_CHARACTERS + 1] not in message


def test_a_header_name_not_found_lists_the_header_only(folders):
    inside, _ = folders
    (inside / "r.csv").write_text("t,r\n" + "\n".join(f"{k},{k}" for k in range(SAMPLES)) + "\n")
    with pytest.raises(SpecError, match=r"^task\.reference\.column: expected one of the CSV header's columns t, r, "
                                        r"got 'x'$"):
        design.build(spec.load(_spec(inside, "r.csv", column="x")))
    built = design.build(spec.load(_spec(inside, "r.csv", column="r")))
    np.testing.assert_array_equal(built.reference[:, 0], np.arange(SAMPLES))


def test_numeric_table_reads_like_loadtxt():
    text = "# a comment\n1, 2\n\n3,4  # trailing comment\n-5e-1,inf\n"
    np.testing.assert_array_equal(numeric_table(text, skip=0, name="m.csv", path="A"),
                                  np.loadtxt(text.splitlines(), delimiter=",", ndmin=2))
    with pytest.raises(SpecError, match=r"^A: expected 2 values in every row of m\.csv, got 1 in line 3$"):
        numeric_table("1,2\n3,4\n5\n", skip=0, name="m.csv", path="A")


@pytest.mark.parametrize("value, pattern", [
    (1e20, r"task\.reference\.skip_header: expected an integer, got 1e\+20"),
    (10 ** 20, r"task\.reference\.skip_header: expected a number <= 1000000"),
])
def test_skip_header_is_bounded(value, pattern):
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    data["task"]["reference"] = {"csv": "r.csv", "skip_header": value}
    with pytest.raises(SpecError, match=pattern):
        spec.loads(yaml.safe_dump(data))


def test_cli_refuses_then_allows_a_folder(folders, capsys):
    inside, outside = folders
    path = _spec(inside, "../elsewhere/r.csv")
    assert cli.main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "task.reference.csv: expected a file inside the spec's folder" in err and "Traceback" not in err
    assert cli.main(["validate", str(path), "--allow-dir", str(outside)]) == 0


def test_the_real_command_names_the_option(folders):
    inside, _ = folders
    result = subprocess.run([sys.executable, "-m", "optilc.cli", "validate", str(_spec(inside, "/etc/passwd"))],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 2
    assert "--allow-dir" in result.stderr and "Traceback" not in result.stderr and "root:" not in result.stderr
