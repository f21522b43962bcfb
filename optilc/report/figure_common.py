"""What every report figure shares: the figure size, SVG options and series markers,
:func:`figure_to_svg` (deterministic inline SVG, module docstring of
:mod:`optilc.report.figures`) and the checks of the arrays the figures draw."""

from __future__ import annotations

import hashlib
import io
import re
from collections.abc import Mapping

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from optilc.errors import DimensionError

#: Size of a single-panel figure, inches (width, height).
FIGSIZE = (6.4, 3.6)
#: Options under which figures are saved: stable ids, text as <text>.
SVG_RC = {"svg.hashsalt": "optilc", "svg.fonttype": "none"}
#: Markers of successive error-norm series (the first filled, the others hollow).
SERIES_MARKERS = ("o", "s", "^", "D", "v", "P")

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
def outside_legend(ax, **options) -> None:
    """The axes' legend below the figure's axes, in two columns, so it never covers a curve.

    It is a figure legend placed ``outside lower center`` (constrained layout makes room for it
    and the figure keeps its width); ``options`` go to ``Figure.legend``.
    """
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    columns = options.pop("ncol", 1 if max(len(label) for label in labels) > 38 else 2)
    ax.figure.legend(handles, labels, loc="outside lower center", ncol=columns,
                     fontsize=options.pop("fontsize", "small"), frameon=False, **options)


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
