"""Line framing shared by the serial device drivers: bytes in, complete lines out.

Also the port plumbing both drivers share (:class:`PortLineReader`), their error type and how
they count and log a rejected line (:func:`count_rejection`).

Framing lives here and only here; parsing is the job of each device's own module.
"""

from __future__ import annotations

import enum
import logging
import time
from collections import Counter, deque
from typing import Any, Protocol

from lbl_estimator.errors import LblError

__all__ = [
    "DEFAULT_MAX_LINE_BYTES",
    "DeviceError",
    "LineFramer",
    "PortLineReader",
    "SerialPortLike",
    "count_rejection",
]

#: Longest line accepted by default, bytes (terminator excluded). NMEA caps a sentence at 82
#: characters and the deck box lines are ~20-60, so 256 leaves room without letting a stuck
#: port grow the buffer without bound.
DEFAULT_MAX_LINE_BYTES = 256


class RejectedLine(Protocol):
    """A line a driver refused: why (an enum member), the bytes and a short detail."""

    @property
    def reason(self) -> enum.Enum: ...
    @property
    def raw(self) -> bytes: ...
    @property
    def detail(self) -> str: ...


def count_rejection(
    log: logging.Logger,
    device_name: str,
    counts: Counter[Any],
    rejection: RejectedLine,
    error: Exception | None = None,
) -> None:
    """Count a rejected line by its reason in ``counts``; log it the first time for that reason
    (with the traceback of a parser failure, ``error``), then at debug level."""
    counts[rejection.reason] += 1
    count = counts[rejection.reason]
    log.log(
        logging.WARNING if count == 1 else logging.DEBUG,
        "%s: rejected line (%s, %s; %d so far): %r",
        device_name,
        rejection.reason.value,
        rejection.detail,
        count,
        rejection.raw[:120],
        exc_info=error if count == 1 else None,
    )


class LineFramer:
    """Split a byte stream into lines ended by CR or LF (CRLF counts once; blank lines dropped).

    A line longer than ``max_line_bytes`` is discarded up to its next terminator and counted in
    ``overlong_lines``; the bytes after that terminator are framed normally again.
    """

    def __init__(self, max_line_bytes: int = DEFAULT_MAX_LINE_BYTES) -> None:
        if max_line_bytes < 1:
            raise ValueError(f"max_line_bytes must be >= 1, got {max_line_bytes}")
        self.max_line_bytes = max_line_bytes
        self.overlong_lines = 0
        self._buffer = bytearray()
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete, non-empty lines they finish, in order."""
        *finished, rest = data.replace(b"\r", b"\n").split(b"\n")
        lines: list[bytes] = []
        for piece in finished:  # each ends at a terminator
            if self._discarding:
                self._discarding = False
            elif len(self._buffer) + len(piece) > self.max_line_bytes:
                self.overlong_lines += 1
            elif self._buffer or piece:
                lines.append(bytes(self._buffer + piece))
            self._buffer.clear()
        if not self._discarding:
            self._buffer += rest
            if len(self._buffer) > self.max_line_bytes:
                self.overlong_lines += 1
                self._discarding = True
                self._buffer.clear()
        return lines

    @property
    def pending(self) -> bytes:
        """Bytes of the line not yet terminated."""
        return bytes(self._buffer)

    def reset(self) -> None:
        """Forget the unterminated line (the overlong count is kept)."""
        self._buffer.clear()
        self._discarding = False


class DeviceError(LblError):
    """A device did not answer as expected: names the device, what was sent and what came back."""

    def __init__(self, device: str, reason: str, sent: bytes = b"", received: bytes = b"") -> None:
        self.device = device
        self.reason = reason
        self.sent = sent
        self.received = received
        message = f"{device}: {reason}"
        if sent:
            message += f" (sent {sent!r})"
        if received:
            message += f" (received {received!r})"
        super().__init__(message)


class SerialPortLike(Protocol):
    """The part of ``serial.Serial`` the drivers use."""

    timeout: float | None

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


class PortLineReader:
    """Complete lines from a serial port, waiting at most until a monotonic deadline.

    Port errors become :class:`DeviceError` naming ``device``: pyserial's ``SerialException``
    and the ``OSError`` it lets through unwrapped (``in_waiting`` on a pty whose other side is
    gone raises ``EIO``). Overlong lines are discarded by the framer and counted in
    :attr:`overlong_lines` (cumulative).
    """

    def __init__(
        self, port: SerialPortLike, device: str, max_line_bytes: int = DEFAULT_MAX_LINE_BYTES
    ) -> None:
        self.port = port
        self.device = device
        self._framer = LineFramer(max_line_bytes)
        self._lines: deque[bytes] = deque()

    @property
    def overlong_lines(self) -> int:
        """Lines discarded for being longer than ``max_line_bytes`` so far."""
        return self._framer.overlong_lines

    @property
    def max_line_bytes(self) -> int:
        """Longest line accepted, bytes."""
        return self._framer.max_line_bytes

    @property
    def pending(self) -> bytes:
        """Bytes received of a line not yet terminated."""
        return self._framer.pending

    def read_line(self, deadline_s: float) -> bytes | None:
        """The next complete line, or None once ``time.monotonic()`` reaches ``deadline_s``
        with no complete line received. Bytes already received are always taken, however
        late the call (a reader preempted past its deadline still gets them)."""
        while not self._lines:
            try:
                waiting = self.port.in_waiting
                if waiting:  # already received: no wait, so no timeout to set
                    chunk = self.port.read(waiting)
                else:
                    remaining = deadline_s - time.monotonic()
                    if remaining <= 0:
                        return None
                    self.port.timeout = remaining
                    chunk = self.port.read(1)
            except OSError as err:  # SerialException is one
                raise DeviceError(self.device, f"read failed: {err}") from err
            self._lines.extend(self._framer.feed(chunk))
        return self._lines.popleft()

    def discard_pending(self) -> int:
        """Drop everything received and not yet returned; returns the number of bytes dropped."""
        try:
            waiting = self.port.in_waiting
            stale = self.port.read(waiting) if waiting else b""
        except OSError as err:  # SerialException is one
            raise DeviceError(self.device, f"read failed: {err}") from err
        dropped = len(stale) + len(self._framer.pending) + sum(map(len, self._lines))
        self._lines.clear()
        self._framer.reset()
        return dropped

    def write(self, data: bytes) -> None:
        """Write and flush ``data``."""
        try:
            self.port.write(data)
            self.port.flush()
        except OSError as err:  # SerialException is one
            raise DeviceError(self.device, f"write failed: {err}", data) from err
