"""Comparison mode (``compare:``) and the non-linear design designs/nonlinear_valve_tank.yaml.

Checks: each scheme's trials equal a separate ``ilc.run`` of that law; Newton ILC converges
quadratically on the non-linear tank where P-type converges linearly; the gain bounds reported
for the design equal ``2 / g_h`` recomputed from the dense trial Jacobian; summary.json has the
``schemes`` object with the DESIGN.md keys per law; spec errors name their key path.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from optilc.analysis.certificate import certify
from optilc.analysis.nonlinear_gains import gain_bounds
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.simulation import experiment as ilc
from optilc.simulation.trial_map import TrialMap
from optilc.spec import load, loads
from optilc.studies.assessment import assess
from optilc.studies.comparison import compare_laws, trials_to_reach

DESIGN = Path(__file__).resolve().parents[1] / "designs" / "nonlinear_valve_tank.yaml"


@pytest.fixture(scope="module")
def tank():
    built = build(load(DESIGN))
    problem = ilc.LearningProblem(loop=built.loop, samples=built.t.size)
    certificate = certify(built.law, problem)
    history = ilc.run(built.loop, built.law, reference=built.reference, trials=built.trials,
                      disturbances=built.disturbances)
    schemes = compare_laws(built, primary_certificate=certificate, primary_history=history)
    return built, schemes


def test_schemes_are_the_primary_law_then_compare_entries(tank):
    built, schemes = tank
    assert [s.name for s in schemes] == ["p_type", "newton"]
    assert [s.path for s in schemes] == ["learning", "compare[0]"]
    # The Newton scheme's trials are exactly a separate run of that law.
    alone = ilc.run(built.loop, schemes[1].law, reference=built.reference, trials=built.trials,
                    disturbances=built.disturbances)
    np.testing.assert_array_equal(alone.error_norm, schemes[1].history.error_norm)
    # Trial 0 is the same for every scheme (no learning yet).
    assert schemes[0].history.error_norm[0] == schemes[1].history.error_norm[0]


def test_newton_converges_quadratically_and_p_type_linearly(tank):
    _, (p_type, newton) = tank
    e_p, e_n = p_type.history.error_norm, newton.history.error_norm
    # Measured: Newton 8.146, 0.982, 0.0949, 1.78e-3, 8.69e-7, 2.67e-13, then ~1e-15 (rounding).
    assert e_n[5] < 1e-12 * e_n[0]
    # Quadratic phase: e_{k+1} <= C e_k^2 with one C over trials 1..5 (C from 0.10 to 0.35 measured).
    ratios = e_n[2:6] / e_n[1:5] ** 2
    assert np.all(ratios < 1.0), ratios
    # P-type: linear convergence, the per-trial ratio stays between 0.3 and 0.8 (0.15 .. 0.74 measured
    # after the first trial), and it is far from Newton's accuracy after 10 trials.
    assert 1e-4 * e_p[0] < e_p[-1] < 2e-3 * e_p[0]
    assert np.all(e_p[1:] / e_p[:-1] < 0.8)
    # Newton is below 1e-6 of trial 0 at trial 4; P-type does not reach 1e-3 within 10 trials.
    assert trials_to_reach(e_n, 1e-6) == 4 and trials_to_reach(e_p, 1e-3) is None


def test_gain_bounds_equal_the_dense_jacobian_diagonal(tank):
    """g_h along trial 0 is the max of the trial Jacobian's first sub-diagonal (delay 1)."""
    built, (p_type, _) = tank
    trial_map = TrialMap(loop=built.loop, reference=built.reference)
    u0 = p_type.history.trials[3].u_ff
    J = trial_map.jacobian(u0)
    diagonal = np.diag(J, k=-1)  # dy(t+1)/du(t), t = 0..N-2
    bounds = gain_bounds(built.loop, [u0], reference=built.reference)
    assert abs(bounds.g_high - diagonal.max()) < 1e-12 * diagonal.max()
    assert abs(bounds.g_low - diagonal.min()) < 1e-12 * diagonal.max()
    assert abs(bounds.eta_range.high - 2 / diagonal.max()) < 1e-9 * bounds.eta_range.high
    # The design's eta = 20 is inside, with margin: 2/g_h ~ 122.
    assert 20 < bounds.eta_range.high


def test_design_cli_writes_schemes(tmp_path):
    out = tmp_path / "tank"
    result = subprocess.run([sys.executable, "-m", "optilc.cli", "design", str(DESIGN), "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["schemes"]) == {"p_type", "newton"}
    for name, scheme in summary["schemes"].items():
        assert scheme["design"]["law"] == name
        assert {"spectral_radius", "max_singular_value", "robust", "plants"} <= set(scheme["design"]["certificate"])
        verification = scheme["verification"]
        assert verification["trials"] == 10
        for key in ("error_norm", "error_rms", "error_max", "feedback_norm"):
            assert len(verification[key]) == 11
    # The primary law's verification is the DESIGN.md one.
    assert summary["schemes"]["p_type"]["verification"]["error_norm"] == summary["verification"]["error_norm"]
    assert summary["design"]["gain_bounds"]["sign_definite"] is True
    assert "gain bounds: g(t) in" in result.stderr
    html = (out / "report.html").read_text()
    assert "Comparison of learning laws" in html and "Non-linear gain bounds" in html


BASE = DESIGN.read_text()


@pytest.mark.parametrize("change, match", [
    (("  - {law: newton, beta: 1.0}", "  - {law: p_type, eta: 10}"),
     r"compare\[0\]\.law: expected each law once in learning and compare, got 'p_type' twice"),
    (("  - {law: newton, beta: 1.0}", "  - {law: newton, beta: 1.5}"), r"compare\[0\]\.beta: expected a number <= 1\.0, got 1\.5"),
    (("  - {law: newton, beta: 1.0}", "  - {law: newton, betta: 1.0}"), r"did you mean 'beta'"),
    (("verify:\n", "uncertainty: {kind: multiplicative, sigma_m: 0.1}\nverify:\n"), r"uncertainty: plant sets"),
    (("  - {law: newton, beta: 1.0}", "  - {law: ailc}"), r"compare\[0\]\.law: the robot law 'ailc' needs plant\.kind"),
])
def test_comparison_spec_errors(change, match):
    text = BASE.replace(*change)
    assert text != BASE
    with pytest.raises(SpecError, match=match):
        build(loads(text))


@pytest.mark.parametrize("beta", [1.0, 0.5])
def test_newton_as_the_primary_law(beta):
    """Newton's local certificate on the design model: M = (1 - beta) I exactly (structural delay)."""
    text = BASE.replace("learning: {law: p_type, eta: 20}", f"learning: {{law: newton, beta: {beta}}}").replace(
        "  - {law: newton, beta: 1.0}", "  - {law: p_type, eta: 20}")
    built = build(loads(text))
    problem = ilc.LearningProblem(loop=built.loop, samples=built.t.size, reference=built.reference,
                                  disturbances=built.disturbances)
    certificate = certify(built.law, problem)
    assert certificate.convergence.method == "local Jacobian (Newton)"
    assert abs(certificate.spectral_radius - (1 - beta)) < 1e-12
    assert np.allclose(certificate.convergence.eigenvalues, 1 - beta)
    assert "local" in certificate.statement
    history = ilc.run(built.loop, built.law, reference=built.reference, trials=4, disturbances=built.disturbances)
    assessment = assess(history, built.law, problem)
    # The prediction of a non-linear law is the design model itself: equal to the simulation here.
    np.testing.assert_array_equal(assessment.predicted_error_norm, history.error_norm)
    if beta == 0.5:
        # Damped Newton converges linearly at about 1 - beta near the solution (0.5 measured from trial 2 on).
        ratios = history.error_norm[1:] / history.error_norm[:-1]
        assert np.all(np.abs(ratios[1:] - 0.5) < 0.05), ratios


@pytest.mark.parametrize("entry, match", [
    ("  - {law: lifted, A: [[1.0, 0.0], [0.0, 1.0]]}", r"compare\[0\]\.A: expected shape \(59, 59\)"),
    ("  - {law: fir, taps_before: 3, taps_after: 3, frequencies: 8}", r"compare\[0\]\.frequencies: expected a number >= 16"),
])
def test_validate_builds_the_compared_laws(tmp_path, entry, match):
    """`optilc validate` builds every compared law, so its errors carry compare[i] paths (exit 2)."""
    spec = tmp_path / "bad.yaml"
    spec.write_text(BASE.replace("  - {law: newton, beta: 1.0}", entry))
    result = subprocess.run([sys.executable, "-m", "optilc.cli", "validate", str(spec)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert re.search(match, result.stderr), result.stderr


def test_validate_lists_every_law():
    result = subprocess.run([sys.executable, "-m", "optilc.cli", "validate", str(DESIGN)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "p_type, newton learning" in result.stderr


def test_trajectory_iterations_along_the_tank_trials(tank):
    """rho and ||I - J_k A|| at trial 0 from a finite-difference Jacobian of loop.simulate (not AD)."""
    from optilc.analysis.along_trials import trajectory_iterations

    built, (p_type, _) = tank
    problem = ilc.LearningProblem(loop=built.loop, samples=built.t.size, reference=built.reference,
                                  disturbances=built.disturbances)
    along = trajectory_iterations(built.law, problem, p_type.history)
    assert along.trials == (0, 2, 4, 6, 8, 10)
    u0 = p_type.history.trials[0].u_ff
    N, step = built.t.size, 1e-4  # % of valve opening; central differences (forward on the limit u = 0)
    J = np.empty((N, N))
    for j in range(N):
        plus, minus = u0.copy(), u0.copy()
        plus[j] += step
        minus[j] = max(minus[j] - step, 0.0)  # stay inside the valve's lower limit 0 (one-sided there)
        width = plus[j] - minus[j]
        J[:, j] = (built.loop.simulate(plus, built.reference).y[:, 0] - built.loop.simulate(minus, built.reference).y[:, 0]) / width
    window = J[1:, :N - 1]  # delay 1
    M = np.eye(N - 1) - 20.0 * window
    assert abs(np.linalg.norm(M, 2) - along.max_singular_value[0]) < 1e-4
    assert abs(np.max(np.abs(np.diag(M))) - along.spectral_radius[0]) < 1e-4  # triangular M
    # As the valve opens its gain falls, and the local rate worsens along the trials (0.670 -> 0.860).
    assert np.all(np.diff(along.spectral_radius) > 0) and along.spectral_radius[-1] < 1
    assert np.all(along.max_singular_value < 1)


@pytest.mark.parametrize("learning", ["{law: p_type, eta: 2}", "{law: q_filter, gp: 2, q_filter: {cutoff: 0.3}}"])
def test_trajectory_iterations_of_an_lti_ode_equal_the_certificate(learning):
    """For an LTI plant written as an ode, J_k = H at every trial: the numbers are the certificate's."""
    from optilc.analysis.along_trials import trajectory_iterations

    text = f"""
name: lti-ode
plant:
  kind: ode
  states: {{x1: x2, x2: "-2*x1 - 3*x2 + u"}}
  inputs: [u]
  outputs: {{y: x1}}
  dt: 0.1
  substeps: 5
feedback: {{kind: transfer_function, num: [2.0, -1.8], den: [1, -1]}}
task: {{samples: 40, reference: "1 - exp(-0.5*t)"}}
learning: {learning}
verify: {{trials: 3}}
"""
    built = build(loads(text))
    problem = ilc.LearningProblem(loop=built.loop, samples=40, reference=built.reference,
                                  disturbances=built.disturbances)
    history = ilc.run(built.loop, built.law, reference=built.reference, trials=3)
    along = trajectory_iterations(built.law, problem, history)
    certificate = certify(built.law, problem)
    np.testing.assert_allclose(along.spectral_radius, certificate.spectral_radius, rtol=0, atol=1e-9)
    np.testing.assert_allclose(along.max_singular_value, certificate.max_singular_value, rtol=0, atol=1e-9)
