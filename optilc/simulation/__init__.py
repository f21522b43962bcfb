"""The experiment: the 2DOF loop compiled in CasADi, actuator limits, disturbances, the learning problem,
``run`` (one generic trial loop for every law) and the trial map with its exact derivatives."""

from optilc.simulation.actuator import Actuator
from optilc.simulation.disturbances import coloured_noise
from optilc.simulation.experiment import Disturbances, History, run
from optilc.simulation.loop import TrialRecord, TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.simulation.trial_map import TrialMap, newton_sweep_function, structural_delay

__all__ = [
    "Actuator", "Disturbances", "History", "LearningProblem", "RobotTrial", "SchemeResult", "StepCheck",
    "TrialMap", "TrialRecord", "TrialSimulator", "TrialSummary", "TwoDofLoop", "coloured_noise",
    "ideal_learning_input", "newton_sweep_function", "run", "run_scheme", "run_schemes", "step_halving",
    "structural_delay", "trial_energy"
]
