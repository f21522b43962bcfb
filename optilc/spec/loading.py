"""Loading design specs: YAML text -> validated, frozen :class:`DesignSpec` (the schema is the truth).

The schema is written as pydantic models (frozen, unknown keys forbidden); :func:`load` turns
every validation problem into one :class:`~optilc.errors.SpecError` whose lines each name the
key path, what was expected and the value found, e.g.::

    plant.dt: expected a number > 0.0, got -1.0
    plant.nmu: unknown key; did you mean 'num'? (valid keys: kind, num, den, dt, domain, method)

YAML is read by :mod:`optilc.spec.safe_yaml` (no duplicate keys, bounded aliases and depth, text
keys, numbers a float holds); the checks across keys follow the schema (:mod:`optilc.spec.semantics`).
"""

from __future__ import annotations

import difflib
import hashlib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from optilc.errors import SpecError
from optilc.spec import safe_yaml
from optilc.spec.document import (
    _REGRESSOR_TAGS,
    _SECTION_MODELS,
    _SIGNAL_KEYS,
    _TAG_MODELS,
    _TAGS,
    _UNION_KEYS,
    DesignSpec,
)
from optilc.spec.fields import _PROVENANCE, CsvSignal, SpecModel
from optilc.spec.semantics import _check_semantics

__all__ = ["load", "loads"]


#: Custom error kinds whose message already shows the offending value.
_SELF_CONTAINED = {"expression", "variables", "intervals", "lifted", "target", "prefilter_gain", "expressions", "names",
                   "order", "markov"}


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------

def load(path: str | Path) -> DesignSpec:
    """Read and validate a YAML design spec.

    Raises
    ------
    SpecError
        Unreadable file, invalid YAML, or any schema violation (every problem listed).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise SpecError(f"no such spec file: {path}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise SpecError(f"cannot read spec file {path}: {error}") from None
    return loads(text, source_path=str(path), sha256=hashlib.sha256(raw).hexdigest())


def loads(text: str, *, source_path: str = "<string>", sha256: str | None = None) -> DesignSpec:
    """Validate a spec given as YAML text.

    Parameters
    ----------
    text : str
        The YAML document.
    source_path : str
        Where it came from; relative CSV paths are read from its directory.
    sha256 : str, optional
        Hash to record (default: SHA-256 of ``text`` encoded as UTF-8; :func:`load` passes
        the hash of the file's bytes).
    """
    data = _parse_yaml(text, source_path)
    if not isinstance(data, dict):
        raise SpecError(f"{source_path}: expected a mapping of top-level keys (name, plant, task, "
                        f"learning, ...), got {type(data).__name__}")
    for key in _PROVENANCE & set(data):
        raise SpecError(f"unknown key {key!r}", path=key)
    sha256 = sha256 or hashlib.sha256(text.encode("utf-8")).hexdigest()
    try:
        spec = DesignSpec.model_validate({**data, "source_path": source_path, "sha256": sha256,
                                           "source_text": text})
    except ValidationError as error:
        raise SpecError(_format_errors(error)) from None
    _check_semantics(spec)
    return spec


def _parse_yaml(text: str, source_path: str):
    return safe_yaml.parse(text, source_path)


def _format_errors(error: ValidationError) -> str:
    lines = [_format_one(item) for item in error.errors(include_url=False)]
    unique = list(dict.fromkeys(lines))
    if len(unique) == 1:
        return unique[0]
    return f"{len(unique)} problems in the spec:\n" + "\n".join(f"  {line}" for line in unique)


def _is_tag(loc: tuple, index: int) -> bool:
    """True when ``loc[index]`` is a union tag pydantic inserted, not a key of the spec."""
    item = loc[index]
    if not isinstance(item, str) or index == 0:
        return False
    if item in ("signal", "signal_list"):  # the members of Signals, wherever a key holds one (plant.disturbance)
        return True
    previous = loc[index - 1]
    if item in _TAGS and (previous in _UNION_KEYS or previous in _SIGNAL_KEYS or isinstance(previous, int)
                          or previous in ("signal", "signal_list")):
        return True
    if item in _REGRESSOR_TAGS and isinstance(previous, int):
        return True
    if previous == "task" and item in ("signal_task", "robot_task"):
        return True
    # Members of plain unions (a signal's float | Expression | CsvSignal) and pydantic's helpers.
    return item.startswith(("function-", "is-instance[")) or item in ("float", "CsvSignal") or "[" in item


def _location(loc: tuple) -> str:
    parts = []
    for index, item in enumerate(loc):
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif not _is_tag(loc, index):
            parts.append(("." if parts else "") + item)
    return "".join(parts) or "<top level>"


def _section_model(loc: tuple) -> type[SpecModel] | None:
    """The section model that holds the last key of ``loc`` (for unknown-key suggestions)."""
    if len(loc) == 1:
        return DesignSpec
    parent = loc[-2]
    if isinstance(parent, str) and _is_tag(loc, len(loc) - 2):
        return CsvSignal if parent == "csv" else _TAG_MODELS.get(parent) or _REGRESSOR_TAGS.get(parent)
    return _SECTION_MODELS.get(parent) if isinstance(parent, str) else None


def _format_one(item: dict) -> str:
    kind, ctx, value = item["type"], item.get("ctx", {}), item.get("input")
    loc = item["loc"]
    path = _location(loc)
    if kind == "missing":
        return f"{path}: required key is missing"
    if kind in ("union_tag_not_found", "union_tag_invalid"):
        key, valid = _UNION_KEYS.get(loc[-1], ("kind", sorted(_REGRESSOR_TAGS) if isinstance(loc[-1], int) else []))
        if len(loc) >= 2 and loc[-2] == "compare":  # compare: a list of learning sections
            key, valid = _UNION_KEYS["learning"]
        if len(loc) >= 2 and loc[-2] == "plants" and isinstance(loc[-1], int):  # the vertices of a plant set
            key, valid = _UNION_KEYS["plants"]
        got = ctx.get("tag")
        close = difflib.get_close_matches(str(got), valid, n=1) if got is not None else []
        hint = f"; did you mean {close[0]!r}?" if close else ""
        found = f"got {got!r}" if got is not None else "got none"
        return f"{path}.{key}: expected one of {', '.join(map(repr, valid))}, {found}{hint}"
    if kind == "extra_forbidden":
        model = _section_model(loc)
        valid = model.spec_keys() if model is not None else []
        close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        listing = f" (valid keys: {', '.join(valid)})" if valid else ""
        if loc[-1] == "":
            return f"{_location(loc[:-1])}: an empty key (\"\") is not a key{listing}"
        return f"{path}: unknown key{hint}{listing}"
    if kind in _SELF_CONTAINED:
        return f"{path}: {item['msg']}"
    return f"{path}: {_expected(kind, ctx, item['msg'])}, got {_shown(value)}"


def _expected(kind: str, ctx: dict, message: str) -> str:
    table = {
        "greater_than": "expected a number > {gt}",
        "greater_than_equal": "expected a number >= {ge}",
        "less_than": "expected a number < {lt}",
        "less_than_equal": "expected a number <= {le}",
        "literal_error": "expected one of {expected}",
        "string_type": "expected text",
        "string_too_short": "expected at least {min_length} character(s)",
        "string_too_long": "expected at most {max_length} characters",
        "string_pattern_mismatch": "expected a name of letters, digits, '_', '.', '-'",
        "list_type": "expected a list",
        "tuple_type": "expected a list",
        "model_type": "expected a mapping of keys to values",
        "dict_type": "expected a mapping of keys to values",
    }
    if kind in table:
        return table[kind].format(**ctx)
    return message[0].lower() + message[1:] if message else kind


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
