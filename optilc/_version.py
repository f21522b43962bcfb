"""The optilc version (one place; the package root, the report header and summary.json read it)."""

__version__ = "0.1.0"
