"""NormOptimal: the update is the minimiser of its cost; certificate and limit recomputed in numpy."""

from __future__ import annotations

import numpy as np
import pytest

import optilc
from optilc import LearningProblem, fixed_point
from optilc.analysis.lifted_iteration import expand_gain
from optilc.errors import SpecError
from optilc.laws.norm_optimal import NormOptimal

N = 60
T = 1.5 * np.arange(N)
REFERENCE = np.sin(0.16 * T) + np.sign(np.sin(0.2 * T))  # Example 5.1 of [SA]; r(0) = 0


@pytest.fixture(scope="module")
def problem(example_loop):
    return LearningProblem(loop=example_loop, samples=N)


def minimiser_by_least_squares(H, u, e, qe, s, r):
    """argmin ||e_next||_Qe^2 + ||x - u||_S^2 + ||x||_R^2, e_next = e - H (x - u), by lstsq.

    The cost is one stacked weighted least-squares problem in x = u_{k+1}:
    ``[sqrt(qe) H; sqrt(s) I; sqrt(r) I] x ~ [sqrt(qe) (e + H u); sqrt(s) u; 0]``; this never forms
    the normal equations the law solves.
    """
    n = H.shape[1]
    system = np.vstack([np.sqrt(qe) * H, np.sqrt(s) * np.eye(n), np.sqrt(r) * np.eye(n)])
    target = np.concatenate([np.sqrt(qe) * (e + H @ u), np.sqrt(s) * u, np.zeros(n)])
    x, *_ = np.linalg.lstsq(system, target, rcond=None)
    return x


@pytest.mark.parametrize("qe, s, r", [(1.0, 1e-3, 0.0), (1.0, 1e-3, 2e-3), (50.0, 0.2, 0.05), (1.0, 0.0, 1e-3)])
def test_update_minimises_the_trial_cost(problem, qe, s, r):
    rng = np.random.default_rng(7)
    u, e = rng.standard_normal((N, 1)), rng.standard_normal((N, 1))
    law = NormOptimal(qe=qe, s=s, r=r)
    workspace = law.init(problem)
    assert workspace.delay == 1 and workspace.window == N - 1
    u_next = law.update(workspace, u, e)
    H = problem.lifted(1).H
    expected = minimiser_by_least_squares(H, u[:-1, 0], e[1:, 0], qe, s, r)
    np.testing.assert_allclose(u_next[:-1, 0], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    # The last input reaches no output inside the trial: left unchanged (window convention).
    assert u_next[-1, 0] == u[-1, 0]
    # The linear form u <- Q (u + A e) is the same map.
    linear = law.linear_model(problem)
    Q = np.eye(N - 1) if linear.Q is None else linear.Q
    np.testing.assert_allclose(Q @ (u[:-1, 0] + linear.A @ e[1:, 0]), expected, rtol=1e-9,
                               atol=1e-9 * np.abs(expected).max())


def test_without_input_weight_the_error_decreases_every_trial(problem, example_loop):
    # r = 0, qe = 1: e_{k+1} = (I - H (H'H + s I)^{-1} H') e_k, symmetric with eigenvalues
    # s / (sigma_i^2 + s) < 1 (H has full rank), so ||e||_2 decreases monotonically.
    s = 1e-3
    law = NormOptimal(qe=1.0, s=s, r=0.0)
    H = problem.lifted(1).H
    E = np.eye(N - 1) - H @ np.linalg.solve(H.T @ H + s * np.eye(N - 1), H.T)
    norm = np.linalg.norm(E, 2)
    sigma_min = np.linalg.svd(H, compute_uv=False)[-1]
    assert norm == pytest.approx(s / (sigma_min**2 + s), rel=1e-9)
    assert norm < 1
    linear = law.linear_model(problem)
    assert linear.Q is None
    np.testing.assert_allclose(np.eye(N - 1) - H @ linear.A, E, atol=1e-12)
    history = optilc.run(example_loop, law, reference=REFERENCE, trials=12)
    errors = history.error_norm
    assert np.all(np.diff(errors) < 0)
    assert errors[-1] < 1e-4 * errors[0]
    certificate = optilc.certify(law, problem)
    assert certificate.convergence.domain == "error" and certificate.convergence.monotone
    assert certificate.max_singular_value == pytest.approx(norm, rel=1e-9)


@pytest.mark.parametrize("qe, s, r", [(1.0, 1e-3, 2e-3), (1.0, 1e-3, 0.0), (20.0, 0.05, 0.01)])
def test_certificate_spectral_radius_is_recomputed_in_numpy(problem, qe, s, r):
    law = NormOptimal(qe=qe, s=s, r=r)
    certificate = optilc.certify(law, problem)
    linear = law.linear_model(problem)
    H = problem.lifted(1).H
    A = expand_gain(linear.A, rows=H.shape[1], cols=H.shape[0], block=(1, 1))
    Q = np.eye(N - 1) if linear.Q is None else linear.Q
    rho = np.max(np.abs(np.linalg.eigvals(Q @ (np.eye(N - 1) - A @ H))))
    assert certificate.spectral_radius == pytest.approx(rho, rel=1e-9)
    # Independently of the law's matrices: Q (I - A H) = M^{-1} S has eigenvalues
    # s / (qe sigma_i^2 + s + r), largest at the smallest singular value of H.
    sigma_min = np.linalg.svd(H, compute_uv=False)[-1]
    assert certificate.spectral_radius == pytest.approx(s / (qe * sigma_min**2 + s + r), rel=1e-9)
    assert certificate.convergence.domain == ("error" if r == 0 else "input")
    assert certificate.law == "norm_optimal" and certificate.convergence.asymptotic


def test_input_weight_leaves_the_predicted_non_zero_limit(problem, example_loop):
    qe, s, r = 1.0, 1e-3, 1e-3
    law = NormOptimal(qe=qe, s=s, r=r)
    # Slowest mode s / (sigma_min^2 + s + r) ~ 0.24 per trial: 50 trials settle to ~1e-30.
    history = optilc.run(example_loop, law, reference=REFERENCE, trials=50)
    linear = law.linear_model(problem)
    H = problem.lifted(1).H
    e0 = history.trials[0].e[1:, 0]
    _, e_star = fixed_point(H, linear.A, linear.Q, e0)
    # Independent closed form: R u* = H'Qe e* gives the Tikhonov limit, whatever s is.
    u_tikhonov = np.linalg.solve(H.T @ H + (r / qe) * np.eye(N - 1), H.T @ e0)
    np.testing.assert_allclose(e_star, e0 - H @ u_tikhonov, rtol=1e-9, atol=1e-12)
    final = history.trials[-1].e[1:, 0]
    assert np.linalg.norm(e_star) > 0.1 * np.linalg.norm(e0)  # a genuinely non-zero limit
    np.testing.assert_allclose(final, e_star, rtol=1e-6, atol=1e-6 * np.abs(e_star).max())
    np.testing.assert_allclose(history.trials[-1].u_ff[:-1, 0], u_tikhonov, rtol=1e-6,
                               atol=1e-6 * np.abs(u_tikhonov).max())


def test_parameters_are_plain_data():
    law = NormOptimal(qe=2, s=0.5, r=0.0, delay=1)
    assert law.parameters() == {"qe": 2.0, "s": 0.5, "r": 0.0, "delay": 1}
    assert law.name == "norm_optimal"


@pytest.mark.parametrize("kwargs, path, message", [
    ({"qe": 0.0}, "learning.qe", "expected a positive number, got 0.0"),
    ({"qe": -1.0}, "learning.qe", "expected a positive number, got -1.0"),
    ({"s": -0.1}, "learning.s", "expected a non-negative number, got -0.1"),
    ({"r": float("nan")}, "learning.r", "expected a non-negative number, got nan"),
    ({"r": "1"}, "learning.r", "expected a non-negative number, got '1'"),
    ({"qe": True}, "learning.qe", "expected a positive number, got True"),
    ({"delay": -1}, "learning.delay", "expected a non-negative integer or null, got -1"),
])
def test_invalid_weights_are_refused(kwargs, path, message):
    with pytest.raises(SpecError, match=f"{path}: {message}"):
        NormOptimal(**kwargs)


def test_a_long_window_is_solved_by_riccati_and_has_no_dense_linear_model(problem, monkeypatch):
    import optilc.models.lifted

    monkeypatch.setattr(optilc.models.lifted, "DENSE_LIMIT", 50)
    law = NormOptimal(s=1e-3)
    assert "riccati" in law.init(problem).data  # tests/test_norm_optimal_long.py: equal to the dense solve
    match = r"task.samples: the dense lifted matrices of norm-optimal learning .* limited to 50 .*the dense certificate"
    with pytest.raises(SpecError, match=match):
        law.linear_model(problem)


def test_singular_weighting_is_refused(problem):
    # Assumed delay 0 < relative degree 1: H is strictly lower triangular, so H'H is singular.
    with pytest.raises(SpecError, match=r"H'QeH \+ S \+ R is (numerically )?singular.*increase s or r"):
        NormOptimal(qe=1.0, s=0.0, r=0.0, delay=0).init(problem)
    # r > 0 makes the update well posed, but the form u <- Q (u + A e) needs H'QeH + S invertible.
    NormOptimal(qe=1.0, s=0.0, r=1e-3, delay=0).init(problem)
    with pytest.raises(SpecError, match=r"H'QeH \+ S is (numerically )?singular.*needs s > 0"):
        NormOptimal(qe=1.0, s=0.0, r=1e-3, delay=0).linear_model(problem)
    with pytest.raises(SpecError, match="learning.delay: expected a delay shorter than the trial"):
        NormOptimal(s=1.0, delay=N).init(problem)


class MarkovProblem:
    """Stand-in for LearningProblem over given Markov data (what a law may read of a problem)."""

    def __init__(self, markov, samples):
        self.markov, self.samples = markov, samples
        self.ny, self.nu = markov.shape[1:]
        self.relative_degree = 1

    def lifted(self, delay=None):
        return optilc.lift(self.markov, self.samples - (1 if delay is None else delay), delay=delay)


def test_mimo_update_uses_time_major_stacking():
    rng = np.random.default_rng(11)
    markov = np.zeros((12, 2, 3))
    markov[1:] = rng.standard_normal((11, 2, 3))
    problem = MarkovProblem(markov, 8)
    law = NormOptimal(qe=2.0, s=0.3, r=0.1)
    u, e = rng.standard_normal((8, 3)), rng.standard_normal((8, 2))
    u_next = law.update(law.init(problem), u, e)
    H = problem.lifted(1).H  # (7*2, 7*3), time-major
    expected = minimiser_by_least_squares(H, u[:-1].reshape(-1), e[1:].reshape(-1), 2.0, 0.3, 0.1)
    np.testing.assert_allclose(u_next[:-1].reshape(-1), expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(u_next[-1], u[-1])
    linear = law.linear_model(problem)
    np.testing.assert_allclose(linear.Q @ (u[:-1].reshape(-1) + linear.A @ e[1:].reshape(-1)), expected,
                               rtol=1e-9, atol=1e-12)
