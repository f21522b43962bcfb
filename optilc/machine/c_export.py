"""C code of a learning law's update step, for a controller that learns between trials by itself.

``export_update_c(law, workspace, out_dir)`` writes ``<name>.c`` and ``<name>.h``: CasADi's code
generator [CasADi]_ of the update ``u_next = update(u, e[, u_fb])`` (:mod:`optilc.machine.c_update`
builds it), plus a plain wrapper with flat buffers,

    int <name>(const double *u, const double *e, [const double *u_fb,] double *u_next[, double *theta]);

and a re-entrant twin ``<name>_r(..., casadi_int *iw, double *w)`` for callers that own the
work memory. Buffers are time-major (``u[t*nu + c]``: sample t, channel c), the window and delay
convention is the laws' (:mod:`optilc.laws.base`), and the header documents every argument, the
law, its parameters and the optilc version. ``optilc export LAW_DIR --c OUT/`` calls this on a law
artifact (docs/c_export.md).

References
----------
.. [CasADi] J. A. E. Andersson, J. Gillis, G. Horn, J. B. Rawlings, M. Diehl, "CasADi: a software
   framework for nonlinear optimization and optimal control", Math. Prog. Comp. 11 (2019) 1-36.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from optilc._version import __version__
from optilc.errors import SpecError
from optilc.machine.c_update import Buffer, ExportUnsupported, UpdateFunction, exportable, update_function
from optilc.machine.trial_files import write_text_atomic

__all__ = ["CExport", "ExportUnsupported", "export_law_c", "export_update_c", "exportable"]

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "main".split())


@dataclass(frozen=True)
class CExport:
    """What :func:`export_update_c` wrote.

    Attributes
    ----------
    source, header : Path
        ``<out_dir>/<name>.c`` and ``<out_dir>/<name>.h``.
    function : str
        The wrapper's name (``<name>``); ``<name>_r`` is its re-entrant twin and
        ``<name>_casadi`` CasADi's own entry point.
    buffers : tuple of Buffer
        The wrapper's arguments in order (inputs, then outputs), with their lengths.
    law : str
        The law's name (``p_type``, ``fir``, ...).
    parameters : dict
        The law's parameters (``law.parameters()``).
    samples, delay, window, nu, ny : int
        N, the assumed delay d, the window ``n = N - d`` and the channels.
    iw_size, w_size : int
        Work memory of the re-entrant ``<name>_r``: casadi_int and double elements.
    optilc_version, casadi_version : str
        Versions that wrote the code.
    """

    source: Path
    header: Path
    function: str
    buffers: tuple[Buffer, ...]
    law: str
    parameters: dict
    samples: int
    delay: int
    window: int
    nu: int
    ny: int
    iw_size: int
    w_size: int
    optilc_version: str
    casadi_version: str


def export_update_c(law, workspace, out_dir, *, name: str = "optilc_update",
                    channels: tuple[int, int] | None = None) -> CExport:
    """Write C code of one update step of ``law`` (``<name>.c``, ``<name>.h``) into ``out_dir``.

    Parameters
    ----------
    law : LearningLaw
        A law whose update is a fixed map (:func:`exportable` returns None): p_type,
        previous_feedback, q_filter, fir, lifted, norm_optimal, parameterised without bounds.
    workspace : Workspace
        ``law.init(problem)`` of the design (its gains, matrices and factors are written as
        constants).
    out_dir : str or Path
        Created when missing; each file is written to a temporary file in it, then renamed.
    name : str
        C identifier of the wrapper and stem of the files.
    channels : (nu, ny) or None
        Needed only for previous_feedback, whose workspace does not record them.

    Returns
    -------
    CExport

    Raises
    ------
    ExportUnsupported
        The law cannot be exported; the message says why and what to do instead.
    SpecError
        ``name`` is not a C identifier, or the workspace is not the law's.
    """
    _check_name(name)
    update = update_function(law, workspace, channels=channels, function_name=f"{name}_casadi")
    generated_c, generated_h = _generate(update.function, name)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header = out / f"{name}.h"
    source = out / f"{name}.c"
    write_text_atomic(header, _header_text(update, name, generated_h))
    write_text_atomic(source, _source_text(update, name, generated_c))
    return CExport(source=source, header=header, function=name, buffers=update.buffers, law=update.law,
                   parameters=update.parameters, samples=update.samples, delay=update.delay, window=update.window,
                   nu=update.nu, ny=update.ny, iw_size=_work_size(generated_h, name, "IW"),
                   w_size=_work_size(generated_h, name, "W"), optilc_version=__version__, casadi_version=ca.__version__)


def _check_name(name) -> None:
    if not isinstance(name, str) or not _IDENTIFIER.fullmatch(name) or name in _C_KEYWORDS:
        raise SpecError(f"expected a C identifier (letters, digits and _, not starting with a digit, at most 63 "
                        f"characters, not a C keyword), got {name!r}", path="name")


def _generate(function: ca.Function, name: str) -> tuple[str, str]:
    """CasADi's generated C and header text of ``function``, with internal symbols prefixed ``<name>_``."""
    generator = ca.CodeGenerator(f"{name}.c", {"with_header": True, "verbose": False})
    generator.add(function)
    with tempfile.TemporaryDirectory(prefix="optilc-c-export-") as scratch:
        generator.generate(scratch + os.sep)
        return (Path(scratch, f"{name}.c").read_text(encoding="utf-8"),
                Path(scratch, f"{name}.h").read_text(encoding="utf-8"))


def _work_size(generated_h: str, name: str, kind: str) -> int:
    """``<name>_casadi_SZ_<kind>`` of CasADi's header, at least 1 (as the wrapper allocates it)."""
    found = re.search(rf"#define {name}_casadi_SZ_{kind} (\d+)", generated_h)
    if found is None:
        raise RuntimeError(f"CasADi's generated header has no {name}_casadi_SZ_{kind}: a CasADi version whose "
                           "code generator optilc does not know")
    return max(1, int(found.group(1)))


# -- text of the files ------------------------------------------------------------------------

def _comment_safe(text: str) -> str:
    return text.replace("*/", "* /")


def _signature(update: UpdateFunction, name: str, *, reentrant: bool) -> str:
    arguments = [f"const double *{b.name}" if b.direction == "in" else f"double *{b.name}"
                 for b in update.buffers]
    if reentrant:
        arguments += ["casadi_int *iw", "double *w"]
    return f"int {name}{'_r' if reentrant else ''}({', '.join(arguments)})"


def _buffer_lines(update: UpdateFunction, macro: str) -> list[str]:
    lines = []
    for buffer in update.buffers:
        size = f"{macro}_LEN_{buffer.name.upper()}"
        if buffer.samples is None:
            layout = f"theta[j], j = 0 .. {buffer.channels - 1} (the columns of the basis Psi, in order)"
        elif buffer.channels == 1:
            layout = f"{buffer.name}[t], t = 0 .. {buffer.samples - 1} (sample t at time t*dt)"
        else:
            layout = (f"time-major: {buffer.name}[t*{buffer.channels} + c] is sample t (0 .. {buffer.samples - 1}) "
                      f"of channel c (0 .. {buffer.channels - 1})")
        role = "input, read only" if buffer.direction == "in" else "output, written"
        lines += [f" * {buffer.name} ({role}): {buffer.length} doubles ({size})",
                  f" *     {buffer.meaning}.", f" *     Layout: {layout}."]
    return lines


def _wrapped(first: str, text: str) -> list[str]:
    """Comment lines of at most ~100 characters, continued with an indent."""
    return textwrap.wrap(text, width=100, initial_indent=f" * {first}", subsequent_indent=" *     ",
                         break_on_hyphens=False, break_long_words=False)


def _law_lines(update: UpdateFunction) -> list[str]:
    parameters = json.dumps(update.parameters, default=str, sort_keys=True)
    if len(parameters) > 2000:
        parameters = parameters[:2000] + " ... (truncated; the law artifact holds them all)"
    d, n, N = update.delay, update.window, update.samples
    if update.law == "parameterised":
        tail = "u_next = Psi theta covers all N samples, the last d included (the fit is over all of them)."
    elif d:
        tail = f"the last d = {d} inputs reach no output inside the trial: u_next copies them from u."
    else:
        tail = "with d = 0 every input is learned."
    return [*_wrapped("Law: ", f"{update.law}: {update.formula}."),
            *_wrapped("Parameters: ", parameters),
            *_wrapped("Window: ", f"N = {N} samples, assumed delay d = {d}, window n = N - d = {n}, t = 0 .. {n - 1}: "
                                  f"the update pairs u(0 .. {n - 1}) with e({d} .. {N - 1}), the error d samples "
                                  f"later; {tail}")]


def _header_text(update: UpdateFunction, name: str, generated_h: str) -> str:
    macro = name.upper()
    guard = f"{macro}_H"
    call = ", ".join(b.name for b in update.buffers)
    outputs = ", ".join(f"{b.name}[{macro}_LEN_{b.name.upper()}]" for b in update.buffers if b.direction == "out")
    comment = [
        f" * {name}: one update step of an optilc learning law, u_next = update(u, e{', u_fb' if any(b.name == 'u_fb' for b in update.buffers) else ''}).",
        f" * Written by optilc {__version__} with the code generator of CasADi {ca.__version__}.",
        " * Call it once between trials, after trial k and before trial k+1.",
        " *",
        *_law_lines(update),
        " *",
        " * Arguments (flat arrays of double, C order as listed; the outputs must not overlap the inputs):",
        *_buffer_lines(update, macro),
        " *",
        " * Calling it:",
        f" *     {_signature(update, name, reentrant=False)};",
        f" *         uses static work memory ({macro}_SZ_W doubles): not re-entrant, no allocation.",
        f" *     {_signature(update, name, reentrant=True)};",
        f" *         the same with the caller's work memory: iw of {macro}_SZ_IW (at least 1) casadi_int,",
        f" *         w of {macro}_SZ_W doubles.",
        f" *     {name}_casadi(arg, res, iw, w, 0) is CasADi's own entry point (declared below).",
        " *     All return 0 on success.",
        *_wrapped("Example: ", f"double {outputs}; if ({name}({call}) != 0) {{ report the failure }}"),
        " * Build: cc -O1 -c " + f"{name}.c (link with -lm).",
    ]
    lines = [
        "/*",
        *(_comment_safe(line) for line in comment),
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        generated_h.strip(),
        "",
        f"#define {macro}_SAMPLES {update.samples}",
        f"#define {macro}_DELAY {update.delay}",
        f"#define {macro}_WINDOW {update.window}",
        f"#define {macro}_NU {update.nu}",
        f"#define {macro}_NY {update.ny}",
        *[f"#define {macro}_LEN_{b.name.upper()} {b.length}" for b in update.buffers],
        f"#define {macro}_SZ_IW ({name}_casadi_SZ_IW > 0 ? {name}_casadi_SZ_IW : 1)",
        f"#define {macro}_SZ_W ({name}_casadi_SZ_W > 0 ? {name}_casadi_SZ_W : 1)",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        f"{_signature(update, name, reentrant=False)};",
        f"{_signature(update, name, reentrant=True)};",
        "#ifdef __cplusplus",
        '} /* extern "C" */',
        "#endif",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)


def _source_text(update: UpdateFunction, name: str, generated_c: str) -> str:
    macro = name.upper()
    inputs = [b.name for b in update.buffers if b.direction == "in"]
    outputs = [b.name for b in update.buffers if b.direction == "out"]
    wrapper = [
        "",
        f"/* optilc wrapper of {name}_casadi: flat time-major buffers (see {name}.h). */",
        f'#include "{name}.h"',
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        f"{_signature(update, name, reentrant=True)} {{",
        f"  const casadi_real *arg[{name}_casadi_SZ_ARG];",
        f"  casadi_real *res[{name}_casadi_SZ_RES];",
        *[f"  arg[{i}] = {buffer};" for i, buffer in enumerate(inputs)],
        *[f"  res[{i}] = {buffer};" for i, buffer in enumerate(outputs)],
        f"  return {name}_casadi(arg, res, iw, w, 0);",
        "}",
        "",
        f"{_signature(update, name, reentrant=False)} {{",
        f"  static casadi_int iw[{macro}_SZ_IW];",
        f"  static casadi_real w[{macro}_SZ_W];",
        f"  return {name}_r({', '.join(b.name for b in update.buffers)}, iw, w);",
        "}",
        "#ifdef __cplusplus",
        '} /* extern "C" */',
        "#endif",
        "",
    ]
    banner = (f"/* {name}.c: update step of the optilc law {update.law} (optilc {__version__}, CasADi "
              f"{ca.__version__}); the interface is documented in {name}.h. */\n")
    return banner + generated_c.rstrip() + "\n" + "\n".join(wrapper)


def export_law_c(law_dir, out_dir, *, name: str = "optilc_update") -> CExport:
    """``optilc export LAW_DIR --c OUT/``: C code of the update of a law artifact's law.

    The law and its workspace are the artifact's (:func:`optilc.machine.load_law`, then
    ``law.init`` on the stored design loop), so the C computes the law update ``optilc learn`` runs
    (before the actuator limits, which ``optilc learn`` applies to what it issues and the C does not).

    Raises
    ------
    ExportUnsupported
        The law is not a fixed map (a QP, Newton, a robot law); the message says what to do.
    SpecError
        The folder holds no readable artifact.
    """
    from optilc.machine.artifact import load_law

    artifact = load_law(law_dir)
    kind = artifact.meta.get("kind")
    if artifact.learn_refusal is not None:
        raise ExportUnsupported(f"the {kind} law cannot be exported: {artifact.learn_refusal}", law=kind)
    reason = exportable(artifact.law)
    if reason is not None:
        raise ExportUnsupported(reason, law=kind)
    problem = artifact.problem()
    return export_update_c(artifact.law, artifact.workspace(problem), out_dir, name=name,
                           channels=(problem.nu, problem.ny))
