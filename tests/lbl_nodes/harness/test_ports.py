"""The byte barrier on real ptys: byte counting, the wait for a peer's bytes."""

from __future__ import annotations

import os
import threading

import pytest
import serial

from lbl_nodes.devices.pty import PtyFullError, open_pty
from lbl_nodes.harness.ports import CountingPort, CountingPty, wait_until_received


def test_counting_wrappers_count_both_directions() -> None:
    with open_pty() as raw:
        pty = CountingPty(raw)
        port = CountingPort(serial.serial_for_url(raw.slave_path, timeout=0))
        try:
            pty.write(b"$GPRMC,hello\r\n")
            assert wait_until_received(port.fileno(), port.bytes_read, 14, timeout_s=2.0)
            port.timeout = 0.5
            assert port.read(14) == b"$GPRMC,hello\r\n"
            assert (pty.bytes_written, port.bytes_read) == (14, 14)
            port.write(b"pi\r")
            assert wait_until_received(pty.master_fd, pty.bytes_read, 3, timeout_s=2.0)
            assert pty.read_available() == b"pi\r"
            assert (port.bytes_written, pty.bytes_read) == (3, 3)
        finally:
            port.close()


def test_a_partial_write_into_a_full_pty_is_counted() -> None:
    """Nobody reads: the pty fills mid-burst; the count is what the reader will get."""
    with open_pty() as raw:
        pty = CountingPty(raw)
        burst = b"$GPRMC," + b"x" * 300 + b"\r\n"
        with pytest.raises(PtyFullError):
            for _ in range(10_000):
                pty.write(burst, timeout_s=0.0)
        assert pty.bytes_written % len(burst) != 0  # the last burst went in partly
        reader = os.open(raw.slave_path, os.O_RDONLY | os.O_NONBLOCK)  # no flush on open
        try:
            received = 0
            while wait_until_received(reader, received, received + 1, timeout_s=0.2):
                received += len(os.read(reader, 65536))
            assert received == pty.bytes_written
        finally:
            os.close(reader)


def test_wait_returns_false_when_bytes_never_come() -> None:
    with open_pty() as raw:
        assert not wait_until_received(raw.master_fd, 0, 1, timeout_s=0.05)


def test_wait_sees_bytes_written_later_by_another_thread() -> None:
    with open_pty() as raw:
        slave = os.open(raw.slave_path, os.O_RDWR | os.O_NOCTTY)
        try:
            writer = threading.Timer(0.02, os.write, (slave, b"x" * 100))
            writer.start()
            assert wait_until_received(raw.master_fd, 0, 100, timeout_s=5.0)
            writer.join()
        finally:
            os.close(slave)
