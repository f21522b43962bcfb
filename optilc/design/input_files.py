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
"""

from __future__ import annotations

import csv
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optilc.errors import SpecError

__all__ = ["MAX_BYTES", "TOKEN_CHARACTERS", "InputFiles", "numeric_table"]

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
            raise SpecError(f"expected a regular file, got {name!r}, which is a {_kind(mode)}", path=path)
        return real

    def read_text(self, name: str, *, path: str) -> tuple[Path, str]:
        """``(real path, text)`` of the file ``name``, read up to ``max_bytes`` as UTF-8."""
        real = self.resolve(name, path=path)
        try:
            with real.open("rb") as handle:
                data = handle.read(self.max_bytes + 1)
        except OSError as error:
            raise SpecError(f"cannot read {name!r}: {error.strerror}", path=path) from None
        if len(data) > self.max_bytes:
            raise SpecError(f"expected a file of at most {self.max_bytes / 2 ** 20:g} MiB, got a larger one "
                            f"({real.name})", path=path)
        try:
            return real, data.decode("utf-8")
        except UnicodeDecodeError as error:
            raise SpecError(f"expected UTF-8 text in {real.name}, got a byte that is not (at byte {error.start})",
                            path=path) from None


def _real(folder: Path) -> Path:
    try:
        return Path(folder).resolve()
    except (OSError, RuntimeError):
        return Path(folder).absolute()


def _kind(mode: int) -> str:
    for test, kind in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "pipe"), (stat.S_ISSOCK, "socket"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device")):
        if test(mode):
            return kind
    return "special file"


def _token(cell: str) -> str:
    """At most TOKEN_CHARACTERS characters of a cell, letters, digits and a few signs only."""
    kept = "".join(c if c.isalnum() or c in ".+-_" else "?" for c in cell.strip()[:TOKEN_CHARACTERS])
    return f"{kept!r}" + ("..." if len(cell.strip()) > TOKEN_CHARACTERS else "")


def csv_rows(text: str, *, skip: int) -> list[tuple[int, list[str]]]:
    """``(line number, cells)`` of the CSV text after ``skip`` lines; ``#`` comments and blank lines left out."""
    rows = []
    for number, line in enumerate(text.splitlines()[skip:], start=skip + 1):
        line = line.split("#", 1)[0]
        if line.strip():
            rows.append((number, next(csv.reader([line]))))
    return rows


def numeric_table(text: str, *, skip: int, name: str, path: str) -> np.ndarray:
    """(rows, columns) float array of the CSV text after ``skip`` lines (as ``numpy.loadtxt``).

    A cell that is not a number is reported by row and column, with a short sanitised token.
    """
    rows = csv_rows(text, skip=skip)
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
                                f"({_token(cell)})", path=path) from None
    return values
