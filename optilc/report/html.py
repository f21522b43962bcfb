"""Render a design report as one self-contained HTML file.

The page is ``templates/report.html.j2`` rendered with Jinja2 (autoescaping on, undefined
variables are errors). It uses inline CSS only and no external resource of any kind: no
``<script>``, no ``<link>``, no web fonts, no images by URL; the only ``http`` strings in the
output are the ``xmlns`` attributes of the inline SVG figures. The file can be archived, mailed
or printed as it is.

Context contract
----------------
``render_html(context)`` takes plain Python data (str, int, float, bool, None, lists, dicts);
every key below is required (a missing one raises :class:`jinja2.UndefinedError`)::

    {
      "title": str,                          # <title> and top heading
      "header": {
        "optilc_version": str,
        "date": str,                         # e.g. ISO 8601, as it should be shown
        "spec_name": str,
        "spec_sha256": str,                  # hex digest of the spec file's bytes
        "spec_path": str,
        "libraries": {name: version_str},    # shown in a collapsible <details>, in dict order
        "spec_text": str,                    # the spec's YAML, shown collapsed
      },
      "timings": [[str, str]],               # run times: with the date, what differs between runs
      "review": None | {                     # the verdict box at the top (None: "not reviewed")
        "verdict": "accept" | "warn" | "reject", "word": str, "meaning": str,
        "deciding": [str],                   # the one or two findings that decide it
      },
      "summary_line": str,                   # what is proven and what the trials did
      "sections": [                          # shown in order, each linked from the contents
        {
          "id": str,                         # HTML anchor, unique in the page
          "title": str,
          "paragraphs": [str],               # plain text
          "tables": [{"caption": str, "columns": [str],
                      "rows": [[str | float | int | bool | None]]}],
          "figures": [{"title": str, "svg": str, "caption": str}],
          "notes": [str],                    # warnings and caveats, shown highlighted
        },
      ],
    }

Every string is HTML-escaped, except the ``svg`` of a figure, which is inserted as markup. It
must therefore come from :mod:`optilc.report.figures` (or be equally trusted), never from a
spec or other user input; :func:`trusted_svg` rejects markup that does not look like such a
figure (scripts, event handlers, ``foreignObject``, external links), as a safety net and not
as a sanitiser.

Table cells are formatted by :func:`format_cell`: floats to 4 significant digits
(``0.508166`` -> ``0.5082``), ``None`` as an em dash, booleans as ``yes``/``no``.
"""

from __future__ import annotations

import functools
import numbers
import re
from typing import Any

import jinja2
import numpy as np
from markupsafe import Markup

__all__ = ["TEMPLATE", "format_cell", "render_html", "trusted_svg"]

#: Template file, inside the package directory ``optilc/report/templates``.
TEMPLATE = "report.html.j2"
#: Shown in a table cell whose value is None (missing or not applicable).
MISSING = "\u2014"

_XMLNS = re.compile(r'\sxmlns(:\w+)?="[^"]*"')
_FORBIDDEN_IN_SVG = re.compile(
    r"<\s*script|<\s*foreignObject|<\s*iframe|<[^>]*\son\w+\s*=|javascript:|http"
    r"""|href\s*=\s*["'](?!#)|url\(\s*(?!#)""",
    re.IGNORECASE,
)


def format_cell(value: Any) -> str:
    """Text of one table cell.

    Parameters
    ----------
    value : str, int, float, bool or None
        Cell value; numpy scalars are accepted like their Python counterparts.

    Returns
    -------
    str
        ``"yes"``/``"no"`` for booleans, an em dash for None, ``f"{value:.4g}"`` for real
        floats, ``str(value)`` otherwise (integers are shown in full).
    """
    if isinstance(value, jinja2.Undefined):
        str(value)  # StrictUndefined raises here, naming the missing key
    if value is None:
        return MISSING
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return f"{float(value):.4g}"
    return str(value)


def trusted_svg(value: Any) -> Markup:
    """Mark an SVG string from :mod:`optilc.report.figures` as safe to insert unescaped.

    Parameters
    ----------
    value : str
        ``<svg ...>...</svg>`` markup.

    Returns
    -------
    markupsafe.Markup
        The same markup, exempt from autoescaping.

    Raises
    ------
    ValueError
        If the string is not a bare ``<svg>`` element, or holds a script, an event handler,
        ``foreignObject``, an iframe or a URL outside the ``xmlns`` attributes. This is a guard
        against mistakes, not a sanitiser for untrusted input.
    """
    text = str(value).strip()  # StrictUndefined raises here for a missing "svg"
    if not (text.startswith("<svg") and text.endswith("</svg>")):
        raise ValueError(
            f"figure svg: expected markup from optilc.report.figures starting with '<svg', "
            f"got {text[:40]!r}"
        )
    found = _FORBIDDEN_IN_SVG.search(_XMLNS.sub("", text))
    if found:
        raise ValueError(
            f"figure svg: expected a self-contained drawing, found {found.group(0)[-60:]!r}; "
            "only SVG from optilc.report.figures may be inserted"
        )
    return Markup(text)


@functools.lru_cache(maxsize=1)
def _environment() -> jinja2.Environment:
    """The Jinja2 environment, loading templates from the installed package."""
    environment = jinja2.Environment(
        loader=jinja2.PackageLoader("optilc", "report/templates"),
        autoescape=jinja2.select_autoescape(
            enabled_extensions=("html", "htm", "xml", "html.j2"), default=True
        ),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    environment.filters["cell"] = format_cell
    environment.filters["svg"] = trusted_svg
    return environment


def render_html(context: dict[str, Any], *, template: str = TEMPLATE) -> str:
    """Render the report page.

    Parameters
    ----------
    context : dict
        Report content, see the module docstring for the keys.
    template : str
        Template file in ``optilc/report/templates``.

    Returns
    -------
    str
        A complete, self-contained HTML5 document (UTF-8 text).

    Raises
    ------
    jinja2.UndefinedError
        If a key of the contract is missing, e.g. ``'dict object' has no attribute
        'spec_sha256'``.
    ValueError
        If a figure's ``svg`` is not trusted figure markup (see :func:`trusted_svg`).
    """
    return _environment().get_template(template).render(**context)
