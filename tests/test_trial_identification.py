"""verify.identification: delay and Markov parameters from one excited trial, against the truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.signal import cont2discrete, lfilter
from scipy.stats import binom

from optilc import spec
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.studies.identification import IdentificationStudy, identification_study
from tests.conftest import DESIGNS, zoh_markov

BASE = yaml.safe_load((DESIGNS / "example_5_1.yaml").read_text())


def spec_text(identification, *, feedback=True, samples=60, **verify):
    data = yaml.safe_load(yaml.safe_dump(BASE))
    if not feedback:
        data.pop("feedback", None)
    data["task"]["samples"] = samples
    data["verify"] = {"trials": 2, "identification": identification, **verify}
    return yaml.safe_dump(data, sort_keys=False)


def with_seed(built, seed):
    """The same design with another identification seed (frozen spec copied with one change)."""
    options = built.spec.verify.identification.model_copy(update={"seed": seed})
    verify = built.spec.verify.model_copy(update={"identification": options})
    return replace(built, spec=built.spec.model_copy(update={"verify": verify}))


def test_noise_free_open_loop_estimate_is_exact():
    # Without noise and feedback the trial is y = G u_ff exactly; Example 5.1's impulse response
    # decays like exp(-1.5)^k, so 20 parameters leave a tail below 1e-13.
    built = build(spec.loads(spec_text({"parameters": 20, "noise_std": 0.0}, feedback=False)))
    study = identification_study(built)
    assert isinstance(study, IdentificationStudy)
    h = zoh_markov([1.8], np.poly([-1, -2, -9.5]), 1.5, 20)  # scipy, independent of optilc
    np.testing.assert_allclose(study.true_markov[:, 0, 0], h, rtol=1e-9, atol=1e-16)
    np.testing.assert_allclose(study.estimate.markov[:, 0, 0], h, rtol=1e-7, atol=1e-12)
    assert study.estimate.delay == study.true_delay == 1 and not study.coloured
    assert "would assume the true delay 1" in study.statement


def test_true_markov_of_the_closed_loop_feedforward_map():
    # With feedback the identified map is u_ff -> y = G / (1 + G K): impulse response of the
    # closed-loop polynomial fraction nG dK / (dG dK + nG nK) (scipy lfilter, independent).
    built = build(spec.loads(spec_text({"parameters": 30, "noise_std": 0.0})))
    study = identification_study(built)
    num, den, _ = cont2discrete(([1.8], np.poly([-1, -2, -9.5])), 1.5, method="zoh")
    nG, dG = np.trim_zeros(np.ravel(num), "f"), den
    nK, dK = np.array([9.55, -3.55]), np.array([1.0, 0.0])
    closed_num = np.polymul(nG, dK)
    closed_den = np.polyadd(np.polymul(dG, dK), np.polymul(nG, nK))
    padded = np.concatenate([np.zeros(len(closed_den) - len(closed_num)), closed_num])
    impulse = np.zeros(30)
    impulse[0] = 1
    np.testing.assert_allclose(study.true_markov[:, 0, 0], lfilter(padded, closed_den, impulse), rtol=1e-8,
                               atol=1e-14)
    # The closed loop decays more slowly (|h_29| ~ 1e-9): the truncated tail biases the estimate slightly.
    np.testing.assert_allclose(study.estimate.markov[:, 0, 0], study.true_markov[:, 0, 0], rtol=0, atol=1e-7)
    assert study.coloured


def test_interval_coverage_matches_the_confidence_over_a_seeded_batch():
    # Seeded Monte Carlo: 300 excited open-loop trials (N = 120, K = 10, noise 0.02). Without
    # feedback the output noise is white, so the least-squares intervals h +/- z se at 95 %
    # should contain the truth 95 % of the time (slightly less: sigma is estimated, the normal
    # quantile is used with 110 dof, i.e. 94.8 %). Per parameter 300 Bernoulli trials: the
    # binomial 99.9 % interval of the count is about 95 % +/- 4 %; pooled over the 10
    # parameters (3000, correlated within a trial) we allow +/- 2 %.
    built = build(spec.loads(spec_text({"parameters": 10, "noise_std": 0.02, "confidence": 0.95},
                                       feedback=False, samples=120)))
    runs = 300
    studies = [identification_study(with_seed(built, seed)) for seed in range(runs)]
    covered = np.array([study.covered[:, 0, 0] for study in studies])
    low, high = binom.ppf([0.0005, 0.9995], runs, 0.948) / runs
    per_parameter = covered.mean(axis=0)
    assert np.all((per_parameter >= low - 1e-12) & (per_parameter <= high + 1e-12)), per_parameter
    assert covered.mean() == pytest.approx(0.948, abs=0.02)
    # The test can tell: intervals half as wide (z/2) cover only about 67 %.
    z = np.array([np.abs(study.z_scores[:, 0, 0]) for study in studies])
    assert studies[0].estimate.z == pytest.approx(1.959964, abs=1e-6)
    assert np.mean(z <= studies[0].estimate.z / 2) < 0.75


def test_closed_loop_intervals_use_the_coloured_noise_covariance():
    # With feedback the output noise is S n. For one record the coloured covariance
    # s^2 P T' S S' T P (S the design loop's lifted sensitivity, recomputed here from
    # python-control's state-space matrices) is checked entry by entry; over a seeded batch of
    # 300 closed-loop trials the 95 % intervals cover the truth within the binomial band of
    # 0.948 per parameter (99.9 %), and pooled within +/- 2.5 %.
    import control

    from optilc.analysis.markov_estimation import convolution_regressor

    built = build(spec.loads(spec_text({"parameters": 10, "noise_std": 0.02, "confidence": 0.95}, samples=120)))
    study = identification_study(built)
    assert study.coloured and study.coloured_standard_errors is not None and study.coloured_delay == 1
    loop = built.loop
    S = control.feedback(control.ss([], [], [], [[1.0]], loop.dt), loop.plant.system * loop.feedback.system)
    markov = np.array([S.D[0, 0]] + [(S.C @ np.linalg.matrix_power(S.A, k - 1) @ S.B)[0, 0] for k in range(1, 120)])
    S_full = np.array([[markov[i - j] if i >= j else 0.0 for j in range(120)] for i in range(120)])
    T = convolution_regressor(study.u, 10)
    P = np.linalg.inv(T.T @ T)
    residual = study.y[:, 0] - T @ study.estimate.markov[:, 0, 0]
    s2 = residual @ residual / np.trace((np.eye(120) - T @ P @ T.T) @ S_full @ S_full.T)
    expected = np.sqrt(np.diag(s2 * P @ T.T @ S_full @ S_full.T @ T @ P))
    np.testing.assert_allclose(study.coloured_standard_errors[:, 0, 0], expected, rtol=1e-8)
    np.testing.assert_allclose(study.interval_high - study.interval_low,
                               2 * study.estimate.z * study.coloured_standard_errors, rtol=1e-12)
    runs = 300
    covered = np.array([identification_study(with_seed(built, seed)).covered[:, 0, 0] for seed in range(runs)])
    low, high = binom.ppf([0.0005, 0.9995], runs, 0.948) / runs
    assert np.all((covered.mean(axis=0) >= low - 1e-12) & (covered.mean(axis=0) <= high + 1e-12))
    assert covered.mean() == pytest.approx(0.948, abs=0.025)


def test_z_scores_are_standard_normal_over_the_batch():
    # Same batch, smaller: (estimate - truth) / se should have mean 0 and variance 1 (the
    # variance of 100 x 5 z-scores has a standard error of about 0.07; tolerance 0.25).
    built = build(spec.loads(spec_text({"parameters": 5, "noise_std": 0.05}, feedback=False, samples=100)))
    z = np.array([identification_study(with_seed(built, seed)).z_scores[:, 0, 0] for seed in range(100)])
    assert abs(np.mean(z)) < 0.15
    assert np.var(z) == pytest.approx(1.0, abs=0.25)


def test_design_hides_the_tiny_markov_parameters():
    # designs/delay_study.yaml: h_1 = 1e-4 and h_2 = 3.8e-4 are below their thresholds at noise
    # 0.005 (se ~ 6e-4), so the estimated delay is 3 while the relative degree is 1.
    built = build(spec.load(DESIGNS / "delay_study.yaml"))
    study = identification_study(built)
    assert study.true_delay == 1 and study.estimate.delay == 3
    assert not study.estimate.significant[1, 0, 0] and not study.estimate.significant[2, 0, 0]
    assert "would assume delay 3, longer than the true one" in study.statement
    assert study.deadbeat_gain == pytest.approx(1 / study.estimate.markov[3, 0, 0])
    assert study.deadbeat_standard_error == pytest.approx(
        study.estimate.standard_errors[3, 0, 0] / study.estimate.markov[3, 0, 0] ** 2)


@pytest.mark.parametrize("identification, samples, message", [
    ({"parameters": 60}, 60, r"^verify\.identification\.parameters: expected fewer Markov parameters than "
                             r"task\.samples = 60, got 60$"),
    ({"excitation": 0}, 60, r"^verify\.identification\.excitation: expected a number > 0"),
    ({"confidence": 1.0}, 60, r"^verify\.identification\.confidence: expected a number < 1"),
    ({"noise_std": -1}, 60, r"^verify\.identification\.noise_std: expected a number >= 0"),
    ({"paramters": 5}, 60, r"^verify\.identification\.paramters: unknown key; did you mean 'parameters'\?"),
])
def test_bad_identification_specs_name_the_key(identification, samples, message):
    with pytest.raises(SpecError, match=message):
        spec.loads(spec_text(identification, samples=samples))


def test_undetermined_delay_names_the_section():
    # Overwhelming noise: nothing is significant, estimate_markov refuses, with the study's path.
    built = build(spec.loads(spec_text({"parameters": 5, "noise_std": 1e3, "excitation": 1e-6}, feedback=False)))
    with pytest.raises(SpecError, match=r"^verify\.identification: delay undetermined"):
        identification_study(built)
