"""ConstrainedNormOptimal: the QP equals the closed form without active bounds, an independent
conic solve with them, and the total-input prediction through the closed loop is exact."""

from __future__ import annotations

import json

import numpy as np
import pytest

import optilc
from optilc import Disturbances, LearningProblem
from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.laws.constrained import ConstrainedNormOptimal
from optilc.laws.constrained_formulations import input_sensitivity
from optilc.laws.norm_optimal import NormOptimal
from optilc.models.lifted import markov_parameters, toeplitz_blocks

N = 60
TRIALS = 8
WEIGHTS = dict(qe=1.0, s=1e-3)


@pytest.fixture(scope="module")
def problem(example_loop):
    return LearningProblem(loop=example_loop, samples=N)


@pytest.fixture(scope="module")
def experiment(example_loop, example_signals):
    """run(law) on Example 5.1 of [SA] with its output disturbance, design loop = actual loop."""
    _, reference, disturbance = example_signals

    def run(law, trials=TRIALS):
        return optilc.run(example_loop, law, reference=reference, trials=trials,
                          disturbances=Disturbances(output=disturbance))

    return run


@pytest.fixture(scope="module")
def unconstrained(experiment):
    """The closed-form NormOptimal experiment (|u_ff| reaches about 30.6, |u| likewise)."""
    return experiment(NormOptimal(**WEIGHTS))


def qp_by_cvxpy(H, u, e, *, qe, s, r, lower=None, upper=None, rate_step=None, u_next_sample=None,
                T=None, base=None, total_lower=None, total_upper=None):
    """The same QP in du, written independently in cvxpy and solved by CLARABEL (interior point)."""
    import cvxpy as cp

    du = cp.Variable(u.size)
    v = u + du
    constraints = []
    if lower is not None:
        constraints.append(v >= lower)
    if upper is not None:
        constraints.append(v <= upper)
    if rate_step is not None:
        constraints.append(cp.abs(cp.diff(v)) <= rate_step)
        constraints.append(cp.abs(u_next_sample - v[-1]) <= rate_step)
    if T is not None:
        total = base + T @ du
        if total_lower is not None:
            constraints.append(total >= total_lower)
        if total_upper is not None:
            constraints.append(total <= total_upper)
    cost = qe * cp.sum_squares(e - H @ du) + s * cp.sum_squares(du) + r * cp.sum_squares(v)
    program = cp.Problem(cp.Minimize(cost), constraints)
    program.solve(solver="CLARABEL")
    assert program.status == "optimal"
    return u + du.value, program.value


# -- without active bounds: the closed form ------------------------------------------------------

@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
@pytest.mark.parametrize("weights", [dict(qe=1.0, s=1e-3, r=0.0), dict(qe=1.0, s=1e-3, r=2e-3),
                                     dict(qe=50.0, s=0.2, r=0.05)])
def test_unconstrained_qp_equals_the_closed_form(experiment, weights, formulation):
    # Bounds far outside anything the trials reach (|u_ff|, |u| < 31, steps < 40 per sample):
    # present in the QP, never active, so the update must be NormOptimal's closed form.
    loose = ConstrainedNormOptimal(**weights, u_ff_lower=-1e3, u_ff_upper=1e3, rate_max=1e3,
                                   total_lower=-1e3, total_upper=1e3, formulation=formulation)
    closed = experiment(NormOptimal(**weights))
    qp = experiment(loose)
    scale = np.abs(closed.u_ff).max()
    np.testing.assert_allclose(qp.u_ff, closed.u_ff, rtol=1e-6, atol=1e-6 * scale)
    np.testing.assert_allclose(qp.error_norm, closed.error_norm, rtol=1e-6, atol=1e-6 * closed.error_norm[0])
    for state in qp.params[1:]:
        assert state["active"] == {"u_ff": 0, "rate": 0, "total": 0}
        assert state["status"] == "solved" and state["formulation"] == formulation
    assert qp.params[0]["active"] == {}


def test_without_bounds_the_update_is_the_closed_form_for_one_step(problem):
    rng = np.random.default_rng(3)
    u, e = rng.standard_normal((N, 1)), rng.standard_normal((N, 1))
    qp, closed = ConstrainedNormOptimal(qe=1.0, s=1e-2, r=1e-3), NormOptimal(qe=1.0, s=1e-2, r=1e-3)
    expected = closed.update(closed.init(problem), u, e)
    got = qp.update(qp.init(problem), u, e)
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    assert got[-1, 0] == u[-1, 0]  # window convention: the last d = 1 input is not learned


def test_linear_model_is_the_unconstrained_norm_optimal_one(problem):
    for weights in (dict(qe=1.0, s=1e-3), dict(qe=2.0, s=0.1, r=0.01)):
        got = ConstrainedNormOptimal(**weights, u_ff_upper=1.0).linear_model(problem)
        expected = NormOptimal(**weights).linear_model(problem)
        np.testing.assert_array_equal(got.A, expected.A)
        assert (got.Q is None) == (expected.Q is None)
        if got.Q is not None:
            np.testing.assert_array_equal(got.Q, expected.Q)
    assert "unconstrained law only" in " ".join(ConstrainedNormOptimal.linear_model.__doc__.split())


# -- an active bound on u_ff -------------------------------------------------------------------

LOWER, UPPER = -8.0, 12.0  # the unconstrained law needs |u_ff| up to 30.6 (fixture)


@pytest.fixture(scope="module")
def bounded(experiment):
    return experiment(ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=LOWER, u_ff_upper=UPPER))


def test_u_ff_bound_holds_in_every_trial_and_binds(bounded, unconstrained):
    assert np.all(bounded.u_ff >= LOWER - 1e-6) and np.all(bounded.u_ff <= UPPER + 1e-6)
    active = [state["active"]["u_ff"] for state in bounded.params[1:]]
    assert min(active) > 0
    indices = bounded.params[-1]["active_indices"]["u_ff"]
    assert {side for side, _, _ in indices} == {"lower", "upper"}
    for side, sample, channel in indices:
        assert abs(bounded.u_ff[-1, sample, channel] - (UPPER if side == "upper" else LOWER)) < 1e-6
    # The bound costs accuracy: the constrained limit is far above the unconstrained one.
    assert bounded.error_norm[-1] > 100 * unconstrained.error_norm[-1]


def test_error_decreases_until_the_bound_binds(bounded):
    # r = 0 and an exact model: du = 0 is feasible, so ||e_{k+1}|| <= ||e_k||. The error first
    # drops, then stalls at the best error the bound allows.
    norms = bounded.error_norm
    assert norms[1] < 0.6 * norms[0]
    assert np.all(np.diff(norms) <= 1e-9 * norms[0])
    np.testing.assert_allclose(norms[-1], norms[-2], rtol=1e-6)


def test_u_ff_bounded_update_equals_an_independent_conic_solve(bounded, problem):
    H = problem.lifted(1).H
    qe, s = WEIGHTS["qe"], WEIGHTS["s"]
    for k in (0, 1, 4):
        trial = bounded.trials[k]
        u, e = trial.u_ff[:-1, 0], trial.e[1:, 0]
        reference_u, reference_cost = qp_by_cvxpy(H, u, e, qe=qe, s=s, r=0.0, lower=LOWER, upper=UPPER)
        du = bounded.u_ff[k + 1, :-1, 0] - u
        cost = qe * np.sum((e - H @ du) ** 2) + s * np.sum(du**2)
        np.testing.assert_allclose(cost, reference_cost, rtol=1e-6)
        np.testing.assert_allclose(bounded.params[k + 1]["objective"], cost, rtol=1e-9)
        np.testing.assert_allclose(bounded.u_ff[k + 1, :-1, 0], reference_u, atol=1e-4)


def test_rate_bound_holds_and_matches_a_conic_solve(experiment, problem, example_loop):
    rate = 5.0  # per second; 7.5 per sample at dt = 1.5 s (the unconstrained steps reach ~25)
    history = experiment(ConstrainedNormOptimal(**WEIGHTS, rate_max=rate), trials=3)
    steps = np.abs(np.diff(history.u_ff, axis=1))
    assert np.all(steps <= rate * example_loop.dt + 1e-6)
    assert history.params[-1]["active"]["rate"] > 0
    H = problem.lifted(1).H
    trial = history.trials[1]
    _, reference_cost = qp_by_cvxpy(H, trial.u_ff[:-1, 0], trial.e[1:, 0], qe=1.0, s=1e-3, r=0.0,
                                    rate_step=rate * example_loop.dt, u_next_sample=trial.u_ff[-1, 0])
    np.testing.assert_allclose(history.params[2]["objective"], reference_cost, rtol=1e-6)


# -- the total input through the closed loop ---------------------------------------------------

def test_input_sensitivity_is_the_simulated_response_to_u_ff(example_loop):
    # Impulse in u_ff with r = v = 0: the simulated total input u_ff + u_fb is the impulse
    # response of (I + K G)^-1, which the law reads from python-control.
    impulse = np.zeros((N, 1))
    impulse[0] = 1.0
    simulated = example_loop.simulate(impulse, np.zeros((N, 1))).u[:, 0]
    markov = markov_parameters(input_sensitivity(example_loop), N)[:, 0, 0]
    np.testing.assert_allclose(markov, simulated, rtol=1e-10, atol=1e-12)
    assert markov[0] == pytest.approx(1.0)  # K G strictly proper: u_tot(t) = u_ff(t) + past terms
    # And y = G (I + K G)^-1 u_ff is the design model u_ff -> y.
    import control

    composed = markov_parameters(control.ss(example_loop.plant.system) * input_sensitivity(example_loop), N)
    lifted = markov_parameters(example_loop.feedforward_system(), N)
    np.testing.assert_allclose(composed, lifted, rtol=1e-9, atol=1e-12 * np.abs(lifted).max())


TOTAL = 20.0  # |u_ff + u_fb| <= 20; trial 0 peaks at 17.2, the unconstrained law at 30.6


@pytest.fixture(scope="module")
def total_bounded(experiment):
    return experiment(ConstrainedNormOptimal(**WEIGHTS, total_lower=-TOTAL, total_upper=TOTAL))


def test_total_input_bound_holds_in_the_simulated_trials(total_bounded, unconstrained):
    total = total_bounded.stack("u")
    # The design model is the simulated loop, so the prediction is exact: the bound holds in
    # every learned trial to the QP's accuracy, and binds.
    assert np.abs(total[1:]).max() <= TOTAL + 1e-6
    assert np.abs(total[1:]).max() >= TOTAL - 1e-6
    assert np.abs(unconstrained.stack("u")).max() > TOTAL + 10
    assert min(state["active"]["total"] for state in total_bounded.params[1:]) > 0
    assert np.all(np.diff(total_bounded.error_norm) <= 1e-9 * total_bounded.error_norm[0])


def test_total_input_prediction_is_exact_on_the_design_model(total_bounded, example_loop):
    T = toeplitz_blocks(markov_parameters(input_sensitivity(example_loop), N), N)[:, : N - 1]
    for k in range(3):
        before, after = total_bounded.trials[k], total_bounded.trials[k + 1]
        predicted = before.u[:, 0] + T @ (after.u_ff - before.u_ff)[:-1, 0]
        np.testing.assert_allclose(after.u[:, 0], predicted, rtol=0, atol=1e-9 * TOTAL)


def test_total_bounded_update_equals_an_independent_conic_solve(total_bounded, problem, example_loop):
    H = problem.lifted(1).H
    T = toeplitz_blocks(markov_parameters(input_sensitivity(example_loop), N), N)[:, : N - 1]
    trial = total_bounded.trials[1]
    _, reference_cost = qp_by_cvxpy(H, trial.u_ff[:-1, 0], trial.e[1:, 0], qe=1.0, s=1e-3, r=0.0, T=T,
                                    base=trial.u[:, 0], total_lower=-TOTAL, total_upper=TOTAL)
    np.testing.assert_allclose(total_bounded.params[2]["objective"], reference_cost, rtol=1e-6)


# -- warm start ----------------------------------------------------------------------------------

def test_warm_started_second_solve_takes_fewer_iterations_than_a_cold_one(problem, example_loop,
                                                                          example_signals):
    _, reference, disturbance = example_signals
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=LOWER, u_ff_upper=UPPER, total_upper=25.0)
    workspace = law.init(problem)
    trial0 = example_loop.simulate(np.zeros((N, 1)), reference, output_disturbance=disturbance)
    u1 = law.update(workspace, trial0.u_ff, trial0.e_measured, trial=trial0)
    assert law.state(workspace)["warm_started"] is False
    trial1 = example_loop.simulate(u1, reference, output_disturbance=disturbance)
    u2_warm = law.update(workspace, u1, trial1.e_measured, trial=trial1)
    warm = law.state(workspace)
    cold_workspace = law.init(problem)
    u2_cold = law.update(cold_workspace, u1, trial1.e_measured, trial=trial1)
    cold = law.state(cold_workspace)
    assert warm["warm_started"] and not cold["warm_started"]
    assert warm["iterations"] < cold["iterations"]
    np.testing.assert_allclose(u2_warm, u2_cold, rtol=1e-6, atol=1e-6 * UPPER)
    assert warm["solve_time"] > 0 and isinstance(warm["iterations"], int)


def test_state_and_parameters_are_plain_data(problem):
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_upper=2.0, rate_max=1.0)
    state = law.state(law.init(problem))
    assert state["active"] == {} and state["iterations"] == 0 and state["solve_time"] == 0.0
    parameters = law.parameters()
    assert json.loads(json.dumps(parameters)) == parameters
    assert parameters["groups"] == ["u_ff", "rate"]
    assert ConstrainedNormOptimal.name == "constrained"


# -- errors --------------------------------------------------------------------------------------

@pytest.mark.parametrize("options, match", [
    (dict(u_ff_lower=1.0, u_ff_upper=-1.0), r"learning\.bounds\.u_ff\.lower: lower = 1 exceeds upper = -1"),
    (dict(total_lower=3.0, total_upper=2.0), r"learning\.bounds\.total\.lower: lower = 3 exceeds upper = 2"),
    (dict(rate_max=-1.0), r"learning\.bounds\.rate: expected a non-negative rate"),
    (dict(u_ff_upper=float("nan")), r"learning\.bounds\.u_ff\.upper: expected a number or null, got NaN"),
    (dict(total_lower="low"), r"learning\.bounds\.total\.lower: expected a number or null"),
    (dict(qe=0.0), r"learning\.qe: expected a positive number"),
    (dict(s=-1.0), r"learning\.s: expected a non-negative number"),
    (dict(delay=-1), r"learning\.delay"),
    (dict(eps=0.0), r"eps: expected a positive"),
    (dict(max_iter=0), r"max_iter: expected a positive integer"),
])
def test_bad_options_are_spec_errors(options, match):
    with pytest.raises(SpecError, match=match):
        ConstrainedNormOptimal(**options)


def test_contradictory_total_and_u_ff_bounds_name_both_groups(experiment):
    # Sample 0: r(0) = v(0) = 0 and G is strictly proper, so e(0) = 0 and u_tot(0) = u_ff(0) <= 0.2,
    # which total >= 0.5 excludes; each bound alone can be met.
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_upper=0.2, total_lower=0.5)
    with pytest.raises(InfeasibleDesign, match=r"learning\.bounds\.u_ff.*and.*learning\.bounds\.total.*"
                                              r"cannot both hold.*relax learning\.bounds\.u_ff or "
                                              r"learning\.bounds\.total") as caught:
        experiment(law, trials=1)
    assert caught.value.groups == (("u_ff", "total"),)


def test_unreachable_total_bound_alone_is_named(experiment):
    # u_ff(59) is not learned (delay 1): the total input there moves only through the feedback's
    # response, which cannot bring it into [0.5, 0.6] together with every earlier sample.
    with pytest.raises(InfeasibleDesign, match=r"learning\.bounds\.total: \[0\.5, 0\.6\]\) cannot hold") as caught:
        experiment(ConstrainedNormOptimal(**WEIGHTS, total_lower=0.5, total_upper=0.6), trials=1)
    assert caught.value.groups == (("total",),)


def test_initial_input_outside_the_bounds_in_the_unlearned_tail(experiment):
    with pytest.raises(InfeasibleDesign, match=r"u_ff at sample 59 is \[0\.0\].*last 1 sample .*u0"):
        experiment(ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=0.1), trials=1)


def test_iteration_limit_is_a_solver_failure_with_a_hint(experiment):
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=LOWER, u_ff_upper=UPPER, max_iter=1)
    with pytest.raises(SolverFailure, match=r"status 'maximum iterations reached' after 1 iterations: "
                                            r"raise max_iter \(now 1\)"):
        experiment(law, trials=1)


def test_total_bound_needs_the_trial_record(problem):
    law = ConstrainedNormOptimal(**WEIGHTS, total_upper=20.0)
    with pytest.raises(SpecError, match=r"learning\.bounds\.total.*pass trial="):
        law.update(law.init(problem), np.zeros((N, 1)), np.ones((N, 1)))


def test_trial_record_of_another_input_is_refused(problem, example_loop, example_signals):
    _, reference, _ = example_signals
    law = ConstrainedNormOptimal(**WEIGHTS, total_upper=20.0)
    trial = example_loop.simulate(np.zeros((N, 1)), reference)
    with pytest.raises(SpecError, match=r"trial\.u_ff differs from u"):
        law.update(law.init(problem), np.ones((N, 1)), trial.e, trial=trial)


def test_wrong_signal_shape_is_a_dimension_error(problem):
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_upper=1.0)
    with pytest.raises(DimensionError, match=r"e: expected shape \(60, 1\), got \(59, 1\)"):
        law.update(law.init(problem), np.zeros((N, 1)), np.zeros((N - 1, 1)))


def test_condensed_window_above_the_dense_limit_is_refused(example_loop):
    from optilc.models.lifted import DENSE_LIMIT

    long = LearningProblem(loop=example_loop, samples=DENSE_LIMIT + 2)
    with pytest.raises(SpecError, match=r"task\.samples: the condensed QP .* dense lifted matrices, "
                                        r"limited to 1500 samples x channels.*use formulation 'sparse'"):
        ConstrainedNormOptimal(**WEIGHTS, u_ff_upper=1.0, formulation="condensed").init(long)


def test_unknown_formulation_lists_the_valid_ones():
    with pytest.raises(SpecError, match=r"learning\.formulation: expected one of auto, condensed, sparse, "
                                        r"got 'dense'"):
        ConstrainedNormOptimal(formulation="dense")


# -- the sparse (state-space, non-condensed) formulation -------------------------------------------

def mimo_loop():
    """A 2x2 discrete plant (3 states) under a 2x2 PI-like controller with feedthrough; dt = 0.1 s."""
    from optilc.models.linear import from_state_space
    from optilc.simulation.loop import TwoDofLoop

    A = np.array([[0.6, 0.2, 0.0], [0.0, 0.5, 0.1], [0.1, 0.0, 0.7]])
    B = np.array([[1.0, 0.0], [0.3, 1.0], [0.0, 0.5]])
    C = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0]])
    plant = from_state_space(A, B, C, None, dt=0.1, continuous=False)
    feedback = from_state_space(0.5 * np.eye(2), 0.2 * np.eye(2), np.eye(2), 0.8 * np.eye(2), dt=0.1,
                                continuous=False, name="feedback")
    return TwoDofLoop(plant=plant, feedback=feedback)


def feedthrough_loop():
    """Plant (z + 0.5)/(z - 0.3) with direct feedthrough (delay 0), K = 0.5/(z - 0.2); dt = 0.1 s."""
    from optilc.models.linear import from_transfer_function
    from optilc.simulation.loop import TwoDofLoop

    plant = from_transfer_function([1.0, 0.5], [1.0, -0.3], dt=0.1, continuous=False)
    feedback = from_transfer_function([0.5], [1.0, -0.2], dt=0.1, continuous=False, name="feedback")
    return TwoDofLoop(plant=plant, feedback=feedback)


def small_case(name, example_loop):
    """(loop, reference, bounds that bind) for the formulation comparisons."""
    if name == "example_5_1":
        t = 1.5 * np.arange(N)
        reference = (np.sin(0.16 * t) + np.sign(np.sin(0.2 * t)))[:, None]
        return example_loop, reference, dict(u_ff_lower=LOWER, u_ff_upper=UPPER, rate_max=5.0, total_upper=11.0)
    t = 0.1 * np.arange(80)
    if name == "mimo":
        reference = np.column_stack([np.sin(2 * t), np.sign(np.sin(1.5 * t))])
        return mimo_loop(), reference, dict(u_ff_lower=-1.0, u_ff_upper=1.5, total_lower=-1.2, total_upper=1.2)
    return feedthrough_loop(), np.sin(2 * t)[:, None], dict(u_ff_upper=0.3, rate_max=4.0)


@pytest.mark.parametrize("case", ["example_5_1", "mimo", "feedthrough"])
def test_closed_loop_state_space_has_the_loops_markov_parameters(case, example_loop):
    import control

    from optilc.laws.constrained_formulations import closed_loop_matrices

    loop, _, _ = small_case(case, example_loop)
    A, B, Cy, Dy, Cu = closed_loop_matrices(loop)
    to_output = markov_parameters(control.ss(A, B, Cy, Dy, loop.dt), 40)
    to_total = markov_parameters(control.ss(A, B, Cu, np.eye(loop.nu), loop.dt), 40)
    np.testing.assert_allclose(to_output, markov_parameters(loop.feedforward_system(), 40), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(to_total, markov_parameters(input_sensitivity(loop), 40), rtol=1e-9, atol=1e-12)
    # The total-input map against a simulation, channel by channel (impulse in u_ff, r = 0).
    for channel in range(loop.nu):
        impulse = np.zeros((40, loop.nu))
        impulse[0, channel] = 1.0
        simulated = loop.simulate(impulse, np.zeros((40, loop.ny))).u
        np.testing.assert_allclose(to_total[:, :, channel], simulated, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("case", ["example_5_1", "mimo", "feedthrough"])
def test_sparse_and_condensed_formulations_give_the_same_updates(case, example_loop):
    loop, reference, bounds = small_case(case, example_loop)
    histories = {formulation: optilc.run(loop, ConstrainedNormOptimal(**WEIGHTS, **bounds, formulation=formulation),
                                         reference=reference, trials=5)
                 for formulation in ("condensed", "sparse")}
    condensed, sparse = histories["condensed"], histories["sparse"]
    scale = np.abs(condensed.u_ff).max()
    np.testing.assert_allclose(sparse.u_ff, condensed.u_ff, rtol=1e-6, atol=1e-6 * scale)
    for a, b in zip(condensed.params[1:], sparse.params[1:]):
        np.testing.assert_allclose(b["objective"], a["objective"], rtol=1e-6)
        assert a["active"] == b["active"]
    assert sum(sum(state["active"].values()) for state in condensed.params[1:]) > 0  # the bounds bind


LONG = 2000  # > DENSE_LIMIT (1500): "auto" picks the sparse formulation


@pytest.fixture(scope="module")
def long_signals():
    t = 1.5 * np.arange(LONG)
    return (np.sin(0.016 * t) + np.sign(np.sin(0.02 * t)))[:, None]


def test_long_window_without_active_bounds_is_the_closed_form(example_loop, long_signals):
    problem = LearningProblem(loop=example_loop, samples=LONG)
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=-1e3, u_ff_upper=1e3)
    workspace = law.init(problem)
    assert law.state(workspace)["formulation"] == "sparse"
    trial = example_loop.simulate(np.zeros((LONG, 1)), long_signals)
    got = law.update(workspace, trial.u_ff, trial.e, trial=trial)
    # Closed form with the dense H, built here for the reference only (NormOptimal refuses it).
    H = problem.lifted(1).H
    step = np.linalg.solve(H.T @ H + WEIGHTS["s"] * np.eye(LONG - 1), H.T @ trial.e[1:, 0])
    np.testing.assert_allclose(got[:-1, 0], step, rtol=1e-6, atol=1e-6 * np.abs(step).max())
    assert law.state(workspace)["active"] == {"u_ff": 0}


def test_long_window_bounds_hold_in_the_simulated_trials(example_loop, long_signals):
    # With |u_ff| <= 3 alone the feedback peaks at |u| = 20.8 here; 18 binds at the square steps.
    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=-3.0, u_ff_upper=3.0, total_lower=-18.0, total_upper=18.0)
    history = optilc.run(example_loop, law, reference=long_signals, trials=3)
    assert all(state["formulation"] == "sparse" for state in history.params)
    assert np.abs(history.u_ff).max() <= 3.0 + 1e-6
    assert np.abs(history.stack("u")[1:]).max() <= 18.0 + 1e-6
    assert all(state["active"]["u_ff"] > 0 and state["active"]["total"] > 0 for state in history.params[1:])
    assert np.all(np.diff(history.error_norm) <= 1e-9 * history.error_norm[0])


# -- the screening solve (SCREENING_EPS) -------------------------------------------------------

def test_screening_then_polish_gives_the_tight_solve(experiment, monkeypatch):
    """With the screening solve (1e-3, polished, accepted by OSQP's test at eps = 1e-9) every update
    equals the plain ADMM solve to 1e-9 (SCREENING_EPS patched below eps: one solve at 1e-9), with
    bounds active; and it takes fewer iterations."""
    import optilc.laws.constrained_qp as constrained_qp

    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=LOWER, u_ff_upper=UPPER, total_lower=-25.0, total_upper=25.0)
    screened = experiment(law)
    monkeypatch.setattr(constrained_qp, "SCREENING_EPS", 0.0)
    tight = experiment(law)
    np.testing.assert_allclose(screened.u_ff, tight.u_ff, rtol=0, atol=1e-9 * np.abs(tight.u_ff).max())
    assert sum(p["active"]["u_ff"] for p in screened.params[1:]) > 0
    assert sum(p["iterations"] for p in screened.params[1:]) < sum(p["iterations"] for p in tight.params[1:])


def test_the_tolerance_test_refuses_residuals_and_wrong_signed_multipliers(problem):
    """_meets is OSQP's termination test at eps, plus the sign of y: checked on hand-made points of a
    1-variable QP min (x - 2)^2 s.t. x <= 1 (solution x = 1, y = 2 > 0 on the upper bound)."""
    from types import SimpleNamespace

    import scipy.sparse as sparse

    qp = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=LOWER, u_ff_upper=UPPER).init(problem).data["qp"]
    qp._P, qp._A = sparse.csr_matrix([[2.0]]), sparse.csr_matrix([[1.0]])
    q, lower, upper = np.array([-4.0]), np.array([-np.inf]), np.array([1.0])

    def meets(x, y):
        return qp._meets(SimpleNamespace(x=np.array([x]), y=np.array([y])), q, lower, upper, 1e-9)

    assert meets(1.0, 2.0)
    assert not meets(1.0 + 1e-6, 2.0)    # primal residual 1e-6 > 1e-9 (1 + 1)
    assert not meets(1.0, 2.0 + 1e-6)    # dual residual
    assert not meets(0.5, 3.0)           # y > 0 while the upper bound is not active, dual residual 0
    assert not meets(float("nan"), 2.0)


def test_a_screening_solve_that_misses_eps_continues_to_it(experiment, monkeypatch):
    """_meets refusing every screening solution: ADMM goes on to eps from it, with the same feed-forward (1e-9) as
    the accepted screening solves, and the iterations of both solves counted."""
    import optilc.laws.constrained_qp as constrained_qp

    law = ConstrainedNormOptimal(**WEIGHTS, u_ff_lower=LOWER, u_ff_upper=UPPER)
    screened = experiment(law, trials=3)
    monkeypatch.setattr(constrained_qp._QP, "_meets", lambda *args, **kwargs: False)
    continued = experiment(law, trials=3)
    np.testing.assert_allclose(continued.u_ff, screened.u_ff, rtol=0, atol=1e-9 * np.abs(screened.u_ff).max())
    assert all(c["iterations"] > s["iterations"] for c, s in zip(continued.params[1:], screened.params[1:]))
