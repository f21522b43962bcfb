"""Analysis that runs no trial: convergence, certificates, gain ranges, noise covariance, Markov estimation
from recorded data, gain bounds and linearisations of non-linear loops."""

from optilc.analysis.along_trials import TrajectoryIterations, trajectory_iterations
from optilc.analysis.certificate import Certificate, ParameterIteration, certify, parameter_iteration
from optilc.analysis.frequency_view import FrequencyView, frequency_view
from optilc.analysis.lifted_iteration import (
    Convergence,
    EtaRange,
    block_triangular_eigenvalues,
    condition_number,
    convergence,
    deadbeat_gain,
    eta_range,
    expand_gain,
    fixed_point,
    frequency_condition,
    is_long,
    long_trial_convergence,
    transient_peak,
)
from optilc.analysis.markov_estimation import MarkovEstimate, convolution_regressor, estimate_markov
from optilc.analysis.newton import NewtonCertificate, newton_certificate
from optilc.analysis.noise import NoiseCovariance, ar1_covariance, noise_covariance
from optilc.analysis.nonlinear_gains import GainBounds, gain_bounds
from optilc.analysis.prefilter import conditioning
from optilc.analysis.zeros import DesignZeros, design_zeros
from optilc.models.lifted import DENSE_LIMIT

__all__ = [
    "DENSE_LIMIT", "Certificate", "Convergence", "DesignZeros", "EtaRange", "FrequencyView", "GainBounds", "MarkovEstimate",
    "NewtonCertificate", "design_zeros", "frequency_view",
    "NoiseCovariance", "ParameterIteration", "TrajectoryIterations", "ar1_covariance",
    "block_triangular_eigenvalues", "certify", "condition_number", "conditioning", "convergence",
    "convolution_regressor", "deadbeat_gain", "estimate_markov", "eta_range", "expand_gain", "fixed_point",
    "frequency_condition", "gain_bounds", "is_long", "long_trial_convergence", "newton_certificate",
    "noise_covariance", "parameter_iteration", "trajectory_iterations", "transient_peak"
]


def __getattr__(name: str):
    # assess and Assessment moved to optilc.studies (they run trials); the old names warn.
    from optilc._deprecated import moved_name

    return moved_name(__name__, name)
