"""Room: devices (ROS-free). Start-up self-check of a field ranging node: deck box, GPS and laptop
clock, in plain words.

Run by the ranging node in the field (its serial port strategy) after it opened its ports and before
it starts ranging. Each problem found is a :class:`Finding` with a message for the person at the
laptop (what is wrong, what to check); the node prints them and exits with the first finding's
code (:class:`Problem`, checks in the order below), else prints a one-line summary and starts.

1. Deck box: the configuration commands (``+++`` first) must each be answered ``OK`` within
   the driver's ``command_timeout_s`` (skipped when ``configure_deck_box`` is false).
2. GPS: listen for at most ``selfcheck_gps_s`` (stopping as soon as all is well): NMEA fixes
   must arrive, at least one with a valid position, and the GPS time must advance.
3. Laptop clock: ``time.time()`` at the arrival of each valid fix minus the fix's time; the
   smallest difference (the least-delayed sentence) must be within ``clock_tolerance_s``. It
   includes the receiver's output delay and the sentence's transmission (an RMC of ~70
   characters takes ~0.15 s at 4800 baud), so a healthy laptop reads slightly positive.

The collecting functions do the I/O with timeouts; the judging functions are pure.
"""

from __future__ import annotations

import enum
import itertools
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import NamedTuple

from lbl_nodes.devices.framing import DeviceError
from lbl_nodes.devices.nmea import GpsFix, NmeaReader
from lbl_nodes.devices.udb9000 import DeckBoxDriver
from lbl_nodes.params import RangingNodeConfig

__all__ = [
    "DeckBoxAnswer",
    "Finding",
    "GpsObservation",
    "GpsSample",
    "Problem",
    "SelfCheckReport",
    "check_deck_box",
    "clock_offset_s",
    "deck_box_findings",
    "gps_findings",
    "listen_to_gps",
    "run_field_selfcheck",
    "run_selfcheck",
]


class Problem(enum.Enum):
    """What the self-check can find wrong; the value is the node's exit code."""

    DECK_BOX_SILENT = 10  # no OK to a configuration command (no answer, or not OK)
    DECK_BOX_REFUSED = 11  # ERROR to a configuration command
    GPS_SILENT = 20  # no NMEA fix sentence at all
    GPS_NO_FIX = 21  # sentences, but never a valid position
    GPS_TIME_STUCK = 22  # the GPS time does not advance
    CLOCK_OFFSET = 23  # laptop clock off from GPS time by more than the tolerance


@dataclass(frozen=True)
class Finding:
    """One problem and the plain-words message for the person at the laptop."""

    problem: Problem
    message: str

    @property
    def exit_code(self) -> int:
        """Process exit code of this problem."""
        return self.problem.value


class DeckBoxAnswer(NamedTuple):
    """How the deck box answered its configuration.

    ``error`` is the driver's DeviceError (None: every command was answered ``OK``);
    ``refused`` is True when the box answered ``ERROR``; ``other_lines`` counts lines that
    were neither ``OK`` nor an echo (noise, e.g. a wrong baud rate).
    """

    error: DeviceError | None
    refused: bool
    other_lines: int


class GpsSample(NamedTuple):
    """A fix and the laptop clock (``time.time()``, s since the epoch) when it arrived."""

    laptop_time_s: float
    fix: GpsFix


class GpsObservation(NamedTuple):
    """What the GPS port delivered while the self-check listened for ``listened_s`` s."""

    samples: tuple[GpsSample, ...]
    rejected_lines: int
    listened_s: float


@dataclass(frozen=True)
class SelfCheckReport:
    """Findings (empty: all well), what was confirmed, and the check's wall duration, s."""

    findings: tuple[Finding, ...]
    confirmed: tuple[str, ...]
    duration_s: float

    @property
    def passed(self) -> bool:
        """True when nothing is wrong."""
        return not self.findings

    @property
    def exit_code(self) -> int:
        """0 when passed, else the first finding's code."""
        return self.findings[0].exit_code if self.findings else 0

    def text(self) -> str:
        """The report as printed at start-up."""
        if self.passed:
            return f"self-check passed in {self.duration_s:.1f} s: " + "; ".join(self.confirmed)
        lines = [f"self-check FAILED (exit code {self.exit_code}):"]
        lines += [f"  [{f.exit_code}] {f.message}" for f in self.findings]
        return "\n".join(lines)


# -- deck box --------------------------------------------------------------------------------
def check_deck_box(driver: DeckBoxDriver) -> DeckBoxAnswer:
    """Send the configuration (``driver.configure()``); never raises for a device problem."""
    ignored_before = driver.ignored_lines
    try:
        driver.configure()
    except DeviceError as err:
        refused = err.received == driver.dialect.error_reply
        return DeckBoxAnswer(err, refused, driver.ignored_lines - ignored_before)
    return DeckBoxAnswer(None, False, driver.ignored_lines - ignored_before)


def deck_box_findings(
    answer: DeckBoxAnswer, *, url: str, baud: int, timeout_s: float
) -> list[Finding]:
    """Plain-words findings of the deck box's answer (pure)."""
    error = answer.error
    if error is None:
        return []
    sent = error.sent.decode("ascii", errors="replace")
    if answer.refused:
        return [
            Finding(
                Problem.DECK_BOX_REFUSED,
                f"the deck box on {url} refused the configuration command {sent!r} (it "
                "answered ERROR): check deck_box_dialect (native | ds7000) against the box's "
                "mode, and the command strings for this firmware.",
            )
        ]
    if answer.other_lines or error.received:
        heard = (
            f"it sent {answer.other_lines} line(s) that were not OK"
            if answer.other_lines
            else f"it sent {error.received[:40]!r}"
        )
        hint = (
            f"this usually means a wrong baud rate: set deck_box_baud (now {baud}) to the "
            "box's serial setting, 8 data bits, no parity, 1 stop bit."
        )
    else:
        heard = "nothing came back at all"
        hint = (
            "check that the deck box is powered on, the RS-232 cable is plugged into the "
            "box's host port and the USB-serial adapter, and deck_box_url names that adapter "
            f"(ls -l /dev/serial/by-id/); baud rate {baud}."
        )
    return [
        Finding(
            Problem.DECK_BOX_SILENT,
            f"the deck box on {url} is not answering its configuration: no 'OK' to {sent!r} "
            f"within {timeout_s:g} s, {heard}; {hint}",
        )
    ]


# -- GPS -------------------------------------------------------------------------------------
def _time_advanced(samples: Sequence[GpsSample]) -> bool:
    times = [sample.fix.gps_time_s for sample in samples]
    rising = all(later >= earlier for earlier, later in itertools.pairwise(times))
    return len(times) >= 2 and times[-1] > times[0] and rising


def _healthy(samples: Sequence[GpsSample]) -> bool:
    return _time_advanced(samples) and any(sample.fix.fix_valid for sample in samples)


def listen_to_gps(
    reader: NmeaReader, listen_s: float, clock: Callable[[], float] = time.time
) -> GpsObservation:
    """Read fixes for at most ``listen_s`` s, stopping once time advanced with a valid fix."""
    start = time.monotonic()
    deadline = start + listen_s
    rejected_before = sum(reader.rejection_counts.values())
    samples: list[GpsSample] = []
    while not _healthy(samples) and (remaining := deadline - time.monotonic()) > 0:
        fix = reader.read_fix(remaining)
        if fix is not None:
            samples.append(GpsSample(clock(), fix))
    # Take the fixes already framed (e.g. the GGA after the RMC that ended the wait): left in
    # the reader, they would wait for the caller's next select() on the port.
    while (fix := reader.read_fix(0.0)) is not None:
        samples.append(GpsSample(clock(), fix))
    rejected = sum(reader.rejection_counts.values()) - rejected_before
    return GpsObservation(tuple(samples), rejected, time.monotonic() - start)


def clock_offset_s(samples: Sequence[GpsSample]) -> float | None:
    """Laptop clock minus GPS time, s: the smallest arrival-minus-fix-time of the valid fixes
    (the least-delayed sentence); None without a valid fix."""
    offsets = [s.laptop_time_s - s.fix.gps_time_s for s in samples if s.fix.fix_valid]
    return min(offsets) if offsets else None


def _utc(time_s: float) -> str:
    return datetime.fromtimestamp(time_s, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def gps_findings(
    observation: GpsObservation,
    *,
    url: str,
    baud: int,
    clock_tolerance_s: float,
) -> list[Finding]:
    """Plain-words findings of what the GPS delivered (pure)."""
    samples = observation.samples
    listened = f"{observation.listened_s:.1f} s"
    if not samples:
        if observation.rejected_lines:
            why = (
                f"{observation.rejected_lines} line(s) arrived but none was valid NMEA: this "
                f"usually means a wrong baud rate; set gps_baud (now {baud}; a GPS 17x HVS "
                "sends at 4800 unless reconfigured)."
            )
        else:
            why = (
                "no data arrived at all: check the GPS power, its data wire to the "
                "USB-serial adapter's receive pin, and that gps_url names that adapter "
                "(ls -l /dev/serial/by-id/)."
            )
        return [Finding(Problem.GPS_SILENT, f"the GPS on {url} sent no fix in {listened}: {why}")]
    findings: list[Finding] = []
    if not any(sample.fix.fix_valid for sample in samples):
        satellites = max((s.fix.num_satellites or 0 for s in samples), default=0)
        findings.append(
            Finding(
                Problem.GPS_NO_FIX,
                f"the GPS on {url} has no position fix ({len(samples)} sentences in "
                f"{listened}, all without a fix, {satellites} satellites used): give the "
                "antenna open sky, clear of the mast and cabin, and start again once it has a "
                "fix (after a long power-off or a long move the first fix takes minutes).",
            )
        )
    if not _time_advanced(samples):
        times = sorted({_utc(s.fix.gps_time_s) for s in samples})
        findings.append(
            Finding(
                Problem.GPS_TIME_STUCK,
                f"the GPS time on {url} is not advancing ({len(samples)} sentences in "
                f"{listened}, times {', '.join(times[:3])}): the receiver is repeating a stale "
                "time; power-cycle the GPS, and check that nothing else replays data into this "
                "port.",
            )
        )
    offset = clock_offset_s(samples)
    if offset is not None and abs(offset) > clock_tolerance_s:
        side = "ahead of" if offset > 0 else "behind"
        findings.append(
            Finding(
                Problem.CLOCK_OFFSET,
                f"the laptop clock is {abs(offset):.2f} s {side} GPS time (tolerance "
                f"{clock_tolerance_s:g} s; GPS says {_utc(samples[-1].fix.gps_time_s)}). "
                "With a network: 'sudo timedatectl set-ntp true', then 'chronyc tracking' "
                "shows the offset and 'sudo chronyc makestep' steps the clock. Without one, "
                "step it by the measured offset: "
                f"sudo date -s \"@$(python3 -c 'import time; print(time.time() {-offset:+.3f})')\""
                " and run the node again.",
            )
        )
    return findings


def _gps_confirmed(observation: GpsObservation) -> list[str]:
    valid = [s.fix for s in observation.samples if s.fix.fix_valid]
    satellites = max((fix.num_satellites or 0 for fix in valid), default=0)
    offset = clock_offset_s(observation.samples)
    confirmed = [f"GPS fix ({satellites} satellites), GPS time advancing"]
    if offset is not None:
        confirmed.append(f"laptop clock {offset:+.2f} s from GPS time")
    return confirmed


# -- all checks ------------------------------------------------------------------------------
def run_selfcheck(
    deck_box: DeckBoxDriver | None,
    gps: NmeaReader,
    *,
    deck_box_url: str,
    deck_box_baud: int,
    gps_url: str,
    gps_baud: int,
    gps_listen_s: float,
    clock_tolerance_s: float,
) -> SelfCheckReport:
    """Check the deck box (None: skip it), then the GPS and the laptop clock."""
    start = time.monotonic()
    findings: list[Finding] = []
    confirmed: list[str] = []
    if deck_box is not None:
        answer = check_deck_box(deck_box)
        findings += deck_box_findings(
            answer,
            url=deck_box_url,
            baud=deck_box_baud,
            timeout_s=deck_box.settings.command_timeout_s,
        )
        if answer.error is None:
            confirmed.append("deck box answered its configuration")
    observation = listen_to_gps(gps, gps_listen_s)
    gps_found = gps_findings(
        observation, url=gps_url, baud=gps_baud, clock_tolerance_s=clock_tolerance_s
    )
    findings += gps_found
    if not gps_found:
        confirmed += _gps_confirmed(observation)
    return SelfCheckReport(tuple(findings), tuple(confirmed), time.monotonic() - start)


def run_field_selfcheck(
    deck_box: DeckBoxDriver, gps: NmeaReader, config: RangingNodeConfig
) -> SelfCheckReport:
    """The ranging node's start-up check: run it, print the report (stderr if it failed)."""
    report = run_selfcheck(
        deck_box if config.configure_deck_box else None,
        gps,
        deck_box_url=config.deck_box_url,
        deck_box_baud=config.deck_box_baud,
        gps_url=config.gps_url,
        gps_baud=config.gps_baud,
        gps_listen_s=config.selfcheck_gps_s,
        clock_tolerance_s=config.clock_tolerance_s,
    )
    print(report.text(), file=sys.stdout if report.passed else sys.stderr, flush=True)
    return report
