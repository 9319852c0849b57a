"""Line framing: CR, LF and CRLF terminators, split input, overlong lines."""

import time

import serial
from hypothesis import given
from hypothesis import strategies as st

from lbl_nodes.devices.framing import LineFramer, PortLineReader


def test_splits_on_cr_lf_and_crlf_and_drops_blank_lines():
    framer = LineFramer()
    assert framer.feed(b"one\rtwo\nthree\r\n\r\nfour") == [b"one", b"two", b"three"]
    assert framer.pending == b"four"
    assert framer.feed(b"\r") == [b"four"]


def test_overlong_line_is_discarded_and_counted_then_framing_resumes():
    framer = LineFramer(max_line_bytes=8)
    assert framer.feed(b"x" * 20 + b"\rok\r") == [b"ok"]
    assert framer.overlong_lines == 1


@given(
    lines=st.lists(
        st.binary(min_size=1, max_size=30).filter(lambda b: b"\r" not in b and b"\n" not in b),
        max_size=10,
    ),
    cut=st.integers(min_value=0, max_value=400),
)
def test_lines_survive_any_split_of_the_stream(lines, cut):
    stream = b"".join(line + b"\r\n" for line in lines)
    framer = LineFramer()
    assert framer.feed(stream[:cut]) + framer.feed(stream[cut:]) == lines


def _framed_byte_by_byte(chunks: list[bytes], max_line_bytes: int) -> tuple[list[bytes], int]:
    """The framing rules applied one byte at a time: the reference for the chunked framer."""
    lines, overlong, buffer, discarding = [], 0, bytearray(), False
    for byte in b"".join(chunks):
        if byte in b"\r\n":
            if not discarding and buffer:
                lines.append(bytes(buffer))
            buffer.clear()
            discarding = False
        elif not discarding:
            buffer.append(byte)
            if len(buffer) > max_line_bytes:
                overlong, discarding = overlong + 1, True
                buffer.clear()
    return lines, overlong


@given(
    chunks=st.lists(
        st.binary(max_size=40).map(lambda b: b.replace(b"\x00", b"\r").replace(b"\x01", b"\n")),
        max_size=8,
    ),
    max_line_bytes=st.integers(min_value=1, max_value=12),
)
def test_chunked_framing_matches_the_byte_by_byte_rules(chunks, max_line_bytes):
    framer = LineFramer(max_line_bytes)
    lines = [line for chunk in chunks for line in framer.feed(chunk)]
    assert (lines, framer.overlong_lines) == _framed_byte_by_byte(chunks, max_line_bytes)


def test_reader_takes_lines_already_received_even_past_its_deadline():
    port = serial.serial_for_url("loop://", timeout=0)
    port.write(b"$GPRMC,late\r\n")
    reader = PortLineReader(port, "GPS")
    assert reader.read_line(time.monotonic() - 1.0) == b"$GPRMC,late"
    assert reader.read_line(time.monotonic() - 1.0) is None
