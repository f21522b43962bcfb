"""Replacing a report's output directory so that it holds, at every instant, a complete report pair.

The new ``report.html`` and ``summary.json`` are written into a fresh sibling directory
(``.<name>.optilc-<pid>-<n>``), together with hard links (or copies) of every other file of the
old directory, and then exchanged with the old directory in one atomic step: Linux's
``renameat2(RENAME_EXCHANGE)``. After the exchange the sibling holds the old directory, which is
deleted. A process killed at any moment (SIGKILL included) therefore leaves either the old pair
or the new pair in place, plus at most a sibling directory, which the next run removes
(:func:`clean_litter`) once the process that made it is gone.

Where ``RENAME_EXCHANGE`` is not available (another OS, a file system without it), the files are
swapped one by one with ``os.replace``: each file is always complete, but for an instant the
directory may hold one new file beside one old one. :data:`ATOMIC_EXCHANGE` says which one runs.
"""

from __future__ import annotations

import ctypes
import errno
import itertools
import os
import re
import shutil
from pathlib import Path

__all__ = ["ATOMIC_EXCHANGE", "clean_litter", "process_running", "replace_directory"]

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_counter = itertools.count()
_LITTER = re.compile(r"^\.(?P<name>.+)\.optilc-(?P<pid>\d+)-\d+$")


def _libc_exchange():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        function = libc.renameat2
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    function.restype = ctypes.c_int
    return function


_renameat2 = _libc_exchange()
#: True when the directory exchange is one atomic system call here.
ATOMIC_EXCHANGE = _renameat2 is not None


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically; False when the system cannot (then nothing changed)."""
    if _renameat2 is None:
        return False
    if _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(code, os.strerror(code), str(b))


def fresh_sibling(target: Path) -> Path:
    """A new empty directory beside ``target``, named for this process (``.<name>.optilc-<pid>-<n>``)."""
    path = target.parent / f".{target.name}.optilc-{os.getpid()}-{next(_counter)}"
    path.mkdir()
    return path


def _carry_other_files(old: Path, fresh: Path, replaced: tuple[str, ...]) -> None:
    """Hard-link (or copy) into ``fresh`` what ``old`` holds besides the replaced files."""
    for entry in old.iterdir():
        if entry.name in replaced or _LITTER.match(entry.name):
            continue
        destination = fresh / entry.name
        if entry.is_dir() and not entry.is_symlink():
            shutil.copytree(entry, destination, symlinks=True, copy_function=_link_or_copy)
        else:
            _link_or_copy(entry, destination)


def _link_or_copy(source, destination) -> None:
    try:
        os.link(source, destination, follow_symlinks=False)
    except OSError:
        shutil.copy2(source, destination, follow_symlinks=False)


def replace_directory(target: Path, contents: dict[str, str | bytes]) -> list[Path]:
    """Put ``contents`` (file name -> text or bytes) into ``target``, keeping its other files, atomically.

    Parameters
    ----------
    target : Path
        The output directory (created when missing, with its parents).
    contents : dict of str to str or bytes
        The files to write (text as UTF-8). A name may hold one folder, ``law/law.json``: that
        folder is replaced as a whole (its old files are not carried over).

    Returns
    -------
    list of Path
        The written files, in ``target``.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_litter(target)
    fresh = fresh_sibling(target)
    try:
        for name, data in contents.items():
            path = fresh / name
            path.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(data, bytes):
                path.write_bytes(data)
            else:
                path.write_text(data, encoding="utf-8")
        _swap_in(fresh, target, tuple(dict.fromkeys(name.split("/")[0] for name in contents)))
    finally:
        if fresh.exists():
            shutil.rmtree(fresh, ignore_errors=True)
    return [target / name for name in contents]


def _swap_in(fresh: Path, target: Path, replaced: tuple[str, ...]) -> None:
    """Exchange ``fresh`` with ``target`` (or move it there); afterwards ``fresh`` holds the old files."""
    for _ in range(5):  # another run may create or replace target in between: try again
        if not target.exists():
            try:
                os.rename(fresh, target)
                fresh.mkdir()  # an empty sibling for the caller's cleanup
                return
            except OSError as error:
                if error.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
                continue
        _carry_other_files(target, fresh, replaced)
        if _exchange(fresh, target):
            return
        _replace_file_by_file(fresh, target, replaced)
        return
    raise OSError(errno.EBUSY, "the output directory kept changing while the report was written", str(target))


def _replace_file_by_file(fresh: Path, target: Path, replaced: tuple[str, ...]) -> None:
    """Fallback without RENAME_EXCHANGE: each file replaced atomically, the pair not."""
    for name in replaced:
        if (fresh / name).is_dir():  # a folder (law/): the old one is moved aside, then deleted
            aside = fresh / f".{name}.old"
            if (target / name).exists():
                os.replace(target / name, aside)
            os.replace(fresh / name, target / name)
            shutil.rmtree(aside, ignore_errors=True)
        else:
            os.replace(fresh / name, target / name)


def clean_litter(target: Path) -> list[Path]:
    """Remove sibling directories (and old ``.<file>.<pid>.new`` files) that killed runs left behind.

    Only litter of processes that no longer run is removed, so a concurrent run keeps its own.

    Returns
    -------
    list of Path
        What was removed.
    """
    target = Path(target)
    removed = []
    if not target.parent.is_dir():
        return removed
    for entry in target.parent.iterdir():
        match = _LITTER.match(entry.name)
        if match and match["name"] == target.name and not process_running(int(match["pid"])):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    if target.is_dir():
        removed += _clean_old_writer_litter(target)
    return removed


def _clean_old_writer_litter(target: Path) -> list[Path]:
    """The file-by-file writer of earlier optilc versions left ``.report.html.<pid>.new`` / ``.old``.

    A ``.old`` file whose report file is missing is the previous report of a run killed between
    its two moves: it is put back. Other leftovers of dead processes are deleted.
    """
    removed = []
    for entry in list(target.iterdir()):
        match = re.match(r"^\.(?P<file>report\.html|summary\.json)\.(?P<pid>\d+)\.(?P<kind>new|old)$", entry.name)
        if not match or process_running(int(match["pid"])):
            continue
        if match["kind"] == "old" and not (target / match["file"]).exists():
            os.replace(entry, target / match["file"])
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


def process_running(pid: int) -> bool:
    """Whether a process with this id exists (this one counts as running): is its litter still in use?"""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
