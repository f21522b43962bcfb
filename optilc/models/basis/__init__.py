"""Regressors for a parameterised feed-forward ``u_ff = Psi theta`` ([SA] 5.4.3).

A parameterised feed-forward restricts the learned input to the span of a few columns,

    u_ff(t_j) = sum_i theta_i psi_i(t_j),        Psi : (N, p),  Psi[j, i] = psi_i(t_j),

and each trial refits theta by least squares to the unconstrained target
``u_des = u_k + A e_k`` (ILC-NOTES section 3, last item). Few columns smooth the learned
action and generalise to other tasks: columns built from the reference scale with it, and a
column multiplied by a task variable (``scale_by``, e.g. a payload mass) schedules the
feed-forward on that variable.

Each regressor is a frozen dataclass that validates its arguments when it is built (raising
:class:`~optilc.errors.SpecError` without a key path; the spec layer adds it) and contributes
``m`` columns on a :class:`BasisContext` (time grid, sample time, reference, task variables):

=====================  ===================================================  ==================
regressor              columns                                              m
=====================  ===================================================  ==================
:class:`Constant`      1                                                    1
:class:`Polynomial`    (t/T)^1 ... (t/T)^n, T = t[-1] (and 1)               n (+1)
:class:`Exponential`   exp(-a t)                                            1
:class:`PowerExponential`  t^n exp(-a t)                                    1
:class:`Gaussian`      exp(-(t - c)^2 / (2 w^2)) per centre c               len(centres)
:class:`BSpline`       clamped B-spline basis on the knots                  len(knots)+deg-1
:class:`Fourier`       cos(w t), sin(w t) per frequency w                   2 len(freqs)
:class:`Reference`     r, r', r'' or r''' by central differences            1
:class:`UserExpression`  a safe expression of t, k and the task variables   1
:class:`FilterRegressor`  s^i / prod(s - p) applied to r, i = 0..m          m + 1
:class:`Columns`       given columns (a law artifact's stored Psi)          as given
=====================  ===================================================  ==================

:func:`basis_matrix` stacks the columns into Psi, :func:`basis_names` names them, and
:func:`conditioning` tells whether the least-squares fit is well posed (rank, condition
number, which columns depend on earlier ones).

Example 5.2 of [SA] uses ``[Exponential(0.3), Constant(), PowerExponential(1, 0.6)]`` on
``t = 1.5 k``, ``k = 0 ... 59`` (ILC-NOTES section 8).
"""

from optilc.models.basis.context import BasisContext, Regressor
from optilc.models.basis.filters import MAX_REFERENCE_DERIVATIVE as MAX_REFERENCE_DERIVATIVE
from optilc.models.basis.filters import FilterRegressor, Reference
from optilc.models.basis.matrix import BasisConditioning, basis_matrix, basis_names, conditioning
from optilc.models.basis.regressors import (
    BSpline,
    Columns,
    Constant,
    Exponential,
    Fourier,
    Gaussian,
    Polynomial,
    PowerExponential,
    UserExpression,
)

__all__ = [
    "BSpline",
    "BasisConditioning",
    "BasisContext",
    "Columns",
    "Constant",
    "Exponential",
    "FilterRegressor",
    "Fourier",
    "Gaussian",
    "Polynomial",
    "PowerExponential",
    "Reference",
    "Regressor",
    "UserExpression",
    "basis_matrix",
    "basis_names",
    "conditioning",
]
