"""YAML read safely: bounded alias expansion and depth, text keys, numbers a float can hold.

pyyaml's SafeLoader never runs code, but a hostile document can still hurt: a few lines of
aliases expand to billions of values ("billion laughs"), deep nesting exhausts the recursion
limit, a list used as a key, or an integer of 400 digits, breaks the code that reads the result.
:func:`parse` first *composes* the document (nodes, not values: aliases are shared, nothing is
expanded) and checks it, then builds the values:

- at most :data:`MAX_VALUES` values once every alias is expanded, and no alias inside itself;
- at most :data:`MAX_DEPTH` levels of nesting;
- mapping keys are text (a spec's keys are names); a repeated key is refused;
- integers and floats that a float can hold (``1e400`` and 400-digit integers are refused).

Every refusal is a :class:`~optilc.errors.SpecError` with the key path where it happened.
"""

from __future__ import annotations

import re
import sys

from optilc.errors import SpecError

__all__ = ["MAX_DEPTH", "MAX_VALUES", "parse"]

#: Values (scalars, lists, mappings) a spec may hold once aliases are expanded; the largest
#: shipped design has a few hundred.
MAX_VALUES = 100_000
#: Nesting levels of lists and mappings; the deepest shipped design has 6.
MAX_DEPTH = 50


def parse(text: str, source_path: str):
    """The values of the YAML ``text`` (checked as the module docstring says).

    Raises
    ------
    SpecError
        Invalid YAML (with line and column), or a document the checks refuse (with the key path).
    """
    import yaml

    loader = _loader()(text)
    try:
        try:
            node = loader.get_single_node()
        except yaml.YAMLError as error:
            if "maximum nesting depth" in str(error):  # libyaml's own limit (1000 levels)
                raise SpecError(f"{source_path}: expected at most {MAX_DEPTH} levels of nesting, got more") from None
            raise _yaml_error(error, source_path) from None
        except RecursionError:
            raise SpecError(f"{source_path}: expected at most {MAX_DEPTH} levels of nesting, got more") from None
        if node is None:
            return None
        _check_nodes(node)
        try:
            data = loader.construct_document(node)  # from the checked nodes: the text is parsed once
        except yaml.YAMLError as error:
            raise _yaml_error(error, source_path) from None
    finally:
        loader.dispose()
    _check_values(data, "")
    return data


#: Numbers with an exponent and no dot (``1e-4``, ``-2E3``, ``5.e2`` has a dot already): floats in YAML 1.2.
EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


def _yaml_error(error, source_path: str) -> SpecError:
    mark = getattr(error, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(error, "problem", None) or str(error)
    return SpecError(f"{source_path}: invalid YAML{where}: {problem}")


def _loader():
    """A safe loader that refuses duplicate keys (pyyaml keeps the last one).

    It is built on libyaml's C parser (``CSafeLoader``) when pyyaml has it, which parses a large
    document tens of times faster than the pure-Python parser; the checks are the same.
    """
    import yaml

    class Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
        pass

    def construct_mapping(loader, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first at line {seen[key] + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
    # YAML 1.2's float rule: 1e-4 and 2E3 are numbers (YAML 1.1, pyyaml's default, wants a dot: 1.0e-4).
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", EXPONENT_FLOAT, list("-+0123456789."))
    return Loader


def _children(node) -> list[tuple[str, object]]:
    """(path step, child node) of a composed node: ``.key`` for mappings, ``[i]`` for lists."""
    import yaml

    if isinstance(node, yaml.MappingNode):
        out = []
        for key, value in node.value:
            if not isinstance(key, yaml.ScalarNode):
                kind = "a list" if isinstance(key, yaml.SequenceNode) else "a mapping"
                raise SpecError(f"expected text keys, got {kind} used as a key (line {key.start_mark.line + 1})",
                                path=_step_path(node))
            out.append((key.value, value))
        return out
    if isinstance(node, yaml.SequenceNode):
        return [(f"[{index}]", value) for index, value in enumerate(node.value)]
    return []


def _step_path(node) -> str | None:
    return getattr(node, "_optilc_path", None) or None


def _check_nodes(root) -> None:
    """Expanded size, depth and recursive aliases of the composed document (no recursion in Python)."""
    sizes: dict[int, int] = {}
    heights: dict[int, int] = {}
    root._optilc_path = ""
    # Iterative post-order walk: (node, path, depth, children visited?).
    stack = [(root, "", 0, False)]
    on_path: set[int] = set()
    while stack:
        node, path, depth, done = stack.pop()
        if done:
            on_path.discard(id(node))
            children = [child for _, child in _children(node)]
            sizes[id(node)] = 1 + sum(sizes[id(child)] for child in children)
            heights[id(node)] = 1 + max((heights[id(child)] for child in children), default=0)
            if sizes[id(node)] > MAX_VALUES:
                raise SpecError(f"expected a document of at most {MAX_VALUES} values once its aliases are expanded, "
                                "got more (an alias bomb?)", path=path or None)
            if heights[id(node)] > MAX_DEPTH + 1:  # aliases nest too: the built values' depth counts
                raise SpecError(f"expected at most {MAX_DEPTH} levels of nesting once aliases are expanded, got more",
                                path=path or None)
            continue
        if depth > MAX_DEPTH:
            raise SpecError(f"expected at most {MAX_DEPTH} levels of nesting, got more", path=path or None)
        if id(node) in sizes:
            continue
        on_path.add(id(node))
        stack.append((node, path, depth, True))
        # Children in reverse, so they are visited in document order: a shared (anchored) node is
        # first reached where it is defined, and a refusal names that key.
        for step, child in reversed(_children(node)):
            child_path = f"{path}{step}" if step.startswith("[") else (f"{path}.{step}" if path else step)
            if id(child) in on_path:
                raise SpecError("expected no alias inside its own anchor (a recursive document)", path=child_path)
            if not hasattr(child, "_optilc_path"):
                child._optilc_path = child_path
            if id(child) not in sizes:
                stack.append((child, child_path, depth + 1, False))


def _check_values(value, path: str) -> None:
    """Text keys and numbers within float range, over the built values (depth already bounded)."""
    stack = [(value, path)]
    while stack:
        item, where = stack.pop()
        if isinstance(item, dict):
            for key, child in item.items():
                if not isinstance(key, str):
                    raise SpecError(f"expected text keys, got {type(key).__name__} {key!r} used as a key",
                                    path=where or None)
                stack.append((child, f"{where}.{key}" if where else key))
        elif isinstance(item, list):
            stack.extend((child, f"{where}[{index}]") for index, child in enumerate(item))
        elif isinstance(item, bool):
            continue
        elif isinstance(item, int) and abs(item) > sys.float_info.max:
            raise SpecError(f"expected a number a float can hold (|x| < 1.8e308), got an integer of "
                            f"{len(str(abs(item)))} digits", path=where or None)
