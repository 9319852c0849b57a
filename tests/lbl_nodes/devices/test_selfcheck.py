"""Start-up self-check: emulated deck boxes and GPS receivers that misbehave on purpose, on ptys."""

from __future__ import annotations

import datetime as dt
import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial
import yaml

from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.devices.nmea import GpsFix, NmeaReader
from lbl_nodes.devices.pty import PtyPair, open_pty
from lbl_nodes.devices.selfcheck import (
    GpsObservation,
    GpsSample,
    Problem,
    SelfCheckReport,
    clock_offset_s,
    gps_findings,
    run_selfcheck,
)
from lbl_nodes.devices.udb9000 import DeckBoxDriver, DeckBoxSettings
from lbl_nodes.devices.udb9000_dialect import DS7000_DIALECT
from lbl_nodes.devices.udb9000_emulator import DeckBoxEmulator
from lbl_nodes.harness.channel import ChannelPipe, parse_event
from lbl_nodes.runtime import Ready

POSITION = (48.1501, -122.4210)
COMMAND_TIMEOUT_S = 0.3
LISTEN_S = 3.0  # the node's minimum: two GPS seconds; a healthy GPS stops the wait early
SHORT_LISTEN_S = 1.5  # enough when the test wrote the sentences itself


def _open(path: str) -> serial.Serial:
    return serial.serial_for_url(path, timeout=0)


def _check(
    deck_box_path: str | None,
    gps_path: str,
    *,
    tolerance_s: float = 0.5,
    listen_s: float = LISTEN_S,
    then: Callable[[], object] | None = None,
) -> SelfCheckReport:
    """Run the self-check on the two ports; ``then`` runs once they are open (opening a
    port flushes its input, so sentences a test writes itself must come after)."""
    settings = DeckBoxSettings(
        threshold=100, interrogate_khz=11.0, reply_khz=12.0, command_timeout_s=COMMAND_TIMEOUT_S
    )
    driver = None if deck_box_path is None else DeckBoxDriver(_open(deck_box_path), settings)
    gps = NmeaReader(_open(gps_path))
    if then is not None:
        then()
    try:
        return run_selfcheck(
            driver,
            gps,
            deck_box_url=deck_box_path or "",
            deck_box_baud=9600,
            gps_url=gps_path,
            gps_baud=4800,
            gps_listen_s=listen_s,
            clock_tolerance_s=tolerance_s,
        )
    finally:
        gps.close()
        if driver is not None:
            driver.close()


class _GarbageBox:
    """A 'deck box' at the wrong baud rate: every line it hears is answered with noise."""

    def __init__(self) -> None:
        self.pty = open_pty()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self.stop.is_set():
            if self.pty.wait_readable(0.05) and self.pty.read_available():
                self.pty.write(b"\xf8\x1e~\x7f\r")

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.pty.close()


@pytest.fixture
def good_deck_box() -> Iterator[DeckBoxEmulator]:
    with DeckBoxEmulator() as emulator:
        yield emulator.start()


@pytest.fixture
def good_gps() -> Iterator[PtyPair]:
    with open_pty() as pty:
        emulator = GpsEmulator(pty, lambda _t: POSITION).start()
        yield pty
        emulator.stop()


def _check_deck_box(path: str) -> SelfCheckReport:
    """The self-check with a good GPS whose two last seconds are written at once."""
    now_s = float(math.floor(time.time()))
    with open_pty() as pty:
        emulator = GpsEmulator(pty, lambda _t: POSITION)
        return _check(
            path,
            pty.slave_path,
            tolerance_s=5.0,
            then=lambda: [emulator.emit(now_s - 1.0), emulator.emit(now_s)],
        )


def _problems(report: SelfCheckReport) -> list[Problem]:
    return [finding.problem for finding in report.findings]


def test_healthy_pair_passes(good_deck_box: DeckBoxEmulator, good_gps: PtyPair) -> None:
    report = _check(good_deck_box.slave_path, good_gps.slave_path)
    assert report.passed and report.exit_code == 0, report.text()
    assert good_deck_box.commands_received[0] == "+++"
    assert report.duration_s < 2.6  # two GPS seconds at most, not the whole listening time
    assert report.text().startswith("self-check passed")
    assert "laptop clock +0.0" in report.text()


def test_silent_deck_box() -> None:
    with open_pty() as silent:
        report = _check_deck_box(silent.slave_path)
    assert _problems(report) == [Problem.DECK_BOX_SILENT]
    assert report.exit_code == 10
    message = report.findings[0].message
    assert "not answering its configuration" in message
    assert "no 'OK' to '+++'" in message
    assert "nothing came back at all" in message and "powered on" in message


def test_deck_box_answering_noise_points_at_the_baud_rate() -> None:
    box = _GarbageBox()
    try:
        report = _check_deck_box(box.pty.slave_path)
    finally:
        box.close()
    assert _problems(report) == [Problem.DECK_BOX_SILENT]
    assert "wrong baud rate" in report.findings[0].message
    assert "deck_box_baud (now 9600)" in report.findings[0].message


def test_deck_box_refusing_a_command() -> None:
    # The box speaks DS-7000; the driver sends the native ats15=6, which it answers ERROR.
    with DeckBoxEmulator(DS7000_DIALECT) as emulator:
        emulator.start()
        report = _check_deck_box(emulator.slave_path)
    assert _problems(report) == [Problem.DECK_BOX_REFUSED]
    assert report.exit_code == 11
    assert "refused the configuration command 'ats15=6'" in report.findings[0].message


def test_gps_without_fix(good_deck_box: DeckBoxEmulator) -> None:
    now_s = float(math.floor(time.time()))
    with open_pty() as pty:
        emulator = GpsEmulator(pty, lambda _t: POSITION, fix_lost=lambda _t: True)
        report = _check(
            good_deck_box.slave_path,
            pty.slave_path,
            listen_s=SHORT_LISTEN_S,
            then=lambda: [emulator.emit(now_s - 1.0), emulator.emit(now_s)],
        )
    assert _problems(report) == [Problem.GPS_NO_FIX]
    assert report.exit_code == 21
    assert "has no position fix" in report.findings[0].message
    assert "open sky" in report.findings[0].message


def test_gps_repeating_the_same_time(good_deck_box: DeckBoxEmulator) -> None:
    stuck_s = float(math.floor(time.time()))
    with open_pty() as pty:
        emulator = GpsEmulator(pty, lambda _t: POSITION)
        report = _check(
            good_deck_box.slave_path,
            pty.slave_path,
            tolerance_s=5.0,
            listen_s=SHORT_LISTEN_S,
            then=lambda: [emulator.emit(stuck_s) for _ in range(3)],
        )
    assert _problems(report) == [Problem.GPS_TIME_STUCK]
    assert report.exit_code == 22
    stamp = dt.datetime.fromtimestamp(stuck_s, dt.UTC).strftime("%H:%M:%S")
    assert "is not advancing" in report.findings[0].message
    assert stamp in report.findings[0].message


def test_gps_time_far_from_the_laptop_clock(good_deck_box: DeckBoxEmulator) -> None:
    past_s = float(math.floor(time.time())) - 100.0  # the laptop is 100 s ahead of GPS time
    with open_pty() as pty:
        emulator = GpsEmulator(pty, lambda _t: POSITION)
        report = _check(
            good_deck_box.slave_path,
            pty.slave_path,
            then=lambda: [emulator.emit(past_s), emulator.emit(past_s + 1.0)],
        )
    assert _problems(report) == [Problem.CLOCK_OFFSET]
    assert report.exit_code == 23
    message = report.findings[0].message
    assert "s ahead of GPS time (tolerance 0.5 s" in message
    assert "timedatectl" in message and "chronyc makestep" in message
    assert re.search(r"time\.time\(\) -(99|100)\.\d{3}\)", message)  # steps the clock back


@pytest.mark.slow
def test_silent_gps_and_gps_at_the_wrong_baud_rate(good_deck_box: DeckBoxEmulator) -> None:
    with open_pty() as silent:
        report = _check(None, silent.slave_path, listen_s=SHORT_LISTEN_S)
    assert _problems(report) == [Problem.GPS_SILENT]
    assert "no data arrived at all" in report.findings[0].message
    with open_pty() as noisy:
        report = _check(
            None,
            noisy.slave_path,
            listen_s=SHORT_LISTEN_S,
            then=lambda: noisy.write(b"\x8f$G\xfeP,,\r\n" * 5),
        )
    assert _problems(report) == [Problem.GPS_SILENT]
    assert report.exit_code == 20
    assert "wrong baud rate" in report.findings[0].message


def _sample(laptop_s: float, gps_s: float, *, valid: bool = True) -> GpsSample:
    fix = GpsFix(
        gps_time=dt.datetime.fromtimestamp(gps_s, dt.UTC),
        latitude_deg=POSITION[0] if valid else None,
        longitude_deg=POSITION[1] if valid else None,
        fix_valid=valid,
        num_satellites=7,
        hdop=1.0,
        sentence_type="GGA",
    )
    return GpsSample(laptop_s, fix)


def test_clock_offset_is_the_least_delayed_valid_fix_and_its_sign_is_told() -> None:
    t0 = 1_700_000_000.0
    samples = (
        _sample(t0 - 2.0 + 0.30, t0),
        _sample(t0 - 1.0 + 0.12, t0 + 1.0),
        _sample(t0 - 9.0, t0 + 2.0, valid=False),  # a fix-less time is not trusted
    )
    assert clock_offset_s(samples) == pytest.approx(-1.88)
    findings = gps_findings(
        GpsObservation(samples, 0, 2.0), url="gps", baud=4800, clock_tolerance_s=0.5
    )
    assert [f.problem for f in findings] == [Problem.CLOCK_OFFSET]
    assert "1.88 s behind GPS time" in findings[0].message
    assert "time.time() +1.880" in findings[0].message
    assert clock_offset_s(samples[2:]) is None


@pytest.mark.graph
def test_node_exits_with_the_first_findings_code(tmp_path: Path) -> None:
    """``lbl node ranging`` with a silent deck box: exit 10, told in plain words."""
    with open_pty() as deck_box, open_pty() as gps_pty:
        emulator = GpsEmulator(gps_pty, lambda _t: POSITION).start()
        config = tmp_path / "node2.yaml"
        config.write_text(
            yaml.safe_dump(
                {
                    "node_id": 2,
                    "slot_index": 1,
                    "deck_box_url": deck_box.slave_path,
                    "gps_url": gps_pty.slave_path,
                    "selfcheck_gps_s": LISTEN_S,
                }
            ),
            encoding="utf-8",
        )
        pipe = ChannelPipe()
        try:
            result = subprocess.run(
                [sys.executable, "-m", "lbl_nodes.cli", "node", "ranging", "--config", str(config)],
                env=pipe.env(dict(os.environ, PYTHONUNBUFFERED="1")),
                pass_fds=pipe.pass_fds,
                capture_output=True,
                text=True,
                timeout=30,
                check=False,
            )
        finally:
            emulator.stop()
            pipe.close_writer()
        with pipe.reader() as channel:
            events = [parse_event(line) for line in channel]
    assert result.returncode == 10, result.stderr
    assert "self-check FAILED (exit code 10)" in result.stderr
    assert f"[10] the deck box on {deck_box.slave_path} is not answering" in result.stderr
    assert "[2" not in result.stderr  # the GPS was fine
    assert not [event for event in events if isinstance(event, Ready)]  # never said ready
