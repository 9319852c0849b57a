"""Deck-box driver against the emulated deck box over a real pty."""

import dataclasses
import select
import time

import pytest

from lbl_nodes.devices import udb9000
from lbl_nodes.devices.framing import DeviceError
from lbl_nodes.devices.udb9000 import DeckBoxSettings, open_deck_box
from lbl_nodes.devices.udb9000_dialect import (
    DS7000_DIALECT,
    NATIVE_DIALECT,
    ReplyFault,
)
from lbl_nodes.devices.udb9000_emulator import DeckBoxEmulator

SETTINGS = DeckBoxSettings(threshold=12, interrogate_khz=9.0, reply_khz=12.0, command_timeout_s=1.0)
WAIT_S = 2.0  # generous upper bound for anything that should happen at once


def no_pause(dialect):
    return dataclasses.replace(dialect, pre_ping_pause_s=0.0)


@pytest.fixture(params=[NATIVE_DIALECT, DS7000_DIALECT], ids=["native", "ds7000"])
def dialect(request):
    return no_pause(request.param)


@pytest.fixture
def emulator(dialect):
    """Emulator in queue mode: the test answers each ping itself with write_reply."""
    with DeckBoxEmulator(dialect) as emu:
        emu.start()
        yield emu


@pytest.fixture
def driver(emulator, dialect):
    with open_deck_box(emulator.slave_path, SETTINGS, dialect) as drv:
        yield drv


def test_configure_sends_the_dialect_sequence(driver, emulator, dialect):
    driver.configure()
    expected = dialect.configuration_commands(
        listen_timeout_s=4.0, threshold=12, interrogate_khz=9.0, reply_khz=12.0, lockout_s=0.4
    )
    assert emulator.commands_received == list(expected)


def test_ping_reply_round_trip(driver, emulator):
    driver.configure()
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    emulator.write_reply(1.23456, frequency_khz=12.0)
    result = driver.read_reply(WAIT_S)
    assert result.responded
    assert result.rtt_s == pytest.approx(1.23456, abs=0.5e-4)  # 0.1 ms resolution
    assert result.frequency_khz == pytest.approx(12.0)
    assert result.failures == ()


def test_no_reply_gives_no_response(driver, emulator):
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    result = driver.read_reply(0.2)
    assert not result.responded
    assert result.rtt_s is None


def test_garbage_is_counted_and_the_next_reply_still_parsed(driver, emulator):
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    emulator.write_line(b"\x00\xffnoise")
    emulator.write_line(b"12.00 1 2")  # three fields: wrong for both dialects
    emulator.write_line(b"x" * 300)
    emulator.write_reply(0.9)
    result = driver.read_reply(WAIT_S)
    assert result.rtt_s == pytest.approx(0.9, abs=1e-4)
    # overlong lines are counted when their bytes arrive, so the order is not asserted
    reasons = {failure.reason for failure in result.failures}
    assert reasons == {ReplyFault.NOT_ASCII, ReplyFault.FIELD_COUNT, ReplyFault.OVERLONG}
    assert driver.failure_counts == dict.fromkeys(reasons, 1)


def test_reply_inside_lockout_is_dropped(driver, emulator):
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    emulator.write_reply(0.2)  # a multipath echo or a nearby boat: earlier than 0.4 s
    result = driver.read_reply(0.3)
    assert not result.responded
    assert [f.reason for f in result.failures] == [ReplyFault.WITHIN_LOCKOUT]


def test_late_line_from_an_earlier_window_is_not_credited_to_the_next_ping(driver, emulator):
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    assert not driver.read_reply(0.05).responded
    emulator.write_reply(3.0)  # arrives after the caller stopped listening
    readable, _, _ = select.select([driver.port.fileno()], [], [], WAIT_S)
    assert readable
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    assert not driver.read_reply(0.1).responded
    assert driver.stale_bytes_discarded > 0


def test_reply_source_schedules_the_reply_at_ping_plus_rtt(dialect):
    with DeckBoxEmulator(dialect, reply_source=lambda ping_time_s: 0.45) as emu:
        emu.start()
        with open_deck_box(emu.slave_path, SETTINGS, dialect) as drv:
            ping_s = drv.ping()
            result = drv.read_reply(WAIT_S)
            waited_s = time.monotonic() - ping_s
    assert result.rtt_s == pytest.approx(0.45, abs=1e-4)
    # Written when the emulator's clock reached ping + rtt. The emulator may read the ping a few
    # microseconds before the driver takes its timestamp, hence the 10 ms allowance.
    assert 0.44 <= waited_s < WAIT_S
    assert emu.replies_written == 1


def test_poll_mode_on_a_simulated_clock(dialect):
    """A simulated-time caller steps the emulator: the reply is written when its clock says."""
    sim_time = [100.0]
    emu = DeckBoxEmulator(dialect, reply_source=lambda t: 1.5, clock=lambda: sim_time[0])
    with emu, open_deck_box(emu.slave_path, SETTINGS, dialect) as drv:
        drv.ping()
        deadline = time.monotonic() + WAIT_S
        while emu.ping_count == 0 and time.monotonic() < deadline:
            emu.pty.wait_readable(deadline - time.monotonic())
            emu.poll()
        assert emu.ping_count == 1
        assert emu.next_due_s() == pytest.approx(101.5)
        sim_time[0] = 101.4
        emu.poll()
        assert emu.replies_written == 0
        sim_time[0] = 101.5
        emu.poll()
        assert emu.replies_written == 1
        assert drv.read_reply(WAIT_S).rtt_s == pytest.approx(1.5)


def test_configure_without_an_answer_raises_device_error(dialect):
    settings = dataclasses.replace(SETTINGS, command_timeout_s=0.1)
    emu = DeckBoxEmulator(dialect)  # never started: nobody answers
    drv = open_deck_box(emu.slave_path, settings, dialect)
    with emu, drv, pytest.raises(DeviceError, match=r"no b'OK' within 0.1 s") as info:
        drv.configure()
    assert info.value.sent == dialect.escape_command.encode()


def test_refused_command_raises_device_error(emulator, dialect):
    wrong = dataclasses.replace(dialect, mode_command="atzz")
    drv = open_deck_box(emulator.slave_path, SETTINGS, wrong)
    with drv, pytest.raises(DeviceError, match="command refused") as info:
        drv.configure()
    assert info.value.received == b"ERROR"


def test_emulator_close_is_idempotent(dialect):
    emu = DeckBoxEmulator(dialect).start()
    emu.close()
    emu.close()
    assert emu.pty.closed


def test_unopenable_url_raises_device_error():
    with pytest.raises(DeviceError, match="cannot open"):
        open_deck_box("/dev/does-not-exist-lbl", SETTINGS)


def test_loop_url_runs_the_same_driver():
    """On loop:// the box is absent; the driver sees its own echo and times out cleanly."""
    settings = dataclasses.replace(SETTINGS, command_timeout_s=0.05)
    with open_deck_box("loop://", settings, no_pause(NATIVE_DIALECT)) as drv:
        with pytest.raises(DeviceError, match="no b'OK'"):
            drv.configure()
        assert drv.ignored_lines == 0  # the echo of the command is expected, not noise


def test_a_line_the_parser_fails_on_is_counted_and_the_next_reply_read(
    driver, emulator, monkeypatch
):
    """A parser defect costs one counted line, never the driver (and the node's I/O loop)."""
    real_parse = udb9000.parse_reply_line

    def parse_with_a_defect(dialect, line, *, listen_timeout_s):
        if line.startswith(b"boom"):
            raise IndexError("list index out of range")
        return real_parse(dialect, line, listen_timeout_s=listen_timeout_s)

    monkeypatch.setattr(udb9000, "parse_reply_line", parse_with_a_defect)
    driver.ping()
    emulator.pings.get(timeout=WAIT_S)
    emulator.write_line(b"boom 1 2 3")
    emulator.write_reply(0.9)
    result = driver.read_reply(WAIT_S)
    assert result.rtt_s == pytest.approx(0.9, abs=1e-4)
    assert [failure.reason for failure in result.failures] == [ReplyFault.PARSER_FAILURE]
    assert driver.failure_counts == {ReplyFault.PARSER_FAILURE: 1}


def test_a_vanished_deck_box_reaches_the_caller_only_as_device_error(dialect):
    emulator = DeckBoxEmulator(dialect)
    with open_deck_box(emulator.slave_path, SETTINGS, dialect) as drv:
        emulator.close()  # the USB adapter is pulled: its pty's other side is gone
        with pytest.raises(DeviceError):
            drv.read_reply(WAIT_S)
