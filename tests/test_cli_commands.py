"""The CLI's own commands and options: schema, --help, --strict (exit codes of docs/cli.md)."""

from __future__ import annotations

import json
from pathlib import Path

from optilc import cli

DESIGNS = Path(__file__).resolve().parents[1] / "designs"


def _schema(capsys) -> dict:
    assert cli.main(["schema"]) == 0
    return json.loads(capsys.readouterr().out)


def test_schema_is_the_pydantic_schema_without_loader_fields(capsys):
    schema = _schema(capsys)
    assert schema["title"] == "optilc design spec"
    assert {"name", "plant", "task", "learning", "verify"} <= set(schema["properties"])
    assert not {"source_path", "sha256"} & set(schema["properties"])
    assert set(schema["required"]) == {"name", "plant", "task", "learning"}


def test_help_lists_examples_and_every_exit_code(capsys):
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "examples:" in text and "optilc schema" in text and "--strict" in text
    for code in ("0 ", "1 ", "2 ", "3 ", "130", "143"):
        assert f"\n  {code}" in text
