"""Model-inverse ILC with a Q-filter (issue 13, item 4): the exact inverse of a minimum-phase map, ZPETC's
zero phase, stable inversion exact after its first samples, update() = the dense lifted iteration, Q causal or
zero-phase, learning at the plant input or at the reference of a feedback loop, error paths, spec -> run."""

from __future__ import annotations

import numpy as np
import pytest

from optilc.errors import SpecError
from optilc.laws import ModelInverse, QTransfer
from optilc.laws.model_inverse import model_inverse
from optilc.models.linear import from_transfer_function
from optilc.simulation.experiment import run
from optilc.simulation.loop import TwoDofLoop
from optilc.simulation.problem import LearningProblem

#: Discrete G(z) = (z - 1.5)(z - 0.5) / ((z - 0.8)(z - 0.6)(z + 0.3)): relative degree 1, one zero outside.
NMP = ([1.0, -2.0, 0.75], np.poly([0.8, 0.6, -0.3]))
#: A sampling-zero-like zero outside on the negative axis: (z + 1.8)(z - 0.4) / ((z - 0.9)(z^2 - 1.2 z + 0.52)).
NMP_NEGATIVE = (np.poly([-1.8, 0.4]), np.poly([0.9, 0.6 + 0.4j, 0.6 - 0.4j]).real)
N = 120


def _loop(num, den, *, feedback=None, structure="feedforward"):
    plant = from_transfer_function(num, den, dt=0.01, continuous=False)
    return TwoDofLoop(plant=plant, feedback=feedback, structure=structure)


def _problem(loop, samples=N):
    return LearningProblem(loop=loop, samples=samples)


def _symbol(problem, delay, frequencies):
    """P(e^jw) = e^{jwd} G(e^jw), the design map's own frequency response (python-control's state-space
    evaluation, independent of the law's factorisation), the delay removed."""
    import control

    system = control.ss(problem.loop.feedforward_system())
    z = np.exp(1j * np.asarray(frequencies))
    return np.array([complex(np.squeeze(system(zi))) for zi in z]) * z ** delay


def _error(n, seed=0):
    return np.random.default_rng(seed).standard_normal(n)


@pytest.mark.parametrize("inversion", ["zpetc", "stable"])
@pytest.mark.parametrize("with_feedback", [False, True])
def test_minimum_phase_inverse_is_exact(example_plant, example_feedback, inversion, with_feedback):
    """Example 5.1 (zeros -0.002, -0.306: minimum phase): H (L e) = e on the window to 1e-9 (rounding of a
    lower-triangular Toeplitz product), and one trial with alpha = 1 leaves no error on the window."""
    loop = TwoDofLoop(plant=example_plant, feedback=example_feedback if with_feedback else None)
    problem = _problem(loop, 60)
    law = model_inverse(problem, inversion=inversion)
    assert law.zeros_uncancelled.size == 0 and law.delay == problem.relative_degree == 1
    H = problem.lifted(law.delay).H
    e = _error(H.shape[0])
    np.testing.assert_allclose(H @ law.learning_filter(e), e, rtol=0, atol=1e-9 * np.max(np.abs(e)))
    t = 1.5 * np.arange(60)
    reference = (np.sin(0.16 * t) + np.sign(np.sin(0.2 * t)))[:, None]
    history = run(loop, law, reference=reference, trials=1)
    e0, e1 = history.trials[0].e[law.delay:], history.trials[1].e[law.delay:]
    assert np.linalg.norm(e1) <= 1e-9 * np.linalg.norm(e0)


@pytest.mark.parametrize("plant", [NMP, NMP_NEGATIVE], ids=["zero 1.5", "zero -1.8"])
def test_zpetc_has_zero_phase_and_the_zpetc_magnitude(plant):
    """L(e^jw) P(e^jw) = |1 - z_u e^-jw|^2 / (1 - z_u)^2 (Tomizuka's formula for one real zero z_u outside),
    real to 1e-9 at every frequency; on the window L H = F_u' F_u / B_u(1)^2 is symmetric positive semi-definite
    with its largest eigenvalue at most inverse_peak = max of that formula."""
    problem = _problem(_loop(*plant))
    law = model_inverse(problem, inversion="zpetc")
    (z_u,) = law.zeros_uncancelled
    assert abs(z_u) > 1
    w = np.linspace(0.0, np.pi, 257)
    product = law.frequency_response(w) * _symbol(problem, law.delay, w)
    expected = np.abs(1.0 - z_u * np.exp(-1j * w)) ** 2 / abs(1.0 - z_u) ** 2
    scale = np.max(np.abs(product))
    np.testing.assert_allclose(product.imag, 0.0, atol=1e-9 * scale)
    np.testing.assert_allclose(product.real, expected, rtol=1e-9)
    # The phase of G L is zero where G L is not zero.
    np.testing.assert_allclose(np.angle(product), 0.0, atol=1e-9)
    H = problem.lifted(law.delay).H
    LH = law.linear_model(problem).A @ H
    np.testing.assert_allclose(LH, LH.T, atol=1e-9 * np.max(np.abs(LH)))
    eigenvalues = np.linalg.eigvalsh(0.5 * (LH + LH.T))
    assert eigenvalues[0] > -1e-9 and eigenvalues[-1] <= law.inverse_peak * (1 + 1e-9)
    np.testing.assert_allclose(law.inverse_peak, np.max(expected), rtol=1e-9)


@pytest.mark.parametrize("plant", [NMP, NMP_NEGATIVE], ids=["zero 1.5", "zero -1.8"])
def test_stable_inversion_is_exact_away_from_the_ends(plant):
    """Stable inversion on a 400-sample trial, m = 1 zero outside. L H u = u except near the end: the last m inputs
    would need the error after the trial, and the difference decays like |z_u|^-(n-t) (|z_u| >= 1.5: below
    1e-9 of u for t < n - 100). H L e = e except near the start: the exact inverse wants input before the
    trial (pre-actuation), whose absence leaves the design map's free response, decaying like its slowest pole
    (0.9 here: 0.9^250 < 1e-11), so rows t >= 250 agree to 1e-9 of e. L P = 1 at every frequency (the
    infinite trial)."""
    problem = _problem(_loop(*plant), 400)
    law = model_inverse(problem, inversion="stable")
    m = law.uncancelled.size - 1
    assert m == 1
    H = problem.lifted(law.delay).H
    n = H.shape[0]
    x = _error(n, seed=1)
    input_residual = law.learning_filter(H @ x) - x
    np.testing.assert_allclose(input_residual[:n - 100], 0.0, atol=1e-9 * np.max(np.abs(x)))
    assert abs(input_residual[-1] + x[-1]) < 1e-12  # the last input is not learned: L's last row is zero
    error_residual = H @ law.learning_filter(x) - x
    np.testing.assert_allclose(error_residual[250:], 0.0, atol=1e-9 * np.max(np.abs(x)))
    assert np.max(np.abs(error_residual[:m])) > 1e-3  # the start is not inverted
    w = np.linspace(0.0, np.pi, 129)
    np.testing.assert_allclose(law.frequency_response(w) * _symbol(problem, law.delay, w), 1.0, atol=1e-9)
    # The unlearned last input: I - L H has the eigenvalue 1.
    M = np.eye(n) - law.linear_model(problem).A @ H
    assert abs(np.max(np.abs(np.linalg.eigvals(M))) - 1.0) < 1e-9


Q_FILTERS = {"none": None, "butterworth": QTransfer.butterworth(0.3, 2),
             "general": QTransfer(num=[0.2, 0.3, 0.2], den=[1.0, -0.3])}


@pytest.mark.parametrize("q", list(Q_FILTERS))
@pytest.mark.parametrize("q_apply", ["zero_phase", "causal"])
@pytest.mark.parametrize("inversion", ["zpetc", "stable"])
def test_update_equals_the_dense_lifted_iteration(q, q_apply, inversion):
    """update() (filters, O(N)) against u_{k+1} = Q (u_k + A e_k), e_k = e_0 - H u_k with the dense A and Q of
    linear_model, 5 trials, to 1e-10 relative."""
    problem = _problem(_loop(*NMP_NEGATIVE))
    law = model_inverse(problem, inversion=inversion, alpha=0.7, q=Q_FILTERS[q], q_apply=q_apply)
    linear = law.linear_model(problem)
    H, A = linear.lifted.H, linear.A
    Q = np.eye(H.shape[0]) if linear.Q is None else linear.Q
    workspace = law.init(problem)
    d, n = workspace.delay, workspace.window
    e0 = _error(N, seed=2)
    u_law, u_dense = np.zeros((N, 1)), np.zeros(n)
    for _ in range(5):
        e_law = e0.copy()
        e_law[d:] -= H @ u_law[:n, 0]
        u_law = law.update(workspace, u_law, e_law[:, None])
        u_dense = Q @ (u_dense + A @ (e0[d:] - H @ u_dense))
        scale = np.max(np.abs(u_dense))
        np.testing.assert_allclose(u_law[:n, 0], u_dense, rtol=0, atol=1e-10 * scale)
        assert np.all(u_law[n:] == 0)


def test_q_zero_phase_is_t_t_transpose_and_causal_is_t():
    q = Q_FILTERS["general"]
    x = _error(80, seed=3)
    T = q.lifted(80, zero_phase=False)
    assert np.allclose(T, np.tril(T))  # causal: lower triangular
    np.testing.assert_allclose(q.lifted(80, zero_phase=True), T @ T.T, rtol=1e-14, atol=0)
    np.testing.assert_allclose(q.apply(x, zero_phase=False), T @ x, atol=1e-12)
    np.testing.assert_allclose(q.apply(x, zero_phase=True), T @ T.T @ x, atol=1e-12)
    w = np.linspace(0.0, np.pi, 33)
    causal, zero_phase = q.response(w, zero_phase=False), q.response(w, zero_phase=True)
    np.testing.assert_allclose(zero_phase, np.abs(causal) ** 2, rtol=1e-12)  # no phase, |Q|^2
    assert np.max(np.abs(np.angle(causal[1:]))) > 0.1  # the causal Q has phase lag
    law = model_inverse(_problem(_loop(*NMP)), q=q, q_apply="causal")
    np.testing.assert_allclose(law.q_response(w), causal)
    np.testing.assert_allclose(model_inverse(_problem(_loop(*NMP)), q=q).q_response(w), zero_phase)
    np.testing.assert_allclose(model_inverse(_problem(_loop(*NMP))).q_response(w), 1.0)


def test_learning_at_the_reference_inverts_t_and_at_the_input_the_process_sensitivity(example_plant,
                                                                                      example_feedback):
    """Feedback loop of Example 5.1: at: input (feed-forward structure) inverts u_ff -> y = G/(1 + GK); at:
    reference (pre-filter structure) inverts rho -> y = GK/(1 + GK). Each is the exact inverse of its own map
    (H L = I) and not of the other one; both learn the task in one trial with alpha = 1."""
    loops = {"input": TwoDofLoop(plant=example_plant, feedback=example_feedback),
             "reference": TwoDofLoop(plant=example_plant, feedback=example_feedback, structure="prefilter")}
    problems = {at: _problem(loop, 60) for at, loop in loops.items()}
    laws = {at: model_inverse(problem) for at, problem in problems.items()}
    assert {at: law.at for at, law in laws.items()} == {"input": "input", "reference": "reference"}
    e = _error(59, seed=4)
    for at, other in (("input", "reference"), ("reference", "input")):
        H = problems[at].lifted(1).H
        np.testing.assert_allclose(H @ laws[at].learning_filter(e), e, atol=1e-9 * np.max(np.abs(e)))
        assert np.max(np.abs(H @ laws[other].learning_filter(e) - e)) > 0.1
    t = 1.5 * np.arange(60)
    reference = (np.sin(0.16 * t) + np.sign(np.sin(0.2 * t)))[:, None]
    for at, loop in loops.items():
        history = run(loop, laws[at], reference=reference, trials=2)
        norms = [np.linalg.norm(trial.e[1:]) for trial in history.trials]
        assert norms[1] <= 1e-9 * norms[0] and norms[2] <= 1e-9 * norms[0], at
    with pytest.raises(SpecError, match=r"learning\.at: expected 'input' with structure: feedforward"):
        model_inverse(problems["input"], at="reference")
    with pytest.raises(SpecError, match=r"learning\.at: expected 'reference' with structure: prefilter"):
        model_inverse(problems["reference"], at="input")
    with pytest.raises(SpecError, match="learning.at"):  # a law built for one loop, run on the other
        laws["input"].init(problems["reference"])


def test_zero_phase_q_filter_limits_the_learning_to_its_pass_band():
    """With a zero-phase Q the error converges to the fixed point of u = Q (u + L (e_0 - H u)); on the NMP
    plant ZPETC with alpha = 1 and |Q|^2 <= 1 converges in the frequency domain: max |Q (1 - L P)| < 1."""
    problem = _problem(_loop(*NMP_NEGATIVE))
    law = model_inverse(problem, q=QTransfer.butterworth(0.4, 2))
    w = np.linspace(0.0, np.pi, 512)
    factor = np.abs(law.q_response(w) * (1.0 - law.frequency_response(w) * _symbol(problem, law.delay, w)))
    assert np.max(factor) < 1.0
    linear = law.linear_model(problem)
    M = linear.Q @ (np.eye(linear.lifted.samples) - linear.A @ linear.lifted.H)
    assert np.max(np.abs(np.linalg.eigvals(M))) < 1.0


def test_the_update_runs_on_a_long_trial_without_a_matrix(monkeypatch):
    from optilc.models.lifted import LiftedSystem

    problem = _problem(_loop(*NMP_NEGATIVE), 50_000)
    law = model_inverse(problem, inversion="stable", q=QTransfer.butterworth(0.2, 3))
    monkeypatch.setattr(LiftedSystem, "H", property(lambda self: (_ for _ in ()).throw(AssertionError("H formed"))))
    workspace = law.init(problem)
    u = law.update(workspace, np.zeros((50_000, 1)), _error(50_000)[:, None])
    assert u.shape == (50_000, 1) and np.all(np.isfinite(u))
    with pytest.raises(SpecError, match="task.samples"):
        law.linear_model(problem)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"alpha": -1.0}, r"learning\.alpha: expected a positive number, got -1\.0"),
    ({"alpha": float("nan")}, "learning.alpha"),
    ({"inversion": "exact"}, r"learning\.inversion: expected one of 'zpetc', 'stable', got 'exact'"),
    ({"q_apply": "forward"}, r"learning\.q_apply: expected one of 'zero_phase', 'causal'"),
    ({"at": "output"}, r"learning\.at: expected one of 'input', 'reference', got 'output'"),
    ({"zero_margin": 0.7}, r"learning\.zero_margin: expected a number in \(0, 0\.5\), got 0\.7"),
])
def test_law_error_paths(kwargs, match):
    with pytest.raises(SpecError, match=match):
        model_inverse(_problem(_loop(*NMP)), **kwargs)


@pytest.mark.parametrize(("num", "den", "match"), [
    ([1.0], [1.0, -1.2], r"learning\.q\.den: expected a stable Q \(poles inside the unit circle\), got a pole at 1\.2"),
    ([1.0], [0.0, 1.0], r"learning\.q\.den: expected a non-zero first coefficient"),
    ([], [1.0], r"learning\.q\.num: expected a non-empty list"),
    ([1.0, float("inf")], [1.0], r"learning\.q\.num: expected finite coefficients"),
])
def test_q_error_paths(num, den, match):
    with pytest.raises(SpecError, match=match):
        QTransfer(num=num, den=den)


def test_zeros_on_the_unit_circle_are_refused_or_not_cancelled():
    """A zero at z = -1 (a sampling zero at its limit): stable inversion has no stable inverse of it and refuses,
    naming the zero; ZPETC keeps it in B_u (not cancelled) and G L = |1 + e^-jw|^2 / 4 vanishes at Nyquist. A
    zero at z = 1: G(1) = 0, refused by ZPETC's DC normalisation."""
    circle = _problem(_loop(np.poly([-1.0, 0.3]), np.poly([0.5, 0.4, 0.2])))
    with pytest.raises(SpecError, match=r"learning\.inversion: stable inversion needs .* zero at -1 \(\|z\| = 1\)"):
        model_inverse(circle, inversion="stable")
    law = model_inverse(circle)
    np.testing.assert_allclose(law.zeros_uncancelled, [-1.0], atol=1e-9)
    w = np.array([0.0, np.pi / 2, np.pi])
    np.testing.assert_allclose(law.frequency_response(w) * _symbol(circle, law.delay, w), [1.0, 0.5, 0.0],
                               atol=1e-9)
    near = _problem(_loop(np.poly([-0.995, 0.3]), np.poly([0.5, 0.4, 0.2])))
    assert model_inverse(near).zeros_uncancelled.size == 1  # within the margin: not cancelled either
    assert model_inverse(near, zero_margin=0.001).zeros_uncancelled.size == 0
    dc = _problem(_loop(np.poly([1.0, 0.3]), np.poly([0.5, 0.4, 0.2])))
    with pytest.raises(SpecError, match=r"learning\.inversion: the design map has zero at 1 .*z = 1"):
        model_inverse(dc)


def test_mimo_is_refused(example_plant):
    from optilc.models.linear import from_state_space

    plant = from_state_space(0.5 * np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)), dt=0.5, continuous=False)
    with pytest.raises(SpecError, match=r"learning\.law: model-inverse learning is SISO"):
        model_inverse(_problem(TwoDofLoop(plant=plant), 20))


def test_the_law_artifact_codec_loads_it_back_to_the_same_update():
    from optilc.machine.law_codec import CLASSES, decode_law, encode_law

    assert {"ModelInverse", "QTransfer"} <= set(CLASSES)
    problem = _problem(_loop(*NMP))
    law = model_inverse(problem, inversion="stable", alpha=0.8, q=Q_FILTERS["general"], q_apply="causal")
    tree, arrays = encode_law(law)
    import json

    loaded = decode_law(json.loads(json.dumps(tree)), arrays)
    assert isinstance(loaded, ModelInverse) and loaded.parameters() == law.parameters()
    workspace = law.init(problem)
    e = _error(N, seed=5)[:, None]
    u = np.zeros((N, 1))
    np.testing.assert_array_equal(loaded.update(loaded.init(problem), u, e), law.update(workspace, u, e))


def test_the_c_export_refuses_it_with_what_to_do():
    from optilc.machine.c_update import ExportUnsupported, exportable, update_function

    problem = _problem(_loop(*NMP))
    law = model_inverse(problem)
    reason = exportable(law)
    assert reason is not None and "ModelInverse (model_inverse)" in reason and "optilc learn" in reason
    with pytest.raises(ExportUnsupported, match="model_inverse"):
        update_function(law, law.init(problem))


SPEC = """
name: model-inverse-example-5-1
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
structure:  STRUCTURE
task:
  samples: 60
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning:   LEARNING
verify:     {trials: 5}
"""


def _spec(learning, structure="feedforward"):
    from optilc.spec import loads

    return loads(SPEC.replace("LEARNING", learning).replace("STRUCTURE", structure))


@pytest.mark.parametrize("structure", ["feedforward", "prefilter"])
def test_spec_builds_certifies_and_runs(structure):
    """loads -> build -> certify -> run on Example 5.1's loop: minimum phase, so alpha = 0.5 without Q gives the
    lifted iteration I - 0.5 I (rho = ||M||_2 = 0.5 to 1e-9) and the error halves every trial."""
    from optilc.analysis.certificate import certify
    from optilc.design.builder import build

    built = build(_spec("{law: model_inverse, alpha: 0.5}", structure))
    law = built.law
    assert isinstance(law, ModelInverse) and law.at == ("reference" if structure == "prefilter" else "input")
    assert law.parameters()["inversion"] == "zpetc" and law.q is None
    certificate = certify(law, built.problem())
    np.testing.assert_allclose([certificate.spectral_radius, certificate.max_singular_value], 0.5, rtol=1e-9)
    history = built.run()
    norms = [np.linalg.norm(trial.e[1:]) for trial in history.trials]
    np.testing.assert_allclose(np.array(norms[1:]) / np.array(norms[:-1]), 0.5, rtol=1e-6)


def test_spec_q_forms_and_apply():
    from optilc.design.builder import build

    butterworth = build(_spec("{law: model_inverse, q: {cutoff: 0.3}}")).law
    assert (butterworth.q.cutoff, butterworth.q.order, butterworth.q_apply) == (0.3, 2, "zero_phase")
    general = build(_spec("{law: model_inverse, q: {num: [0.5, 0.5]}, q_apply: causal, inversion: stable}")).law
    np.testing.assert_array_equal(general.q.num, [0.5, 0.5])
    np.testing.assert_array_equal(general.q.den, [1.0])
    assert (general.q_apply, general.inversion) == ("causal", "stable")


@pytest.mark.parametrize(("learning", "structure", "match"), [
    ("{law: model_inverse, alpha: -1}", "feedforward", "learning.alpha"),
    ("{law: model_inverse, inversion: exact}", "feedforward", "learning.inversion"),
    ("{law: model_inverse, q_apply: forward}", "feedforward", "learning.q_apply"),
    ("{law: model_inverse, at: output}", "feedforward", "learning.at"),
    ("{law: model_inverse, at: reference}", "feedforward",
     r"learning\.at: expected 'input' with structure: feedforward .* set structure: prefilter"),
    ("{law: model_inverse, at: input}", "prefilter", r"learning\.at: expected 'reference' with structure: prefilter"),
    ("{law: model_inverse, q: {cutoff: 0.3, num: [1.0]}}", "feedforward", r"learning\.q: expected either"),
    ("{law: model_inverse, q: {}}", "feedforward", r"learning\.q: expected either"),
    ("{law: model_inverse, q: {order: 3}}", "feedforward", r"learning\.q: expected a cutoff"),
    ("{law: model_inverse, q: {den: [1.0, -0.5]}}", "feedforward", r"learning\.q: expected num"),
    ("{law: model_inverse, q: {cutoff: 1.5}}", "feedforward", r"learning\.q\.cutoff"),
    ("{law: model_inverse, q: {num: [1.0], den: [1.0, -1.5]}}", "feedforward",
     r"learning\.q\.den: expected a stable Q .* pole at 1\.5"),
    ("{law: model_inverse, zero_margin: 0.6}", "feedforward", "learning.zero_margin"),
    ("{law: model_inverse, delay: 1}", "feedforward", "learning.delay"),
])
def test_spec_error_paths(learning, structure, match):
    from optilc.design.builder import build

    with pytest.raises(SpecError, match=match):
        build(_spec(learning, structure))


def test_spec_stable_inversion_of_a_zero_on_the_unit_circle_is_refused_naming_the_zero():
    from optilc.design.builder import build
    from optilc.spec import loads

    text = ("name: circle\nplant: {kind: transfer_function, num: [1, 1], den: [1, -0.5, 0], domain: discrete, "
            "dt: 0.1}\ntask: {samples: 30, reference: 'sin(t)'}\nlearning: {law: model_inverse, inversion: stable}\n")
    with pytest.raises(SpecError, match=r"learning\.inversion: stable inversion needs .* zero at -1 \(\|z\| = 1\)"):
        build(loads(text))
    assert build(loads(text.replace("inversion: stable", "inversion: zpetc"))).law.zeros_uncancelled.size == 1


def test_a_compare_entry_is_built_on_the_design_loop_and_its_errors_name_the_entry():
    import yaml

    from optilc.design.builder import build, compared_laws
    from optilc.spec import loads
    from tests.conftest import DESIGNS

    data = yaml.safe_load((DESIGNS / "example_5_1.yaml").read_text(encoding="utf-8"))
    data["compare"] = [{"law": "model_inverse", "alpha": 0.5}]
    [(path, _, law, _)] = compared_laws(build(loads(yaml.safe_dump(data))))
    assert path == "compare[0]" and isinstance(law, ModelInverse) and law.alpha == 0.5
    data["compare"] = [{"law": "model_inverse", "q": {"num": [1.0], "den": [1.0, -1.5]}}]
    with pytest.raises(SpecError, match=r"^compare\[0\]\.q\.den: expected a stable Q"):
        compared_laws(build(loads(yaml.safe_dump(data))))


def test_an_inverse_with_unstable_filters_is_refused_when_built_directly():
    """What a law artifact could hold: 1/B_s with a zero outside the circle, stable inversion of a zero inside."""
    from optilc.laws.model_inverse import ModelInverse

    with pytest.raises(SpecError, match=r"learning: the causal part of the inverse, 1/B_s, must be stable.*1\.5"):
        ModelInverse(numerator=[1.0], denominator=[1.0, -1.5], uncancelled=[1.0], delay=1)
    with pytest.raises(SpecError, match=r"learning: stable inversion runs 1/B_u backward.*0\.5"):
        ModelInverse(numerator=[1.0], denominator=[1.0], uncancelled=[1.0, -0.5], delay=1, inversion="stable")
    ModelInverse(numerator=[1.0], denominator=[1.0, -0.5], uncancelled=[1.0, 2.0], delay=1, inversion="stable")
