"""Bounded YAML loading for configuration files (readers room): :func:`load_yaml`.

PyYAML's ``safe_load`` builds whatever a file describes: an alias bomb (nine anchors of nine
aliases each) expands to hundreds of millions of nodes, deep nesting exhausts the recursion
limit, an integer of thousands of digits fails deep in the caller (``OverflowError`` when it
becomes a float). Here the file is read through :func:`~lbl_estimator.readers.text_input.
read_text` (size and wait bounded, UTF-8 checked), and the loader refuses aliases, nesting
deeper than ``max_depth``, integers beyond ±2⁶³, mapping keys that are not names (``1:``,
``null:``) and keys given twice in one mapping. libyaml parses where PyYAML has it. Numbers
written ``1e-05`` are floats, as in YAML 1.2 (YAML 1.1 reads them as strings). Every failure is
a :class:`~lbl_estimator.errors.ReadError` naming the file and the 1-based line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from lbl_estimator.errors import ReadError, excerpt, one_line
from lbl_estimator.readers.text_input import read_text

__all__ = ["MAX_DEPTH", "MAX_YAML_BYTES", "load_yaml"]

#: Largest configuration file, bytes.
MAX_YAML_BYTES = 2**20
#: Deepest nesting of mappings and lists (the configurations use three levels).
MAX_DEPTH = 20
#: Largest integer magnitude accepted (a 64-bit integer).
MAX_INTEGER = 2**63
#: Longest text of an integer, characters (base-60 integers cost quadratic time in PyYAML).
_MAX_INTEGER_CHARS = 40
#: Longest reason quoted from PyYAML's own messages, characters.
_MAX_PROBLEM_CHARS = 120

#: A float with an exponent but no dot (``1e-05``, ``-2E3``): YAML 1.2, not YAML 1.1.
_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class _Refused(yaml.MarkedYAMLError):
    """Something the bounded loader does not accept, at a position in the file."""

    def __init__(self, mark: yaml.Mark, problem: str) -> None:
        super().__init__(problem=problem, problem_mark=mark)


#: libyaml's parser where PyYAML was built with it (about 20 times faster), else PyYAML's own.
_BASE_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_STR_TAG = "tag:yaml.org,2002:str"
_MERGE_TAG = "tag:yaml.org,2002:merge"


def _check_events(text: str, max_depth: int) -> None:
    """Refuse aliases and nesting deeper than ``max_depth`` from the parser's events, before
    anything is built (PyYAML composes recursively and expands every alias)."""
    depth = 0
    for event in yaml.parse(text, Loader=_BASE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            raise _Refused(event.start_mark, f"alias *{event.anchor} refused (write the value)")
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > max_depth:
                raise _Refused(event.start_mark, f"nested deeper than {max_depth} levels")
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1


class _BoundedLoader(_BASE_LOADER):  # type: ignore[misc,valid-type]
    """SafeLoader with bounded integers and mapping keys that are names, each given once."""

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except (ValueError, OverflowError, TypeError) as err:  # e.g. a timestamp 2024-13-45
            raise _Refused(node.start_mark, f"{excerpt(str(node.value))}: {err}") from err

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[str, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE_TAG:
                continue
            if not (isinstance(key_node, yaml.ScalarNode) and key_node.tag == _STR_TAG):
                shown = (
                    excerpt(str(key_node.value))
                    if isinstance(key_node, yaml.ScalarNode)
                    else "a collection"
                )
                raise _Refused(key_node.start_mark, f"key {shown} is not a name")
            if key_node.value in seen:
                line = seen[key_node.value] + 1
                raise _Refused(
                    key_node.start_mark,
                    f"key {excerpt(key_node.value)} given twice (first on line {line})",
                )
            seen[key_node.value] = key_node.start_mark.line
        return super().construct_mapping(node, deep)  # type: ignore[no-any-return]

    def construct_bounded_int(self, node: yaml.ScalarNode) -> int:
        if len(node.value) > _MAX_INTEGER_CHARS:
            raise _Refused(node.start_mark, f"integer of {len(node.value)} characters refused")
        value: int = self.construct_yaml_int(node)
        if abs(value) > MAX_INTEGER:
            raise _Refused(node.start_mark, f"integer {excerpt(node.value)} beyond ±2**63")
        return value


_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _BoundedLoader.construct_bounded_int)
_BoundedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789")
)


def _line_of(err: yaml.YAMLError, text: str) -> int | None:
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    if mark is not None:
        return int(mark.line) + 1
    position = getattr(err, "position", None)  # a ReaderError: a character index
    return None if position is None else text.count("\n", 0, position) + 1


def _problem(err: yaml.YAMLError) -> str:
    problem = getattr(err, "problem", None) or getattr(err, "reason", None) or str(err)
    context = getattr(err, "context", None)
    text = f"{context}: {problem}" if context and not isinstance(err, _Refused) else problem
    return one_line(str(text), _MAX_PROBLEM_CHARS)


def load_yaml(
    path: str | Path,
    *,
    max_bytes: int = MAX_YAML_BYTES,
    max_depth: int = MAX_DEPTH,
    timeout_s: float | None = None,
) -> Any:
    """The data of one YAML document (None for an empty file), read within the bounds above.

    Raises:
        ReadError: unreadable, too large, not UTF-8, invalid YAML, an alias, too deep, a huge
            integer or a repeated key; names the file and, where known, the line.
    """
    name = str(path)
    text = read_text(path, max_bytes=max_bytes, timeout_s=timeout_s)
    try:
        _check_events(text, max_depth)
        loader = _BoundedLoader(text)
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as err:
        reason = _problem(err) if isinstance(err, _Refused) else f"invalid YAML: {_problem(err)}"
        raise ReadError(name, reason, line=_line_of(err, text)) from err
