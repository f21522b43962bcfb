"""The robot study: every law's trials and the step-halving check of the integration."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from optilc.design.robot import RobotDesign
from optilc.simulation.robot import StepCheck, run_schemes, step_halving

__all__ = ['RobotStudy', 'verify']

@dataclass(frozen=True, eq=False)
class RobotStudy:
    """Results of a robot design: every scheme's trials and the integration check.

    Attributes
    ----------
    design : RobotDesign
    results : tuple of SchemeResult
        In the order of ``design.laws`` (the primary law first).
    step_check : StepCheck
        The primary law's last trial repeated with twice the RK4 sub-steps.
    seconds : float
        Wall-clock time of all trials and the check.
    """

    design: RobotDesign
    results: tuple
    step_check: StepCheck
    seconds: float

    @property
    def trial_seconds(self) -> float:
        """Mean wall-clock time of one compiled trial call over all schemes, s."""
        times = [t.seconds for result in self.results for t in result.trials]
        return float(np.mean(times))


def verify(design: RobotDesign, *, progress=None) -> RobotStudy:
    """Run every law of the design and the step-halving check of the primary law's last trial."""
    started = time.perf_counter()
    results = run_schemes(design.plant, design.trajectory, design.laws, L=design.L, a=design.a,
                          trials=design.trials, substeps=design.substeps, disturbance=design.disturbance,
                          progress=progress)
    primary = results[0]
    check = step_halving(design.plant, design.trajectory, primary.law, L=design.L, a=design.a,
                         substeps=design.substeps, u_l=primary.last.u_l,
                         theta0=np.asarray(primary.trials[-1].theta_start), disturbance=design.disturbance,
                         coarse_q=primary.last.q)
    if progress is not None:
        progress(f"step halving: {design.substeps} -> {2 * design.substeps} RK4 sub-steps per sample changes q by "
                 f"at most {check.max_change:.3g} rad ({'within' if check.passed else 'ABOVE'} "
                 f"{check.tolerance:g} rad)")
    return RobotStudy(design=design, results=results, step_check=check, seconds=time.perf_counter() - started)
