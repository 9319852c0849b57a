"""Property tests of the CSV readers: any bytes give records or an InputError, never a crash."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lbl_estimator.errors import InputError
from lbl_estimator.readers.csv_logs import (
    ATTITUDE_COLUMNS,
    PING_COLUMNS,
    TRUTH_COLUMNS,
    Truth,
    read_attitude,
    read_pings,
    read_truth,
)

READERS = {
    "pings": (read_pings, PING_COLUMNS),
    "attitude": (read_attitude, ATTITUDE_COLUMNS),
    "truth": (read_truth, TRUTH_COLUMNS),
}
VALID = {
    "pings": b"0,1,1000,0,5,1.37\n4,2,-500,866,5,\n8,3,-500,-866,5,2.5\n",
    "attitude": b"0,20,10\n4,21,350.5\n8,22,-5\n",
    "truth": b"0,1,2\n1,1.5,2.5\n2,2,3\n",
}
NOISE = st.binary(min_size=1, max_size=40)
LINE_ENDINGS = st.sampled_from([b"\n", b"\r\n", b"\r"])


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("logs_property") / "input.csv"


def _read(scratch: Path, kind: str, content: bytes):
    """Records, or the InputError (which must name the file); anything else fails the test."""
    scratch.write_bytes(content)
    reader, _ = READERS[kind]
    try:
        return reader(scratch)
    except InputError as err:
        assert err.path == str(scratch)
        assert err.line >= 0
        return err


def _all_finite(records) -> bool:
    if isinstance(records, Truth):
        return all(np.isfinite(values).all() for values in records if values is not None)
    numbers = [v for r in records for v in dataclasses.astuple(r) if isinstance(v, float)]
    return all(map(math.isfinite, numbers))


def _file(kind: str, body: bytes) -> bytes:
    return ",".join(READERS[kind][1]).encode() + b"\n" + body


KINDS = pytest.mark.parametrize("kind", sorted(READERS))


@KINDS
@settings(max_examples=60, deadline=None)
@given(content=st.binary(max_size=300))
def test_random_bytes_give_records_or_an_input_error(scratch, kind, content):
    _read(scratch, kind, content)


@KINDS
@settings(max_examples=60, deadline=None)
@given(content=st.binary(max_size=300))
def test_random_bytes_after_a_valid_header(scratch, kind, content):
    _read(scratch, kind, _file(kind, content))


@KINDS
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_noise_burst_inside_a_valid_file_is_an_input_error(scratch, kind, data):
    body = VALID[kind]
    at = data.draw(st.integers(min_value=0, max_value=len(body) - 1))
    burst = data.draw(NOISE.filter(lambda b: any(c not in b"\r\n ,\t" for c in b)))
    mutated = body[:at] + burst + body[at:]
    outcome = _read(scratch, kind, _file(kind, mutated))
    if not isinstance(outcome, InputError):  # the burst happened to spell valid numbers
        assert _all_finite(outcome)


@KINDS
@settings(max_examples=30, deadline=None)
@given(endings=st.lists(LINE_ENDINGS, min_size=4, max_size=4), final=st.booleans())
def test_any_mix_of_line_endings_reads_the_same_records(scratch, kind, endings, final):
    lines = [",".join(READERS[kind][1]).encode(), *VALID[kind].splitlines()]
    content = b"".join(line + end for line, end in zip(lines, endings, strict=True))
    if not final:  # a partial last line (no terminator) is still a line
        content = content.rstrip(b"\r\n")
    expected = _read(scratch, kind, _file(kind, VALID[kind]))
    assert not isinstance(expected, InputError)
    got = _read(scratch, kind, content)
    assert repr(got) == repr(expected)


@KINDS
@settings(max_examples=30, deadline=None)
@given(extra=st.integers(min_value=-2, max_value=3).filter(lambda n: n != 0))
def test_wrong_field_count_names_the_line(scratch, kind, extra):
    header, first = ",".join(READERS[kind][1]), VALID[kind].splitlines()[0].decode()
    fields = first.split(",")
    row = ",".join(fields[:extra] if extra < 0 else fields + ["0"] * extra)
    err = _read(scratch, kind, f"{header}\n{first}\n{row}\n".encode())
    assert isinstance(err, InputError)
    assert err.line == 3


@KINDS
@settings(max_examples=40, deadline=None)
@given(
    column=st.integers(min_value=0, max_value=2),
    text=st.sampled_from(["nan", "inf", "-inf", "1e999", "0x10", "1,5", "", "abc", "1.2.3"]),
)
def test_non_numbers_and_out_of_range_numbers_name_line_and_column(scratch, kind, column, text):
    header = READERS[kind][1]
    fields = VALID[kind].splitlines()[0].decode().split(",")
    fields[column] = text
    outcome = _read(scratch, kind, (",".join(header) + "\n" + ",".join(fields) + "\n").encode())
    assert isinstance(outcome, InputError)
    assert outcome.line == 2


def test_overlong_line_and_invalid_utf8_are_input_errors(scratch):
    overlong = _read(scratch, "pings", _file("pings", b"0,1,0,0,5," + b"1" * 200_000 + b"\n"))
    assert isinstance(overlong, InputError) and overlong.line == 2
    latin1 = _read(scratch, "pings", _file("pings", b"0,1,0,0,5,1.3\xb5\n"))
    assert isinstance(latin1, InputError) and (latin1.line, latin1.column) == (2, "rtt_s")
    assert "\\udcb5" in str(latin1)  # the bad byte is shown, escaped, not raised on printing


def test_byte_order_mark_is_skipped(scratch):
    records = _read(scratch, "pings", b"\xef\xbb\xbf" + _file("pings", VALID["pings"]))
    assert not isinstance(records, InputError)
    assert len(records) == 3


@settings(max_examples=40, deadline=None)
@given(
    rows=st.lists(
        st.tuples(
            st.floats(min_value=0.0, max_value=1e6),
            st.integers(min_value=0, max_value=255),
            st.floats(min_value=-1e7, max_value=1e7, width=32),
            st.one_of(st.none(), st.floats(min_value=1e-3, max_value=4.0)),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_written_pings_read_back_exactly(scratch, rows):
    rows = sorted(rows, key=lambda row: row[0])  # time order (rtt may be None)
    body = "".join(
        f"{t!r},{node},{north!r},0,5,{'' if rtt is None else repr(rtt)}\n"
        for t, node, north, rtt in rows
    )
    pings = _read(scratch, "pings", _file("pings", body.encode()))
    assert not isinstance(pings, InputError)
    assert [(p.time_s, p.beacon_id, p.beacon_north_m, p.rtt_s) for p in pings] == [
        (t, node, float(north), rtt) for t, node, north, rtt in rows
    ]
