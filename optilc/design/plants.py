"""A plant or controller section of a spec turned into a plant object.

:func:`build` looks the section's ``kind`` up in :data:`optilc.models.PLANT_KINDS` and calls that
class's ``from_spec``; the arm of a robot design (``planar_manipulator``) is built with its motion
by :mod:`optilc.design.robot`. A ``markov`` plant whose parameters are in a CSV file is read here,
through :class:`~optilc.design.input_files.InputFiles` like every file a spec names
(:func:`read_markov_csv`).
"""

from __future__ import annotations

import re

import numpy as np

from optilc.design.input_files import InputFiles, csv_rows, is_number, numeric_table, token
from optilc.errors import SpecError
from optilc.models.linear import LinearPlant, from_markov
from optilc.models.ode import OdePlant
from optilc.spec.sizes import MAX_MARKOV

__all__ = ["build", "markov_column_names", "read_markov_csv"]


def build(model, *, dt: float, path: str, default_domain: str,
          variables: dict[str, float] | None = None, files: InputFiles | None = None) -> LinearPlant | OdePlant:
    """Build a plant or controller from its spec section.

    Parameters
    ----------
    model : TransferFunctionModel, StateSpaceModel, MarkovModel, OdeModel or PidFeedbackSpec
        Validated spec section (``optilc.spec``); a ``pid`` controller is continuous and discretised
        at ``dt`` (:mod:`optilc.models.pid`).
    dt : float
        Sample time of the loop in seconds.
    path : str
        Key path of the section, for error messages (``"plant"``, ``"feedback"``, ...).
    default_domain : {"continuous", "discrete"}
        Domain when the section does not say (plants: continuous, controllers: discrete).
    variables : dict of str to float, optional
        Task variables that transfer-function coefficients and state-space entries given as text may use.
    files : InputFiles, optional
        Where the section's files come from (a ``markov`` plant's CSV); required for those.

    Returns
    -------
    LinearPlant or OdePlant
    """
    from optilc.models import PLANT_KINDS

    if model.kind not in (*PLANT_KINDS, "pid") or model.kind == "planar_manipulator":
        raise SpecError(f"expected kind {', '.join(kind for kind in PLANT_KINDS if kind != 'planar_manipulator')}, "
                        f"got {model.kind!r}", path=f"{path}.kind")
    # CasADi function names: letters, digits and single underscores.
    name = re.sub(r"[^A-Za-z0-9]+", "_", path).strip("_")
    try:
        if model.kind == "pid":
            from optilc.models.pid import from_pid_spec

            return from_pid_spec(model, dt=dt, name=name, path=path)
        if model.kind == "markov" and isinstance(model.markov, str):
            return _markov_from_file(model, dt=dt, name=name, path=path, files=files)
        continuous = getattr(model, "domain", None) or default_domain
        return PLANT_KINDS[model.kind].from_spec(model, dt=dt, continuous=continuous == "continuous", name=name,
                                                 path=path, variables=variables or {})
    except SpecError as error:
        if error.path:
            raise
        raise SpecError(error.message, path=path) from None
    except ValueError as error:  # DimensionError and python-control's own checks
        message = str(error)
        raise (SpecError(message) if message.startswith(path) else SpecError(message, path=path)) from None


def _markov_from_file(model, *, dt: float, name: str, path: str, files: InputFiles | None) -> LinearPlant:
    if files is None:
        raise SpecError(f"the Markov parameters are in the file {model.markov!r}, and no spec folder was given to "
                        "read it from (optilc.design.plants.build(..., files=InputFiles.of(spec)))",
                        path=f"{path}.markov")
    real, text = files.read_text(model.markov, path=f"{path}.markov")
    markov = read_markov_csv(text, outputs=model.outputs, inputs=model.inputs, name=real.name, path=f"{path}.markov")
    return from_markov(markov, dt=dt, name=name, path=path, source=real.name)


def markov_column_names(outputs: int, inputs: int) -> list[str]:
    """Header of a Markov CSV: ``h`` (SISO), ``h11, h12, h21, ...`` (row-major), ``h1_1, ...`` past 9 channels."""
    if (outputs, inputs) == (1, 1):
        return ["h"]
    separator = "" if max(outputs, inputs) <= 9 else "_"
    return [f"h{i + 1}{separator}{j + 1}" for i in range(outputs) for j in range(inputs)]


def read_markov_csv(text: str, *, outputs: int, inputs: int, name: str, path: str) -> np.ndarray:
    """(K, outputs, inputs) Markov parameters of a CSV text: one row per lag ``k`` (h_0 first).

    A SISO file is one column, with or without the header ``h`` (or ``h11``); a MIMO file has
    ``outputs * inputs`` columns ``h_k[i, j]`` in row-major order under the header
    :func:`markov_column_names` (``h11, h12, h21, h22``), which must be there: it is what tells a
    transposed file apart. ``#`` comments and blank lines are skipped.

    Raises
    ------
    SpecError
        At ``path``: a header other than the expected one, a missing MIMO header, a row with
        another number of columns, a cell that is not a finite number (by line and column, at
        most a short token of it), no rows, or more than :data:`~optilc.spec.sizes.MAX_MARKOV`.
    """
    width = outputs * inputs
    expected = markov_column_names(outputs, inputs)
    rows = csv_rows(text, skip=0, name=name, path=path)
    if not rows:
        raise SpecError(f"expected one row per Markov parameter h_0, h_1, ... in {name}, got none", path=path)
    first_line, first = rows[0]
    skip = 0
    if not all(is_number(cell) for cell in first):
        names = [cell.strip() for cell in first]
        accepted = [expected, ["h11"]] if width == 1 else [expected]
        if names not in accepted:
            shown = ", ".join(token(cell) for cell in first[: width + 1]) + (", ..." if len(first) > width + 1 else "")
            raise SpecError(f"expected the header {', '.join(expected)} in {name} (outputs x inputs = {outputs} x "
                            f"{inputs}, row-major), got {shown} in line {first_line}", path=path)
        skip = first_line
    elif width > 1:
        raise SpecError(f"expected the header {', '.join(expected)} in line {first_line} of {name} (a MIMO model's "
                        "columns h_k[i, j] in row-major order: the header tells a transposed file apart), got a row "
                        "of numbers", path=path)
    table = numeric_table(text, skip=skip, name=name, path=path)
    if table.shape[0] == 0:
        raise SpecError(f"expected one row per Markov parameter h_0, h_1, ... in {name} after its header, got none",
                        path=path)
    if table.shape[1] != width:
        hint = "" if width > 1 else "; give plant.outputs and plant.inputs for a MIMO model"
        raise SpecError(f"expected {width} column(s) in {name} (outputs x inputs = {outputs} x {inputs}), got "
                        f"{table.shape[1]}{hint}", path=path)
    if table.shape[0] > MAX_MARKOV:
        raise SpecError(f"expected at most {MAX_MARKOV} Markov parameters (rows) in {name} (docs/spec.md, 'Size "
                        f"limits'), got {table.shape[0]}", path=path)
    bad = ~np.isfinite(table)
    if bad.any():
        row, column = (int(index[0]) for index in np.nonzero(bad))
        raise SpecError(f"expected finite numbers in {name}: h_{row} (row {row + 1} after the header), column "
                        f"{expected[column] if width > 1 else 'h'} is {float(table[row, column])!r}", path=path)
    return table.reshape(-1, outputs, inputs)

