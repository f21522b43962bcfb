"""Trial functions compiled to native code: CasADi C code generation, the system C compiler, a disk cache.

A whole-trial CasADi Function (a ``mapaccum`` of one sample over N samples) runs on CasADi's
virtual machine at roughly 6 ns per instruction of the sample; compiled to native code it runs
6-16x faster (the 3-link arm of ``designs/robot_ailc_3dof.yaml``, 16,001 samples: 0.27-0.44 s
-> 0.04 s; bit-identical outputs, since ``-O1`` without ``-ffast-math`` keeps IEEE arithmetic in
the order CasADi writes it). :func:`native_function` does this:

1. generate the function's C source (``casadi.CodeGenerator``, a few ms);
2. key it by SHA-256 of the source, the CasADi version, the platform, the compiler's path and
   ``--version`` line and the flags (:data:`FLAGS`), so a second design or a second process reuses the
   library instead of paying the compile (0.4-1.5 s per trial function here);
3. look in the cache directory (``$OPTILC_CACHE_DIR``, else ``$XDG_CACHE_HOME/optilc``, else
   ``~/.cache/optilc``) for ``<key>.json``, which names the library ``<key>-<sha256 of the
   library>.so`` and its checksum; a library whose bytes do not match, or that does not load, is
   compiled again;
4. else compile into a temporary directory inside the cache and move the library, then the
   ``.json``, into place with ``os.replace``: two processes compiling at once each write a whole
   file, and no reader ever loads a half-written one;
5. load it with ``casadi.external``.

When there is no compiler (:data:`COMPILER`, or ``$CC``), or generation, compilation or loading
fails, the function runs on the virtual machine and one line says why (a ``RuntimeWarning``,
which the CLI prints as ``optilc: warning: ...``). ``OPTILC_NATIVE=0`` turns compilation off.

Short trials stay on the virtual machine without a word: a compile costs 0.4-1.5 s (3.4 s for
a 300-sample loop holding a large constant matrix), which a trial pays back only when the VM
would take a fair fraction of that, so a function is compiled only when ``work`` (instructions of
one sample x samples) reaches :data:`NATIVE_MIN_WORK` (1e7, about 60-160 ms of VM per call).
Measured here (compile, VM, native per call; the loop step is common-subexpression
eliminated, ``ca.cse``): the 3-link arm, 2.1e3 x 16,001 = 3.4e7: 0.7-0.8 s, 0.3-0.6 s,
40-90 ms (compiled); the 1-link arm of ``designs/stribeck_1dof_pdilc.yaml``, 380 x 5,001 =
1.9e6: ~0.45 s, ~30 ms, 8 ms (VM: ~35 trials a design save ~0.8 s, less than twice the compile,
and the test suite builds many such loops once each); ``designs/fir_long_trial.yaml``, 43 x
2,000: 0.36 s, 4.5 ms, 0.8 ms (VM). The textbook linear loops (tens of instructions x tens
to hundreds of samples) never reach it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import shutil
import stat
import subprocess
import sysconfig
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

__all__ = ["COMPILER", "FLAGS", "NATIVE_MIN_WORK", "Compilation", "cache_dir", "call_samples", "native_function",
           "trial_work", "virtual_machine"]

#: The C compiler (``$CC`` overrides it); ``cc`` is gcc or clang on every Unix here.
COMPILER = "cc"
#: Compiler flags: -O1 is as fast as -O3 on these functions (measured) and compiles faster.
FLAGS = ("-O1", "-fPIC", "-shared")
#: Compile when instructions of one sample x samples reaches this (~60-160 ms per call on the VM).
NATIVE_MIN_WORK = 10_000_000
#: Seconds a compile may take before it is given up (the VM runs instead).
COMPILE_TIMEOUT = 600

_UNSUPPORTED = re.compile(r"#error (Code generation not supported[^\n]*)")

# Libraries loaded in this process, by key: a second loop with the same trial loads nothing.
_loaded: dict = {}


@dataclass(frozen=True)
class Compilation:
    """How a trial function runs: native code (compiled now or loaded from the cache) or the CasADi VM.

    Attributes
    ----------
    native : bool
        True when the function runs as native code.
    origin : str
        ``"compiled"`` (compiled in this call), ``"cache"`` (loaded from the disk or this
        process's cache), or ``"virtual machine"``.
    reason : str
        Why the virtual machine runs (empty for native code).
    compiler : str
        Compiler and flags, e.g. ``"cc -O1"`` (empty on the virtual machine).
    seconds : float
        Time to generate and compile, or to load from the cache, s (a duration: never put it in
        summary.json).
    path : str
        The library's path (empty on the virtual machine; not for summary.json either).
    """

    native: bool
    origin: str
    reason: str = ""
    compiler: str = ""
    seconds: float = 0.0
    path: str = ""

    @property
    def text(self) -> str:
        """What ran, the same on every run on one machine (compiled now and cached read alike)."""
        if self.native:
            return f"native code (CasADi C code generation, {self.compiler}, cached on disk)"
        return f"CasADi virtual machine ({self.reason})"

    @property
    def summary_text(self) -> str:
        """What ran, for summary.json: :attr:`text` without the fallback's reason (it may name local paths)."""
        return self.text if self.native else "CasADi virtual machine"


def virtual_machine(reason: str) -> Compilation:
    """The :class:`Compilation` of a function left on the virtual machine for ``reason``."""
    return Compilation(native=False, origin="virtual machine", reason=reason)


def trial_work(step, samples: int) -> int:
    """Instructions of one sample ``step`` (a CasADi Function) times ``samples``: what a trial costs the VM."""
    return int(step.n_instructions()) * int(samples)


def call_samples(function, *arguments):
    """Call ``function`` on numpy arrays without converting them to CasADi matrices (its buffer interface).

    A (rows, N) input or output of a trial function is dense and column-major in CasADi: in
    numpy that is an (N, rows) C-contiguous array, one row per sample, which is how the loop
    stacks its signals. Converting 16,001 x 21 values to a ``DM`` and the outputs back costs
    ~100 ms here, more than the native trial itself (35-45 ms); ``Function.buffer`` reads and
    writes the numpy memory directly. The values are the same as a plain call's, bit for bit.

    Parameters
    ----------
    function : casadi.Function
        With dense inputs and outputs (else it is called the plain way).
    *arguments : ndarray
        Input i as an (N, rows) array (a vector as (rows,)): the transpose of CasADi's shape.

    Returns
    -------
    list of ndarray
        Output i as an (N, rows) array (the transpose of CasADi's (rows, N)).
    """
    import numpy as np

    if len(arguments) != function.n_in():
        raise ValueError(f"{function.name()}: expected {function.n_in()} inputs, got {len(arguments)}")
    inputs = [np.ascontiguousarray(a, dtype=float) for a in arguments]
    for i, a in enumerate(inputs):
        if a.size != function.nnz_in(i):
            raise ValueError(f"{function.name()}: input {i} expects {function.size_in(i)} values, got shape {a.shape}")
    dense = all(function.sparsity_in(i).is_dense() for i in range(function.n_in())) and \
        all(function.sparsity_out(i).is_dense() for i in range(function.n_out()))
    if not dense:
        outputs = function(*[a.reshape(function.size_in(i)[::-1]).T for i, a in enumerate(inputs)])
        outputs = outputs if isinstance(outputs, (list, tuple)) else [outputs]
        return [np.asarray(o, dtype=float).T.copy() for o in outputs]
    results = [np.empty(function.size_out(i)[::-1]) for i in range(function.n_out())]
    buffer, evaluate = function.buffer()
    for i, a in enumerate(inputs):
        buffer.set_arg(i, memoryview(a))
    for i, r in enumerate(results):
        buffer.set_res(i, memoryview(r))
    evaluate()
    return results


def cache_dir() -> Path:
    """The cache directory: ``$OPTILC_CACHE_DIR``, else ``$XDG_CACHE_HOME/optilc``, else ``~/.cache/optilc``."""
    explicit = os.environ.get("OPTILC_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "optilc"


def native_function(function, *, work: int | None = None, cache: Path | str | None = None):
    """``function`` as native code when that pays and a C compiler works, else itself on the VM.

    Parameters
    ----------
    function : casadi.Function
        An SX or MX Function CasADi can generate C for (an integrator plugin such as CVODES
        cannot: it stays on the VM, with the reason).
    work : int, optional
        Instructions x samples (:func:`trial_work`); below :data:`NATIVE_MIN_WORK` the function
        stays on the VM silently. None compiles whatever the size.
    cache : path, optional
        Cache directory (default :func:`cache_dir`).

    Returns
    -------
    (casadi.Function, Compilation)
        The function to call (same inputs and outputs, values equal to the VM's) and how it runs.
    """
    if os.environ.get("OPTILC_NATIVE", "1").strip().lower() in ("0", "false", "no", "off"):
        return function, virtual_machine("native code turned off by OPTILC_NATIVE=0")
    if work is not None and work < NATIVE_MIN_WORK:
        return function, virtual_machine(f"a short trial: {work:.3g} instruction-samples, below the "
                                         f"{NATIVE_MIN_WORK:.0e} that pay for a compile")
    try:
        return _native(function, Path(cache) if cache is not None else cache_dir())
    except _Fallback as reason:
        text = str(reason)
        warnings.warn(f"the trial function runs on the CasADi virtual machine (about 10x slower): {text}",
                      RuntimeWarning, stacklevel=2)
        return function, virtual_machine(text)


class _Fallback(Exception):
    """Why native code is not available (the message is the reason in the report)."""


def _native(function, directory: Path):
    import time

    import casadi as ca

    started = time.perf_counter()
    name = function.name()
    compiler = os.environ.get("CC") or COMPILER
    executable = shutil.which(compiler)
    if executable is None:
        raise _Fallback(f"no C compiler: {compiler!r} is not on PATH (install gcc, or set CC)")
    try:
        source = _source(function)
    except RuntimeError as error:
        raise _Fallback(f"CasADi cannot generate C code for {name}: {_first_line(error)}") from None
    except OSError as error:  # no writable temporary directory
        raise _Fallback(f"the C code of {name} cannot be written to a temporary directory: "
                        f"{error.strerror or _first_line(error)}") from None
    unsupported = _UNSUPPORTED.search(source)
    if unsupported:  # CasADi writes the source anyway (an integrator plugin, ...) with an #error in it
        raise _Fallback(f"CasADi cannot generate C code for {name}: {unsupported.group(1)}")
    described = " ".join([Path(compiler).name, FLAGS[0]])
    key = hashlib.sha256("\n".join([ca.__version__, sysconfig.get_platform(), os.path.realpath(executable),
                                    _compiler_version(executable),
                                    " ".join(FLAGS), name, source]).encode()).hexdigest()
    if key in _loaded:
        loaded, path = _loaded[key]
        return loaded, Compilation(native=True, origin="cache", compiler=described,
                                   seconds=time.perf_counter() - started, path=path)
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as error:
        raise _Fallback(f"the cache directory {directory} cannot be made: {error.strerror}") from None
    if not _private(directory):
        raise _Fallback(f"the cache directory {directory} is not private (a symbolic link, another user's, or "
                        "writable by group or others): a library in it could have been written by someone else, "
                        "so none is loaded from it (set OPTILC_CACHE_DIR to a folder of your own)")
    origin, path = "cache", _cached_library(directory, key)
    if path is None:
        try:
            origin, path = "compiled", _compile(source, name, executable, directory, key)
        except OSError as error:  # a read-only or full cache directory
            raise _Fallback(f"the cache directory {directory} cannot be written: "
                            f"{error.strerror or _first_line(error)}") from None
    try:
        loaded = ca.external(name, str(path))
    except RuntimeError as error:
        if origin != "cache":
            raise _Fallback(f"the compiled library {path.name} does not load: {_first_line(error)}") from None
        try:  # a cached library that does not load (another machine's, a damaged one): compiled again, once
            origin, path = "compiled", _compile(source, name, executable, directory, key)
            loaded = ca.external(name, str(path))
        except (OSError, RuntimeError) as again:
            raise _Fallback(f"the compiled library {path.name} does not load: {_first_line(again)}") from None
    _loaded[key] = (loaded, str(path))
    return loaded, Compilation(native=True, origin=origin, compiler=described,
                               seconds=time.perf_counter() - started, path=str(path))


def _source(function) -> str:
    """The C source of ``function`` (deterministic for the same expression)."""
    import casadi as ca

    with tempfile.TemporaryDirectory(prefix="optilc-codegen-") as folder:
        generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
        generator.add(function)
        generator.generate(folder + os.sep)
        return (Path(folder) / f"{function.name()}.c").read_text()


@functools.lru_cache(maxsize=8)
def _compiler_version(executable: str) -> str:
    """The compiler's first ``--version`` line (part of the cache key: another compiler, another library)."""
    try:
        done = subprocess.run([executable, "--version"], capture_output=True, text=True, timeout=60, check=False)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (done.stdout or done.stderr).splitlines()[0] if (done.stdout or done.stderr) else "unknown"


def _private(path: Path) -> bool:
    """``path`` is this user's own, not a symbolic link, and not writable by group or others (``lstat``).

    A library is code that runs when it is loaded: one found where another user could write it
    (a shared or world-writable cache folder) is never loaded, and its checksum record, kept
    beside it, would not tell.
    """
    try:
        status = os.lstat(path)
    except OSError:
        return False
    if stat.S_ISLNK(status.st_mode) or status.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return False
    return not hasattr(os, "getuid") or status.st_uid == os.getuid()


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cached_library(directory: Path, key: str) -> Path | None:
    """The cached library of ``key`` when its record is whole and its bytes match the checksum; else None."""
    try:
        record = json.loads((directory / f"{key}.json").read_text())
        path = directory / record["library"]
        if Path(record["library"]).name != record["library"] or not _private(path) \
                or not _private(directory / f"{key}.json") or _digest(path) != record["sha256"]:
            return None
        return path
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _compile(source: str, name: str, executable: str, directory: Path, key: str) -> Path:
    """Compile ``source`` into ``directory`` atomically: temporary files, then ``os.replace`` (library first)."""
    with tempfile.TemporaryDirectory(prefix=f".{key[:12]}-", dir=directory) as folder:
        work = Path(folder)
        (work / f"{name}.c").write_text(source)
        command = [executable, *FLAGS, f"{name}.c", "-o", "trial.so", "-lm"]
        try:
            done = subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=COMPILE_TIMEOUT,
                                  check=False)
        except (OSError, subprocess.SubprocessError) as error:
            raise _Fallback(f"the C compiler {executable} did not run: {_first_line(error)}") from None
        if done.returncode != 0 or not (work / "trial.so").is_file():
            raise _Fallback(f"the C compiler {executable} failed (exit {done.returncode}): "
                            f"{_first_line(done.stderr) or 'no message'}")
        digest = _digest(work / "trial.so")
        library = directory / f"{key}-{digest[:16]}.so"
        os.replace(work / "trial.so", library)
        record = work / "record.json"
        record.write_text(json.dumps({"library": library.name, "sha256": digest, "function": name}))
        os.replace(record, directory / f"{key}.json")
    return library


def _first_line(error) -> str:
    text = str(error).strip()
    return text.splitlines()[0][:300] if text else ""
