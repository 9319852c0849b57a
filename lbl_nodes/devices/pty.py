"""Pseudo-terminal helpers for device emulators: a raw pty whose slave path a driver opens.

The emulator keeps the master side; the driver opens ``slave_path`` exactly as it would open
``/dev/ttyUSB0``. The slave side is also held open here so that the pty survives the driver
closing and reopening it (Linux reports EIO on the master while no slave is open). Ptys
ignore baud rate and have no modem lines.
"""

from __future__ import annotations

import errno
import os
import select
import time
import tty

from lbl_nodes.devices.closing import ClosedOnExit

__all__ = ["PtyFullError", "PtyPair", "open_pty"]

_READ_CHUNK = 4096


class PtyPair(ClosedOnExit):
    """A raw-mode pty: non-blocking master file descriptor plus the slave's device path."""

    def __init__(self, master_fd: int, slave_fd: int) -> None:
        self.master_fd = master_fd
        self._slave_fd = slave_fd
        self.slave_path = os.ttyname(slave_fd)
        self.closed = False

    def read_available(self) -> bytes:
        """Everything the slave side has written so far, without blocking (b"" if nothing)."""
        chunks: list[bytes] = []
        while True:
            try:
                chunk = os.read(self.master_fd, _READ_CHUNK)
            except BlockingIOError:
                break
            except OSError as err:
                if err.errno == errno.EIO:  # no slave open right now: nothing to read
                    break
                raise
            if not chunk:
                break
            chunks.append(chunk)
        return b"".join(chunks)

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until the master has input or ``timeout_s`` elapses; True when readable."""
        readable, _, _ = select.select([self.master_fd], [], [], max(0.0, timeout_s))
        return bool(readable)

    def write(self, data: bytes, timeout_s: float = 1.0) -> None:
        """Write all of ``data`` to the slave's input; TimeoutError if it stays full."""
        view = memoryview(data)
        deadline = time.monotonic() + timeout_s
        while view:
            try:
                written = os.write(self.master_fd, view)
            except BlockingIOError:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise PtyFullError(
                        f"pty {self.slave_path}: {len(view)} bytes not accepted in {timeout_s} s",
                        written=len(data) - len(view),
                    ) from None
                select.select([], [self.master_fd], [], remaining)
                continue
            view = view[written:]

    def close(self) -> None:
        """Close both sides (idempotent)."""
        if not self.closed:
            self.closed = True
            os.close(self.master_fd)
            os.close(self._slave_fd)


class PtyFullError(TimeoutError):
    """The slave's input stayed full: ``written`` bytes of the data went in, the rest did not."""

    def __init__(self, message: str, *, written: int) -> None:
        super().__init__(message)
        self.written = written


def open_pty() -> PtyPair:
    """Open a pty in raw mode (no echo, no CR/LF translation) with a non-blocking master."""
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd)
    os.set_blocking(master_fd, False)
    return PtyPair(master_fd, slave_fd)
