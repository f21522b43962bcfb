"""The frequency-domain view of an LTI learning law: ``|Q(e^jw) (1 - L(e^jw) P(e^jw))|`` against 1.

For a SISO law whose lifted matrices are Toeplitz (the same filter at every sample: ``p_type``,
``q_filter``, ``previous_feedback``, ``fir``), the trial iteration of a long trial acts on each
frequency by the factor ``Q (1 - L P)``: the ILC convergence theorem in the frequency domain
(ILC-NOTES sections 3-4). ``P(e^jw) = sum_k h_{d+k} e^{-jwk}`` is the symbol of the lifted H with
the delay removed; ``L`` and ``Q`` are the symbols of the law's lifted A and Q, read from their
middle rows. Below 1 at every frequency is the infinite-trial condition; the lifted certificate
is the finite-N proof, and the two are shown side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FrequencyView", "frequency_view"]

#: Frequencies of the view, uniform on [0, pi] rad/sample, both ends included.
POINTS = 512


@dataclass(frozen=True)
class FrequencyView:
    """``|Q (1 - L P)|`` on a frequency grid, for the design model and other plants.

    Attributes
    ----------
    frequencies : (F,) ndarray
        rad/sample, 0 ... pi (``/ dt`` gives rad/s).
    curves : dict of str to (F,) ndarray
        Model label (``"design model"``, ``"drawn plant 1"``, ...) -> ``|Q (1 - L P)|``.
    computed : bool
    reason : str or None
        Why not computed (MIMO, a law that is not a Toeplitz filter, a non-linear loop).
    """

    frequencies: np.ndarray
    curves: dict
    computed: bool
    reason: str | None = None

    @property
    def peak(self) -> dict:
        """Model label -> ``max_w |Q (1 - L P)|``."""
        return {label: float(np.max(values)) for label, values in self.curves.items()}


def _not_computed(reason: str) -> FrequencyView:
    return FrequencyView(np.zeros(0), {}, False, reason)


def frequency_view(law, problem, *, plants=()) -> FrequencyView:
    """The frequency-domain factor of a SISO LTI law on the design loop and on other loops.

    Parameters
    ----------
    law : LearningLaw
        A linear law with ``linear_model(problem)`` (or ``frequency_response`` for ``fir``).
    problem : LearningProblem
        Design loop and trial length.
    plants : sequence of TwoDofLoop
        Further loops (drawn plants) to show with the same law.

    Returns
    -------
    FrequencyView
        Not computed (with the reason) for MIMO loops, non-linear laws or loops, long trials of
        laws other than ``fir``, and laws whose lifted matrices are not Toeplitz away from the
        trial's ends (to 1e-9 of their largest entry). Norm-optimal and constrained laws pass
        that test where their operator ``(H'H + s I)^-1 H'`` is Toeplitz in the middle of the
        trial: their view is that of the interior, not of the samples near the ends.
    """
    from optilc.simulation.problem import LearningProblem

    if (getattr(law, "nonlinear", False) or getattr(law, "energy_certificate", False) or problem.loop.nonlinear
            or not getattr(law, "linear", True)):
        return _not_computed("the law or the loop is not linear")
    if problem.ny != 1 or problem.loop.learned_channels != 1:
        return _not_computed("the loop is MIMO (the view is drawn for SISO laws)")
    symbols = _law_symbols(law, problem)
    if isinstance(symbols, str):
        return _not_computed(symbols)
    delay, learning, q_filter, frequencies = symbols
    curves = {}
    loops = [("design model", problem.loop)] + [(f"drawn plant {i + 1}", loop) for i, loop in enumerate(plants)]
    for label, loop in loops:
        lifted = LearningProblem(loop=loop, samples=problem.samples).lifted(delay)
        taps = lifted.markov_range(delay, lifted.samples)[:, 0, 0]
        plant = np.exp(-1j * np.outer(frequencies, np.arange(taps.size))) @ taps
        curves[label] = np.abs(q_filter * (1.0 - learning * plant))
    return FrequencyView(frequencies, curves, True)


def _law_symbols(law, problem):
    """``(delay, L(e^jw), Q(e^jw), w)``, or the reason there are none."""
    frequencies = np.linspace(0.0, np.pi, POINTS)
    delay = law.init(problem).delay
    if getattr(law, "name", "") == "fir":
        from optilc.analysis.lifted_iteration import q_filter_magnitude

        return delay, law.frequency_response(frequencies), q_filter_magnitude(law, frequencies), frequencies
    from optilc.models.lifted import is_long

    if is_long(problem.lifted(delay)):
        return "the trial is long and the law's lifted matrix is not formed (DESIGN.md numerical rules)"
    linear = law.linear_model(problem)
    from optilc.analysis.lifted_iteration import expand_gain

    lifted = linear.lifted
    A = expand_gain(linear.A, rows=lifted.H.shape[1], cols=lifted.H.shape[0], block=(1, 1))
    learning = _symbol(A, frequencies)
    if learning is None:
        return f"{law.name}'s lifted learning matrix is not Toeplitz (not one filter for every sample)"
    q_filter = 1.0 if linear.Q is None else _symbol(linear.Q, frequencies)
    if q_filter is None:
        return f"{law.name}'s Q-filter matrix is not Toeplitz"
    return delay, learning, q_filter, frequencies


def _symbol(matrix: np.ndarray, frequencies: np.ndarray):
    """The frequency response of a Toeplitz matrix from its middle row, or None when not Toeplitz.

    Row i of a Toeplitz ``M`` holds ``m_{i-c}`` at column c; ``sum_j m_j e^{-jwj}`` is its symbol.
    Toeplitz to 1e-9 of the largest entry, away from the first and last quarter (where a
    zero-phase filter's reflection at the trial's ends may differ).
    """
    M = np.asarray(matrix, dtype=float)
    n = M.shape[0]
    scale = max(float(np.max(np.abs(M))), 1e-300)
    inner = slice(n // 4, n - n // 4)
    if n < 4 or not np.allclose(M[inner, inner][1:, 1:], M[inner, inner][:-1, :-1], atol=1e-9 * scale):
        return None
    middle = n // 2
    lags = middle - np.arange(n)  # column c holds m_{middle - c}
    return np.exp(-1j * np.outer(frequencies, lags)) @ M[middle]
