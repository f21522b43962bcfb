"""``optilc status LAW_DIR``: the learning curve of the measured trials, beside the design's simulation."""

from __future__ import annotations

from pathlib import Path

__all__ = ["status_text"]


def status_text(law_dir) -> str:
    """A plain-text table of every recorded trial: its error norms, their ratio, the simulated norm.

    The last column is the error 2-norm the design's simulation on the design model reached at
    the same trial (what the design predicted, before noise and model error).

    Raises
    ------
    SpecError
        The folder holds no law artifact (or an unreadable one).
    """
    from optilc.machine.artifact import load_law
    from optilc.machine.trial_log import LOG_NAME, TrialLog

    artifact = load_law(law_dir)
    meta = artifact.meta
    head = (f"law {meta['spec_name']} ({meta['kind']}), {meta['samples']} samples of {meta['dt']:g} s, "
            f"delay {meta['delay']}")
    log_path = artifact.folder / LOG_NAME
    if not log_path.exists():
        return f"{head}\nno trial recorded yet ({log_path} does not exist): optilc learn {artifact.folder} --trial TRIAL.csv"
    with TrialLog(log_path, law_sha256=artifact.law_sha256) as log:
        trials = log.trials()
    simulated = meta["trials"]["error_norm"]
    rows = [("trial", "recorded (UTC)", "error 2-norm", "ratio", "rms", "max", "simulated 2-norm", "clipped",
             "trial file")]
    previous = None
    for trial in trials:
        ratio = "" if previous in (None, 0.0) else f"{trial.error_norm / previous:.3f}"
        model = f"{simulated[trial.trial]:.4g}" if trial.trial < len(simulated) else "-"
        rows.append((str(trial.trial), trial.recorded_utc, f"{trial.error_norm:.4g}", ratio, f"{trial.error_rms:.4g}",
                     f"{trial.error_max:.4g}", model, str(trial.clipped), Path(trial.trial_file).name))
        previous = trial.error_norm
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    table = "\n".join("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip() for row in rows)
    last = trials[-1] if trials else None
    tail = ("" if last is None else
            f"\nnext input: {last.next_file} (issued after trial {last.trial}); "
            f"simulated column: the design's simulation on the design model")
    return f"{head}\n{len(trials)} trial(s) recorded in {log_path}\n{table}{tail}"
