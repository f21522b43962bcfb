"""scripts/compare_designs.py: the summary.json comparison that proves a refactor changed nothing."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("compare_designs", REPO / "scripts" / "compare_designs.py")
compare_designs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_designs)

BEFORE = {"design": {"certificate": {"spectral_radius": 0.273, "plants": 3}, "law": "target"},
          "verification": {"error_norm": [1.0, 0.5, 0.25], "trial_seconds": [0.1, 0.2, 0.1]},
          "date": "2026-12-17T09:44:06+00:00", "spec_path": "designs/x.yaml"}


def _changed(**changes):
    after = json.loads(json.dumps(BEFORE))
    for key, value in changes.items():
        *parents, last = key.split(".")
        target = after
        for part in parents:
            target = target[part]
        target[last] = value
    return compare_designs.differences(BEFORE, after, rtol=1e-12, atol=1e-12)


def test_equal_up_to_the_tolerance_and_the_ignored_keys():
    assert _changed() == []
    assert _changed(**{"design.certificate.spectral_radius": 0.273 * (1 + 1e-14)}) == []
    assert _changed(date="2027-01-01", **{"verification.trial_seconds": [9.0, 9.0, 9.0]}) == []


def test_a_number_beyond_the_tolerance_is_a_difference():
    found = _changed(**{"verification.error_norm": [1.0, 0.5, 0.25 * (1 + 1e-9)]})
    assert found == [".verification.error_norm[2]: 0.25 -> 0.25000000025"]


def test_lost_added_and_reshaped_values_are_found():
    after = json.loads(json.dumps(BEFORE))
    del after["design"]["law"]
    after["design"]["structure"] = "feedforward"
    after["verification"]["error_norm"].append(0.1)
    found = compare_designs.differences(BEFORE, after, rtol=1e-12, atol=1e-12)
    assert ".design.law: removed" in found and ".design.structure: added" in found
    assert ".verification.error_norm: length 3 -> 4" in found


def test_compare_counts_designs_that_differ(tmp_path, capsys):
    for folder, value in (("before", 0.273), ("after", 0.274)):
        (tmp_path / folder / "x").mkdir(parents=True)
        data = json.loads(json.dumps(BEFORE))
        data["design"]["certificate"]["spectral_radius"] = value
        (tmp_path / folder / "x" / "summary.json").write_text(json.dumps(data))
    assert compare_designs.compare(tmp_path / "before", tmp_path / "after", ["x"], rtol=1e-12, atol=1e-12) == 1
    assert "x: 1 difference(s)" in capsys.readouterr().out


def test_a_design_that_fails_on_one_side_is_a_difference(tmp_path, capsys):
    for folder in ("before", "after"):
        (tmp_path / folder / "x").mkdir(parents=True)
        (tmp_path / folder / "x" / "summary.json").write_text(json.dumps(BEFORE))
    assert compare_designs.compare(tmp_path / "before", tmp_path / "after", ["x"], rtol=1e-12, atol=1e-12,
                                   codes=({"x": 0}, {"x": 1})) == 1
    assert "x: exit 0 before, 1 after" in capsys.readouterr().out
    assert compare_designs.compare(tmp_path / "before", tmp_path / "after", ["x"], rtol=1e-12, atol=1e-12,
                                   codes=({"x": 2}, {"x": 2})) == 0
