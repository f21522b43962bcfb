"""Constrained least-squares fit of u_ff = Psi theta (optilc.synthesis.least_squares).

Reference numbers: the closed forms of linear least squares (numpy.linalg.lstsq, the normal
equations with a ridge term, the pseudo-inverse), and an independent cvxpy + CLARABEL solve of
the same bounded problem. Random data are seeded.
"""

from __future__ import annotations

import numpy as np
import pytest

from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError
from optilc.synthesis import ConstrainedLeastSquares, FitBounds, FitResult

#: Bounds must hold to this (absolute) tolerance in the OSQP result (polishing makes them exact).
BOUND_ATOL = 1e-7


@pytest.fixture
def basis():
    """Psi (60 x 3), seeded Gaussian; u_des = Psi [1, 2, -0.5] + 0.1 noise."""
    rng = np.random.default_rng(20240611)
    Psi = rng.standard_normal((60, 3))
    u_des = Psi @ np.array([1.0, 2.0, -0.5]) + 0.1 * rng.standard_normal(60)
    return Psi, u_des


def _lstsq(Psi, u):
    return np.linalg.lstsq(Psi, u, rcond=None)[0]


def _cvxpy_reference(Psi, u_des, bounds: FitBounds, lam: float = 0.0):
    """Independent solve of the same problem with cvxpy + CLARABEL: (theta, objective)."""
    import cvxpy as cp  # a dependency of optilc (pyproject), with CLARABEL

    assert "CLARABEL" in cp.installed_solvers()
    theta = cp.Variable(Psi.shape[1])
    u = Psi @ theta
    constraints = []
    if bounds.theta_upper is not None:
        finite = np.isfinite(np.broadcast_to(bounds.theta_upper, theta.shape))
        constraints.append(theta[finite] <= np.broadcast_to(bounds.theta_upper, theta.shape)[finite])
    if bounds.theta_lower is not None:
        finite = np.isfinite(np.broadcast_to(bounds.theta_lower, theta.shape))
        constraints.append(theta[finite] >= np.broadcast_to(bounds.theta_lower, theta.shape)[finite])
    if bounds.u_upper is not None:
        constraints.append(u <= bounds.u_upper)
    if bounds.u_lower is not None:
        constraints.append(u >= bounds.u_lower)
    if bounds.rate_max is not None:
        constraints.append(cp.abs(cp.diff(u)) <= bounds.rate_max * bounds.dt)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(u - u_des) + lam * cp.sum_squares(theta)),
                         constraints)
    problem.solve(solver="CLARABEL")
    assert problem.status == "optimal"
    return theta.value, problem.value


def _assert_within(result: FitResult, Psi, bounds: FitBounds):
    """Every bound of ``bounds`` holds for the result to BOUND_ATOL."""
    u = Psi @ result.theta
    np.testing.assert_allclose(result.u, u, rtol=0, atol=1e-12)
    if bounds.theta_upper is not None:
        assert np.all(result.theta <= bounds.theta_upper + BOUND_ATOL)
    if bounds.theta_lower is not None:
        assert np.all(result.theta >= bounds.theta_lower - BOUND_ATOL)
    if bounds.u_upper is not None:
        assert np.all(u <= bounds.u_upper + BOUND_ATOL)
    if bounds.u_lower is not None:
        assert np.all(u >= bounds.u_lower - BOUND_ATOL)
    if bounds.rate_max is not None:
        assert np.all(np.abs(np.diff(u)) <= bounds.rate_max * bounds.dt + BOUND_ATOL)


# -- unconstrained -----------------------------------------------------------------------------

def test_unconstrained_equals_lstsq(basis):
    Psi, u_des = basis
    result = ConstrainedLeastSquares(Psi).fit(u_des)
    np.testing.assert_allclose(result.theta, _lstsq(Psi, u_des), rtol=1e-10)
    np.testing.assert_allclose(result.residual_norm, np.linalg.norm(Psi @ result.theta - u_des), rtol=1e-12)
    assert (result.solver, result.status, result.iterations) == ("lstsq", "solved", 0)
    assert result.active == {} and result.active_indices == {}
    assert not result.warm_started
    with pytest.raises(ValueError):  # results are read-only
        result.theta[0] = 0.0


def test_rank_deficient_basis_gives_minimum_norm(basis):
    """Psi with a repeated column: lstsq's minimum-norm solution equals pinv(Psi) u."""
    Psi, u_des = basis
    Psi = np.column_stack([Psi, Psi[:, 0]])
    result = ConstrainedLeastSquares(Psi).fit(u_des)
    np.testing.assert_allclose(result.theta, np.linalg.pinv(Psi) @ u_des, rtol=1e-10)
    np.testing.assert_allclose(result.theta[0], result.theta[3], rtol=1e-10)


def test_regularisation_equals_closed_form(basis):
    """Ridge: theta = (Psi'Psi + lam I)^-1 Psi' u_des (normal equations, closed form)."""
    Psi, u_des = basis
    lam = 2.5
    result = ConstrainedLeastSquares(Psi, regularisation=lam).fit(u_des)
    expected = np.linalg.solve(Psi.T @ Psi + lam * np.eye(3), Psi.T @ u_des)
    np.testing.assert_allclose(result.theta, expected, rtol=1e-10)
    np.testing.assert_allclose(result.objective,
                               np.sum((Psi @ expected - u_des) ** 2) + lam * expected @ expected, rtol=1e-10)


@pytest.mark.parametrize("lam", [0.0, 2.5])
def test_osqp_with_inactive_bounds_equals_lstsq(basis, lam):
    """Bounds far from the optimum: the OSQP path equals the closed form to OSQP tolerance."""
    Psi, u_des = basis
    bounds = FitBounds(theta_lower=-1e3, theta_upper=np.full(3, 1e3), u_lower=-1e3, u_upper=1e3,
                       rate_max=1e6, dt=0.01)
    result = ConstrainedLeastSquares(Psi, bounds=bounds, regularisation=lam).fit(u_des)
    expected = np.linalg.solve(Psi.T @ Psi + lam * np.eye(3), Psi.T @ u_des)
    np.testing.assert_allclose(result.theta, expected, rtol=1e-6)
    assert (result.solver, result.status) == ("osqp", "solved")
    assert result.active == {"theta": 0, "u_ff": 0, "rate": 0}
    assert all(indices == () for indices in result.active_indices.values())


# -- constrained -------------------------------------------------------------------------------

def test_u_and_theta_bounds_match_cvxpy(basis):
    """The unconstrained optimum exceeds theta_upper[1] and u_upper; compare with CLARABEL."""
    Psi, u_des = basis
    free = _lstsq(Psi, u_des)
    u_upper = 0.8 * np.max(Psi @ free)
    bounds = FitBounds(theta_lower=[-np.inf, -np.inf, -np.inf], theta_upper=[np.inf, 1.5, np.inf],
                       u_upper=u_upper)
    assert free[1] > 1.5 and np.max(Psi @ free) > u_upper  # the test's premise

    result = ConstrainedLeastSquares(Psi, bounds=bounds).fit(u_des)
    _assert_within(result, Psi, bounds)
    theta_ref, objective_ref = _cvxpy_reference(Psi, u_des, bounds)
    np.testing.assert_allclose(result.objective, objective_ref, rtol=1e-6)
    np.testing.assert_allclose(result.theta, theta_ref, atol=1e-5)
    np.testing.assert_allclose(result.residual_norm ** 2, result.objective, rtol=1e-12)

    # Active set: the reference solution's tight bounds (to 1e-6) are the ones reported.
    u_ref = Psi @ theta_ref
    assert ("upper", 1) in result.active_indices["theta"]
    assert result.active["theta"] == 1
    expected_u = tuple(("upper", int(i)) for i in np.flatnonzero(u_upper - u_ref <= 1e-6))
    assert expected_u and result.active_indices["u_ff"] == expected_u
    assert result.active["u_ff"] == len(expected_u)
    assert set(result.active) == {"theta", "u_ff"}


def test_rate_bound_matches_cvxpy(basis):
    """rate_max below the unconstrained fit's largest step; compare with CLARABEL."""
    Psi, u_des = basis
    dt = 0.02  # s
    largest_step = np.max(np.abs(np.diff(Psi @ _lstsq(Psi, u_des))))
    bounds = FitBounds(rate_max=0.6 * largest_step / dt, dt=dt)

    result = ConstrainedLeastSquares(Psi, bounds=bounds).fit(u_des)
    _assert_within(result, Psi, bounds)
    theta_ref, objective_ref = _cvxpy_reference(Psi, u_des, bounds)
    np.testing.assert_allclose(result.objective, objective_ref, rtol=1e-6)
    np.testing.assert_allclose(result.theta, theta_ref, atol=1e-5)

    steps = np.diff(Psi @ theta_ref)
    limit = bounds.rate_max * dt
    expected = tuple(("upper" if step > 0 else "lower", int(i))
                     for i, step in enumerate(steps) if limit - abs(step) <= 1e-6)
    assert expected and result.active_indices["rate"] == expected
    assert result.active == {"rate": len(expected)}


def test_ridge_with_bounds_matches_cvxpy(basis):
    Psi, u_des = basis
    bounds = FitBounds(u_lower=-2.0, u_upper=2.0, rate_max=40.0, dt=0.02)
    result = ConstrainedLeastSquares(Psi, bounds=bounds, regularisation=3.0).fit(u_des)
    _assert_within(result, Psi, bounds)
    theta_ref, objective_ref = _cvxpy_reference(Psi, u_des, bounds, lam=3.0)
    np.testing.assert_allclose(result.objective, objective_ref, rtol=1e-6)
    np.testing.assert_allclose(result.theta, theta_ref, atol=1e-5)


def test_warm_start_needs_no_more_iterations(basis):
    """Second fit, nearby u_des: warm-started, not more iterations than a cold solve."""
    Psi, u_des = basis
    bounds = FitBounds(theta_upper=[np.inf, 1.5, np.inf], u_upper=4.0, rate_max=150.0, dt=0.02)
    fitter = ConstrainedLeastSquares(Psi, bounds=bounds)
    first = fitter.fit(u_des)
    nearby = u_des + 1e-3 * np.random.default_rng(7).standard_normal(u_des.size)
    second = fitter.fit(nearby)
    cold = ConstrainedLeastSquares(Psi, bounds=bounds).fit(nearby)
    assert not first.warm_started and second.warm_started and not cold.warm_started
    assert second.iterations <= cold.iterations
    np.testing.assert_allclose(second.theta, cold.theta, atol=1e-6)


# -- infeasible --------------------------------------------------------------------------------

def _step_basis(samples=20):
    """Psi = [1, step at samples/2]: u = a + b * step."""
    step = (np.arange(samples) >= samples // 2).astype(float)
    return np.column_stack([np.ones(samples), step])


def test_infeasible_only_in_combination_names_u_and_rate():
    """u <= 0 before the step and u >= 1 after it need b >= 1; the rate allows |b| <= 0.5."""
    Psi = _step_basis()
    half = Psi.shape[0] // 2
    u_lower = np.r_[np.full(half, -np.inf), np.ones(half)]
    u_upper = np.r_[np.zeros(half), np.full(half, np.inf)]
    bounds = FitBounds(theta_lower=-10.0, theta_upper=10.0, u_lower=u_lower, u_upper=u_upper,
                       rate_max=5.0, dt=0.1)
    fitter = ConstrainedLeastSquares(Psi, bounds=bounds)
    with pytest.raises(InfeasibleDesign, match=r"bounds on u_ff \(learning\.bounds\.u\) and the bound "
                       r"on the rate .*cannot both hold.*relax learning\.bounds\.u or learning\.bounds\.rate") as error:
        fitter.fit(np.zeros(Psi.shape[0]))
    assert error.value.groups == (("u_ff", "rate"),)
    assert "learning.bounds.theta" not in str(error.value)
    with pytest.raises(InfeasibleDesign, match="learning.bounds.rate"):  # again, from the cache
        fitter.fit(np.ones(Psi.shape[0]))


def test_infeasible_u_alone_names_u_and_the_sample():
    """A row of zeros in Psi at sample 5 with u_lower = 1 there: u_ff alone is infeasible."""
    rng = np.random.default_rng(3)
    Psi = rng.standard_normal((30, 4))
    Psi[5] = 0.0
    u_lower = np.full(30, -np.inf)
    u_lower[5] = 1.0
    bounds = FitBounds(u_lower=u_lower, rate_max=100.0, dt=0.1)
    with pytest.raises(InfeasibleDesign, match=r"bounds on u_ff \(learning\.bounds\.u\) cannot hold.*"
                       r"sample 5 every basis function is zero.*relax learning\.bounds\.u") as error:
        ConstrainedLeastSquares(Psi, bounds=bounds).fit(rng.standard_normal(30))
    assert error.value.groups == (("u_ff",),)
    assert "learning.bounds.rate" not in str(error.value)


def test_infeasible_only_all_three_together():
    """u = a + b*ramp: a <= 0 (theta), a + b >= 1 at the end (u), |b| <= 0.5 (rate); pairs feasible."""
    samples = 11
    Psi = np.column_stack([np.ones(samples), np.linspace(0.0, 1.0, samples)])
    u_lower = np.full(samples, -np.inf)
    u_lower[-1] = 1.0
    bounds = FitBounds(theta_upper=[0.0, np.inf], u_lower=u_lower, rate_max=0.5, dt=0.1)
    with pytest.raises(InfeasibleDesign, match=r"cannot all hold.*each pair.*relax learning\.bounds\.theta, "
                       r"learning\.bounds\.u or learning\.bounds\.rate") as error:
        ConstrainedLeastSquares(Psi, bounds=bounds).fit(np.ones(samples))
    assert error.value.groups == (("theta", "u_ff", "rate"),)


# -- solver failures ---------------------------------------------------------------------------

def test_iteration_limit_is_a_solver_failure(basis):
    Psi, u_des = basis
    bounds = FitBounds(theta_upper=[np.inf, 1.5, np.inf], u_upper=4.0)
    fitter = ConstrainedLeastSquares(Psi, bounds=bounds, max_iter=2)
    with pytest.raises(SolverFailure, match=r"maximum iterations reached.*raise max_iter \(now 2\)"):
        fitter.fit(u_des)


def test_inaccurate_solution_is_rejected(basis, monkeypatch):
    """OSQP's 'solved inaccurate' is not accepted (simulated: the status is hard to provoke)."""
    import osqp

    Psi, u_des = basis
    fitter = ConstrainedLeastSquares(Psi, bounds=FitBounds(u_upper=4.0))
    solve = fitter._solver.solve

    def inaccurate(raise_error=False):
        result = solve(raise_error=raise_error)
        result.info.status, result.info.status_val = "solved inaccurate", osqp.SolverStatus.OSQP_SOLVED_INACCURATE
        return result

    monkeypatch.setattr(fitter._solver, "solve", inaccurate)
    with pytest.raises(SolverFailure, match=r"'solved inaccurate'.*raise max_iter.*relax eps"):
        fitter.fit(u_des)


def test_non_finite_target_is_rejected(basis):
    Psi, u_des = basis
    u_des = u_des.copy()
    u_des[3] = np.nan
    with pytest.raises(SolverFailure, match="u_des"):
        ConstrainedLeastSquares(Psi).fit(u_des)


# -- input checks ------------------------------------------------------------------------------

@pytest.mark.parametrize("make, match", [
    (lambda Psi: ConstrainedLeastSquares(Psi[:, 0]), r"Psi: expected a 2-D \(N, p\) basis.*got shape \(60,\)"),
    (lambda Psi: ConstrainedLeastSquares(Psi, bounds=FitBounds(theta_upper=np.ones(4))),
     r"theta_upper: expected a float or shape \(3,\).*got shape \(4,\)"),
    (lambda Psi: ConstrainedLeastSquares(Psi, bounds=FitBounds(u_lower=np.zeros(59))),
     r"u_lower: expected a float or shape \(60,\).*got shape \(59,\)"),
    (lambda Psi: FitBounds(u_lower=np.zeros(3), u_upper=np.ones(4)), r"u_lower and u_upper.*3 and 4"),
    (lambda Psi: FitBounds(theta_lower=np.zeros((2, 2))), r"theta_lower: expected a float or a 1-D array"),
    (lambda Psi: ConstrainedLeastSquares(Psi).fit(np.zeros(59)), r"u_des: expected shape \(60,\).*got \(59,\)"),
])
def test_shape_errors(basis, make, match):
    Psi, _ = basis
    with pytest.raises(DimensionError, match=match):
        make(Psi)


@pytest.mark.parametrize("make, match", [
    (lambda: FitBounds(theta_lower=[0.0, 2.0, 0.0], theta_upper=[1.0, 1.0, 1.0]),
     r"learning\.bounds\.theta: theta_lower\[1\] = 2 exceeds theta_upper\[1\] = 1"),
    (lambda: FitBounds(u_lower=1.0, u_upper=0.5), r"learning\.bounds\.u: u_lower = 1 exceeds u_upper = 0.5"),
    (lambda: FitBounds(u_lower=np.nan), r"u_lower: expected numbers.*NaN"),
    (lambda: FitBounds(rate_max=-1.0, dt=0.1), r"learning\.bounds\.rate: rate_max: expected a non-negative"),
    (lambda: FitBounds(rate_max=1.0), r"dt: rate_max is given per second"),
    (lambda: FitBounds(rate_max=1.0, dt=0.0), r"dt: expected a positive"),
    (lambda: ConstrainedLeastSquares(np.ones((4, 2)), regularisation=-1.0), r"regularisation: expected a non-negative"),
    (lambda: ConstrainedLeastSquares(np.ones((4, 2)), eps=0.0), r"eps: expected a positive"),
    (lambda: ConstrainedLeastSquares(np.ones((4, 2)), max_iter=0), r"max_iter: expected a positive integer"),
    (lambda: ConstrainedLeastSquares(np.ones((4, 2)), bounds={"u_upper": 1.0}), r"bounds: expected a FitBounds"),
    (lambda: ConstrainedLeastSquares(np.array([[1.0, np.inf]])), r"Psi: expected finite values"),
])
def test_spec_errors(make, match):
    with pytest.raises(SpecError, match=match):
        make()


def test_groups():
    assert FitBounds().groups() == ()
    assert FitBounds(u_upper=1.0).groups() == ("u_ff",)
    assert FitBounds(theta_lower=0.0, rate_max=1.0, dt=0.5).groups() == ("theta", "rate")
    assert FitBounds(rate_max=2.0, dt=0.5).rate_step == 1.0
    assert ConstrainedLeastSquares(np.eye(3), bounds=FitBounds()).solver == "lstsq"
