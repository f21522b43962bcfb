"""The experiment: the 2DOF loop compiled in CasADi, actuator limits, disturbances, the learning problem,
``run`` (one generic trial loop for every law) and the trial map with its exact derivatives."""

from optilc.simulation.actuator import Actuator
from optilc.simulation.disturbances import Disturbances, coloured_noise
from optilc.simulation.experiment import History, run
from optilc.simulation.loop import TrialRecord, TwoDofLoop
from optilc.simulation.problem import LearningProblem
from optilc.simulation.trial_map import TrialMap, newton_sweep_function, structural_delay

__all__ = ["Actuator", "Disturbances", "History", "LearningProblem", "TrialMap", "TrialRecord", "TwoDofLoop",
           "coloured_noise", "newton_sweep_function", "run", "structural_delay"]
