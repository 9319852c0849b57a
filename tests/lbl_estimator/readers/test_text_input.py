"""Bounded reading: size limits, FIFOs and devices that would block or never end, bad UTF-8."""

import os
import threading
import time
from pathlib import Path

import pytest

from lbl_estimator.errors import ReadError
from lbl_estimator.readers.text_input import read_bytes, read_text


def test_regular_file_is_read_whole_and_an_oversized_one_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "a.csv"
    path.write_bytes(b"x" * 1000)
    assert read_bytes(path, max_bytes=1000) == b"x" * 1000
    with pytest.raises(ReadError, match="1000 bytes; more than 999") as caught:
        read_bytes(path, max_bytes=999)
    assert caught.value.source == str(path)


def test_dev_zero_is_refused_at_the_limit_not_read_until_memory_runs_out() -> None:
    started = time.monotonic()
    with pytest.raises(ReadError, match="more than 1000000 bytes"):
        read_bytes("/dev/zero", max_bytes=10**6)
    assert time.monotonic() - started < 5.0


def test_fifo_without_a_writer_times_out(tmp_path: Path) -> None:
    fifo = tmp_path / "ranges.csv"
    os.mkfifo(fifo)
    started = time.monotonic()
    with pytest.raises(ReadError, match=r"no data for 0\.3 s") as caught:
        read_bytes(fifo, timeout_s=0.3)
    assert 0.3 <= time.monotonic() - started < 5.0
    assert caught.value.offset == 0


def test_fifo_is_read_to_the_writers_end(tmp_path: Path) -> None:
    fifo = tmp_path / "config.yaml"
    os.mkfifo(fifo)
    data = b"tat_s: 0.02\n" * 10_000  # more than a pipe buffer

    def write() -> None:
        with fifo.open("wb") as stream:
            stream.write(data)

    writer = threading.Thread(target=write)
    writer.start()
    try:
        assert read_bytes(fifo, timeout_s=10.0) == data
    finally:
        writer.join(timeout=10.0)


def test_folder_and_missing_file_are_read_errors(tmp_path: Path) -> None:
    with pytest.raises(ReadError, match="is a folder"):
        read_bytes(tmp_path)
    with pytest.raises(ReadError, match="cannot open: No such file"):
        read_bytes(tmp_path / "absent.yaml")


def test_bad_utf8_names_the_byte_offset(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_bytes(b"tat_s: 0.02\n\xff\xfe binary")
    with pytest.raises(ReadError) as caught:
        read_text(path)
    assert caught.value.offset == 12
    assert str(caught.value) == f"{path}, byte 12: not UTF-8 text: b'\\xff\\xfe binar'"
    path.write_bytes(b"\xef\xbb\xbfok")  # a byte-order mark is not text
    assert read_text(path) == "ok"
