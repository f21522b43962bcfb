"""A learning law as plain data: a JSON tree of its constructor fields, plus named arrays.

A law of :mod:`optilc.laws` is a frozen dataclass; its constructor fields are numbers, None,
strings, arrays, tuples and other frozen dataclasses (a Q-filter, the bounds of a fit, the target
law of a parameterised feed-forward). :func:`encode_law` writes that tree as JSON-ready data
whose arrays are replaced by ``{"array": key}`` references into a dict of arrays (stored in
``law.npz``); :func:`decode_law` rebuilds the *same classes* from it, so a loaded law computes
its update with the code the simulation ran (one implementation, issue 12).

Only the classes of :data:`CLASSES` are ever built: a ``law.json`` cannot name anything else,
and nothing read from it reaches ``eval`` or an import by name.

A parameterised law's basis is stored as the matrix Psi with its column names and rebuilt with
:class:`optilc.models.basis.Columns`, so the loaded law fits to exactly the design's Psi.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from optilc.errors import SpecError

__all__ = ["CLASSES", "decode_law", "encode_law"]


def _classes() -> dict[str, type]:
    from optilc.laws import (
        ConstrainedNormOptimal,
        FirLaw,
        Gradient,
        LiftedMatrix,
        ModelInverse,
        NewtonIlc,
        NormOptimal,
        Parameterised,
        PreviousFeedback,
        PType,
        QFilter,
        QTransfer,
        ZeroPhaseLowPass,
    )
    from optilc.laws.fit_bounds import FitBounds

    return {cls.__name__: cls for cls in (ConstrainedNormOptimal, FirLaw, Gradient, LiftedMatrix, ModelInverse, NewtonIlc,
                                          NormOptimal, Parameterised, PreviousFeedback, PType, QFilter, QTransfer,
                                          ZeroPhaseLowPass, FitBounds)}


#: The names of the classes a law artifact may hold (built on first use).
CLASSES = ("ConstrainedNormOptimal", "FirLaw", "FitBounds", "Gradient", "LiftedMatrix", "ModelInverse", "NewtonIlc",
           "NormOptimal", "Parameterised", "PreviousFeedback", "PType", "QFilter", "QTransfer", "ZeroPhaseLowPass")


class _Arrays:
    """The arrays of an encoding, named ``law.<field path>`` in the order they are met."""

    def __init__(self):
        self.arrays: dict[str, np.ndarray] = {}

    def add(self, path: str, value: np.ndarray) -> dict:
        key = "law." + path
        self.arrays[key] = np.array(value)
        return {"array": key}


def encode_law(law) -> tuple[dict, dict[str, np.ndarray]]:
    """``(tree, arrays)`` of a law: its class and constructor fields, arrays apart.

    Parameters
    ----------
    law : LearningLaw
        A law of :mod:`optilc.laws` built from a spec or by synthesis.

    Returns
    -------
    tree : dict
        JSON-ready: ``{"class": "PType", "fields": {"eta": 9.2, "delay": null}}``; arrays appear
        as ``{"array": "law.eta"}``, non-finite floats as ``{"float": "inf"}``, tuples as
        ``{"tuple": [...]}``.
    arrays : dict of str to ndarray
        The arrays the tree refers to.

    Raises
    ------
    SpecError
        The law (or a part of it) is not a class a law artifact may hold, e.g. a robot law with
        in-trial dynamics (its model is the arm itself, not plain data).
    """
    arrays = _Arrays()
    return _encode(law, "", arrays), arrays.arrays


def _encode(value, path: str, arrays: _Arrays):
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else {"float": repr(value)}
    if isinstance(value, np.ndarray):
        return arrays.add(path or "value", value)
    if isinstance(value, tuple):
        return {"tuple": [_encode(item, f"{path}.{i}", arrays) for i, item in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(item, f"{path}.{i}", arrays) for i, item in enumerate(value)]
    name = type(value).__name__
    if name == "Parameterised" and name in _classes() and isinstance(value, _classes()[name]):
        return _encode_parameterised(value, path, arrays)
    if not dataclasses.is_dataclass(value) or _classes().get(name) is not type(value):
        raise SpecError(f"a law artifact holds plain data and the laws {', '.join(CLASSES)}; "
                        f"{path or 'the law'} is a {name}, which it cannot store")
    fields = {field.name: _encode(getattr(value, field.name), f"{path}.{field.name}".lstrip("."), arrays)
              for field in dataclasses.fields(value) if field.init}
    return {"class": name, "fields": fields}


def _encode_parameterised(law, path: str, arrays: _Arrays) -> dict:
    """The basis as its matrix Psi and column names (not the spec's regressors)."""
    prefix = f"{path}." if path else ""
    return {"class": "Parameterised", "fields": {
        "target": _encode(law.target, prefix + "target", arrays),
        "basis": arrays.add(prefix + "Psi", law.Psi),
        "basis_names": list(law.names),
        "reference": arrays.add(prefix + "basis_reference", law.context.reference),
        "dt": float(law.context.dt),
        "bounds": _encode(law.bounds, prefix + "bounds", arrays),
        "regularisation": float(law.regularisation)}}


def decode_law(tree, arrays) -> object:
    """The law :func:`encode_law` encoded (the same classes, built by their constructors).

    Parameters
    ----------
    tree : dict
        From ``law.json``.
    arrays : mapping of str to ndarray
        From ``law.npz``.

    Raises
    ------
    SpecError
        The tree names a class outside :data:`CLASSES`, refers to a missing array, or a
        constructor refuses a field (the message gives the field path).
    """
    return _decode(tree, arrays, "law")


def _decode(value, arrays, path: str):
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, list):
        return [_decode(item, arrays, f"{path}[{i}]") for i, item in enumerate(value)]
    if not isinstance(value, dict):
        raise SpecError(f"law.json: {path}: expected a number, a string, a list or an object, got "
                        f"{type(value).__name__}")
    if set(value) == {"array"}:
        key = value["array"]
        if not isinstance(key, str) or key not in arrays:
            raise SpecError(f"law.json: {path}: refers to an array that law.npz does not hold")
        return np.array(arrays[key])
    if set(value) == {"float"}:
        if value["float"] not in ("inf", "-inf", "nan"):
            raise SpecError(f"law.json: {path}: expected 'inf', '-inf' or 'nan'")
        return float(value["float"])
    if set(value) == {"tuple"} and isinstance(value["tuple"], list):
        return tuple(_decode(item, arrays, f"{path}[{i}]") for i, item in enumerate(value["tuple"]))
    if set(value) == {"class", "fields"} and isinstance(value["fields"], dict):
        return _decode_class(value["class"], value["fields"], arrays, path)
    raise SpecError(f"law.json: {path}: an object that is not an array, float, tuple or law class")


def _decode_class(name, fields: dict, arrays, path: str):
    classes = _classes()
    if name not in classes:
        raise SpecError(f"law.json: {path}: expected one of the classes {', '.join(CLASSES)}, got {str(name)[:40]!r}")
    if name == "Parameterised":
        return _decode_parameterised(fields, arrays, path)
    values = {key: _decode(item, arrays, f"{path}.{key}") for key, item in fields.items()}
    try:
        return classes[name](**values)
    except TypeError as error:
        raise SpecError(f"law.json: {path}: the fields do not fit {name} ({error})") from None


def _decode_parameterised(fields: dict, arrays, path: str):
    from optilc.laws import Parameterised
    from optilc.models.basis import BasisContext, Columns

    expected = {"target", "basis", "basis_names", "reference", "dt", "bounds", "regularisation"}
    if set(fields) != expected:
        raise SpecError(f"law.json: {path}: expected the fields {', '.join(sorted(expected))}")
    Psi = _decode(fields["basis"], arrays, f"{path}.basis")
    reference = _decode(fields["reference"], arrays, f"{path}.reference")
    samples = np.asarray(Psi).shape[0]
    context = BasisContext(t=float(fields["dt"]) * np.arange(samples), dt=float(fields["dt"]), reference=reference)
    return Parameterised(target=_decode(fields["target"], arrays, f"{path}.target"),
                         regressors=(Columns(Psi, tuple(fields["basis_names"])),), context=context,
                         bounds=_decode(fields["bounds"], arrays, f"{path}.bounds"),
                         regularisation=float(fields["regularisation"]))
