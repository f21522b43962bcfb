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

__all__ = ["OUTPUT_FILES", "OutputExists", "OutputNotWritable", "ReportModel", "build", "check_output", "write"]

#: Files a design writes into its output directory.
OUTPUT_FILES = ("report.html", "summary.json")


class OutputExists(SpecError):
    """The output directory already holds a report and ``--force`` was not given."""


class OutputNotWritable(SpecError):
    """The report could not be written into the output directory (found before any computing)."""


def check_output(out_dir: str | Path, *, force: bool) -> None:
    """Refuse, before any computing, an output directory the report cannot be written into.

    Raises
    ------
    OutputExists
        ``out_dir`` is a file, or already holds a report and ``force`` is False.
    OutputNotWritable
        ``out_dir`` (or, when it does not exist yet, the nearest existing folder above it, where
        it would be created) is not a writable folder.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputExists(f"expected a directory for the report, got an existing file: {out_dir}", path="--out")
    existing = [name for name in OUTPUT_FILES if (out_dir / name).exists()]
    if existing and not force:
        raise OutputExists(f"{out_dir} already holds {', '.join(existing)}; not overwritten (use --force to "
                           "replace it, or --out to choose another directory)", path="--out")
    folder = out_dir.absolute()
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise OutputNotWritable(f"cannot create {out_dir}: {folder} is a file, not a folder", path="--out")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputNotWritable(f"cannot write the report into {out_dir}: {folder} is not writable", path="--out")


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
