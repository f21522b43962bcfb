"""``plant.kind: markov``: Markov parameters as the design model (spec schema, CSV file, FIR realisation).

Identities: the lifted H of a markov plant is the block Toeplitz matrix of the given parameters,
and a trial of it is their convolution with the input; a transfer-function plant and its own
Markov parameters give the same design (certificate to 1e-9). Every refusal names its key path.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import optilc
from optilc import cli, design, spec
from optilc.design import limits
from optilc.design.plants import markov_column_names, read_markov_csv
from optilc.errors import DimensionError, SpecError
from optilc.models.lifted import markov_parameters, toeplitz_blocks
from optilc.models.linear import from_markov
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.spec.sizes import MAX_MARKOV

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "designs" / "example_5_1.yaml"
MIMO = REPO / "designs" / "mimo_feedback_2x2.yaml"


def _example() -> dict:
    return yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))


def _with_plant(plant: dict, data: dict | None = None, **top) -> dict:
    data = _example() if data is None else data
    return {**data, "plant": plant, **top}


def _markov_of(built, count: int) -> np.ndarray:
    """(count, ny, nu) Markov parameters of a built design's plant (C A^(k-1) B, h_0 = D)."""
    return markov_parameters(built.loop.plant.system, count)


def _csv(blocks: np.ndarray) -> str:
    count, ny, nu = blocks.shape
    rows = [",".join(markov_column_names(ny, nu))]
    rows += [",".join(repr(float(v)) for v in block.ravel()) for block in blocks]
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------------------------
# The FIR realisation: its lifted model is the Toeplitz matrix of the parameters
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("ny, nu, count, delay", [(1, 1, 12, 1), (1, 1, 40, 3), (2, 2, 9, 1), (2, 3, 6, 2)])
def test_the_lifted_model_is_the_toeplitz_matrix_of_the_parameters(ny, nu, count, delay):
    rng = np.random.default_rng(7 + count)
    markov = rng.standard_normal((count, ny, nu))
    markov[:delay] = 0.0
    plant = from_markov(markov, dt=0.01)
    assert plant.nx == (count - 1) * nu and not plant.feedthrough
    samples = 25
    lifted = LearningProblem(loop=TwoDofLoop(plant=plant), samples=samples).lifted(delay)
    # C A^(k-1) B of the shift register picks h_k out exactly: no rounding at all.
    np.testing.assert_array_equal(lifted.markov[:count], markov)
    np.testing.assert_array_equal(lifted.markov[count:], 0.0)
    assert lifted.samples == samples - delay  # the window: inputs u(0 .. N-d-1) against y(d .. N-1)
    np.testing.assert_array_equal(lifted.H, toeplitz_blocks(markov, samples - delay, offset=delay))
    assert lifted.relative_degree == delay


def test_a_trial_of_the_fir_plant_is_the_convolution_of_the_parameters():
    rng = np.random.default_rng(3)
    h = np.concatenate([[0.0], rng.standard_normal(30)])
    plant = from_markov(h, dt=0.1)
    u = rng.standard_normal((80, 1))
    record = TwoDofLoop(plant=plant).simulate(u, np.zeros((80, 1)))
    np.testing.assert_allclose(record.y[:, 0], np.convolve(h, u[:, 0])[:80], rtol=0, atol=1e-12)


def test_h0_gives_feedthrough_and_a_single_parameter_is_a_static_gain():
    plant = from_markov([0.5, 0.2, 0.1], dt=1.0)
    assert plant.feedthrough and plant.nx == 2
    gain = from_markov([2.0], dt=1.0)
    assert gain.feedthrough and gain.nx == 1  # one zero lag: the model has a state
    np.testing.assert_array_equal(markov_parameters(gain.system, 3)[:, 0, 0], [2.0, 0.0, 0.0])


def test_trailing_zeros_are_left_out_of_the_realisation_not_the_description():
    plant = from_markov([0.0, 1.0, 0.5, 0.0, 0.0, 0.0], dt=0.2, source="g.csv")
    assert plant.nx == 2
    assert plant.description == "FIR model of 6 Markov parameters (g.csv), dt = 0.2 s"
    assert from_markov(np.zeros((3, 2, 2)) + 1.0, dt=1).description == "FIR model of 3 Markov parameters, 2 x 2, dt = 1 s"


def test_the_casadi_step_is_built_from_the_non_zeros():
    plant = from_markov(np.r_[0.0, np.ones(1999)], dt=1.0)  # 1999 states: the dense step would have 4e6 terms
    assert plant.nx == 1998 + 1 and plant.sparse
    assert plant.transition.n_instructions() < 10 * plant.nx


@pytest.mark.parametrize("markov, error, pattern", [
    ([[1.0, 2.0]], DimensionError, r"plant\.markov: expected Markov parameters of shape \(K,\) or \(K, ny, nu\)"),
    ([0.0, np.nan], SpecError, r"^plant\.markov: expected finite Markov parameters"),
    ([0.0, 0.0], SpecError, r"^plant\.markov: expected at least one non-zero Markov parameter"),
    (np.ones((1002, 1, 2)), SpecError, r"^plant\.markov: expected an FIR model of at most 2000 states \(\(K - 1\) x "
                                       r"inputs\), got 1002 Markov parameters of 2 input\(s\), 2002 states"),
])
def test_from_markov_refuses(markov, error, pattern):
    with pytest.raises(error, match=pattern):
        from_markov(markov, dt=1.0, path="plant")


# ---------------------------------------------------------------------------------------------
# The same design from a transfer function and from its Markov parameters
# ---------------------------------------------------------------------------------------------

def _certificate(data: dict):
    built = design.build(spec.loads(yaml.safe_dump(data)))
    return built, optilc.certify(built.law, built.problem())


@pytest.mark.parametrize("feedback", [True, False])
def test_a_transfer_function_and_its_markov_parameters_give_the_same_design(feedback):
    data = _example()
    if not feedback:
        data.pop("feedback")
        data["learning"] = {"law": "p_type", "eta": 0.9, "delay": 1}  # the open-loop h_1 of G is ~0.43
    tf_built, tf_certificate = _certificate(data)
    samples = data["task"]["samples"]
    h = _markov_of(tf_built, samples + 2)[:, 0, 0]
    fir_built, fir_certificate = _certificate(_with_plant({"kind": "markov", "dt": 1.5, "markov": h.tolist()}, data))
    assert fir_built.loop.plant.description == f"FIR model of {samples + 2} Markov parameters, dt = 1.5 s"
    for name in ("spectral_radius", "max_singular_value"):
        np.testing.assert_allclose(getattr(fir_certificate, name), getattr(tf_certificate, name), rtol=0, atol=1e-9)
    # The lifted model the law learns through (closed loop with feedback) agrees entry by entry.
    np.testing.assert_allclose(fir_built.problem().lifted(1).H, tf_built.problem().lifted(1).H, rtol=0, atol=1e-12)
    # And so do the simulated trials: 20 trials of learning on the same task (CasADi, two realisations).
    np.testing.assert_allclose(fir_built.run().e, tf_built.run().e, rtol=0, atol=1e-9)


def test_a_mimo_state_space_plant_as_a_markov_csv_file(tmp_path):
    data = yaml.safe_load(MIMO.read_text(encoding="utf-8"))
    ss_built = design.build(spec.loads(yaml.safe_dump(data)))
    samples = data["task"]["samples"]
    blocks = _markov_of(ss_built, samples + 1)
    (tmp_path / "plant_markov.csv").write_text("# the thermal zones' Markov parameters\n" + _csv(blocks))
    path = tmp_path / "spec.yaml"
    plant = {"kind": "markov", "dt": 0.5, "markov": "plant_markov.csv", "outputs": 2, "inputs": 2}
    path.write_text(yaml.safe_dump({**data, "plant": plant}))
    fir_built = design.build(spec.load(path))
    assert fir_built.loop.plant.description == f"FIR model of {samples + 1} Markov parameters (plant_markov.csv), " \
                                               "2 x 2, dt = 0.5 s"
    np.testing.assert_array_equal(_markov_of(fir_built, samples + 1), blocks)  # repr floats: exact
    np.testing.assert_allclose(fir_built.problem().lifted(1).H, ss_built.problem().lifted(1).H, rtol=0, atol=1e-12)
    fir = optilc.certify(fir_built.law, fir_built.problem())
    ss = optilc.certify(ss_built.law, ss_built.problem())
    np.testing.assert_allclose(fir.spectral_radius, ss.spectral_radius, rtol=0, atol=1e-9)


def test_inline_rows_are_the_csv_layout(tmp_path):
    data = yaml.safe_load(MIMO.read_text(encoding="utf-8"))
    blocks = _markov_of(design.build(spec.loads(yaml.safe_dump(data))), data["task"]["samples"] + 1)
    rows = [[float(v) for v in block.ravel()] for block in blocks]
    inline = design.build(spec.loads(yaml.safe_dump(
        {**data, "plant": {"kind": "markov", "dt": 0.5, "markov": rows, "outputs": 2, "inputs": 2}})))
    np.testing.assert_array_equal(_markov_of(inline, blocks.shape[0]), blocks)
    siso = design.build(spec.loads(yaml.safe_dump(_with_plant({"kind": "markov", "dt": 1.5, "markov": [[0], [0.05]]}))))
    np.testing.assert_array_equal(_markov_of(siso, 3)[:, 0, 0], [0, 0.05, 0])


def test_a_markov_plant_as_the_actual_plant_of_a_transfer_function_design():
    data = _example()
    tf_built = design.build(spec.loads(yaml.safe_dump(data)))
    h = 1.1 * _markov_of(tf_built, 62)[:, 0, 0]  # 10 % more gain than the model
    data["verify"] = {**data["verify"], "actual": {"kind": "markov", "markov": h.tolist()}}
    built = design.build(spec.loads(yaml.safe_dump(data)))
    assert built.actual_loop.plant.description.startswith("FIR model of 62 Markov parameters")


# ---------------------------------------------------------------------------------------------
# Errors, with their key paths
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("plant, pattern", [
    ({"kind": "markov", "dt": 1.5, "markov": []}, r"^plant\.markov: expected at least one Markov parameter, got an "
                                                  r"empty list$"),
    ({"kind": "markov", "dt": 1.5, "markov": [0, 0.1, "x"]}, r"^plant\.markov: expected a finite number for h_2 "
                                                             r"\(entry 2\), got 'x'$"),
    ({"kind": "markov", "dt": 1.5, "markov": [0, True]}, r"^plant\.markov: expected a finite number for h_1"),
    ({"kind": "markov", "dt": 1.5, "markov": [0, 0, 0]}, r"^plant\.markov: expected at least one non-zero Markov "
                                                         r"parameter, got 3 zeros"),
    ({"kind": "markov", "dt": 1.5, "markov": 0.5}, r"^plant\.markov: expected a list of Markov parameters h_0, h_1, "
                                                   r"\.\.\. \(numbers, h_0 first\) or the name of a CSV file, got 0\.5$"),
    ({"kind": "markov", "dt": 1.5, "markov": [0.0] + [0.1] * MAX_MARKOV},
     r"^plant\.markov: expected at most 2000 Markov parameters \(docs/spec\.md, 'Size limits'\), got 2001"),
    ({"kind": "markov", "dt": 1.5, "markov": [[0], [1, 2]]}, r"^plant\.markov: expected rows of equal length \(1 "
                                                              r"numbers, like h_0\), got 2 in h_1 \(entry 1\)$"),
    ({"kind": "markov", "dt": 1.5, "markov": [[0], "x"]}, r"^plant\.markov: expected every entry a row of numbers"),
    ({"kind": "markov", "dt": 1.5, "markov": [[0, 0], [0, "x"]]}, r"^plant\.markov: expected a finite number for "
                                                                  r"h_1\[1\] \(entry 1, column 1\), got 'x'$"),
    ({"kind": "markov", "dt": 1.5, "markov": [[0, 0], [0, 0]]}, r"^plant\.markov: expected at least one non-zero "
                                                                r"Markov parameter, got 2 rows of zeros"),
    ({"kind": "markov", "dt": 1.5}, r"^plant\.markov: required key is missing$"),
    ({"kind": "markov", "markov": [0, 1]}, r"^plant\.dt: expected the sample time of the loop in seconds"),
    ({"kind": "markov", "dt": 1.5, "markov": [0, 1], "domain": "discrete"},
     r"^plant\.domain: unknown key \(valid keys: kind, markov, dt, outputs, inputs\)$"),
    ({"kind": "markov", "dt": 1.5, "markov": [0, 1], "outputs": 0}, r"^plant\.outputs: expected a number >= 1"),
    ({"kind": "markof", "dt": 1.5, "markov": [0, 1]}, r"^plant\.kind: expected one of .*'markov'.*did you mean "
                                                      r"'markov'\?$"),
])
def test_schema_errors_name_the_key(plant, pattern):
    with pytest.raises(SpecError, match=pattern):
        spec.loads(yaml.safe_dump(_with_plant(plant)))


@pytest.mark.parametrize("plant, top, pattern", [
    ({"kind": "markov", "dt": 1.5, "markov": [0, 1, 0.5], "outputs": 2}, {},
     r"^plant\.markov: expected one row of outputs x inputs = 2 x 1 = 2 numbers per lag \(h_k row-major\), got a "
     r"list of numbers \(a SISO model's h_0, h_1, \.\.\.\)$"),
    ({"kind": "markov", "dt": 1.5, "markov": [[0, 0, 0], [1, 0.5, 0.2]], "outputs": 2}, {},
     r"^plant\.markov: expected one row of outputs x inputs = 2 x 1 = 2 numbers per lag \(h_k row-major\), got rows "
     r"of 3 numbers$"),
    ({"kind": "markov", "dt": 1.5, "markov": [0.5, 1, 0.5]}, {},  # the example's PI feedback has D != 0 as well
     r"^feedback: plant and feedback both have direct feedthrough"),
    ({"kind": "markov", "dt": 1.5, "markov": [0.5, 1, 0.5]}, {"feedback": None, "actuator": {"upper": 5}},
     r"^actuator: an actuator with limits needs a strictly proper plant"),
])
def test_build_errors_name_the_key(plant, top, pattern):
    data = _with_plant(plant, **top)
    data = {key: value for key, value in data.items() if value is not None}
    with pytest.raises(SpecError, match=pattern):
        design.build(spec.loads(yaml.safe_dump(data)))


def _csv_spec(folder: Path, text: str | None, **plant) -> Path:
    if text is not None:
        (folder / "h.csv").write_text(text)
    path = folder / "spec.yaml"
    path.write_text(yaml.safe_dump(_with_plant({"kind": "markov", "dt": 1.5, "markov": "h.csv", **plant})))
    return path


SECRET = "root:s3cr3tpassw0rd"


@pytest.mark.parametrize("text, plant, pattern", [
    (None, {}, r"^plant\.markov: expected a CSV file relative to the spec, got 'h\.csv' \(no such file"),
    ("", {}, r"^plant\.markov: expected one row per Markov parameter h_0, h_1, \.\.\. in h\.csv, got none$"),
    ("h\n", {}, r"^plant\.markov: expected one row per Markov parameter h_0, h_1, \.\.\. in h\.csv after its header, "
                r"got none$"),
    ("0\n0.1\nab\n", {}, r"^plant\.markov: expected numbers in h\.csv: line 3, column 0 is not a number \('ab'\)$"),
    (f"0\n0.1\n{SECRET}\n", {}, r"^plant\.markov: expected numbers in h\.csv: line 3, column 0 is not a number "
                                r"\('root'\.\.\.\)$"),
    ("0\nnan\n", {}, r"^plant\.markov: expected finite numbers in h\.csv: h_1 \(row 2 after the header\), column h is "
                     r"nan$"),
    ("0,1\n0.5,0.2\n", {}, r"^plant\.markov: expected 1 column\(s\) in h\.csv \(outputs x inputs = 1 x 1\), got 2; "
                           r"give plant\.outputs and plant\.inputs for a MIMO model$"),
    ("g\n0\n1\n", {}, r"^plant\.markov: expected the header h in h\.csv \(outputs x inputs = 1 x 1, row-major\), got "
                      r"'g' in line 1$"),
    ("0,0\n1,2\n", {"inputs": 2}, r"^plant\.markov: expected the header h11, h12 in line 1 of h\.csv \(a MIMO model's "
                                  r"columns"),
    ("h12,h11\n0,0\n1,2\n", {"inputs": 2}, r"^plant\.markov: expected the header h11, h12 in h\.csv \(outputs x inputs "
                                           r"= 1 x 2, row-major\), got 'h12', 'h11' in line 1$"),
    ("h11,h12,h21,h22\n0,0,0,0\n1,2,3,4\n", {"outputs": 2, "inputs": 2, "markov": "h.csv"}, None),
    ("h\n" + "0.1\n" * (MAX_MARKOV + 1), {}, r"^plant\.markov: expected at most 2000 Markov parameters \(rows\) in "
                                             r"h\.csv"),
])
def test_csv_errors_name_the_key_and_show_no_contents(tmp_path, text, plant, pattern):
    path = _csv_spec(tmp_path, text, **plant)
    loaded = spec.load(path)
    if pattern is None:  # the good case: a 2 x 2 model (with the example's SISO task: refused elsewhere)
        assert read_markov_csv(text, outputs=2, inputs=2, name="h.csv", path="plant.markov").shape == (2, 2, 2)
        return
    with pytest.raises(SpecError, match=pattern) as raised:
        design.build(loaded)
    assert SECRET[:5] not in str(raised.value)


def test_a_csv_file_outside_the_spec_folder_needs_allow_dir(tmp_path):
    inside, outside = tmp_path / "spec", tmp_path / "data"
    inside.mkdir()
    outside.mkdir()
    (outside / "h.csv").write_text("0\n0.05\n0.02\n")
    path = inside / "spec.yaml"
    path.write_text(yaml.safe_dump(_with_plant({"kind": "markov", "dt": 1.5, "markov": "../data/h.csv"})))
    with pytest.raises(SpecError, match=r"^plant\.markov: expected a file inside the spec's folder"):
        design.build(spec.load(path))
    assert design.build(spec.load(path), allow_dirs=[outside]).loop.plant.nx == 2


def test_a_markov_plant_built_without_its_folder_says_so():
    from optilc.design import plants

    section = spec.loads(yaml.safe_dump(_with_plant({"kind": "markov", "dt": 1.5, "markov": "h.csv"}))).plant
    with pytest.raises(SpecError, match=r"^plant\.markov: the Markov parameters are in the file 'h\.csv', and no spec "
                                        r"folder was given"):
        plants.build(section, dt=1.5, path="plant", default_domain="continuous")


# ---------------------------------------------------------------------------------------------
# Size estimate, schema, CLI
# ---------------------------------------------------------------------------------------------

def test_the_estimate_counts_the_fir_model(tmp_path):
    inline = spec.loads(yaml.safe_dump(_with_plant({"kind": "markov", "dt": 1.5, "markov": [0.0] + [0.01] * 1999})))
    part = next(p for p in limits.estimate(inline).parts if p.path == "plant.markov")
    assert "FIR model of 2000 states" in part.what and 30 < part.seconds < 200  # 48 s measured for its zeros
    (tmp_path / "h.csv").write_text("h\n" + "0.1\n" * 50)
    small = spec.load(_csv_spec(tmp_path, None))
    part = next(p for p in limits.estimate(small).parts if p.path == "plant.markov")
    # 49 lags + the feedback's state; the count takes the header line for a row (an estimate, not a parse).
    assert "FIR model of 51 states" in part.what and part.seconds < 1


def test_the_json_schema_describes_the_markov_kind(capsys):
    import jsonschema

    assert cli.main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    for value in ([0, 0.1, 0.05], [[0], [0.1]], "plant_markov.csv"):
        jsonschema.validate(_with_plant({"kind": "markov", "dt": 1.5, "markov": value}), schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(_with_plant({"kind": "markov", "dt": 1.5, "markov": [0, "x"]}), schema)


def test_the_real_command_designs_a_markov_csv_plant(tmp_path, capsys):
    tf_built = design.build(spec.loads(EXAMPLE.read_text()))
    h = _markov_of(tf_built, 62)[:, 0, 0]
    path = _csv_spec(tmp_path, "h\n" + "\n".join(map(repr, h.tolist())) + "\n")
    assert cli.main(["validate", str(path)]) == 0
    assert "is a valid spec" in capsys.readouterr().err
