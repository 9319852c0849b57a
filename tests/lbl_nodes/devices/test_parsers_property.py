"""Property tests of the device parsers and the framer on mutated, noisy and mis-terminated input.

(Random bytes into each parser and an arbitrary split of a clean stream are covered in
test_udb9000_dialect.py, test_nmea.py and test_framing.py.)
"""

from __future__ import annotations

import datetime as dt
import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lbl_nodes.devices.framing import LineFramer
from lbl_nodes.devices.gps_emulator import nmea_sentence
from lbl_nodes.devices.nmea import GpsFix, NmeaFault, NmeaIgnored, NmeaRejection, parse_nmea_line
from lbl_nodes.devices.udb9000_dialect import (
    DS7000_DIALECT,
    NATIVE_DIALECT,
    DeckBoxReply,
    ParseFailure,
    ReplyFault,
    format_reply,
    parse_reply_line,
)

TIMEOUT_S = 4.0
DIALECTS = pytest.mark.parametrize(
    "dialect", [NATIVE_DIALECT, DS7000_DIALECT], ids=["native", "ds7000"]
)
TERMINATORS = st.sampled_from([b"", b"\r", b"\n", b"\r\n", b"\n\r", b"\r\r\n"])
RMC_BODY = "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"
GGA_BODY = "GPGGA,123520,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"


def _mutate(data: st.DataObject, line: bytes) -> bytes:
    """Flip, insert or delete a few bytes of ``line``."""
    mutated = bytearray(line)
    for _ in range(data.draw(st.integers(min_value=1, max_value=4))):
        at = data.draw(st.integers(min_value=0, max_value=len(mutated)))
        operation = data.draw(st.sampled_from(["flip", "insert", "delete"]))
        if operation == "insert" or not mutated:
            mutated[at:at] = data.draw(st.binary(min_size=1, max_size=3))
        elif operation == "flip":
            mutated[min(at, len(mutated) - 1)] ^= 1 << data.draw(st.integers(0, 7))
        else:
            del mutated[min(at, len(mutated) - 1)]
    return bytes(mutated)


# --- deck box ---------------------------------------------------------------------------------


@pytest.mark.slow
@DIALECTS
@settings(max_examples=200)
@given(data=st.data(), rtt_s=st.floats(min_value=0.0, max_value=3.99))
def test_mutated_replies_parse_to_a_plausible_detection_or_a_reason(dialect, data, rtt_s):
    line = _mutate(data, format_reply(dialect, 12.0, rtt_s, sequence=7))
    parsed = parse_reply_line(dialect, line, listen_timeout_s=TIMEOUT_S)
    if isinstance(parsed, DeckBoxReply):
        low, high = dialect.frequency_range_khz
        assert low <= parsed.frequency_khz <= high
        assert 0.0 <= parsed.rtt_s <= TIMEOUT_S
    else:
        assert isinstance(parsed, ParseFailure)
        assert isinstance(parsed.reason, ReplyFault)


@DIALECTS
@given(rtt_s=st.floats(min_value=0.0, max_value=3.99), ending=TERMINATORS)
def test_any_line_ending_gives_the_same_detection(dialect, rtt_s, ending):
    clean = format_reply(dialect, 12.0, rtt_s).rstrip(b"\r\n")
    parsed = parse_reply_line(dialect, clean + ending, listen_timeout_s=TIMEOUT_S)
    assert parsed == parse_reply_line(dialect, clean, listen_timeout_s=TIMEOUT_S)
    assert isinstance(parsed, DeckBoxReply)


@pytest.mark.slow
@DIALECTS
@given(
    frequency_khz=st.one_of(st.floats(0.01, 6.99), st.floats(16.01, 1e6)),
    rtt_s=st.floats(min_value=0.0, max_value=3.99),
)
def test_frequency_out_of_range_is_its_reason(dialect, frequency_khz, rtt_s):
    line = format_reply(dialect, frequency_khz, rtt_s)
    parsed = parse_reply_line(dialect, line, listen_timeout_s=TIMEOUT_S)
    assert isinstance(parsed, ParseFailure)
    assert parsed.reason is ReplyFault.FREQUENCY_OUT_OF_RANGE


@DIALECTS
@given(rtt_s=st.floats(min_value=4.001, max_value=1e6))
def test_travel_time_beyond_the_listen_timeout_is_its_reason(dialect, rtt_s):
    parsed = parse_reply_line(
        dialect, format_reply(dialect, 12.0, rtt_s), listen_timeout_s=TIMEOUT_S
    )
    assert isinstance(parsed, ParseFailure)
    assert parsed.reason is ReplyFault.BEYOND_LISTEN_TIMEOUT


@pytest.mark.slow
@DIALECTS
@given(data=st.data())
def test_wrong_field_count_is_its_reason(dialect, data):
    fields = format_reply(dialect, 12.0, 1.0).split()
    keep = data.draw(st.integers(min_value=0, max_value=len(fields) - 1))
    extra = data.draw(st.lists(st.sampled_from([b"0", b"1.5", b"x"]), max_size=3))
    for line in (b" ".join(fields[:keep]), b" ".join([*fields, b"0", *extra])):
        parsed = parse_reply_line(dialect, line, listen_timeout_s=TIMEOUT_S)
        assert isinstance(parsed, ParseFailure)
        assert parsed.reason is ReplyFault.FIELD_COUNT


# --- NMEA -------------------------------------------------------------------------------------


@pytest.mark.slow
@settings(max_examples=300)
@given(data=st.data(), body=st.sampled_from([RMC_BODY, GGA_BODY]))
def test_mutated_sentences_never_raise_and_a_fix_is_in_range(data, body):
    line = _mutate(data, nmea_sentence(body))
    parsed = parse_nmea_line(line, date=dt.date(1994, 3, 23))
    assert isinstance(parsed, GpsFix | NmeaIgnored | NmeaRejection)
    if isinstance(parsed, GpsFix) and parsed.latitude_deg is not None:
        assert abs(parsed.latitude_deg) <= 90.0
        assert abs(parsed.longitude_deg) <= 180.0


@given(body=st.sampled_from([RMC_BODY, GGA_BODY]), wrong=st.integers(min_value=1, max_value=255))
def test_a_wrong_checksum_is_its_reason(body, wrong):
    checksum = 0
    for char in body.encode():
        checksum ^= char
    line = f"${body}*{checksum ^ wrong:02X}".encode()
    parsed = parse_nmea_line(line, date=dt.date(1994, 3, 23))
    assert isinstance(parsed, NmeaRejection)
    assert parsed.reason is NmeaFault.CHECKSUM


@given(body=st.sampled_from([RMC_BODY, GGA_BODY]), ending=TERMINATORS)
def test_any_line_ending_gives_the_same_fix(body, ending):
    clean = nmea_sentence(body).rstrip(b"\r\n")
    date = dt.date(1994, 3, 23)
    parsed = parse_nmea_line(clean + ending, date=date)
    assert isinstance(parsed, GpsFix)
    assert parsed == parse_nmea_line(clean, date=date)


@given(
    latitude=st.sampled_from(["9107.038", "4860.000", "48x7.038", "-4807.038", "48"]),
    hemisphere=st.sampled_from(["N", "Q", ""]),
)
def test_impossible_latitude_is_a_bad_field(latitude, hemisphere):
    body = f"GPRMC,123519,A,{latitude},{hemisphere},01131.000,E,022.4,084.4,230394,003.1,W"
    parsed = parse_nmea_line(nmea_sentence(body))
    assert isinstance(parsed, NmeaRejection)
    assert parsed.reason is NmeaFault.BAD_FIELD


# --- framer -----------------------------------------------------------------------------------


@pytest.mark.slow
@settings(max_examples=200)
@given(
    garbage=st.binary(max_size=600),
    line=st.binary(min_size=1, max_size=64).filter(lambda b: b"\r" not in b and b"\n" not in b),
    separator=st.sampled_from([b"\r", b"\n", b"\r\n"]),
    ending=st.sampled_from([b"\r", b"\n", b"\r\n"]),
    cuts=st.lists(st.integers(min_value=0, max_value=700), max_size=6),
)
def test_a_line_after_garbage_is_never_lost(garbage, line, separator, ending, cuts):
    framer = LineFramer(max_line_bytes=128)
    stream = garbage + separator + line + ending
    bounds = [0, *sorted(min(c, len(stream)) for c in cuts), len(stream)]
    lines: list[bytes] = []
    for start, stop in itertools.pairwise(bounds):
        lines += framer.feed(stream[start:stop])
    assert lines[-1] == line
    assert framer.pending == b""
    assert all(0 < len(got) <= 128 for got in lines)
