"""``optilc learn LAW_DIR --trial TRIAL.csv [--out NEXT.csv]``: one run-to-run step on a real machine.

One step, in this order (docs/machine.md):

1. load the law artifact and open its trial log (``LAW_DIR/trials.sqlite``), taking the log's
   write lock for the whole step;
2. read the trial file (:func:`optilc.machine.trial_files.read_trial`: a regular file, size
   cap, finite numbers, known columns) and check it against the law: the number of samples, the
   time grid (``t_k = t_0 + k dt`` within 1e-6 dt), the output and input channels, and the
   applied feed-forward against the one issued last;
3. refuse a trial already recorded (the same file's SHA-256) and one that played an older input
   (out of order), saying which trial it repeats;
4. compute the next input with the law's own update (:class:`~optilc.machine.learner.Learner`),
   limited by the actuator;
5. write NEXT.csv to a temporary file (synced), record the trial in the log, commit, then move
   the file into place.

A process killed at any point leaves the log with the trial recorded completely or not at all.
Killed before the commit, the step is simply run again. Killed between the commit and the move,
the same call again finds the trial recorded as the last one with its NEXT.csv missing or
different, and writes NEXT.csv from the log (nothing is computed twice).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optilc.errors import SpecError

__all__ = ["LearnOutcome", "grid_deviation", "learn_step"]

#: The next input's default file, inside the law artifact's folder.
DEFAULT_NEXT = "next_u_ff.csv"
#: Relative tolerance of the trial's time grid against the law's ``t_0 + k dt``.
GRID_TOLERANCE = 1e-6


@dataclass(frozen=True)
class LearnOutcome:
    """What one ``optilc learn`` call did.

    Attributes
    ----------
    trial : int
        Index of the trial recorded (0 for the first measured trial).
    error_norm, error_rms, error_max : float
        Of ``e = r - y`` of that trial.
    next_file : Path
        Where the next input was written.
    clipped : int
        Samples of the next input the actuator limits changed.
    recovered : bool
        True when the trial had been recorded by a step killed before it wrote NEXT.csv, and this
        call only wrote NEXT.csv from the log.
    """

    trial: int
    error_norm: float
    error_rms: float
    error_max: float
    next_file: Path
    clipped: int
    recovered: bool = False

    def summary(self) -> str:
        clipped = f"; {self.clipped} samples limited by the actuator" if self.clipped else ""
        what = "already recorded; wrote its next input again from the log" if self.recovered else "recorded"
        return (f"trial {self.trial} {what}: error 2-norm {self.error_norm:.4g}, rms {self.error_rms:.4g}, "
                f"max {self.error_max:.4g}; next input: {self.next_file}{clipped}")


def _sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def learn_step(law_dir, trial_path, *, out=None, force: bool = False) -> LearnOutcome:
    """Record a measured trial and write the next input (module docstring: the steps).

    Parameters
    ----------
    law_dir : path
        The law artifact (``DIR/law``, or ``DIR`` holding it).
    trial_path : path
        The measured trial (``t``, ``y``.., ``u_ff``.., optionally ``u_fb``..).
    out : path or None
        Where to write the next input (default ``LAW_DIR/next_u_ff.csv``).
    force : bool
        Replace ``out`` even when it is not the file the last step wrote.

    Raises
    ------
    SpecError
        The artifact cannot run ``optilc learn``; the trial file is unreadable, does not fit the
        law, was recorded before, or applied an input other than the one issued last; ``out``
        exists and is not the previous step's output (without ``force``). Nothing is written.
    """
    from optilc.machine.artifact import load_law
    from optilc.machine.trial_files import publish
    from optilc.machine.trial_log import LOG_NAME, TrialLog

    artifact = load_law(law_dir)
    if artifact.learn_refusal is not None:
        raise SpecError(f"optilc learn cannot run this {artifact.meta.get('kind')} law: {artifact.learn_refusal}")
    folder = artifact.folder
    next_file = (Path(out) if out is not None else folder / DEFAULT_NEXT).absolute()
    trial = _read(artifact, Path(trial_path))  # before the log is opened: a refused file leaves no trace
    log_path = folder / LOG_NAME
    new_log = not log_path.exists()
    log = TrialLog(log_path, law_sha256=artifact.law_sha256)
    staged, done = None, False
    try:
        with log.step():
            outcome, staged = _step(artifact, log, trial, Path(trial_path), next_file, force=force)
        # Committed: only now does the next input appear under its name.
        publish(staged, outcome.next_file)
        staged, done = None, True
        return outcome
    finally:
        log.close()
        if staged is not None:
            staged.unlink(missing_ok=True)
        if new_log and not done:  # the first step failed: no empty log stays behind
            for suffix in ("", "-wal", "-shm"):
                Path(f"{log_path}{suffix}").unlink(missing_ok=True)


def _step(artifact, log, trial, trial_path: Path, next_file: Path, *, force: bool) -> LearnOutcome:
    from optilc.machine.learner import Learner, Measured, needs_feedback_input

    last = log.last()
    repeated = log.find(trial.sha256)
    if repeated is not None:
        return _repeated(repeated, last, trial_path, next_file, artifact, trial.t[0])
    learner = Learner.from_artifact(artifact, issued=None if last is None else last.u_next)
    u_fb = trial.signal("u_fb")
    if u_fb is None and needs_feedback_input(learner.law):
        raise SpecError(f"the {learner.law.name} law learns from the feedback input: the trial file needs the "
                        f"measured u_fb ({', '.join(artifact.meta['channels']['feedback_columns'])})",
                        path=str(trial_path))
    u_ff = np.asarray(trial.signal("u_ff"), dtype=float)
    _check_out(next_file, last, u_ff, force=force)
    if last is not None:
        _check_order(log, u_ff, learner, trial_path)
    step = learner.step(Measured(y=np.asarray(trial.signal("y")), u_ff=u_ff, u_fb=u_fb))
    text = _next_text(artifact, artifact.t + float(trial.t[0]), step.u_next)
    staged = _stage(next_file, text)
    try:
        index = log.record(trial_file=str(trial_path), trial_sha256=trial.sha256, error=step.error,
                           y=trial.signal("y"), u_ff=u_ff, u_fb=u_fb, u_next=step.u_next, clipped=step.clipped,
                           next_file=str(next_file), next_sha256=hashlib.sha256(text.encode()).hexdigest())
    except BaseException:
        staged.unlink(missing_ok=True)
        raise
    values = step.error.reshape(-1)
    return LearnOutcome(trial=index, error_norm=float(np.linalg.norm(values)),
                        error_rms=float(np.sqrt(np.mean(values ** 2))), error_max=float(np.max(np.abs(values))),
                        next_file=next_file, clipped=step.clipped), staged


def _read(artifact, trial_path: Path):
    from optilc.machine.trial_files import read_trial

    trial = read_trial(trial_path, required=("y", "u_ff"), optional=("u_fb", "u"))  # u: recorded, not used
    name = str(trial_path)
    channels = artifact.meta["channels"]
    for base, expected in (("y", channels["outputs"]), ("u_ff", channels["learned"])):
        got = trial.signal(base).shape[1]
        if got != expected:
            columns = ", ".join(channels["output_columns"] if base == "y" else channels["input_columns"])
            raise SpecError(f"expected {expected} {base} column(s) ({columns}), got {got}", path=name)
    if trial.signal("u_fb") is not None and trial.signal("u_fb").shape[1] != len(channels["feedback_columns"]):
        raise SpecError(f"expected {len(channels['feedback_columns'])} u_fb column(s) "
                        f"({', '.join(channels['feedback_columns'])}), got {trial.signal('u_fb').shape[1]}", path=name)
    if trial.samples != artifact.samples:
        raise SpecError(f"expected {artifact.samples} samples (the law's trial), got {trial.samples}", path=name)
    deviation, allowed, sample = grid_deviation(trial.t, artifact.dt)
    if deviation > allowed:
        raise SpecError(f"column 't': expected the law's time grid t0 + k*{artifact.dt:g} s, got a time off by "
                        f"{deviation:.3g} s at sample {sample}", path=name)
    return trial


def grid_deviation(t: np.ndarray, dt: float) -> tuple[float, float, int]:
    """``(largest |t_k - t_0 - k dt|, the tolerance, its sample)`` of a trial's time stamps.

    The tolerance is :data:`GRID_TOLERANCE` ``* dt`` plus the round-off of the time stamps
    themselves, ``8 eps max |t|``: a machine's clock in seconds since 1970 (t ~ 1.7e9 s) rounds to
    about 2e-7 s, which a 1 ms grid must accept.
    """
    t = np.asarray(t, dtype=float)
    offsets = np.abs(t - t[0] - dt * np.arange(t.size))
    allowed = GRID_TOLERANCE * dt + 8 * np.finfo(float).eps * float(np.max(np.abs(t)))
    return float(offsets.max()), allowed, int(np.argmax(offsets))


def _repeated(repeated, last, trial_path: Path, next_file: Path, artifact, trial_t0: float):
    """A trial file recorded before: recover a killed step's NEXT.csv, or refuse the duplicate."""
    target = Path(repeated.next_file or next_file)
    if repeated.trial == last.trial and _sha256(target) != repeated.next_sha256:
        text = _next_text(artifact, artifact.t + float(trial_t0), repeated.u_next)
        outcome = LearnOutcome(trial=repeated.trial, error_norm=repeated.error_norm, error_rms=repeated.error_rms,
                               error_max=repeated.error_max, next_file=target, clipped=repeated.clipped,
                               recovered=True)
        return outcome, _stage(target, text)
    raise SpecError(f"this trial was recorded before, as trial {repeated.trial} on {repeated.recorded_utc} (the same "
                    f"file contents); its next input is {repeated.next_file}. Nothing was written",
                    path=str(trial_path))


def _check_order(log, u_ff: np.ndarray, learner, trial_path: Path) -> None:
    """An applied input equal to an older issued one: the trial is out of order."""
    from optilc.machine.learner import same_input

    try:
        learner.check_applied(u_ff)
    except SpecError:
        last = log.last()
        stale = _sha256(Path(last.next_file)) != last.next_sha256
        hint = (f"; {last.next_file} does not hold the last issued input (the step of trial {last.trial} was "
                f"interrupted before it wrote it): run that step again (optilc learn ... --trial "
                f"{last.trial_file}) to write it, then play it" if stale else "")
        for older in reversed(log.trials()[:-1]):
            if same_input(u_ff, older.u_next, learner.tolerance):
                raise SpecError(f"out of order: this trial played the input issued after trial {older.trial}, but "
                                f"trial {log.count() - 1} has been recorded since; play the last NEXT.csv{hint}. "
                                "Nothing was written", path=str(trial_path)) from None
        if stale:
            raise SpecError(f"the trial did not play the input issued last{hint}. Nothing was written",
                            path=str(trial_path)) from None
        raise


def _check_out(next_file: Path, last, applied: np.ndarray, *, force: bool) -> None:
    """NEXT.csv may replace the previous step's output, or the file the trial played (or anything, with --force)."""
    if force or not next_file.exists():
        return
    if next_file.is_dir():
        raise SpecError(f"expected a file name for the next input, got the directory {next_file}", path="--out")
    if last is not None and _sha256(next_file) == last.next_sha256:
        return
    if _holds_input(next_file, applied):  # e.g. the first trial's zeros, written by hand, then played
        return
    raise SpecError(f"{next_file} exists and is neither the input this law issued last nor the one this trial "
                    "applied; not overwritten (use --force, or --out to choose another file)", path="--out")


def _holds_input(path: Path, applied: np.ndarray) -> bool:
    """Whether ``path`` is a feed-forward file (``t``, ``u_ff``..) equal to ``applied``."""
    from optilc.machine.learner import same_input
    from optilc.machine.trial_files import read_trial

    try:
        played = np.asarray(read_trial(path, required=("u_ff",), optional=()).signal("u_ff"))
    except SpecError:
        return False
    return same_input(played, applied)


def _next_text(artifact, t, u_next: np.ndarray) -> str:
    from optilc.machine.trial_files import signals_csv_text

    return signals_csv_text(np.asarray(t, dtype=float), {"u_ff": u_next})


def _clean_staged(target: Path) -> None:
    """Remove staged files of steps whose process was killed (``.NEXT.csv.optilc-<pid>-*.tmp``)."""
    import re

    from optilc.report.output_dir import process_running

    pattern = re.compile(rf"^\.{re.escape(target.name)}\.optilc-(\d+)-.*\.tmp$")
    for entry in target.parent.iterdir():
        match = pattern.match(entry.name)
        if match and not process_running(int(match[1])):
            entry.unlink(missing_ok=True)


def _stage(target: Path, text: str) -> Path:
    """``text`` in a synced temporary file beside ``target`` (moved into place after the commit)."""
    from optilc.machine.trial_files import stage_text

    if not target.parent.is_dir():
        raise SpecError(f"cannot write {target}: its folder does not exist", path="--out")
    _clean_staged(target)
    try:
        return stage_text(target, text)
    except OSError as error:
        raise SpecError(f"cannot write {target}: {error.strerror}", path="--out") from None
