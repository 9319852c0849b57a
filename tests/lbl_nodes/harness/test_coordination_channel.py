"""The coordination channel: what runtime's writer sends on a real pipe is what the harness's
one parser reads; anything else is refused with a clear error."""

from __future__ import annotations

from pathlib import Path

import pytest

from lbl_nodes.harness.channel import ChannelError, ChannelPipe, parse_event, read_events
from lbl_nodes.harness.launch import ChildProcess
from lbl_nodes.runtime import (
    CHANNEL_EVENTS,
    CHANNEL_FD_ENV,
    Channel,
    Closed,
    FaultEdge,
    Matched,
    Pty,
    Ready,
    Trace,
)

EVENTS = [
    Ready(),
    Pty("/dev/pts/7"),
    Matched(26),
    Trace("ping", 2, 1_279_216_804_000_000_000),
    Trace("reply", 2, 1_279_216_804_000_000_000, 1_797_531_475_474_871_213),
    FaultEdge("unplug_deck_box", "begin", 1_279_216_890_000_000_000),
    Closed(0),
]


def test_every_event_crosses_a_pipe_unchanged() -> None:
    assert {type(event) for event in EVENTS} == set(CHANNEL_EVENTS.values())
    pipe = ChannelPipe()
    assert pipe.env({"A": "1"}) == {"A": "1", CHANNEL_FD_ENV: str(pipe.write_fd)}
    writer = Channel(pipe.write_fd)
    assert writer.active
    for event in EVENTS:
        writer.send(event)
    pipe.close_writer()
    with pipe.reader() as reader:
        assert [parse_event(line) for line in reader] == EVENTS


def test_a_channel_nobody_reads_sends_nothing_and_a_closed_one_stops() -> None:
    Channel(None).send(Ready())  # the field: no harness, nothing to do
    pipe = ChannelPipe()
    writer = Channel(pipe.write_fd)
    pipe.reader().close()  # the harness went away
    writer.send(Matched(1))  # EPIPE: logged, and the channel closes
    assert not writer.active
    pipe.close_writer()


@pytest.mark.parametrize(
    ("line", "what"),
    [
        ("READY\n", "not JSON"),
        ('{"event": "hello"}\n', "no known event"),
        ('["ready"]\n', "no known event"),
        ('{"event": "pty"}\n', "lacks 'path'"),
        ('{"event": "pty", "path": "/dev/pts/1", "baud": 9600}\n', "unknown fields"),
        ('{"event": "matched", "publishers": "26"}\n', "'publishers' is not"),
        ('{"event": "matched", "publishers": true}\n', "'publishers' is not"),
        ('{"event": "trace", "what": "ping", "node": 1, "ping_ns": 1.5}\n', "'ping_ns' is not"),
    ],
)
def test_what_is_not_an_event_is_refused(line: str, what: str) -> None:
    with pytest.raises(ChannelError, match=what):
        parse_event(line)


def test_a_trace_without_wall_time_and_an_events_file(tmp_path: Path) -> None:
    assert parse_event('{"event": "trace", "what": "ping", "node": 3, "ping_ns": 5}') == Trace(
        "ping", 3, 5, None
    )
    path = tmp_path / "deck_box_emulator_1.events.jsonl"
    path.write_text('{"event": "ready"}\n{"event": "pty"}\n', encoding="utf-8")
    with pytest.raises(ChannelError, match=r"deck_box_emulator_1\.events\.jsonl:2: "):
        read_events(path)


@pytest.mark.parametrize(
    ("events", "returncode", "stalled"),
    [
        ([Ready(), Closed(0)], 1, True),  # closed, then faulthandler ended the teardown
        ([Ready(), Closed(0)], -9, True),  # closed, then SIGKILL at the stop timeout
        ([Ready(), Closed(0)], 0, False),
        ([Ready()], 1, False),  # never closed: a failure
        ([Ready(), Closed(3)], 3, False),  # its own non-zero status: a failure
    ],
)
def test_a_stalled_teardown_is_told_apart_from_a_failure(
    events: list[object], returncode: int, stalled: bool, tmp_path: Path
) -> None:
    process = ChildProcess("deck_box_emulator_1", None, tmp_path / "log")  # type: ignore[arg-type]
    process.events.extend(events)  # type: ignore[arg-type]
    process.returncode = returncode
    assert process.stalled_in_teardown() is stalled
