"""MIMO loops end to end (issue 4, item 3): state-space plant and controller, vector signals.

The 2x2 thermal design designs/mimo_feedback_2x2.yaml is checked against independent
computations: python-control's closed loop, the lifted identity H u = y(u) - y(0), and the
certificate's closed form (eigenvalues of I - h_1 eta are those of F).
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest

from optilc.analysis.certificate import certify
from optilc.design.builder import build
from optilc.errors import SpecError
from optilc.simulation import experiment as ilc
from optilc.simulation.experiment import LearningProblem
from optilc.spec import load, loads
from optilc.studies.assessment import assess

DESIGN = Path(__file__).resolve().parents[1] / "designs" / "mimo_feedback_2x2.yaml"


@pytest.fixture(scope="module")
def design():
    return build(load(DESIGN))


def test_loop_equals_python_control_closed_loop(design):
    """y = (I + G K)^-1 G u_ff + (I + G K)^-1 G K r + (I + G K)^-1 v, by forced_response."""
    loop = design.loop
    G, K = loop.plant.system, loop.feedback.system
    samples = design.t.size
    rng = np.random.default_rng(4)
    u_ff = rng.standard_normal((samples, 2))
    r, v = design.reference, design.disturbances.output
    trial = loop.simulate(u_ff, r, output_disturbance=v)
    # Closed loop with inputs [u_ff; r; v] and output y (negative feedback of e = r - y).
    eye = control.ss([], [], [], np.eye(2), loop.dt)
    sensitivity = control.feedback(eye, G * K)               # (I + G K)^-1
    to_y = control.append(sensitivity * G, sensitivity * G * K, sensitivity)
    summed = control.ss([], [], [], np.hstack([np.eye(2)] * 3), loop.dt) * to_y
    inputs = np.hstack([u_ff, r, v]).T
    response = control.forced_response(summed, T=design.t, U=np.vstack([inputs[0:2], inputs[2:4], inputs[4:6]]))
    np.testing.assert_allclose(trial.y, response.outputs.T, rtol=0, atol=1e-10)
    # The feedback input is K of the error the loop sees.
    k_response = control.forced_response(K, T=design.t, U=(r - trial.y).T)
    np.testing.assert_allclose(trial.u_fb, k_response.outputs.T, rtol=0, atol=1e-10)


def test_lifted_h_times_u_equals_the_simulation(design):
    """Time-major block Toeplitz H: H u_ff = y(u_ff) - y(0) on the window (delay 1)."""
    problem = LearningProblem(loop=design.loop, samples=design.t.size)
    lifted = problem.lifted()
    assert lifted.delay == 1 and lifted.H.shape == (2 * 119, 2 * 119)
    u = np.random.default_rng(0).standard_normal((design.t.size, 2))
    zero = design.loop.simulate(np.zeros_like(u), design.reference)
    moved = design.loop.simulate(u, design.reference)
    window = (moved.y - zero.y)[1:].reshape(-1)
    np.testing.assert_allclose(lifted.H @ u[:-1].reshape(-1), window, rtol=0, atol=1e-10)
    np.testing.assert_allclose(lifted.apply(u[:-1]).reshape(-1), window, rtol=0, atol=1e-10)


def test_certificate_is_the_target_dynamics_and_the_trials_follow_it(design):
    """eta = h_1^-1 (I - F): I - h_1 eta = F = 0.7 I, so rho = 0.7 exactly (5.22)."""
    problem = LearningProblem(loop=design.loop, samples=design.t.size)
    h1 = problem.lifted().first_markov
    eta = np.asarray(design.law.eta)
    np.testing.assert_allclose(np.eye(2) - h1 @ eta, 0.7 * np.eye(2), rtol=0, atol=1e-12)
    certificate = certify(design.law, problem)
    assert abs(certificate.spectral_radius - 0.7) < 1e-9
    assert certificate.max_singular_value < 1  # monotone on the design model (0.9405 measured)
    history = ilc.run(design.loop, design.law, reference=design.reference, trials=design.trials,
                      disturbances=design.disturbances)
    norms = history.error_norm
    assert np.all(np.diff(norms) < 0)
    assessment = assess(history, design.law, problem)
    np.testing.assert_allclose(assessment.predicted_error_norm, norms, rtol=1e-9)
    # The first sample is not learnable (delay 1): its error r(0) - y(0) - v(0) stays.
    assert norms[-1] < 0.05 * norms[0]


def test_actual_plant_converges_too(design):
    history = ilc.run(design.loop, design.law, reference=design.reference, trials=design.trials,
                      actual=design.actual_loop, disturbances=design.disturbances)
    assert history.actual and history.error_norm[-1] < 0.05 * history.error_norm[0]


@pytest.mark.parametrize("change, match", [
    (('reference: ["2*(1 - cos(pi*t/60))", "1.5*(1 - exp(-t/10))"]', 'reference: ["2*(1 - cos(pi*t/60))"]'),
     r"task\.reference: expected 2 signal\(s\), one per channel, got a list of [13]"),
    (('output: ["0.2*sin(2*pi*t/30)", "-0.1"]', 'output: ["0.2*sin(2*pi*t/30)", "-0.1", "0"]'),
     r"task\.disturbance\.output: expected 2 signal\(s\), one per channel, got a list of [13]"),
    (("C: [[0.05, 0], [0, 0.05]]", "C: [[0.05, 0]]"), r"feedback"),
])
def test_mimo_error_paths(change, match):
    text = DESIGN.read_text().replace(*change)
    assert text != DESIGN.read_text()
    with pytest.raises(SpecError, match=match):
        build(loads(text))
