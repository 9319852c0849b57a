"""Step-protocol helpers on real ptys (byte counting, the wait for a peer's bytes), and joining
over DDS (whom each step lists, hello until listed)."""

from __future__ import annotations

import os
import threading
from typing import Any

import pytest
import rclpy
import serial
from lbl_msgs.msg import SimAck, SimStep

from lbl_nodes.devices.pty import PtyFullError, open_pty
from lbl_nodes.params import SimClockConfig
from lbl_nodes.sim_clock import (
    CountingPort,
    CountingPty,
    Phase,
    SimParticipant,
    StepRequest,
    _Master,
    wait_until_received,
)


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


# -- joining over DDS ------------------------------------------------------------------------------
class _Published(list[Any]):
    """Stands in for a publisher: keeps what it would have sent."""

    def publish(self, msg: Any) -> None:
        self.append(msg)


def _step(step: int, phase: Phase, expected: list[str]) -> SimStep:
    return SimStep(time_ns=step * 10**9, step=step, phase=int(phase), expected=expected)


def test_a_participant_acts_only_on_phases_that_list_it_and_says_hello_until_listed() -> None:
    rclpy.init()
    node = rclpy.create_node("participant_under_test")
    handled: list[tuple[int, int]] = []

    def handler(request: StepRequest) -> int:
        handled.append((request.step, int(request.phase)))
        return request.time_ns + 1

    try:
        participant = SimParticipant(node, "me", handler)
        sent = _Published()
        participant._publisher = sent  # type: ignore[assignment]

        def acks() -> list[tuple[int, int]]:
            return [(int(m.step), int(m.phase)) for m in sent]

        hello = int(Phase.HELLO)
        others, listed = ["other"], ["me", "other"]
        participant._on_step(_step(10, Phase.DEVICES_WRITE, others))  # started mid-run
        participant._on_step(_step(10, Phase.RANGING_ACT, others))  # one hello per step
        participant._on_step(_step(11, Phase.DEVICES_WRITE, others))  # not heard: again
        participant._on_step(_step(11, Phase.RANGING_ACT, listed))  # listed mid-step: wait
        assert handled == [] and acks() == [(10, hello), (11, hello)]
        participant._on_step(_step(12, Phase.DEVICES_WRITE, listed))
        participant._on_step(_step(12, Phase.RANGING_ACT, listed))
        assert handled == [(12, 1), (12, 2)]
        participant._on_step(_step(13, Phase.DEVICES_WRITE, others))  # declared gone
        participant._on_step(_step(14, Phase.DEVICES_WRITE, listed))
        assert handled[2:] == [(14, 1)]
        assert acks() == [(10, hello), (11, hello), (12, 1), (12, 2), (13, hello), (14, 1)]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def test_the_master_lists_whom_it_waits_for_and_takes_a_hello_as_a_wish_to_rejoin() -> None:
    rclpy.init()
    node = rclpy.create_node("master_under_test")
    try:
        master = _Master(node, None, SimClockConfig(participants=("a", "b", "c")))
        published = _Published()
        master.step_pub = published
        master.gone = {"b"}
        master._on_ack(SimAck(participant="b", step=7, phase=int(Phase.HELLO)))
        master.publish_step(StepRequest(7 * 10**9, 7, Phase.RANGING_ACT, {"a": 1, "c": 2}))
        assert master.rejoining == {"b"} and list(published[0].expected) == ["a", "c"]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
