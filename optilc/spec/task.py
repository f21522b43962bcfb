"""Spec sections of the task: reference signals over samples, or a robot motion.

The ``task`` section with its repetitive disturbances and measured task variables, and the
robot motion (minimum-jerk moves between waypoints), told apart by the ``waypoints`` key.
"""

from __future__ import annotations

import keyword
from typing import Annotated, Any, Literal, Union

from pydantic import BeforeValidator, Discriminator, Field, Tag
from pydantic_core import PydanticCustomError

from optilc.spec import expressions as expr
from optilc.spec.fields import BoundValue, Matrix, Signals, SpecModel, _integer, _number, _number_list

__all__ = ["DisturbanceSpec", "RobotTaskSpec", "TaskSpec"]


# ---------------------------------------------------------------------------------------------
# Task
# ---------------------------------------------------------------------------------------------

class DisturbanceSpec(SpecModel):
    """Repetitive disturbances (the same in every trial)."""

    output: Signals | None = None
    input: Signals | None = None


def _variables(value: Any) -> dict[str, float]:
    if not isinstance(value, dict):
        raise PydanticCustomError("variables", "expected a mapping of variable names to numbers, such as  mass: 1.0")
    out = {}
    for name, number in value.items():
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name) or name in ("t", "k") \
                or name in expr.FUNCTIONS or name in expr.CONSTANTS:
            raise PydanticCustomError("variables", "expected a variable name (letters, digits, _; not t, k, a "
                                      "Python keyword or a function or constant name), got {name}",
                                      {"name": repr(name)})
        out[name] = _number(number)
    return out


Variables = Annotated[dict[str, float], BeforeValidator(_variables)]


class TaskSpec(SpecModel):
    samples: Annotated[int, Field(ge=2), BeforeValidator(_integer)]
    reference: Signals
    disturbance: DisturbanceSpec = DisturbanceSpec()
    #: Measured task variables (a payload mass, ...): usable in plant coefficients, user
    #: regressors and ``scale_by`` of parameterised feed-forward.
    variables: Variables = {}


def _substeps(value: Any) -> int | str:
    """``auto`` or an integer (its range is checked by the field)."""
    if value == "auto":
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise PydanticCustomError("substeps", "expected an integer number of RK4 sub-steps 1-1000, or auto")
    if not 1 <= value <= 1000:
        raise PydanticCustomError("substeps", "expected a number >= 1 and <= 1000 (RK4 sub-steps), or auto")
    return value


class RobotTaskSpec(SpecModel):
    """A robot motion: minimum-jerk moves between waypoints (rad) with dwell times (s)."""

    dt: Annotated[float, Field(gt=0), BeforeValidator(_number)] = 0.001
    waypoints: Matrix
    move_times: Annotated[tuple[float, ...], BeforeValidator(_number_list)]
    dwell_times: BoundValue = 0.0
    #: Integration of the arm: RK4 steps per sample (checked by step halving), or ``auto``: the
    #: smallest of 1, 2, 4, ... that passes the step-halving check on trial 0 (chosen when built).
    substeps: Annotated[Union[int, Literal["auto"]], BeforeValidator(_substeps)] = "auto"
    integrator: Literal["rk4"] = "rk4"


def _task_kind(value: Any) -> str:
    return "robot_task" if isinstance(value, dict) and "waypoints" in value else "signal_task"


#: A task: reference signals over samples, or a robot motion (given by its waypoints).
AnyTask = Annotated[Union[Annotated[TaskSpec, Tag("signal_task")], Annotated[RobotTaskSpec, Tag("robot_task")]],
                    Discriminator(_task_kind)]
