"""The design loop as plain data: the state-space matrices a law artifact stores and rebuilds.

A linear law is initialised on the *design loop* (its lifted model, the feedback's Markov
parameters, the closed loop of a constrained QP). A law artifact stores that loop as the
discrete state-space matrices of the plant model and the feedback controller, the structure,
the resolved pre-filter and the actuator limits; :func:`decode_loop` rebuilds a
:class:`~optilc.simulation.loop.TwoDofLoop` of the same matrices, so ``law.init`` on it gives the
workspace the design's simulation used.

A non-linear (ODE) plant is stored as its linearisation at the initial state, the model every
linear law of optilc is designed and initialised on (:attr:`optilc.models.OdePlant.system`); a
robot arm with a PD feedback on measured rates has no such model and is refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from optilc.errors import SpecError

__all__ = ["decode_loop", "encode_loop"]


def encode_loop(loop) -> tuple[dict, dict[str, np.ndarray]]:
    """``(tree, arrays)`` of a design loop: plant and feedback matrices, structure, pre-filter, actuator.

    Raises
    ------
    SpecError
        The loop has no linear model (a robot arm with PD feedback on the measured rates).
    """
    if loop.uses_error_rate or not hasattr(loop.plant, "system"):
        raise SpecError("this loop has no linear design model (a PD feedback on measured rates, or a plant "
                        "without a linearisation), so a law artifact cannot store it")
    arrays: dict[str, np.ndarray] = {}
    tree = {"plant": _encode_system(loop.plant.system, "plant", arrays),
            "plant_description": _description(loop.plant),
            "feedback": None if loop.feedback is None else _encode_system(loop.feedback.system, "feedback", arrays),
            "feedback_description": None if loop.feedback is None else getattr(loop.feedback, "description", ""),
            "structure": loop.structure,
            "prefilter": None if loop.prefilter is None else _plain_fields(loop.prefilter),
            "actuator": None if loop.actuator is None else {
                name: None if getattr(loop.actuator, name) is None else np.asarray(
                    getattr(loop.actuator, name), dtype=float).tolist() for name in ("lower", "upper", "rate")}}
    return tree, arrays


def _description(plant) -> str:
    """How the design report described the plant (a non-linear one: stored as its linearisation)."""
    text = getattr(plant, "description", "") or getattr(plant, "name", type(plant).__name__)
    if type(plant).__name__ == "LinearPlant":
        return text
    return f"the linearisation at the initial state of: {text}"


def _encode_system(system, name: str, arrays: dict) -> dict:
    import control

    state_space = control.ss(system)
    for matrix in "ABCD":
        arrays[f"model.{name}.{matrix}"] = np.array(getattr(state_space, matrix), dtype=float)
    return {matrix: {"array": f"model.{name}.{matrix}"} for matrix in "ABCD"} | {"dt": float(state_space.dt)}


def _plain_fields(value) -> dict:
    fields = {}
    for field in dataclasses.fields(value):
        item = getattr(value, field.name)
        fields[field.name] = [float(x) for x in item] if isinstance(item, tuple) else item
    return fields


def decode_loop(tree: dict, arrays) -> object:
    """The :class:`~optilc.simulation.loop.TwoDofLoop` that :func:`encode_loop` stored.

    Raises
    ------
    SpecError
        A matrix is missing or of the wrong shape, or the loop's own checks refuse it.
    """
    from optilc.models.linear import LinearPlant
    from optilc.models.prefilter import DiscretePrefilter
    from optilc.simulation.actuator import Actuator
    from optilc.simulation.loop import TwoDofLoop

    try:
        plant = LinearPlant(system=_decode_system(tree["plant"], arrays, "plant"), name="plant",
                            description=str(tree.get("plant_description", "")))
        feedback = None if tree["feedback"] is None else LinearPlant(
            system=_decode_system(tree["feedback"], arrays, "feedback"), name="feedback",
            description=str(tree.get("feedback_description") or ""))
        prefilter = None
        if tree["prefilter"] is not None:
            fields = {key: tuple(value) if isinstance(value, list) else value for key, value in tree["prefilter"].items()}
            prefilter = DiscretePrefilter(**fields)
        actuator = None if tree["actuator"] is None else Actuator(
            **{key: None if value is None else np.asarray(value, dtype=float) for key, value in tree["actuator"].items()})
        return TwoDofLoop(plant=plant, feedback=feedback, structure=tree["structure"], actuator=actuator,
                          prefilter=prefilter)
    except (KeyError, TypeError) as error:
        raise SpecError(f"law.json: design_model: not a stored design loop ({error})") from None


def _decode_system(tree: dict, arrays, name: str):
    import control

    matrices = []
    for matrix in "ABCD":
        key = tree[matrix]["array"]
        if key not in arrays:
            raise SpecError(f"law.json: design_model.{name}.{matrix}: law.npz does not hold {key}")
        matrices.append(np.atleast_2d(np.asarray(arrays[key], dtype=float)))
    A, B, C, D = matrices
    if A.size == 0:  # a static gain: python-control wants explicit empty shapes
        A, B, C = np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0))
    return control.ss(A, B, C, D, float(tree["dt"]))
