"""The law artifact DIR/law/ (optilc.machine.artifact): written by `optilc design`, loaded back to the same law.

Identity: the law loaded from the artifact that the real `optilc design` wrote, fed the design
model's simulated trials (stored in law.npz), issues exactly the feed-forward of the next
simulated trial, bit for bit: the loaded law runs the simulation's own update.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from optilc.errors import SpecError
from optilc.machine.artifact import load_law, npz_bytes
from optilc.machine.learner import Learner, Measured
from tests.conftest import SHIPPED


@pytest.mark.parametrize("stem", SHIPPED)
def test_every_shipped_law_loads_back_to_the_update_the_simulation_ran(shipped_reports, stem):
    artifact = load_law(shipped_reports[stem] / "law")
    meta = artifact.meta
    assert meta["format"] == "optilc-law" and meta["format_version"] == 1
    summary = json.loads((shipped_reports[stem] / "summary.json").read_text())
    assert meta["spec_sha256"] == summary["spec_sha256"] and meta["spec_name"] == summary["spec_name"]
    u_ff = artifact.simulated_u_ff()
    assert u_ff.shape == (summary["verification"]["trials"] + 1, meta["samples"], meta["channels"]["learned"])
    np.testing.assert_allclose(artifact.arrays["trials.error_norm"], summary["verification"]["error_norm"],
                               rtol=1e-12, atol=0)
    # u_ff.csv: the last trial's feed-forward, a time column first, exact floats.
    table = np.loadtxt(shipped_reports[stem] / "law" / "u_ff.csv", delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_array_equal(table[:, 1:], u_ff[-1])
    np.testing.assert_allclose(table[:, 0], artifact.t, rtol=1e-12, atol=0)
    if "trials.theta" in artifact.arrays:  # a parameterised feed-forward: u_ff = Psi theta on every trial
        Psi = artifact.arrays["law.Psi"]
        np.testing.assert_allclose(artifact.arrays["trials.theta"] @ Psi.T, u_ff[..., 0], rtol=0,
                                   atol=1e-10 * max(1.0, float(np.max(np.abs(u_ff)))))
    if artifact.learn_refusal is not None:
        assert meta["kind"] in ("newton", "pd_ilc", "ailc", "ailc_baseline"), artifact.learn_refusal
        with pytest.raises(SpecError, match="optilc learn cannot run this"):
            artifact.law  # noqa: B018
        return
    from optilc.simulation.loop import TrialRecord

    law, workspace = artifact.law, artifact.workspace()
    learner = Learner(artifact.law, artifact.problem(), limit=False)
    y, u_fb = artifact.arrays["trials.y"], artifact.arrays["trials.u_fb"]
    e_measured = artifact.arrays["trials.e_measured"]
    scale = max(1.0, float(np.max(np.abs(u_ff))))
    for k in range(u_ff.shape[0] - 1):
        # The loaded law on the error the simulated law saw: the same numbers, bit for bit.
        record = TrialRecord(y=y[k], e=e_measured[k], e_measured=e_measured[k], u_ff=u_ff[k], u_fb=u_fb[k])
        np.testing.assert_array_equal(law.update(workspace, u_ff[k], e_measured[k], trial=record), u_ff[k + 1],
                                      err_msg=f"{stem}: trial {k}")
        # The learner forms e = r - y from the measured output (y + noise = r - e_measured): round-off apart.
        step = learner.step(Measured(y=artifact.reference - e_measured[k], u_ff=u_ff[k], u_fb=u_fb[k]))
        np.testing.assert_allclose(step.u_law, u_ff[k + 1], rtol=0, atol=1e-12 * scale, err_msg=f"{stem}: trial {k}")


def test_the_npz_is_the_same_bytes_for_the_same_arrays_and_numpy_reads_it(tmp_path):
    arrays = {"b": np.arange(6.0).reshape(2, 3), "a": np.array(2.5), "c": np.array([[1.0]])}
    first, second = npz_bytes(arrays), npz_bytes(dict(reversed(list(arrays.items()))))
    assert first == second
    (tmp_path / "x.npz").write_bytes(first)
    with np.load(tmp_path / "x.npz", allow_pickle=False) as loaded:
        assert sorted(loaded.files) == ["a", "b", "c"]
        assert loaded["a"].shape == ()  # a 0-d array stays 0-d (a scalar bound of a fit)
        np.testing.assert_array_equal(loaded["b"], arrays["b"])
    assert all(info.date_time == (1980, 1, 1, 0, 0, 0) for info in zipfile.ZipFile(tmp_path / "x.npz").infolist())


def _artifact_copy(shipped_reports, tmp_path, stem="example_5_1"):
    import shutil

    folder = tmp_path / "law"
    shutil.copytree(shipped_reports[stem] / "law", folder)
    return folder


def test_a_law_json_naming_a_class_outside_the_laws_is_refused(shipped_reports, tmp_path):
    folder = _artifact_copy(shipped_reports, tmp_path)
    meta = json.loads((folder / "law.json").read_text())
    meta["law"]["class"] = "os.system"
    (folder / "law.json").write_text(json.dumps(meta))
    with pytest.raises(SpecError, match=r"law.json: law: expected one of the classes .*got 'os.system'"):
        load_law(folder).law  # noqa: B018


@pytest.mark.parametrize(("change", "match"), [
    (lambda meta: meta.update(format="something"), "expected a law artifact"),
    (lambda meta: meta.update(format_version=99), "expected format version 1 to 1, got 99"),
])
def test_a_foreign_or_newer_law_json_is_refused(shipped_reports, tmp_path, change, match):
    folder = _artifact_copy(shipped_reports, tmp_path)
    meta = json.loads((folder / "law.json").read_text())
    change(meta)
    (folder / "law.json").write_text(json.dumps(meta))
    with pytest.raises(SpecError, match=match):
        load_law(folder)


def test_a_missing_or_broken_artifact_is_refused(shipped_reports, tmp_path):
    with pytest.raises(SpecError, match="no such file"):
        load_law(tmp_path / "nowhere")
    folder = _artifact_copy(shipped_reports, tmp_path)
    (folder / "law.npz").write_bytes(b"not a zip")
    with pytest.raises(SpecError, match="not a readable law.npz"):
        load_law(folder)
    (folder / "law.json").write_text("{broken")
    with pytest.raises(SpecError, match="not a readable law.json"):
        load_law(folder)


def test_the_learner_refuses_an_input_other_than_the_one_it_issued(shipped_reports):
    artifact = load_law(shipped_reports["example_5_1"] / "law")
    learner = Learner.from_artifact(artifact)
    y = artifact.reference - artifact.arrays["trials.e_measured"][0]
    u0 = artifact.simulated_u_ff()[0]
    issued = learner.next(Measured(y=y, u_ff=u0))
    with pytest.raises(SpecError, match=r"not the one optilc issued last: they differ by .* at sample \d+"):
        learner.next(Measured(y=y, u_ff=u0))  # the old input again
    learner.next(Measured(y=y, u_ff=issued * (1 + 1e-8)))  # a machine's rounding passes
    with pytest.raises(Exception, match=r"expected 60 samples x 1 channel\(s\)"):
        learner.next(Measured(y=y[:-1], u_ff=issued))


def test_a_hostile_npz_or_law_json_is_refused_before_anything_is_allocated(shipped_reports, tmp_path):
    """law.npz members are checked from their .npy header; law.json's keys and types up front."""
    import io

    folder = _artifact_copy(shipped_reports, tmp_path)
    good = dict(np.load(folder / "law.npz", allow_pickle=False))
    # A member whose header claims 10^12 doubles but holds a few bytes (a tiny file asking for 8 TB).
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 12,)})
    with zipfile.ZipFile(folder / "law.npz", "w") as archive:
        archive.writestr("reference.npy", header.getvalue() + b"\0" * 64)
    with pytest.raises(SpecError, match=r"reference.npy: its header claims 8000000000000 bytes, the member holds"):
        load_law(folder)
    (folder / "law.npz").write_bytes(npz_bytes({**good, "text": np.array(["a", "b"])}))
    with pytest.raises(SpecError, match="text.npy: expected an array of numbers, got dtype <U1"):
        load_law(folder)
    (folder / "law.npz").write_bytes(npz_bytes(good))
    meta = json.loads((folder / "law.json").read_text())
    (folder / "law.json").write_text(json.dumps({key: value for key, value in meta.items() if key != "channels"}))
    with pytest.raises(SpecError, match="channels: expected an object, got None"):
        load_law(folder)
    (folder / "law.json").write_text(json.dumps({**meta, "law": {"class": "PType", "fields": {"eta": "abc",
                                                                                             "delay": None}}}))
    with pytest.raises(SpecError, match=r"law.json: law: not a valid stored law \(ValueError"):
        Learner.from_artifact(folder)
    (folder / "law.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SpecError, match="not a readable law.json|expected a JSON object"):
        load_law(folder)


@pytest.mark.parametrize("learning", ["{law: gradient, beta: 300.0}", "{law: gradient, step: steepest}",
                                      "{law: norm_optimal, qe: 1.0, s: 0.01}"])
def test_laws_of_issue_13_load_back_to_the_same_update(tmp_path, learning):
    """Gradient ILC (fixed and steepest step) and norm-optimal in an artifact: the same updates, bit for bit."""
    from optilc import design, spec
    from optilc.machine.artifact import law_files
    from optilc.simulation.loop import TrialRecord

    text = ("name: issue-13-law\nplant: {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}\n"
            "feedback: {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}\n"
            "task: {samples: 60, reference: 'sin(0.16*t) + square(0.2*t)'}\n"
            f"learning: {learning}\nverify: {{trials: 6}}\n")
    built = design.build(spec.loads(text))
    history = built.run()
    for name, data in law_files(built, history).items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    artifact = load_law(tmp_path / "law")
    assert artifact.learn_refusal is None
    law, workspace = artifact.law, artifact.workspace()
    for k in range(len(history.trials) - 1):
        trial = history.trials[k]
        record = TrialRecord(y=trial.y, e=trial.e_measured, e_measured=trial.e_measured, u_ff=trial.u_ff, u_fb=trial.u_fb)
        np.testing.assert_array_equal(law.update(workspace, trial.u_ff, trial.e_measured, trial=record),
                                      history.trials[k + 1].u_ff)
