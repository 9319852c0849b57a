"""Room: devices (ROS-free). An emulated UDB-9000 deck box on a pty, for tests, demos and
simulation (no ROS here).

The emulator owns the master side of a pty; the driver opens :attr:`DeckBoxEmulator.slave_path`
like a real port. Configuration commands (lines beginning like one of the dialect's commands)
are answered ``OK``, anything else but the ping command ``ERROR``. On each ping the emulator
either asks ``reply_source(ping_time_s)`` for a round-trip time (None = no response) and writes
the detection line when ``clock()`` reaches ping time + rtt, or, without a reply source, puts
the ping time on :attr:`pings` for someone else to answer later with :meth:`write_reply`.

Two ways to run it: :meth:`start` / :meth:`stop` (a thread on the wall clock), or :meth:`poll`
called by a simulated-time loop with ``clock`` returning simulated time.

Fault injection: :meth:`unplug` closes the pty as a pulled USB cable would (the driver's port
then fails), :meth:`replug` opens a new one (a new device path, as a replugged adapter gets).
"""

from __future__ import annotations

import heapq
import logging
import os
import queue
import select
import threading
import time
from collections.abc import Callable

from lbl_nodes.devices.closing import ClosedOnExit
from lbl_nodes.devices.framing import LineFramer
from lbl_nodes.devices.pty import PtyPair, open_pty
from lbl_nodes.devices.udb9000_dialect import NATIVE_DIALECT, DeckBoxDialect, format_reply

__all__ = ["DeckBoxEmulator", "ReplySource"]

_log = logging.getLogger(__name__)

#: ping time (s, on the emulator's clock) -> round-trip time (s) or None for no response
ReplySource = Callable[[float], float | None]

_MAX_IDLE_WAIT_S = 0.5


class DeckBoxEmulator(ClosedOnExit):
    """A deck box answering on a pty in the exact bytes of ``dialect``.

    Args:
        dialect: Command strings and reply format to speak.
        reply_source: Called on each ping; None queues the ping on :attr:`pings` instead.
        reply_khz: Frequency written in replies produced from ``reply_source``, kHz.
        clock: Time source for ping times and for when scheduled replies are due, s.
    """

    def __init__(
        self,
        dialect: DeckBoxDialect = NATIVE_DIALECT,
        reply_source: ReplySource | None = None,
        *,
        reply_khz: float = 12.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.dialect = dialect
        self.reply_source = reply_source
        self.reply_khz = reply_khz
        self.clock = clock
        self.pty = open_pty()
        self.pings: queue.Queue[float] = queue.Queue()
        self.commands_received: list[str] = []
        self.ping_count = 0
        self.replies_written = 0
        self.replies_lost = 0  # due while unplugged
        self.plugged = True
        self._framer = LineFramer()
        self._prefixes = dialect.command_prefixes()
        self._ping_line = dialect.ping_command.encode("ascii")
        self._due: list[tuple[float, int, float]] = []  # (due time, ping number, rtt_s)
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._wake_read, self._wake_write = os.pipe()
        self._thread: threading.Thread | None = None

    @property
    def slave_path(self) -> str:
        """Device path the driver opens."""
        return self.pty.slave_path

    # -- step-able API --------------------------------------------------------------------------
    def poll(self) -> int:
        """Handle all input available now, then write replies now due; returns lines handled."""
        if not self.plugged:
            return 0
        lines = self._framer.feed(self.pty.read_available())
        for line in lines:
            self._handle(line)
        now = self.clock()
        while self._due and self._due[0][0] <= now:
            _, sequence, rtt_s = heapq.heappop(self._due)
            self._write(format_reply(self.dialect, self.reply_khz, rtt_s, sequence=sequence))
        return len(lines)

    def next_due_s(self) -> float | None:
        """Clock time at which the next scheduled reply is due, or None."""
        return self._due[0][0] if self._due else None

    def write_reply(self, rtt_s: float, frequency_khz: float | None = None) -> bytes:
        """Write one detection line now (thread-safe); returns the bytes written."""
        frequency = self.reply_khz if frequency_khz is None else frequency_khz
        line = format_reply(self.dialect, frequency, rtt_s, sequence=self.ping_count)
        self._write(line)
        return line

    def unplug(self) -> None:
        """Close the pty (the driver side sees the device vanish); replies are lost until
        :meth:`replug`."""
        self.pty.close()
        self.plugged = False

    def replug(self, pty: PtyPair | None = None) -> None:
        """Attach a new pty (default: open one); a half-received line is forgotten."""
        self.pty = open_pty() if pty is None else pty
        self._framer = LineFramer()
        self.plugged = True

    def write_line(self, raw: bytes) -> None:
        """Write arbitrary bytes followed by the line ending (fault injection)."""
        self._write(raw + self.dialect.line_ending, count_reply=False)

    def _handle(self, line: bytes) -> None:
        if line == self._ping_line:
            self.ping_count += 1
            ping_time_s = self.clock()
            if self.reply_source is None:
                self.pings.put(ping_time_s)
                return
            rtt_s = self.reply_source(ping_time_s)
            if rtt_s is not None:
                heapq.heappush(self._due, (ping_time_s + rtt_s, self.ping_count, rtt_s))
            return
        text = line.decode("ascii", errors="replace")
        self.commands_received.append(text)
        known = any(text.startswith(prefix) for prefix in self._prefixes)
        if not known:
            _log.debug("emulated deck box: unknown command %r", line)
        answer = self.dialect.ok_reply if known else self.dialect.error_reply
        self._write(answer + self.dialect.line_ending, count_reply=False)

    def _write(self, data: bytes, *, count_reply: bool = True) -> None:
        with self._write_lock:
            if not self.plugged:
                self.replies_lost += int(count_reply)
                return
            self.pty.write(data)
            if count_reply:
                self.replies_written += 1

    # -- threaded mode ------------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Poll until :meth:`stop`, waking on input or when the next reply is due."""
        while not self._stop.is_set():
            self.poll()
            due = self.next_due_s()
            wait_s = _MAX_IDLE_WAIT_S if due is None else min(_MAX_IDLE_WAIT_S, due - self.clock())
            fds = [self.pty.master_fd, self._wake_read] if self.plugged else [self._wake_read]
            select.select(fds, [], [], max(0.0, wait_s))

    def start(self) -> DeckBoxEmulator:
        """Run :meth:`serve_forever` in a daemon thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("emulator already started")
        self._thread = threading.Thread(
            target=self.serve_forever, name="udb9000-emulator", daemon=True
        )
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread started by :meth:`start` (no-op if not running)."""
        self._stop.set()
        os.write(self._wake_write, b"x")
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def close(self) -> None:
        """Stop and release the pty (idempotent)."""
        if self._wake_read < 0:
            return
        self.stop()
        os.close(self._wake_read)
        os.close(self._wake_write)
        self._wake_read = self._wake_write = -1
        self.pty.close()
