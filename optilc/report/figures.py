"""Report figures: matplotlib drawings returned as inline SVG strings.

Every function builds its own :class:`matplotlib.figure.Figure` (never ``pyplot``), so nothing
leaks between calls, no global state or backend is changed and no display is needed. The SVG is
rendered under ``rc_context({"svg.hashsalt": "optilc", "svg.fonttype": "none"})`` without a date,
so the same call gives the same string byte for byte, and text stays text (searchable, no glyph
paths). :func:`figure_to_svg` then makes the markup fit to paste inline into HTML:

- the XML declaration, the DOCTYPE and the ``<metadata>`` block (which carries links to
  matplotlib.org, purl.org and creativecommons.org) are removed, so the only URLs left are the
  ``xmlns`` namespace attributes of the root element;
- every ``id`` (and each ``url(#...)`` / ``href="#..."`` reference to it) is prefixed with a tag
  derived from the figure's own content, so several figures on one page do not collide on
  matplotlib's ``figure_1``, ``axes_1``, ... ids.

The figures draw plain data (arrays from the ``History`` or the convergence analysis), never a
controller object (STYLE.md, Structure).
"""

from __future__ import annotations

import hashlib
import io
import re
from collections.abc import Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from optilc.errors import DimensionError

__all__ = [
    "delay_sweep_figure",
    "eigenvalue_figure",
    "error_norm_figure",
    "figure_to_svg",
    "gain_sweep_figure",
    "group_eigenvalues",
    "inputs_figure",
    "markov_estimate_figure",
    "rate_bars_figure",
    "tracking_figure",
    "variance_profile_figure",
]

#: Size of a single-panel figure, inches (width, height).
FIGSIZE = (6.4, 3.6)
#: Height added per extra channel panel, inches.
PANEL_HEIGHT = 2.0
#: Options under which figures are saved: stable ids, text as <text>.
SVG_RC = {"svg.hashsalt": "optilc", "svg.fonttype": "none"}
#: Markers of successive error-norm series (the first filled, the others hollow).
SERIES_MARKERS = ("o", "s", "^", "D", "v", "P")
#: Floor substituted for non-positive values on a log axis when no positive value exists.
LOG_FLOOR = 1e-300
#: Relative distance under which two eigenvalues count as one (multiplicity annotation).
EIGENVALUE_RTOL = 1e-9
#: At most this many multiplicity labels are drawn (the largest clusters), to stay readable.
MAX_MULTIPLICITY_LABELS = 12

_XML_DECLARATION = re.compile(r"<\?xml[^>]*\?>\s*")
_DOCTYPE = re.compile(r"<!DOCTYPE[^>]*>\s*", re.IGNORECASE)
_METADATA = re.compile(r"\s*<metadata>.*?</metadata>", re.DOTALL)
_ID = re.compile(r'\bid="([^"]+)"')
_ID_OR_REFERENCE = re.compile(r'(\bid="|url\(#|href="#)([^")]+)')


# --------------------------------------------------------------------------------------------
# SVG output
# --------------------------------------------------------------------------------------------
def figure_to_svg(fig: Figure) -> str:
    """Render a figure as SVG markup to paste inline into an HTML page.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure; it is not modified.

    Returns
    -------
    str
        ``<svg ...>...</svg>`` without XML declaration, DOCTYPE or ``<metadata>``; the only
        ``http`` substrings are the ``xmlns`` attributes. Element ids are prefixed with a tag
        derived from the content, so the result is deterministic and unique per drawing.
    """
    buffer = io.StringIO()
    with matplotlib.rc_context(SVG_RC):
        fig.savefig(buffer, format="svg", metadata={"Date": None})
    svg = _XML_DECLARATION.sub("", buffer.getvalue())
    svg = _DOCTYPE.sub("", svg)
    svg = _METADATA.sub("", svg)
    return _prefix_ids(svg.strip())


def _prefix_ids(svg: str) -> str:
    """Prefix every element id and every local reference to it with a content-derived tag."""
    ids = set(_ID.findall(svg))
    tag = "f" + hashlib.sha256(svg.encode("utf-8")).hexdigest()[:8] + "-"

    def rename(match: re.Match[str]) -> str:
        opening, name = match.groups()
        return opening + tag + name if name in ids else match.group(0)

    return _ID_OR_REFERENCE.sub(rename, svg)


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------
def _nonempty(mapping: Mapping[str, object], name: str) -> None:
    """Raise if a dict of series is empty."""
    if len(mapping) == 0:
        raise ValueError(f"{name}: expected at least one series, got an empty dict")


def _vector(values: object, name: str) -> np.ndarray:
    """Return ``values`` as a float (n,) array, or raise with the shape found."""
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise DimensionError(f"{name}: expected a 1-D array, got shape {array.shape}")
    return array


def _channels(values: object, name: str, rows: int) -> np.ndarray:
    """Return a signal as a float (rows, n) array; a (rows,) vector counts as one channel."""
    array = np.asarray(values, dtype=float)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] != rows:
        raise DimensionError(
            f"{name}: expected shape ({rows}, n) to match the time vector, got {array.shape}"
        )
    if array.shape[1] < 1:
        raise DimensionError(f"{name}: expected at least one channel, got shape {array.shape}")
    return array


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
    predicted = None
    if rate is not None and first.size:
        predicted = first[0] * float(rate) ** np.arange(trials)
    floor = _log_floor(list(curves.values()) + ([predicted] if predicted is not None else []))

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    # Simulated and predicted norms often coincide: distinct, hollow markers keep both visible.
    for i, (name, values) in enumerate(curves.items()):
        ax.plot(np.arange(len(values)), _for_log_axis(values, floor),
                marker=SERIES_MARKERS[i % len(SERIES_MARKERS)], markersize=4 + 1.5 * (i > 0),
                fillstyle="full" if i == 0 else "none", linewidth=1.2, label=name)
    if predicted is not None:
        ax.plot(np.arange(trials), _for_log_axis(predicted, floor), linestyle="--",
                color="0.3", label=f"{rate_label}: rate {float(rate):.3g} per trial")
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial k")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.6)
    ax.grid(True, which="minor", alpha=0.2)
    if len(curves) > 1 or predicted is not None:
        ax.legend()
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
        axes[0].legend(loc="best")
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


# --------------------------------------------------------------------------------------------
# Eigenvalues
# --------------------------------------------------------------------------------------------
def group_eigenvalues(
    eigenvalues: np.ndarray, *, rtol: float = EIGENVALUE_RTOL
) -> tuple[np.ndarray, np.ndarray]:
    """Merge eigenvalues that coincide to a relative tolerance.

    Parameters
    ----------
    eigenvalues : (n,) complex ndarray
        Eigenvalues, finite.
    rtol : float
        Two eigenvalues are one if ``|l_i - l_j| <= rtol * max(|l|)``.

    Returns
    -------
    centres : (m,) complex ndarray
        Mean of each group, ordered by first appearance.
    counts : (m,) int ndarray
        Multiplicity of each group.
    """
    values = np.asarray(eigenvalues, dtype=complex).ravel()
    tolerance = rtol * (float(np.max(np.abs(values))) if values.size else 0.0)
    unassigned = np.ones(values.size, dtype=bool)
    centres, counts = [], []
    # One vectorised pass per group: fast for the few distinct values of a Toeplitz lifting.
    for i in range(values.size):
        if not unassigned[i]:
            continue
        members = unassigned & (np.abs(values - values[i]) <= tolerance)
        unassigned &= ~members
        centres.append(values[members].mean())
        counts.append(int(members.sum()))
    return np.array(centres, dtype=complex), np.array(counts, dtype=int)


def eigenvalue_figure(
    eigenvalues: np.ndarray,
    *,
    title: str = "eigenvalues of the iteration matrix",
) -> str:
    """Eigenvalues in the complex plane with the unit circle (the stability boundary).

    Parameters
    ----------
    eigenvalues : (n,) complex ndarray
        Eigenvalues of the trial-domain iteration matrix M; learning converges iff all lie
        strictly inside the unit circle, ``rho(M) < 1``.
    title : str
        Axes title.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).

    Notes
    -----
    Eigenvalues within ``1e-9 * max|l|`` of each other are drawn as one marker labelled with
    the multiplicity (``"x59"``). Pass exact eigenvalues (read from the diagonal blocks of a
    block-triangular M): a general eigensolver spreads an N-fold eigenvalue of a Jordan block
    on a circle of radius about ``eps**(1/N)``, which this grouping cannot undo.
    """
    values = np.asarray(eigenvalues, dtype=complex).ravel()
    if not np.all(np.isfinite(values)):
        raise ValueError("eigenvalues: expected finite values, got NaN or inf")
    centres, counts = group_eigenvalues(values)

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    angle = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(np.cos(angle), np.sin(angle), color="0.4", linewidth=1.0, label="unit circle")
    if values.size:
        rho = float(np.max(np.abs(values)))
        ax.plot(rho * np.cos(angle), rho * np.sin(angle), color="tab:orange", linestyle=":",
                linewidth=1.0, label=f"spectral radius {rho:.4g}")
        ax.plot(centres.real, centres.imag, linestyle="none", marker="x", markersize=7,
                markeredgewidth=1.5, color="tab:blue", label=f"eigenvalues (n = {values.size})")
        _label_multiplicities(ax, centres, counts)
    reach = 1.15 * max(1.0, float(np.max(np.abs(values))) if values.size else 1.0)
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal", adjustable="box")
    ax.axhline(0.0, color="0.7", linewidth=0.6)
    ax.axvline(0.0, color="0.7", linewidth=0.6)
    ax.set_xlabel("real part")
    ax.set_ylabel("imaginary part")
    ax.set_title(title)
    ax.grid(True, alpha=0.4)
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize="small")
    return figure_to_svg(fig)


def _label_multiplicities(ax, centres: np.ndarray, counts: np.ndarray) -> None:
    """Write ``xm`` next to each repeated eigenvalue, the largest groups first."""
    order = np.argsort(-counts, kind="stable")[:MAX_MULTIPLICITY_LABELS]
    for index in order:
        if counts[index] > 1:
            centre = centres[index]
            ax.annotate(f"\u00d7{counts[index]}", (centre.real, centre.imag),
                        xytext=(6, 6), textcoords="offset points", fontsize=9, color="tab:blue")


# --------------------------------------------------------------------------------------------
# Gain sweep
# --------------------------------------------------------------------------------------------
def gain_sweep_figure(
    gains: np.ndarray,
    curves: Mapping[str, np.ndarray],
    *,
    xlabel: str = "learning gain eta",
    marks: Mapping[str, float] | None = None,
    ylabel: str = "contraction factor per trial",
) -> str:
    """Convergence measures against the learning gain, with the bound 1 and marked gains.

    Parameters
    ----------
    gains : (G,) ndarray
        Swept learning gains.
    curves : dict of str to (G,) ndarray
        Measure per gain, e.g. ``{"spectral radius": rho, "max singular value": sigma}``;
        below 1 means asymptotic (rho) or monotonic (sigma) convergence.
    xlabel : str
        x label.
    marks : dict of str to float or None
        Gains to mark with dotted vertical lines, e.g. ``{"design eta": 9.2, "deadbeat": 18.7}``.
    ylabel : str
        y label.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).
    """
    _nonempty(curves, "curves")
    x = _vector(gains, "gains")
    arrays = {name: _vector(values, f"curves[{name!r}]") for name, values in curves.items()}
    for name, values in arrays.items():
        if values.shape != x.shape:
            raise DimensionError(
                f"curves[{name!r}]: expected shape {x.shape} to match gains, got {values.shape}"
            )

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    for name, values in arrays.items():
        ax.plot(x, np.where(np.isfinite(values), values, np.nan), linewidth=1.5, label=name)
    ax.axhline(1.0, color="black", linewidth=1.0, linestyle="--", label="1 (convergence bound)")
    mark_colors = ["tab:red", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive"]
    for i, (name, gain) in enumerate((marks or {}).items()):
        ax.axvline(float(gain), color=mark_colors[i % len(mark_colors)], linestyle=":",
                   linewidth=1.5, label=f"{name} = {float(gain):.4g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.6)
    ax.legend(loc="best", fontsize="small")
    return figure_to_svg(fig)


def rate_bars_figure(labels: Sequence[str], curves: Mapping[str, np.ndarray], *,
                     ylabel: str = "contraction factor per trial") -> str:
    """Grouped bars of per-plant convergence factors, with the convergence bound at 1.

    Parameters
    ----------
    labels : sequence of str
        One label per plant (x axis), e.g. ``["design", "plant 1", ...]``.
    curves : dict of str to (P,) ndarray
        Factors per plant, e.g. ``{"spectral radius": rho, "max singular value": sigma}``.
    ylabel : str
        y axis label.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).
    """
    _nonempty(curves, "curves")
    values = {name: _vector(v, f"curves[{name!r}]") for name, v in curves.items()}
    for name, v in values.items():
        if v.size != len(labels):
            raise DimensionError(f"curves[{name!r}]: expected {len(labels)} values (one per label), got {v.size}")
    fig = Figure(figsize=(FIGSIZE[0], FIGSIZE[1] + 0.4), layout="constrained")
    ax = fig.add_subplot()
    positions = np.arange(len(labels))
    width = 0.8 / len(values)
    for i, (name, v) in enumerate(values.items()):
        ax.bar(positions + (i - (len(values) - 1) / 2) * width, v, width=width, label=name)
    ax.axhline(1.0, color="black", linestyle="--", linewidth=1.0, label="1 (convergence bound)")
    ax.set_xticks(positions, list(labels), rotation=30, ha="right", fontsize="small")
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.6)
    ax.legend(fontsize="small")
    return figure_to_svg(fig)


# --------------------------------------------------------------------------------------------
# Studies (delay study, Monte Carlo noise study)
# --------------------------------------------------------------------------------------------
def delay_sweep_figure(
    gains: np.ndarray,
    spectral_radius: Mapping[str, np.ndarray],
    max_singular_value: Mapping[str, np.ndarray],
    *,
    ranges: Mapping[str, tuple[tuple[float, float] | None, tuple[float, float] | None]] | None = None,
    marks: Mapping[str, float] | None = None,
    log_gains: bool = False,
) -> str:
    """rho and ||.||_2 of ``I - eta H'`` against eta, one curve per assumed delay, two panels.

    Parameters
    ----------
    gains : (G,) ndarray
        Swept gains.
    spectral_radius, max_singular_value : dict of str to (G,) ndarray
        One curve per assumed delay (same keys, e.g. ``"d = 3"``), on log y axes.
    ranges : dict of str to ((low, high) or None, (low, high) or None), optional
        Per key, the admissible ranges (``rho < 1``, ``||.||_2 < 1``), drawn as bars in the
        curve's colour just above the bound 1 of the matching panel.
    marks : dict of str to float, optional
        Gains marked with dotted vertical lines in both panels.
    log_gains : bool
        Logarithmic gain axis.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).
    """
    _nonempty(spectral_radius, "spectral_radius")
    x = _vector(gains, "gains")
    panels = (("spectral radius rho(I - eta H')", spectral_radius, 0),
              ("max singular value ||I - eta H'||_2", max_singular_value, 1))
    fig = Figure(figsize=(FIGSIZE[0], 2 * FIGSIZE[1]), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    colors = [f"C{i}" for i in range(10)]
    for ax, (label, curves, which) in zip(axes, panels):
        for i, (name, values) in enumerate(curves.items()):
            values = _vector(values, f"curves[{name!r}]")
            if values.shape != x.shape:
                raise DimensionError(f"curves[{name!r}]: expected shape {x.shape} to match gains, got {values.shape}")
            color = colors[i % len(colors)]
            ax.plot(x, np.where(np.isfinite(values) & (values > 0), values, np.nan), color=color, linewidth=1.4,
                    label=name)
            span = (ranges or {}).get(name, (None, None))[which]
            if span is not None:
                ax.plot(list(span), [1.0 * 1.08 ** (i + 1)] * 2, color=color, linewidth=4, alpha=0.6,
                        solid_capstyle="butt")
        ax.axhline(1.0, color="black", linewidth=1.0, linestyle="--")
        for j, (name, gain) in enumerate((marks or {}).items()):
            ax.axvline(float(gain), color="0.4", linestyle=":", linewidth=1.2,
                       label=f"{name} = {float(gain):.4g}" if which == 0 else None)
        ax.set_yscale("log")
        ax.set_ylabel(label, fontsize="small")
        ax.grid(True, which="major", alpha=0.6)
        if log_gains:
            ax.set_xscale("log")
    axes[0].legend(fontsize="small", loc="best")
    axes[1].set_xlabel("learning gain eta (bars: admissible range of each delay)")
    return figure_to_svg(fig)


def variance_profile_figure(
    times: np.ndarray,
    measured: Mapping[str, np.ndarray],
    predicted: np.ndarray,
    *,
    band: tuple[np.ndarray, np.ndarray] | None = None,
    stationary: np.ndarray | None = None,
    ylabel: str = "error variance",
) -> str:
    """Per-sample variance profiles of Monte Carlo runs against the predicted ``diag(Sigma)``.

    Parameters
    ----------
    times : (n,) ndarray
        Window sample times, s.
    measured : dict of str to (n,) ndarray
        Monte Carlo estimates (drawn as markers).
    predicted : (n,) ndarray
        Predicted variance (line).
    band : ((n,) ndarray, (n,) ndarray), optional
        Band in which the estimate should fall if the prediction is right (shaded).
    stationary : (n,) ndarray, optional
        Stationary prediction (dashed).
    ylabel : str

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).
    """
    _nonempty(measured, "measured")
    t = _vector(times, "times")
    arrays = {"predicted": predicted, **{f"measured[{name!r}]": v for name, v in measured.items()}}
    if band is not None:
        arrays.update({"band[0]": band[0], "band[1]": band[1]})
    if stationary is not None:
        arrays["stationary"] = stationary
    for name, values in arrays.items():
        if _vector(values, name).shape != t.shape:
            raise DimensionError(f"{name}: expected shape {t.shape} to match times, got {np.shape(values)}")
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    if band is not None:
        ax.fill_between(t, _vector(band[0], "band[0]"), _vector(band[1], "band[1]"), color="C0", alpha=0.2,
                        label="band of the estimate if the prediction holds")
    ax.plot(t, _vector(predicted, "predicted"), color="C0", linewidth=1.5, label="predicted diag(Sigma)")
    if stationary is not None:
        ax.plot(t, _vector(stationary, "stationary"), color="0.3", linestyle="--", linewidth=1.0,
                label="stationary prediction")
    for i, (name, values) in enumerate(measured.items()):
        ax.plot(t, _vector(values, f"measured[{name!r}]"), linestyle="none",
                marker=SERIES_MARKERS[i % len(SERIES_MARKERS)], markersize=3.5, fillstyle="none",
                color=f"C{i + 1}", label=name)
    ax.set_xlabel("time t, s")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.6)
    ax.legend(fontsize="small")
    return figure_to_svg(fig)


# --------------------------------------------------------------------------------------------
# Non-linear plants
# --------------------------------------------------------------------------------------------


def gain_trace_figure(curves: Mapping[str, np.ndarray], *, low: float, high: float) -> str:
    """Instantaneous gain g(t) per trial against the sample index, with its sampled bounds.

    Parameters
    ----------
    curves : dict of str to (n,) ndarray
        ``g(t)`` along each trial, t = 0 .. n-1 (one entry per trial).
    low, high : float
        The bounds ``g_l`` and ``g_h`` drawn as horizontal lines.

    Returns
    -------
    str
        Inline SVG markup.
    """
    _nonempty(curves, "curves")
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    shown = list(curves.items())
    if len(shown) > 6:  # first, a few in between, last: a dozen curves would hide each other
        picks = sorted(set(np.linspace(0, len(shown) - 1, 6).round().astype(int)))
        shown = [shown[i] for i in picks]
    for name, values in shown:
        values = _vector(values, f"curves[{name!r}]")
        ax.plot(np.arange(values.size), values, linewidth=1.1, label=name)
    for value, label in ((low, "g_l"), (high, "g_h")):
        ax.axhline(value, color="0.3", linestyle="--", linewidth=0.9)
        ax.annotate(f"{label} = {value:.4g}", (0, value), xytext=(4, 3), textcoords="offset points",
                    fontsize="small", color="0.3")
    ax.axhline(0.0, color="black", linewidth=0.6)
    ax.set_xlabel("sample t")
    ax.set_ylabel("g(t) = dy(t+m)/du_ff(t)")
    ax.grid(True, alpha=0.5)
    ax.legend(fontsize="small")
    return figure_to_svg(fig)


def markov_estimate_figure(
    true: np.ndarray,
    estimate: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    *,
    threshold: np.ndarray | None = None,
) -> str:
    """Estimated Markov parameters with their intervals against the true ones (SISO).

    Parameters
    ----------
    true, estimate, low, high : (K,) ndarray
        ``h_k`` of the system, its estimate and the interval ends, for ``k = 0 .. K-1``.
    threshold : (K,) ndarray, optional
        Significance threshold ``z se``: drawn as a band around 0.

    Returns
    -------
    str
        Inline SVG markup (see :func:`figure_to_svg`).
    """
    h = _vector(true, "true")
    e = _vector(estimate, "estimate")
    lo, hi = _vector(low, "low"), _vector(high, "high")
    k = np.arange(h.size)
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    if threshold is not None:
        band = _vector(threshold, "threshold")
        ax.fill_between(k, -band, band, color="0.85", step="mid", label="significance threshold +/- z se")
    ax.errorbar(k, e, yerr=[e - lo, hi - e], fmt="o", markersize=4, capsize=3, color="C0",
                label="estimate and interval")
    ax.plot(k, h, linestyle="none", marker="x", markersize=6, color="C3", label="true h_k")
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("lag k")
    ax.set_ylabel("Markov parameter h_k")
    ax.grid(True, alpha=0.6)
    ax.legend(fontsize="small")
    return figure_to_svg(fig)
