"""delay_study(): gain sweeps per assumed delay against closed forms and numpy recomputations."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from scipy.linalg import toeplitz

from optilc import LearningProblem, spec
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.models.linear import from_transfer_function
from optilc.simulation.loop import TwoDofLoop
from optilc.studies.delay import DelayStudy, delay_study, delay_study_of_design
from tests.conftest import DESIGNS, zoh_markov

N = 60


def discrete_problem(num, den, samples=N):
    plant = from_transfer_function(num, den, dt=1.0, continuous=False)
    return LearningProblem(loop=TwoDofLoop(plant=plant), samples=samples)


def assumed_delay_matrix(h, delay, n):
    """H'_{ij} = h_{delay+i-j} (zero outside 0 <= index < len(h)), built with scipy's toeplitz."""
    h = np.asarray(h, dtype=float)
    column = np.array([h[delay + i] if delay + i < h.size else 0.0 for i in range(n)])
    row = np.array([h[delay - j] if 0 <= delay - j < h.size else 0.0 for j in range(n)])
    return toeplitz(column, row)


@pytest.fixture(scope="module")
def open_loop_5_1():
    # [SA] Example 5.1 plant 1.8/((s+1)(s+2)(s+9.5)), ZOH at 1.5 s, without feedback (u_ff -> y = G).
    plant = from_transfer_function([1.8], np.poly([-1, -2, -9.5]), dt=1.5, continuous=True)
    return LearningProblem(loop=TwoDofLoop(plant=plant), samples=N)


def test_true_delay_has_closed_form_range_and_curves(open_loop_5_1):
    # ILC-NOTES section 4 (5.19)-(5.21): with the true delay every eigenvalue of I - eta H is
    # 1 - eta h_1, so rho(eta) = |1 - eta h_1| and eta_max = 2/h_1 (h_1 = 0.0535, book value).
    h = zoh_markov([1.8], np.poly([-1, -2, -9.5]), 1.5, 2 * N)  # scipy cont2discrete, independent
    study = delay_study(open_loop_5_1, delays=[1], gains=41, eta=9.2, trials=0)
    (case,) = study.cases
    assert isinstance(study, DelayStudy) and study.relative_degree == 1
    assert case.triangular and not case.too_short and not case.ill_conditioned
    np.testing.assert_allclose(case.first_markov[0, 0], h[1], rtol=1e-10)
    assert case.eta_range_asymptotic.high == pytest.approx(2 / h[1], rel=1e-10)
    assert case.deadbeat_gain == pytest.approx(1 / h[1], rel=1e-10)
    assert case.deadbeat_spectral_radius == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(case.spectral_radius, np.abs(1 - study.gains * h[1]), rtol=1e-10, atol=1e-12)
    # Singular values: numpy 2-norm of I - eta H with H from scipy's Markov parameters.
    H = assumed_delay_matrix(h, 1, N - 1)
    sigma = [np.linalg.norm(np.eye(N - 1) - g * H, 2) for g in study.gains]
    np.testing.assert_allclose(case.max_singular_value, sigma, rtol=1e-9)
    # The monotone range's far end is where ||I - eta H||_2 crosses 1 (root to 1e-9).
    edge = case.eta_range_monotone.high
    assert np.linalg.norm(np.eye(N - 1) - edge * H, 2) == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(np.eye(N - 1) - 0.999 * edge * H, 2) < 1 < np.linalg.norm(np.eye(N - 1) - 1.001 * edge * H, 2)
    # Default grid: 0 .. 1.5 x the largest range end (2/h_1 here).
    assert study.gains[0] == 0 and study.gains[-1] == pytest.approx(1.5 * 2 / h[1], rel=1e-10)


def test_too_short_delay_has_unit_spectral_radius_and_ramps():
    # ILC-NOTES section 2: d < m gives a zero diagonal, so I - eta H' is unipotent: rho = 1
    # exactly for every gain and no range. u_ff(0) is updated from e(0), which no input reaches
    # (h_0 = 0), so u_k(0) = k eta e_0(0) = k eta r(0) exactly (open loop, y(0) = 0).
    problem = discrete_problem([1.0e-4, 3.0e-4, 0.05], [1, -0.8, 0, 0])
    t = np.arange(N)
    reference = (1 - 0.5 * np.exp(-0.2 * t))[:, None]
    eta, trials = 6.0, 8
    study = delay_study(problem, delays=[0], gains=31, eta=eta, trials=trials, reference=reference)
    (case,) = study.cases
    assert case.too_short and case.triangular
    assert np.all(case.spectral_radius == 1.0)
    assert case.eta_range_asymptotic.empty and case.eta_range_monotone.empty
    assert case.deadbeat_gain is None and not case.deadbeat_converges
    assert case.eta_spectral_radius == 1.0
    np.testing.assert_allclose(case.feedforward_start[:, 0], eta * 0.5 * np.arange(trials + 1), rtol=1e-12)
    # Simulated (CasADi loop) and lifted-model error norms agree.
    np.testing.assert_allclose(case.error_norm, case.predicted_error_norm, rtol=1e-9)
    assert "ramps by 3 per trial" in case.statement
    # No convergence: after a first dip the error grows again (unipotent iteration, polynomial growth).
    assert case.error_norm[-1] > 5 * case.error_norm.min()


def test_longer_delay_matches_tridiagonal_toeplitz_closed_form():
    # FIR plant h = [0, a, b, c] assumed delay 2: H' is tridiagonal Toeplitz (b on the diagonal,
    # a above, c below), whose eigenvalues are b + 2 sqrt(a c) cos(j pi/(n+1)), j = 1..n
    # (closed form). So rho(eta) = max_j |1 - eta lambda_j| and eta_max = 2 / lambda_max.
    a, b, c = 0.1, 1.0, 0.2
    problem = discrete_problem([a, b, c], [1, 0, 0, 0], samples=40)
    n = 38
    lam = b + 2 * np.sqrt(a * c) * np.cos(np.arange(1, n + 1) * np.pi / (n + 1))
    study = delay_study(problem, delays=[2], gains=51, eta=0.5, trials=0)
    (case,) = study.cases
    assert not case.triangular and not case.too_short
    assert case.eta_range_asymptotic.high == pytest.approx(2 / lam.max(), rel=1e-9)
    assert not case.ill_conditioned  # similar to a symmetric matrix: well conditioned
    np.testing.assert_allclose(case.spectral_radius, np.max(np.abs(1 - np.outer(study.gains, lam)), axis=1),
                               rtol=1e-9, atol=1e-12)
    H = assumed_delay_matrix([0, a, b, c], 2, n)
    np.testing.assert_allclose(case.max_singular_value,
                               [np.linalg.norm(np.eye(n) - g * H, 2) for g in study.gains], rtol=1e-10)
    # Deadbeat 1/h_2 = 1/b: eigenvalues 1 - lambda_j / b = -2 sqrt(ac) cos(.)/b, radius < 1.
    assert case.deadbeat_gain == pytest.approx(1 / b)
    assert case.deadbeat_spectral_radius == pytest.approx(np.max(np.abs(1 - lam / b)), rel=1e-9)
    assert case.deadbeat_converges


def test_hidden_markov_parameters_the_sa_situation():
    # ILC-NOTES section 2 / [SA]: h_1 = 1e-4, h_2 = 3.8e-4, h_3 = 0.0503 (plant of
    # designs/delay_study.yaml). Assuming the true delay needs eta ~ 1/h_1 = 1e4; assuming 3
    # gives a non-triangular H' with a numerically computed range containing 1/h_3 = 19.9;
    # assuming 4 makes the "optimal" gain 1/h_4 diverge.
    problem = discrete_problem([1.0e-4, 3.0e-4, 0.05], [1, -0.8, 0, 0])
    h = problem.markov[:, 0, 0]
    np.testing.assert_allclose(h[1:4], [1e-4, 3.8e-4, 0.05 + 0.8 * 3.8e-4], rtol=1e-12)  # long division
    study = delay_study(problem, delays=[1, 3, 4], eta=6.0, trials=0, spacing="log", gain_range=(0.1, 3e4))
    true, longer, longest = study.cases
    assert true.deadbeat_gain == pytest.approx(1e4, rel=1e-12)
    assert true.eta_range_asymptotic.high == pytest.approx(2e4, rel=1e-12)
    assert true.eta_range_monotone.empty  # ||I - eta H||_2 >= 1 for every eta: huge transients
    assert not longer.triangular and longer.deadbeat_converges
    low, high = longer.asymptotic_spread
    assert low <= longer.eta_range_asymptotic.high <= high and low > longer.deadbeat_gain
    # The singular-value range is well conditioned: recompute its end with numpy.
    H3 = assumed_delay_matrix(h, 3, N - 3)
    edge = longer.eta_range_monotone.high
    assert np.linalg.norm(np.eye(N - 3) - edge * H3, 2) == pytest.approx(1.0, abs=1e-9)
    assert 6.0 < edge  # the design's eta = 6 is monotone
    H4 = assumed_delay_matrix(h, 4, N - 4)
    rho4 = np.max(np.abs(np.linalg.eigvals(np.eye(N - 4) - H4 / h[4])))
    assert longest.deadbeat_spectral_radius > 2 and rho4 > 2 and not longest.deadbeat_converges
    np.testing.assert_allclose(study.gains[[0, -1]], [0.1, 3e4], rtol=1e-12)
    assert np.all(np.diff(np.log(study.gains)) == pytest.approx(np.log(3e5) / 120))


def test_design_runs_and_summary_has_the_study(shipped_reports):
    # designs/delay_study.yaml designed once per session with the CLI (conftest.py shipped_reports).
    assert shipped_reports.codes["delay_study"] == 0, shipped_reports.stderr["delay_study"]
    out = shipped_reports["delay_study"]
    summary = json.loads((out / "summary.json").read_text())
    cases = summary["verification"]["delay_study"]["cases"]
    assert [c["delay"] for c in cases] == [0, 1, 2, 3, 4]
    assert cases[0]["too_short"] and cases[0]["eta_range_asymptotic"] is None
    assert cases[3]["eta_range_monotone"][1] > 6 and cases[3]["deadbeat_converges"]
    assert len(cases[3]["error_norm"]) == summary["verification"]["delay_study"]["trials"] + 1
    html = (out / "report.html").read_text()
    assert "Assumed-delay study" in html and "Delay and Markov parameters from one recorded trial" in html


BASE = (DESIGNS / "example_5_1.yaml").read_text()


def with_study(study, **top):
    data = yaml.safe_load(BASE)
    data["verify"]["delay_study"] = study
    data.update(top)
    return yaml.safe_dump(data, sort_keys=False)


@pytest.mark.parametrize("study, message", [
    ({"delays": [0, 60]}, r"^verify\.delay_study\.delays\[1\]: expected a delay shorter than task\.samples = 60, got 60$"),
    ({"delays": [1, 1]}, r"^verify\.delay_study\.delays: expected distinct delays, got \[1, 1\]$"),
    ({"delays": [-1]}, r"^verify\.delay_study\.delays: expected a non-empty list of non-negative integers"),
    ({"delays": [1], "gain_range": [5, 1]}, r"^verify\.delay_study\.gain_range: expected \[low, high\] with low < high"),
    ({"delays": [1], "spacing": "log", "gain_range": [0, 10]},
     r"^verify\.delay_study\.gain_range: a log-spaced sweep needs 0 < low, got 0$"),
    ({"delays": [1], "eta": 0}, r"^verify\.delay_study\.eta: expected a non-zero number, got 0"),
    ({"delays": [1], "gains": 1}, r"^verify\.delay_study\.gains: expected a number >= 2, got 1"),
    ({"delays": [1], "spacing": "geometric"}, r"^verify\.delay_study\.spacing: expected one of 'linear' or 'log'"),
])
def test_bad_study_specs_name_the_key(study, message):
    with pytest.raises(SpecError, match=message):
        spec.loads(with_study(study))


def test_study_needs_a_gain_when_the_law_has_no_scalar_eta():
    text = with_study({"delays": [1, 2]}, learning={"law": "previous_feedback"})
    with pytest.raises(SpecError, match=r"^verify\.delay_study\.eta: expected a gain for the simulated trials: "
                                        r"the law \(previous_feedback\) has no scalar eta to take$"):
        spec.loads(text)
    given = build(spec.loads(with_study({"delays": [1, 2], "eta": 4.0, "trials": 2},
                                        learning={"law": "previous_feedback"})))
    assert delay_study_of_design(given).eta == 4.0


def test_api_checks_its_arguments(open_loop_5_1):
    with pytest.raises(SpecError, match=r"verify\.delay_study\.delays\[0\]: expected a delay shorter than"):
        delay_study(open_loop_5_1, delays=[60], eta=1.0)
    with pytest.raises(SpecError, match=r"verify\.delay_study\.spacing: a log-spaced sweep needs positive gains"):
        delay_study(open_loop_5_1, delays=[0], eta=-1.0, spacing="log")  # no positive range end
    with pytest.raises(SpecError, match=r"verify\.delay_study\.eta: expected a non-zero finite gain"):
        delay_study(open_loop_5_1, delays=[1], eta=0.0)
    with pytest.raises(SpecError, match=r"verify\.delay_study\.gains: expected an integer >= 2"):
        delay_study(open_loop_5_1, delays=[1], eta=1.0, gains=1)
    with pytest.raises(SpecError, match=r"verify\.delay_study\.delays\[1\]: delay 1 is listed twice"):
        delay_study(open_loop_5_1, delays=[1, 1], eta=1.0)
