"""The trial log: every measured trial of a machine, in SQLite beside the law artifact.

``optilc learn`` records each trial in ``LAW_DIR/trials.sqlite`` (the standard library's
``sqlite3``, write-ahead log, ``synchronous=FULL``) in one transaction: its index, the time,
the trial file's name and SHA-256, the error norms, the measured signals and the input issued
for the next trial. A step holds the database's write lock from the moment it reads the last
trial until it commits, so two steps never interleave; a process killed at any moment (SIGKILL
included) leaves either the trial recorded completely or not at all, and the next call resumes
from the last recorded trial.

Arrays are stored as float64 bytes with their shape (``(N, channels)``), so a trial reads back
bit for bit.
"""

from __future__ import annotations

import datetime
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optilc.errors import SpecError

__all__ = ["LOG_NAME", "LoggedTrial", "TrialLog"]

#: The log's file name inside the law artifact's folder.
LOG_NAME = "trials.sqlite"
SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trials (
    trial        INTEGER PRIMARY KEY,      -- 0, 1, 2, ... in the order they were measured
    recorded_utc TEXT NOT NULL,
    trial_file   TEXT NOT NULL,
    trial_sha256 TEXT NOT NULL UNIQUE,
    samples      INTEGER NOT NULL,
    error_norm   REAL NOT NULL,            -- 2-norm of e = r - y over all samples and channels
    error_rms    REAL NOT NULL,
    error_max    REAL NOT NULL,
    y            BLOB NOT NULL,            -- (N, ny) float64, measured output
    u_ff         BLOB NOT NULL,            -- (N, channels) float64, the learned signal applied
    u_fb         BLOB,                     -- (N, nu) float64, measured feedback input, when given
    u_next       BLOB NOT NULL,            -- (N, channels) float64, issued for the next trial
    clipped      INTEGER NOT NULL,         -- samples of u_next the actuator limits changed
    next_file    TEXT,
    next_sha256  TEXT
);
"""


@dataclass(frozen=True)
class LoggedTrial:
    """One recorded trial (arrays (N, channels), float64)."""

    trial: int
    recorded_utc: str
    trial_file: str
    trial_sha256: str
    error_norm: float
    error_rms: float
    error_max: float
    y: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray | None
    u_next: np.ndarray
    clipped: int
    next_file: str | None
    next_sha256: str | None


def _blob(array: np.ndarray | None) -> bytes | None:
    if array is None:
        return None
    array = np.asarray(array, dtype="<f8")
    header = np.asarray(array.shape, dtype="<i8")
    return np.asarray([array.ndim], dtype="<i8").tobytes() + header.tobytes() + array.tobytes()


def _array(blob: bytes | None) -> np.ndarray | None:
    if blob is None:
        return None
    ndim = int(np.frombuffer(blob[:8], dtype="<i8")[0])
    shape = tuple(int(x) for x in np.frombuffer(blob[8:8 + 8 * ndim], dtype="<i8"))
    return np.frombuffer(blob[8 + 8 * ndim:], dtype="<f8").reshape(shape).copy()


class TrialLog:
    """The SQLite log of a law's measured trials.

    Parameters
    ----------
    path : Path
        ``LAW_DIR/trials.sqlite`` (created with its tables when missing).
    law_sha256 : str
        SHA-256 of the artifact's ``law.json``: a log made for another law is refused.

    Use :meth:`step` as a context manager around one learning step: it takes the write lock,
    and :meth:`record` inside it commits with the step.
    """

    def __init__(self, path: Path, *, law_sha256: str):
        self.path = Path(path)
        try:
            self.connection = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self.connection.execute("PRAGMA journal_mode=WAL")
            self.connection.execute("PRAGMA synchronous=FULL")
            self.connection.executescript(_SCHEMA)
        except sqlite3.DatabaseError as error:
            raise SpecError(f"{self.path}: not a readable trial log ({error})") from None
        self._check_law(law_sha256)

    def _check_law(self, law_sha256: str) -> None:
        rows = dict(self.connection.execute("SELECT key, value FROM meta").fetchall())
        if not rows:
            with self.connection:
                self.connection.execute("BEGIN IMMEDIATE")
                if not self.connection.execute("SELECT 1 FROM meta").fetchone():
                    self.connection.executemany("INSERT INTO meta VALUES (?, ?)", [
                        ("schema_version", str(SCHEMA_VERSION)), ("law_sha256", law_sha256)])
            rows = dict(self.connection.execute("SELECT key, value FROM meta").fetchall())
        if rows.get("law_sha256") != law_sha256:
            raise SpecError(f"{self.path}: this trial log belongs to another law (law.json changed since its "
                            "first trial); move it away to start a new log")

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> TrialLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- reading ------------------------------------------------------------------------------

    def trials(self) -> list[LoggedTrial]:
        """Every recorded trial, in order."""
        rows = self.connection.execute(f"SELECT {_COLUMNS} FROM trials ORDER BY trial").fetchall()
        return [_logged(row) for row in rows]

    def last(self) -> LoggedTrial | None:
        """The last recorded trial, or None before the first."""
        row = self.connection.execute(f"SELECT {_COLUMNS} FROM trials ORDER BY trial DESC LIMIT 1").fetchone()
        return None if row is None else _logged(row)

    def find(self, trial_sha256: str) -> LoggedTrial | None:
        """The recorded trial whose file had this SHA-256, or None."""
        row = self.connection.execute(f"SELECT {_COLUMNS} FROM trials WHERE trial_sha256 = ?",
                                      (trial_sha256,)).fetchone()
        return None if row is None else _logged(row)

    def count(self) -> int:
        return int(self.connection.execute("SELECT COUNT(*) FROM trials").fetchone()[0])

    # -- writing ------------------------------------------------------------------------------

    def step(self) -> _Step:
        """The write lock for one learning step (``with log.step(): ... log.record(...)``)."""
        return _Step(self.connection)

    def record(self, *, trial_file: str, trial_sha256: str, error: np.ndarray, y: np.ndarray, u_ff: np.ndarray,
               u_fb: np.ndarray | None, u_next: np.ndarray, clipped: int, next_file: str | None,
               next_sha256: str | None) -> int:
        """Insert the next trial (inside :meth:`step`); returns its index."""
        index = self.count()
        values = np.asarray(error, dtype=float).reshape(-1)
        self.connection.execute(
            f"INSERT INTO trials ({_COLUMNS}) VALUES ({', '.join('?' * len(_COLUMNS.split(', ')))})",
            (index, datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), trial_file,
             trial_sha256, int(np.shape(y)[0]), float(np.linalg.norm(values)), float(np.sqrt(np.mean(values ** 2))),
             float(np.max(np.abs(values))), _blob(y), _blob(u_ff), _blob(u_fb), _blob(u_next), int(clipped),
             next_file, next_sha256))
        return index


_COLUMNS = ("trial, recorded_utc, trial_file, trial_sha256, samples, error_norm, error_rms, error_max, y, u_ff, "
            "u_fb, u_next, clipped, next_file, next_sha256")


def _logged(row) -> LoggedTrial:
    (trial, recorded, trial_file, sha, _samples, norm, rms, peak, y, u_ff, u_fb, u_next, clipped, next_file,
     next_sha) = row
    return LoggedTrial(trial=int(trial), recorded_utc=recorded, trial_file=trial_file, trial_sha256=sha,
                       error_norm=float(norm), error_rms=float(rms), error_max=float(peak), y=_array(y),
                       u_ff=_array(u_ff), u_fb=_array(u_fb), u_next=_array(u_next), clipped=int(clipped),
                       next_file=next_file, next_sha256=next_sha)


class _Step:
    """``BEGIN IMMEDIATE`` on entry (the write lock); COMMIT on a normal exit, ROLLBACK on an exception."""

    def __init__(self, connection: sqlite3.Connection):
        self.connection = connection

    def __enter__(self):
        try:
            self.connection.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as error:
            raise SpecError(f"the trial log cannot be locked ({error}): another optilc learn is using it, or the "
                            "folder is not writable; nothing was written") from None
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self.connection.execute("COMMIT" if kind is None else "ROLLBACK")
