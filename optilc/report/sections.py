"""The plain-data section of a report: what every section builder returns and the HTML renders."""

from __future__ import annotations

__all__ = ["section"]


def section(id_: str, title: str, *, paragraphs=(), tables=(), figures=(), notes=()) -> dict:
    """One report section as plain data.

    Parameters
    ----------
    id_ : str
        HTML anchor of the section.
    title : str
    paragraphs, notes : sequence of str
    tables : sequence of dict
        ``{"caption", "header", "rows"}``.
    figures : sequence of dict
        ``{"id", "title", "svg", "caption"}``; each names the model it belongs to.
    """
    return {"id": id_, "title": title, "paragraphs": list(paragraphs), "tables": list(tables),
            "figures": list(figures), "notes": list(notes)}
