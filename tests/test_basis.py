"""Tests of optilc.basis: every column against an independent closed form or simulation.

The grid is that of Example 5.2 of [SA] (ILC-NOTES section 8): t = 1.5 k, k = 0 ... 59.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from optilc.errors import DimensionError, SpecError
from optilc.models.basis import (
    BasisContext,
    BSpline,
    Constant,
    Exponential,
    FilterRegressor,
    Fourier,
    Gaussian,
    Polynomial,
    PowerExponential,
    Reference,
    UserExpression,
    basis_matrix,
    basis_names,
    conditioning,
)

DT = 1.5
T = DT * np.arange(60)  # Example 5.2 grid, T[-1] = 88.5 s
R = 1.0 - np.exp(-0.3 * T)  # Example 5.2 reference


def context(reference=R, *, t=T, dt=DT, variables=None) -> BasisContext:
    return BasisContext(t=t, dt=dt, reference=reference, variables=variables or {})


# --------------------------------------------------------------------------------------------
# Closed-form columns
# --------------------------------------------------------------------------------------------

CLOSED_FORMS = [
    pytest.param(Exponential(0.3), [np.exp(-0.3 * T)], ["exp(-0.3 t)"], id="exp"),
    pytest.param(Constant(), [np.ones_like(T)], ["1"], id="constant"),
    pytest.param(PowerExponential(1, 0.6), [T * np.exp(-0.6 * T)], ["t^1 exp(-0.6 t)"],
                 id="t-exp"),
    pytest.param(PowerExponential(3, 0.2), [T ** 3 * np.exp(-0.2 * T)], ["t^3 exp(-0.2 t)"],
                 id="t3-exp"),
    pytest.param(Polynomial(2), [T / 88.5, (T / 88.5) ** 2], ["(t/T)^1", "(t/T)^2"], id="poly"),
    pytest.param(Polynomial(1, include_constant=True), [np.ones_like(T), T / 88.5],
                 ["1", "(t/T)^1"], id="poly-constant"),
    pytest.param(Gaussian((10.0, 40.0), 5.0),
                 [np.exp(-(T - 10) ** 2 / 50), np.exp(-(T - 40) ** 2 / 50)],
                 ["Gaussian at 10 s (width 5 s)", "Gaussian at 40 s (width 5 s)"], id="gauss"),
    pytest.param(Fourier((0.5, 0.16)),
                 [np.cos(0.5 * T), np.sin(0.5 * T), np.cos(0.16 * T), np.sin(0.16 * T)],
                 ["cos(0.5 t)", "sin(0.5 t)", "cos(0.16 t)", "sin(0.16 t)"], id="fourier"),
    pytest.param(Reference(), [R], ["r (reference)"], id="reference"),
    pytest.param(UserExpression("mass * t * exp(-0.6*t) + k"),
                 [2.0 * T * np.exp(-0.6 * T) + np.arange(60)],
                 ["mass * t * exp(-0.6*t) + k"], id="expression"),
    pytest.param(UserExpression("2"), [np.full_like(T, 2.0)], ["2"], id="constant-expression"),
]


@pytest.mark.parametrize(("regressor", "expected", "names"), CLOSED_FORMS)
def test_columns_match_closed_form(regressor, expected, names):
    ctx = context(variables={"mass": 2.0})
    columns = regressor.columns(ctx)
    assert columns.shape == (60, len(expected))
    np.testing.assert_allclose(columns, np.column_stack(expected), rtol=1e-13, atol=1e-15)
    assert regressor.names() == names
    assert basis_names([regressor], ctx) == names


def test_example_5_2_basis_matrix():
    """[SA] Example 5.2: the regressors exp(-0.3 t), 1, t exp(-0.6 t) (ILC-NOTES section 8)."""
    regressors = [Exponential(0.3), Constant(), PowerExponential(1, 0.6)]
    psi = basis_matrix(regressors, context())
    expected = np.column_stack([np.exp(-0.3 * T), np.ones(60), T * np.exp(-0.6 * T)])
    np.testing.assert_allclose(psi, expected, rtol=1e-13, atol=1e-15)
    assert basis_names(regressors, context()) == ["exp(-0.3 t)", "1", "t^1 exp(-0.6 t)"]
    report = conditioning(psi)
    assert (report.rank, report.columns, report.rank_deficient) == (3, 3, False)
    assert report.dependent_columns == ()
    # Independent: numpy's 2-norm condition number and singular values.
    np.testing.assert_allclose(report.condition_number, np.linalg.cond(psi), rtol=1e-10)
    np.testing.assert_allclose(report.singular_values, np.linalg.svd(psi, compute_uv=False),
                               rtol=1e-12)


def test_negative_rate_and_zero_rate_names():
    assert Exponential(-0.2).names() == ["exp(0.2 t)"]
    assert PowerExponential(2, 0).names() == ["t^2"]
    np.testing.assert_allclose(PowerExponential(0, 0.3).columns(context())[:, 0],
                               np.exp(-0.3 * T), rtol=1e-14)


# --------------------------------------------------------------------------------------------
# B-splines
# --------------------------------------------------------------------------------------------

KNOTS = (0.0, 15.0, 30.0, 52.5, 88.5)  # last knot = last sample: the right end is included


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_bspline_partition_of_unity_and_non_negative(degree):
    spline = BSpline(KNOTS, degree=degree)
    columns = spline.columns(context())
    assert columns.shape == (60, len(KNOTS) + degree - 1)
    assert np.all(np.isfinite(columns))
    assert np.all(columns >= -1e-15)
    # Partition of unity on the closed knot span (here the whole grid, both ends included).
    np.testing.assert_allclose(columns.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    # Clamped: the first function is 1 at the first knot, the last one at the last knot.
    np.testing.assert_allclose(columns[0, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(columns[-1, -1], 1.0, atol=1e-12)
    assert spline.names()[0] == f"B-spline 0 (deg {degree})"


def test_linear_bspline_is_the_hat_functions():
    """Degree 1 clamped B-splines are the piecewise-linear interpolants of unit vectors."""
    columns = BSpline(KNOTS, degree=1).columns(context())
    for i in range(len(KNOTS)):
        hat = np.interp(T, KNOTS, np.eye(len(KNOTS))[i])
        np.testing.assert_allclose(columns[:, i], hat, rtol=0, atol=1e-13)


def test_bspline_on_two_knots_is_the_bernstein_basis():
    """With no interior knot the clamped basis is B_i = C(n, i) u^i (1 - u)^(n - i)."""
    columns = BSpline((0.0, 88.5), degree=3).columns(context())
    u = T / 88.5
    bernstein = np.column_stack([math.comb(3, i) * u ** i * (1 - u) ** (3 - i) for i in range(4)])
    np.testing.assert_allclose(columns, bernstein, rtol=0, atol=1e-13)


def test_bspline_is_zero_outside_the_knot_span():
    columns = BSpline((20.0, 40.0, 60.0), degree=2).columns(context())
    inside = (T >= 20.0) & (T <= 60.0)
    np.testing.assert_array_equal(columns[~inside], 0.0)
    np.testing.assert_allclose(columns[inside].sum(axis=1), 1.0, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Reference derivatives
# --------------------------------------------------------------------------------------------

FINE_DT = 1e-3
FINE_T = FINE_DT * np.arange(6284)  # one period of sin
FINE = BasisContext(t=FINE_T, dt=FINE_DT, reference=np.sin(FINE_T), variables={})
SIN_DERIVATIVES = [np.sin, np.cos, lambda t: -np.sin(t), lambda t: -np.cos(t)]


@pytest.mark.parametrize("derivative", [1, 2, 3])
def test_reference_derivative_of_sine(derivative):
    """numpy.gradient applied d times to sin(t) on dt = 1e-3.

    Interior (d samples away from the ends), the central difference maps sin to
    sin(dt)/dt times its derivative exactly (the shift is diagonal on sinusoids), so the error
    against the exact derivative is |(sin(dt)/dt)^d - 1| <= d dt^2 / 6 (the O(dt^2) truncation
    error dt^2/6 f''' per application), plus rounding ~ eps / dt^d.
    """
    column = Reference(derivative=derivative).columns(FINE)[:, 0]
    interior = slice(derivative, -derivative)
    exact = SIN_DERIVATIVES[derivative](FINE_T)
    rounding = 8 * np.finfo(float).eps / FINE_DT ** derivative
    np.testing.assert_allclose(column[interior], exact[interior], rtol=0,
                               atol=derivative * FINE_DT ** 2 / 6 + rounding)
    np.testing.assert_allclose(column[interior], (np.sin(FINE_DT) / FINE_DT) ** derivative
                               * exact[interior], rtol=0, atol=rounding + 1e-12)


def test_reference_first_derivative_at_the_ends():
    """edge_order=2 one-sided differences: error dt^2/3 |f'''| at the end samples."""
    # r = sin(t + 1): r'' is not 0 at the ends, where a first-order end difference would be
    # off by dt/2 |r''| ~ 4e-4.
    shifted = BasisContext(t=FINE_T, dt=FINE_DT, reference=np.sin(FINE_T + 1), variables={})
    column = Reference(derivative=1).columns(shifted)[:, 0]
    np.testing.assert_allclose(column, np.cos(FINE_T + 1), rtol=0,
                               atol=FINE_DT ** 2 / 3 + 1e-12)


def test_reference_names():
    assert Reference(derivative=2).names() == ["r'' (reference, derivative 2)"]
    assert Reference(derivative=1).names() == ["r' (reference, derivative 1)"]


# --------------------------------------------------------------------------------------------
# Filter regressor ([SA] 5.4.3 reference-model heuristic)
# --------------------------------------------------------------------------------------------


def test_filter_step_response_is_the_closed_form():
    """1/(s+0.3) driven by a held step from rest, sampled: y(t) = (1 - exp(-0.3 t)) / 0.3."""
    regressor = FilterRegressor((-0.3,), 0)
    column = regressor.columns(context(np.ones(60)))[:, 0]
    np.testing.assert_allclose(column, (1 - np.exp(-0.3 * T)) / 0.3, rtol=1e-9, atol=1e-12)
    assert regressor.names() == ["r filtered by 1/(s+0.3)"]


def _scipy_response(num, den, reference, dt):
    """Independent: scipy's ZOH discretisation and discrete simulation from rest."""
    from scipy.signal import cont2discrete, dlsim, tf2ss

    a, b, c, d, _ = cont2discrete(tf2ss(num, den), dt, method="zoh")
    _, y, _ = dlsim((a, b, c, d, dt), reference, t=dt * np.arange(len(reference)))
    return y[:, 0]


@pytest.mark.parametrize(("poles", "a"), [
    pytest.param((-1.0, -2.0), (0.7, -1.3), id="real"),
    pytest.param((-1 + 2j, -1 - 2j, -0.5), (2.0, 0.4, -0.25), id="complex"),
])
def test_filter_is_linear_in_the_numerator(poles, a):
    """(a0 + a1 s + ...)/prod(s - p) applied to r equals sum_i a_i * column_i."""
    reference = np.sin(0.16 * T) + np.sign(np.sin(0.2 * T))  # Example 5.1 reference
    regressor = FilterRegressor(poles, len(a) - 1)
    columns = regressor.columns(context(reference))
    den = np.real(np.poly(poles))
    expected = _scipy_response(list(a[::-1]), den, reference, DT)
    np.testing.assert_allclose(columns @ np.asarray(a), expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(columns[0], 0.0)  # strictly proper, from rest


def test_filter_names():
    names = FilterRegressor((-0.3, -1.0), 1).names()
    assert names == ["r filtered by 1/((s+0.3)(s+1))", "r filtered by s^1/((s+0.3)(s+1))"]
    assert FilterRegressor((0.0, -1 + 2j, -1 - 2j), 0).names() == [
        "r filtered by 1/(s(s^2+2s+5))"]


def test_filter_integrator_is_allowed():
    """A pole at 0: the held-sample running sum dt * sum_{j<k} r_j."""
    column = FilterRegressor((0,), 0).columns(context())[:, 0]
    expected = DT * np.concatenate([[0.0], np.cumsum(R)[:-1]])
    np.testing.assert_allclose(column, expected, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# scale_by and the basis matrix
# --------------------------------------------------------------------------------------------


def test_scale_by_multiplies_the_columns():
    ctx = context(variables={"mass": 2.5, "length": 0.3})
    plain = [Exponential(0.3), Fourier((0.5,))]
    scaled = [Exponential(0.3, scale_by="mass"), Fourier((0.5,), scale_by="length")]
    psi = basis_matrix(scaled, ctx)
    reference = basis_matrix(plain, ctx)
    np.testing.assert_allclose(psi, reference * np.array([2.5, 0.3, 0.3]), rtol=1e-15)
    assert basis_names(scaled, ctx) == ["mass * exp(-0.3 t)", "length * cos(0.5 t)",
                                        "length * sin(0.5 t)"]


def test_basis_matrix_stacks_in_order():
    regressors = [Constant(), BSpline((0.0, 88.5), degree=1), Reference(derivative=1)]
    psi = basis_matrix(regressors, context())
    assert psi.shape == (60, 4)
    assert len(basis_names(regressors, context())) == 4
    np.testing.assert_allclose(psi[:, 3], np.gradient(R, DT, edge_order=2), rtol=1e-15)


# --------------------------------------------------------------------------------------------
# Conditioning
# --------------------------------------------------------------------------------------------


def test_duplicated_column_is_rank_deficient():
    regressors = [Exponential(0.3), Constant(), PowerExponential(1, 0.6), Exponential(0.3)]
    report = conditioning(basis_matrix(regressors, context()))
    assert report.rank == 3 and report.columns == 4
    assert report.rank_deficient
    assert report.dependent_columns == (3,)
    assert report.condition_number == math.inf


def test_dependent_combination_and_zero_column():
    """A column equal to 2 a - b of earlier ones, and a zero column (index 0)."""
    a, b = np.exp(-0.3 * T), np.cos(0.5 * T)
    psi = np.column_stack([np.zeros(60), a, b, 2 * a - b, T])
    report = conditioning(psi)
    assert report.dependent_columns == (0, 3)
    assert report.rank == np.linalg.matrix_rank(psi) == 3


def test_bspline_with_constant_is_dependent():
    """Partition of unity: a constant after a B-spline basis adds nothing."""
    report = conditioning(basis_matrix([BSpline(KNOTS), Constant()], context()))
    assert report.dependent_columns == (len(KNOTS) + 2,)
    assert report.rank_deficient


def test_conditioning_rejects_bad_shapes():
    with pytest.raises(DimensionError, match="expected an \\(N, p\\) matrix"):
        conditioning(np.ones(5))
    with pytest.raises(ValueError, match="finite"):
        conditioning(np.array([[1.0], [np.nan]]))


# --------------------------------------------------------------------------------------------
# Frozen, normalised arguments
# --------------------------------------------------------------------------------------------


def test_regressors_are_frozen_and_normalised():
    gaussian = Gaussian([1, 2], 3)
    assert gaussian.centres == (1.0, 2.0)
    assert hash(gaussian) == hash(Gaussian((1.0, 2.0), 3.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        gaussian.width = 2.0
    pair = FilterRegressor([-1 + 2j, -1 - 2j], 1).poles
    assert pair == (-1 + 2j, -1 - 2j)
    ctx = context()
    with pytest.raises(ValueError):
        ctx.t[0] = 1.0  # read-only copy


def test_context_accepts_a_column_reference():
    ctx = context(R[:, None])
    assert ctx.reference.shape == (60,)


# --------------------------------------------------------------------------------------------
# Error paths
# --------------------------------------------------------------------------------------------

CONSTRUCTOR_ERRORS = [
    pytest.param(lambda: Gaussian((1.0,), 0.0), "Gaussian.width: expected a positive number",
                 id="zero-width"),
    pytest.param(lambda: Gaussian((), 1.0), "Gaussian.centres: expected a non-empty list",
                 id="no-centres"),
    pytest.param(lambda: Gaussian((1.0, 1.0), 1.0), "expected distinct values",
                 id="repeated-centre"),
    pytest.param(lambda: Polynomial(0), "Polynomial.degree: expected an integer >= 1, got 0",
                 id="poly-degree"),
    pytest.param(lambda: Polynomial(2.0), "Polynomial.degree: expected an integer, got float",
                 id="poly-float-degree"),
    pytest.param(lambda: BSpline((0.0, 1.0), degree=0), "BSpline.degree: expected an integer >= 1",
                 id="spline-degree"),
    pytest.param(lambda: Fourier(()), "Fourier.frequencies: expected a non-empty list",
                 id="no-frequencies"),
    pytest.param(lambda: Fourier((0.0,)), "expected a positive frequency", id="zero-frequency"),
    pytest.param(lambda: Reference(derivative=4),
                 "Reference.derivative: expected an integer from 0 to 3, got 4", id="derivative"),
    pytest.param(lambda: Exponential(float("nan")), "Exponential.rate: expected a finite real",
                 id="nan-rate"),
    pytest.param(lambda: Exponential(True), "expected a finite real number, got bool",
                 id="bool-rate"),
    pytest.param(lambda: FilterRegressor((-1.0,), -1),
                 "numerator_order: expected an integer >= 0, got -1", id="negative-order"),
    pytest.param(lambda: FilterRegressor((0.5, -1.0), 0),
                 r"poles\[0\]: expected a stable pole .* got 0.5", id="unstable-pole"),
    pytest.param(lambda: FilterRegressor((2j, -2j), 0), r"poles\[0\]: expected a stable pole",
                 id="imaginary-axis-pole"),
    pytest.param(lambda: FilterRegressor((-1.0, -2.0), 2), "expected a strictly proper filter",
                 id="improper"),
    pytest.param(lambda: FilterRegressor((-1 + 2j, -1 - 1j), 0),
                 "complex poles must come in conjugate pairs", id="not-conjugate"),
    pytest.param(lambda: FilterRegressor((-1 + 2j,), 0), r"-1\+2j has no partner -1-2j",
                 id="lone-complex"),
    pytest.param(lambda: FilterRegressor((), 0), "expected at least one pole", id="no-poles"),
    pytest.param(lambda: BSpline((0.0, 30.0, 20.0)),
                 "BSpline.knots: expected strictly increasing knots, got 30 followed by 20",
                 id="decreasing-knots"),
    pytest.param(lambda: BSpline((0.0, 10.0, 10.0)), "strictly increasing", id="repeated-knot"),
    pytest.param(lambda: BSpline((5.0,)), "expected at least 2 knots", id="one-knot"),
    pytest.param(lambda: UserExpression("__import__('os')"), "unknown function '__import__'",
                 id="import"),
    pytest.param(lambda: UserExpression("t.real"), "attribute access is not allowed",
                 id="attribute"),
    pytest.param(lambda: UserExpression("t +"), "invalid syntax", id="syntax"),
    pytest.param(lambda: UserExpression(3), "UserExpression.text: expected an expression",
                 id="not-text"),
    pytest.param(lambda: Constant(scale_by="not a name"), "Constant.scale_by: expected the name",
                 id="bad-scale-name"),
]


@pytest.mark.parametrize(("build", "match"), CONSTRUCTOR_ERRORS)
def test_constructor_errors(build, match):
    with pytest.raises(SpecError, match=match) as raised:
        build()
    assert raised.value.path is None  # the spec layer adds the key path


def test_unknown_scale_variable_lists_the_known_ones():
    ctx = context(variables={"mass": 2.0, "length": 1.0})
    regressors = [Constant(), Exponential(0.3, scale_by="mas")]
    for function in (basis_matrix, basis_names):
        with pytest.raises(SpecError, match=r"regressor 1 \(Exponential: exp\(-0.3 t\)\).*"
                                            r"unknown task variable 'mas'; known variables: "
                                            r"length, mass"):
            function(regressors, ctx)
    with pytest.raises(SpecError, match="known variables: none"):
        basis_matrix(regressors, context())


def test_unknown_name_in_expression_is_found_on_the_context():
    regressor = UserExpression("mas * t")  # valid until the variables are known
    with pytest.raises(SpecError, match="UserExpression: .*unknown name 'mas'; did you mean "
                                        "'mass'"):
        regressor.columns(context(variables={"mass": 1.0}))


def test_expression_variable_clash():
    with pytest.raises(SpecError, match="task variable 'exp' clashes"):
        UserExpression("t").columns(context(variables={"exp": 1.0}))


def test_non_finite_column_names_the_regressor():
    with pytest.raises(SpecError, match=r"regressor 1 \(Exponential: exp\(100 t\)\).*not "
                                        r"finite at t = "):
        basis_matrix([Constant(), Exponential(-100.0)], context())
    with pytest.raises(SpecError, match="UserExpression: .*non-finite"):
        basis_matrix([UserExpression("log(t - 1)")], context())


def test_empty_basis_and_wrong_entries():
    with pytest.raises(SpecError, match="at least one regressor"):
        basis_matrix([], context())
    with pytest.raises(SpecError, match="basis entry 0: expected a regressor"):
        basis_matrix(["exp(-0.3 t)"], context())


def test_polynomial_needs_a_positive_horizon():
    ctx = BasisContext(t=[-3.0, -1.5, 0.0], dt=1.5, reference=[0.0, 0.0, 0.0], variables={})
    with pytest.raises(SpecError, match="T = t\\[-1\\], which must be positive"):
        Polynomial(1).columns(ctx)


def test_reference_derivative_needs_three_samples():
    ctx = BasisContext(t=[0.0, 1.0], dt=1.0, reference=[0.0, 1.0], variables={})
    with pytest.raises(SpecError, match="at least 3 samples"):
        Reference(derivative=1).columns(ctx)


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    pytest.param({"dt": 1.0}, SpecError, "expected times spaced by dt = 1 s", id="spacing"),
    pytest.param({"dt": -1.5}, SpecError, "BasisContext.dt: expected a positive", id="dt"),
    pytest.param({"reference": R[:-1]}, DimensionError, r"expected shape \(60,\)",
                 id="reference-shape"),
    pytest.param({"variables": {"mass": "heavy"}}, SpecError,
                 "BasisContext.variables.mass: expected a finite real", id="variable-value"),
])
def test_context_errors(kwargs, error, match):
    arguments = {"t": T, "dt": DT, "reference": R, "variables": {}} | kwargs
    with pytest.raises(error, match=match):
        BasisContext(**arguments)
