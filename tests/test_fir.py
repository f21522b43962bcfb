"""FIR learning filters: the law (optilc.laws.fir) and their design (optilc.synthesis.fir).

Reference numbers and where they come from:

* the law's update is the lifted banded Toeplitz matrix ``A[i, j] = l_{i-j}`` applied to the
  window (an identity), and an explicit sum of shifted error records for a 16000-sample trial;
* the first-order plant ``P0(z) = 0.1 / (z - 0.9)`` (delay 1) is inverted exactly by the two
  causal taps ``l_0 = 10, l_1 = -9`` (``(1 - 0.9 z^-1) / 0.1``), so one plant gives bound 0;
* for the set ``{0.8 P0, 1.2 P0}`` the minimax of ``max(|1 - 0.8 z|, |1 - 1.2 z|)`` over complex
  ``z = L P0`` is attained at ``z = 1`` with value ``(1.2 - 0.8) / (1.2 + 0.8) = 0.2``, at every
  frequency: the closed-form optimum of the program;
* a causal filter cannot beat bound 1 on a non-minimum-phase plant (maximum modulus principle:
  ``1 - L P`` is analytic outside the unit disk and equals 1 at the zero);
* every certificate is recomputed here in numpy, with frequency responses summed directly.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from optilc import LearningProblem, TwoDofLoop, ZeroPhaseLowPass, lift, run
from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.laws.fir import FirLaw, fir_apply, fir_frequency_response, fir_matrix
from optilc.models.linear import from_transfer_function
from optilc.synthesis import FirDesign, fir_filter, plant_frequency_response

POLE, GAIN, DT = 0.9, 0.1, 0.01
#: Markov parameters stored for the first-order plants (0.9^400 ~ 5e-19: the tail is negligible).
MARKOV_COUNT = 400
#: Samples of the long-trial simulations.
LONG = 2000
TRIALS = 10


def first_order_markov(scale: float) -> np.ndarray:
    """h_0 = 0, h_k = scale * 0.1 * 0.9^(k-1): Markov data of scale * 0.1 / (z - 0.9)."""
    return np.r_[0.0, scale * GAIN * POLE ** np.arange(MARKOV_COUNT - 1)]


def first_order_loop(scale: float) -> TwoDofLoop:
    plant = from_transfer_function([scale * GAIN], [1.0, -POLE], dt=DT, continuous=False,
                                   name=f"plant_{round(100 * scale)}")
    return TwoDofLoop(plant=plant)


def direct_response(markov: np.ndarray, delay: int, w: np.ndarray) -> np.ndarray:
    """sum_j h_j e^{-jw(j - d)}, summed term by term (independent of the FFT folding)."""
    k = np.arange(markov.size) - delay
    return np.array([np.sum(markov * np.exp(-1j * omega * k)) for omega in w])


def direct_bound(taps, taps_before, markov, delay, w, q=None) -> float:
    """max_w |Q (1 - L P)| in numpy, L and P summed term by term."""
    offsets = np.arange(len(taps)) - taps_before
    L = np.array([np.sum(taps * np.exp(-1j * omega * offsets)) for omega in w])
    weight = np.ones(w.size)
    if q is not None:
        from scipy.signal import freqz

        weight = np.abs(freqz(*q.coefficients, worN=w)[1]) ** 2
    return float(np.max(np.abs(weight * (1.0 - L * direct_response(markov, delay, w)))))


def smooth_reference(samples: int) -> np.ndarray:
    """r(0) = 0 (the sample before the window cannot be learned), a hump plus a square wave."""
    t = np.arange(samples) / samples
    r = np.sin(np.pi * t) ** 2 + 0.2 * (np.sin(6 * np.pi * t) > 0) * (t > 0)
    return r[:, None]


@pytest.fixture(scope="module")
def pair():
    """The set {0.8 P0, 1.2 P0} lifted over a 2000-sample trial (window 1999, delay 1)."""
    return [lift(first_order_markov(s), samples=LONG - 1, delay=1) for s in (0.8, 1.2)]


@pytest.fixture(scope="module")
def pair_design(pair):
    return fir_filter(pair, taps_before=5, taps_after=20, frequencies=256)


# -- the law -----------------------------------------------------------------------------------

@pytest.mark.parametrize("q", [None, ZeroPhaseLowPass(cutoff=0.3, order=2)], ids=["no_q", "q"])
@pytest.mark.parametrize("delay", [1, 3])
def test_update_equals_the_lifted_banded_toeplitz_form(q, delay):
    problem = LearningProblem(loop=first_order_loop(1.0), samples=40)
    rng = np.random.default_rng(7)
    law = FirLaw(taps=rng.standard_normal(9), taps_before=3, q=q, delay=delay)
    u, e = rng.standard_normal((40, 1)), rng.standard_normal((40, 1))
    u_next = law.update(law.init(problem), u, e)
    linear = law.linear_model(problem)
    n = 40 - delay
    window = u[:n, 0] + linear.A @ e[delay:, 0]
    expected = window if q is None else linear.Q @ window
    np.testing.assert_allclose(u_next[:n, 0], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(u_next[n:], u[n:])  # inputs that reach no output in the trial


def test_sign_convention_negative_offsets_look_ahead():
    # One tap at k = -2: (L e)(t) = e(t + 2), zero past the window; L(e^{jw}) = e^{+2jw}.
    taps = np.array([1.0, 0.0, 0.0])  # k = -2, -1, 0
    e = np.arange(1.0, 7.0)
    np.testing.assert_array_equal(fir_apply(taps, 2, e), [3, 4, 5, 6, 0, 0])
    np.testing.assert_array_equal(fir_matrix(taps, 2, 6) @ e, fir_apply(taps, 2, e))
    w = np.linspace(0, np.pi, 5)
    np.testing.assert_allclose(fir_frequency_response(taps, 2, w), np.exp(2j * w), atol=1e-15)
    law = FirLaw(taps=taps, taps_before=2)
    np.testing.assert_array_equal(law.offsets, [-2, -1, 0])
    assert law.taps_after == 0


def test_update_runs_by_convolution_on_a_16000_sample_trial():
    samples, delay, before = 16000, 1, 4
    problem = LearningProblem(loop=first_order_loop(1.0), samples=samples)
    rng = np.random.default_rng(3)
    taps = rng.standard_normal(12)
    law = FirLaw(taps=taps, taps_before=before, q=ZeroPhaseLowPass(cutoff=0.2), delay=delay)
    u, e = rng.standard_normal((samples, 1)), rng.standard_normal((samples, 1))
    u_next = law.update(law.init(problem), u, e)
    # Reference: sum_k l_k e(d + t - k), each term a shifted copy of the window's error.
    n = samples - delay
    window, learned = e[delay:, 0], np.zeros(n)
    for j, tap in enumerate(taps):
        k = j - before
        lo, hi = max(0, k), min(n, n + k)
        learned[lo:hi] += tap * window[lo - k:hi - k]
    expected = law.q.apply((u[:n, 0] + learned)[:, None])[:, 0]
    np.testing.assert_allclose(u_next[:n, 0], expected, rtol=1e-10, atol=1e-10)
    with pytest.raises(SpecError, match="frequency-grid certificate"):
        law.linear_model(problem)


@pytest.mark.parametrize("q", [None, ZeroPhaseLowPass(cutoff=0.3, order=2)], ids=["no_q", "q"])
def test_matrix_free_prediction_equals_the_dense_iteration(q):
    plant = lift(first_order_markov(1.0), samples=50, delay=1)
    rng = np.random.default_rng(11)
    law = FirLaw(taps=rng.standard_normal(6), taps_before=2, q=q, delay=1)
    e0 = rng.standard_normal(50)
    A = fir_matrix(law.taps, 2, 50)
    Q = np.eye(50) if q is None else q.lifted(50)
    u, expected = np.zeros(50), [e0]
    for _ in range(4):
        u = Q @ (u + A @ expected[-1])
        expected.append(e0 - plant.H @ u)
    np.testing.assert_allclose(law.predict(plant, e0, 4), np.array(expected), rtol=1e-9, atol=1e-10)


def test_parameters_are_plain_data(pair_design):
    law = pair_design.law()
    assert law.name == "fir" and law.delay == 1 and law.q is None
    params = json.loads(json.dumps(law.parameters()))
    assert params["taps_before"] == 5 and params["taps_after"] == 20 and len(params["taps"]) == 26


# -- frequency responses -----------------------------------------------------------------------

@pytest.mark.parametrize("delay", [1, 2])
def test_plant_response_fft_equals_the_direct_sum(delay):
    markov = first_order_markov(1.0)
    plant = lift(markov, samples=50, delay=delay)
    uniform = np.linspace(0, np.pi, 65)
    np.testing.assert_allclose(plant_frequency_response(plant, uniform),
                               direct_response(markov, delay, uniform), rtol=1e-12, atol=1e-13)
    scattered = np.array([0.0, 0.3, 1.1, 2.9])
    np.testing.assert_allclose(plant_frequency_response(plant, scattered),
                               direct_response(markov, delay, scattered), rtol=1e-12, atol=1e-13)


# -- designs and certificates ------------------------------------------------------------------

def test_one_plant_design_and_its_lifted_check(example_plant):
    # Third-order example plant (minimum phase), N = 200 samples, window 199, delay 1.
    plant = lift(example_plant.system, samples=199, delay=1)
    design = fir_filter(plant, taps_before=2, taps_after=20, frequencies=256)
    assert isinstance(design, FirDesign) and design.status == "optimal"
    assert design.bound < 1e-3 and design.rate < 1e-3
    assert design.winding == (0,) and design.grid_warning is None
    # Certificate recomputed in numpy, independently of cvxpy.
    fine = np.linspace(0, np.pi, design.check_frequencies)
    markov = plant.markov[:, 0, 0]
    assert direct_bound(design.taps, 2, markov, 1, design.frequencies) <= design.bound + 1e-6
    np.testing.assert_allclose(direct_bound(design.taps, 2, markov, 1, fine), design.bound_fine_grid,
                               rtol=1e-6, atol=1e-9)
    # Lifted check at N = 200: independent dense matrices (scipy Toeplitz), both below 1 and
    # consistent with the frequency bound up to edge effects.
    from scipy.linalg import toeplitz

    H = toeplitz(markov[1:200], np.zeros(199))
    column = np.r_[design.taps[2:], np.zeros(199 - 21)]
    row = np.r_[design.taps[2::-1], np.zeros(199 - 3)]
    A = toeplitz(column, row)
    sigma = np.linalg.norm(np.eye(199) - H @ A, 2)
    (check,) = design.lifted
    assert check["window"] == 199 and check["domain"] == "error"
    np.testing.assert_allclose(check["max_singular_value"], sigma, rtol=1e-9, atol=1e-12)
    assert check["spectral_radius"] < 1 and check["max_singular_value"] < 1
    assert check["max_singular_value"] <= design.rate + 1e-2


def test_two_plant_bound_is_the_closed_form_and_holds_on_every_plant(pair, pair_design):
    design = pair_design
    np.testing.assert_allclose(design.bound, 0.2, rtol=0, atol=1e-6)  # (1.2 - 0.8) / (1.2 + 0.8)
    one = fir_filter(pair[:1], taps_before=5, taps_after=20, frequencies=256, lifted_limit=0)
    assert one.bound < 1e-6 <= design.bound  # exact inverse of 0.8 P0 is in the filter class
    fine = np.linspace(0, np.pi, design.check_frequencies)
    for index, scale in enumerate((0.8, 1.2)):
        markov = first_order_markov(scale)
        assert direct_bound(design.taps, 5, markov, 1, design.frequencies) <= design.bound + 1e-6
        np.testing.assert_allclose(direct_bound(design.taps, 5, markov, 1, fine),
                                   design.plant_peaks[index], rtol=1e-6, atol=1e-9)
    assert design.bound_fine_grid <= design.bound + 1e-6
    # The optimum is L = 1/P0: l_0 = 10, l_1 = -9 (offset 0 is taps[5]), the rest zero.
    np.testing.assert_allclose(design.taps[5:7], [10.0, -9.0], atol=1e-3)
    # A 1999-sample window is beyond the dense limit: said so, not computed.
    assert design.lifted == (None, None) and "not computed" in design.lifted_note


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_long_trials_converge_at_the_certified_rate_on_both_plants(pair_design, scale):
    history = run(first_order_loop(1.0), pair_design.law(), reference=smooth_reference(LONG),
                  trials=TRIALS, actual=first_order_loop(scale))
    norms = history.error_norm
    ratios = norms[1:] / norms[:-1]
    geometric_mean = float(np.exp(np.mean(np.log(ratios))))
    # For this set the bound is attained at every frequency, so the simulated rate equals it up
    # to the solver's accuracy: the relative slack 1e-4 covers that, nothing else.
    assert geometric_mean <= pair_design.rate * (1 + 1e-4)
    assert norms[-1] < 1e-6 * norms[0]


def test_q_filtered_design_converges_to_a_nonzero_limit(pair):
    q = ZeroPhaseLowPass(cutoff=0.2, order=2)
    design = fir_filter(pair, taps_before=5, taps_after=20, frequencies=256, q_filter=q)
    assert design.rate < 0.25 and design.unfiltered_bound == 1.0
    assert design.unfiltered_peak <= 1.0 + 1e-3
    fine = np.linspace(0, np.pi, design.check_frequencies)
    for index, scale in enumerate((0.8, 1.2)):
        np.testing.assert_allclose(direct_bound(design.taps, 5, first_order_markov(scale), 1, fine, q),
                                   design.plant_peaks[index], rtol=1e-6, atol=1e-9)
    for scale in (0.8, 1.2):
        history = run(first_order_loop(1.0), design.law(), reference=smooth_reference(LONG),
                      trials=16, actual=first_order_loop(scale))
        norms = history.error_norm
        steps = np.abs(np.diff(norms))
        assert steps[-1] < 1e-6 * norms[0]          # a constant error norm ...
        assert norms[-1] > 1e-3 * norms[0]          # ... that is not zero (the fixed point)
        # The input iteration contracts: u_{k+1} - u_k = Q (I - A H) (u_k - u_{k-1}).
        du = np.linalg.norm(np.diff(history.u_ff[:, :, 0], axis=0), axis=1)
        assert float(np.exp(np.mean(np.log(du[1:] / du[:-1])))) <= design.rate * (1 + 1e-2)


def test_unfiltered_bound_keeps_the_q_design_from_diverging():
    # Without |1 - L P| <= 1 the weighted program leaves L free where Q is small: huge taps,
    # and the lifted iteration of a 300-sample window diverges although the bound is 0.2.
    plants = [lift(first_order_markov(s), samples=299, delay=1) for s in (0.8, 1.2)]
    q = ZeroPhaseLowPass(cutoff=0.2, order=2)
    bare = fir_filter(plants, taps_before=5, taps_after=20, frequencies=256, q_filter=q,
                      unfiltered_bound=None, lifted_limit=0)
    guarded = fir_filter(plants, taps_before=5, taps_after=20, frequencies=256, q_filter=q,
                         lifted_limit=0)
    assert bare.unfiltered_bound is None and bare.unfiltered_peak > 10
    for design, diverges in ((bare, True), (guarded, False)):
        A, Q = fir_matrix(design.taps, 5, 299), q.lifted(299)
        radius = max(np.max(np.abs(np.linalg.eigvals(Q @ (np.eye(299) - A @ p.H))))
                     for p in plants)
        assert bool(radius > 1) is diverges


def test_non_minimum_phase_plant_needs_look_ahead_and_is_flagged():
    # P(z) = -0.2 (z - 1.5) / (z^2 - 1.3 z + 0.4): zero at 1.5, outside the unit circle.
    import control

    plant = lift(control.tf([-0.2, 0.3], [1.0, -1.3, 0.4], 1.0), samples=59, delay=1)
    with pytest.raises(InfeasibleDesign, match="taps_before") as caught:
        fir_filter(plant, taps_before=0, taps_after=10, lifted_limit=0)
    assert "convex hull" not in str(caught.value)  # one plant, no sign conflict: taps are the fix
    assert caught.value.design.rate == pytest.approx(1.0, abs=1e-6)  # maximum modulus: >= 1
    design = fir_filter(plant, taps_before=30, taps_after=10)
    assert design.rate < 1e-3 and design.winding == (-1,)
    assert "Caution" in design.statement
    # The finite trial has a direction no bounded filter learns: lifted spectral radius ~ 1.
    assert design.lifted[0]["spectral_radius"] > 0.9


def test_coarse_design_grid_is_reported(pair):
    with pytest.warns(RuntimeWarning, match="too few"):
        with pytest.raises(InfeasibleDesign) as caught:
            fir_filter(pair, taps_before=5, taps_after=20, frequencies=8, lifted_limit=0)
    assert "too few" in caught.value.design.grid_warning


def test_opposite_signs_cannot_share_a_filter():
    plants = [lift(first_order_markov(s), samples=99, delay=1) for s in (1.0, -1.0)]
    with pytest.raises(InfeasibleDesign, match="0 lies in the convex hull of the plants. responses"):
        fir_filter(plants, taps_before=2, taps_after=5, lifted_limit=0)


# -- errors ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, error, match", [
    ({"taps_before": -1, "taps_after": 3}, SpecError, "learning.taps_before: expected a non-negative"),
    ({"taps_before": 1, "taps_after": 2.5}, SpecError, "learning.taps_after"),
    ({"taps_before": 1, "taps_after": 3, "frequencies": [0.1, 4.0]}, SpecError, r"in \[0, pi\]"),
    ({"taps_before": 1, "taps_after": 3, "frequencies": 1}, SpecError, "at least 2"),
    ({"taps_before": 1, "taps_after": 3, "check_factor": 0}, SpecError, "learning.check_factor"),
    ({"taps_before": 1, "taps_after": 3, "solver": "OSQP"}, SpecError, "learning.solver"),
    ({"taps_before": 1, "taps_after": 3, "unfiltered_bound": 0.5}, SpecError, "unfiltered_bound"),
    ({"taps_before": 1, "taps_after": 3, "q_filter": 0.3}, SpecError, "ZeroPhaseLowPass"),
])
def test_bad_arguments(kwargs, error, match):
    plant = lift(first_order_markov(1.0), samples=30, delay=1)
    with pytest.raises(error, match=match):
        fir_filter([plant], **kwargs)


def test_bad_plant_sets():
    with pytest.raises(SpecError, match="at least one plant"):
        fir_filter([], taps_before=1, taps_after=3)
    mimo = lift(np.zeros((5, 2, 2)) + np.eye(2), samples=10)
    with pytest.raises(DimensionError, match="SISO"):
        fir_filter([mimo], taps_before=1, taps_after=3)
    mixed = [lift(first_order_markov(1.0), samples=30, delay=d) for d in (1, 2)]
    with pytest.raises(SpecError, match="one assumed delay"):
        fir_filter(mixed, taps_before=1, taps_after=3)
    with pytest.raises(SpecError, match="LiftedSystem"):
        fir_filter([first_order_markov(1.0)], taps_before=1, taps_after=3)


def test_solver_failure_has_a_hint(monkeypatch):
    import cvxpy as cp

    def failing(self, *args, **kwargs):
        raise cp.error.SolverError("simulated failure")

    monkeypatch.setattr(cp.Problem, "solve", failing)
    plant = lift(first_order_markov(1.0), samples=30, delay=1)
    with pytest.raises(SolverFailure, match="hint: try the other solver"):
        fir_filter(plant, taps_before=1, taps_after=3)


def test_law_rejects_bad_parameters_and_mimo_loops():
    with pytest.raises(SpecError, match="learning.taps_before"):
        FirLaw(taps=[1.0, 2.0], taps_before=2)
    with pytest.raises(SpecError, match="learning.taps"):
        FirLaw(taps=[1.0, np.nan])
    with pytest.raises(DimensionError, match="learning.taps"):
        FirLaw(taps=np.ones((2, 2)))
    from optilc.models.linear import from_state_space

    mimo = TwoDofLoop(plant=from_state_space(0.5 * np.eye(2), np.eye(2), np.eye(2), None, dt=DT,
                                             continuous=False))
    with pytest.raises(DimensionError, match="SISO"):
        FirLaw(taps=[1.0]).init(LearningProblem(loop=mimo, samples=20))
