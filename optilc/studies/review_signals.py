"""Measures of simulated trials that the design review reads: observed rate, chatter, alternation."""

from __future__ import annotations

import numpy as np

__all__ = ["alternation", "decay_region", "high_frequency_share", "observed_rate", "stall_point"]

#: The decay is measured while the excess over the floor is above this share of its start.
DECAY_REGION = 0.01


def decay_region(norms: np.ndarray) -> tuple[int, int] | None:
    """``(p, q)``: the trials over which the error decays towards its floor (see :func:`observed_rate`).

    None for fewer than two trials, non-finite norms, or norms that do not decay.
    """
    n = np.asarray(norms, dtype=float)
    if n.size < 2 or not np.all(np.isfinite(n)):
        return None
    peak = int(np.argmax(n))
    excess = n - n[-1]
    if peak == n.size - 1 or excess[peak] <= 0:
        return None
    end = peak + 1
    while end + 1 < n.size - 1 and excess[end + 1] > DECAY_REGION * excess[peak]:
        end += 1
    return peak, end


def observed_rate(norms: np.ndarray) -> float:
    """Measured per-trial decay of the error norm towards its floor.

    With the floor ``f = ||e_K||`` (the last trial) and the excess ``x_k = ||e_k|| - f``, the
    decay region runs from the largest norm ``p`` to the last trial ``q`` whose excess is still
    above ``DECAY_REGION x_p`` (at least one trial after p); the rate is the geometric mean
    ``(x_q / x_p)^(1 / (q - p))``, so a stall at a non-zero limit (Q-filter, bounds, noise) does
    not count as slow decay. The line ``f + x_p rate^(k - p)``, k = p ... q, passes through the
    simulated norms at both ends.

    Parameters
    ----------
    norms : (K+1,) ndarray
        Error 2-norms of trials 0 ... K.

    Returns
    -------
    float
        The rate (below 1 for a decaying error; at least 1 when the last trial is the largest
        or the norms do not decay); NaN for fewer than two trials or non-finite norms.
    """
    n = np.asarray(norms, dtype=float)
    if n.size < 2 or not np.all(np.isfinite(n)):
        return float("nan")
    region = decay_region(n)
    if region is None:
        peak = int(np.argmax(n))
        if peak == n.size - 1:
            return float(n[-1] / n[-2]) if n[-2] > 0 else float("inf")
        return 1.0
    p, q = region
    excess = n - n[-1]
    return float((max(excess[q], 0.0) / excess[p]) ** (1.0 / (q - p)))


def stall_point(norms: np.ndarray, ratio: float) -> int | None:
    """First trial after which the norm no longer falls by more than ``1 - ratio`` per trial.

    Returns the index k of the first trial from which every later ratio ``||e_{j+1}|| / ||e_j||``
    is above ``ratio``, or None when the error is still falling at the last trial.
    """
    n = np.asarray(norms, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = n[1:] / n[:-1]
    if ratios.size == 0 or not ratios[-1] > ratio:
        return None
    k = ratios.size
    while k > 0 and ratios[k - 1] > ratio:
        k -= 1
    return k


def high_frequency_share(signal: np.ndarray) -> float:
    """Share of a signal's energy above half the Nyquist frequency (mean removed, per channel).

    Parameters
    ----------
    signal : (N, channels) ndarray

    Returns
    -------
    float
        ``sum_{f > f_s/4} |U(f)|^2 / sum_{f > 0} |U(f)|^2`` over all channels (one-sided
        spectrum by ``numpy.fft.rfft``); 0 for a constant signal.
    """
    u = np.asarray(signal, dtype=float).reshape(len(signal), -1)
    spectrum = np.abs(np.fft.rfft(u - u.mean(axis=0), axis=0)) ** 2
    frequencies = np.fft.rfftfreq(u.shape[0])  # cycles per sample, Nyquist = 0.5
    total = spectrum[frequencies > 0].sum()
    if not total > 0:
        return 0.0
    return float(spectrum[frequencies > 0.25].sum() / total)


def alternation(signal: np.ndarray) -> float:
    """Share of samples where the slope changes sign: 1 for an input that zig-zags every sample.

    Differences smaller than ``1e-9 max|u|`` count as flat (no sign). A smooth signal gives
    about twice its number of extrema over N; white noise about 2/3.

    Parameters
    ----------
    signal : (N, channels) ndarray

    Returns
    -------
    float
        The largest share over the channels.
    """
    u = np.asarray(signal, dtype=float).reshape(len(signal), -1)
    if u.shape[0] < 3:
        return 0.0
    scale = np.max(np.abs(u), axis=0)
    slope = np.diff(u, axis=0)
    sign = np.where(np.abs(slope) > 1e-9 * np.where(scale > 0, scale, 1.0), np.sign(slope), 0.0)
    flips = (sign[1:] * sign[:-1]) < 0
    return float(np.max(flips.mean(axis=0)))
