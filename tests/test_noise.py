"""noise_covariance(): stationary covariances checked against closed forms and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import LearningProblem, ZeroPhaseLowPass, fixed_point, lift
from optilc.analysis.noise import NoiseCovariance, noise_covariance
from optilc.errors import DimensionError, SpecError

N = 60
ETA = 9.2  # the P-type gain of Example 5.1 of [SA]
SIGMA = 0.05


@pytest.fixture(scope="module")
def lifted(example_loop):
    return LearningProblem(loop=example_loop, samples=N).lifted(1)


def scalar_error_variance(eta_h, W):
    # Closed form (our derivation, ILC-NOTES section 5 with H = h, A = eta, x = eta h):
    # Sigma_u = (1 - x)^2 Sigma_u + eta^2 W  =>  Sigma_u = eta^2 W / (1 - (1 - x)^2), and
    # Sigma_e = h^2 Sigma_u + W = W (1 + x^2 / (x (2 - x))) = 2 W / (2 - x), for 0 < x < 2.
    return W * 2.0 / (2.0 - eta_h)


@pytest.mark.parametrize("eta_h", [0.1, 0.5, 1.0, 1.5, 1.9])
def test_scalar_error_variance_has_closed_form(eta_h):
    h, W = 0.4, 0.3
    result = noise_covariance(np.array([[h]]), eta_h / h, W)
    expected = W * (1 + eta_h**2 / (1 - (1 - eta_h) ** 2))
    np.testing.assert_allclose(result.sigma_e, [[expected]], rtol=1e-12)
    np.testing.assert_allclose(result.sigma_e, [[scalar_error_variance(eta_h, W)]], rtol=1e-12)
    np.testing.assert_allclose(result.sigma_u, [[(eta_h / h) ** 2 * W / (1 - (1 - eta_h) ** 2)]], rtol=1e-12)
    assert result.spectral_radius == pytest.approx(abs(1 - eta_h), abs=1e-15)
    assert result.amplification == pytest.approx(2 / (2 - eta_h), rel=1e-12)


def test_deadbeat_learning_doubles_the_noise_variance():
    # ILC-NOTES section 5 scalar check: eta h = 1 gives Sigma_e = 2 W; with a diagonal H = h I the
    # samples decouple and each has the scalar result.
    result = noise_covariance(0.25, 4.0, 0.7)
    assert isinstance(result, NoiseCovariance) and not result.filtered
    np.testing.assert_allclose(result.sigma_e, [[1.4]], rtol=1e-13)
    assert result.amplification == pytest.approx(2.0, rel=1e-13)
    assert result.error_rms == pytest.approx(np.sqrt(1.4), rel=1e-13)
    diagonal = noise_covariance(0.25 * np.eye(5), 4.0, 0.7 * np.eye(5))
    np.testing.assert_allclose(diagonal.sigma_e, 1.4 * np.eye(5), rtol=1e-12, atol=1e-14)


def test_covariances_satisfy_their_lyapunov_equations(lifted):
    H = lifted.H
    W = SIGMA**2 * np.eye(H.shape[0])
    result = noise_covariance(lifted, ETA, W)
    M = np.eye(H.shape[1]) - ETA * H
    np.testing.assert_allclose(result.sigma_u, M @ result.sigma_u @ M.T + ETA**2 * W,
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(result.sigma_e, H @ result.sigma_u @ H.T + W, rtol=1e-12, atol=1e-16)
    assert result.error_rms == pytest.approx(np.sqrt(np.mean(np.diag(result.sigma_e))), rel=1e-14)
    assert result.amplification == pytest.approx(np.trace(result.sigma_e) / np.trace(W), rel=1e-14)
    # The same from the lifted matrix and a scalar W.
    plain = noise_covariance(H, ETA, SIGMA**2)
    np.testing.assert_allclose(plain.sigma_e, result.sigma_e, rtol=1e-13)


def monte_carlo_error_variance(H, A, Q, e_bar, *, runs, trials, seed):
    """Mean diagonal of the sample covariance of e_k after ``trials`` learning trials.

    Simulates the actual recursion u_{k+1} = Q (u_k + A e_k), e_k = e_bar - H u_k + w_k with
    w_k ~ N(0, SIGMA^2 I), ``runs`` independent experiments side by side (columns), and takes the
    deviation from the noise-free limit e* of :func:`optilc.fixed_point`.
    """
    rng = np.random.default_rng(seed)
    n_y, n_u = H.shape
    Q = np.eye(n_u) if Q is None else Q
    u = np.zeros((n_u, runs))
    for _ in range(trials):
        e = e_bar[:, None] - H @ u + SIGMA * rng.standard_normal((n_y, runs))
        u = Q @ (u + A @ e)
    e = e_bar[:, None] - H @ u + SIGMA * rng.standard_normal((n_y, runs))
    _, e_star = fixed_point(H, A, None if np.array_equal(Q, np.eye(n_u)) else Q, e_bar)
    deviation = e - e_star[:, None]
    return float(np.mean(deviation**2))


@pytest.mark.parametrize("filtered", [False, True], ids=["p_type", "q_filter"])
def test_formula_matches_monte_carlo_on_example_5_1(lifted, example_signals, filtered):
    # Seeded Monte Carlo (numpy default_rng(51)) of the lifted Example 5.1 loop, A = 9.2 I.
    # 30 trials make ||(I - A H)^30|| < 1e-7 (||I - 9.2 H||_2 = 0.57), so the initial transient
    # has died out; the runs are independent, so for Gaussian e with covariance Sigma_e the
    # estimate mean_i (1/R) sum_r e_ir^2 has standard error sqrt(2 trace(Sigma_e^2) / R) / n_y
    # (about 0.2 % of the estimate for R = 8000 runs). Tolerance: 4 standard errors.
    H = lifted.H
    n = H.shape[0]
    _, reference, _ = example_signals
    e_bar = reference[1:, 0]  # window error of trial 0 (u = 0): r(1 .. 59)
    A = ETA * np.eye(n)
    Q = ZeroPhaseLowPass(cutoff=0.4).lifted(n) if filtered else None
    result = noise_covariance(lifted, ETA, SIGMA**2, Q=Q)
    assert result.filtered is filtered
    iteration = (np.eye(n) if Q is None else Q) @ (np.eye(n) - A @ H)
    assert np.linalg.norm(np.linalg.matrix_power(iteration, 30), 2) < 1e-6  # transient gone
    runs = 8000
    estimate = monte_carlo_error_variance(H, A, Q, e_bar, runs=runs, trials=30, seed=51)
    predicted = float(np.mean(np.diag(result.sigma_e)))
    standard_error = np.sqrt(2 * np.trace(result.sigma_e @ result.sigma_e) / runs) / n
    assert abs(estimate - predicted) < 4 * standard_error
    # The test can tell: learning amplifies the noise by far more than 4 standard errors.
    assert predicted - SIGMA**2 > 30 * standard_error
    if filtered:
        # ... and it tells our derivation (noise term Q A W A' Q') from the plausible slip of
        # leaving the noise unfiltered (A W A') with the same iteration matrix Q (I - A H).
        from scipy.linalg import solve_discrete_lyapunov

        slip = solve_discrete_lyapunov(Q @ (np.eye(n) - A @ H), SIGMA**2 * A @ A.T)
        wrong = float(np.mean(np.diag(H @ slip @ H.T))) + SIGMA**2
        assert abs(estimate - wrong) > 20 * standard_error


def test_lower_gains_amplify_less(lifted):
    # ILC-NOTES section 5: the trade-off a report must quantify; exact for SISO (2 / (2 - eta h)),
    # checked here on the lifted Example 5.1 loop.
    amplification = [noise_covariance(lifted, eta, SIGMA**2).amplification for eta in (1.0, 4.0, 9.2, 15.0)]
    assert np.all(np.diff(amplification) > 0)
    assert amplification[0] > 1.0  # learning amplifies noise even at a low gain
    scalar = [scalar_error_variance(x, 1.0) for x in (0.2, 0.6, 1.0, 1.4, 1.8)]
    assert np.all(np.diff(scalar) > 0)


def test_block_gain_and_lifted_system_for_mimo():
    rng = np.random.default_rng(3)
    markov = np.zeros((6, 2, 2))
    markov[1:] = 0.3 * rng.standard_normal((5, 2, 2))
    markov[1] = np.array([[1.0, 0.2], [0.1, 0.8]])
    system = lift(markov, 5)
    eta = 0.5 * np.linalg.inv(markov[1])
    block = noise_covariance(system, eta, 0.1)
    full = noise_covariance(system.H, np.kron(np.eye(5), eta), 0.1 * np.eye(10))
    np.testing.assert_allclose(block.sigma_e, full.sigma_e, rtol=1e-12)
    assert block.spectral_radius == pytest.approx(0.5, abs=1e-12)


def test_unstable_iteration_has_no_stationary_covariance(lifted):
    # eta h_1 = 2.1: every eigenvalue of I - eta H is -1.1.
    eta = 2.1 / lifted.first_markov[0, 0]
    with pytest.raises(SpecError, match=r"spectral radius 1\.1 >= 1"):
        noise_covariance(lifted, eta, SIGMA**2)
    with pytest.raises(SpecError, match=r"no stationary noise covariance.*Q \(I - A H\)"):
        noise_covariance(lifted, 0.0, SIGMA**2, Q=np.eye(N - 1))


def test_covariance_input_is_checked(lifted):
    n = N - 1
    with pytest.raises(DimensionError, match=r"W: expected a scalar or a covariance of shape \(59, 59\)"):
        noise_covariance(lifted, ETA, np.eye(3))
    with pytest.raises(SpecError, match="W: expected a symmetric covariance"):
        noise_covariance(lifted, ETA, np.eye(n) + np.triu(np.ones((n, n)), 1))
    with pytest.raises(SpecError, match="W: expected a positive semi-definite covariance"):
        noise_covariance(lifted, ETA, -np.eye(n))
    with pytest.raises(SpecError, match="W: expected a non-negative variance, got -1.0"):
        noise_covariance(lifted, ETA, -1.0)
    with pytest.raises(SpecError, match="W: expected a finite covariance"):
        noise_covariance(lifted, ETA, np.full((n, n), np.nan))
    with pytest.raises(DimensionError, match=r"Q: expected shape \(59, 59\)"):
        noise_covariance(lifted, ETA, 1.0, Q=np.eye(3))
    with pytest.raises(DimensionError, match="learning gain has shape"):
        noise_covariance(lifted, np.ones(4), 1.0)
    with pytest.raises(DimensionError, match="H: expected a 2-D lifted matrix"):
        noise_covariance(np.ones(4), 1.0, 1.0)


def test_zero_noise_gives_zero_covariance(lifted):
    result = noise_covariance(lifted, ETA, 0.0)
    assert np.all(result.sigma_e == 0) and np.isnan(result.amplification)


def test_long_window_is_refused(lifted, monkeypatch):
    import optilc.models.lifted

    monkeypatch.setattr(optilc.models.lifted, "DENSE_LIMIT", 20)
    with pytest.raises(SpecError, match="task.samples: the noise covariance uses dense lifted matrices, limited to 20"):
        noise_covariance(lifted, ETA, 1.0)


# ---------------------------------------------------------------------------------------------
# Non-repetitive disturbances and the Monte Carlo study (optilc.studies.monte_carlo, issue 4 item 5)
# ---------------------------------------------------------------------------------------------

from tests.conftest import DESIGNS  # noqa: E402


@pytest.mark.parametrize("pole", [0.0, 0.7])
def test_coloured_noise_has_the_ar1_covariance(pole):
    # Seeded Monte Carlo (default_rng(5)): 40000 draws of 6 samples; the sample covariance of
    # Gaussian data has entry standard errors std^2 sqrt((1 + rho_ij^2) / R) <= 0.09 / 141; we
    # allow 5 of them (atol 3.2e-3) against std^2 pole^|i-j| (closed form of the AR(1) process).
    from optilc.analysis.noise import ar1_covariance
    from optilc.simulation.disturbances import coloured_noise

    rng = np.random.default_rng(5)
    std, runs = 0.3, 40000
    draws = np.stack([coloured_noise(rng, 6, 1, std=std, pole=pole)[:, 0] for _ in range(runs)])
    expected = ar1_covariance(6, std=std, pole=pole)
    np.testing.assert_allclose(expected[0], std ** 2 * pole ** np.arange(6), rtol=1e-14)
    np.testing.assert_allclose(draws.T @ draws / runs, expected, atol=5 * std ** 2 * np.sqrt(2 / runs))
    with pytest.raises(SpecError, match=r"expected a pole in \[0, 1\), got 1"):
        coloured_noise(rng, 3, 1, std=1.0, pole=1)


def test_trial_draws_keep_the_measurement_noise_of_earlier_versions(example_loop, example_signals):
    # The noise is drawn first, then the trial-varying disturbances: the measurement noise of a
    # seed is what default_rng(seed).standard_normal gives, as before the disturbances existed.
    from optilc import Disturbances, PType, run

    _, reference, _ = example_signals
    noisy = Disturbances(noise_std=0.05, seed=3, output_varying_std=0.1, varying_pole=0.5)
    history = run(example_loop, PType(eta=9.2), reference=reference, trials=0, disturbances=noisy)
    expected = 0.05 * np.random.default_rng(3).standard_normal((60, 1))
    trial = history.trials[0]
    np.testing.assert_allclose(trial.e - trial.e_measured, expected, rtol=1e-12, atol=1e-15)
    quiet = run(example_loop, PType(eta=9.2), reference=reference, trials=0, disturbances=Disturbances())
    assert np.linalg.norm(trial.e - quiet.trials[0].e) > 0.1  # the output disturbance is there


def test_prediction_transient_starts_from_the_trial_noise():
    # Before any learning (K = 0) the covariance is W itself; after one trial it is
    # H B W B' H' + W (ILC-NOTES section 5 with Sigma_u(1) = B W B'; B = eta I here).
    from optilc.studies.monte_carlo import predict_noise

    built = build_design("monte_carlo_disturbance.yaml")
    zero = predict_noise(built, trials=0)
    np.testing.assert_allclose(zero.sigma_measured_trial, zero.W_measured, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(zero.sigma_true_trial, zero.W_true, rtol=1e-12, atol=1e-18)
    one = predict_noise(built, trials=1)
    H = LearningProblem(loop=built.loop, samples=N).lifted(1).H
    np.testing.assert_allclose(one.sigma_measured_trial, ETA ** 2 * H @ one.W_measured @ H.T + one.W_measured,
                               rtol=1e-10, atol=1e-16)


def build_design(name, **noise):
    import yaml

    from optilc import spec
    from optilc.design.builder import build

    data = yaml.safe_load((DESIGNS / name).read_text())
    data["verify"]["noise"].update(noise)
    return build(spec.loads(yaml.safe_dump(data)))


def test_monte_carlo_variance_profile_matches_the_prediction_with_disturbances():
    # designs/monte_carlo_disturbance.yaml: measurement noise 0.02, output disturbance 0.05 and
    # input disturbance 0.02 (AR(1), pole 0.8), Example 5.1 loop, eta = 9.2, 25 trials.
    # Seeded Monte Carlo, 400 runs: the window mean of the per-sample variance (about the
    # noise-free run, the exact mean) estimates trace(Sigma)/n with standard error
    # sqrt(2 trace(Sigma^2) / R) / n (Gaussian). Tolerance: 4 standard errors.
    from scipy.linalg import solve_discrete_lyapunov

    from optilc.analysis.noise import ar1_covariance
    from optilc.studies.monte_carlo import monte_carlo_study

    built = build_design("monte_carlo_disturbance.yaml")
    runs = 400
    study = monte_carlo_study(built, runs=runs)
    p = study.prediction
    n = p.sigma_measured.shape[0]

    def standard_error(sigma):
        return np.sqrt(2 * np.trace(sigma @ sigma) / runs) / n

    se_m, se_t = standard_error(p.sigma_measured_trial), standard_error(p.sigma_true_trial)
    assert abs(np.mean(study.measured_variance) - np.mean(study.predicted_variance)) < 4 * se_m
    assert abs(np.mean(study.true_variance) - np.mean(study.predicted_true_variance)) < 4 * se_t
    # The test tells the true error from the measured one (they differ by the sensor noise n)...
    assert abs(np.mean(study.predicted_variance) - np.mean(study.predicted_true_variance)) > 10 * se_t
    # ... and the sensitivity-filtered output disturbance from the plausible slip of taking it
    # unfiltered (W = V on the window) with everything else the same.
    V = 0.05 ** 2 * ar1_covariance(N, pole=0.8, std=1.0)[1:, 1:]
    filtered = _filtered_output_part(built)
    assert np.trace(filtered) == pytest.approx(p.sources["output disturbance"], rel=1e-9)
    slip_W = p.W_measured - filtered + V
    H = LearningProblem(loop=built.loop, samples=N).lifted(1).H
    M = np.eye(N - 1) - ETA * H
    slip = H @ solve_discrete_lyapunov(M, ETA ** 2 * slip_W) @ H.T + slip_W
    assert abs(np.mean(np.diag(slip)) - np.mean(study.measured_variance)) > 8 * se_m
    # Per-sample: about 90 % of the samples fall in the 90 % chi-square band (correlated samples:
    # a loose check), and the RMS part of the study is consistent with the profile.
    assert 0.75 < study.band_coverage <= 1.0
    assert study.measured_rms_mean[-1] == pytest.approx(study.predicted_rms, rel=0.1)
    assert study.noise_free_rms[-1] < 0.05 * study.predicted_rms


def _filtered_output_part(built):
    """S_w V S_w' of the output disturbance, recomputed from python-control's sensitivity."""
    import control

    from optilc.analysis.noise import ar1_covariance

    loop = built.loop
    S = control.feedback(control.ss([], [], [], [[1.0]], loop.dt), loop.plant.system * loop.feedback.system)
    markov = np.array([S.D[0, 0]] + [(S.C @ np.linalg.matrix_power(S.A, k - 1) @ S.B)[0, 0] for k in range(1, N)])
    S_full = np.array([[markov[i - j] if i >= j else 0.0 for j in range(N)] for i in range(N)])
    S_w = S_full[1:]
    return S_w @ (0.05 ** 2 * ar1_covariance(N, std=1.0, pole=0.8)) @ S_w.T


def test_measurement_noise_only_keeps_the_noise_study_numbers():
    # Backward compatibility of verify.noise with output_std alone (designs/noise_study.yaml):
    # the prediction is W = std^2 S_w S_w' (S recomputed here from python-control's state-space
    # matrices, independent of optilc.lift), run r uses the seed seed + r, and the measured RMS
    # is that of e_measured over the window. docs/spec.md quotes 0.0631 / 0.0650 for 40 runs.
    import control

    from optilc import Disturbances, PType, run, spec
    from optilc.design.builder import build
    from optilc.studies.monte_carlo import monte_carlo_study
    from optilc.studies.task_generalisation import noise_study

    built = build(spec.load(DESIGNS / "noise_study.yaml"))
    loop = built.loop
    S = control.feedback(control.ss([], [], [], [[1.0]], loop.dt), loop.plant.system * loop.feedback.system)
    markov = np.array([S.D[0, 0]] + [(S.C @ np.linalg.matrix_power(S.A, k - 1) @ S.B)[0, 0] for k in range(1, N)])
    S_w = np.array([[markov[i - j] if i >= j else 0.0 for j in range(N)] for i in range(1, N)])
    H = LearningProblem(loop=loop, samples=N).lifted(1).H
    expected = noise_covariance(H, ETA, 0.05 ** 2 * S_w @ S_w.T)
    runs = 4
    study = monte_carlo_study(built, runs=runs)
    assert study.predicted_rms == pytest.approx(np.sqrt(np.mean(np.diag(expected.sigma_e))), rel=1e-10)
    rms = [np.sqrt(np.mean(run(loop, PType(eta=ETA), reference=built.reference, trials=built.trials,
                               disturbances=Disturbances(output=built.disturbances.output, noise_std=0.05,
                                                         seed=3 + r)).stack("e_measured")[:, 1:, 0] ** 2, axis=1))
           for r in range(1, runs + 1)]
    np.testing.assert_allclose(study.measured_rms_mean, np.mean(rms, axis=0), rtol=1e-12)
    old = noise_study(built, runs=runs)
    assert old.predicted_rms == study.predicted_rms and np.array_equal(old.measured_rms_mean, study.measured_rms_mean)
    assert study.prediction.sources["output disturbance"] == 0 == study.prediction.sources["input disturbance"]


@pytest.mark.parametrize("noise, message", [
    ({"disturbance_pole": 1.0}, r"^verify\.noise\.disturbance_pole: expected a number < 1(\.0)?, got 1\.0"),
    ({"output_disturbance_std": -0.1}, r"^verify\.noise\.output_disturbance_std: expected a number >= 0"),
    ({"input_disturbance_std": "big"}, r"^verify\.noise\.input_disturbance_std: expected a number"),
])
def test_bad_disturbance_keys_name_the_path(noise, message):
    with pytest.raises(SpecError, match=message):
        build_design("monte_carlo_disturbance.yaml", **noise)


def test_prediction_holds_in_the_prefilter_structure():
    # designs/prefilter_unstable.yaml (learning rho through T on an unstable plant) with sensor
    # noise 0.01 and a coloured output disturbance 0.02 (pole 0.5): in the pre-filter loop both
    # still reach the measured error through S, with H = T. Seeded Monte Carlo, 300 runs of 15
    # trials; tolerance 4 standard errors sqrt(2 trace(Sigma^2) / R) / n as above.
    import yaml

    from optilc import spec
    from optilc.design.builder import build
    from optilc.studies.monte_carlo import monte_carlo_study

    data = yaml.safe_load((DESIGNS / "prefilter_unstable.yaml").read_text())
    data["verify"] = {"trials": 15, "noise": {"output_std": 0.01, "seed": 2, "output_disturbance_std": 0.02,
                                              "disturbance_pole": 0.5}}
    built = build(spec.loads(yaml.safe_dump(data)))
    assert built.loop.structure == "prefilter"
    runs = 300
    study = monte_carlo_study(built, runs=runs)
    p = study.prediction
    n = p.sigma_measured.shape[0]
    for measured, sigma in ((study.measured_variance, p.sigma_measured_trial),
                            (study.true_variance, p.sigma_true_trial)):
        standard_error = np.sqrt(2 * np.trace(sigma @ sigma) / runs) / n
        assert abs(np.mean(measured) - np.mean(np.diag(sigma))) < 4 * standard_error
