"""Design reports: plain-data model (model.py), figures (figures.py), HTML (html.py), writing.

``write(model, out_dir, force=...)`` writes ``report.html`` and ``summary.json``: both are
rendered completely in memory and written to temporary files beside their targets, then moved
into place, so an interrupted run never leaves a half-written report. Existing files are only
replaced with ``force=True``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..errors import SpecError
from .model import ReportModel, build

__all__ = ["OUTPUT_FILES", "ReportModel", "build", "check_output", "write"]

#: Files a design writes into its output directory.
OUTPUT_FILES = ("report.html", "summary.json")


class OutputExists(SpecError):
    """The output directory already holds a report and ``--force`` was not given."""


def check_output(out_dir: str | Path, *, force: bool) -> None:
    """Raise OutputExists if writing into ``out_dir`` would overwrite a report without force."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputExists(f"expected a directory for the report, got an existing file: {out_dir}", path="--out")
    existing = [name for name in OUTPUT_FILES if (out_dir / name).exists()]
    if existing and not force:
        raise OutputExists(f"{out_dir} already holds {', '.join(existing)}; not overwritten (use --force to "
                           "replace it, or --out to choose another directory)", path="--out")


def write(model: ReportModel, out_dir: str | Path, *, force: bool = False) -> list[Path]:
    """Render and write ``report.html`` and ``summary.json`` into ``out_dir``.

    Returns
    -------
    list of Path
        The files written.
    """
    from .html import render_html

    out_dir = Path(out_dir)
    check_output(out_dir, force=force)
    contents = {
        "report.html": render_html(model.context),
        "summary.json": json.dumps(model.summary, indent=2, allow_nan=False) + "\n",
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    temporary = {}
    try:
        for name, text in contents.items():
            path = out_dir / f".{name}.{os.getpid()}.tmp"
            path.write_text(text, encoding="utf-8")
            temporary[name] = path
        for name, path in temporary.items():
            os.replace(path, out_dir / name)
    finally:
        for path in temporary.values():
            if path.exists():
                path.unlink()
    return [out_dir / name for name in OUTPUT_FILES]
