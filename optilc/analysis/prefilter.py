"""Conditioning of the lifted model in the pre-filter structure against the open-loop plant."""

from __future__ import annotations

import numpy as np

from optilc.models.prefilter import _closed_loop_radius

__all__ = ['conditioning']


def conditioning(loop, samples: int) -> dict:
    """Conditioning of the open-loop plant's lifted H against the loop map that is learned on.

    Parameters
    ----------
    loop : TwoDofLoop
        A loop in the pre-filter structure.
    samples : int
        Trial length N.

    Returns
    -------
    dict
        ``open_loop_condition``: cond_2 of the plant's own lifted H (window N - m_G);
        ``learned_condition``: cond_2 of the lifted T that rho acts through (window N - m_T);
        ``open_loop_pole_radius``, ``closed_loop_pole_radius``: largest pole magnitudes;
        ``open_loop_unstable``: bool; ``computed``: False (conditions NaN) for long trials,
        where the dense matrices are not formed (DESIGN.md numerical rules).
    """
    from optilc.models.lifted import is_long
    from optilc.simulation.loop import TwoDofLoop
    from optilc.simulation.problem import LearningProblem

    learned = LearningProblem(loop=loop, samples=samples)
    open_loop = LearningProblem(loop=TwoDofLoop(plant=loop.plant), samples=samples)
    out = {
        "open_loop_pole_radius": _closed_loop_radius(loop.plant.system),
        "closed_loop_pole_radius": _closed_loop_radius(loop.feedforward_system()),
    }
    out["open_loop_unstable"] = out["open_loop_pole_radius"] >= 1.0
    conditions = []
    for problem in (open_loop, learned):
        if problem.relative_degree >= samples:
            conditions.append(float("inf"))
            continue
        lifted = problem.lifted()
        conditions.append(float("nan") if is_long(lifted) else float(np.linalg.cond(lifted.H)))
    out["open_loop_condition"], out["learned_condition"] = conditions
    out["computed"] = not any(np.isnan(c) for c in conditions)
    return out
