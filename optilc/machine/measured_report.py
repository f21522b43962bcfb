"""``optilc report LAW_DIR``: the usual report and summary.json, for the trials a machine measured.

The measured trials come from the trial log (:mod:`optilc.machine.trial_log`): for each, the
measured output y, the error ``r - y``, the applied feed-forward and (when the trial file gave
it) the feedback input. They become a :class:`~optilc.simulation.experiment.History` like a
simulated one, so the certificate, the assessment (the lifted model's prediction from the
machine's own trial 0), the design review and every figure are computed by the same code as
for ``optilc design``. The report has two verification runs, as a design with an actual plant:
the design's own simulation on the design model, stored in the artifact (summary.json's
``verification``), then the machine (label ``machine (measured)``, ``verification.actual``); the
title, the headline and summary.json's ``measured`` say that the second run was measured.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from optilc.errors import SpecError

__all__ = ["MACHINE_LABEL", "measured_history", "write_measured_report"]

MACHINE_LABEL = "machine (measured)"


def measured_history(artifact, trials):
    """A :class:`History` of logged trials (``e = r - y``; u_fb zero where the trial file had none)."""
    from optilc.simulation.experiment import History
    from optilc.simulation.loop import TrialRecord

    reference, nu = artifact.reference, artifact.loop.nu
    records = []
    for trial in trials:
        error = reference - trial.y
        u_fb = trial.u_fb if trial.u_fb is not None else np.zeros((artifact.samples, nu))
        records.append(TrialRecord(y=trial.y, e=error, e_measured=error, u_ff=trial.u_ff, u_fb=u_fb))
    return History(t=artifact.t, reference=reference, trials=tuple(records), law=artifact.law.name, actual=True)


def simulated_history(artifact):
    """The design's simulation on the design model, from ``law.npz``."""
    from optilc.simulation.experiment import History
    from optilc.simulation.loop import TrialRecord

    arrays = artifact.arrays
    records = tuple(TrialRecord(y=y, e=artifact.reference - y, e_measured=e, u_ff=u, u_fb=fb)
                    for y, e, u, fb in zip(arrays["trials.y"], arrays["trials.e_measured"], arrays["trials.u_ff"],
                                           arrays["trials.u_fb"]))
    return History(t=artifact.t, reference=artifact.reference, trials=records, law=artifact.law.name)


def write_measured_report(law_dir, *, out=None, force: bool = False) -> list[Path]:
    """Write ``report.html`` and ``summary.json`` of the measured trials (default ``LAW_DIR/report/``).

    Raises
    ------
    SpecError
        No artifact, a law ``optilc learn`` cannot run, no trial recorded yet, or ``out`` holds
        a report and ``force`` is False.
    """
    from optilc import analysis, report, spec, studies
    from optilc.design.built import Design
    from optilc.machine.artifact import load_law
    from optilc.machine.trial_log import LOG_NAME, TrialLog
    from optilc.simulation.disturbances import Disturbances

    artifact = load_law(law_dir)
    log_path = artifact.folder / LOG_NAME
    if not log_path.exists():
        raise SpecError(f"{artifact.folder}: no trial recorded yet (no {LOG_NAME}); run optilc learn first")
    out_dir = Path(out) if out is not None else artifact.folder / "report"
    report.check_output(out_dir, force=force)
    with TrialLog(log_path, law_sha256=artifact.law_sha256) as log:
        trials = log.trials()
    if not trials:
        raise SpecError(f"{log_path}: no trial recorded yet; run optilc learn first")
    loaded = spec.loads(artifact.meta["spec_text"], source_path=str(artifact.meta.get("spec_path") or "spec.yaml"),
                        sha256=artifact.meta["spec_sha256"])
    design = Design(spec=loaded, loop=artifact.loop, actual_loop=None, law=artifact.law, t=artifact.t,
                    reference=artifact.reference, disturbances=Disturbances())
    problem = artifact.problem()
    certificate = analysis.certify(artifact.law, problem)
    runs = []
    for label, history in (("design model", simulated_history(artifact)),
                           (MACHINE_LABEL, measured_history(artifact, trials))):
        runs.append(report.model.Verification(label=label, history=history,
                                              assessment=studies.assess(history, artifact.law, problem)))
    review = studies.review_design(certificate, runs, zeros=analysis.design_zeros(artifact.loop),
                                   actuator=artifact.loop.actuator, noisy=True)
    measured = {"label": MACHINE_LABEL, "source": str(log_path), "trials": len(trials),
                "trial_files": [Path(t.trial_file).name for t in trials],
                "recorded_utc": [t.recorded_utc for t in trials]}
    model = report.build(design, certificate, runs, review=review, measured=measured)
    return report.write(model, out_dir, force=force)
