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
#: What a design writes into its output directory (``law/``: the law artifact, :mod:`optilc.machine`).
OUTPUT_FILES = ("report.html", "summary.json", "law")


class OutputExists(SpecError):
    """The output directory already holds a report and ``--force`` was not given."""


class OutputNotWritable(SpecError):
    """The report could not be written into the output directory (found before any computing)."""


def check_output(out_dir: str | Path, *, force: bool) -> None:
    """Refuse, before any computing, an output directory the report cannot be written into.

    Raises
    ------
    OutputExists
        ``out_dir`` is a file, or already holds a report and ``force`` is False, or its law
        artifact holds a machine's trial log (``law/trials.sqlite``; refused even with ``force``).
    OutputNotWritable
        ``out_dir`` (or, when it does not exist yet, the nearest existing folder above it, where
        it would be created) is not a writable folder.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputExists(f"expected a directory for the report, got an existing file: {out_dir}", path="--out")
    log = out_dir / "law" / "trials.sqlite"
    if log.exists():  # trials measured on a machine with the old law: never replaced, even with --force
        raise OutputExists(f"{out_dir / 'law'} holds the trial log of a machine that learned with the law designed "
                           f"there ({log}); a new design would replace that law and lose the log, so it is not "
                           "written: move the law folder away (its report stays readable), or choose another --out",
                           path="--out")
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


def write(model: ReportModel, out_dir: str | Path, *, force: bool = False,
          extra: dict[str, str | bytes] | None = None) -> list[Path]:
    """Render and write ``report.html`` and ``summary.json`` (and ``extra`` files) into ``out_dir``.

    ``extra`` maps further names to their contents, written in the same atomic step, e.g. the
    law artifact's ``law/law.json`` (:func:`optilc.machine.law_files`).

    Both files are rendered in memory, written into a fresh sibling directory with the other
    files of ``out_dir`` (hard-linked), and the two directories exchanged in one atomic step
    (:mod:`optilc.report.output_dir`): at every instant ``out_dir`` holds the complete old pair or
    the complete new one, whatever kills the process. Litter of killed runs is removed first.

    Returns
    -------
    list of Path
        The files written.
    """
    from optilc.report.html import render_html
    from optilc.report.output_dir import replace_directory

    out_dir = Path(out_dir)
    check_output(out_dir, force=force)
    contents = {
        "report.html": render_html(model.context),
        "summary.json": json.dumps(model.summary, indent=2, allow_nan=False) + "\n",
        **(extra or {}),
    }
    return replace_directory(out_dir, contents)
