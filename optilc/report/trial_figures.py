"""Report figures of the trials: the error norm per trial (:func:`error_norm_figure`) and the
time signals per channel (:func:`tracking_figure`, :func:`inputs_figure`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from optilc.errors import DimensionError
from optilc.report.figure_common import (
    FIGSIZE,
    SERIES_MARKERS,
    _channels,
    _nonempty,
    _vector,
    figure_to_svg,
    outside_legend,
)

#: Height added per extra channel panel, inches.
PANEL_HEIGHT = 2.0
#: Floor substituted for non-positive values on a log axis when no positive value exists.
LOG_FLOOR = 1e-300


# --------------------------------------------------------------------------------------------
# Error norm per trial
# --------------------------------------------------------------------------------------------
def _log_floor(arrays: Sequence[np.ndarray]) -> float:
    """Smallest positive finite value among ``arrays`` divided by 10, or ``LOG_FLOOR``."""
    positive = [a[np.isfinite(a) & (a > 0)] for a in arrays]
    positive = [p for p in positive if p.size]
    if not positive:
        return LOG_FLOOR
    return float(min(p.min() for p in positive)) / 10.0


def _for_log_axis(values: np.ndarray, floor: float) -> np.ndarray:
    """Non-finite values become NaN (a gap); non-positive ones are raised to ``floor``."""
    shown = np.where(np.isfinite(values), values, np.nan)
    return np.where(shown <= 0, floor, shown)


def error_norm_figure(
    series: Mapping[str, np.ndarray],
    *,
    rate: float | None = None,
    rate_label: str = "theory",
    ylabel: str = "error 2-norm",
    lines: Mapping[str, float] | None = None,
    guides: Mapping[str, np.ndarray] | None = None,
) -> str:
    """Per-trial error norms against the trial index, on a logarithmic axis.

    Parameters
    ----------
    series : dict of str to (K+1,) ndarray
        Error norm ``||e_k||`` of trials ``k = 0..K`` (trial 0 first), one entry per curve; the
        lengths may differ.
    rate : float or None
        Predicted contraction factor per trial. If given, the dashed line
        ``||e_0|| * rate**k`` is drawn from the first series' trial-0 value.
    rate_label : str
        Legend prefix of the predicted line: ``"<rate_label>: rate 0.508 per trial"``.
    lines : dict of str to float, optional
        Further geometric lines ``||e_0|| * rate**k`` (legend ``"<label>: 0.508 per trial"``),
        drawn dashed, dotted and dash-dotted in turn: e.g. the certified bound ``sigma``, the
        asymptotic rate ``rho`` and the observed rate. NaN rates are left out.
    guides : dict of str to (K+1,) ndarray, optional
        Further grey lines given point by point (NaN: not drawn there), e.g. the observed rate
        over the trials it was measured on; styled after ``lines``.
    ylabel : str
        Label of the y axis (put the unit here if the norm has one).

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).

    Notes
    -----
    A log axis cannot show zeros (exact convergence) or negative values: these are drawn at
    the smallest positive value shown divided by 10 (``1e-300`` if there is none); NaN and
    infinite norms (a diverged run) are left as gaps.
    """
    _nonempty(series, "series")
    curves = {name: _vector(values, f"series[{name!r}]") for name, values in series.items()}
    first = next(iter(curves.values()))
    trials = max(len(values) for values in curves.values())
    references = {}
    if rate is not None and first.size:
        references[f"{rate_label}: rate {float(rate):.3g} per trial"] = first[0] * float(rate) ** np.arange(trials)
    for label, value in (lines or {}).items():
        if value is not None and np.isfinite(value) and first.size:
            references[f"{label}: {float(value):.3g} per trial"] = first[0] * float(value) ** np.arange(trials)
    for label, values in (guides or {}).items():
        references[label] = np.asarray(values, dtype=float)
    floor = _log_floor(list(curves.values()) + [v[np.isfinite(v)] for v in references.values()])

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    # Simulated and predicted norms often coincide: distinct, hollow markers keep both visible.
    for i, (name, values) in enumerate(curves.items()):
        ax.plot(np.arange(len(values)), _for_log_axis(values, floor),
                marker=SERIES_MARKERS[i % len(SERIES_MARKERS)], markersize=4 + 1.5 * (i > 0),
                fillstyle="full" if i == 0 else "none", linewidth=1.2, label=name)
    for (label, values), style in zip(references.items(), ("--", ":", "-.", (0, (1, 3)))):
        ax.plot(np.arange(values.size), _for_log_axis(values, floor), linestyle=style, color="0.3", label=label)
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial k")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.6)
    ax.grid(True, which="minor", alpha=0.2)
    if len(curves) > 1 or references:
        outside_legend(ax)
    return figure_to_svg(fig)


# --------------------------------------------------------------------------------------------
# Time signals
# --------------------------------------------------------------------------------------------
def _channel_axes(channels: int) -> tuple[Figure, list]:
    """A figure with one stacked axes per channel, sharing the time axis."""
    height = FIGSIZE[1] if channels == 1 else 1.2 + PANEL_HEIGHT * channels
    fig = Figure(figsize=(FIGSIZE[0], height), layout="constrained")
    axes = fig.subplots(channels, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _channel_label(names: Sequence[str] | None, prefix: str, index: int, channels: int) -> str:
    """Label of channel ``index``: the given name, else ``prefix`` (numbered if several)."""
    if names is not None:
        return names[index]
    return prefix if channels == 1 else f"{prefix} {index + 1}"


def _check_names(names: Sequence[str] | None, channels: int, name: str) -> None:
    """Raise if a list of channel names does not have one name per channel."""
    if names is not None and len(names) != channels:
        raise DimensionError(f"{name}: expected {channels} names, got {len(names)}")


#: Time plots draw every sample of trials up to MAX_POINTS samples, and about LONG_TRIAL_POINTS
#: (every k-th sample) of longer ones.
MAX_POINTS = 2000
LONG_TRIAL_POINTS = 1000


def _signals_figure(
    t: np.ndarray,
    signals: Mapping[str, np.ndarray],
    *,
    reference: np.ndarray | None,
    channel_names: Sequence[str] | None,
    prefix: str,
    time_unit: str,
) -> str:
    """Draw sampled signals (N, n) as steps, one panel per channel, optional dashed reference."""
    times = _vector(t, "t")
    arrays = {name: _channels(v, f"signals[{name!r}]", len(times)) for name, v in signals.items()}
    if reference is not None:
        reference = _channels(reference, "reference", len(times))
    widths = {a.shape[1] for a in arrays.values()} | (
        {reference.shape[1]} if reference is not None else set()
    )
    if len(widths) != 1:
        raise DimensionError(f"signals: expected the same number of channels, got {sorted(widths)}")
    channels = widths.pop()
    _check_names(channel_names, channels, "channel_names")

    # Long trials (a robot's 16,001 samples) are drawn at every step-th sample: the SVG stays small
    # and the figure looks the same at its resolution; up to MAX_POINTS samples all are drawn.
    step = 1 if times.size <= MAX_POINTS else int(np.ceil(times.size / LONG_TRIAL_POINTS))
    if step > 1:
        times = times[::step]
        arrays = {name: values[::step] for name, values in arrays.items()}
        reference = None if reference is None else reference[::step]
    fig, axes = _channel_axes(channels)
    for j, ax in enumerate(axes):
        if reference is not None:
            # On top (zorder), so the dashes stay visible over an output that tracks it.
            ax.plot(times, reference[:, j], drawstyle="steps-post", linestyle="--",
                    color="black", linewidth=1.2, zorder=3, label="reference")
        for name, values in arrays.items():
            ax.plot(times, values[:, j], drawstyle="steps-post", linewidth=1.4, label=name)
        ax.set_ylabel(_channel_label(channel_names, prefix, j, channels))
        ax.grid(True, alpha=0.6)
    axes[-1].set_xlabel(f"time [{time_unit}]")
    if len(arrays) + (reference is not None) > 1:
        outside_legend(axes[0])
    return figure_to_svg(fig)


def tracking_figure(
    t: np.ndarray,
    reference: np.ndarray,
    outputs: Mapping[str, np.ndarray],
    *,
    channel_names: list[str] | None = None,
    time_unit: str = "s",
) -> str:
    """Reference and outputs of selected trials against time, one panel per output channel.

    Parameters
    ----------
    t : (N,) ndarray
        Sample times.
    reference : (N, ny) or (N,) ndarray
        Reference r, drawn dashed black.
    outputs : dict of str to (N, ny) or (N,) ndarray
        Outputs to compare, e.g. ``{"trial 0": y0, "trial 20": y20}``.
    channel_names : list of str or None
        One y label per output channel, with its unit (``"position [m]"``); default
        ``"output"`` / ``"output j"``.
    time_unit : str
        Unit of ``t`` for the x label.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).

    Notes
    -----
    Signals are sampled, so they are drawn as zero-order holds (``drawstyle="steps-post"``):
    sample i is held on ``[t_i, t_{i+1})``, and the last sample is a point at ``t_{N-1}``.
    """
    _nonempty(outputs, "outputs")
    return _signals_figure(t, outputs, reference=reference, channel_names=channel_names,
                           prefix="output", time_unit=time_unit)


def inputs_figure(
    t: np.ndarray,
    signals: Mapping[str, np.ndarray],
    *,
    ylabel: str = "input",
    channel_names: list[str] | None = None,
    time_unit: str = "s",
) -> str:
    """Input signals against time, one panel per input channel.

    Parameters
    ----------
    t : (N,) ndarray
        Sample times.
    signals : dict of str to (N, nu) or (N,) ndarray
        Inputs to draw, e.g. ``{"u_ff (final)": u_ff, "u_fb (final)": u_fb}``.
    ylabel : str
        y label, numbered ``"input 1"``, ``"input 2"``, ... when nu > 1.
    channel_names : list of str or None
        One y label per input channel (with its unit); overrides ``ylabel``.
    time_unit : str
        Unit of ``t`` for the x label.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).
    """
    _nonempty(signals, "signals")
    return _signals_figure(t, signals, reference=None, channel_names=channel_names,
                           prefix=ylabel, time_unit=time_unit)
