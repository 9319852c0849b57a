"""Driver for the Benthos UDB-9000 deck box on a serial port (no ROS here).

The port is any ``serial.Serial``-like object (``read``, ``write``, ``in_waiting``,
``timeout``), so the same driver runs on ``/dev/ttyUSB0``, on the slave side of the emulator's
pty, or on ``loop://``. Framing is :class:`~lbl_nodes.devices.framing.LineFramer`'s job,
parsing :func:`~lbl_nodes.devices.udb9000_dialect.parse_reply_line`'s; this module sequences
commands and keeps the counts. Every line that is not a detection is a counted, logged failure
(a line the parser fails on, a defect, too); a port failure is a :class:`DeviceError`, the only
exception the read paths raise.

``ping()`` and ``read_reply()`` are separate so that a caller scheduling by GPS time can ping
at a precise instant and then wait until its window ends. Not thread-safe: one caller at a time.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field

import serial

from lbl_estimator.constants import NODE_LOCKOUT_S, WINDOW_S
from lbl_estimator.errors import ConfigError
from lbl_nodes.devices.closing import ClosedOnExit
from lbl_nodes.devices.framing import (
    DEFAULT_MAX_LINE_BYTES,
    DeviceError,
    PortLineReader,
    SerialPortLike,
    count_rejection,
)
from lbl_nodes.devices.udb9000_dialect import (
    NATIVE_DIALECT,
    DeckBoxDialect,
    DeckBoxReply,
    ParseFailure,
    ReplyFault,
    parse_reply_line,
)

__all__ = [
    "DeckBoxDriver",
    "DeckBoxSettings",
    "DeviceError",
    "PingResult",
    "open_deck_box",
]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True, kw_only=True)
class DeckBoxSettings:
    """What the driver configures on the box.

    Attributes:
        threshold: Global receive threshold (``ats21``), box units; determined by survey.
        interrogate_khz: Frequency the node transmits (the glider's ``XPDR_INT``), kHz.
        reply_khz: Frequency the glider answers on (``XPDR_REP``), kHz.
        listen_timeout_s: Listen timeout, s (the report's 4 s window).
        lockout_s: Detections earlier than this after the ping are dropped, s (report: 0.4 s).
        command_timeout_s: How long to wait for ``OK`` after each configuration command, s.
    """

    threshold: int
    interrogate_khz: float
    reply_khz: float
    listen_timeout_s: float = WINDOW_S
    lockout_s: float = NODE_LOCKOUT_S
    command_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("interrogate_khz", "reply_khz", "listen_timeout_s", "command_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(name, f"must be finite and > 0, got {value}")
        if not (math.isfinite(self.lockout_s) and 0 <= self.lockout_s < self.listen_timeout_s):
            raise ConfigError(
                "lockout_s", f"must be in [0, listen_timeout_s), got {self.lockout_s}"
            )
        if self.threshold < 0:
            raise ConfigError("threshold", f"must be >= 0, got {self.threshold}")


@dataclass(frozen=True, slots=True)
class PingResult:
    """Outcome of one interrogation's listening period.

    Attributes:
        rtt_s: Round-trip time reported by the box, s; None means no response.
        frequency_khz: Frequency of the detection, kHz; None with no response.
        raw: The detection line as received; None with no response.
        failures: Lines that arrived while listening and were not a valid detection.
    """

    rtt_s: float | None
    frequency_khz: float | None = None
    raw: bytes | None = None
    failures: tuple[ParseFailure, ...] = field(default=())

    @property
    def responded(self) -> bool:
        """True when a valid detection was received."""
        return self.rtt_s is not None


#: A listening period without a response or a failure (immutable, so one serves every time).
_NO_REPLY = PingResult(None)


class DeckBoxDriver(ClosedOnExit):
    """Configure the deck box, send interrogations, collect detections."""

    device_name = "UDB-9000"

    def __init__(
        self,
        port: SerialPortLike,
        settings: DeckBoxSettings,
        dialect: DeckBoxDialect = NATIVE_DIALECT,
        *,
        max_line_bytes: int = DEFAULT_MAX_LINE_BYTES,
    ) -> None:
        self.port = port
        self.settings = settings
        self.dialect = dialect
        self._reader = PortLineReader(port, self.device_name, max_line_bytes)
        self._failure_counts: Counter[ReplyFault] = Counter()
        self.ignored_lines = 0
        self.stale_bytes_discarded = 0
        self.last_ping_monotonic_s: float | None = None

    # -- counts -------------------------------------------------------------------------------
    @property
    def failure_counts(self) -> dict[ReplyFault, int]:
        """Lines that were not valid detections since the driver was made, by reason."""
        return dict(self._failure_counts)

    # -- commands -----------------------------------------------------------------------------
    def configure(self) -> None:
        """Send the dialect's configuration sequence; each command must be answered ``OK``.

        Raises:
            DeviceError: on ``ERROR`` or when no ``OK`` arrives within ``command_timeout_s``.
        """
        s = self.settings
        commands = self.dialect.configuration_commands(
            listen_timeout_s=s.listen_timeout_s,
            threshold=s.threshold,
            interrogate_khz=s.interrogate_khz,
            reply_khz=s.reply_khz,
            lockout_s=s.lockout_s,
        )
        self._discard_stale_input()
        for command in commands:
            self._command(command)

    def _command(self, command: str) -> None:
        sent = command.encode("ascii")
        self._reader.write(sent + self.dialect.line_ending)
        deadline = time.monotonic() + self.settings.command_timeout_s
        while (line := self._next_line(deadline)) is not None:
            if line == self.dialect.ok_reply:
                return
            if line == self.dialect.error_reply:
                raise DeviceError(self.device_name, "command refused", sent, line)
            if line != sent:  # an echo of the command is expected; anything else is noise
                self.ignored_lines += 1
                _log.debug(
                    "%s: ignored %r while waiting for OK to %r", self.device_name, line, sent
                )
        raise DeviceError(
            self.device_name,
            f"no {self.dialect.ok_reply!r} within {self.settings.command_timeout_s} s",
            sent,
            self._reader.pending,
        )

    def ping(self) -> float:
        """Send one interrogation now; returns ``time.monotonic()`` just after it was written.

        Input still pending from before (a late line of an earlier window) is discarded first,
        so that it can never be credited to this ping.
        """
        self._discard_stale_input()
        self._reader.write(self.dialect.line_ending)
        if self.dialect.pre_ping_pause_s > 0:
            time.sleep(self.dialect.pre_ping_pause_s)
        self._reader.write(self.dialect.ping_command.encode("ascii") + self.dialect.line_ending)
        self.last_ping_monotonic_s = time.monotonic()
        return self.last_ping_monotonic_s

    def read_reply(self, timeout_s: float) -> PingResult:
        """Wait up to ``timeout_s`` for a valid detection; the first one ends the wait."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        failures: list[ParseFailure] = []
        ping_echo = self.dialect.ping_command.encode("ascii")
        while (line := self._next_line(deadline, failures)) is not None:
            if line in (self.dialect.ok_reply, ping_echo):
                self.ignored_lines += 1
                continue
            try:
                parsed = parse_reply_line(
                    self.dialect, line, listen_timeout_s=self.settings.listen_timeout_s
                )
            except Exception as err:  # a parser defect: one lost line, never a stopped driver
                failure = ParseFailure(ReplyFault.PARSER_FAILURE, line, repr(err)[:80])
                self._record_failure(failure, failures, err)
                continue
            if isinstance(parsed, DeckBoxReply) and parsed.rtt_s < self.settings.lockout_s:
                parsed = ParseFailure(
                    ReplyFault.WITHIN_LOCKOUT,
                    parsed.raw,
                    f"{parsed.rtt_s} s < lockout {self.settings.lockout_s} s",
                )
            if isinstance(parsed, ParseFailure):
                self._record_failure(parsed, failures)
                continue
            return PingResult(parsed.rtt_s, parsed.frequency_khz, parsed.raw, tuple(failures))
        return PingResult(None, failures=tuple(failures)) if failures else _NO_REPLY

    # -- port plumbing ------------------------------------------------------------------------
    def _record_failure(
        self, failure: ParseFailure, failures: list[ParseFailure], error: Exception | None = None
    ) -> None:
        """Keep a failure, count and log it (:func:`~lbl_nodes.devices.framing.count_rejection`)."""
        failures.append(failure)
        count_rejection(_log, self.device_name, self._failure_counts, failure, error)

    def _discard_stale_input(self) -> None:
        dropped = self._reader.discard_pending()
        if dropped:
            self.stale_bytes_discarded += dropped
            _log.debug("%s: discarded %d stale bytes", self.device_name, dropped)

    def _next_line(
        self, deadline: float, failures: list[ParseFailure] | None = None
    ) -> bytes | None:
        """The next complete line, or None once ``deadline`` (monotonic s) has passed."""
        overlong_before = self._reader.overlong_lines
        line = self._reader.read_line(deadline)
        for _ in range(self._reader.overlong_lines - overlong_before):
            detail = f"line over {self._reader.max_line_bytes} bytes"
            overlong = ParseFailure(ReplyFault.OVERLONG, b"", detail)
            self._record_failure(overlong, [] if failures is None else failures)
        return line

    def close(self) -> None:
        """Close the port."""
        self.port.close()


def open_deck_box(
    url: str,
    settings: DeckBoxSettings,
    dialect: DeckBoxDialect = NATIVE_DIALECT,
    *,
    baudrate: int = 9600,
) -> DeckBoxDriver:
    """Open ``url`` (``/dev/ttyUSB0``, a pty path, ``loop://``, ...) 8N1 and wrap it in a driver.

    Raises:
        DeviceError: when the port cannot be opened.
    """
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=0)
    except (serial.SerialException, ValueError) as err:
        raise DeviceError(DeckBoxDriver.device_name, f"cannot open {url!r}: {err}") from err
    return DeckBoxDriver(port, settings, dialect)
