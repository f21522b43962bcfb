"""The basis matrix Psi stacked from regressors (:func:`basis_matrix`), the names of its
columns (:func:`basis_names`) and its conditioning (:func:`conditioning`: rank, condition number,
dependent columns)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from optilc.errors import DimensionError, SpecError
from optilc.models.basis.context import BasisContext, Regressor, _g

# --------------------------------------------------------------------------------------------
# Basis matrix
# --------------------------------------------------------------------------------------------


def _describe(index: int, regressor: Regressor) -> str:
    names = regressor.names()
    shown = names[0] if len(names) == 1 else f"{names[0]}, ... ({len(names)} columns)"
    return f"regressor {index} ({type(regressor).__name__}: {shown})"


def _check_regressors(regressors: Sequence[Regressor]) -> list[Regressor]:
    regressors = list(regressors)
    if not regressors:
        raise SpecError("expected at least one regressor in the basis, got none")
    for i, regressor in enumerate(regressors):
        if not isinstance(regressor, Regressor):
            raise SpecError(f"basis entry {i}: expected a regressor of optilc.models.basis, got "
                            f"{type(regressor).__name__} {regressor!r}")
    return regressors


def _scale(index: int, regressor: Regressor, context: BasisContext) -> float:
    """Value of the regressor's ``scale_by`` variable (1 when unset)."""
    if regressor.scale_by is None:
        return 1.0
    if regressor.scale_by not in context.variables:
        known = ", ".join(sorted(context.variables)) or "none (the task defines no variables)"
        raise SpecError(f"{_describe(index, regressor)}: scale_by names the unknown task "
                        f"variable {regressor.scale_by!r}; known variables: {known}")
    return float(context.variables[regressor.scale_by])


def basis_matrix(regressors: Sequence[Regressor], context: BasisContext) -> np.ndarray:
    """Stack the regressors' columns into the basis matrix Psi.

    ``Psi = [s_1 C_1, s_2 C_2, ...]`` with ``C_i = regressors[i].columns(context)`` and
    ``s_i`` the value of the task variable ``regressors[i].scale_by`` (1 when None).

    Parameters
    ----------
    regressors : list of Regressor
        Non-empty; their columns appear in this order.
    context : BasisContext
        Grid, sample time, reference and task variables.

    Returns
    -------
    Psi : (N, p) ndarray
        p the total number of columns (``len(basis_names(regressors, context))``).

    Raises
    ------
    SpecError
        If the list is empty or holds something that is not a regressor, a ``scale_by`` names
        an unknown variable (the message lists the known ones), or a column is not finite
        (the message names the regressor).
    """
    regressors = _check_regressors(regressors)
    blocks = []
    for i, regressor in enumerate(regressors):
        scale = _scale(i, regressor, context)
        # Overflow (a fast growing exponential) is reported below with the regressor's name.
        with np.errstate(over="ignore", invalid="ignore"):
            block = np.asarray(regressor.columns(context), dtype=float)
        width = len(regressor.names())
        if block.shape != (context.samples, width):
            raise DimensionError(f"{_describe(i, regressor)}: expected columns of shape "
                                 f"({context.samples}, {width}), got {block.shape}")
        with np.errstate(over="ignore", invalid="ignore"):
            block = scale * block
        if not np.all(np.isfinite(block)):
            row, column = np.argwhere(~np.isfinite(block))[0]
            raise SpecError(f"{_describe(i, regressor)}: column "
                            f"{regressor.names()[column]!r} is not finite at t = "
                            f"{_g(context.t[row])} s (value {block[row, column]}); check its "
                            f"parameters against the time grid")
        blocks.append(block)
    return np.hstack(blocks)


def basis_names(regressors: Sequence[Regressor], context: BasisContext) -> list[str]:
    """One name per column of :func:`basis_matrix`, in the same order.

    A scaled regressor's names are prefixed by the variable: ``"mass * exp(-0.3 t)"``.

    Raises
    ------
    SpecError
        As :func:`basis_matrix` for an empty list or an unknown ``scale_by`` variable.
    """
    regressors = _check_regressors(regressors)
    names = []
    for i, regressor in enumerate(regressors):
        _scale(i, regressor, context)
        prefix = "" if regressor.scale_by is None else f"{regressor.scale_by} * "
        names.extend(prefix + name for name in regressor.names())
    return names


# --------------------------------------------------------------------------------------------
# Conditioning
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BasisConditioning:
    """How well a basis matrix Psi determines theta in the least-squares fit.

    Attributes
    ----------
    rank : int
        ``numpy.linalg.matrix_rank(Psi)``: singular values above ``tolerance``.
    columns : int
        p, the number of columns.
    condition_number : float
        ``sigma_max / sigma_min`` (2-norm) when Psi has full column rank, else inf. The
        least-squares theta loses about log10 of it in digits.
    singular_values : (min(N, p),) ndarray
        Singular values of Psi, descending.
    rank_deficient : bool
        ``rank < columns``: theta is not unique (some direction of theta changes nothing).
    dependent_columns : tuple of int
        Indices j of columns that are (to ``tolerance``) linear combinations of the columns
        before them that are not themselves dependent; a zero column is always one. Found by
        incremental rank checks (see :func:`conditioning`), so the *later* of two duplicates
        is reported.
    tolerance : float
        ``sigma_max * max(N, p) * eps``, numpy's default rank tolerance, used for both
        ``rank`` and ``dependent_columns``.
    """

    rank: int
    columns: int
    condition_number: float
    singular_values: np.ndarray
    rank_deficient: bool
    dependent_columns: tuple[int, ...]
    tolerance: float


def conditioning(Psi: np.ndarray) -> BasisConditioning:
    """Rank, condition number and dependent columns of a basis matrix.

    Parameters
    ----------
    Psi : (N, p) array_like
        Basis matrix, p >= 1.

    Returns
    -------
    BasisConditioning

    Raises
    ------
    DimensionError
        If Psi is not two-dimensional with at least one column.
    ValueError
        If Psi holds a non-finite value.

    Notes
    -----
    ``dependent_columns`` comes from incremental rank checks in column order: with
    ``Psi = Q R`` (reduced QR, Q with orthonormal columns, so any column subset of R has the
    singular values of the same subset of Psi), column j is dependent when appending it to
    the independent columns found so far leaves the rank (singular values above
    ``tolerance``) unchanged. In column order, unlike a pivoted QR, the reported columns are
    the ones that add nothing to those before them. The default tolerance is strict (about
    eps relative): an exact duplicate or combination is found, a merely nearly collinear
    column shows as a large ``condition_number`` instead.
    """
    matrix = np.asarray(Psi, dtype=float)
    if matrix.ndim != 2 or matrix.shape[1] == 0:
        raise DimensionError(f"Psi: expected an (N, p) matrix with p >= 1, got shape "
                             f"{matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError("Psi: expected finite values, got a non-finite one")
    rows, columns = matrix.shape
    singular = np.linalg.svd(matrix, compute_uv=False)
    tolerance = float(singular.max(initial=0.0) * max(rows, columns) * np.finfo(float).eps)
    rank = int(np.linalg.matrix_rank(matrix))
    full = rank == columns
    condition = float(singular[0] / singular[-1]) if full else math.inf

    triangular = np.linalg.qr(matrix, mode="r")
    independent: list[int] = []
    dependent: list[int] = []
    for j in range(columns):
        trial = triangular[:, independent + [j]]
        if _rank(trial, tolerance) > len(independent):
            independent.append(j)
        else:
            dependent.append(j)
    return BasisConditioning(rank=rank, columns=columns, condition_number=condition,
                             singular_values=singular, rank_deficient=not full,
                             dependent_columns=tuple(dependent), tolerance=tolerance)


def _rank(matrix: np.ndarray, tolerance: float) -> int:
    if matrix.size == 0:
        return 0
    return int(np.sum(np.linalg.svd(matrix, compute_uv=False) > tolerance))
