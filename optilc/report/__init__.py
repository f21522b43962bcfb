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

from optilc.errors import SpecError
from optilc.report.model import ReportModel, build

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

    Both files are rendered in memory and written to temporary names first. Existing report
    files (``force=True``) are moved aside, the new ones moved in, and the old ones deleted; if
    anything fails on the way the old files are put back and the temporaries removed, so the
    directory holds either the old pair or the new pair. Other files in ``out_dir`` are kept.

    Returns
    -------
    list of Path
        The files written.
    """
    from optilc.report.html import render_html

    out_dir = Path(out_dir)
    check_output(out_dir, force=force)
    contents = {
        "report.html": render_html(model.context),
        "summary.json": json.dumps(model.summary, indent=2, allow_nan=False) + "\n",
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}"
    staged = {name: out_dir / f".{name}.{tag}.new" for name in OUTPUT_FILES}
    backups = {name: out_dir / f".{name}.{tag}.old" for name in OUTPUT_FILES}
    moved_aside, moved_in = [], []
    try:
        for name, path in staged.items():
            path.write_text(contents[name], encoding="utf-8")
        for name in OUTPUT_FILES:
            if (out_dir / name).exists():
                os.replace(out_dir / name, backups[name])
                moved_aside.append(name)
        for name in OUTPUT_FILES:
            os.replace(staged[name], out_dir / name)
            moved_in.append(name)
    except BaseException:
        for name in moved_in:
            (out_dir / name).unlink(missing_ok=True)
        for name in moved_aside:
            os.replace(backups[name], out_dir / name)
        raise
    finally:
        for path in staged.values():
            path.unlink(missing_ok=True)
    for name in moved_aside:
        backups[name].unlink(missing_ok=True)
    return [out_dir / name for name in OUTPUT_FILES]
