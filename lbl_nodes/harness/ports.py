"""Room: harness. Counting the bytes on the simulated serial lines (the byte barrier).

A pty delivers what one side wrote a little later on the other side, so in simulation every
participant counts the bytes it wrote and read (:class:`CountingPort` on a driver's pyserial
port, :class:`CountingPty` on an emulator's pty) and a reader first waits
(:func:`wait_until_received`) until everything its peer announced has arrived.
"""

from __future__ import annotations

import fcntl
import select
import struct
import termios
import time
from typing import Any

from lbl_nodes.devices.pty import PtyFullError

__all__ = ["CountingPort", "CountingPty", "wait_until_received"]


def _inq(fd: int) -> int:
    """Bytes waiting to be read on a tty file descriptor (FIONREAD)."""
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def wait_until_received(fd: int, already_read: int, target: int, timeout_s: float) -> bool:
    """Wait until ``already_read`` + bytes waiting on ``fd`` >= ``target``; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while already_read + _inq(fd) < target:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        select.select([fd], [], [], min(remaining, 0.001))
    return True


class CountingPort:
    """A pyserial port wrapper counting the bytes read and written (sim byte barrier)."""

    def __init__(self, port: Any) -> None:
        self._port = port
        self.bytes_read = 0
        self.bytes_written = 0

    @property
    def in_waiting(self) -> int:
        """Bytes waiting in the receive buffer."""
        return int(self._port.in_waiting)

    @property
    def timeout(self) -> float | None:
        """Read timeout of the wrapped port, s."""
        return self._port.timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self._port.timeout = value

    def reset_input_buffer(self) -> None:
        """Discard everything received and not read, in the driver's buffers too (tcflush)."""
        self._port.reset_input_buffer()

    def read(self, size: int = 1) -> bytes:
        """Read like pyserial, counting."""
        data = self._port.read(size)
        self.bytes_read += len(data)
        return bytes(data)

    def write(self, data: bytes) -> int | None:
        """Write like pyserial, counting."""
        written = self._port.write(data)
        self.bytes_written += len(data) if written is None else written
        return written

    def flush(self) -> None:
        """Flush the wrapped port."""
        self._port.flush()

    def fileno(self) -> int:
        """File descriptor of the wrapped port."""
        return int(self._port.fileno())

    def close(self) -> None:
        """Close the wrapped port."""
        self._port.close()


class CountingPty:
    """A :class:`~lbl_nodes.devices.pty.PtyPair` wrapper counting bytes read and written."""

    def __init__(self, pty: Any) -> None:
        self._pty = pty
        self.bytes_read = 0
        self.bytes_written = 0

    @property
    def master_fd(self) -> int:
        """Master side file descriptor."""
        return int(self._pty.master_fd)

    @property
    def slave_path(self) -> str:
        """Device path a driver opens."""
        return str(self._pty.slave_path)

    @property
    def closed(self) -> bool:
        """Whether the pty is closed."""
        return bool(self._pty.closed)

    def read_available(self) -> bytes:
        """Everything the slave side wrote so far, counting."""
        data = self._pty.read_available()
        self.bytes_read += len(data)
        return bytes(data)

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until readable or timeout."""
        return bool(self._pty.wait_readable(timeout_s))

    def write(self, data: bytes, timeout_s: float = 1.0) -> None:
        """Write all of ``data``, counting (a partial write too: the reader gets those bytes)."""
        try:
            self._pty.write(data, timeout_s)
        except PtyFullError as err:
            self.bytes_written += err.written
            raise
        self.bytes_written += len(data)

    def close(self) -> None:
        """Close the pty."""
        self._pty.close()
