"""Robot specs (plant.kind: planar_manipulator), comparison mode, report and summary.json.

Spec errors name their key path (STYLE.md, Errors); the report and summary.json are written by
the real CLI on the 1-link design (designs/stribeck_1dof_pdilc.yaml, ~3 s).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from optilc import cli, design, spec
from optilc.errors import SpecError

REPO = Path(__file__).resolve().parents[1]
ONE_DOF = REPO / "designs" / "stribeck_1dof_pdilc.yaml"
THREE_DOF = REPO / "designs" / "robot_ailc_3dof.yaml"
EXAMPLE = REPO / "designs" / "example_5_1.yaml"


def _load(data: dict):
    return spec.loads(yaml.safe_dump(data, sort_keys=False))


def _robot(**changes) -> dict:
    data = yaml.safe_load(ONE_DOF.read_text(encoding="utf-8"))
    for key, value in changes.items():
        *parents, last = key.split(".")
        target = data
        for part in parents:
            target = target[int(part)] if isinstance(target, list) else target[part]
        if value is None:
            del target[last]
        else:
            target[last] = value
    return data


def test_robot_designs_load_and_build():
    for path, n, laws in ((THREE_DOF, 3, ("ailc", "ailc_baseline", "pd_ilc")),
                          (ONE_DOF, 1, ("pd_ilc", "ailc", "ailc_baseline"))):
        loaded = spec.load(path)
        built = design.build(loaded)
        assert built.loop.plant.arm.n == n
        assert (built.law.name, *(item.law for item in loaded.compare)) == laws
    built = design.build(spec.load(THREE_DOF))
    assert built.trajectory.samples == 16001 and built.trials == 5 and built.reference.shape == (16001, 3)
    # The spec's torque d of M q'' + ... + d = u is the loop's input disturbance -d.
    np.testing.assert_allclose(built.disturbances.input[1000],
                               [-0.3 * np.sin(0.8), -0.2 * np.sin(1.2), -0.1 * np.sin(2.0)])
    np.testing.assert_allclose(built.loop.feedback.L, np.diag([30.0, 15.0, 4.0]))
    np.testing.assert_allclose(built.loop.plant.arm.theta[:3], [np.sqrt(2 * np.e) * 1.0, 3.0, 2.0])
    np.testing.assert_allclose(built.loop.plant.x0, np.r_[built.reference[0], built.reference_rate[0]])
    assert built.actual_loop is None and built.plant_set is None


def test_robot_spec_takes_actuator_limits():
    built = design.build(_load(_robot(actuator={"lower": -3.0, "upper": 3.0})))
    assert built.loop.actuator is not None and built.loop.actuator.upper.tolist() == [3.0]
    history = built.run()
    assert np.max(np.abs(history.trials[0].u_applied)) <= 3.0 + 1e-12


def test_robot_spec_takes_an_actual_arm_and_a_set_of_arms():
    heavier = {"kind": "planar_manipulator", "masses": [2.4], "lengths": [0.5], "rotor_inertia": [0.2],
               "friction": [{"fbrk": 2.0, "fc": 1.5, "f": 0.8, "vst": 0.1, "vcoul": 0.05}]}
    lighter = {**heavier, "masses": [1.6]}
    built = design.build(_load(_robot(**{"verify.actual": heavier, "uncertainty": {
        "kind": "vertices", "plants": [heavier, lighter], "samples": 3, "seed": 2}})))
    assert built.actual_loop.plant.arm.masses == (2.4,)
    assert built.actual_loop.plant.substeps == built.loop.plant.substeps
    drawn = [loop.plant.arm.masses[0] for loop in built.plant_set.drawn]
    assert drawn[:2] == [2.4, 1.6] and len(drawn) == 5
    assert all(1.6 <= mass <= 2.4 for mass in drawn[2:])  # convex combinations of the two arms
    assert built.plant_set.covered == () and not built.plant_set.proof


@pytest.mark.parametrize("changes, pattern", [
    ({"verify.actual": {"kind": "transfer_function", "num": [1], "den": [1, 1], "dt": 0.001}},
     r"^verify\.actual\.kind: expected an arm \(kind planar_manipulator\)"),
    ({"verify.actual": {"kind": "planar_manipulator", "masses": [1.0, 1.0], "lengths": [0.5, 0.5]}},
     r"^verify\.actual\.masses: expected 1 entries, one per link of the design arm"),
    ({"verify.actual": {"kind": "planar_manipulator", "masses": [1.0], "lengths": [0.5], "disturbance": "1"}},
     r"^verify\.actual\.disturbance: the torque disturbance belongs to the task"),
    ({"uncertainty": {"kind": "multiplicative", "sigma_m": 0.1}},
     r"^uncertainty\.kind: the plant set of a planar_manipulator design is a list of arms"),
    ({"verify.noise": {"output_std": 0.001, "runs": 5}}, r"^verify\.noise\.runs: this study predicts with a linear"),
    ({"verify.delay_study": {"delays": [1, 2]}}, r"^verify\.delay_study: this study predicts"),
    ({"structure": "prefilter"}, r"^structure: a robot learns the feed-forward torque u_l"),
    ({"verify.actual": {"kind": "planar_manipulatr", "masses": [1.0], "lengths": [0.5]}},
     r"^verify\.actual\.kind: expected one of .*'planar_manipulator', got 'planar_manipulatr'; did you mean"),
    ({"uncertainty": {"kind": "vertices", "plants": [{"kind": "arm", "masses": [1.0]}]}},
     r"(^|\s)uncertainty\.plants\[0\]\.kind: expected one of 'transfer_function', 'state_space', "
     r"'planar_manipulator', got 'arm'"),
])
def test_robot_spec_refuses_what_needs_a_linear_law(changes, pattern):
    with pytest.raises(SpecError, match=pattern):
        design.build(_load(_robot(**changes)))


@pytest.mark.parametrize("changes, pattern", [
    ({"learning": {"law": "p_type", "eta": 1.0}}, r"^learning\.law: a planar_manipulator plant needs a robot law"),
    ({"compare": [{"law": "ailc"}, {"law": "q_filter", "q_filter": {"cutoff": 0.5}, "gp": 1.0}]},
     r"^compare\[1\]\.law: a planar_manipulator plant needs a robot law"),
    ({"compare": [{"law": "pdilc"}]}, r"compare\[0\]\.law: expected one of .*'pd_ilc'"),
    ({"compare": [{"law": "pd_ilc"}]}, r"compare\[0\]\.law: expected each law once"),
    ({"plant.friction": [{"fc": 1.0}, {"fc": 1.0}]}, r"^plant\.friction: expected 1 entries"),
    ({"plant.friction": [{"fbrk": 1.0, "fc": 1.5}]}, r"^plant\.friction\[0\]\.fbrk: expected a breakaway torque"),
    ({"plant.friction": [{"vcoul": 0}]}, r"^plant\.friction\[0\]\.vcoul: expected a number > 0"),
    ({"plant.friction": [{"fcc": 1.0}]}, r"^plant\.friction\[0\]\.fcc: unknown key"),
    ({"plant.lengths": [0.5, 0.4]}, r"^plant\.lengths: expected 1 entries"),
    ({"plant.masses": []}, r"^plant\.masses: expected a non-empty list"),
    ({"task.waypoints": [[0.0, 0.0], [1.0, 1.0]]}, r"^task\.waypoints: expected waypoints of 1 joint angles"),
    ({"task.move_times": [2]}, r"^task\.move_times: expected 2 move times"),
    ({"task.move_times": [2, 2.0005]}, r"^task\.dt: expected a total duration"),
    ({"task.substeps": 0}, r"^task\.substeps: expected a number >= 1"),
    ({"task.integrator": "euler"}, r"^task\.integrator: expected one of 'rk4'"),
    ({"task.speed": 1}, r"^task\.speed: unknown key.*valid keys: dt, waypoints"),
    ({"feedback": None}, r"^feedback: a planar_manipulator plant needs PD feedback"),
    ({"feedback.a": -1}, r"^feedback\.a: expected a number > 0"),
    ({"feedback.L": -5}, r"^feedback\.L: expected a symmetric positive definite gain"),
    ({"learning.beta": 1.5}, r"^learning\.beta: expected a number <= 1"),
    ({"compare.0.gamma": [1.0, 2.0]}, r"^compare\[0\]\.gamma: expected 1, 3 or 3 adaptation gains"),
    ({"compare.0.theta0": [1.0, 2.0]}, r"^compare\[0\]\.theta0: expected 3 initial estimates"),
    ({"plant.disturbance": "sin(t"}, r"^plant\.disturbance"),
    ({"plant.disturbance": ["1/(t-1)"]}, r"^plant\.disturbance"),
    ({"task": {"samples": 10, "reference": 1.0}}, r"^task\.waypoints: a planar_manipulator plant needs a robot motion"),
])
def test_bad_robot_spec_names_the_key(changes, pattern):
    with pytest.raises(SpecError, match=pattern):
        design.build(_load(_robot(**changes)))


def test_lti_spec_with_a_robot_law_or_section_is_an_error():
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    with pytest.raises(SpecError, match=r"^learning\.law: the robot law 'ailc' needs plant\.kind: planar_manipulator"):
        _load({**data, "learning": {"law": "ailc"}})
    with pytest.raises(SpecError, match=r"^feedback\.kind: the robot PD feedback"):
        _load({**data, "feedback": {"kind": "pd", "L": 1.0, "a": 1.0}})
    with pytest.raises(SpecError, match=r"^task\.waypoints: a robot motion"):
        _load({**data, "task": {"waypoints": [[0], [1]], "move_times": [1]}})
    with pytest.raises(SpecError, match=r"^compare\[0\]\.law: the robot law 'pd_ilc' needs plant\.kind"):
        _load({**data, "compare": [{"law": "pd_ilc"}]})


def test_lti_task_errors_keep_their_paths():
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    del data["task"]["samples"]
    with pytest.raises(SpecError, match=r"(^|\s)task\.samples: required key is missing"):
        _load(data)


def test_validate_command_accepts_robot_specs(capsys):
    assert cli.main(["validate", str(ONE_DOF)]) == 0
    assert "1-link arm, pd_ilc, ailc, ailc_baseline learning, 5001 samples, 10 trials" in capsys.readouterr().err


@pytest.fixture(scope="module")
def one_dof_report(shipped_reports):
    """The report of designs/stribeck_1dof_pdilc.yaml, designed once per session (conftest.py)."""
    assert shipped_reports.codes[ONE_DOF.stem] == 0, shipped_reports.stderr[ONE_DOF.stem]
    return shipped_reports[ONE_DOF.stem]


def test_summary_json_has_the_design_keys_and_schemes(one_dof_report):
    summary = json.loads((one_dof_report / "summary.json").read_text(encoding="utf-8"))
    assert {"optilc_version", "spec_name", "spec_sha256", "design", "verification", "schemes"} <= set(summary)
    assert summary["spec_name"] == "stribeck-1dof-pdilc"
    assert set(summary["schemes"]) == {"pd_ilc", "ailc", "ailc_baseline"}
    # One summary for all plants: the primary law at the top level and in schemes, as for LTI designs.
    primary = summary["schemes"]["pd_ilc"]
    assert summary["design"]["law"] == primary["design"]["law"] == "pd_ilc"
    assert summary["design"]["beta"] == primary["design"]["beta"]
    assert summary["verification"]["error_norm"] == primary["verification"]["error_norm"]
    assert summary["design"]["certificate"]["kind"] == primary["design"]["certificate"]["kind"] == "none"
    assert summary["schemes"]["ailc"]["design"]["certificate"]["kind"] == "lyapunov"
    assert summary["schemes"]["ailc"]["design"]["certificate"]["energy_non_increasing"] is True
    for name, scheme in summary["schemes"].items():
        assert scheme["design"]["law"] == name
        certificate = scheme["design"]["certificate"]
        assert certificate["spectral_radius"] is None and certificate["max_singular_value"] is None
        assert certificate["robust"] is None and certificate["plants"] == 1
        verification = scheme["verification"]
        assert verification["trials"] == 10
        for key in ("error_norm", "error_rms", "error_max", "feedback_norm", "trial_energy"):
            assert len(verification[key]) == 11, key
        # error_rms and error_norm of the same trial: norm = rms * sqrt(N n), N = 5001, n = 1.
        np.testing.assert_allclose(verification["error_norm"], np.array(verification["error_rms"]) * np.sqrt(5001),
                                   rtol=1e-12)
    assert summary["schemes"]["ailc"]["verification"]["theta_true"] == pytest.approx(
        [np.sqrt(2 * np.e) * 0.5, 1.5, 0.8])
    assert summary["integration"]["passed"] is True
    assert summary["arm"]["rotor_inertia"] == [0.2]


def test_report_shows_the_comparison(one_dof_report):
    html = (one_dof_report / "report.html").read_text(encoding="utf-8")
    for text in ("Comparison of learning laws", "Error 2-norm per trial, every law", "Final-trial joint errors",
                 "Torque components", "Friction parameter estimates", "Trial energy V^j", "Arm parameters",
                 "Step-halving check", "rotor inertia (kg m^2)", "Verification on the design model",
                 "composite energy"):
        assert text in html, text
    assert html.count("<svg") >= 6
    assert "<script" not in html


def test_robot_design_on_an_actual_arm_and_a_set_of_arms(tmp_path):
    """One pipeline: a robot spec runs on verify.actual and on the arms of its set, like any spec."""
    arm = {"kind": "planar_manipulator", "lengths": [0.5], "rotor_inertia": [0.2],
           "friction": [{"fbrk": 2.0, "fc": 1.5, "f": 0.8, "vst": 0.1, "vcoul": 0.05}]}
    data = _robot(**{"verify.trials": 2, "verify.actual": {**arm, "masses": [2.4]},
                     "uncertainty": {"kind": "vertices", "plants": [{**arm, "masses": [1.6]}, {**arm, "masses": [2.4]}],
                                     "samples": 1, "seed": 3},
                     "task.waypoints": [[0.0], [0.5]], "task.move_times": [0.5], "task.dwell_times": [0.05, 0.05]})
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    out = tmp_path / "report"
    assert cli.main(["design", str(path), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    actual = summary["verification"]["actual"]
    assert actual is not None and len(actual["error_norm"]) == 3
    # The heavier actual arm tracks differently from the design arm: a real second run.
    assert actual["error_norm"][0] != summary["verification"]["error_norm"][0]
    assert summary["verification"]["set"]["plants"] == 3
    assert summary["design"]["certificate"]["robust"] is False
    html = (out / "report.html").read_text(encoding="utf-8")
    for text in ("Verification on the actual plant", "Verification on plants drawn from the set",
                 "verified by the trials only", "Trial energy V^j"):
        assert text in html, text


#: The 3-link arm of designs/robot_ailc_3dof.yaml without its rotor inertia (stiff: Stribeck friction
#: with vcoul = 0.05 rad/s against the bare links' small inertia), on one 1.5 s move (2,001 samples).
STIFF_ARM = """
name: robot-stiff-no-rotor
plant:
  kind: planar_manipulator
  masses: [5.0, 3.0, 1.0]
  lengths: [0.35, 0.30, 0.20]
  com: [0.175, 0.15, 0.10]
  inertia: [0.051, 0.0225, 0.00333]
  friction:
    - {fbrk: 4.0, fc: 3.0, f: 2.0, vst: 0.1, vcoul: 0.05}
    - {fbrk: 3.0, fc: 2.0, f: 1.5, vst: 0.1, vcoul: 0.05}
    - {fbrk: 1.5, fc: 1.0, f: 0.5, vst: 0.1, vcoul: 0.05}
  disturbance: ["0.3*sin(0.8*t)", "0.2*sin(1.2*t)", "0.1*sin(2*t)"]
feedback: {kind: pd, L: [30, 15, 4], a: 10}
task:
  dt: 0.001
  waypoints: [[0.0, 0.0, 0.0], [0.9, -1.8, 0.9]]
  move_times: [1.5]
  dwell_times: [0.2, 0.3]
learning: {law: ailc, beta: 0.5, gamma: 200}
verify: {trials: 2}
"""


def test_stiff_arm_without_rotor_inertia_chooses_its_sub_steps_and_passes_the_check(tmp_path):
    """substeps left out (auto): 1 -> 2 and 2 -> 4 change q by more than 1e-5 rad, 4 -> 8 by ~3.5e-7: auto takes 4."""
    loaded = spec.loads(STIFF_ARM)
    assert loaded.task.substeps == "auto"
    built = design.build(loaded)
    assert built.loop.plant.substeps == 4
    path = tmp_path / "stiff.yaml"
    path.write_text(STIFF_ARM, encoding="utf-8")
    out = tmp_path / "report"
    assert cli.main(["design", str(path), "--out", str(out), "--quiet"]) == 0
    integration = json.loads((out / "summary.json").read_text(encoding="utf-8"))["integration"]
    assert integration["substeps"] == 4 and integration["substeps_auto"] is True
    assert integration["passed"] is True and integration["step_halving_max_change"] < 1e-5
    assert "task.substeps: auto" in (out / "report.html").read_text(encoding="utf-8")
    # The same arm at an explicit single sub-step fails the check (what auto saves the engineer from).
    from optilc.design.robot import choose_substeps

    with pytest.raises(SpecError, match=r"^task\.substeps: auto: even 1 RK4 sub-steps per sample change q by "
                                        r"[0-9.e-]+ rad at 2 on trial 0 \(expected < 1e-05 rad\)"):
        choose_substeps(built.loop, built.law, trajectory=built.trajectory,
                        input_disturbance=built.disturbances.input, largest=1)


@pytest.mark.parametrize("value, pattern", [
    ("fast", r"^task\.substeps: expected an integer number of RK4 sub-steps 1-1000, or auto, got 'fast'"),
    (1001, r"^task\.substeps: expected a number >= 1 and <= 1000"),
    (True, r"^task\.substeps: expected an integer"),
])
def test_substeps_is_an_integer_or_auto(value, pattern):
    with pytest.raises(SpecError, match=pattern):
        _load(_robot(**{"task.substeps": value}))
