"""Identification from one recorded trial (optilc.machine.identify): the estimate against a known system,
the written plant section through the spec loader into a design, the closed-loop map, errors.

Reference numbers: the least-squares estimate of an FIR model from white input and white noise
is unbiased with covariance sigma^2 (T'T)^-1 (Ljung, System Identification, 2nd ed., section
7.3), so each coefficient lies within 4 of its standard errors except with probability 6e-5
(seeded trials: the checks are deterministic). The residual noise estimate has relative
standard deviation about 1/sqrt(2 dof) (dof >= 600 here: 2.9 %), checked to 10 %.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import control
import numpy as np
import pytest
import yaml

import optilc
from optilc import cli, design, spec
from optilc.errors import SpecError
from optilc.machine import identify as identify_module
from optilc.machine.identify import IdentifiedPlant, default_parameters, identify
from optilc.machine.trial_files import TrialFileError, write_signals_csv
from optilc.models.lifted import markov_parameters
from optilc.models.linear import from_transfer_function
from optilc.simulation.loop import TwoDofLoop

DT = 0.01
NOISE = 0.01
#: G(z) = 0.4 / (z (z - 0.6)): relative degree 2, h_k = 0.4 * 0.6^(k-2) (below 1e-17 by k = 80). P-type with
#: eta h_2 = 0.5 converges monotonically on it: |1 - 0.5 / (1 - 0.6 e^-jw)| <= 0.6875 at every frequency.
NUM, DEN = [0.4], [1, -0.6, 0]
REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "designs" / "example_5_1.yaml"


def _true_markov(count: int) -> np.ndarray:
    return markov_parameters(control.ss(control.tf(NUM, DEN, DT)), count)[:, 0, 0]


def _open_loop_trial(path: Path, *, samples: int = 800, seed: int = 1, column: str = "u", t=None) -> Path:
    """A recorded trial of G from rest: white input of std 1, output with white noise of std NOISE (seeded)."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(samples)
    y = np.convolve(_true_markov(samples), u)[:samples] + NOISE * rng.standard_normal(samples)
    return write_signals_csv(path, DT * np.arange(samples) if t is None else t, {"y": y, column: u})


@pytest.fixture(scope="module")
def open_loop(tmp_path_factory) -> IdentifiedPlant:
    return identify(_open_loop_trial(tmp_path_factory.mktemp("trial") / "TRIAL.csv"))


# ---------------------------------------------------------------------------------------------
# The estimate against the known system
# ---------------------------------------------------------------------------------------------

def test_the_delay_and_first_markov_parameters_of_a_known_system(open_loop):
    e = open_loop.estimate
    assert e.delay == 2 and open_loop.input_name == "u" and open_loop.dt == DT
    assert e.parameters == 200 == default_parameters(800, 1)
    true = _true_markov(e.parameters)
    errors = (e.markov[:20, 0, 0] - true[:20]) / e.standard_errors[:20, 0, 0]
    assert np.all(np.abs(errors) < 4.0), errors
    np.testing.assert_allclose(e.noise_std, NOISE, rtol=0.10)
    # h_0, h_1 are noise: written as 0, so the model's relative degree is the estimated delay.
    np.testing.assert_array_equal(open_loop.markov[:2], 0.0)
    np.testing.assert_array_equal(open_loop.markov[2:], e.markov[2:])
    assert not open_loop.tail_significant


def test_the_plant_section_and_its_yaml_read_back_to_the_same_floats(open_loop):
    section = open_loop.plant_section()
    assert section["kind"] == "markov" and section["dt"] == DT and len(section["markov"]) == 200
    assert section["markov"][:2] == [0.0, 0.0] and section["markov"][2] == open_loop.estimate.markov[2, 0, 0]
    text = open_loop.yaml_text()
    assert yaml.safe_load(text) == section  # PyYAML's YAML 1.1 resolver: every number a float, bit for bit
    comments = "\n".join(line for line in text.splitlines() if line.startswith("#"))
    for fact in ("TRIAL.csv", open_loop.sha256, "Estimated delay: 2 sample(s)", "K = 200", "Noise std",
                 "the plant u -> y", "h_0 .. h_1 are within the noise and written as 0",
                 "a feedback controller of the machine goes in the spec's feedback section"):
        assert fact in comments, fact


def test_the_csv_text_is_the_file_a_markov_section_reads(open_loop, tmp_path):
    (tmp_path / "plant_markov.csv").write_text(open_loop.csv_text())
    section = open_loop.plant_section(csv="plant_markov.csv")
    assert section == {"kind": "markov", "dt": DT, "markov": "plant_markov.csv"}
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({"name": "from-csv", "plant": section, "task": {"samples": 100, "reference": 1.0},
                                    "learning": {"law": "p_type", "eta": 1.0, "delay": 2}}))
    built = design.build(spec.load(path))
    np.testing.assert_array_equal(markov_parameters(built.loop.plant.system, 200), open_loop.markov)  # bit for bit
    assert built.loop.plant.description == "FIR model of 200 Markov parameters (plant_markov.csv), dt = 0.01 s"
    assert open_loop.csv_text().splitlines()[len(open_loop.comments())] == "h"


def test_numbers_are_written_with_a_decimal_point():
    assert identify_module._number(1e-05) == "1.0e-05" and float("1.0e-05") == 1e-05
    assert identify_module._number(2.5e+16) == "2.5e+16" and identify_module._number(0.1) == "0.1"
    assert yaml.safe_load("[" + identify_module._number(3e-300) + "]") == [3e-300]


def test_the_summary_is_one_line(open_loop):
    line = open_loop.summary()
    assert "\n" not in line
    assert line.startswith("identified the plant u -> y from ") and "delay 2, 200 Markov parameters, h_2 = " in line


@pytest.mark.parametrize("samples, inputs, expected", [(800, 1, 200), (400, 1, 100), (400, 2, 50), (3, 1, 1),
                                                       (10 ** 6, 1, 200)])
def test_the_default_number_of_parameters(samples, inputs, expected):
    assert default_parameters(samples, inputs) == expected


def test_too_few_parameters_for_a_slow_response_is_flagged(tmp_path):
    # h_9 of G is 0.4 * 0.6^7 = 0.011, far above its standard error (~4e-4).
    found = identify(_open_loop_trial(tmp_path / "t.csv"), parameters=10)
    assert found.tail_significant
    assert "WARNING: some of the last 1 parameters are still significant" in found.yaml_text()
    assert found.summary().endswith("the last parameters are still significant: try more")


# ---------------------------------------------------------------------------------------------
# identify -> design, end to end
# ---------------------------------------------------------------------------------------------

def _spec_text(identified: IdentifiedPlant, *, samples: int = 200, actual: str = "") -> str:
    d = identified.estimate.delay
    eta = 0.5 / float(identified.estimate.first_markov[0, 0])
    plant = textwrap.indent(identified.yaml_text(), "  ")
    return (f"name: identified\nplant:\n{plant}task:\n  samples: {samples}\n  reference: \"sin(2*pi*t)\"\n"
            f"learning: {{law: p_type, eta: {eta!r}, delay: {d}}}\nverify:\n  trials: 10\n{actual}")


def test_the_written_section_designs_through_the_spec_loader(open_loop, tmp_path):
    text = _spec_text(open_loop, actual="  actual: {kind: transfer_function, num: [0.4], den: [1, -0.6, 0], "
                                        "domain: discrete}\n")
    built = design.build(spec.loads(text))
    assert built.loop.plant.description == "FIR model of 200 Markov parameters, dt = 0.01 s"
    certificate = optilc.certify(built.law, built.problem())
    # P-type on a lower-triangular Toeplitz H: every eigenvalue is 1 - eta h_d = 0.5 exactly.
    np.testing.assert_allclose(certificate.spectral_radius, 0.5, rtol=0, atol=1e-9)
    # On the true plant the error within reach (after the delay: y(0), y(1) are those of a plant at rest)
    # falls by orders of magnitude in 10 trials.
    history = built.run(actual=built.actual_loop)
    norms = np.linalg.norm(history.e[:, 2:, :].reshape(history.e.shape[0], -1), axis=1)
    assert norms[-1] < 1e-3 * norms[0]
    path = tmp_path / "identified.yaml"
    path.write_text(text)
    assert cli.main(["validate", str(path)]) == 0


def test_a_trial_of_the_loop_without_u_identifies_the_design_map_with_feedback(tmp_path):
    """Example 5.1's loop (G with its PI-type K), excited through u_ff; the trial has y, u_ff and u_fb but no u."""
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    plant = from_transfer_function([1.8], np.poly([-1, -2, -9.5]), dt=1.5, continuous=True)
    feedback = from_transfer_function([9.55, -3.55], [1, 0], dt=1.5, continuous=False)
    loop = TwoDofLoop(plant=plant, feedback=feedback)
    samples, noise = 400, 1e-4
    rng = np.random.default_rng(5)
    u_ff = rng.standard_normal((samples, 1))
    n = noise * rng.standard_normal((samples, 1))
    record = loop.simulate(u_ff, np.zeros((samples, 1)), noise=n)
    t = 1.5 * np.arange(samples)
    found = identify(write_signals_csv(tmp_path / "loop.csv", t, {"y": record.y + n, "u_ff": u_ff,
                                                                   "u_fb": record.u_fb}))
    assert found.input_name == "u_ff" and found.estimate.delay == 1 and found.dt == 1.5
    true = markov_parameters(loop.feedforward_system(), found.estimate.parameters)[:, 0, 0]
    e = found.estimate
    # With feedback the measured noise is S n, coloured: the white-noise standard errors are then
    # approximate (optilc.studies.identification); 5 of them, and 1e-3 relative to h_1.
    np.testing.assert_allclose(e.markov[:10, 0, 0], true[:10], rtol=0,
                               atol=max(5 * float(e.standard_errors[:10].max()), 1e-3 * abs(true[1])))
    text = found.yaml_text()
    assert "the loop u_ff -> y" in text and "the design map with the loop's feedback included" in text
    assert "should have no feedback section" in text
    loop_spec = {**data, "plant": yaml.safe_load(text)}
    loop_spec.pop("feedback")
    built = design.build(spec.loads(yaml.safe_dump(loop_spec)))
    assert optilc.certify(built.law, built.problem()).spectral_radius < 1
    # The same trial with the total plant input u recorded identifies the plant G itself.
    plant_trial = write_signals_csv(tmp_path / "plant.csv", t, {"y": record.y + n, "u_ff": u_ff, "u": record.u})
    found = identify(plant_trial)
    true = markov_parameters(plant.system, 10)[:, 0, 0]
    assert found.input_name == "u" and "the plant u -> y" in found.yaml_text()
    np.testing.assert_allclose(found.estimate.markov[:10, 0, 0], true, rtol=0, atol=1e-3 * abs(true).max())


def test_a_mimo_trial_gives_rows_and_channels(tmp_path):
    a = np.array([[0.6, 0.1], [0.0, 0.5]])
    b = np.array([[1.0, 0.2], [0.1, 0.8]])
    system = control.ss(a, b, np.eye(2), np.zeros((2, 2)), 0.1)
    rng = np.random.default_rng(11)
    samples = 600
    u = rng.standard_normal((samples, 2))
    y = control.forced_response(system, U=u.T).outputs.T + 1e-3 * rng.standard_normal((samples, 2))
    found = identify(write_signals_csv(tmp_path / "mimo.csv", 0.1 * np.arange(samples), {"y": y, "u": u}),
                     parameters=40)
    section = found.plant_section()
    assert (section["outputs"], section["inputs"]) == (2, 2) and len(section["markov"]) == 40
    assert section["markov"][0] == [0.0] * 4 and found.estimate.delay == 1
    true = markov_parameters(system, 40)
    np.testing.assert_allclose(found.estimate.markov[1:6], true[1:6], rtol=0,
                               atol=4 * float(found.estimate.standard_errors[1:6].max()))
    assert yaml.safe_load(found.yaml_text()) == section
    mimo = {"name": "mimo-identified", "plant": yaml.safe_load(found.yaml_text()),
            "task": {"samples": 60, "reference": ["1 - exp(-t)", "0.5*step(t - 2)"]},
            "learning": {"law": "p_type", "eta": [[0.5, 0], [0, 0.5]]}}
    built = design.build(spec.loads(yaml.safe_dump(mimo)))
    assert built.loop.plant.description == "FIR model of 40 Markov parameters, 2 x 2, dt = 0.1 s"
    (tmp_path / "mimo_markov.csv").write_text(found.csv_text())
    assert found.csv_text().splitlines()[len(found.comments())] == "h11,h12,h21,h22"
    path = tmp_path / "mimo.yaml"
    path.write_text(yaml.safe_dump({**mimo, "plant": found.plant_section(csv="mimo_markov.csv")}))
    from_csv = design.build(spec.load(path))
    np.testing.assert_array_equal(markov_parameters(from_csv.loop.plant.system, 40), found.markov)


def test_the_shipped_design_files_are_what_their_recipe_makes(tmp_path, monkeypatch):
    """designs/identified_markov.yaml's comment: the simulated trial and the model identified from it."""
    from optilc.design.plants import read_markov_csv
    from optilc.machine.trial_files import read_trial

    designs = REPO / "designs"
    plant = from_transfer_function([2], [0.05, 1], dt=0.01, continuous=True)
    rng = np.random.default_rng(0)
    u = rng.standard_normal((1000, 1))
    n = 0.01 * rng.standard_normal((1000, 1))
    y = TwoDofLoop(plant=plant).simulate(u, np.zeros((1000, 1))).y + n
    shipped = read_trial(designs / "identified_markov_trial.csv", required=("y", "u"), optional=())
    np.testing.assert_array_equal(shipped.t, 0.01 * np.arange(1000))
    np.testing.assert_array_equal(shipped.signal("u"), u)
    np.testing.assert_allclose(shipped.signal("y"), y, rtol=0, atol=1e-13)  # CasADi's sums, bit for bit here
    monkeypatch.chdir(designs)  # the trial named as in the model's comments
    found = identify("identified_markov_trial.csv")
    model_text = (designs / "identified_markov.csv").read_text()
    assert f"#   sha256:     {shipped.sha256}" in model_text
    model = read_markov_csv(model_text, outputs=1, inputs=1, name="identified_markov.csv", path="plant.markov")
    # Least squares through LAPACK's SVD: the same numbers up to the last bits of another BLAS.
    np.testing.assert_allclose(model, found.markov, rtol=1e-9, atol=1e-15)
    assert found.csv_text().splitlines()[:len(found.comments())] == model_text.splitlines()[:len(found.comments())]


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------

def test_a_trial_without_an_input_column_is_refused(tmp_path):
    path = write_signals_csv(tmp_path / "TRIAL.csv", [0, 1, 2, 3], {"y": [0, 1, 2, 3], "u_fb": [1, 0, 1, 0]})
    with pytest.raises(TrialFileError, match=r"TRIAL\.csv: expected an input column: u \(or u1, u2, \.\.\.; the total "
                                             r"plant input, to identify the plant u -> y\) or u_ff .* got neither; the "
                                             r"header has t, y, u_fb$"):
        identify(path)


def test_a_non_uniform_time_grid_is_refused_and_jitter_within_the_tolerance_is_not(tmp_path):
    t = DT * np.arange(800)
    t[400:] += 0.5 * DT  # one step of 1.5 dt
    with pytest.raises(TrialFileError, match=r"TRIAL\.csv: column 't': expected a uniform time grid \(steps within "
                                             r"0\.1 % of their mean 0\.0100063 s\), got a step of 0\.015 s from row 400 "
                                             r"to row 401$"):
        identify(_open_loop_trial(tmp_path / "TRIAL.csv", t=t))
    jitter = DT * np.arange(800) + np.random.default_rng(2).uniform(-2e-6, 2e-6, 800) * DT  # +-0.0002 % of dt
    assert identify(_open_loop_trial(tmp_path / "jitter.csv", t=jitter)).dt == pytest.approx(DT, rel=1e-6)


def test_the_feed_forward_is_the_input_when_u_is_absent(tmp_path):
    found = identify(_open_loop_trial(tmp_path / "TRIAL.csv", column="u_ff"))
    assert found.input_name == "u_ff" and found.estimate.delay == 2


@pytest.mark.parametrize("options, error, pattern", [
    ({"parameters": 900}, TrialFileError, r"TRIAL\.csv: too few samples: 800 recorded, need more than parameters \* "
                                          r"inputs = 900 .* \(input 'u'\)$"),
    ({"parameters": 0}, SpecError, r"^parameters: expected a positive integer, got 0$"),
    ({"confidence": 1.5}, SpecError, r"^confidence: expected a number in \(0, 1\), got 1\.5$"),
])
def test_options_and_data_that_cannot_give_a_model(tmp_path, options, error, pattern):
    with pytest.raises(error, match=pattern):
        identify(_open_loop_trial(tmp_path / "TRIAL.csv"), **options)


def test_an_input_that_does_not_excite_is_refused(tmp_path):
    path = write_signals_csv(tmp_path / "TRIAL.csv", DT * np.arange(100), {"y": np.ones(100), "u": np.zeros(100)})
    with pytest.raises(TrialFileError, match=r"TRIAL\.csv: the input is not exciting enough: .* \(input 'u'\)$"):
        identify(path)


def test_a_regressor_beyond_the_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(identify_module, "MAX_REGRESSOR_ENTRIES", 10_000)
    with pytest.raises(SpecError, match=r"^parameters: expected a least-squares regressor of at most 10000 numbers, "
                                        r"got 800 samples x 200 parameters x 1 input\(s\); ask for at most 12 "
                                        r"parameters"):
        identify(_open_loop_trial(tmp_path / "TRIAL.csv"))


def test_a_bad_trial_file_is_a_trial_file_error(tmp_path):
    (tmp_path / "TRIAL.csv").write_text("t,u\n0,1\n1,2\n")
    with pytest.raises(TrialFileError, match=r"TRIAL\.csv: header \(line 1\): expected a column 'y'"):
        identify(tmp_path / "TRIAL.csv")
