"""Line framing: CR, LF and CRLF terminators, split input, overlong lines."""

from hypothesis import given
from hypothesis import strategies as st

from lbl_nodes.devices.framing import LineFramer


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
