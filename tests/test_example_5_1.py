"""Example 5.1 of [SA] (ILC-NOTES section 8) from designs/example_5_1.yaml."""

from __future__ import annotations

import numpy as np
import pytest

from optilc import LearningProblem, certify, run, spec
from optilc.design.builder import build
from tests.conftest import DESIGNS, zoh_markov

ETA = 9.2
#: h_1 of 1.8/((s+1)(s+2)(s+9.5)) with ZOH at 1.5 s, by scipy (independent of python-control).
H1 = zoh_markov([1.8], np.poly([-1, -2, -9.5]), 1.5, 3)[1]
RATE = 1 - ETA * H1  # theoretical per-trial factor, 1 - 9.2 * 0.0535 in the book


@pytest.fixture(scope="module")
def example():
    design = build(spec.load(DESIGNS / "example_5_1.yaml"))
    history = run(design.loop, design.law, reference=design.reference, trials=design.trials,
                  disturbances=design.disturbances)
    return design, history


def test_spec_is_the_book_example(example):
    design, _ = example
    assert design.trials == 20 and design.t.size == 60 and design.loop.dt == 1.5
    assert H1 == pytest.approx(0.0535, abs=5e-5)  # the book's value


def test_certificate_rate_is_one_minus_eta_h1(example):
    design, _ = example
    certificate = certify(design.law, LearningProblem(loop=design.loop, samples=60))
    assert certificate.spectral_radius == pytest.approx(RATE, rel=1e-9)
    assert certificate.deadbeat_gain == pytest.approx(1 / H1, rel=1e-9)  # 18.7 in the book


def test_per_trial_error_ratio_approaches_the_theoretical_rate(example):
    _, history = example
    # The first learnable sample e(1) depends on u(0) only: its ratio is exactly 1 - eta h_1.
    first = history.e[:, 1, 0]
    np.testing.assert_allclose(first[1:] / first[:-1], RATE, rtol=1e-7)
    # The norm ratio: one Jordan block (triangular Toeplitz H), so it approaches rho slowly,
    # like rho (1 + p / k); over 20 trials it stays within 10 % of rho.
    norms = history.error_norm
    ratios = norms[1:] / norms[:-1]
    np.testing.assert_allclose(ratios, RATE, rtol=0.10)
    geometric = (norms[-1] / norms[0]) ** (1 / 20)
    assert geometric == pytest.approx(RATE, rel=0.06)


def test_feedback_input_vanishes_by_trial_20(example):
    _, history = example
    feedback = history.feedback_norm
    assert feedback[20] < 1e-3 * feedback[0]
    # The feed-forward does all tracking and disturbance cancelling: small final error.
    assert history.error_max[20] < 1e-4
