"""Trial CSV files (optilc.machine.trial_files): the column rules, every refusal, exact round trips, atomic writes."""

from __future__ import annotations

import hashlib
import os
import re
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from optilc.design.input_files import TOKEN_CHARACTERS
from optilc.errors import DimensionError, NumericalFailure, SpecError
from optilc.machine import trial_files
from optilc.machine.trial_files import TrialFile, TrialFileError, column_names, read_trial, write_signals_csv

SECRET = "root:s3cr3tpassw0rd:20228"
GOOD = "t,y,u_ff\n0,1.5,0.25\n0.1,2.5,-0.5\n0.2,3.5,1e-3\n"


def _file(tmp_path, text: str | bytes, name: str = "TRIAL.csv"):
    path = tmp_path / name
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


def _refused(path, pattern: str, **options) -> str:
    """read_trial(path) raises TrialFileError whose message is '<path>: ' then matches pattern; the message."""
    with pytest.raises(TrialFileError, match="^" + re.escape(str(path)) + ": " + pattern) as raised:
        read_trial(path, **options)
    return str(raised.value)


# ---------------------------------------------------------------------------------------------
# What a good file gives
# ---------------------------------------------------------------------------------------------

def test_a_good_file_gives_times_signals_columns_and_its_hash(tmp_path):
    path = _file(tmp_path, "# trial 7 of axis X\n" + GOOD)
    trial = read_trial(path)
    assert isinstance(trial, TrialFile) and trial.path == path and trial.samples == 3
    np.testing.assert_array_equal(trial.t, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(trial.signal("y"), [[1.5], [2.5], [3.5]])
    np.testing.assert_array_equal(trial.signal("u_ff"), [[0.25], [-0.5], [1e-3]])
    assert trial.signal("u_fb") is None and trial.signal("u") is None
    assert set(trial.signals) == {"y", "u_ff"} and trial.columns == ("t", "y", "u_ff")
    assert trial.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(ValueError, match="read-only"):
        trial.t[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        trial.signals["y"][0, 0] = 1.0


def test_numbered_channels_in_any_column_order_and_the_optional_signals(tmp_path):
    path = _file(tmp_path, "y2, u_ff ,t,y1,u_fb,u\n20,1,0,10,5,6\n21,2,1,11,7,8\n")  # spaces around names are fine
    trial = read_trial(path)
    np.testing.assert_array_equal(trial.signal("y"), [[10, 20], [11, 21]])
    np.testing.assert_array_equal(trial.signal("u_fb"), [[5], [7]])
    np.testing.assert_array_equal(trial.signal("u"), [[6], [8]])
    assert trial.columns == ("y2", "u_ff", "t", "y1", "u_fb", "u")
    assert list(trial.signals) == ["y", "u_ff", "u_fb", "u"]


def test_required_and_optional_are_the_callers_choice(tmp_path):
    path = _file(tmp_path, "t,y,u\n0,1,2\n1,2,3\n")
    trial = read_trial(path, required=("y", "u"), optional=())
    assert set(trial.signals) == {"y", "u"}
    _refused(path, r"header \(line 1\): expected a column 'u_ff'", required=("y", "u_ff"), optional=("u",))
    _refused(path, r"header \(line 1\): expected one of the accepted columns t; y or y1, y2, \.\.\.; u_ff or "
                   r"u_ff1, u_ff2, \.\.\.; got 'u' in column 3$", required=("y", "u_ff"), optional=())
    with pytest.raises(ValueError, match="base name"):
        read_trial(path, required=("y1",))
    with pytest.raises(ValueError, match="base name"):
        read_trial(path, required=("t",))


@pytest.mark.parametrize("ending", ["\r\n", "\r"])
def test_windows_and_old_mac_line_endings(tmp_path, ending):
    rows = ["t,y,u_ff"] + [f"{k},{k * k},{-k}" for k in range(50)]
    trial = read_trial(_file(tmp_path, ending.join(rows) + ending))
    assert trial.samples == 50
    np.testing.assert_array_equal(trial.signal("y")[:, 0], np.arange(50.0) ** 2)


# ---------------------------------------------------------------------------------------------
# Writing: exact round trips, the naming, atomic replacement
# ---------------------------------------------------------------------------------------------

def _bits(array: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=float).view(np.int64)


def test_a_written_file_reads_back_to_identical_floats(tmp_path):
    rng = np.random.default_rng(20240611)
    n = 500
    t = np.cumsum(rng.uniform(1e-3, 1e-2, n))
    special = np.array([0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, np.pi, 0.1, 1 / 3])
    y = rng.standard_normal((n, 2)) * np.logspace(-300, 300, n)[:, None]
    y[: special.size, 0] = special
    u_ff = rng.standard_normal(n)
    path = write_signals_csv(tmp_path / "next.csv", t, {"y": y, "u_ff": u_ff})
    assert path == tmp_path / "next.csv"
    trial = read_trial(path)
    assert trial.columns == ("t", "y1", "y2", "u_ff")
    np.testing.assert_array_equal(_bits(trial.t), _bits(t))  # bit for bit, -0.0 included
    np.testing.assert_array_equal(_bits(trial.signal("y")), _bits(y))
    np.testing.assert_array_equal(_bits(trial.signal("u_ff")), _bits(u_ff[:, None]))


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=2, max_size=20))
def test_any_finite_floats_round_trip(tmp_path, values):
    t = np.arange(len(values), dtype=float)
    trial = read_trial(write_signals_csv(tmp_path / "any.csv", t, {"y": values, "u_ff": values[::-1]}))
    np.testing.assert_array_equal(_bits(trial.signal("y")[:, 0]), _bits(np.array(values)))


def test_the_header_names_one_channel_bare_and_several_numbered():
    assert column_names("u_ff", 1) == ["u_ff"]
    assert column_names("y", 3) == ["y1", "y2", "y3"]


def test_writing_replaces_the_file_atomically(tmp_path, monkeypatch):
    target = write_signals_csv(tmp_path / "next.csv", [0, 1], {"u_ff": [1.0, 2.0]})
    old = target.read_text()
    seen = {}
    real_replace = os.replace

    def replace(source, destination):
        # At the rename, the temporary file is complete and synced, the target still the old file.
        seen["temporary"] = open(source).read()
        seen["target"] = open(destination).read()
        seen["folder"] = os.path.dirname(os.path.abspath(source))
        return real_replace(source, destination)

    monkeypatch.setattr(trial_files.os, "replace", replace)
    write_signals_csv(target, [0, 1, 2], {"u_ff": [3.0, 4.0, 5.0]})
    assert seen["target"] == old and seen["temporary"] == target.read_text() == "t,u_ff\n0.0,3.0\n1.0,4.0\n2.0,5.0\n"
    assert seen["folder"] == str(tmp_path)  # same folder: the rename is atomic
    assert sorted(p.name for p in tmp_path.iterdir()) == ["next.csv"]


def test_a_failed_write_leaves_the_old_file_and_no_litter(tmp_path, monkeypatch):
    target = write_signals_csv(tmp_path / "next.csv", [0, 1], {"u_ff": [1.0, 2.0]})
    old = target.read_bytes()

    def replace(source, destination):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(trial_files.os, "replace", replace)
    with pytest.raises(OSError, match="No space"):
        write_signals_csv(target, [0, 1], {"u_ff": [3.0, 4.0]})
    assert target.read_bytes() == old and sorted(p.name for p in tmp_path.iterdir()) == ["next.csv"]


@pytest.mark.parametrize("t, signals, error, pattern", [
    ([0, 1], {"u_ff": [1.0, np.nan]}, NumericalFailure, r"u_ff: expected finite numbers to write, got nan in row 2"),
    ([0, 1], {"u_ff": [1.0, 2.0, 3.0]}, DimensionError, r"u_ff: expected shape \(2,\) or \(2, channels\)"),
    ([[0, 1]], {"u_ff": [1.0, 2.0]}, DimensionError, r"t: expected a 1-D array"),
    ([0, 1], {"u ff": [1.0, 2.0]}, ValueError, r"base name"),
    ([0, 1], {"y2": [1.0, 2.0]}, ValueError, r"base name"),
])
def test_writing_refuses_what_a_reader_would_refuse(tmp_path, t, signals, error, pattern):
    with pytest.raises(error, match=pattern):
        write_signals_csv(tmp_path / "x.csv", t, signals)
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------------------------
# Every refusal
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, pattern", [
    ("t,y\n0,1\n1,2\n", r"header \(line 1\): expected a column 'u_ff' \(or u_ff1, u_ff2, \.\.\. for several "
                        r"channels\), got none; the header has t, y$"),
    ("y,u_ff\n0,1\n1,2\n", r"header \(line 1\): expected a column 't' \(the sample times, s\), got none"),
    ("t,y,u_ff,y_1\n0,1,2,3\n1,2,3,4\n", r"header \(line 1\): expected one of the accepted columns t; y or y1, y2, "
                                         r"\.\.\.; u_ff or u_ff1, u_ff2, \.\.\.; u_fb or u_fb1, u_fb2, \.\.\.; u or u1, "
                                         r"u2, \.\.\.; got 'y_1' in column 4$"),
    ("t,Y,u_ff\n0,1,2\n1,2,3\n", r"header .*got 'Y' in column 2$"),
    ("t,y0,u_ff\n0,1,2\n1,2,3\n", r"header .*got 'y0' in column 2$"),
    ("t,y01,u_ff\n0,1,2\n1,2,3\n", r"header .*got 'y01' in column 2$"),
    ("t,y,y1,u_ff\n0,1,2,3\n1,2,3,4\n", r"header \(line 1\): expected either 'y' \(one channel\) or y1, y2, \.\.\. "
                                        r"\(several\), got both 'y' and y1$"),
    ("t,y1,y3,u_ff\n0,1,2,3\n1,2,3,4\n", r"header \(line 1\): expected y1 \.\. y2 numbered from 1 without gaps, got "
                                         r"y1, y3 \(no y2\)$"),
    ("t,y2,u_ff\n0,1,2\n1,2,3\n", r"header .*got y2 \(no y1\)$"),
    ("t,y,u_ff,y\n0,1,2,3\n1,2,3,4\n", r"header \(line 1\): expected each column once, got 'y' in columns 2 and 4$"),
    ("t,y,,u_ff\n0,1,2,3\n1,2,3,4\n", r"header \(line 1\): expected a column name in column 3, got an empty cell"),
    ("t,y,u_ff\n0,1,2\n1,nan,3\n", r"column 'y': expected a finite number in row 2 \(line 3\), got 'nan'$"),
    ("t,y,u_ff\n0,1,inf\n1,2,3\n", r"column 'u_ff': expected a finite number in row 1 \(line 2\), got 'inf'$"),
    ("t,y,u_ff\n0,1,2\n1,2,-Infinity\n", r"column 'u_ff': expected a finite number in row 2 \(line 3\), "
                                         r"got '-Inf'\.\.\.$"),
    ("t,y,u_ff\n0,1,2\n1,2,1e999\n", r"column 'u_ff': expected a finite number in row 2 \(line 3\), got '1e99'\.\.\.$"),
    ("t,y1,y2,u_ff\n0,1,2,3\n" * 1 + "1,2,ab,4\n", r"column 'y2': expected a number in row 2 \(line 3\), got 'ab'$"),
    ("t,y,u_ff\n0,1,2\n1,,3\n", r"column 'y': expected a number in row 2 \(line 3\), got ''$"),
    ("t,y,u_ff\n0,1,2\n1,2\n", r"expected 3 cells in every row \(one per header column\), got 2 in row 2 \(line 3\)$"),
    ("t,y,u_ff\n0,1,2\n0,2,3\n", r"column 't': expected strictly increasing times, got 0\.0 in row 2 after 0\.0 in "
                                 r"row 1$"),
    ("t,y,u_ff\n0,1,2\n0.5,1,2\n0.25,2,3\n", r"column 't': expected strictly increasing times, got 0\.25 in row 3 "
                                             r"after 0\.5 in row 2$"),
    ("t,y,u_ff\n0,1,2\n", r"expected at least 2 rows of numbers after the header, got 1$"),
    ("t,y,u_ff\n", r"expected at least 2 rows of numbers after the header, got 0$"),
    ("", r"expected a header row \(columns t; y or y1.*\) and at least 2 rows of numbers, got an empty file"),
    ("\n# only a comment\n\n", r"expected a header row .* got an empty file"),
    ("0,1,2\n1,2,3\n", r"expected a header row naming the columns \(columns t; y or .*\) first, got a row of numbers "
                       r"in line 1$"),
])
def test_a_file_breaking_a_rule_is_refused_with_what_was_expected(tmp_path, text, pattern):
    _refused(_file(tmp_path, text), pattern)


def test_a_text_cell_shows_at_most_the_token_of_it(tmp_path):
    path = _file(tmp_path, f"t,y,u_ff\n0,1,2\n1,{SECRET},3\n")
    message = _refused(path, r"column 'y': expected a number in row 2 \(line 3\), got 'root'\.\.\.$")
    assert SECRET[: TOKEN_CHARACTERS + 1] not in message


def test_an_unknown_column_shows_at_most_the_token_of_it(tmp_path):
    path = _file(tmp_path, f"t,y,u_ff,{SECRET}\n0,1,2,3\n1,2,3,4\n")
    message = _refused(path, r"header \(line 1\): expected one of the accepted .*; got 'root'\.\.\. in column 4$")
    assert SECRET[: TOKEN_CHARACTERS + 1] not in message


def test_a_file_above_the_size_cap_is_refused(tmp_path):
    path = _file(tmp_path, GOOD)
    size = len(GOOD.encode())
    _refused(path, r"expected a file of at most .* MiB, got a larger one \(TRIAL\.csv\)$", max_bytes=size - 1)
    assert read_trial(path, max_bytes=size).samples == 3
    with pytest.raises(ValueError, match="max_bytes"):
        read_trial(path, max_bytes=0)


def test_the_default_size_cap_is_the_spec_files_one(tmp_path, monkeypatch):
    monkeypatch.setattr(trial_files, "MAX_BYTES", 40)  # a larger file is refused, whatever size it reports
    _refused(_file(tmp_path, GOOD), r"expected a file of at most 3\.8147e-05 MiB, got a larger one")


def test_a_directory_is_refused(tmp_path):
    folder = tmp_path / "trial.csv"
    folder.mkdir()
    _refused(folder, r"expected a regular file, got '.*trial\.csv', which is a directory$")


def test_a_pipe_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "trial.csv"
    os.mkfifo(fifo)
    outcome = {}

    def read():
        try:
            read_trial(fifo)
        except TrialFileError as error:
            outcome["error"] = str(error)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout=10)
    if reader.is_alive():  # release the blocked reader before failing
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail("read_trial blocked on a pipe")
    assert re.fullmatch(re.escape(str(fifo)) + r": expected a regular file, got '.*', which is a pipe", outcome["error"])


def test_a_device_is_refused(tmp_path):
    with pytest.raises(TrialFileError, match=r"^/dev/null: expected a regular file, got '/dev/null', which is a "
                                             r"character device$"):
        read_trial("/dev/null")


def test_a_missing_file_and_a_file_that_is_not_utf8(tmp_path):
    _refused(tmp_path / "none.csv", r"expected a file, got '.*none\.csv' \(no such file\)$")
    _refused(_file(tmp_path, b"t,y,u_ff\n0,1,\xff\n"), r"expected UTF-8 text in TRIAL\.csv, got a byte that is not "
                                                       r"\(at byte 13\)$")


def test_a_cell_beyond_the_csv_field_limit_is_a_trial_file_error(tmp_path):
    _refused(_file(tmp_path, 't,y,u_ff\n0,1,"' + "9" * 200_000 + '"\n'),
             r"expected CSV rows in TRIAL\.csv, got line 2, which the csv module cannot read")


def test_trial_file_error_is_a_spec_error():
    assert issubclass(TrialFileError, SpecError) and issubclass(TrialFileError, ValueError)


# ---------------------------------------------------------------------------------------------
# Fuzzing: whatever the bytes, a TrialFileError or a trial
# ---------------------------------------------------------------------------------------------

_CELLS = st.one_of(st.integers(-5, 50).map(str), st.floats().map(repr),
                   st.sampled_from(["", "nan", "-inf", "1e999", "ab", " 3 ", '"4"', "0x1", "1_0", "\x00", "\u2028"]))
_HEADERS = st.sampled_from(["t,y,u_ff", "t,y1,y2,u_ff", "t,y,u_ff,u", "t,y,y1,u_ff", "t,y_1,u_ff", "t,y,u_ff,y",
                            "y,u_ff,t", "t,y,u_ff,", "# c\nt,y,u_ff", "t,y2,y1,u_ff1,u_ff2"])


@st.composite
def _csvish(draw) -> str:
    """A header from a list, rows of (mostly) as many cells (mostly numbers, t mostly rising), a line ending."""
    header = draw(_HEADERS)
    width = header.splitlines()[-1].count(",") + 1
    rows = []
    for k in range(draw(st.integers(0, 8))):
        cells = draw(st.lists(st.one_of(st.integers(-9, 9).map(str), _CELLS), min_size=width, max_size=width)
                     if draw(st.integers(0, 9)) else st.lists(_CELLS, min_size=1, max_size=6))
        if cells and draw(st.booleans()):
            cells[0] = str(k)  # t, when it is the first column
        rows.append(",".join(cells))
    ending = draw(st.sampled_from(["\n", "\r\n", "\r", "\n\n", "\n# note\n"]))
    return ending.join([header, *rows]) + draw(st.sampled_from(["", ending]))


_CSVISH = _csvish()


def _read_or_refuse(path) -> None:
    try:
        trial = read_trial(path)
    except TrialFileError:
        return
    assert trial.samples >= 2 and np.all(np.diff(trial.t) > 0)
    assert all(np.all(np.isfinite(v)) and v.shape[0] == trial.samples for v in trial.signals.values())


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_random_bytes_raise_nothing_but_trial_file_error(tmp_path, data):
    _read_or_refuse(_file(tmp_path, data))


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=_CSVISH)
def test_random_csv_like_text_raises_nothing_but_trial_file_error(tmp_path, text):
    _read_or_refuse(_file(tmp_path, text))
