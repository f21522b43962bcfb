"""Trial CSV files of a real machine: one file per trial, read and written by the rules of a spec's files.

A machine writes one CSV file per trial; ``optilc learn`` reads it and writes the next
feed-forward, ``optilc identify`` estimates a model from it. A trial file is read like the files
a spec names (:mod:`optilc.design.input_files`): a regular file only (not a directory, device
or pipe; a pipe is never waited on), at most :data:`~optilc.design.input_files.MAX_BYTES`
(a larger file is refused whatever size it reports), UTF-8 text. Then:

- the first row that is not blank or a ``#`` comment is the **header**. Its columns are ``t``
  (sample times, s) and, for each signal, either the bare name (``y``) for one channel or the
  numbered names ``y1, y2, ...`` (1-based, without gaps, never ``y`` together with ``y1``) for
  several; in any order. The signals are ``y``, ``u_ff``, ``u_fb`` and ``u`` unless the caller
  says otherwise (:func:`read_trial`'s ``required`` and ``optional``). Every required signal
  must be there. An unknown column (a typo such as ``y_1``) and a repeated one are refused,
  the message listing the accepted names;
- every further row has one cell per header column, each a finite number; at least
  :data:`MIN_ROWS` rows; ``t`` strictly increasing.

Messages start with the file as it was named and say what was expected and what came:
``TRIAL.csv: column 'y2': expected a number in row 17 (line 18), got 'ab'...``. They never show
the file's contents beyond :data:`~optilc.design.input_files.TOKEN_CHARACTERS` sanitised
characters of the offending cell.

:func:`write_signals_csv` writes the same layout (the next feed-forward of ``optilc learn``)
atomically: a temporary file in the same folder, flushed and synced, then renamed over the
target, so a reader sees the old file or the whole new one, never half of one. Numbers are
written as ``repr(float)``, the shortest text that reads back to the same float, so a written
file read back gives identical arrays.
"""

from __future__ import annotations

import array
import contextlib
import hashlib
import math
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optilc.design.input_files import MAX_BYTES, is_number, iter_csv_rows, read_regular_text, token
from optilc.errors import DimensionError, NumericalFailure, SpecError

__all__ = ["DEFAULT_OPTIONAL", "DEFAULT_REQUIRED", "MIN_ROWS", "TrialFile", "TrialFileError", "column_names",
           "publish", "read_trial", "signals_csv_text", "stage_text", "write_signals_csv", "write_text_atomic"]

#: Signals a trial file must have by default: the measured output and the feed-forward applied.
DEFAULT_REQUIRED = ("y", "u_ff")
#: Signals a trial file may have by default: the feedback input and the total plant input.
DEFAULT_OPTIONAL = ("u_fb", "u")
#: Fewest rows of numbers a trial file holds (one sample is no trial, and t cannot be checked).
MIN_ROWS = 2

_BASE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*[A-Za-z_]$|^[A-Za-z_]$")


class TrialFileError(SpecError):
    """A trial file that cannot be read or does not follow the rules (the CLI: exit 2, as a bad spec).

    ``path`` is the file as it was named; the message says what was expected and what came.
    """


@dataclass(frozen=True, eq=False)
class TrialFile:
    """One trial read from a CSV file.

    Attributes
    ----------
    path : Path
        The file as it was named.
    sha256 : str
        Hex SHA-256 of the file's bytes as read (the trial log keys trials by it).
    t : (N,) ndarray
        Sample times, s (strictly increasing).
    signals : dict of str to (N, channels) ndarray
        Each signal present by its base name, e.g. ``{"y": (N, 2), "u_ff": (N, 1)}``; channel
        ``j`` is column ``y{j+1}`` (or the bare ``y``).
    columns : tuple of str
        The header's column names, in file order.

    The arrays are read-only.
    """

    path: Path
    sha256: str
    t: np.ndarray
    signals: dict
    columns: tuple

    def signal(self, name: str) -> np.ndarray | None:
        """(N, channels) samples of the signal ``name`` (``"y"``, ``"u_ff"``, ...), or None if the file has none."""
        return self.signals.get(name)

    @property
    def samples(self) -> int:
        """Number ``N`` of samples (rows of numbers)."""
        return int(self.t.size)


def column_names(base: str, channels: int) -> list[str]:
    """Header names of a signal: ``[base]`` for one channel, ``[base1, base2, ...]`` for several."""
    return [base] if channels == 1 else [f"{base}{j + 1}" for j in range(channels)]


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------

def read_trial(path, *, required: tuple[str, ...] = DEFAULT_REQUIRED, optional: tuple[str, ...] = DEFAULT_OPTIONAL,
               max_bytes: int | None = None) -> TrialFile:
    """Read one trial CSV file (module docstring: the rules).

    Parameters
    ----------
    path : str or path-like
        The trial file.
    required : tuple of str
        Signals the file must have (base names).
    optional : tuple of str
        Signals the file may have besides.
    max_bytes : int, optional
        Largest file read, bytes (default :data:`~optilc.design.input_files.MAX_BYTES`).

    Returns
    -------
    TrialFile

    Raises
    ------
    TrialFileError
        The file is missing, not a regular file, too large, not UTF-8, or breaks a rule of the
        header or the numbers; the message names the file, the column and the row.
    ValueError
        ``required``/``optional`` name something that cannot be a signal (the caller's mistake).
    """
    bases = _check_bases(required, optional)
    limit = MAX_BYTES if max_bytes is None else _check_max_bytes(max_bytes)
    name = os.fspath(path)
    name = name.decode(errors="replace") if isinstance(name, bytes) else name
    text, data = read_regular_text(Path(os.fsdecode(path)), max_bytes=limit, name=name, path=name,
                                   error=TrialFileError)
    rows = iter_csv_rows(text, skip=0, name=Path(name).name, path=name, error=TrialFileError)
    header_row = next(rows, None)
    if header_row is None:
        raise TrialFileError(f"expected a header row ({_accepted(bases)}) and at least {MIN_ROWS} rows of numbers, "
                             "got an empty file (no rows but blank lines or # comments)", path=name)
    line, header = header_row
    columns = tuple(cell.strip() for cell in header)
    layout = _layout(columns, line=line, bases=bases, required=required, name=name)
    values = _numbers(rows, columns, name=name)
    t = values[:, columns.index("t")]
    _check_times(t, name=name)
    signals = {base: values[:, indices] for base, indices in layout.items()}
    t = np.array(t)
    for column in (t, *signals.values()):
        column.setflags(write=False)
    return TrialFile(path=Path(os.fsdecode(path)), sha256=hashlib.sha256(data).hexdigest(), t=t, signals=signals,
                     columns=columns)


def _check_bases(required, optional) -> tuple[str, ...]:
    bases = tuple(required) + tuple(optional)
    for base in bases:
        if not isinstance(base, str) or not _BASE_NAME.match(base) or base == "t":
            raise ValueError(f"a signal's base name is an identifier that does not end in a digit and is not 't', "
                             f"got {base!r}")
    if len(set(bases)) != len(bases):
        raise ValueError(f"expected distinct signal names in required and optional, got {bases}")
    return bases


def _check_max_bytes(max_bytes) -> int:
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes < 1:
        raise ValueError(f"max_bytes: expected a positive integer, got {max_bytes!r}")
    return max_bytes


def _accepted(bases) -> str:
    """The accepted column names in words: ``t; y or y1, y2, ...; u_ff or u_ff1, u_ff2, ...``."""
    return "columns t; " + "; ".join(f"{base} or {base}1, {base}2, ..." for base in bases)


def _channel(name: str, bases) -> tuple[str, int] | None:
    """``(base, channel)`` of a column name: ``("y", 0)`` for ``y``, ``("y", 2)`` for ``y2``; None if unknown.

    Channels are numbered 1 .. 9999 without leading zeros (``y0``, ``y01`` are unknown names).
    """
    for base in bases:
        if name == base:
            return base, 0
        rest = name[len(base):]
        if name.startswith(base) and rest.isascii() and rest.isdigit() and rest[0] != "0" and len(rest) <= 4:
            return base, int(rest)
    return None


def _layout(columns: tuple[str, ...], *, line: int, bases, required, name: str) -> dict[str, list[int]]:
    """Column indices of every signal present, in channel order, checked against the naming rules."""
    if all(is_number(cell) for cell in columns):
        raise TrialFileError(f"expected a header row naming the columns ({_accepted(bases)}) first, got a row of "
                             f"numbers in line {line}", path=name)
    seen: dict[str, int] = {}
    channels: dict[str, dict[int, int]] = {}
    for index, column in enumerate(columns):
        if not column:
            raise TrialFileError(f"header (line {line}): expected a column name in column {index + 1}, got an empty "
                                 f"cell; accepted: {_accepted(bases)}", path=name)
        found = None if column == "t" else _channel(column, bases)
        if column != "t" and found is None:
            raise TrialFileError(f"header (line {line}): expected one of the accepted {_accepted(bases)}; got "
                                 f"{token(column)} in column {index + 1}", path=name)
        if column in seen:
            raise TrialFileError(f"header (line {line}): expected each column once, got {column!r} in columns "
                                 f"{seen[column] + 1} and {index + 1}", path=name)
        seen[column] = index
        if found is not None:
            channels.setdefault(found[0], {})[found[1]] = index
    if "t" not in seen:
        raise TrialFileError(f"header (line {line}): expected a column 't' (the sample times, s), got none; the "
                             f"header has {', '.join(columns)}", path=name)
    layout = {}
    for base in bases:
        numbered = channels.get(base)
        if numbered is None:
            if base in required:
                raise TrialFileError(f"header (line {line}): expected a column {base!r} (or {base}1, {base}2, ... for "
                                     f"several channels), got none; the header has {', '.join(columns)}", path=name)
            continue
        if 0 in numbered and len(numbered) > 1:
            raise TrialFileError(f"header (line {line}): expected either {base!r} (one channel) or {base}1, {base}2, "
                                 f"... (several), got both {base!r} and "
                                 f"{', '.join(f'{base}{j}' for j in sorted(numbered) if j)}", path=name)
        order = sorted(numbered)
        if order != [0] and order != list(range(1, len(order) + 1)):
            missing = next(j for j in range(1, order[-1] + 1) if j not in numbered)
            raise TrialFileError(f"header (line {line}): expected {base}1 .. {base}{len(order)} numbered from 1 "
                                 f"without gaps, got {', '.join(f'{base}{j}' for j in order)} (no {base}{missing})",
                                 path=name)
        layout[base] = [numbered[j] for j in order]
    return layout


def _numbers(rows, columns: tuple[str, ...], *, name: str) -> np.ndarray:
    """(N, columns) floats of the data rows, every cell a finite number, at least MIN_ROWS rows."""
    width = len(columns)
    values = array.array("d")  # 8 bytes a number, appended row by row
    count = 0
    for line, cells in rows:
        if len(cells) != width:
            raise TrialFileError(f"expected {width} cells in every row (one per header column), got {len(cells)} in "
                                 f"row {count + 1} (line {line})", path=name)
        try:
            row = [float(cell) for cell in cells]
        except ValueError:
            column = next(j for j, cell in enumerate(cells) if not is_number(cell))
            raise TrialFileError(f"column {columns[column]!r}: expected a number in row {count + 1} (line {line}), "
                                 f"got {token(cells[column])}", path=name) from None
        if not all(map(math.isfinite, row)):
            column = next(j for j, value in enumerate(row) if not math.isfinite(value))
            raise TrialFileError(f"column {columns[column]!r}: expected a finite number in row {count + 1} (line "
                                 f"{line}), got {token(cells[column])}", path=name)
        values.extend(row)
        count += 1
    if count < MIN_ROWS:
        raise TrialFileError(f"expected at least {MIN_ROWS} rows of numbers after the header, got {count}", path=name)
    return np.frombuffer(values, dtype=float).reshape(count, width)


def _check_times(t: np.ndarray, *, name: str) -> None:
    steps = np.diff(t)
    if np.all(steps > 0):
        return
    k = int(np.flatnonzero(~(steps > 0))[0])
    raise TrialFileError(f"column 't': expected strictly increasing times, got {float(t[k + 1])!r} in row {k + 2} "
                         f"after {float(t[k])!r} in row {k + 1}", path=name)


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------

def signals_csv_text(t, signals: dict) -> str:
    """The text :func:`write_signals_csv` writes: a header, then one row per sample, ``repr`` floats.

    Raises
    ------
    DimensionError, NumericalFailure, ValueError
        As :func:`write_signals_csv`.
    """
    table, header = _table(t, signals)
    lines = [",".join(header)]
    lines.extend(",".join(map(repr, row)) for row in table.tolist())
    return "\n".join(lines) + "\n"


def write_signals_csv(path, t, signals: dict) -> Path:
    """Write ``t`` and the signals as a trial-layout CSV file, atomically (a reader never sees half a file).

    Parameters
    ----------
    path : str or path-like
        The file to write (replaced if it exists; its folder must exist).
    t : (N,) array_like
        Sample times, s.
    signals : dict of str to (N,) or (N, channels) array_like
        The columns after ``t``, in the dict's order; a signal of one channel is written as its
        bare name (``u_ff``), one of several as ``u_ff1, u_ff2, ...``.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    DimensionError
        ``t`` not 1-D, a signal without channels or not of N rows.
    NumericalFailure
        A value is not finite (a trial file holds finite numbers only).
    ValueError
        A signal name that cannot be a column base name.
    OSError
        The folder is missing or not writable.
    """
    return write_text_atomic(path, signals_csv_text(t, signals))


def stage_text(path, text: str) -> Path:
    """``text`` in a synced temporary file beside ``path`` (``.<name>.optilc-<pid>-*.tmp``), for :func:`publish`.

    The file gets the permissions a new file would (0666 less the umask), not a temporary
    file's 0600. It lives in the target's folder, so the rename stays on one file system.
    """
    target = Path(path)
    descriptor, temporary = tempfile.mkstemp(prefix=f".{target.name}.optilc-{os.getpid()}-", suffix=".tmp",
                                             dir=target.parent)
    try:
        with os.fdopen(descriptor, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
            handle.flush()
            os.fchmod(handle.fileno(), 0o666 & ~_umask())
            os.fsync(handle.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    return Path(temporary)


def publish(staged: Path, path) -> Path:
    """Rename a staged file over ``path`` (atomic) and sync the folder, so the rename survives a power cut."""
    target = Path(path)
    os.replace(staged, target)
    _sync_folder(target.parent)
    return target


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically: :func:`stage_text`, then :func:`publish` (nothing left on failure)."""
    staged = stage_text(path, text)
    try:
        return publish(staged, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(staged)
        raise


def _table(t, signals: dict) -> tuple[np.ndarray, list[str]]:
    times = np.asarray(t, dtype=float)
    if times.ndim != 1 or times.size == 0:
        raise DimensionError(f"t: expected a 1-D array of sample times, got shape {times.shape}")
    blocks, header = [times[:, None]], ["t"]
    for base, values in signals.items():
        _check_bases((base,), ())
        array = np.asarray(values, dtype=float)
        array = array[:, None] if array.ndim == 1 else array
        if array.ndim != 2 or array.shape[0] != times.size or array.shape[1] == 0:
            raise DimensionError(f"{base}: expected shape ({times.size},) or ({times.size}, channels) like t, got "
                                 f"{np.shape(values)}")
        blocks.append(array)
        header.extend(column_names(base, array.shape[1]))
    table = np.hstack(blocks)
    bad = ~np.isfinite(table)
    if bad.any():
        row, column = (int(i[0]) for i in np.nonzero(bad))
        raise NumericalFailure(f"{header[column]}: expected finite numbers to write, got {float(table[row, column])!r} in "
                               f"row {row + 1}")
    return table, header


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _sync_folder(folder: Path) -> None:
    """fsync the folder, so the rename itself survives a power cut (where the platform allows it)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)
