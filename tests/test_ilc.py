"""run(): the generic trial loop, History metrics, actual-plant mismatch, seeded noise."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import Disturbances, LearningProblem, PType, SpecError, assess, run
from optilc.models.linear import from_roots, from_transfer_function


def test_history_shapes_and_metrics(example_loop, example_signals):
    t, r, v = example_signals
    history = run(example_loop, PType(eta=9.2), reference=r, trials=5,
                  disturbances=Disturbances(output=v))
    assert len(history.trials) == 6 and history.y.shape == (6, 60, 1)
    e = history.e.reshape(6, -1)
    np.testing.assert_allclose(history.error_norm, np.sqrt((e ** 2).sum(axis=1)), rtol=1e-14)
    np.testing.assert_allclose(history.error_rms, np.sqrt((e ** 2).mean(axis=1)), rtol=1e-14)
    np.testing.assert_allclose(history.error_max, np.abs(e).max(axis=1), rtol=1e-14)
    np.testing.assert_allclose(history.trials[0].u_ff, 0.0)
    np.testing.assert_allclose(history.t, t)
    assert history.law == "p_type" and not history.actual


def test_simulation_follows_the_lifted_prediction_on_the_design_model(example_loop, example_signals):
    t, r, v = example_signals
    law = PType(eta=9.2)
    history = run(example_loop, law, reference=r, trials=10, disturbances=Disturbances(output=v))
    assessment = assess(history, law, LearningProblem(loop=example_loop, samples=60))
    assert assessment.prediction_deviation < 1e-12


def test_error_decreases_monotonically_on_a_mismatched_actual_plant(example_loop, example_signals):
    # Actual plant: 30 % more gain and a slower first pole than the model. The certificate
    # recomputed for the actual loop is monotone, so every trial must reduce the error norm.
    t, r, v = example_signals
    actual_plant = from_transfer_function([2.34], from_roots([-0.8, -2, -9.5]), dt=1.5, continuous=True)
    actual = example_loop.with_plant(actual_plant)
    law = PType(eta=9.2)
    from optilc import certify

    assert certify(law, LearningProblem(loop=actual, samples=60)).convergence.monotone
    history = run(example_loop, law, reference=r, trials=15, actual=actual,
                  disturbances=Disturbances(output=v))
    assert history.actual
    assert np.all(np.diff(history.error_norm) < 0)
    nominal = run(example_loop, law, reference=r, trials=15, disturbances=Disturbances(output=v))
    assert not np.allclose(history.error_norm, nominal.error_norm)


def test_seeded_noise_is_reproducible_and_new_every_trial(example_loop, example_signals):
    t, r, v = example_signals
    noisy = Disturbances(output=v, noise_std=0.01, seed=42)
    first = run(example_loop, PType(eta=9.2), reference=r, trials=3, disturbances=noisy)
    second = run(example_loop, PType(eta=9.2), reference=r, trials=3, disturbances=noisy)
    np.testing.assert_array_equal(first.error_norm, second.error_norm)
    noise = [trial.e - trial.e_measured for trial in first.trials]
    assert not np.allclose(noise[0], noise[1])
    # Sample standard deviation of 4 x 60 draws against the spec's 0.01 (loose: 240 samples).
    assert np.std(np.concatenate(noise)) == pytest.approx(0.01, rel=0.2)


def test_negative_trials_is_an_error(example_loop, example_signals):
    with pytest.raises(SpecError, match="trials: expected a non-negative integer"):
        run(example_loop, PType(eta=1.0), reference=example_signals[1], trials=-1)
