"""From design to machine: the law artifact, run-to-run learning on measured trials, the trial
log, identification from a recorded trial and C code of the update (DESIGN.md, ``machine/``).

This layer sits between the command line and the report: ``optilc learn`` and ``optilc report
LAW_DIR`` read an artifact that ``optilc design`` wrote, apply the same law objects the
simulation used, and build the same report from measured trials. Heavy modules (CasADi's code
generator, SQLite) are imported on first use.
"""

from optilc.machine.artifact import LawArtifact, law_files, load_law
from optilc.machine.learner import Learner, LearnStep, Measured

__all__ = ["CExport", "ExportUnsupported", "LawArtifact", "LearnOutcome", "LearnStep", "Learner", "Measured",
           "export_law_c", "export_update_c", "law_files", "learn_step", "load_law", "status_text",
           "write_measured_report"]

_LAZY = {"CExport": "optilc.machine.c_export", "ExportUnsupported": "optilc.machine.c_export",
         "export_law_c": "optilc.machine.c_export", "export_update_c": "optilc.machine.c_export",
         "LearnOutcome": "optilc.machine.run_to_run", "learn_step": "optilc.machine.run_to_run",
         "status_text": "optilc.machine.status", "write_measured_report": "optilc.machine.measured_report"}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
