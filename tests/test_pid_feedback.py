"""PID feedback (``feedback: {kind: pid}``, optilc.models.pid) and expression entries of state-space matrices.

Identities, not regression numbers: the discrete PID is python-control's discretisation of the
same K(s) written out independently; the parallel and series forms of one controller agree; a
design with a PID certifies exactly like the same K(s) given as a transfer function; text
entries of A, B, C, D give the numeric matrices exactly.
"""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest
import yaml

from optilc import certify, design, spec
from optilc.errors import SpecError
from optilc.models.pid import from_pid_spec, parallel_pid, series_pid
from optilc.simulation.problem import LearningProblem

EXAMPLE = Path(__file__).resolve().parents[1] / "designs" / "example_5_1.yaml"

DT = 1.5  # s, the example's sample time (designs/example_5_1.yaml)
PARALLEL = {"kp": 1.2, "ki": 0.3, "kd": 0.4, "tf": 0.5}


def _spec_text(**sections) -> str:
    """designs/example_5_1.yaml with some top-level sections replaced."""
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    data.update(sections)
    return yaml.safe_dump(data, sort_keys=False)


def _build(**sections):
    return design.build(spec.loads(_spec_text(**sections)))


def _markov(system, count: int = 40) -> np.ndarray:
    """h_0 = D, h_k = C A^(k-1) B of a discrete SISO system, k < count."""
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (system.A, system.B, system.C, system.D))
    out, x = [d[0, 0]], b
    for _ in range(count - 1):
        out.append((c @ x)[0, 0] if a.size else 0.0)
        x = a @ x if a.size else x
    return np.array(out)


def _k_parallel(kp, ki, kd, tf):
    """K(s) = kp + ki/s + kd s/(tf s + 1) by python-control's own arithmetic (independent of optilc)."""
    s = control.tf("s")
    return kp + ki / s + kd * s / (tf * s + 1)


# ---------------------------------------------------------------------------------------------
# The discrete controller is the discretised K(s)
# ---------------------------------------------------------------------------------------------

@pytest.mark.filterwarnings("ignore:the closed loop .* is unstable")  # the negative gains' loop: K only matters
@pytest.mark.parametrize("method", ["zoh", "tustin", "foh"])
@pytest.mark.parametrize("gains", [PARALLEL, {"kp": 2.0}, {"kp": 0.5, "ki": 0.2}, {"kp": 1.0, "kd": 0.3, "tf": 0.1},
                                   {"ki": 0.7}, {"kp": -1.0, "ki": -0.1, "kd": -0.2, "tf": 0.05}],
                         ids=["pid", "p", "pi", "pd", "i", "negative"])
def test_discrete_pid_is_c2d_of_the_continuous_k(gains, method):
    built = _build(feedback={"kind": "pid", **gains, "method": method})
    full = {"kp": 0.0, "ki": 0.0, "kd": 0.0, "tf": 0.0} | gains
    reference = control.c2d(control.ss(_k_parallel(**full)), DT, method=method)
    expected, got = _markov(reference), _markov(built.loop.feedback.system)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    # No state for an absent term: an integrator for ki, a filter for kd.
    assert built.loop.feedback.nx == (full["ki"] != 0) + (full["kd"] != 0)
    assert built.loop.feedback.dt == DT


def test_tustin_pid_matches_the_continuous_response_at_low_frequency():
    """Tustin maps s to (2/dt)(z-1)/(z+1): at w dt = 0.01 the relative error is O((w dt)^2) ~ 1e-5 (< 1e-4)."""
    dt = 0.01  # s
    pid = from_pid_spec(spec.PidFeedbackSpec(kind="pid", **PARALLEL, method="tustin"), dt=dt, name="feedback",
                        path="feedback")
    w = np.array([1e-4, 1e-3, 1e-2]) / dt  # rad/s: w dt <= 0.01
    continuous = _k_parallel(**PARALLEL)(1j * w)
    discrete = pid.system(np.exp(1j * w * dt))
    np.testing.assert_allclose(discrete, continuous, rtol=1e-4)


# ---------------------------------------------------------------------------------------------
# Parallel and series forms
# ---------------------------------------------------------------------------------------------

SERIES = {"kp": 0.8, "ti": 2.0, "td": 0.5, "n": 5.0}


def _parallel_of(kp, ti, td, n):
    """The parallel gains of a series PID (expand both over s (tf s + 1); optilc.models.pid docstring)."""
    tf = td / n
    kp_parallel = kp * (1 + (td - tf) / ti)  # ti = inf: no integral factor
    return {"kp": kp_parallel, "ki": kp / ti, "kd": kp * td - kp_parallel * tf, "tf": tf}


def test_series_polynomials_are_the_closed_form():
    kp, ti, td, n = SERIES.values()
    num, den = series_pid(**SERIES)
    np.testing.assert_allclose(num, kp * np.array([ti * td, ti + td, 1.0]), rtol=1e-15)
    np.testing.assert_allclose(den, [ti * td / n, ti, 0.0], rtol=1e-15)
    num, den = parallel_pid(**PARALLEL)
    kp, ki, kd, tf = PARALLEL.values()
    np.testing.assert_allclose(num, [kp * tf + kd, kp + ki * tf, ki], rtol=1e-15)
    np.testing.assert_allclose(den, [tf, 1.0, 0.0], rtol=1e-15)


@pytest.mark.parametrize("method", ["zoh", "tustin"])
@pytest.mark.parametrize("series", [SERIES, {"kp": 0.8, "ti": 2.0}, {"kp": 0.8, "td": 0.5, "n": 5.0}, {"kp": 0.8}],
                         ids=["pid", "pi", "pd", "p"])
def test_series_and_parallel_forms_give_the_same_controller(series, method):
    full = {"ti": math.inf, "td": 0.0, "n": 1.0} | series
    parallel = _parallel_of(**full)
    parallel = {key: value for key, value in parallel.items() if value != 0}
    if "kd" not in parallel:
        parallel.pop("tf", None)
    from_series = _build(feedback={"kind": "pid", "form": "series", **series, "method": method}).loop.feedback
    from_parallel = _build(feedback={"kind": "pid", **parallel, "method": method}).loop.feedback
    expected = _markov(from_parallel.system)
    np.testing.assert_allclose(_markov(from_series.system), expected, rtol=1e-12,
                               atol=1e-12 * np.abs(expected).max())
    assert from_series.nx == from_parallel.nx
    assert "PID (series)" in from_series.description and "PID (parallel)" in from_parallel.description


# ---------------------------------------------------------------------------------------------
# A design with a PID certifies like the same K(s) as a transfer function
# ---------------------------------------------------------------------------------------------

def _certificate(built):
    return certify(built.law, LearningProblem(loop=built.loop, samples=built.t.size))


@pytest.mark.parametrize("feedback", [{"kind": "pid", **PARALLEL},
                                      {"kind": "pid", "form": "series", **SERIES, "method": "tustin"}],
                         ids=["parallel_zoh", "series_tustin"])
def test_pid_design_certificate_equals_the_transfer_function_one(feedback):
    if feedback.get("form") == "series":
        kp, ti, td, n = SERIES.values()
        num, den = list(kp * np.polymul([ti, 1], [td, 1])), list(np.polymul([ti, 0], [td / n, 1]))
    else:
        kp, ki, kd, tf = PARALLEL.values()
        num, den = [kp * tf + kd, kp + ki * tf, ki], [tf, 1, 0]
    as_tf = {"kind": "transfer_function", "num": [float(v) for v in num], "den": [float(v) for v in den],
             "domain": "continuous", "method": feedback.get("method", "zoh")}
    pid, tf = _build(feedback=feedback), _build(feedback=as_tf)
    pid_certificate, tf_certificate = _certificate(pid), _certificate(tf)
    assert pid_certificate.spectral_radius < 1  # a design that converges (not only one that builds)
    np.testing.assert_allclose(pid_certificate.spectral_radius, tf_certificate.spectral_radius, rtol=1e-12)
    np.testing.assert_allclose(pid_certificate.max_singular_value, tf_certificate.max_singular_value, rtol=1e-12)
    np.testing.assert_allclose(pid_certificate.first_markov, tf_certificate.first_markov, rtol=1e-12)


def test_pid_spec_keys_and_defaults():
    loaded = spec.loads(_spec_text(feedback={"kind": "pid", "kp": 1, "ki": 0.5}))
    assert (loaded.feedback.form, loaded.feedback.method, loaded.feedback.kd, loaded.feedback.tf) == \
        ("parallel", "zoh", None, None)


# ---------------------------------------------------------------------------------------------
# State-space entries given as expressions
# ---------------------------------------------------------------------------------------------

def _state_space(**matrices):
    return {"kind": "state_space", "B": [[0], [1]], "C": [[1, 0]], "dt": DT} | matrices


def test_expression_entries_give_exactly_the_numeric_matrices():
    numeric = _build(plant=_state_space(A=[[0, 1], [-100 / 1.5, -2 / 1.5]], D=[[0]])).loop.plant
    text = _build(plant=_state_space(A=[[0, 1], ["-100/1.5", "-2/1.5"]], D=[["0*pi"]])).loop.plant
    np.testing.assert_array_equal(text.continuous.A, numeric.continuous.A)
    for got, expected in zip(text.matrices, numeric.matrices):
        np.testing.assert_array_equal(got, expected)


def test_expression_entries_use_task_variables_in_plant_and_feedback():
    task = {"samples": 60, "reference": "sin(0.16*t)", "variables": {"stiffness": 100.0, "m": 1.5, "g": 0.4}}
    feedback_text = {"kind": "state_space", "A": [["1 - g"]], "B": [[1]], "C": [["g/2"]], "D": [["g"]]}
    feedback_numbers = {"kind": "state_space", "A": [[1 - 0.4]], "B": [[1]], "C": [[0.4 / 2]], "D": [[0.4]]}
    text = _build(plant=_state_space(A=[[0, 1], ["-stiffness/m", "-2/m"]], B=[[0], ["1/m"]]), feedback=feedback_text,
                  task=task)
    numbers = _build(plant=_state_space(A=[[0, 1], [-100.0 / 1.5, -2 / 1.5]], B=[[0], [1 / 1.5]]),
                     feedback=feedback_numbers, task=task)
    for part in ("plant", "feedback"):
        for got, expected in zip(getattr(text.loop, part).matrices, getattr(numbers.loop, part).matrices):
            np.testing.assert_array_equal(got, expected)
    # A generalisation case rebuilds with other values: the entries follow them.
    other = design.build(spec.loads(_spec_text(plant=_state_space(A=[[0, 1], ["-stiffness/m", "-2/m"]]), task=task)),
                         variables={"stiffness": 50.0})
    assert other.loop.plant.continuous.A[1, 0] == -50.0 / 1.5


def test_an_interval_set_rebuilds_text_entries_at_its_grid_points():
    task = {"samples": 60, "reference": "sin(0.16*t)", "variables": {"stiffness": 100.0}}
    built = _build(plant=_state_space(A=[[0, 1], ["-stiffness/1.5", "-2/1.5"]]), task=task,
                   uncertainty={"kind": "interval", "parameters": {"stiffness": [80, 120]}, "grid": 2, "samples": 0})
    entries = sorted(loop.plant.continuous.A[1, 0] for loop in built.plant_set.covered)
    assert entries == [-120 / 1.5, -80 / 1.5]


def test_the_json_schema_takes_pid_feedback_and_text_entries(capsys):
    """``optilc schema`` (what editors check specs with) accepts both and still refuses an unknown pid key."""
    import json

    import jsonschema

    from optilc import cli

    assert cli.main(["schema"]) == 0
    validator = jsonschema.Draft202012Validator(json.loads(capsys.readouterr().out))
    document = yaml.safe_load(_spec_text(plant=_state_space(A=[[0, 1], ["-100/1.5", "-2/1.5"]], D="0"),
                                         feedback={"kind": "pid", "form": "series", **SERIES}))
    assert not list(validator.iter_errors(document))
    document["feedback"]["kdd"] = 1
    assert list(validator.iter_errors(document))


# ---------------------------------------------------------------------------------------------
# Error paths
# ---------------------------------------------------------------------------------------------

PID_ERRORS = [
    ({"kd": "x"}, r"^feedback\.kd: expected a number"),
    ({"kd": math.inf}, r"^feedback\.kd: expected a finite number"),
    ({"kp": 1, "kd": 0.2}, r"^feedback\.tf: expected tf > 0 \(s\): kd = 0\.2 needs a derivative filter"),
    ({"kp": 1, "kd": 0.2, "tf": -0.1}, r"^feedback\.tf: "),
    ({"kp": 0, "ki": 0}, r"^feedback\.kp: expected at least one non-zero gain"),
    ({"kp": 1, "ti": 2}, r"^feedback\.ti: ti is a key of form: series; form: parallel takes kp, ki, kd, tf"),
    ({"form": "series", "kp": 1, "ki": 2}, r"^feedback\.ki: ki is a key of form: parallel"),
    ({"form": "series", "kp": 1, "ti": 0}, r"^feedback\.ti: "),
    ({"form": "series", "kp": 1, "ti": -2}, r"^feedback\.ti: "),
    ({"form": "series", "kp": 1, "td": 0.5}, r"^feedback\.n: expected a filter ratio n > 0: td = 0\.5 s"),
    ({"form": "series", "kp": 1, "td": 0.5, "n": 0}, r"^feedback\.n: "),
    ({"form": "series", "kp": 0, "ti": 2}, r"^feedback\.kp: expected a non-zero gain kp"),
    ({"form": "series", "ti": 2}, r"^feedback\.kp: expected the gain kp of the series form"),
    ({"form": "ideal", "kp": 1}, r"^feedback\.form: .*'parallel'.*'series'"),
    ({"kp": 1, "method": "rk4"}, r"^feedback\.method: "),
    ({"kp": 1, "dt": 1.5}, r"^feedback\.dt: "),
]


@pytest.mark.parametrize("keys, message", PID_ERRORS, ids=[m.split(":")[0].lstrip("^\\") + f"-{i}"
                                                          for i, (_, m) in enumerate(PID_ERRORS)])
def test_pid_errors_name_the_key(keys, message):
    with pytest.raises(SpecError, match=message):
        _build(feedback={"kind": "pid", **keys})


def test_pid_functions_check_their_arguments():
    with pytest.raises(SpecError, match=r"^feedback\.kd: expected a finite number"):
        parallel_pid(kp=1.0, kd=math.nan, tf=0.1)
    with pytest.raises(SpecError, match=r"^controller\.td: expected a derivative time td >= 0"):
        series_pid(kp=1.0, td=-1.0, path="controller")


STATE_SPACE_ERRORS = [
    ({"A": [[0, 1], ["-100/1.5", "-2/masss"]]}, r"^plant\.A\[1\]\[1\]: expected a constant expression .*unknown name"),
    ({"A": [[0, 1], ["-100/0", -2]]}, r"^plant\.A\[1\]\[0\]: expression '-100/0' gives a non-finite value"),
    ({"A": [[0, 1], ["__import__('os')", -2]]}, r"^plant\.A\[1\]\[0\]: expected a constant expression"),
    ({"A": [[0, 1], ["t", -2]]}, r"^plant\.A\[1\]\[0\]: .*unknown name 't'"),
    ({"A": [[0, 1], [True, -2]]}, r"^plant\.A: expected entry \[1\]\[0\] a finite number or an expression"),
    ({"A": [[0, 1], ["  ", -2]]}, r"^plant\.A: expected entry \[1\]\[0\] a number or an expression"),
    ({"A": [[0, 1], [-2]]}, r"^plant\.A: expected rows of equal length"),
    ({"A": [[0, 1], 3]}, r"^plant\.A: expected row \[1\] a non-empty list"),
    ({"A": [[0, 1], [-1, -2]], "C": [["1", "sqrt(-1)"]]}, r"^plant\.C\[0\]\[1\]: .*non-finite"),
    ({"A": [[0, 1], [-1, -2]], "D": [["x"]]}, r"^plant\.D\[0\]\[0\]: "),
]


@pytest.mark.parametrize("matrices, message", STATE_SPACE_ERRORS,
                         ids=[f"entry-{i}" for i in range(len(STATE_SPACE_ERRORS))])
def test_state_space_expression_errors_name_the_entry(matrices, message):
    with pytest.raises(SpecError, match=message):
        _build(plant=_state_space(**matrices))


def test_feedback_state_space_expression_error_names_the_entry():
    with pytest.raises(SpecError, match=r"^feedback\.B\[0\]\[0\]: "):
        _build(feedback={"kind": "state_space", "A": [[0.5]], "B": [["q"]], "C": [[1]]})
