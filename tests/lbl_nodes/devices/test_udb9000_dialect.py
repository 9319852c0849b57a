"""Deck-box reply format and parser: round trips, fixed examples, never raising on garbage."""

import dataclasses

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lbl_estimator.errors import ConfigError
from lbl_nodes.devices.udb9000_dialect import (
    DS7000_DIALECT,
    NATIVE_DIALECT,
    DeckBoxDialect,
    DeckBoxReply,
    ParseFailure,
    ReplyFault,
    format_reply,
    parse_reply_line,
)

DIALECTS = pytest.mark.parametrize(
    "dialect", [NATIVE_DIALECT, DS7000_DIALECT], ids=["native", "ds7000"]
)
TIMEOUT_S = 4.0


@DIALECTS
@given(
    frequency_khz=st.sampled_from([7.0 + 0.25 * k for k in range(33)]),
    rtt_s=st.floats(min_value=0.0, max_value=TIMEOUT_S - 0.001),
    sequence=st.integers(min_value=0, max_value=10**6),
)
def test_format_then_parse_round_trips(dialect, frequency_khz, rtt_s, sequence):
    line = format_reply(dialect, frequency_khz, rtt_s, sequence=sequence)
    assert line.endswith(dialect.line_ending)
    parsed = parse_reply_line(dialect, line, listen_timeout_s=TIMEOUT_S)
    assert isinstance(parsed, DeckBoxReply)
    assert parsed.frequency_khz == pytest.approx(frequency_khz, abs=0.005)
    half_resolution_s = 0.5 * 10.0 ** (-dialect.travel_time_decimals) / 1000.0
    assert abs(parsed.rtt_s - rtt_s) <= half_resolution_s + 1e-12


@pytest.mark.parametrize(
    ("dialect", "frequency_khz", "expected"),
    [
        (NATIVE_DIALECT, 12.0, b"12.00 3 0 1234.5 0 0 0 0 0\r"),
        (DS7000_DIALECT, 12.0, b"003 12.00 000 01234.5\r"),
        (DS7000_DIALECT, 9.0, b"003 9.00 000 01234.5\r"),
    ],
    ids=["native", "ds7000-21-chars", "ds7000-20-chars"],
)
def test_exact_reply_bytes(dialect, frequency_khz, expected):
    assert format_reply(dialect, frequency_khz, 1.2345, sequence=3) == expected


def test_ds7000_lines_are_20_or_21_characters():
    lengths = {len(format_reply(DS7000_DIALECT, f, 3.9999).rstrip()) for f in (7.0, 9.75, 15.0)}
    assert lengths == {20, 21}


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"12.00 1 0 1234.5 0 0 0 0", ReplyFault.FIELD_COUNT),
        (b"", ReplyFault.FIELD_COUNT),
        (b"12.00 1 0 abc 0 0 0 0 0", ReplyFault.NOT_NUMERIC),
        (b"12.00 1 0 nan 0 0 0 0 0", ReplyFault.NON_FINITE),
        (b"inf 1 0 100 0 0 0 0 0", ReplyFault.NON_FINITE),
        (b"12.00 1 0 -3.0 0 0 0 0 0", ReplyFault.NEGATIVE_TIME),
        (b"12.00 1 0 4000.1 0 0 0 0 0", ReplyFault.BEYOND_LISTEN_TIMEOUT),
        (b"99.00 1 0 1000 0 0 0 0 0", ReplyFault.FREQUENCY_OUT_OF_RANGE),
        (b"12.00 1 0 1\xb5 0 0 0 0 0", ReplyFault.NOT_ASCII),
    ],
    ids=["8-fields", "empty", "text-time", "nan", "inf", "negative", "late", "freq", "binary"],
)
def test_bad_lines_give_their_reason(line, reason):
    parsed = parse_reply_line(NATIVE_DIALECT, line, listen_timeout_s=TIMEOUT_S)
    assert isinstance(parsed, ParseFailure)
    assert parsed.reason is reason
    assert parsed.raw == line


@DIALECTS
@given(line=st.binary(max_size=80))
def test_random_bytes_never_raise(dialect, line):
    parsed = parse_reply_line(dialect, line, listen_timeout_s=TIMEOUT_S)
    assert isinstance(parsed, DeckBoxReply | ParseFailure)
    if isinstance(parsed, DeckBoxReply):
        assert 0.0 <= parsed.rtt_s <= TIMEOUT_S


@DIALECTS
@given(
    fields=st.lists(st.text(alphabet="0123456789.-+eE naif", min_size=1, max_size=8), max_size=12)
)
def test_number_like_fields_never_raise(dialect, fields):
    line = " ".join(fields).encode("ascii")
    parsed = parse_reply_line(dialect, line, listen_timeout_s=TIMEOUT_S)
    assert isinstance(parsed, DeckBoxReply | ParseFailure)


def test_configuration_commands_native_defaults():
    commands = NATIVE_DIALECT.configuration_commands(
        listen_timeout_s=4.0, threshold=12, interrogate_khz=9.0, reply_khz=12.0, lockout_s=0.4
    )
    assert commands == ("+++", "ats15=6", "ats7=4", "ats21*12")


def test_configuration_commands_ds7000_set_frequencies():
    commands = DS7000_DIALECT.configuration_commands(
        listen_timeout_s=4.0, threshold=12, interrogate_khz=9.5, reply_khz=12.0, lockout_s=0.4
    )
    assert commands[-2:] == ("TX9.50", "FA 12.00")


def test_user_template_with_unknown_placeholder_is_a_config_error():
    dialect = dataclasses.replace(NATIVE_DIALECT, lockout_command="atlock={lockout}")
    with pytest.raises(ConfigError, match="lockout_command"):
        dialect.configuration_commands(
            listen_timeout_s=4.0, threshold=1, interrogate_khz=9.0, reply_khz=12.0, lockout_s=0.4
        )


@pytest.mark.parametrize(
    "changes",
    [{"line_ending": b"\r\r"}, {"ping_command": "p\ri"}, {"pre_ping_pause_s": -1.0}],
    ids=["ending", "cr-in-command", "negative-pause"],
)
def test_invalid_dialect_is_rejected(changes):
    with pytest.raises(ConfigError):
        DeckBoxDialect(**changes)


def test_format_reply_refuses_negative_time():
    with pytest.raises(ValueError, match="rtt_s"):
        format_reply(NATIVE_DIALECT, 12.0, -0.1)
