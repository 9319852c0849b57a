"""Room: harness. The reading end of the coordination channel: the one parser of its events.

A process the harness starts writes JSON lines on a pipe (the protocol, and the writer, are in
:mod:`lbl_nodes.runtime`); :class:`ChannelPipe` makes that pipe for one child, :func:`parse_event`
turns one line into its typed record (:data:`lbl_nodes.runtime.CHANNEL_EVENTS`), and
:func:`read_events` reads the file the launcher keeps of each process's events
(``OUT/logs/NAME.events.jsonl``).
"""

from __future__ import annotations

import json
import os
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

from lbl_estimator.errors import LblError
from lbl_nodes.runtime import CHANNEL_EVENTS, CHANNEL_FD_ENV, ChannelEvent

__all__ = ["ChannelError", "ChannelPipe", "parse_event", "read_events"]


class ChannelError(LblError):
    """A line of the coordination channel is not one of its events."""


def _check(value: Any, kind: Any) -> bool:
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is str:
        return isinstance(value, str)
    if typing.get_origin(kind) in (typing.Union, type(int | None)):
        return any(_check(value, arg) for arg in typing.get_args(kind))
    return kind is type(None) and value is None


#: Event name -> its record's fields and their types.
_FIELDS: dict[str, dict[str, Any]] = {
    name: typing.get_type_hints(record) for name, record in CHANNEL_EVENTS.items()
}


def parse_event(line: str) -> ChannelEvent:
    """The event of one channel line.

    Raises:
        ChannelError: not JSON, an unknown event, or a missing, unknown or mistyped field.
    """
    try:
        data = json.loads(line)
    except json.JSONDecodeError as err:
        raise ChannelError(f"channel line is not JSON ({err}): {line!r}") from None
    if not isinstance(data, dict) or data.get("event") not in CHANNEL_EVENTS:
        raise ChannelError(f"channel line is no known event: {line!r}")
    event = data.pop("event")
    record, hints = CHANNEL_EVENTS[event], _FIELDS[event]
    unknown = sorted(set(data) - set(hints))
    if unknown:
        raise ChannelError(f"channel line has unknown fields {unknown}: {line!r}")
    for name, kind in hints.items():
        if name not in data:
            if name not in record._field_defaults:
                raise ChannelError(f"channel line lacks {name!r}: {line!r}")
        elif not _check(data[name], kind):
            raise ChannelError(f"channel line's {name!r} is not {kind}: {line!r}")
    return record(**data)


def read_events(path: Path) -> list[ChannelEvent]:
    """Every event of an events file (one channel line each).

    Raises:
        ChannelError: naming the file and line of one that is not an event.
    """
    events = []
    with path.open(encoding="utf-8") as file:
        for number, line in enumerate(file, start=1):
            try:
                events.append(parse_event(line))
            except ChannelError as err:
                raise ChannelError(f"{path}:{number}: {err}") from None
    return events


class ChannelPipe:
    """The coordination pipe of one child process: start it with :meth:`env` and
    ``pass_fds=pipe.pass_fds``, then :meth:`close_writer`, and read :meth:`reader`."""

    def __init__(self) -> None:
        self.read_fd, self.write_fd = os.pipe()

    @property
    def pass_fds(self) -> tuple[int]:
        """The file descriptor the child inherits."""
        return (self.write_fd,)

    def env(self, base: Mapping[str, str]) -> dict[str, str]:
        """``base`` with the channel's variable set for the child."""
        return {**base, CHANNEL_FD_ENV: str(self.write_fd)}

    def close_writer(self) -> None:
        """Close this process's copy of the writing end (the child keeps its own), so that
        the reader sees the end of the file when the child exits."""
        os.close(self.write_fd)

    def reader(self) -> TextIO:
        """The reading end, as text lines."""
        return os.fdopen(self.read_fd, "r", encoding="utf-8")
