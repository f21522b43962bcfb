"""Reading a law artifact's files as untrusted input: size caps, no pickles, no unbounded arrays, checked keys.

A law artifact may come from someone else (a colleague's design, a file copied to the machine's
PC), so ``law.json`` and ``law.npz`` are read like a spec's files: regular files only, with a
size cap; ``law.json`` must have the keys and types of the format (:func:`check_meta`), and every
member of ``law.npz`` is a plain ``.npy`` array of numbers whose header is read and checked
*before* its data: its claimed size must fit the member's stored size and the cap, so a small
file cannot make optilc allocate a huge array. Nothing read reaches ``eval``, an import or
``pickle`` (``allow_pickle=False``; the law's classes come from a fixed list,
:mod:`optilc.machine.law_codec`).
"""

from __future__ import annotations

import json
import math
import stat
import zipfile
from pathlib import Path

import numpy as np

from optilc.errors import SpecError

__all__ = ["MAX_JSON_BYTES", "MAX_NPZ_BYTES", "check_meta", "read_json", "read_npz"]

#: Largest law.json read (its spec text and parameters; the arrays are in law.npz).
MAX_JSON_BYTES = 64 * 2 ** 20
#: Largest law.npz, and largest total of its arrays once decompressed.
MAX_NPZ_BYTES = 2 * 2 ** 30
#: The array kinds a law artifact holds: floats, integers, booleans.
_KINDS = "fiub"


def _regular(path: Path, cap: int) -> int:
    try:
        status = path.stat()
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file (expected a law artifact written by optilc design: "
                        "DIR/law/law.json and law.npz)") from None
    except OSError as error:
        raise SpecError(f"{path}: cannot be read ({error.strerror})") from None
    if not stat.S_ISREG(status.st_mode):
        raise SpecError(f"{path}: expected a regular file")
    if status.st_size > cap:
        raise SpecError(f"{path}: larger than {cap // 2 ** 20} MiB; not read")
    return status.st_size


def read_json(path: Path) -> dict:
    """``law.json`` as a dict (at most :data:`MAX_JSON_BYTES`; a malformed or too deep file is refused)."""
    _regular(path, MAX_JSON_BYTES)
    try:
        with open(path, "rb") as handle:
            data = handle.read(MAX_JSON_BYTES + 1)
        if len(data) > MAX_JSON_BYTES:
            raise SpecError(f"{path}: larger than {MAX_JSON_BYTES // 2 ** 20} MiB; not read")
        value = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise SpecError(f"{path}: not a readable law.json ({type(error).__name__} at position "
                        f"{getattr(error, 'pos', '?')})") from None
    except OSError as error:
        raise SpecError(f"{path}: cannot be read ({error.strerror})") from None
    if not isinstance(value, dict):
        raise SpecError(f"{path}: expected a JSON object")
    return value


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of ``law.npz``, each header checked before its data is read (module docstring)."""
    _regular(path, MAX_NPZ_BYTES)
    arrays, total = {}, 0
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if not info.filename.endswith(".npy"):
                    raise SpecError(f"{path}: member {info.filename[:60]!r} is not a .npy array")
                total += info.file_size
                if total > MAX_NPZ_BYTES:
                    raise SpecError(f"{path}: its arrays hold more than {MAX_NPZ_BYTES // 2 ** 20} MiB; not read")
                with archive.open(info) as member:
                    arrays[info.filename[:-4]] = _read_member(member, info, path)
    except SpecError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise SpecError(f"{path}: not a readable law.npz ({type(error).__name__})") from None
    return arrays


def _read_member(member, info: zipfile.ZipInfo, path: Path) -> np.ndarray:
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
    else:
        raise SpecError(f"{path}: {info.filename[:60]}: an .npy format version optilc does not read")
    if dtype.kind not in _KINDS or dtype.hasobject:
        raise SpecError(f"{path}: {info.filename[:60]}: expected an array of numbers, got dtype {dtype.str}")
    size = math.prod(shape) * dtype.itemsize
    if size > info.file_size:
        raise SpecError(f"{path}: {info.filename[:60]}: its header claims {size} bytes, the member holds "
                        f"{info.file_size}")
    data = member.read(size)
    if len(data) != size:
        raise SpecError(f"{path}: {info.filename[:60]}: truncated")
    array = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    return np.array(array)


#: The keys of law.json every version-1 artifact has, and their types.
_REQUIRED = {"format": str, "format_version": int, "kind": str, "learn": dict, "samples": int, "delay": int,
             "window": int, "dt": (int, float), "structure": str, "channels": dict, "trials": dict}
_CHANNELS = {"outputs": int, "learned": int, "output_columns": list, "input_columns": list,
             "feedback_columns": list}


def check_meta(meta: dict, arrays: dict, path: Path) -> None:
    """Refuse a ``law.json`` without the keys and types of the format, or whose arrays do not fit it."""
    for key, kind in _REQUIRED.items():
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise SpecError(f"{path}: {key}: expected {_type_name(kind)}, got {_shown(meta.get(key))}")
    channels = meta["channels"]
    for key, kind in _CHANNELS.items():
        if not isinstance(channels.get(key), kind) or isinstance(channels.get(key), bool):
            raise SpecError(f"{path}: channels.{key}: expected {_type_name(kind)}, got {_shown(channels.get(key))}")
    samples, delay, dt = meta["samples"], meta["delay"], float(meta["dt"])
    if not (samples >= 1 and 0 <= delay < samples and meta["window"] == samples - delay):
        raise SpecError(f"{path}: samples, delay, window: expected 0 <= delay < samples and window = samples - delay, "
                        f"got {samples}, {delay}, {meta['window']}")
    if not (math.isfinite(dt) and dt > 0):
        raise SpecError(f"{path}: dt: expected a positive sample time, got {dt!r}")
    outputs, learned = channels["outputs"], channels["learned"]
    if not (outputs >= 1 and learned >= 1 and len(channels["output_columns"]) == outputs
            and len(channels["input_columns"]) == learned):
        raise SpecError(f"{path}: channels: the column names do not match outputs = {outputs}, learned = {learned}")
    for name, shape in (("reference", (samples, outputs)), ("trials.u_ff", (None, samples, learned))):
        array = arrays.get(name)
        if array is None or array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
            raise SpecError(f"{path.parent / 'law.npz'}: {name}: expected shape "
                            f"{tuple('K' if s is None else s for s in shape)}, got "
                            f"{None if array is None else array.shape}")


def _type_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join({"str": "a string", "int": "an integer", "float": "a number", "dict": "an object",
                        "list": "a list"}[k.__name__] for k in kinds)


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
