"""Eta ranges: the closed-form monotone range against the old dense bisection; which laws get ranges.

Reference for the monotone range: the bracketed search optilc used before (a bounded scalar
minimisation of ||I - eta H||_2 - 1 and a Brent root search, each step one dense SVD), copied
here unchanged as :func:`bisection_monotone_range`.

Tolerance ``rtol = 1e-10``: the closed form is exact arithmetic on
``1 / lambda_max(H'H, H + H')``; both methods carry rounding. The search's far end is accurate
to about ``eps / (d||I - eta H||/d eta)`` (the SVD's absolute error over the slope of the norm at
the edge, ``v'(H + H')v / 2`` for the edge vector v), the closed form's to about
``n eps cond(H + H')`` relative (Cholesky of H + H'). For the matrices below the two agree to
a few 1e-15; 1e-10 leaves room for the slope and the condition (both are at most ~1e2 here)
without admitting a wrong formula (a factor-2 slip, a transposed H, a missed sign all move the
edge by O(1)).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from optilc import LearningProblem, certify, eta_range, lift
from optilc.analysis.blas_threads import SINGLE_THREAD_LIMIT, blas_threads
from optilc.analysis.gain_ranges import gain_sweep, scalar_gain_ranges, scalar_gain_reason
from optilc.analysis.lifted_iteration import EtaRange
from optilc.laws import FirLaw, LiftedMatrix, NormOptimal, PType, QFilter, ZeroPhaseLowPass

RTOL = 1e-10

LAG = np.concatenate([[0.0], 0.5 * 0.8 ** np.arange(60)])  # first-order lag, relative degree 1


def bisection_monotone_range(H: np.ndarray) -> EtaRange:
    """optilc 0.2's ``_monotone_range``: ~100 dense SVDs (reference only)."""
    from scipy.optimize import brentq, minimize_scalar

    identity = np.eye(H.shape[0])

    def excess(eta: float) -> float:
        return float(np.linalg.norm(identity - eta * H, 2)) - 1.0

    sigma = np.linalg.norm(H, 2)
    if sigma == 0:
        return EtaRange(float("nan"), float("nan"))
    bound = 4.0 / sigma
    best = None
    for side in (1.0, -1.0):
        result = minimize_scalar(excess, bounds=sorted((0.0, side * bound)), method="bounded",
                                 options={"xatol": 1e-12 * bound})
        if result.fun < -1e-12 and (best is None or result.fun < best.fun):
            best = result
    if best is None:
        return EtaRange(float("nan"), float("nan"))
    far = 2.0 * best.x
    while excess(far) <= 0:
        far *= 2.0
    edge = brentq(excess, best.x, far, xtol=1e-14 * abs(far))
    return EtaRange(0.0, float(edge)) if edge > 0 else EtaRange(float(edge), 0.0)


def _mimo_markov():
    rng = np.random.default_rng(1)
    markov = np.zeros((11, 2, 2))
    markov[1] = np.eye(2) + 0.2 * rng.standard_normal((2, 2))
    markov[2:] = 0.1 * rng.standard_normal((9, 2, 2))
    return markov


CASES = {
    "lag N=5": lambda loop: lift(LAG, 5),
    "lag N=40": lambda loop: lift(LAG, 40),
    "negative lag N=15": lambda loop: lift(-LAG, 15),
    "slow plant N=25": lambda loop: lift(np.concatenate([[0.0], 0.1 * 0.97 ** np.arange(40)]), 25),
    "assumed delay 3 > 2 (H not triangular)": lambda loop: lift(np.array([0.0, 0.0, 0.1, 0.5, 0.2, 0.05]), 12,
                                                                 delay=3),
    "2x2 block Toeplitz N=10": lambda loop: lift(_mimo_markov(), 10),
    "Example 5.1 loop N=30": lambda loop: LearningProblem(loop=loop, samples=31).lifted(1),
    "Example 5.1 loop N=60, delay 2 (empty)": lambda loop: LearningProblem(loop=loop, samples=60).lifted(2),
    "too short delay (empty)": lambda loop: lift(np.array([0.0, 0.0, 0.3, 0.1]), 8, delay=1),
}


@pytest.mark.parametrize("case", list(CASES))
def test_closed_form_monotone_range_equals_the_old_dense_bisection(case, example_loop):
    lifted = CASES[case](example_loop)
    new = eta_range(lifted, criterion="singular_value")
    old = bisection_monotone_range(lifted.H)
    assert new.empty == old.empty, (new, old)
    if not new.empty:
        np.testing.assert_allclose(new, old, rtol=RTOL, atol=0.0)
        # The definition itself: the norm is 1 at the far end and below 1 inside.
        far = new.high if new.high != 0 else new.low
        identity = np.eye(lifted.H.shape[0])
        assert np.linalg.norm(identity - far * lifted.H, 2) == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.norm(identity - 0.5 * far * lifted.H, 2) < 1.0
        assert np.linalg.norm(identity - 1.01 * far * lifted.H, 2) > 1.0


def test_indefinite_symmetric_part_admits_no_gain():
    # H + H' = [[2, 3], [3, 2]] has eigenvalues 5 and -1: ||I - eta H|| >= 1 for every eta.
    H = np.array([[1.0, 0.0], [3.0, 1.0]])
    assert eta_range(H, criterion="singular_value").empty
    grid = np.linspace(-3, 3, 601)
    assert min(np.linalg.norm(np.eye(2) - g * H, 2) for g in grid) >= 1.0 - 1e-15


@pytest.mark.parametrize("law, reason", [
    (NormOptimal(qe=1.0, s=1e-3), "weights qe, s and r"),
    (FirLaw(taps=np.array([0.5, 1.0, 0.5]), taps_before=1), "tap vector"),
    (QFilter(q=ZeroPhaseLowPass(0.3), gp=1.0), "Q (I - A H)"),
    (LiftedMatrix(A=np.eye(4)), "full lifted matrix"),
    (PType(eta=np.array([[1.0, 0.0], [0.0, 1.0]])), "2 x 2 matrix, not a scalar"),
])
def test_laws_without_a_scalar_gain_get_no_ranges_and_a_reason(law, reason):
    assert reason in scalar_gain_reason(law)
    ranges = scalar_gain_ranges(law, lift(LAG, 6))
    assert ranges.asymptotic is None and ranges.monotone is None and reason in ranges.not_computed


def test_scalar_p_type_and_its_parameterised_fit_get_both_ranges():
    lifted = lift(LAG, 10)
    law = PType(eta=1.0)
    assert scalar_gain_reason(law) is None
    ranges = scalar_gain_ranges(law, lifted)
    assert ranges.not_computed is None
    assert ranges.asymptotic == eta_range(lifted) and ranges.monotone == eta_range(lifted, criterion="singular_value")
    # A parameterised feed-forward is judged by its target law (only name and target are read).
    assert scalar_gain_reason(SimpleNamespace(name="parameterised", target=law)) is None
    assert "target" in scalar_gain_reason(SimpleNamespace(name="parameterised", target=NormOptimal()))


def test_norm_optimal_certificate_reports_the_ranges_as_not_computed(example_loop):
    problem = LearningProblem(loop=example_loop, samples=40)
    certificate = certify(NormOptimal(qe=1.0, s=1e-3), problem)
    assert certificate.eta_range_asymptotic is None and certificate.eta_range_monotone is None
    assert "no scalar gain" in certificate.eta_range_not_computed
    p_type = certify(PType(eta=9.2), problem)
    assert p_type.eta_range_not_computed is None and not p_type.eta_range_monotone.empty


def test_blas_threads_limits_every_blas_pool_for_small_matrices():
    from threadpoolctl import threadpool_info

    with blas_threads(100):
        assert all(info["num_threads"] == 1 for info in threadpool_info() if info["user_api"] == "blas")
    before = [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]
    with blas_threads(SINGLE_THREAD_LIMIT + 1):
        assert [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"] == before


def test_gain_sweep_is_rho_and_the_2_norm_of_i_minus_eta_h():
    lifted = lift(LAG, 12)
    gains = np.linspace(0.0, 5.0, 7)
    rho, sigma = gain_sweep(lifted, gains)
    for gain, r, s in zip(gains, rho, sigma, strict=True):
        M = np.eye(12) - gain * lifted.H
        assert r == pytest.approx(abs(1 - gain * 0.5), abs=1e-14)  # triangular: eig = 1 - eta h_1
        assert s == pytest.approx(np.linalg.svd(M, compute_uv=False)[0], rel=1e-13)


def test_report_rows_say_not_computed_and_why(example_loop):
    from optilc.report.certificate_section import _eta_rows

    problem = LearningProblem(loop=example_loop, samples=20)
    rows = _eta_rows(certify(NormOptimal(qe=1.0, s=1e-3), problem))
    assert rows == [["admissible scalar eta (rho < 1, ||.||_2 < 1)", "not computed",
                     "norm-optimal learning has no scalar gain: its update is fixed by the weights qe, s and r"]]
    p_type = _eta_rows(certify(PType(eta=9.2), problem))
    assert [row[0] for row in p_type] == ["admissible scalar eta (rho < 1)", "admissible scalar eta (||.||_2 < 1)"]
    assert all(row[1].startswith("(0, ") and row[2] is None for row in p_type)
