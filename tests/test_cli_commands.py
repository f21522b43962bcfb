"""The CLI's own commands and options: schema, --help, --strict (exit codes of docs/cli.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from optilc import cli
from optilc.spec import safe_yaml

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


@pytest.mark.parametrize("path", sorted(DESIGNS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_design_validates_against_the_schema(path, capsys):
    import jsonschema

    schema = _schema(capsys)
    document = safe_yaml.parse(path.read_text(encoding="utf-8"), str(path))
    jsonschema.validate(document, schema)  # raises ValidationError with the path of the offending key


def test_the_schema_refuses_an_unknown_key(capsys):
    import jsonschema

    schema = _schema(capsys)
    document = safe_yaml.parse((DESIGNS / "example_5_1.yaml").read_text(encoding="utf-8"), "x")
    document["learning"]["etaa"] = 1
    errors = list(jsonschema.Draft202012Validator(schema).iter_errors(document))
    assert errors, "an unknown key passed the schema"

    def messages(error):
        yield error.message
        for child in error.context or ():
            yield from messages(child)

    # learning is a union over the laws: the p_type branch names the unknown key.
    assert any("'etaa' was unexpected" in m for e in errors for m in messages(e))


def test_help_lists_examples_and_every_exit_code(capsys):
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "examples:" in text and "optilc schema" in text and "--strict" in text
    for code in ("0 ", "1 ", "2 ", "3 ", "130", "143"):
        assert f"\n  {code}" in text


def test_warnings_are_optilc_lines_not_python_warnings(tmp_path, capsys):
    # An open-loop unstable plant (pole at z = 1.05, no feedback): optilc warns, and the CLI prints it as one
    # "optilc: warning:" line, once, without the file:line of Python's warnings module.
    text = """
name: unstable-open-loop
plant: {kind: transfer_function, num: [1], den: [1, -1.05], dt: 0.1}
task: {samples: 30, reference: "1 - exp(-t)"}
learning: {law: p_type, eta: 0.5}
verify: {trials: 2}
"""
    spec = tmp_path / "spec.yaml"
    spec.write_text(text)
    code = cli.main(["design", str(spec), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 0, err
    lines = [line for line in err.splitlines() if "unstable" in line and "warning" in line]
    assert len(lines) == 1 and lines[0].startswith("optilc: warning: "), err
    assert ".py:" not in err and "RuntimeWarning" not in err
