"""Studies that run trials and read their results: assessment, Monte Carlo, delay, identification,
generalisation, comparison of laws, the robot study, and the design review (which reads them and runs nothing)."""

from optilc.studies.assessment import Assessment, assess
from optilc.studies.comparison import Scheme, compare_laws, trials_to_reach
from optilc.studies.delay import DelayCase, DelayStudy, delay_study, delay_study_of_design
from optilc.studies.design_review import Finding, Review, Thresholds, review_design
from optilc.studies.identification import IdentificationStudy, identification_study
from optilc.studies.monte_carlo import MonteCarloStudy, NoisePrediction, monte_carlo_study, predict_noise
from optilc.studies.robot import RobotEnergy, RobotStudy, StepCheck, robot_study, step_halving, trial_energies
from optilc.studies.task_generalisation import GeneralisationResult, NoiseStudy, generalisation, noise_study

__all__ = [
    "Assessment", "DelayCase", "Finding", "Review", "Thresholds", "review_design", "DelayStudy", "GeneralisationResult", "IdentificationStudy", "MonteCarloStudy",
    "NoisePrediction", "NoiseStudy", "RobotEnergy", "RobotStudy", "Scheme", "assess", "compare_laws", "delay_study",
    "delay_study_of_design", "generalisation", "identification_study", "monte_carlo_study", "noise_study",
    "StepCheck", "predict_noise", "robot_study", "step_halving", "trial_energies", "trials_to_reach"
]
