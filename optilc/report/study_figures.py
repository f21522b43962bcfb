"""Report figures of certificates and studies: eigenvalues of the lifted iteration, gain
sweeps and robust-rate bars, the delay sweep and the Monte Carlo variance profile, and the
gain trace and Markov estimate of non-linear plants and identification."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from optilc.errors import DimensionError
from optilc.report.figure_common import FIGSIZE, SERIES_MARKERS, _nonempty, _vector, figure_to_svg, outside_legend

#: Relative distance under which two eigenvalues count as one (multiplicity annotation).
EIGENVALUE_RTOL = 1e-9
#: At most this many multiplicity labels are drawn (the largest clusters), to stay readable.
MAX_MULTIPLICITY_LABELS = 12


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
    outside_legend(ax)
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
    outside_legend(axes[0])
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
