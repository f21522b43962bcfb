"""The law artifact ``DIR/law/``: the designed law in files, and loading it back.

``optilc design`` writes, beside the report, (format in docs/machine.md)

- ``law.json``: format name and version, optilc's version, the spec's name and SHA-256, the law's
  kind and parameters, the trial (samples, delay, window, dt), the channels and their CSV column
  names, the structure, the Q-filter as second-order sections with how it
  is applied, whether ``optilc learn`` can run the law (and why not), the law's constructor
  fields (:mod:`optilc.machine.law_codec`), the design loop (:mod:`optilc.machine.design_model`)
  and the spec's text;
- ``law.npz``: the arrays those refer to (gains, taps, lifted matrices, the basis matrix Psi, the
  model matrices), the reference, every simulated trial on the design model (``trials.u_ff``,
  ``trials.y``, ``trials.u_fb``, ``trials.e_measured``: (trials+1, N, channels); ``trials.theta``,
  (trials+1, p), for a parameterised law) and the Q-filter's sections;
- ``u_ff.csv``: the feed-forward of the last simulated trial (``t``, then one column per
  channel), to play on the machine as a first trial.

:func:`load_law` rebuilds the law and the design loop with the classes the design used, and
:meth:`LawArtifact.workspace` calls ``law.init`` on them, so the loaded law's ``update`` is the
simulation's update (one implementation).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from optilc._version import __version__
from optilc.errors import SpecError
from optilc.machine.trial_files import column_names, signals_csv_text

__all__ = ["FORMAT", "FORMAT_VERSION", "LawArtifact", "assumed_delay", "law_files", "load_law", "npz_bytes"]

FORMAT = "optilc-law"
FORMAT_VERSION = 1
#: The folder of a design's output directory that holds the artifact.
LAW_FOLDER = "law"

_Q_APPLIED = ("zero phase: the causal Butterworth filter run backward over the window, then forward, "
              "each pass from zero initial conditions (lifted T T'); the sections are "
              "scipy.signal.butter(order, cutoff, output='sos')")


def _learn_support(law) -> str | None:
    """Why ``optilc learn`` cannot run this law from an artifact, or None when it can."""
    name = type(law).__name__
    if name == "NewtonIlc":
        return ("Newton ILC simulates the non-linear design model in every update (its trial Jacobian); the "
                "artifact stores the linear design model only, so it cannot run the update")
    if name in ("PdIlc", "Ailc", "AilcBaseline"):
        return (f"the {law.name} law has in-trial dynamics: it runs inside the controller's sample loop, not "
                "between trials; the artifact holds its learned feed-forward (u_ff.csv) only")
    if getattr(law, "probes", 0):
        return ("model-free gradient ILC measures G'e with a probe experiment between trials, and optilc learn does "
                "not schedule probe experiments yet (one NEXT.csv per trial); the artifact holds its learned "
                "feed-forward (u_ff.csv) only")
    return None


def assumed_delay(law, problem) -> int:
    """The delay ``d`` the law assumes: its own, its target's (parameterised), else the relative degree."""
    for candidate in (law, getattr(law, "target", None)):
        delay = getattr(candidate, "delay", None)
        if delay is not None:
            return int(delay)
    try:
        return int(problem.relative_degree)
    except SpecError:  # no linear model (a robot arm): no window shift
        return 0


def law_files(design, history) -> dict[str, str | bytes]:
    """The files of ``DIR/law/`` for a design and its trials on the design model.

    Parameters
    ----------
    design : optilc.design.Design
        The built design (spec, loop, law, task).
    history : History
        The trials on the design model (their feed-forward inputs go into the artifact).
    Returns
    -------
    dict of str to str or bytes
        ``{"law/law.json": text, "law/law.npz": bytes, "law/u_ff.csv": text}``, for
        :func:`optilc.report.write`'s ``extra``.
    """
    from optilc.machine.design_model import encode_loop
    from optilc.machine.law_codec import encode_law
    from optilc.report.model import plain

    law, loop, spec = design.law, design.loop, design.spec
    u_ff = history.u_ff
    samples, channels = u_ff.shape[1], u_ff.shape[2]
    arrays: dict[str, np.ndarray] = {"reference": np.asarray(design.reference, dtype=float),
                                     "trials.u_ff": u_ff, "trials.y": history.y, "trials.u_fb": history.u_fb,
                                     "trials.e_measured": history.stack("e_measured"),
                                     "trials.error_norm": history.error_norm}
    delay = assumed_delay(law, design.problem())
    theta = [None if params is None else params.get("theta") for params in history.params]
    if theta and all(value is not None for value in theta):  # a parameterised law: theta of every trial
        arrays["trials.theta"] = np.asarray(theta, dtype=float)
    reason = _learn_support(law)
    tree = model = None
    if reason is None:
        try:
            tree, law_arrays = encode_law(law)
            model, model_arrays = encode_loop(loop)
        except SpecError as error:
            reason = str(error)
        else:
            arrays.update(law_arrays)
            arrays.update(model_arrays)
    q_filter = _q_filter(law, arrays)
    output_columns = column_names("y", loop.ny)
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "optilc_version": __version__,
        "spec_name": spec.name, "spec_sha256": spec.sha256, "spec_path": spec.source_path,
        "kind": law.name, "parameters": plain(law.parameters()),
        "learn": {"supported": reason is None, "reason": reason},
        "samples": samples, "delay": delay, "window": samples - delay, "dt": float(loop.dt),
        "structure": loop.structure,
        "channels": {"outputs": loop.ny, "learned": channels, "output_columns": output_columns,
                     "input_columns": column_names("u_ff", channels),
                     "feedback_columns": column_names("u_fb", loop.nu),
                     "learned_signal": ("set-point correction rho (pre-filter structure: s = Q r + rho)"
                                        if loop.structure == "prefilter" else "feed-forward input u_ff")},
        "units": None if spec.units is None else {"time": spec.units.time, "outputs": spec.units.outputs,
                                                  "inputs": spec.units.inputs},
        "q_filter": q_filter,
        "reference": {"array": "reference", "shape": list(arrays["reference"].shape)},
        "trials": {"count": int(u_ff.shape[0]), "model": "design model", "u_ff": {"array": "trials.u_ff"},
                   "y": {"array": "trials.y"}, "u_fb": {"array": "trials.u_fb"},
                   "e_measured": {"array": "trials.e_measured"},
                   "theta": {"array": "trials.theta"} if "trials.theta" in arrays else None,
                   "error_norm": [float(x) for x in history.error_norm]},
        "law": tree, "design_model": model, "spec_text": spec.source_text,
    }
    t = loop.dt * np.arange(samples)
    return {f"{LAW_FOLDER}/law.json": json.dumps(meta, indent=1, allow_nan=False) + "\n",
            f"{LAW_FOLDER}/law.npz": npz_bytes(arrays),
            f"{LAW_FOLDER}/u_ff.csv": signals_csv_text(t, {"u_ff": u_ff[-1]})}


def _q_filter(law, arrays: dict) -> dict | None:
    """The zero-phase Q-filter of a law (q_filter, fir, a parameterised target) as its sections."""
    q = getattr(law, "q", None) or getattr(getattr(law, "target", None), "q", None)
    if q is None:
        return None
    from scipy.signal import butter

    arrays["q_filter.sos"] = np.asarray(butter(q.order, q.cutoff, output="sos"))
    arrays["q_filter.b"], arrays["q_filter.a"] = (np.asarray(c) for c in q.coefficients)
    return {"kind": "butterworth", "cutoff_nyquist": q.cutoff, "order": q.order, "applied": _Q_APPLIED,
            "sos": {"array": "q_filter.sos"}, "b": {"array": "q_filter.b"}, "a": {"array": "q_filter.a"}}


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """``law.npz`` as bytes, byte-identical for identical arrays (fixed zip timestamps, sorted names).

    ``numpy.savez`` stamps every member with the current time; this writes the same ``.npy``
    members (readable by ``numpy.load``) with the zip epoch, so two designs of one spec give one file.
    """
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.array(arrays[name], order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, member.getvalue())
    return buffer.getvalue()


@dataclass(frozen=True, eq=False)
class LawArtifact:
    """A law artifact read back from ``DIR/law/``.

    Attributes
    ----------
    folder : Path
        The artifact's folder.
    meta : dict
        ``law.json``.
    arrays : dict of str to ndarray
        ``law.npz``.
    """

    folder: Path
    meta: dict
    arrays: dict

    @property
    def samples(self) -> int:
        return int(self.meta["samples"])

    @property
    def dt(self) -> float:
        return float(self.meta["dt"])

    @property
    def t(self) -> np.ndarray:
        """(N,) sample times ``k * dt``, s."""
        return self.dt * np.arange(self.samples)

    @property
    def reference(self) -> np.ndarray:
        """(N, ny) the task's reference."""
        return np.asarray(self.arrays["reference"], dtype=float)

    @property
    def learn_refusal(self) -> str | None:
        """Why ``optilc learn`` cannot run this law, or None."""
        learn = self.meta.get("learn") or {}
        return None if learn.get("supported") else str(learn.get("reason") or "the artifact does not say why")

    @property
    def law_sha256(self) -> str:
        """SHA-256 of ``law.json`` as it is on disk (the trial log is tied to it)."""
        import hashlib

        return hashlib.sha256((self.folder / "law.json").read_bytes()).hexdigest()

    @cached_property
    def law(self):
        """The law, rebuilt by its own class from the stored fields."""
        from optilc.machine.law_codec import decode_law

        self._require_learnable()
        return self._decoded("law", lambda: decode_law(self.meta["law"], self.arrays))

    @cached_property
    def loop(self):
        """The design loop (:class:`~optilc.simulation.loop.TwoDofLoop`) from the stored matrices."""
        from optilc.machine.design_model import decode_loop

        self._require_learnable()
        return self._decoded("design_model", lambda: decode_loop(self.meta["design_model"], self.arrays))

    def _decoded(self, key: str, decode):
        """Run a decoder; what a malformed file makes it raise becomes a SpecError naming the key."""
        if not isinstance(self.meta.get(key), dict):
            raise SpecError(f"{self.folder / 'law.json'}: {key}: expected an object, got {type(self.meta.get(key)).__name__}")
        try:
            return decode()
        except SpecError:
            raise
        except (ValueError, TypeError, KeyError, IndexError, AttributeError, RecursionError, MemoryError) as error:
            raise SpecError(f"{self.folder / 'law.json'}: {key}: not a valid stored {key.replace('_', ' ')} "
                            f"({type(error).__name__}: {str(error)[:120]})") from None

    def problem(self):
        """The :class:`~optilc.simulation.problem.LearningProblem` the law is initialised on."""
        from optilc.simulation.problem import LearningProblem

        return LearningProblem(loop=self.loop, samples=self.samples, reference=self.reference)

    def workspace(self, problem=None):
        """``law.init(problem)``: what the law precomputes, as in the design's simulation."""
        return self._decoded("law", lambda: self.law.init(self.problem() if problem is None else problem))

    def simulated_u_ff(self) -> np.ndarray:
        """(trials+1, N, channels) the feed-forward of every simulated trial on the design model."""
        return np.asarray(self.arrays["trials.u_ff"], dtype=float)

    def _require_learnable(self) -> None:
        if self.learn_refusal is not None:
            raise SpecError(f"{self.folder}: optilc learn cannot run this {self.meta.get('kind')} law: "
                            f"{self.learn_refusal}")


def load_law(folder: str | Path) -> LawArtifact:
    """Read a law artifact (``DIR/law/``, or ``DIR`` holding ``law/``), as untrusted input.

    Raises
    ------
    SpecError
        The folder holds no artifact, a file is not a regular file or too large, ``law.json`` is
        not this format, was written by a newer format version or lacks the format's keys, or
        ``law.npz`` is unreadable or holds something that is not an array of numbers
        (:mod:`optilc.machine.artifact_files`).
    """
    from optilc.machine.artifact_files import check_meta, read_json, read_npz

    folder = Path(folder)
    if not (folder / "law.json").exists() and (folder / LAW_FOLDER / "law.json").exists():
        folder = folder / LAW_FOLDER
    meta = read_json(folder / "law.json")
    if meta.get("format") != FORMAT:
        raise SpecError(f"{folder / 'law.json'}: expected a law artifact (format {FORMAT!r}), got "
                        f"{str(meta.get('format'))[:40]!r}")
    version = meta.get("format_version")
    if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise SpecError(f"{folder / 'law.json'}: expected format version 1 to {FORMAT_VERSION}, got {version!r} "
                        "(written by a newer optilc? install that version)")
    arrays = read_npz(folder / "law.npz")
    check_meta(meta, arrays, folder / "law.json")
    return LawArtifact(folder=folder, meta=meta, arrays=arrays)
