"""docs/spec.md against the code: its YAML blocks validate, and it documents every key.

Markers in docs/spec.md, HTML comments on the lines just before a fenced block:

- no marker, block has a top-level ``name``: a complete spec; it must load and build.
- ``<!-- snippet: KEY.PATH -->``: the block is the value of that (dotted) key; the test puts
  it into designs/example_5_1.yaml at that key and validates the result.
- ``<!-- snippet -->``: the block is a mapping of top-level keys, merged over the example.
- ``<!-- error: REGEX -->``: the (complete or snippet) spec must raise SpecError matching REGEX
  (``re.search``) from ``optilc.spec.loads`` or ``optilc.design.build``.
- ``<!-- file: NAME -->``: the block is a file (e.g. CSV) written beside the spec before any
  block is checked, so CSV paths in the blocks resolve.

Every ```yaml block must be checkable: a complete spec or marked as a snippet.
"""

from __future__ import annotations

import re
import typing
from pathlib import Path

import pytest
import yaml

from optilc import design, spec
from optilc.errors import SpecError
from optilc.spec import expressions as expr

REPO = Path(__file__).resolve().parents[1]
SPEC_DOC = REPO / "docs" / "spec.md"
EXAMPLE = REPO / "designs" / "example_5_1.yaml"

_FENCE = re.compile(r"^```(\w*)\s*$")
_MARKER = re.compile(r"^<!--\s*(snippet|error|file)\s*(?::\s*(.*?))?\s*-->$")


def _blocks(text: str) -> list[dict]:
    """Fenced blocks of a markdown text, each with its language, body, line and markers."""
    lines = text.splitlines()
    blocks, i = [], 0
    while i < len(lines):
        opening = _FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        start = i
        end = next(j for j in range(i + 1, len(lines)) if lines[j].strip() == "```")
        markers, j = {}, start - 1
        while j >= 0 and (match := _MARKER.match(lines[j].strip())):  # directly above the fence
            markers.setdefault(match.group(1), match.group(2) or "")
            j -= 1
        blocks.append({"lang": opening.group(1), "body": "\n".join(lines[start + 1:end]) + "\n",
                       "line": start + 1, "markers": markers})
        i = end + 1
    return blocks


BLOCKS = _blocks(SPEC_DOC.read_text(encoding="utf-8"))
YAML_BLOCKS = [b for b in BLOCKS if b["lang"] == "yaml"]
FILE_BLOCKS = [b for b in BLOCKS if "file" in b["markers"]]


@pytest.fixture(scope="module")
def spec_dir(tmp_path_factory) -> Path:
    """A directory standing for the spec's own, holding the files the page shows."""
    directory = tmp_path_factory.mktemp("docs_spec")
    for block in FILE_BLOCKS:
        (directory / block["markers"]["file"]).write_text(block["body"], encoding="utf-8")
    return directory


def _spec_text(block: dict) -> str:
    """The complete spec a yaml block stands for."""
    markers = block["markers"]
    if "snippet" not in markers:
        return block["body"]
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    value = yaml.safe_load(block["body"])
    key = markers["snippet"]
    if not key:
        assert isinstance(value, dict), "a bare <!-- snippet --> must be a mapping of top-level keys"
        data.update(value)
    else:
        *parents, last = key.split(".")
        target = data
        for part in parents:
            target = target.setdefault(part, {})
        target[last] = value
    return yaml.safe_dump(data, sort_keys=False)


def _check(text: str, directory: Path):
    loaded = spec.loads(text, source_path=str(directory / "spec.yaml"))
    return design.build(loaded)


def test_page_has_blocks():
    assert len(YAML_BLOCKS) >= 10
    assert any("error" in b["markers"] for b in YAML_BLOCKS)
    assert any("snippet" in b["markers"] for b in YAML_BLOCKS)
    assert FILE_BLOCKS and CLI_RUNS


@pytest.mark.parametrize("block", YAML_BLOCKS, ids=lambda b: f"line{b['line']}")
def test_yaml_block(block, spec_dir):
    markers = block["markers"]
    if "snippet" not in markers:
        data = yaml.safe_load(block["body"]) if "error" not in markers else None
        assert "error" in markers or (isinstance(data, dict) and "name" in data), (
            f"docs/spec.md line {block['line']}: a yaml block must be a complete spec (with `name`) "
            "or be marked <!-- snippet: KEY --> / <!-- error: REGEX -->")
    text = _spec_text(block)
    if "error" in markers:
        with pytest.raises(SpecError) as raised:
            _check(text, spec_dir)
        assert re.search(markers["error"], str(raised.value)), (
            f"docs/spec.md line {block['line']}: {str(raised.value)!r} does not match {markers['error']!r}")
    else:
        built = _check(text, spec_dir)
        if built.trajectory is not None:
            assert built.trajectory.q.shape == (built.trajectory.samples, built.loop.plant.arm.n)
        else:
            assert built.reference.shape[0] == built.spec.task.samples


CLI_RUNS = [(BLOCKS[i - 1], block) for i, block in enumerate(BLOCKS)
            if block["lang"] == "text" and block["body"].startswith("$ optilc validate ")
            and i > 0 and BLOCKS[i - 1]["lang"] == "yaml"]


@pytest.mark.parametrize("spec_block, output", CLI_RUNS, ids=lambda b: f"line{b['line']}")
def test_cli_output_shown_is_real(spec_block, output, tmp_path, monkeypatch, capsys):
    """A ```text block '$ optilc validate FILE ...' shows what the CLI prints for the yaml above."""
    from optilc.cli import main

    command, *expected = output["body"].splitlines()
    file = command.split()[3].rstrip(";")
    code = None
    if expected and expected[-1].startswith("exit "):
        code = int(expected.pop().split()[1])
    (tmp_path / file).write_text(spec_block["body"], encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    returned = main(["validate", file])
    assert capsys.readouterr().err.splitlines() == expected
    assert code is None or returned == code


def test_annotated_example_is_the_design_file():
    full = [b for b in YAML_BLOCKS if not b["markers"]
            and (yaml.safe_load(b["body"]) or {}).get("name") == "example-5-1"]
    assert len(full) == 1
    assert yaml.safe_load(full[0]["body"]) == yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))


# ---------------------------------------------------------------------------------------------
# Every key and every allowed value is documented
# ---------------------------------------------------------------------------------------------

def _walk(annotation, models: list, literals: set) -> None:
    """Collect SpecModel classes and Literal values inside a (nested) type annotation."""
    if isinstance(annotation, type) and issubclass(annotation, spec.SpecModel):
        if annotation not in models:
            models.append(annotation)
            for field in annotation.model_fields.values():
                _walk(field.annotation, models, literals)
        return
    if typing.get_origin(annotation) is typing.Literal:
        literals.update(v for v in typing.get_args(annotation) if isinstance(v, str))
        return
    for argument in typing.get_args(annotation):
        _walk(argument, models, literals)


def _schema():
    models, literals = [], set()
    _walk(spec.DesignSpec, models, literals)
    keys = {name for model in models for name in model.model_fields} - {"source_path", "sha256", "source_text"}
    return models, keys, literals


def test_schema_walk_finds_nested_models():
    models, keys, literals = _schema()
    names = {m.__name__ for m in models}
    assert {"TransferFunctionModel", "StateSpaceModel", "TaskSpec", "DisturbanceSpec", "CsvSignal",
            "PTypeSpec", "PreviousFeedbackSpec", "QFilterSpec", "QFilterOptions", "LiftedSpec",
            "VerifySpec", "NoiseSpec"} <= names
    assert {"cutoff", "skip_header", "output_std", "A", "D"} <= keys
    assert {"p_type", "lifted", "zoh", "discrete", "feedforward"} <= literals


@pytest.mark.parametrize("key", sorted(_schema()[1]))
def test_every_key_is_documented(key):
    assert f"`{key}`" in SPEC_DOC.read_text(encoding="utf-8"), f"docs/spec.md does not mention `{key}`"


@pytest.mark.parametrize("value", sorted(_schema()[2]))
def test_every_allowed_value_is_documented(value):
    assert f"`{value}`" in SPEC_DOC.read_text(encoding="utf-8"), f"docs/spec.md does not list `{value}`"


@pytest.mark.parametrize("name", sorted(expr.FUNCTIONS))
def test_every_function_is_listed(name):
    text = SPEC_DOC.read_text(encoding="utf-8")
    assert re.search(rf"`{name}[(`]", text), f"docs/spec.md does not list the function {name}"


@pytest.mark.parametrize("name", sorted(expr.CONSTANTS))
def test_every_constant_is_listed(name):
    assert f"`{name}`" in SPEC_DOC.read_text(encoding="utf-8")
