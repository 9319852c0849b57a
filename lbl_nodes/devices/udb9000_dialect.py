"""Everything the Benthos UDB-9000 deck box says and hears on its serial port, in one place.

No complete public manual of the UDB-9000 (or of the AT-440 transponder) exists to check this
against. What is here is pieced together from public driver code and one page of the UDB-9000
manual (M-270-10 Rev B); see ``/work/shared/notes/devices.md``. Every string is therefore a
*default* of :class:`DeckBoxDialect` that a user can override in configuration. Where each one
comes from:

=================================  ============================================================
item                               source / confidence
=================================  ============================================================
line ending CR                     manual page: commands and replies end with CR
``+++`` then CR                    manual page: escape to command mode. That the box answers it
                                   with ``OK`` is an *assumption* (Hayes-modem convention).
``ats15=6``                        manual page: S15 operating mode, 6 = continuous transpond /
                                   listen
``ats7=<s>``                       manual page: listen (response) timeout, seconds
``ats21*<n>``                      manual page: global receive threshold
``OK`` / ``ERROR`` answers         *assumption* (Hayes convention); the emulator answers so
``pi`` + CR after bare CR + pause  public driver code: a bare CR, a 300 ms pause, then ``pi``
native reply, 9 fields             manual page: field 0 received frequency, kHz (``12.00``),
                                   field 3 travel time, ms. Fields 1, 2, 4-8: meaning unknown.
DS-7000 emulation                  manual page: ``TX<freq>`` transmit frequency, ``FA ##.##``
                                   add a receive frequency, ``PI`` ping; reply of 4 fields and
                                   20-21 characters, field 1 frequency, field 3 time. Fields 0
                                   and 2: meaning unknown.
interrogate / reply frequency      native mode: the command is *not* in the public record, so
(native mode), deck-box lockout    the default sends nothing (set it on the front panel, or
                                   supply the string). The lockout is also enforced by the
                                   driver in software (replies earlier than it are dropped).
travel time = round trip           the report (Techy et al. 2010, Fig. 2) plots the deck box's
                                   number as round-trip time, TAT included
=================================  ============================================================

Unknown reply fields are written by the emulator as: native field 1 a ping counter, fields 2
and 4-8 ``0``; DS-7000 field 0 a three-digit ping counter, field 2 ``000``. The parser ignores
them (it checks only the field count). The number of decimals of the travel time is not known
either: the parser accepts any, the emulator writes ``travel_time_decimals`` (default 1, i.e.
0.1 ms).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from lbl_estimator.errors import ConfigError

__all__ = [
    "DS7000_DIALECT",
    "NATIVE_DIALECT",
    "DeckBoxDialect",
    "DeckBoxReply",
    "ParseFailure",
    "ReplyFault",
    "ReplyFormat",
    "format_reply",
    "parse_reply_line",
]


class ReplyFormat(enum.Enum):
    """Layout of the line the deck box prints for a detection."""

    NATIVE = "native"  # 9 space-separated fields: 0 frequency kHz, 3 travel time ms
    DS7000 = "ds7000"  # 4 fields, 20-21 characters: 1 frequency kHz, 3 travel time ms


class _Layout(NamedTuple):
    field_count: int
    frequency_field: int
    time_field: int


_LAYOUTS = {
    ReplyFormat.NATIVE: _Layout(field_count=9, frequency_field=0, time_field=3),
    ReplyFormat.DS7000: _Layout(field_count=4, frequency_field=1, time_field=3),
}

_LINE_ENDINGS = (b"\r", b"\n", b"\r\n")

#: Placeholders a configuration-command template may use (see configuration_commands).
TEMPLATE_FIELDS = ("listen_timeout_s", "threshold", "interrogate_khz", "reply_khz", "lockout_ms")


@dataclass(frozen=True, slots=True)
class DeckBoxDialect:
    """The deck box's command strings and reply format. Defaults: native UDB-9000 mode.

    Command templates are ``str.format`` strings over the names in ``TEMPLATE_FIELDS``;
    ``None`` means the command is not sent.

    Attributes:
        reply_format: Layout of a detection line.
        line_ending: Terminator written after every command (CR; the reader splits on CR or LF).
        escape_command: Sent first to enter command mode.
        mode_command: Operating mode (``ats15=6``: continuous transpond / listen).
        listen_timeout_command: Listen timeout, s (``ats7={listen_timeout_s:g}``).
        threshold_command: Receive threshold (``ats21*{threshold:d}``).
        interrogate_frequency_command: Transmit (interrogate) frequency; unknown in native mode.
        reply_frequency_command: Receive (reply) frequency; unknown in native mode.
        lockout_command: Deck-box receive lockout; not in the public record.
        ok_reply: The line that acknowledges a command.
        error_reply: The line that refuses a command.
        ping_command: One interrogation (``pi``).
        pre_ping_pause_s: Pause between the bare CR and the ping command, s (0.3 in the public
            driver; 0 is fine against the emulator).
        frequency_decimals: Decimals of the frequency field when formatting a reply.
        travel_time_decimals: Decimals of the travel-time field (ms) when formatting a reply.
        frequency_range_khz: Frequencies outside this closed range are parse failures, kHz.
    """

    reply_format: ReplyFormat = ReplyFormat.NATIVE
    line_ending: bytes = b"\r"
    escape_command: str = "+++"
    mode_command: str | None = "ats15=6"
    listen_timeout_command: str | None = "ats7={listen_timeout_s:g}"
    threshold_command: str | None = "ats21*{threshold:d}"
    interrogate_frequency_command: str | None = None
    reply_frequency_command: str | None = None
    lockout_command: str | None = None
    ok_reply: bytes = b"OK"
    error_reply: bytes = b"ERROR"
    ping_command: str = "pi"
    pre_ping_pause_s: float = 0.3
    frequency_decimals: int = 2
    travel_time_decimals: int = 1
    frequency_range_khz: tuple[float, float] = (7.0, 16.0)

    def __post_init__(self) -> None:
        if self.line_ending not in _LINE_ENDINGS:
            raise ConfigError(
                "line_ending", f"must be one of {_LINE_ENDINGS}, got {self.line_ending!r}"
            )
        for name in ("escape_command", "ping_command", *self._template_names()):
            text = getattr(self, name)
            if text is not None and ("\r" in text or "\n" in text or not text.strip()):
                raise ConfigError(name, f"must be non-blank and free of CR/LF, got {text!r}")
        if not math.isfinite(self.pre_ping_pause_s) or self.pre_ping_pause_s < 0:
            raise ConfigError("pre_ping_pause_s", f"must be >= 0 s, got {self.pre_ping_pause_s}")
        for name in ("frequency_decimals", "travel_time_decimals"):
            if not 0 <= getattr(self, name) <= 6:
                raise ConfigError(name, f"must be 0..6, got {getattr(self, name)}")
        low, high = self.frequency_range_khz
        if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
            raise ConfigError("frequency_range_khz", f"must be 0 < low <= high, got {low}, {high}")

    @staticmethod
    def _template_names() -> tuple[str, ...]:
        return (
            "mode_command",
            "listen_timeout_command",
            "threshold_command",
            "interrogate_frequency_command",
            "reply_frequency_command",
            "lockout_command",
        )

    def configuration_commands(
        self,
        *,
        listen_timeout_s: float,
        threshold: int,
        interrogate_khz: float,
        reply_khz: float,
        lockout_s: float,
    ) -> tuple[str, ...]:
        """The command lines (without line ending) that configure the box, escape first."""
        values = {
            "listen_timeout_s": listen_timeout_s,
            "threshold": threshold,
            "interrogate_khz": interrogate_khz,
            "reply_khz": reply_khz,
            "lockout_ms": round(lockout_s * 1000.0),
        }
        commands = [self.escape_command]
        for name in self._template_names():
            template = getattr(self, name)
            if template is None:
                continue
            try:
                commands.append(template.format(**values))
            except (KeyError, IndexError, ValueError) as err:
                raise ConfigError(
                    name, f"template {template!r} does not format with {TEMPLATE_FIELDS}: {err}"
                ) from err
        return tuple(commands)

    def command_prefixes(self) -> tuple[str, ...]:
        """Literal beginning of every configuration command (used by the emulator to accept)."""
        templates = [getattr(self, name) for name in self._template_names()]
        prefixes = [self.escape_command]
        prefixes += [t.split("{", 1)[0] for t in templates if t is not None]
        return tuple(p for p in prefixes if p)


NATIVE_DIALECT = DeckBoxDialect()

#: DS-7000 emulation. The frequency and ping commands come from the manual page; keeping the
#: ``ats`` registers and dropping ``ats15=6`` in this mode is an assumption.
DS7000_DIALECT = DeckBoxDialect(
    reply_format=ReplyFormat.DS7000,
    mode_command=None,
    interrogate_frequency_command="TX{interrogate_khz:.2f}",
    reply_frequency_command="FA {reply_khz:.2f}",
    ping_command="PI",
)


@dataclass(frozen=True, slots=True)
class DeckBoxReply:
    """One detection as the deck box reported it.

    Attributes:
        frequency_khz: Received (reply) frequency, kHz.
        rtt_s: Round-trip travel time, s (the box's ms divided by 1000).
        raw: The line as received, terminator removed.
    """

    frequency_khz: float
    rtt_s: float
    raw: bytes


class ReplyFault(enum.Enum):
    """Why a line from the deck box is not a detection. Values are stable strings for logs."""

    NOT_ASCII = "not_ascii"
    FIELD_COUNT = "wrong_field_count"
    NOT_NUMERIC = "not_numeric"
    NON_FINITE = "non_finite"
    FREQUENCY_OUT_OF_RANGE = "frequency_out_of_range"
    NEGATIVE_TIME = "negative_time"
    BEYOND_LISTEN_TIMEOUT = "beyond_listen_timeout"
    # Found by the driver, never by parse_reply_line:
    OVERLONG = "overlong_line"  # longer than the framer's limit, discarded unread
    WITHIN_LOCKOUT = "within_lockout"  # a detection earlier than the lockout time
    PARSER_FAILURE = "parser_failure"  # the parser raised (a defect): counted, logged, skipped


@dataclass(frozen=True, slots=True)
class ParseFailure:
    """A line that is not a detection: the reason, the bytes, and a short human detail."""

    reason: ReplyFault
    raw: bytes
    detail: str = ""


def format_reply(
    dialect: DeckBoxDialect, frequency_khz: float, rtt_s: float, *, sequence: int = 0
) -> bytes:
    """The exact detection line the deck box would print, terminator included.

    Args:
        dialect: Reply format and decimals.
        frequency_khz: Received frequency, kHz.
        rtt_s: Round-trip travel time, s (>= 0).
        sequence: Ping counter written into an unknown field (see the module docstring).

    Raises:
        ValueError: for a negative or non-finite time or frequency.
    """
    if not (math.isfinite(rtt_s) and rtt_s >= 0):
        raise ValueError(f"rtt_s must be finite and >= 0, got {rtt_s}")
    if not (math.isfinite(frequency_khz) and frequency_khz > 0):
        raise ValueError(f"frequency_khz must be finite and > 0, got {frequency_khz}")
    frequency = f"{frequency_khz:.{dialect.frequency_decimals}f}"
    decimals = dialect.travel_time_decimals
    time_ms = rtt_s * 1000.0
    if dialect.reply_format is ReplyFormat.NATIVE:
        fields = [frequency, str(sequence), "0", f"{time_ms:.{decimals}f}", "0", "0", "0", "0", "0"]
    else:
        width = 5 + (decimals + 1 if decimals else 0)  # five integer digits, zero-padded
        fields = [f"{sequence % 1000:03d}", frequency, "000", f"{time_ms:0{width}.{decimals}f}"]
    return " ".join(fields).encode("ascii") + dialect.line_ending


def _number(fields: list[str], index: int, what: str, raw: bytes) -> float | ParseFailure:
    try:
        value = float(fields[index])
    except ValueError:
        return ParseFailure(ReplyFault.NOT_NUMERIC, raw, f"{what} field {index}: {fields[index]!r}")
    if not math.isfinite(value):
        return ParseFailure(ReplyFault.NON_FINITE, raw, f"{what} field {index}: {fields[index]!r}")
    return value


def parse_reply_line(  # noqa: PLR0911 (one return per failure reason)
    dialect: DeckBoxDialect, line: bytes, *, listen_timeout_s: float
) -> DeckBoxReply | ParseFailure:
    """Parse one line (terminator optional) into a detection or a failure; never raises.

    Args:
        dialect: Reply format.
        line: Raw bytes of one line.
        listen_timeout_s: Times above this (s) cannot be genuine and are failures.
    """
    raw = line.rstrip(b"\r\n")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        return ParseFailure(ReplyFault.NOT_ASCII, raw, "bytes outside ASCII")
    layout = _LAYOUTS[dialect.reply_format]
    fields = text.split()
    if len(fields) != layout.field_count:
        return ParseFailure(
            ReplyFault.FIELD_COUNT, raw, f"{len(fields)} fields, expected {layout.field_count}"
        )
    frequency_khz = _number(fields, layout.frequency_field, "frequency", raw)
    if isinstance(frequency_khz, ParseFailure):
        return frequency_khz
    time_ms = _number(fields, layout.time_field, "travel time", raw)
    if isinstance(time_ms, ParseFailure):
        return time_ms
    low, high = dialect.frequency_range_khz
    if not low <= frequency_khz <= high:
        return ParseFailure(
            ReplyFault.FREQUENCY_OUT_OF_RANGE, raw, f"{frequency_khz} kHz not in [{low}, {high}]"
        )
    if time_ms < 0:
        return ParseFailure(ReplyFault.NEGATIVE_TIME, raw, f"{time_ms} ms")
    rtt_s = time_ms / 1000.0
    if rtt_s > listen_timeout_s:
        return ParseFailure(
            ReplyFault.BEYOND_LISTEN_TIMEOUT,
            raw,
            f"{rtt_s} s > listen timeout {listen_timeout_s} s",
        )
    return DeckBoxReply(frequency_khz=frequency_khz, rtt_s=rtt_s, raw=raw)
