"""The set-point pre-filter structure (ILC-NOTES section 6, Fig. 5.2a) against independent computations.

Loop of most tests: the open-loop unstable G(s) = 1/((s - 1)(s + 3)), zero-order hold at
dt = 0.05 s, with the discrete PD controller K(z) = kp + kd (1 - z^-1)/dt. Its closed-form DC
gains: G(1) = G(s = 0) = -1/3 (ZOH keeps the DC gain), K(1) = kp, so
T(1) = kp G(0) / (1 + kp G(0)) = -kp/3 / (1 - kp/3); kp = 12 gives T(1) = 4/3, e_p = -1/3 and
Ke = 1 / (1 - e_p) = 3/4.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal
from scipy.linalg import toeplitz

from optilc import analysis, design, spec
from optilc.analysis.prefilter import conditioning
from optilc.errors import SpecError
from optilc.laws import PType
from optilc.models.linear import from_state_space, from_transfer_function
from optilc.models.prefilter import DiscretePrefilter, LeadLagPrefilter
from optilc.simulation.experiment import LearningProblem, run
from optilc.simulation.loop import TwoDofLoop

DT = 0.05


def unstable_plant():
    return from_transfer_function([1], [1, 2, -3], dt=DT, continuous=True)


def pd(kp: float, kd: float):
    """K(z) = ((kp + kd/dt) z - kd/dt) / z."""
    return from_transfer_function([kp + kd / DT, -kd / DT], [1, 0], dt=DT, continuous=False)


def loop_of(kp=12.0, kd=4.0, **prefilter):
    q = LeadLagPrefilter(**prefilter) if prefilter else None
    return TwoDofLoop(plant=unstable_plant(), feedback=pd(kp, kd), structure="prefilter", prefilter=q)


def independent_prefilter(r, *, alpha, beta, gain):
    """Q r by scipy: cont2discrete (ZOH) of Ke (alpha s + 1)/(beta s + 1), then dlsim from rest."""
    b, a, _ = scipy.signal.cont2discrete(([gain * alpha, gain], [beta, 1.0]), DT, method="zoh")
    _, out = scipy.signal.dlsim((np.ravel(b), a, DT), r)
    return np.ravel(out)


def test_simulation_equals_superposition_through_T(rng=np.random.default_rng(11)):
    """y = T (Q r + rho - n) + S v and u = K (s - y - n), by python-control forced_response."""
    loop = loop_of(alpha=0.3, beta=0.7)
    N = 80
    t = DT * np.arange(N)
    r = np.sin(1.3 * t) + 0.5
    rho, v, n = 0.2 * rng.standard_normal(N), 0.1 * np.cos(3 * t), 0.01 * rng.standard_normal(N)
    trial = loop.simulate(rho[:, None], r[:, None], output_disturbance=v[:, None], noise=n[:, None])
    G, K = loop.plant.system, loop.feedback.system
    T = control.feedback(G * K, 1)
    S = control.feedback(control.ss([], [], [], 1, DT), G * K)
    qr = independent_prefilter(r, alpha=0.3, beta=0.7, gain=0.75)
    setpoint = qr + rho
    y = control.forced_response(T, t, setpoint - n).outputs + control.forced_response(S, t, v).outputs
    u = control.forced_response(K, t, setpoint - y - n).outputs
    # Both sides are exact linear recursions of the same model: agreement to rounding.
    np.testing.assert_allclose(trial.setpoint[:, 0], setpoint, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(trial.y[:, 0], y, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(trial.u_fb[:, 0], u, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(trial.u, trial.u_fb, atol=0)  # the plant input is K's alone
    np.testing.assert_allclose(trial.u_applied, trial.u_fb, atol=0)
    np.testing.assert_allclose(trial.e[:, 0], r - y, atol=1e-9)
    np.testing.assert_allclose(trial.e_measured[:, 0], r - y - n, atol=1e-9)


def test_lifted_prediction_of_rho_is_T():
    """y(d..d+n-1) = H rho + T Q r with H the lifted T that every law uses (Markov from (A, B, C, D))."""
    loop = loop_of(alpha=0.2, beta=0.5)
    N = 60
    t = DT * np.arange(N)
    r = 1 - np.exp(-2 * t)
    rho = np.random.default_rng(3).standard_normal(N)
    problem = LearningProblem(loop=loop, samples=N)
    assert problem.nu == 1 and problem.relative_degree == 1
    lifted = problem.lifted()
    # Independent H: Markov parameters h_k = C A^(k-1) B of T's state space, Toeplitz by scipy.
    T = control.ss(control.feedback(loop.plant.system * loop.feedback.system, 1))
    A, B, C = np.asarray(T.A), np.asarray(T.B), np.asarray(T.C)
    h = [(C @ np.linalg.matrix_power(A, k - 1) @ B).item() for k in range(1, N)]
    H = toeplitz(h, np.zeros(N - 1))
    np.testing.assert_allclose(lifted.H, H, rtol=1e-9, atol=1e-14)
    base = loop.simulate(np.zeros((N, 1)), r[:, None]).y[:, 0]
    free = control.forced_response(T, t, independent_prefilter(r, alpha=0.2, beta=0.5, gain=0.75)).outputs
    np.testing.assert_allclose(base, free, rtol=1e-9, atol=1e-11)
    y = loop.simulate(rho[:, None], r[:, None]).y[:, 0]
    np.testing.assert_allclose(y[1:] - base[1:], H @ rho[:-1], rtol=1e-8, atol=1e-10)


def test_auto_gain_is_the_closed_form_and_gives_unit_dc_gain():
    """Ke = 1/(1 - e_p) = 3/4 for kp = 12 (module docstring); a constant r = 1 settles at y = 1."""
    loop = loop_of()
    q = loop.prefilter
    assert isinstance(q, DiscretePrefilter) and q.gain_source == "auto"
    np.testing.assert_allclose(q.position_error, [-1 / 3], rtol=1e-10)
    np.testing.assert_allclose(q.gain, [0.75], rtol=1e-10)
    N = 400  # closed-loop pole radius 0.89: 0.89^400 ~ 1e-20, the steady state to rounding
    y = loop.simulate(np.zeros((N, 1)), np.ones((N, 1))).y[:, 0]
    np.testing.assert_allclose(y[-1], 1.0, atol=1e-10)
    # Without Ke (gain 1) the loop's own position error shows: y -> T(1) = 4/3.
    plain = loop_of(gain=1.0)
    np.testing.assert_allclose(plain.simulate(np.zeros((N, 1)), np.ones((N, 1))).y[-1, 0], 4 / 3, atol=1e-10)


def test_auto_gain_per_channel_for_mimo():
    """Ke_i = 1 / T_ii(1), T(1) = (I + G(1) K(1))^-1 G(1) K(1) recomputed in numpy (coupled 2 x 2)."""
    A = np.array([[0.9, 0.05], [0.0, 0.8]])
    B = np.array([[0.1, 0.02], [0.03, 0.2]])
    C = np.eye(2)
    plant = from_state_space(A, B, C, np.zeros((2, 2)), dt=0.1, continuous=False)
    Kp = np.array([[2.0, 0.3], [0.0, 1.5]])
    feedback = from_state_space(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), Kp, dt=0.1, continuous=False)
    loop = TwoDofLoop(plant=plant, feedback=feedback, structure="prefilter")
    G1 = C @ np.linalg.solve(np.eye(2) - A, B)
    L1 = G1 @ Kp
    T1 = np.linalg.solve(np.eye(2) + L1, L1)
    np.testing.assert_allclose(loop.prefilter.gain, 1 / np.diag(T1), rtol=1e-10)
    np.testing.assert_allclose(loop.prefilter.position_error, 1 - np.diag(T1), rtol=1e-10)
    assert loop.learned_channels == 2 and LearningProblem(loop=loop, samples=10).lifted().H.shape == (18, 18)


@pytest.mark.parametrize(("alpha", "beta"), [(0.5, 0.2), (0.2, 0.5)])
def test_lead_speeds_the_rise_and_lag_cuts_the_overshoot(alpha, beta):
    """Step r = 1 on the PD loop kp = 12, kd = 2 (closed-loop poles s^2 + 4 s + 9: zeta = 0.67).

    Measured here (160 samples): pure gain Ke: 90 % at sample 12, overshoot 9.18 %;
    alpha = 0.5 > beta = 0.2: 90 % at sample 6 (overshoot 36 %); alpha = 0.2 < beta = 0.5: no
    overshoot (-1.3e-7), 90 % at sample 21. The asserts are the qualitative claims of ILC-NOTES
    section 6, with the measured numbers as loose bounds.
    """
    N = 160
    r = np.ones((N, 1))
    base = loop_of(kd=2.0).simulate(np.zeros((N, 1)), r).y[:, 0]
    shaped = loop_of(kd=2.0, alpha=alpha, beta=beta).simulate(np.zeros((N, 1)), r).y[:, 0]

    def rise(y):  # first sample at 90 % of the final value 1
        return int(np.argmax(y >= 0.9))

    overshoot = base.max() - 1
    assert 0.05 < overshoot < 0.15
    if alpha > beta:
        assert rise(shaped) < rise(base) - 3
    else:
        assert shaped.max() - 1 < 1e-3 * overshoot
        assert rise(shaped) > rise(base)
    np.testing.assert_allclose(shaped[-1], 1.0, atol=1e-5)  # Ke keeps the DC gain one either way


def test_p_type_on_rho_converges_at_the_certified_rate():
    """e_k = (I - eta H)^k e_0 on the window (numpy matrix power); sample d contracts at rho = 1 - eta h_1."""
    loop = loop_of()
    N, eta, trials = 30, 2.0, 12
    t = DT * np.arange(N)
    r = (1 - np.exp(-2 * t))[:, None]
    problem = LearningProblem(loop=loop, samples=N)
    certificate = analysis.certify(PType(eta=eta), problem)
    h1 = problem.lifted().first_markov.item()
    np.testing.assert_allclose(certificate.spectral_radius, 1 - eta * h1, rtol=1e-12)  # (5.19)
    history = run(loop, PType(eta=eta), reference=r, trials=trials)
    H = problem.lifted().H
    M = np.eye(N - 1) - eta * H
    e0 = history.e[0, 1:, 0]
    for k in (1, 5, trials):
        np.testing.assert_allclose(history.e[k, 1:, 0], np.linalg.matrix_power(M, k) @ e0, rtol=1e-7, atol=1e-10)
    ratios = history.e[1:, 1, 0] / history.e[:-1, 1, 0]
    np.testing.assert_allclose(ratios, certificate.spectral_radius, rtol=1e-7)
    assert history.u_ff.shape == (trials + 1, N, 1)
    # ||I - eta H||_2 = 1.51 > 1 (the certificate): not monotone, the later samples converge slowly
    # (Jordan blocks); measured here: error 2-norm 1.13 -> 0.30 after 100 trials, 2.5e-5 after 300.
    long = run(loop, PType(eta=eta), reference=r, trials=300)
    assert certificate.max_singular_value > 1 and long.error_norm[-1] < 1e-4 * long.error_norm[0]


def test_actual_loop_keeps_the_design_prefilter():
    """Q is part of the controller: around another plant the loop keeps the design's Ke."""
    loop = loop_of()
    other = loop.with_plant(from_transfer_function([1], [1, 1.9, -3.3], dt=DT, continuous=True))
    assert other.prefilter is loop.prefilter and other.structure == "prefilter"


def test_conditioning_is_recomputed():
    """cond of the open-loop G's lifted H against cond of T's, each by np.linalg.cond of scipy Toeplitz."""
    loop = loop_of()
    N = 40
    data = conditioning(loop, N)

    def toeplitz_cond(system):
        ss = control.ss(system)
        A, B, C = np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C)
        h = [(C @ np.linalg.matrix_power(A, k - 1) @ B).item() for k in range(1, N)]
        return np.linalg.cond(toeplitz(h, np.zeros(N - 1)))

    T = control.feedback(loop.plant.system * loop.feedback.system, 1)
    np.testing.assert_allclose(data["open_loop_condition"], toeplitz_cond(loop.plant.system), rtol=1e-6)
    np.testing.assert_allclose(data["learned_condition"], toeplitz_cond(T), rtol=1e-6)
    assert data["open_loop_unstable"] and data["open_loop_condition"] > 100 * data["learned_condition"]
    np.testing.assert_allclose(data["open_loop_pole_radius"], np.exp(DT), rtol=1e-9)  # pole s = 1


# -- errors -----------------------------------------------------------------------------------

SPEC = """
name: pf
plant: {kind: transfer_function, num: [1], den: {roots: [1, -3]}, dt: 0.05}
feedback: {kind: transfer_function, num: [92, -80], den: [1, 0]}
structure: prefilter
task: {samples: 30, reference: "1 - exp(-2*t)"}
learning: {law: p_type, eta: 2}
verify: {trials: 2}
"""


def edited(**changes) -> str:
    import yaml

    data = yaml.safe_load(SPEC)
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    return yaml.safe_dump(data)


def test_spec_builds_the_prefilter_loop():
    built = design.build(spec.loads(edited(prefilter={"alpha": 0.2, "beta": 0.5, "gain": "auto"})))
    assert built.loop.structure == "prefilter"
    np.testing.assert_allclose(built.loop.prefilter.gain, [0.75], rtol=1e-10)
    assert (built.loop.prefilter.alpha, built.loop.prefilter.beta) == (0.2, 0.5)
    default = design.build(spec.loads(SPEC)).loop.prefilter
    assert (default.alpha, default.beta, default.numerator, default.denominator) == (0.0, 0.0, (1.0,), (1.0,))


@pytest.mark.parametrize(("changes", "match"), [
    ({"feedback": None}, r"^feedback: the pre-filter structure learns the set-point of a feedback loop"),
    ({"structure": "feedforward", "prefilter": {"alpha": 0.1, "beta": 0.2}},
     r"^prefilter: a prefilter section is used only in the pre-filter structure"),
    ({"prefilter": {"alpha": 0.5}}, r"^prefilter\.beta: Q\(s\) = Ke \(alpha s \+ 1\) / \(beta s \+ 1\) with alpha = 0\.5"),
    ({"prefilter": {"gain": "fast"}}, r"^prefilter\.gain: expected 'auto' or a non-zero number, got 'fast'"),
    ({"prefilter": {"gain": 0}}, r"^prefilter\.gain: expected 'auto' or a non-zero number, got 0"),
    ({"prefilter": {"beta": -1}}, r"^prefilter\.beta: expected a number >= 0"),
    ({"prefilter": {"method": "impulse"}}, r"^prefilter\.method: expected one of"),
    ({"prefilter": {"alpha": 1, "beta": 1, "extra": 1}}, r"^prefilter\.extra: unknown key"),
    ({"learning": {"law": "previous_feedback", "gain": 1}}, r"^learning\.law: the previous_feedback law acts on the plant input"),
])
def test_spec_errors(changes, match):
    with pytest.raises(SpecError, match=match):
        design.build(spec.loads(edited(**changes)))


def test_zero_dc_gain_with_auto_is_refused():
    """G(s) = s / ((s + 1)(s + 2)) has a zero at s = 0: T(1) = 0, no Ke makes the DC gain one."""
    text = edited(plant={"kind": "transfer_function", "num": [1, 0], "den": {"roots": [-1, -2]}, "dt": 0.05},
                  feedback={"kind": "transfer_function", "num": [2], "den": [1]})
    with pytest.raises(SpecError, match=r"^prefilter\.gain: gain auto is Ke = 1 / \(1 - e_p\) = 1 / T\(1\), but the loop's DC gain"):
        design.build(spec.loads(text))
    # A given gain is accepted: the loop then does not track constants, which is the user's call.
    given = design.build(spec.loads(text.replace("structure: prefilter", "structure: prefilter\nprefilter: {gain: 2}")))
    assert given.loop.prefilter.gain == (2.0,)


def test_auto_gain_on_a_loop_that_k_does_not_stabilise_is_refused():
    """kp = 2 < 3 leaves the closed loop unstable (s^2 + (2 + kd) s + kp - 3): no steady state to scale."""
    text = edited(feedback={"kind": "transfer_function", "num": [2], "den": [1]})
    with pytest.raises(SpecError, match=r"^feedback: gain auto takes Ke from the loop's steady state, but K does not stabilise"):
        design.build(spec.loads(text))


def test_python_api_errors():
    with pytest.raises(SpecError, match=r"^feedback: the pre-filter structure"):
        TwoDofLoop(plant=unstable_plant(), structure="prefilter")
    with pytest.raises(SpecError, match=r"^prefilter: a pre-filter is used only in the pre-filter structure"):
        TwoDofLoop(plant=unstable_plant(), feedback=pd(12, 4), prefilter=LeadLagPrefilter())
    with pytest.raises(SpecError, match=r"^prefilter\.gain: expected one gain or one per output channel \(1\), got 2"):
        loop_of(gain=(1.0, 2.0))
    with pytest.raises(SpecError, match=r"^prefilter\.alpha: expected a time constant >= 0"):
        LeadLagPrefilter(alpha=-0.1, beta=1.0)


# -- the design in designs/ and its report ------------------------------------------------------

def test_prefilter_design_report(shipped_reports):
    """designs/prefilter_unstable.yaml end to end: summary.json numbers against closed forms and numpy.

    The design is made once per session with the CLI (conftest.py ``shipped_reports``).
    Closed forms: Ke = 3/4, e_p = -1/3 (module docstring, kp = 12). Condition numbers: np.linalg.cond
    of the scipy Toeplitz of the Markov parameters of G and of T (window N - 1 = 99). The FIR law's
    certificate is ||I - H A||_2 = 0.5157 < 1, so the simulated error norm must fall at least by that
    factor every trial (monotone), up to rounding once it reaches ~1e-15.
    """
    import json

    assert shipped_reports.codes["prefilter_unstable"] == 0, shipped_reports.stderr["prefilter_unstable"]
    out = shipped_reports["prefilter_unstable"]
    summary = json.loads((out / "summary.json").read_text())
    d = summary["design"]
    assert d["structure"] == "prefilter" and d["law"] == "fir"
    q = d["prefilter"]
    np.testing.assert_allclose(q["gain"], [0.75], rtol=1e-10)
    np.testing.assert_allclose(q["position_error"], [-1 / 3], rtol=1e-10)
    assert (q["alpha"], q["beta"], q["gain_source"], q["method"]) == (0.2, 0.5, "auto", "zoh")
    loop = loop_of()
    N = 100

    def toeplitz_cond(system):
        ss = control.ss(system)
        A, B, C = np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C)
        h = [(C @ np.linalg.matrix_power(A, k - 1) @ B).item() for k in range(1, N)]
        return np.linalg.cond(toeplitz(h, np.zeros(N - 1)))

    np.testing.assert_allclose(q["open_loop_condition"], toeplitz_cond(loop.plant.system), rtol=1e-5)
    np.testing.assert_allclose(q["learned_condition"],
                               toeplitz_cond(control.feedback(loop.plant.system * loop.feedback.system, 1)), rtol=1e-5)
    assert q["open_loop_unstable"] is True and q["open_loop_condition"] > 1000 * q["learned_condition"]
    sigma = d["certificate"]["max_singular_value"]
    assert sigma < 1
    norms = np.array(summary["verification"]["error_norm"])
    assert np.all(norms[1:] <= sigma * norms[:-1] * (1 + 1e-9) + 1e-13)
    assert norms[-1] < 1e-12 * norms[0]
    actual = np.array(summary["verification"]["actual"]["error_norm"])
    assert actual[-1] < 1e-10 * actual[0]
    page = (out / "report.html").read_text()
    assert "Learned actions are tied to K" in page and "Pre-filter structure" in page


def test_noise_study_in_the_prefilter_structure():
    """Sensor noise reaches the measured error as -S n in this structure too (e_m = r - T(Qr + rho - n) - n).

    Monte Carlo (200 seeded runs, std 0.01) of the FIR design on the unstable loop against the
    predicted stationary RMS sqrt(trace(Sigma_e)/n) of ILC-NOTES section 5. Measured here: 0.01689
    (mean of the last 5 trials) against 0.01703. Tolerance 3 %: the mean of per-run RMS values is
    slightly below the root of the mean square (Jensen), and the Monte Carlo spread is ~0.5 %.
    """
    from optilc.studies.task_generalisation import noise_study

    text = SPEC.replace('task: {samples: 30, reference: "1 - exp(-2*t)"}',
                        'task: {samples: 100, reference: "1 - exp(-2*t)"}')
    text = text.replace("learning: {law: p_type, eta: 2}", "learning: {law: fir, taps_before: 20, taps_after: 20}")
    text = text.replace("verify: {trials: 2}", "verify: {trials: 20, noise: {output_std: 0.01, seed: 1, runs: 200}}")
    built = design.build(spec.loads(text))
    study = noise_study(built, runs=200)
    assert study.noise_free_rms[-1] < 1e-12
    np.testing.assert_allclose(study.measured_rms_mean[-5:].mean(), study.predicted_rms, rtol=0.03)


def test_plant_input_laws_refuse_the_prefilter_loop_in_the_python_api():
    from optilc.laws import PreviousFeedback
    from optilc.laws.constrained import ConstrainedNormOptimal

    problem = LearningProblem(loop=loop_of(), samples=20)
    with pytest.raises(SpecError, match=r"^learning\.law: previous-feedback learning adds u_fb"):
        PreviousFeedback().init(problem)
    with pytest.raises(SpecError, match=r"^learning\.law: constrained norm-optimal learning bounds"):
        ConstrainedNormOptimal(qe=1.0, s=0.0, r=0.0, u_ff_upper=1.0).init(problem)
