"""From design to machine: the law artifact, run-to-run learning on measured trials, the trial
log, identification from a recorded trial and C code of the update (DESIGN.md, ``machine/``).

This layer sits between the command line and the report: ``optilc learn`` and ``optilc report
LAW_DIR`` read an artifact that ``optilc design`` wrote, apply the same law objects the
simulation used, and build the same report from measured trials.
"""
