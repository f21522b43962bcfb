"""Issue 15, item 4: numbers a design cannot compute with are an exit-1 error, never a traceback or a success.

Specs derived from designs/example_5_1.yaml through the real command, in process: a closed loop
whose Markov parameters overflow (plant or feedback gain 1e12, at two trial lengths), one whose
Markov parameters grow beyond what float64 resolves, an absurd sample time, an unstable actual
plant, a diverging law. ``validate`` refuses those that need no trial.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from optilc import cli, design, spec
from optilc.errors import NumericalFailure, SolverFailure
from optilc.models.lifted import check_markov, markov_parameters

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = (REPO / "designs" / "example_5_1.yaml").read_text(encoding="utf-8")
PLANT = "{kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}"


def edit(*pairs: tuple[str, str], text: str = EXAMPLE) -> str:
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new)
    return text


def failed(tmp_path: Path, capsys, text: str, command: str) -> str:
    """``optilc COMMAND`` in process: exit 1, one paragraph, no traceback, nothing written."""
    path = tmp_path / "spec.yaml"
    path.write_text(text, encoding="utf-8")
    extra = ["--out", str(tmp_path / "OUT"), "--quiet"] if command == "design" else []
    code = cli.main([command, str(path), *extra])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "Traceback" not in err and "RuntimeWarning" not in err, err
    assert err.splitlines()[-1].startswith("optilc: the design cannot be made: "), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.yaml"]
    return err


@pytest.mark.parametrize("text", [
    edit(("num: [1.8]", "num: [1.8e12]")),
    edit(("num: [9.55, -3.55]", "num: [9.55e12, -3.55e12]")),
    edit(("num: [1.8]", "num: [1.8e12]"), ("samples: 60", "samples: 300")),
], ids=["plant gain 1e12", "feedback gain 1e12", "plant gain 1e12, 300 samples"])
def test_overflowing_closed_loop_named_by_validate(tmp_path, capsys, text):
    err = failed(tmp_path, capsys, text, "validate")
    assert "the closed loop (u_ff -> y) is unstable: pole at -5.105e+11 (|z| > 1)" in err
    assert "overflow float64" in err


def test_unresolvable_unstable_loop_is_refused(tmp_path, capsys):
    """Feedback 10x too strong: pole -4.87; the trial's Markov parameters span 1e84, not a certificate."""
    err = failed(tmp_path, capsys, edit(("num: [9.55, -3.55]", "num: [95.5, -35.5]")), "design")
    assert "the closed loop (u_ff -> y) is unstable: pole at -4.873 (|z| > 1)" in err
    assert "beyond the 4.5e+15 float64 can resolve" in err and "shorten the trial to about 12 samples" in err


def test_short_trial_on_an_unstable_loop_is_defined():
    """The same loop over 8 samples: ILC is defined there; a warning names the pole, nothing is refused."""
    text = edit(("num: [9.55, -3.55]", "num: [95.5, -35.5]"), ("samples: 60", "samples: 8"))
    with pytest.warns(RuntimeWarning, match=r"unstable \(largest pole \|z\| = 4.873\)"):
        built = design.build(spec.loads(text, source_path=str(REPO / "designs" / "x.yaml")))
        assert np.all(np.isfinite(built.problem().markov))


def test_absurd_sample_time(tmp_path, capsys):
    err = failed(tmp_path, capsys, edit(("dt: 1.5}", "dt: 1e300}")), "validate")
    assert "Markov parameter h_1 is not finite" in err


def test_unstable_actual_plant_is_not_a_success(tmp_path, capsys):
    actual = "{kind: transfer_function, num: [1.8e12], den: {roots: [-1, -2, -9.5]}}"
    text = edit(("actual: null", f"actual: {actual}"), ("trials: 20", "trials: 2"))
    err = failed(tmp_path, capsys, text, "design")
    assert "is not finite from sample" in err and "the closed loop is unstable: pole at -5.105e+11" in err


def test_diverging_law_is_not_a_success(tmp_path, capsys):
    err = failed(tmp_path, capsys, edit(("eta: 9.2", "eta: 1e200"), ("trials: 20", "trials: 3")), "design")
    assert "the p_type law's update after trial" in err and "is not finite" in err


def test_markov_guards_at_the_model_layer():
    import control

    stable = control.tf([1.0], [1.0, -0.5], 1.0)
    assert check_markov(markov_parameters(stable, 50), stable, what="G") is None
    unstable = control.tf([1.0], [1.0, -2.0], 1.0)
    with pytest.raises(NumericalFailure, match=r"^G is unstable: pole at 2 \(\|z\| > 1\); its Markov parameters "
                                               r"overflow float64 from h_10\d\d on"):
        markov_parameters(unstable, 1100, what="G")
    markov = markov_parameters(unstable, 60)
    with pytest.raises(NumericalFailure, match="beyond the 4.5e[+]15 float64 can resolve"):
        check_markov(markov, unstable, what="G")
    assert issubclass(NumericalFailure, SolverFailure)  # the CLI's exit 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(check_markov(markov[:40], unstable, what="G"), [2.0])
