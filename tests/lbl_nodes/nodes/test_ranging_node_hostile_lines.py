"""A running ranging node fed every class of malformed NMEA and deck-box line through its ptys
(issue 12): it keeps its windows (a ping at every window start, the true reply taken) and counts
each rejection by reason; no parser failure. Real rclpy node, real ptys, the project's
emulators, wall clock, DDS on loopback.

Classes not sent: NMEA ``no_date`` (a GGA before the first RMC: the emulator's first burst
precedes the node) and deck-box ``wrong_field_count`` only where the dialect has it."""

from __future__ import annotations

import functools
import itertools
import operator
from collections.abc import Iterator

import pytest

from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.devices.nmea import GpsFix, NmeaFault, parse_nmea_line
from lbl_nodes.devices.pty import PtyPair, open_pty
from lbl_nodes.devices.udb9000_dialect import (
    DS7000_DIALECT,
    NATIVE_DIALECT,
    DeckBoxDialect,
    ParseFailure,
    ReplyFault,
    format_reply,
    parse_reply_line,
)
from lbl_nodes.devices.udb9000_emulator import DeckBoxEmulator
from tests.lbl_nodes.nodes.field_rig import POSITION, lone_node_config, ranging_rig

pytestmark = pytest.mark.graph

RTT_S = 0.5
SLOT_S = 2.0
PINGS = 4
#: Index of the travel time among a detection line's fields (both dialects).
_TIME_FIELD = 3
#: Field values no reader may take: non-finite, extreme, empty, typed wrong, huge.
BAD_VALUES = ("nan", "inf", "-inf", "1e308", "", "abc", "9" * 30, "\x01")


def _sentence(fields: list[str]) -> bytes:
    """``$fields*checksum`` with the checksum recomputed (a well-formed wrong sentence)."""
    body = ",".join(fields).encode("latin-1")
    return b"$%s*%02X\r\n" % (body, functools.reduce(operator.xor, body, 0))


def malformed_nmea(burst: bytes) -> list[bytes]:
    """Every class of malformed line derived from the sentences of one real burst: those the
    parser rejects or ignores (a changed field it takes as valid is no malformed line)."""
    return [line for line in _nmea_variants(burst) if not isinstance(parse_nmea_line(line), GpsFix)]


def _nmea_variants(burst: bytes) -> Iterator[bytes]:
    for line in burst.split(b"\r\n"):
        if not line.startswith((b"$GPRMC", b"$GPGGA")):
            continue
        body, checksum = line[1:].rsplit(b"*", 1)
        fields = body.decode("ascii").split(",")
        yield b"$%s*%02X\r\n" % (body, int(checksum, 16) ^ 0x5A)  # checksum wrong
        yield b"$" + body + b"\r\n"  # checksum missing
        for count in range(1, len(fields)):  # truncated at every field, checksum recomputed
            yield _sentence(fields[:count])
        for index in range(1, len(fields)):  # one field replaced (not the time: see below)
            for value in BAD_VALUES if index > 1 else ("", "nan", "abc"):
                yield _sentence([*fields[:index], value, *fields[index + 1 :]])
        yield _sentence([*fields, "0"])  # a field added
        yield _sentence(["GPXYZ", *fields[1:]])  # a sentence type nobody uses
        yield _sentence(["GPGGA" if fields[0] == "GPRMC" else "GPRMC", *fields[1:]])  # swapped
    yield b"$GPRMC,\xff\xfe,A*00\r\n"  # not ASCII
    yield b"$GP" + b"1" * 400 + b"\r\n"  # overlong
    yield from (b"hello\r\n", b"$\r\n", b"*\r\n", b"\r\n", b"\x00\x00\r\n", b"$GPRMC*\r\n")


class InjectingSink:
    """The GPS pty as the emulator's sink: each real burst is followed by its malformed lines
    (after it, so no wrong line precedes the true fix of its second)."""

    def __init__(self, pty: PtyPair) -> None:
        self.pty = pty
        self.injected = 0

    def write(self, data: bytes) -> None:
        bad = malformed_nmea(data)
        self.pty.write(data)
        for line in bad:  # line by line: the pty buffer is small
            self.pty.write(line)
        self.injected += len(bad)


def malformed_replies(dialect: DeckBoxDialect, sequence: int) -> list[bytes]:
    """Every class of malformed detection line in ``dialect`` (terminator not included): those
    the parser rejects (a changed field it ignores is no malformed line), then an overlong line
    and a detection within the lockout (rejected by the driver, not the parser)."""
    lines = [
        line
        for line in _reply_variants(dialect, sequence)
        if isinstance(parse_reply_line(dialect, line, listen_timeout_s=SLOT_S), ParseFailure)
    ]
    within_lockout = format_reply(dialect, 12.0, 0.1, sequence=sequence).rstrip(b"\r\n")
    return [*lines, b"7" * 400, within_lockout]


def _reply_variants(dialect: DeckBoxDialect, sequence: int) -> list[bytes]:
    ok = format_reply(dialect, 12.0, RTT_S, sequence=sequence).rstrip(b"\r\n")
    fields = ok.decode("ascii").split(" ")
    lines = [b" ".join(f.encode() for f in fields[:count]) for count in range(len(fields))]
    for index in range(len(fields)):
        for value in BAD_VALUES:
            lines.append(" ".join([*fields[:index], value, *fields[index + 1 :]]).encode())
        lines.append(" ".join(fields[:index] + fields[index + 1 :]).encode())  # field removed
    lines.append(ok + b" 0")  # a field added
    negative = [*fields[:_TIME_FIELD], "-500.0", *fields[_TIME_FIELD + 1 :]]
    lines += [
        format_reply(dialect, 99.0, RTT_S, sequence=sequence).rstrip(b"\r\n"),  # frequency
        format_reply(dialect, 12.0, 60.0, sequence=sequence).rstrip(b"\r\n"),  # beyond window
        " ".join(negative).encode(),  # negative time
        ok[:-1] + b"\xb5",  # not ASCII
        b"hello",
        b"\x00",
    ]
    return lines


@pytest.mark.parametrize(
    ("dialect_name", "dialect"), [("native", NATIVE_DIALECT), ("ds7000", DS7000_DIALECT)]
)
def test_the_node_keeps_its_windows_through_every_malformed_line(
    ros: None, dialect_name: str, dialect: DeckBoxDialect
) -> None:
    sent_replies: list[int] = []

    def reply_with_garbage_first(_ping_time_s: float) -> float:
        """On each ping, every malformed line at once, inside the window; the true reply
        follows after RTT_S."""
        lines = malformed_replies(dialect, deck_box.ping_count)
        for line in lines:
            deck_box.write_line(line)
        sent_replies.append(len(lines))
        return RTT_S

    with (
        DeckBoxEmulator(dialect, reply_source=reply_with_garbage_first) as deck_box,
        open_pty() as gps_pty,
    ):
        deck_box.start()
        sink = InjectingSink(gps_pty)
        gps = GpsEmulator(sink, lambda _t: POSITION).start()
        config = lone_node_config(
            deck_box.slave_path, gps_pty.slave_path, SLOT_S, deck_box_dialect=dialect_name
        )
        with ranging_rig(config, gps) as rig:
            rig.spin_until(lambda: len(rig.ranges) >= PINGS, 10.0 + PINGS * SLOT_S * 3)
            rig.node.close(rig.executor)
    node, ranges = rig.node, rig.ranges
    gps_rejected = {reason: n for reason, n in node.gps.rejection_counts.items() if n}
    deck_rejected = {reason: n for reason, n in node.deck_box.failure_counts.items() if n}
    assert len(ranges) >= PINGS, (gps_rejected, deck_rejected)
    assert sink.injected > 500 and sum(sent_replies) >= PINGS * 30
    # The windows kept: a ping at every window start (even GPS seconds), in sequence, each
    # with the true reply; the time source never left the GPS.
    stamps = [m.header.stamp.sec for m in ranges]
    assert all(m.header.stamp.nanosec == 0 for m in ranges) and all(s % 2 == 0 for s in stamps)
    assert [m.ping_sequence for m in ranges] == list(range(len(ranges)))
    assert all(b - a == SLOT_S for a, b in itertools.pairwise(stamps))
    for measurement in ranges:
        assert measurement.valid, measurement
        assert measurement.rtt_s == pytest.approx(RTT_S, abs=1e-4)
        assert not measurement.gps_time_degraded
    assert node.state.counts.gps_time_jumps == 0
    # Every rejection counted by its reason, none by a parser failure.
    expected_gps = {
        NmeaFault.CHECKSUM, NmeaFault.GARBAGE, NmeaFault.BAD_FIELD, NmeaFault.NOT_ASCII,
        NmeaFault.OVERLONG,
    }  # fmt: skip
    assert expected_gps <= gps_rejected.keys() and NmeaFault.PARSER_FAILURE not in gps_rejected
    assert node.gps.ignored_counts["GPXYZ"] > 0
    expected_deck = {
        ReplyFault.FIELD_COUNT, ReplyFault.NOT_NUMERIC, ReplyFault.NON_FINITE,
        ReplyFault.FREQUENCY_OUT_OF_RANGE, ReplyFault.NEGATIVE_TIME,
        ReplyFault.BEYOND_LISTEN_TIMEOUT, ReplyFault.WITHIN_LOCKOUT, ReplyFault.NOT_ASCII,
        ReplyFault.OVERLONG,
    }  # fmt: skip
    assert expected_deck <= deck_rejected.keys(), deck_rejected
    assert ReplyFault.PARSER_FAILURE not in deck_rejected
