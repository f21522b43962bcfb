"""Signals of a spec on the time grid: expressions of t (and k), lists per channel, CSV columns and
matrices read relative to the spec's folder (:class:`~optilc.design.input_files.InputFiles`: only
there, or in a folder the user allows)."""

from __future__ import annotations

import numpy as np

from optilc.design.input_files import InputFiles, csv_rows, numeric_table
from optilc.errors import SpecError
from optilc.spec import expressions as expr

__all__ = ['signal_array']


def signal_array(value, *, t: np.ndarray, channels: int, path: str, files: InputFiles) -> np.ndarray:
    """(N, channels) array of a spec signal: number, expression, CSV, or a list per channel."""
    if isinstance(value, (list, tuple)):
        if len(value) != channels:
            raise SpecError(f"expected {channels} signal(s), one per channel, got a list of {len(value)}",
                            path=path)
        columns = [_one_signal(v, t=t, path=f"{path}[{i}]", files=files) for i, v in enumerate(value)]
        return np.column_stack(columns)
    if channels != 1 and not isinstance(value, float):
        raise SpecError(f"expected a list of {channels} signals (one per channel), got one signal", path=path)
    return np.tile(_one_signal(value, t=t, path=path, files=files)[:, None], (1, channels))


def _one_signal(value, *, t: np.ndarray, path: str, files: InputFiles) -> np.ndarray:
    if isinstance(value, float):
        return np.full(t.shape, value)
    if isinstance(value, expr.Expression):
        try:
            return value.evaluate(t=t, k=np.arange(t.size, dtype=float))
        except SpecError as error:
            raise SpecError(error.message, path=path) from None
    return _read_csv_column(value, samples=t.size, files=files, path=path)


def _read_csv_column(source, *, samples: int, files: InputFiles, path: str) -> np.ndarray:
    real, text = files.read_text(source.csv, path=f"{path}.csv")
    skip, index = source.skip_header, source.column
    if isinstance(source.column, str):
        rows = csv_rows(text, skip=skip, name=real.name, path=f"{path}.csv")
        header = [name.strip() for name in rows[0][1]] if rows else []
        if source.column not in header:
            raise SpecError(f"expected one of the CSV header's columns {', '.join(header) or '(none)'}, "
                            f"got {source.column!r}", path=f"{path}.column")
        index, skip = header.index(source.column), rows[0][0]
    table = numeric_table(text, skip=skip, name=real.name, path=f"{path}.csv")
    if not 0 <= index < table.shape[1]:
        raise SpecError(f"expected a column index from 0 to {table.shape[1] - 1}, got {index}",
                        path=f"{path}.column")
    column = table[:, index]
    if column.size != samples:
        raise SpecError(f"expected {samples} values (task.samples), got {column.size} in {real.name}", path=path)
    if not np.all(np.isfinite(column)):
        raise SpecError(f"expected finite numbers, got NaN or inf in {real.name}", path=path)
    return column


def _read_csv_matrix(source, *, files: InputFiles, path: str) -> np.ndarray:
    real, text = files.read_text(source.csv, path=f"{path}.csv")
    return numeric_table(text, skip=source.skip_header, name=real.name, path=path)
