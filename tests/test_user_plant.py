"""optilc.run with a user's own plant as a callable of whole trials (issue 12, item 3), and the Learner API.

Identity: a callable that runs the design loop itself gives the History that ``run`` on the loop
gives, trial for trial; the Learner built from the same law and problem issues the same inputs.
"""

from __future__ import annotations

import numpy as np
import pytest

import optilc
from optilc.errors import DimensionError, NumericalFailure

REFERENCE = np.sin(0.16 * 1.5 * np.arange(60))  # Example 5.1's sine part on its 60-sample grid


def test_a_callable_plant_running_the_design_loop_gives_the_loops_history(example_loop):
    law = optilc.PType(eta=9.2)
    expected = optilc.run(example_loop, law, reference=REFERENCE, trials=6)

    def machine(u_ff):
        record = example_loop.simulate(u_ff, REFERENCE)
        return record.y, record.u_fb

    history = optilc.run(example_loop, law, reference=REFERENCE, trials=6, actual=machine)
    assert history.actual
    np.testing.assert_allclose(history.u_ff, expected.u_ff, rtol=0, atol=1e-12)
    np.testing.assert_allclose(history.error_norm, expected.error_norm, rtol=1e-12)
    np.testing.assert_allclose(history.u_fb, expected.u_fb, rtol=0, atol=1e-12)
    assert history.error_norm[-1] < 0.1 * history.error_norm[0]  # Example 5.1: rho = |1 - 9.2 h_1| = 0.57


def test_the_learner_from_a_law_and_a_problem_issues_the_runs_inputs(example_loop):
    law = optilc.PType(eta=9.2)
    expected = optilc.run(example_loop, law, reference=REFERENCE, trials=4)
    learner = optilc.Learner(law, optilc.LearningProblem(loop=example_loop, samples=60, reference=REFERENCE[:, None]))
    for k in range(4):
        measured = optilc.Measured(y=expected.trials[k].y, u_ff=expected.trials[k].u_ff)
        np.testing.assert_allclose(learner.next(measured), expected.trials[k + 1].u_ff, rtol=0, atol=1e-12)


def test_a_callable_returning_the_wrong_shape_or_non_finite_values_is_refused(example_loop):
    law = optilc.PType(eta=9.2)
    with pytest.raises(DimensionError, match=r"trial 0: the plant callable's y: expected shape \(60, 1\)"):
        optilc.run(example_loop, law, reference=REFERENCE, trials=2, actual=lambda u: np.zeros(59))

    def diverging(u_ff):
        y = np.zeros(60)
        y[30:] = np.inf
        return y

    with pytest.raises(NumericalFailure, match="trial 0: the plant callable returned output y that is not finite "
                                               "from sample 30"):
        optilc.run(example_loop, law, reference=REFERENCE, trials=2, actual=diverging)
    with pytest.raises(optilc.SpecError, match="runs its own disturbances and noise: pass disturbances=None"):
        optilc.run(example_loop, law, reference=REFERENCE, trials=2, actual=diverging,
                   disturbances=optilc.Disturbances(noise_std=0.1))


def test_a_callable_plant_is_given_the_update_limited_by_the_actuator(example_plant, example_feedback):
    loop = optilc.TwoDofLoop(plant=example_plant, feedback=example_feedback,
                             actuator=optilc.Actuator(upper=np.array([0.3])))
    played = []

    def machine(u_ff):
        played.append(u_ff)
        return loop.simulate(u_ff, REFERENCE).y

    optilc.run(loop, optilc.PType(eta=9.2), reference=REFERENCE, trials=3, actual=machine)
    assert max(float(np.max(u)) for u in played) <= 0.3
    assert max(float(np.max(u)) for u in played) == 0.3  # the limit was reached (the update asks for more)
