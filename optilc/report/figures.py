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

from optilc.report.figure_common import FIGSIZE as FIGSIZE
from optilc.report.figure_common import SERIES_MARKERS as SERIES_MARKERS
from optilc.report.figure_common import SVG_RC as SVG_RC
from optilc.report.figure_common import figure_to_svg
from optilc.report.study_figures import EIGENVALUE_RTOL as EIGENVALUE_RTOL
from optilc.report.study_figures import MAX_MULTIPLICITY_LABELS as MAX_MULTIPLICITY_LABELS
from optilc.report.study_figures import (
    delay_sweep_figure,
    eigenvalue_figure,
    gain_sweep_figure,
    group_eigenvalues,
    markov_estimate_figure,
    rate_bars_figure,
    variance_profile_figure,
)
from optilc.report.study_figures import gain_trace_figure as gain_trace_figure
from optilc.report.trial_figures import LOG_FLOOR as LOG_FLOOR
from optilc.report.trial_figures import PANEL_HEIGHT as PANEL_HEIGHT
from optilc.report.trial_figures import error_norm_figure, inputs_figure, tracking_figure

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
