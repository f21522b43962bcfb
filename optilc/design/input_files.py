"""The files a spec may read, and how they are read: confined to its folder, regular, size-capped.

A spec names CSV files (signals, a lifted matrix ``A``) by paths relative to its own folder. A
spec may come from someone else, so :class:`InputFiles` reads only

- files inside the spec's folder, or inside a folder the user allows (``--allow-dir DIR``,
  ``optilc.design.build(spec, allow_dirs=[...])``), after following symbolic links: ``..``, an
  absolute path or a link that leaves those folders is refused;
- regular files (not devices, pipes, directories or ``/proc`` entries), read up to
  :data:`MAX_BYTES` (a larger file is refused, whatever its reported size);
- UTF-8 text.

Messages name the file and the key path; they never quote the file's contents beyond a row and
column position and at most :data:`TOKEN_CHARACTERS` sanitised characters of a bad cell.

The same rules read a machine's trial files (:mod:`optilc.machine.trial_files`), through the
public helpers :func:`read_regular_text`, :func:`csv_rows` / :func:`iter_csv_rows` and
:func:`token`, which take the exception class to raise.
"""

from __future__ import annotations

import csv
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optilc.errors import SpecError

__all__ = ["MAX_BYTES", "TOKEN_CHARACTERS", "InputFiles", "csv_rows", "file_kind", "is_number", "iter_csv_rows", "numeric_table",
           "read_regular_text", "token"]

#: Largest file a spec may read (64 MiB: a 10^6-sample trial of 8 channels at 8 characters a value).
MAX_BYTES = 64 * 2 ** 20
#: At most this many characters of a cell that is not a number appear in a message.
TOKEN_CHARACTERS = 4


@dataclass(frozen=True)
class InputFiles:
    """The folders a spec's files may come from.

    Parameters
    ----------
    base_dir : Path
        The spec's folder: relative paths start here, and files inside it are allowed.
    allowed : tuple of Path
        Further folders the user allows (their files and subfolders).
    max_bytes : int
        Largest file read, bytes.
    """

    base_dir: Path
    allowed: tuple[Path, ...] = ()
    max_bytes: int = MAX_BYTES

    @classmethod
    def of(cls, spec, allow_dirs=()) -> InputFiles:
        """The files of ``spec`` (its folder) plus the folders ``allow_dirs``."""
        return cls(base_dir=Path(spec.base_dir), allowed=tuple(Path(folder) for folder in allow_dirs))

    def resolve(self, name: str, *, path: str) -> Path:
        """The real path of the file ``name``, checked (inside an allowed folder, a regular file).

        Raises
        ------
        SpecError
            At ``path``, when the name has a NUL character, leaves the allowed folders, is
            missing, or is not a regular file.
        """
        if "\x00" in name:
            raise SpecError("expected a file name, got one with a NUL character", path=path)
        roots = [_real(folder) for folder in (self.base_dir, *self.allowed)]
        try:
            real = (self.base_dir / name).resolve()
        except (OSError, RuntimeError) as error:  # a loop of links, a name too long
            raise SpecError(f"cannot resolve the file name {name!r}: {type(error).__name__}", path=path) from None
        if not any(real.is_relative_to(root) for root in roots):
            raise SpecError(f"expected a file inside the spec's folder {roots[0]}, got {name!r}, which is outside "
                            "it; allow its folder with --allow-dir DIR (Python: optilc.design.build(spec, "
                            "allow_dirs=[DIR]))", path=path)
        try:
            mode = os.stat(real).st_mode
        except FileNotFoundError:
            raise SpecError(f"expected a CSV file relative to the spec, got {name!r} (no such file: {real})",
                            path=path) from None
        except OSError as error:
            raise SpecError(f"cannot read {name!r}: {error.strerror}", path=path) from None
        if not stat.S_ISREG(mode):
            raise SpecError(f"expected a regular file, got {name!r}, which is a {file_kind(mode)}", path=path)
        return real

    def read_text(self, name: str, *, path: str) -> tuple[Path, str]:
        """``(real path, text)`` of the file ``name``, read up to ``max_bytes`` as UTF-8."""
        real = self.resolve(name, path=path)
        return real, read_regular_text(real, max_bytes=self.max_bytes, name=name, path=path)[0]


def read_regular_text(file: Path, *, max_bytes: int = MAX_BYTES, name: str | None = None, path: str | None = None,
                      error: type[SpecError] = SpecError) -> tuple[str, bytes]:
    """``(text, bytes)`` of a regular file, read up to ``max_bytes`` and decoded as UTF-8.

    The file is opened without blocking (``O_NONBLOCK``: a pipe with no writer does not hang) and
    checked on the open descriptor, so a file swapped for a pipe or a directory after an earlier
    check is still refused; a file larger than ``max_bytes`` is refused whatever its reported
    size (``/proc`` entries report 0).

    Parameters
    ----------
    file : Path
        The file to read.
    max_bytes : int
        Largest file read, bytes.
    name : str, optional
        The file as the user named it, for messages (default: ``str(file)``).
    path : str, optional
        Key path (or file name) the error is reported at.
    error : subclass of SpecError
        The exception raised (``TrialFileError`` for a trial file).

    Raises
    ------
    SpecError (or ``error``)
        A missing or unreadable file, not a regular file, larger than ``max_bytes``, not UTF-8.
    """
    name = str(file) if name is None else name
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        descriptor = os.open(file, flags)
    except FileNotFoundError:
        raise error(f"expected a file, got {name!r} (no such file)", path=path) from None
    except OSError as failure:
        raise error(f"cannot read {name!r}: {failure.strerror}", path=path) from None
    try:
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            raise error(f"expected a regular file, got {name!r}, which is a {file_kind(mode)}", path=path)
        with os.fdopen(descriptor, "rb", closefd=False) as handle:
            data = handle.read(max_bytes + 1)
    except OSError as failure:
        raise error(f"cannot read {name!r}: {failure.strerror}", path=path) from None
    finally:
        os.close(descriptor)
    if len(data) > max_bytes:
        raise error(f"expected a file of at most {max_bytes / 2 ** 20:g} MiB, got a larger one "
                    f"({Path(file).name})", path=path)
    try:
        return data.decode("utf-8"), data
    except UnicodeDecodeError as failure:
        raise error(f"expected UTF-8 text in {Path(file).name}, got a byte that is not (at byte {failure.start})",
                    path=path) from None


def _real(folder: Path) -> Path:
    try:
        return Path(folder).resolve()
    except (OSError, RuntimeError):
        return Path(folder).absolute()


def file_kind(mode: int) -> str:
    """What a file that is not regular is, in words (``directory``, ``pipe``, ...), from its ``st_mode``."""
    for test, kind in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "pipe"), (stat.S_ISSOCK, "socket"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device")):
        if test(mode):
            return kind
    return "special file"


def is_number(cell: str) -> bool:
    """Whether a CSV cell reads as a number (``float`` accepts it; a header cell does not)."""
    try:
        float(cell)
    except ValueError:
        return False
    return True


def token(cell: str) -> str:
    """At most TOKEN_CHARACTERS characters of a cell, quoted: letters, digits and ``.+-_``, others ``?``.

    What a message may show of a file's contents (``'root'...`` for ``root:s3cr3t``).
    """
    kept = "".join(c if c.isalnum() or c in ".+-_" else "?" for c in cell.strip()[:TOKEN_CHARACTERS])
    return f"{kept!r}" + ("..." if len(cell.strip()) > TOKEN_CHARACTERS else "")


def csv_rows(text: str, *, skip: int, name: str = "the CSV file", path: str | None = None,
             error: type[SpecError] = SpecError) -> list[tuple[int, list[str]]]:
    """``(line number, cells)`` of the CSV text after ``skip`` lines; ``#`` comments and blank lines left out.

    A line the csv module cannot read (a cell longer than its field limit) is an ``error`` at
    ``path`` naming the line of ``name``.
    """
    return list(iter_csv_rows(text, skip=skip, name=name, path=path, error=error))


def iter_csv_rows(text: str, *, skip: int, name: str = "the CSV file", path: str | None = None,
                  error: type[SpecError] = SpecError):
    """:func:`csv_rows` one row at a time (a long file is converted row by row, never held as cells)."""
    for number, line in enumerate(text.splitlines()[skip:], start=skip + 1):
        line = line.split("#", 1)[0]
        if not line.strip():
            continue
        if '"' not in line:  # what the csv module gives a line without quotes (and 5x faster)
            yield number, line.split(",")
            continue
        try:
            cells = next(csv.reader([line]))
        except csv.Error:
            raise error(f"expected CSV rows in {name}, got line {number}, which the csv module cannot read "
                        f"(e.g. a quoted cell longer than {csv.field_size_limit()} characters)", path=path) from None
        yield number, cells


def numeric_table(text: str, *, skip: int, name: str, path: str) -> np.ndarray:
    """(rows, columns) float array of the CSV text after ``skip`` lines (as ``numpy.loadtxt``).

    A cell that is not a number is reported by row and column, with a short sanitised token.
    """
    rows = csv_rows(text, skip=skip, name=name, path=path)
    if not rows:
        return np.zeros((0, 1))
    width = len(rows[0][1])
    values = np.empty((len(rows), width))
    for index, (line, cells) in enumerate(rows):
        if len(cells) != width:
            raise SpecError(f"expected {width} values in every row of {name}, got {len(cells)} in line {line}",
                            path=path)
        for column, cell in enumerate(cells):
            try:
                values[index, column] = float(cell)
            except ValueError:
                raise SpecError(f"expected numbers in {name}: line {line}, column {column} is not a number "
                                f"({token(cell)})", path=path) from None
    return values
