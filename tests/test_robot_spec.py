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

from optilc import cli, spec
from optilc.design import robot as robot_design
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
        built = robot_design.build(spec.load(path))
        assert built.plant.n == n
        assert tuple(law.name for law in built.laws) == laws
    built = robot_design.build(spec.load(THREE_DOF))
    assert built.trajectory.samples == 16001 and built.trials == 5
    np.testing.assert_allclose(built.disturbance[1000], [0.3 * np.sin(0.8), 0.2 * np.sin(1.2), 0.1 * np.sin(2.0)])
    np.testing.assert_allclose(built.L, np.diag([30.0, 15.0, 4.0]))
    np.testing.assert_allclose(built.plant.theta[:3], [np.sqrt(2 * np.e) * 1.0, 3.0, 2.0])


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
        robot_design.build(_load(_robot(**changes)))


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
def one_dof_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot") / "report"
    assert cli.main(["design", str(ONE_DOF), "--out", str(out), "--quiet"]) == 0
    return out


def test_summary_json_has_the_design_keys_and_schemes(one_dof_report):
    summary = json.loads((one_dof_report / "summary.json").read_text(encoding="utf-8"))
    assert {"optilc_version", "spec_name", "spec_sha256", "design", "verification", "schemes"} <= set(summary)
    assert summary["spec_name"] == "stribeck-1dof-pdilc"
    assert set(summary["schemes"]) == {"pd_ilc", "ailc", "ailc_baseline"}
    assert summary["design"] == summary["schemes"]["pd_ilc"]["design"]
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
    for text in ("Schemes compared", "Error norms per trial", "Final-trial joint errors", "Torque components",
                 "Friction parameter estimates", "Trial energy V^j", "Arm parameters", "Step-halving check",
                 "rotor inertia (kg m^2)"):
        assert text in html, text
    assert html.count("<svg") >= 6
    assert "<script" not in html
