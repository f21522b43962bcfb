"""C export of learning-law updates (optilc.machine.c_export): the generated C equals ``law.update``.

Each exportable law is initialised on a real LearningProblem, exported, compiled with the system
C compiler (``cc -O1 -shared -fPIC``) and called through ctypes on several simulated trials; the
C output and the CasADi Function evaluated in Python are both compared with ``law.update`` (so a
failure says which side is wrong), to ``1e-12`` times the size of the signals. Without a C
compiler the compiled checks are skipped, except under CI (``CI=true``), where they fail.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from optilc._version import __version__
from optilc.errors import SpecError
from optilc.laws import (
    Ailc,
    ConstrainedNormOptimal,
    FirLaw,
    LiftedMatrix,
    NewtonIlc,
    NormOptimal,
    PdIlc,
    PreviousFeedback,
    PType,
    QFilter,
    ZeroPhaseLowPass,
)
from optilc.laws.base import Workspace
from optilc.laws.fit_bounds import FitBounds
from optilc.laws.parameterised import Parameterised
from optilc.machine.c_export import CExport, ExportUnsupported, export_update_c, exportable
from optilc.machine.c_update import update_function
from optilc.models.basis import BasisContext, Constant, Exponential, PowerExponential
from optilc.models.linear import from_state_space
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.problem import LearningProblem

N = 60
TRIALS = 3
#: Agreement asked of the C and the CasADi Function with law.update, times the signals' size.
RELATIVE = 1e-12
COMPILER = shutil.which("cc") or shutil.which("gcc")
DOC = Path(__file__).resolve().parents[1] / "docs" / "c_export.md"


def _basis_context():
    t = 1.5 * np.arange(N)
    return BasisContext(t=t, dt=1.5, reference=1 - np.exp(-0.3 * t), variables={})


def _mimo_loop():
    """2x2 discrete plant (dt = 0.1 s), relative degree 1 (C B invertible), no feedback."""
    plant = from_state_space([[0.8, 0.1], [0.0, 0.7]], [[1.0, 0.0], [0.2, 1.0]], np.eye(2), None, dt=0.1,
                             continuous=False, name="mimo")
    return TwoDofLoop(plant=plant)


#: id -> (law factory, loop: "siso" = Example 5.1 with its feedback, "mimo", channels passed or None)
CASES = {
    "p_type_siso": (lambda: PType(eta=9.2), "siso", None),
    "p_type_mimo_matrix": (lambda: PType(eta=np.array([[0.6, -0.1], [0.05, 0.5]])), "mimo", None),
    "p_type_mimo_scalar": (lambda: PType(eta=0.4, delay=2), "mimo", None),
    "previous_feedback": (lambda: PreviousFeedback(gain=0.8), "siso", (1, 1)),
    "previous_feedback_shift_3": (lambda: PreviousFeedback(gain=1.0, shift=3), "siso", (1, 1)),
    "q_filter_pd": (lambda: QFilter(q=ZeroPhaseLowPass(cutoff=0.3, order=2), gp=6.0, gd=2.0), "siso", None),
    "q_filter_mimo": (lambda: QFilter(q=ZeroPhaseLowPass(cutoff=0.4, order=3), gp=np.diag([0.5, 0.4]), gd=0.1),
                      "mimo", None),
    "fir_taps_before": (lambda: FirLaw(taps=np.array([0.5, 2.0, 4.0, 1.0, -0.5]), taps_before=2), "siso", None),
    "fir_q": (lambda: FirLaw(taps=np.array([1.0, 3.0, 0.7]), taps_before=1, q=ZeroPhaseLowPass(cutoff=0.25)),
              "siso", None),
    "lifted": (lambda: LiftedMatrix(A=0.1 * np.random.default_rng(5).standard_normal((N - 1, N - 1))),
               "siso", None),
    "norm_optimal_r": (lambda: NormOptimal(qe=1.0, s=0.1, r=0.05), "siso", None),
    "norm_optimal_mimo": (lambda: NormOptimal(qe=2.0, s=0.5, r=0.0), "mimo", None),
    "parameterised": (lambda: Parameterised(target=PType(eta=9.2, delay=1), context=_basis_context(),
                                            regressors=(Exponential(0.3), Constant(), PowerExponential(1, 0.6))),
                      "siso", None),
    "parameterised_ridge": (lambda: Parameterised(target=PType(eta=5.0, delay=1), context=_basis_context(),
                                                  regressors=(Exponential(0.3), Constant()), regularisation=1e-2),
                            "siso", None),
}


@pytest.fixture(scope="module")
def loops(example_loop):
    return {"siso": example_loop, "mimo": _mimo_loop()}


@pytest.fixture(scope="module")
def c_compiler() -> str:
    """The system C compiler; skips without one, fails instead under ``CI=true`` (.ci/run installs gcc)."""
    if COMPILER is None:
        reason = "no C compiler (cc or gcc) on PATH (Debian: apt-get install gcc; .ci/run installs it)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but the C export cannot be compiled: {reason}")
        pytest.skip(reason)
    return COMPILER


def _setup(case: str, loops):
    factory, kind, channels = CASES[case]
    loop = loops[kind]
    law = factory()
    problem = LearningProblem(loop=loop, samples=N)
    return law, law.init(problem), loop, channels


def _trials(loop, seed: int):
    """Simulated trials: random u_ff and reference, the record's measured error and feedback input."""
    rng = np.random.default_rng(seed)
    for _ in range(TRIALS):
        u = rng.standard_normal((N, loop.learned_channels))
        record = loop.simulate(u, rng.standard_normal((N, loop.ny)))
        yield u, record


def _tolerance(expected, u, e) -> float:
    return RELATIVE * max(np.abs(expected).max(), np.abs(u).max(), np.abs(e).max())


def _compile(export: CExport, compiler: str) -> ctypes.CDLL:
    library = export.source.parent / f"lib{export.function}.so"
    subprocess.run([compiler, "-O1", "-Wall", "-Werror", "-shared", "-fPIC", "-o", str(library), str(export.source),
                    "-lm"], check=True, capture_output=True, text=True)
    return ctypes.CDLL(str(library))


def _call_c(library: ctypes.CDLL, export: CExport, signals: dict, *, reentrant: bool = False) -> dict:
    """Call the wrapper with flat time-major buffers; returns the outputs by name."""
    pointer = ctypes.POINTER(ctypes.c_double)
    outputs = {b.name: np.full(b.length, np.nan) for b in export.buffers if b.direction == "out"}
    keep, arguments = [], []
    for buffer in export.buffers:
        if buffer.direction == "in":
            flat = np.ascontiguousarray(signals[buffer.name], dtype=float).reshape(-1)  # row-major: x[t*c + ch]
            assert flat.size == buffer.length
            keep.append(flat)
        else:
            flat = outputs[buffer.name]
        arguments.append(flat.ctypes.data_as(pointer))
    function = getattr(library, export.function + ("_r" if reentrant else ""))
    if reentrant:
        iw, w = np.zeros(export.iw_size, dtype=np.int64), np.zeros(export.w_size)
        arguments += [iw.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), w.ctypes.data_as(pointer)]
    assert function(*arguments) == 0
    return outputs


@pytest.mark.parametrize("case", sorted(CASES))
def test_casadi_function_equals_the_python_update(case, loops):
    law, workspace, loop, channels = _setup(case, loops)
    update = update_function(law, workspace, channels=channels)
    for u, record in _trials(loop, seed=1):
        expected = law.update(workspace, u, record.e_measured, trial=record)
        got = update(u, record.e_measured, record.u_fb)
        np.testing.assert_allclose(got["u_next"], expected, rtol=0,
                                   atol=_tolerance(expected, u, record.e_measured))
        if isinstance(law, Parameterised):
            theta = law.state(workspace)["theta"]
            np.testing.assert_allclose(got["theta"], theta, rtol=0, atol=RELATIVE * np.abs(theta).max())


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_c_equals_the_python_update(case, loops, c_compiler, tmp_path):
    law, workspace, loop, channels = _setup(case, loops)
    export = export_update_c(law, workspace, tmp_path / "c", name=f"update_{case}", channels=channels)
    library = _compile(export, c_compiler)
    for k, (u, record) in enumerate(_trials(loop, seed=2)):
        e = record.e_measured
        expected = law.update(workspace, u, e, trial=record)
        got = _call_c(library, export, {"u": u, "e": e, "u_fb": record.u_fb}, reentrant=k == 1)
        u_next = got["u_next"].reshape(N, export.nu)  # time-major: u_next[t*nu + c]
        np.testing.assert_allclose(u_next, expected, rtol=0, atol=_tolerance(expected, u, e))
        if isinstance(law, Parameterised):
            theta = law.state(workspace)["theta"]
            np.testing.assert_allclose(got["theta"], theta, rtol=0, atol=RELATIVE * np.abs(theta).max())


def test_export_says_where_it_came_from_and_documents_the_buffers(loops, tmp_path):
    law, workspace, _, _ = _setup("p_type_mimo_matrix", loops)
    out = tmp_path / "nested" / "out"
    export = export_update_c(law, workspace, out, name="ilc_step")
    assert isinstance(export, CExport)
    assert (export.law, export.function, export.optilc_version) == ("p_type", "ilc_step", __version__)
    assert (export.samples, export.delay, export.window, export.nu, export.ny) == (N, 1, N - 1, 2, 2)
    assert [(b.name, b.direction, b.length) for b in export.buffers] == [
        ("u", "in", 2 * N), ("e", "in", 2 * N), ("u_next", "out", 2 * N)]
    # Only the two files, no temporary files left beside them, with a plain file's permissions.
    assert sorted(p.name for p in out.iterdir()) == ["ilc_step.c", "ilc_step.h"]
    umask = os.umask(0o022)
    os.umask(umask)
    assert {p.stat().st_mode & 0o777 for p in out.iterdir()} == {0o666 & ~umask}
    header = export.header.read_text()
    for text in (f"optilc {__version__}", "Law: p_type", "u[t*2 + c] is sample t (0 .. 59) of channel c",
                 "assumed delay d = 1, window n = N - d = 59", "e(1 .. 59)", "measured error e = r - y",
                 "int ilc_step(const double *u, const double *e, double *u_next);",
                 "#define ILC_STEP_LEN_U_NEXT 120", "#define ILC_STEP_WINDOW 59"):
        assert text in header, text
    # Exporting again replaces the pair.
    again = export_update_c(law, workspace, out, name="ilc_step")
    assert again.source.read_text() == export.source.read_text()
    assert sorted(p.name for p in out.iterdir()) == ["ilc_step.c", "ilc_step.h"]


def test_the_header_serves_a_controller_program(loops, c_compiler, tmp_path):
    # The header's sizes and prototype, used as docs/c_export.md shows, from a tiny main.
    law, workspace, loop, _ = _setup("p_type_mimo_matrix", loops)
    export = export_update_c(law, workspace, tmp_path, name="ilc_update")
    (tmp_path / "main.c").write_text("""
#include <stdio.h>
#include "ilc_update.h"
int main(void) {
  static double u[ILC_UPDATE_LEN_U], e[ILC_UPDATE_LEN_E], u_next[ILC_UPDATE_LEN_U_NEXT];
  int t, c;
  for (t = 0; t < ILC_UPDATE_SAMPLES; ++t)
    for (c = 0; c < ILC_UPDATE_NU; ++c) { u[t*ILC_UPDATE_NU + c] = 0.01 * t - c; e[t*ILC_UPDATE_NY + c] = 0.5 * c + 0.02 * t; }
  if (ilc_update(u, e, u_next) != 0) return 1;
  for (t = 0; t < ILC_UPDATE_LEN_U_NEXT; ++t) printf("%.17g\\n", u_next[t]);
  return 0;
}
""")
    program = tmp_path / "main"
    subprocess.run([c_compiler, "-O1", "-Wall", "-Werror", "-o", str(program), str(tmp_path / "main.c"),
                    str(export.source), "-lm"], check=True, capture_output=True, text=True)
    printed = subprocess.run([str(program)], check=True, capture_output=True, text=True).stdout.split()
    t = np.arange(N)[:, None]
    u = 0.01 * t - np.arange(2)[None, :]
    e = 0.5 * np.arange(2)[None, :] + 0.02 * t
    expected = law.update(workspace, u, e)
    np.testing.assert_allclose(np.array(printed, dtype=float).reshape(N, 2), expected, rtol=0,
                               atol=_tolerance(expected, u, e))


def test_the_documented_c_example_compiles_against_a_generated_header(loops, c_compiler, tmp_path):
    blocks = re.findall(r"```c\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.DOTALL)
    assert len(blocks) == 1
    law, workspace, _, _ = _setup("p_type_siso", loops)
    export = export_update_c(law, workspace, tmp_path)  # the default name, optilc_update
    (tmp_path / "example.c").write_text(blocks[0])
    for source in (tmp_path / "example.c", export.source):
        subprocess.run([c_compiler, "-std=c99", "-O1", "-Wall", "-Werror", "-c", "-o", str(source.with_suffix(".o")),
                        str(source)], check=True, capture_output=True, text=True, cwd=tmp_path)


def test_fir_law_of_ten_thousand_samples_exports_without_a_dense_matrix(example_loop, c_compiler, tmp_path):
    # The FIR convolution is shifted slices and the Q-filter a mapaccum: the code size grows with
    # the number of mapaccum levels (log10 N), not with N, let alone N^2 (8e8 bytes of doubles).
    law = FirLaw(taps=np.array([0.5, 2.0, 4.0, 1.0, -0.5, 0.2]), taps_before=2, q=ZeroPhaseLowPass(cutoff=0.2),
                 delay=1)
    sizes = {}
    for samples in (1000, 10_000):
        workspace = law.init(LearningProblem(loop=example_loop, samples=samples))
        export = export_update_c(law, workspace, tmp_path / str(samples), name="fir_long")
        sizes[samples] = export.source.stat().st_size + export.header.stat().st_size
    assert sizes[10_000] < 100_000, sizes
    assert sizes[10_000] < 1.6 * sizes[1000], sizes
    library = _compile(export, c_compiler)
    rng = np.random.default_rng(7)
    u, e = rng.standard_normal((10_000, 1)), rng.standard_normal((10_000, 1))
    expected = law.update(workspace, u, e)
    got = _call_c(library, export, {"u": u, "e": e})["u_next"].reshape(-1, 1)
    np.testing.assert_allclose(got, expected, rtol=0, atol=_tolerance(expected, u, e))


# -- refusals ---------------------------------------------------------------------------------

def _bounded_parameterised():
    return Parameterised(target=PType(eta=9.2, delay=1), regressors=(Exponential(0.3), Constant()),
                         context=_basis_context(), bounds=FitBounds(theta_lower=-5.0, theta_upper=5.0))


REFUSED = {
    "constrained_norm_optimal": (lambda: ConstrainedNormOptimal(qe=1.0, s=0.1, u_ff_upper=2.0),
                                 r"QP with OSQP.*optilc learn.*norm_optimal"),
    "bounded_parameterised": (_bounded_parameterised, r"bounds \(theta\).*OSQP.*remove learning.bounds"),
    "newton": (lambda: NewtonIlc(beta=1.0), r"simulates the design model.*optilc learn"),
    "pd_ilc": (lambda: PdIlc(beta=0.5), r"pd_ilc has in-trial dynamics.*sample loop"),
    "ailc": (lambda: Ailc(beta=0.5, gamma=np.array([1.0])), r"ailc has in-trial dynamics"),
    "unknown_subclass": (lambda: type("MyPType", (PType,), {})(eta=1.0),
                         r"MyPType \(p_type\) is not a law the C export knows.*fir"),
    "parameterised_over_newton": (
        lambda: Parameterised(target=NewtonIlc(beta=1.0), regressors=(Constant(),), context=_basis_context()),
        r"target law of the parameterised fit cannot be exported: Newton ILC"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_laws_that_are_not_fixed_maps_are_refused_with_a_reason(case, tmp_path):
    factory, reason = REFUSED[case]
    law = factory()
    assert exportable(law) is not None
    workspace = Workspace(samples=N, delay=1, window=N - 1)
    with pytest.raises(ExportUnsupported, match=reason) as refused:
        export_update_c(law, workspace, tmp_path / "out")
    assert isinstance(refused.value, SpecError) and isinstance(refused.value, ValueError)
    assert str(refused.value).startswith("learning.law: ")
    assert not (tmp_path / "out").exists()  # nothing written


@pytest.mark.parametrize("case", sorted(CASES))
def test_exportable_laws_are_said_to_be_exportable(case):
    assert exportable(CASES[case][0]()) is None


def test_bad_name_workspace_and_channels_are_refused(loops, tmp_path):
    law, workspace, _, _ = _setup("p_type_siso", loops)
    for name in ("2fast", "with-dash", "int", ""):
        with pytest.raises(SpecError, match=r"name: expected a C identifier"):
            export_update_c(law, workspace, tmp_path, name=name)
    q_law, q_workspace, _, _ = _setup("q_filter_pd", loops)
    with pytest.raises(SpecError, match=r"workspace has no 'eta'"):
        export_update_c(law, q_workspace, tmp_path)
    feedback, feedback_workspace, _, _ = _setup("previous_feedback", loops)
    with pytest.raises(SpecError, match=r"pass channels=\(nu, ny\)"):
        export_update_c(feedback, feedback_workspace, tmp_path)
    with pytest.raises(ValueError, match=r"channels: the workspace of p_type has \(nu, ny\) = \(1, 1\), got \(2, 2\)"):
        export_update_c(law, workspace, tmp_path, channels=(2, 2))
    assert list(tmp_path.iterdir()) == []
