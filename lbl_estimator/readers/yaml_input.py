"""Bounded YAML reading for configuration files (readers room): :func:`load_yaml` (plain data)
and :func:`compose_yaml` / :func:`construct` (the node tree, for a reader that wants each key's
line, as ``lbl_estimator.config`` does).

PyYAML's ``safe_load`` builds whatever a file describes: an alias bomb (nine anchors of nine
aliases each) expands to hundreds of millions of nodes, deep nesting exhausts the recursion
limit, an integer of thousands of digits fails deep in the caller (``OverflowError`` when it
becomes a float). Here the file is read through :func:`~lbl_estimator.readers.text_input.
read_text` (size and wait bounded, UTF-8 checked), and the loader refuses aliases, nesting
deeper than ``max_depth``, integers written in more than ``MAX_INTEGER_CHARS`` characters,
and (:func:`load_yaml`, whose data no declaration checks further) integers beyond ±2⁶³, mapping
keys that are not names (``1:``, ``null:``) and keys given twice in one mapping. libyaml parses
where PyYAML has it. Numbers written ``1e-05`` are floats, as in YAML 1.2 (YAML 1.1 reads them
as strings). Every failure is a :class:`~lbl_estimator.errors.ReadError` naming the file and the
1-based line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from lbl_estimator.errors import ReadError, excerpt, one_line
from lbl_estimator.readers.text_input import read_text

__all__ = [
    "MAX_DEPTH",
    "MAX_YAML_BYTES",
    "compose_yaml",
    "construct",
    "load_yaml",
    "load_yaml_text",
]

#: Largest configuration file, bytes.
MAX_YAML_BYTES = 2**20
#: Deepest nesting of mappings and lists (the configurations use three levels).
MAX_DEPTH = 20
#: Largest integer magnitude accepted (a 64-bit integer).
MAX_INTEGER = 2**63
#: Longest text of an integer, characters (base-60 integers cost quadratic time in PyYAML, and
#: Python refuses to parse more than 4300 digits with a ValueError).
MAX_INTEGER_CHARS = 1000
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


class _BoundedConstructor(yaml.constructor.SafeConstructor):
    """SafeConstructor whose integers are bounded in length and whose failures are marked."""

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except (ValueError, OverflowError, TypeError) as err:  # e.g. a timestamp 2024-13-45
            raise _Refused(node.start_mark, f"{excerpt(str(node.value))}: {err}") from err

    def construct_bounded_int(self, node: yaml.ScalarNode) -> int:
        if len(node.value) > MAX_INTEGER_CHARS:
            raise _Refused(node.start_mark, f"integer of {len(node.value)} characters refused")
        return self.construct_yaml_int(node)  # type: ignore[no-any-return]


_BoundedConstructor.add_constructor(
    "tag:yaml.org,2002:int", _BoundedConstructor.construct_bounded_int
)


class _PlainConstructor(_BoundedConstructor):
    """For plain data: also integers within ±2⁶³ and mapping keys that are names, each once."""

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
        value = super().construct_bounded_int(node)
        if abs(value) > MAX_INTEGER:
            raise _Refused(node.start_mark, f"integer {excerpt(node.value)} beyond ±2**63")
        return value


_PlainConstructor.add_constructor("tag:yaml.org,2002:int", _PlainConstructor.construct_bounded_int)


class _Composer(_BASE_LOADER):  # type: ignore[misc,valid-type]
    """The parser and resolver (``1e-05`` a float); nodes are built by the constructors above."""


_Composer.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789"))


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


def _refusal(name: str, err: yaml.YAMLError, text: str) -> ReadError:
    reason = _problem(err) if isinstance(err, _Refused) else f"invalid YAML: {_problem(err)}"
    return ReadError(name, reason, line=_line_of(err, text))


def _compose_text(text: str, name: str, max_depth: int) -> yaml.Node | None:
    try:
        _check_events(text, max_depth)
        composer = _Composer(text)
        try:
            return composer.get_single_node()
        finally:
            composer.dispose()
    except yaml.YAMLError as err:
        raise _refusal(name, err, text) from err


def compose_yaml(
    path: str | Path,
    *,
    max_bytes: int = MAX_YAML_BYTES,
    max_depth: int = MAX_DEPTH,
    timeout_s: float | None = None,
) -> yaml.Node | None:
    """The node tree of one YAML document (None for an empty file), read and parsed within the
    bounds above; build values from it with :func:`construct`.

    Raises:
        ReadError: unreadable, too large, not UTF-8, invalid YAML, an alias, too deep; names the
            file and, where known, the line.
    """
    name = str(path)
    return _compose_text(read_text(path, max_bytes=max_bytes, timeout_s=timeout_s), name, max_depth)


def construct(node: yaml.Node, source: str) -> Any:
    """The value of a node of :func:`compose_yaml` (integers bounded in length).

    Raises:
        ReadError: a value its tag cannot build (an integer too long, a timestamp 2024-13-45, an
            unknown tag); names ``source`` and the line.
    """
    try:
        return _BoundedConstructor().construct_object(node, deep=True)
    except yaml.YAMLError as err:
        raise _refusal(source, err, "") from err


def load_yaml_text(text: str, name: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """The plain data of one YAML document given as text (None when empty); see
    :func:`load_yaml`. ``name`` is what errors call the text."""
    node = _compose_text(text, name, max_depth)
    if node is None:
        return None
    try:
        return _PlainConstructor().construct_document(node)
    except yaml.YAMLError as err:
        raise _refusal(name, err, text) from err


def load_yaml(
    path: str | Path,
    *,
    max_bytes: int = MAX_YAML_BYTES,
    max_depth: int = MAX_DEPTH,
    timeout_s: float | None = None,
) -> Any:
    """The plain data of one YAML document (None for an empty file), read within the bounds above.

    Raises:
        ReadError: unreadable, too large, not UTF-8, invalid YAML, an alias, too deep, a huge
            integer or a repeated key; names the file and, where known, the line.
    """
    text = read_text(path, max_bytes=max_bytes, timeout_s=timeout_s)
    return load_yaml_text(text, str(path), max_depth=max_depth)
