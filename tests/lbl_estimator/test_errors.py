"""How commands report: one short line per error, each repeated warning once with its count."""

import logging

import pytest

from lbl_estimator.errors import (
    MAX_MESSAGE_CHARS,
    ConfigError,
    EstimationError,
    InputError,
    ReadError,
    WarningSummary,
    excerpt,
    exit_status,
    one_line,
)


def test_excerpt_and_one_line_bound_what_a_message_quotes() -> None:
    assert excerpt("1.37") == "'1.37'"
    long = excerpt("9" * 100_000)
    assert long.startswith("'999") and long.endswith("… (100000 chars)") and len(long) < 60
    assert excerpt(b"\x00" * 50).endswith("(50 bytes)")
    text = one_line("first\nsecond " + "x" * 1000 + " the end")
    assert len(text) == MAX_MESSAGE_CHARS and "\n" not in text
    assert text.startswith("first second xxx") and text.endswith("x the end")


def test_error_messages_name_where() -> None:
    assert str(ReadError("R.csv", "too large")) == "R.csv: too large"
    assert str(ReadError("/dev/ttyUSB0", "bad", offset=7)) == "/dev/ttyUSB0, byte 7: bad"
    assert str(ReadError("c.yaml", "alias refused", line=3)) == "c.yaml, line 3: alias refused"
    assert str(ReadError("a\nb.csv", "cannot open")) == "'a\\nb.csv': cannot open"
    long_key = ConfigError("k" * 500, "must be a number, got " + "[1, " * 10_000)
    assert len(str(long_key)) == MAX_MESSAGE_CHARS
    path_reason = ConfigError(
        "out_dir", "/a/folder/of/ninety/characters/" * 3 + " holds a recording"
    )
    assert str(path_reason).endswith("holds a recording")  # a path in a reason is kept whole
    column = InputError("R.csv", 1, "x" * 1000, "unknown column")
    assert len(str(column)) < 100  # a header cell of the input is quoted, shortened


def test_a_warning_repeated_300_times_is_one_line_with_its_count(
    capsys: pytest.CaptureFixture[str],
) -> None:
    log = logging.getLogger("lbl_estimator.test_errors")

    def run() -> None:
        for k in range(300):
            log.warning("static fix failed at %.3f s: %s", 12.0 * k, "collinear beacons")
        log.warning("gap of %.1f s", 99.0)
        raise EstimationError("no static fix to start the filter")

    assert exit_status("lbl estimate", run) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == [
        "lbl estimate: warning: static fix failed at 0.000 s: collinear beacons "
        "(300 times, the first shown)",
        "lbl estimate: warning: gap of 99.0 s",
        "lbl estimate: error: no static fix to start the filter",
    ]
    assert not any(isinstance(h, WarningSummary) for h in logging.getLogger().handlers)


def test_an_overlong_error_is_printed_as_one_short_line(capsys: pytest.CaptureFixture[str]) -> None:
    def run() -> None:
        raise ReadError("c.yaml", "bad\n" + "y" * 10_000)

    assert exit_status("lbl plan", run) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("lbl plan: error: c.yaml: bad yyy")
    assert len(line) <= MAX_MESSAGE_CHARS + len("lbl plan: error: ")
