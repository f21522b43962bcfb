"""Signals of a spec on the time grid: expressions of t (and k), lists per channel, CSV columns and
matrices read relative to the spec's folder."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from optilc.errors import SpecError
from optilc.spec import expressions as expr

__all__ = ['signal_array']


def signal_array(value, *, t: np.ndarray, channels: int, path: str, base_dir: Path) -> np.ndarray:
    """(N, channels) array of a spec signal: number, expression, CSV, or a list per channel."""
    if isinstance(value, (list, tuple)):
        if len(value) != channels:
            raise SpecError(f"expected {channels} signal(s), one per channel, got a list of {len(value)}",
                            path=path)
        columns = [_one_signal(v, t=t, path=f"{path}[{i}]", base_dir=base_dir) for i, v in enumerate(value)]
        return np.column_stack(columns)
    if channels != 1 and not isinstance(value, float):
        raise SpecError(f"expected a list of {channels} signals (one per channel), got one signal", path=path)
    return np.tile(_one_signal(value, t=t, path=path, base_dir=base_dir)[:, None], (1, channels))


def _one_signal(value, *, t: np.ndarray, path: str, base_dir: Path) -> np.ndarray:
    if isinstance(value, float):
        return np.full(t.shape, value)
    if isinstance(value, expr.Expression):
        try:
            return value.evaluate(t=t, k=np.arange(t.size, dtype=float))
        except SpecError as error:
            raise SpecError(error.message, path=path) from None
    return _read_csv_column(value, samples=t.size, base_dir=base_dir, path=path)


def _csv_path(source, *, base_dir: Path, path: str) -> Path:
    file = (base_dir / source.csv).resolve()
    if not file.is_file():
        raise SpecError(f"expected a CSV file relative to the spec, got {source.csv!r} (no such file: {file})",
                        path=f"{path}.csv")
    return file


def _read_csv_column(source, *, samples: int, base_dir: Path, path: str) -> np.ndarray:
    import csv

    file = _csv_path(source, base_dir=base_dir, path=path)
    skip = source.skip_header
    index = source.column
    if isinstance(source.column, str):
        with file.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
        header = [name.strip() for name in rows[skip]] if len(rows) > skip else []
        if source.column not in header:
            raise SpecError(f"expected one of the CSV header's columns {', '.join(header) or '(none)'}, "
                            f"got {source.column!r}", path=f"{path}.column")
        index, skip = header.index(source.column), skip + 1
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # an empty file: reported below
            table = np.loadtxt(file, delimiter=",", skiprows=skip, ndmin=2)
    except ValueError as error:
        raise SpecError(f"expected numbers in {file.name}: {error}", path=f"{path}.csv") from None
    if not 0 <= index < table.shape[1]:
        raise SpecError(f"expected a column index from 0 to {table.shape[1] - 1}, got {index}",
                        path=f"{path}.column")
    column = table[:, index]
    if column.size != samples:
        raise SpecError(f"expected {samples} values (task.samples), got {column.size} in {file.name}", path=path)
    if not np.all(np.isfinite(column)):
        raise SpecError(f"expected finite numbers, got NaN or inf in {file.name}", path=path)
    return column


def _read_csv_matrix(source, *, base_dir: Path, path: str) -> np.ndarray:
    file = _csv_path(source, base_dir=base_dir, path=path)
    try:
        matrix = np.loadtxt(file, delimiter=",", skiprows=source.skip_header, ndmin=2)
    except ValueError as error:
        raise SpecError(f"cannot read a numeric matrix from {file.name}: {error}", path=path) from None
    return matrix
