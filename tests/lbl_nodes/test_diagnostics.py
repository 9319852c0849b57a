"""/diagnostics of the recorder, the emulators and the glider: real rclpy nodes on loopback DDS.

The emulators and the glider are stepped by hand (created ``in_process``, as ``lbl field-day``
drives them); the recorder runs on the wall clock as in the field. Each test
feeds known input and checks the statuses a listener receives.
"""

from __future__ import annotations

import errno
import math
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lbl_msgs.msg import Interrogation, RangeMeasurement
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import Header

import lbl_nodes.nodes.recorder as recorder_module
from lbl_nodes.bagfiles.write import BagWriter
from lbl_nodes.diagnostics import level_name, next_due_ns, values_of
from lbl_nodes.harness.protocol import DEFER, Phase, StepRequest
from lbl_nodes.monitor import Snapshot, table_model
from lbl_nodes.nodes.recorder import RecorderNode
from lbl_nodes.nodes.simulated.deck_box_emulator import DeckBoxEmulatorNode
from lbl_nodes.nodes.simulated.glider import GliderNode, flight_phase
from lbl_nodes.nodes.simulated.gps_emulator import GpsEmulatorNode
from lbl_nodes.params import (
    DeckBoxEmulatorConfig,
    GliderNodeConfig,
    GpsEmulatorConfig,
    RecorderConfig,
)
from lbl_nodes.topics import TOPICS

pytestmark = pytest.mark.graph

START_NS = 1_279_216_800 * 10**9
_S = 10**9
_WAIT_S = 20.0


def test_next_due_is_the_next_whole_multiple_of_the_period() -> None:
    assert next_due_ns(START_NS, 60.0) == START_NS + 60 * _S  # START is a whole minute
    assert next_due_ns(START_NS + 1, 60.0) == START_NS + 60 * _S
    assert next_due_ns(START_NS + 59 * _S + 999_999_999, 60.0) == START_NS + 60 * _S
    assert next_due_ns(START_NS + 60 * _S, 60.0) == START_NS + 120 * _S
    assert next_due_ns(START_NS + 250_000_000, 0.5) == START_NS + 500_000_000


@pytest.mark.parametrize(
    ("depth_m", "vertical_mps", "phase"),
    [
        (0.2, 0.0, "surface"),
        (0.5, 0.07, "surface"),
        (40.0, 0.068, "diving"),
        (40.0, -0.068, "climbing"),
        (100.0, 0.001, "level"),
    ],
)
def test_flight_phase(depth_m: float, vertical_mps: float, phase: str) -> None:
    assert flight_phase(depth_m, vertical_mps) == phase


class _Listener:
    """A /diagnostics (and /sim/interrogations) subscriber in the test's executor."""

    def __init__(self, executor: SingleThreadedExecutor) -> None:
        self.node = rclpy.create_node("diagnostics_listener")
        self.executor = executor
        self.received: list[DiagnosticArray] = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(
            DiagnosticArray, TOPICS["diagnostics"], self.received.append, qos
        )
        self.node.create_subscription(Interrogation, TOPICS["interrogations"], lambda _: None, qos)
        executor.add_node(self.node)

    def spin_until(self, done: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + _WAIT_S
        while not done():
            assert time.monotonic() < deadline, f"not within {_WAIT_S} s: {what}"
            self.executor.spin_once(timeout_sec=0.05)

    def statuses(self, name: str) -> list[tuple[int, DiagnosticStatus]]:
        """(stamp ns, status) of every status called ``name`` received so far."""
        return [
            (array.header.stamp.sec * _S + array.header.stamp.nanosec, status)
            for array in self.received
            for status in array.status
            if status.name == name
        ]

    def wait_for(self, name: str, matches: Callable[[int, Any], bool]) -> tuple[int, Any]:
        """The first (stamp ns, status) called ``name`` that ``matches``, once it arrived."""

        def found() -> list[tuple[int, Any]]:
            return [
                (stamp, status) for stamp, status in self.statuses(name) if matches(stamp, status)
            ]

        self.spin_until(lambda: bool(found()), f"a status {name!r}")
        return found()[0]

    def at(self, name: str, time_ns: int, publish: Callable[[], object]) -> DiagnosticStatus:
        """Call ``publish`` and wait for the status called ``name`` stamped ``time_ns``."""
        publish()
        return self.wait_for(name, lambda stamp, _: stamp == time_ns)[1]


@pytest.fixture
def executor() -> Iterator[SingleThreadedExecutor]:
    rclpy.init()
    executor = SingleThreadedExecutor()
    try:
        yield executor
    finally:
        for node in executor.get_nodes():
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()


DECK = "deck_box_emulator_1: emulated deck box"
GLIDER = "glider: simulated glider"


class _DeckBench:
    """A deck-box emulator (unplugged by a fault from 30 s to 90 s) and the glider, stepped by
    hand; the test writes the ranging node's bytes into the emulator's pty."""

    def __init__(self, executor: SingleThreadedExecutor) -> None:
        start_s = START_NS / _S
        unplug = f"unplug_deck_box {start_s + 30} {start_s + 90} 0"
        self.glider = GliderNode(
            GliderNodeConfig(sim_start_time_s=start_s, duration_s=600.0, live_attitude=True),
            in_process=True,
        )
        self.deck = DeckBoxEmulatorNode(
            DeckBoxEmulatorConfig(sim_start_time_s=start_s, faults=(unplug,)), in_process=True
        )
        self.listener = _Listener(executor)
        executor.add_node(self.glider)
        executor.add_node(self.deck)
        self.listener.spin_until(
            lambda: (
                self.deck.client.service_is_ready()
                and self.deck.diag_pub.get_subscription_count() > 0
                and self.glider.diag_pub.get_subscription_count() > 0
            ),
            "the nodes matching",
        )
        self.slave = os.open(self.deck.pty.slave_path, os.O_RDWR | os.O_NOCTTY)
        self.written = 0
        self.step = 0

    def write(self, data: bytes) -> None:
        self.written += os.write(self.slave, data)

    def handle(self, node: Any, second: int, phase: Phase) -> None:
        """Run one phase of ``node`` at START + ``second``; wait for a deferred one."""
        self.step += 1
        request = StepRequest(START_NS + second * _S, self.step, phase, {"ranging_1": self.written})
        participant = node.participant
        if participant.handle(request) is DEFER:
            self.listener.spin_until(lambda: participant.completed is not None, "the answers")
            participant.completed = None

    def status(self, name: str, node: Any, second: int) -> DiagnosticStatus:
        """Phase 1 of ``node`` at START + ``second``, and the status it publishes then."""
        return self.listener.at(
            name, START_NS + second * _S, lambda: self.handle(node, second, Phase.DEVICES_WRITE)
        )

    def close(self) -> None:
        os.close(self.slave)
        self.deck.close(None)


@pytest.fixture
def bench(executor: SingleThreadedExecutor) -> Iterator[_DeckBench]:
    bench = _DeckBench(executor)
    try:
        yield bench
    finally:
        bench.close()


def test_deck_box_emulator_and_glider_count_the_pings(bench: _DeckBench) -> None:
    """Four pings 4 s apart, the glider 620 s into a 100 m dive; then a junk line."""
    first = bench.status(DECK, bench.deck, 0)
    assert (level_name(first), first.message) == ("OK", "0 pings, 0 replies")
    for k in range(4):
        bench.write(b"\rpi\r")
        bench.handle(bench.deck, 1 + 4 * k, Phase.DECK_BOX_READ)
    counted = values_of(bench.status(DECK, bench.deck, 17))
    assert (counted["pings"], counted["commands_received"], counted["commands_refused"]) == (
        "4",
        "0",
        "0",
    )
    scheduled = int(counted["replies_scheduled"])
    assert scheduled + int(counted["no_replies"]) == 4
    assert counted["replies_written"] == str(scheduled)  # all arrived within 17 s
    assert float(counted["response_rate"]) == scheduled / 4
    flying = bench.status(GLIDER, bench.glider, 20)
    values = values_of(flying)
    assert (values["pings"], values["replies_delivered"]) == ("4", str(scheduled))
    assert int(values["replies_lost"]) == 4 - scheduled
    state = bench.glider.trajectory.state_at(bench.glider.config.trajectory_offset_s + 20.0)
    assert float(values["depth_m"]) == pytest.approx(state.depth_m, abs=0.01)
    assert (values["phase"], values["attitude_records"]) == ("diving", "1")
    assert level_name(flying) == "OK"
    bench.write(b"bogus\r")
    bench.handle(bench.deck, 21, Phase.DECK_BOX_READ)
    refused = bench.status(DECK, bench.deck, 22)
    assert level_name(refused) == "WARN" and "1 commands refused" in refused.message
    assert values_of(refused)["commands_refused"] == "1"


def test_deck_box_emulator_reports_the_unplug_fault(bench: _DeckBench) -> None:
    plugged = bench.status(DECK, bench.deck, 29)
    unplugged = bench.status(DECK, bench.deck, 31)
    assert (level_name(plugged), values_of(plugged)["plugged"]) == ("OK", "True")
    assert level_name(unplugged) == "WARN" and "unplugged" in unplugged.message
    assert (values_of(unplugged)["plugged"], values_of(unplugged)["unplugs"]) == ("False", "1")
    replugged = bench.status(DECK, bench.deck, 90)
    assert (level_name(replugged), values_of(replugged)["plugged"]) == ("OK", "True")


def test_gps_emulator_reports_each_fault_mode_and_dropped_bursts(
    executor: SingleThreadedExecutor,
) -> None:
    start_s = START_NS / _S
    faults = (
        f"gps_fix_lost {start_s + 10} {start_s + 20} 0",
        f"gps_silent {start_s + 20} {start_s + 30} 0",
        f"gps_time_jump {start_s + 30} {start_s + 40} 3600",
    )
    config = GpsEmulatorConfig(faults=faults, diagnostics_period_s=10.0)
    gps = GpsEmulatorNode(config, in_process=True)
    executor.add_node(gps)
    listener = _Listener(executor)
    listener.spin_until(lambda: gps.diag_pub.get_subscription_count() > 0, "matching")
    name = "gps_emulator_1: emulated GPS"

    def step(second: int) -> None:
        request = StepRequest(START_NS + second * _S, second + 1, Phase.DEVICES_WRITE, {})
        gps.participant.handle(request)

    seen = [
        listener.at(name, START_NS + second * _S, lambda s=second: step(s))
        for second in range(0, 50, 10)
    ]
    assert [(level_name(s), values_of(s)["fix_state"]) for s in seen] == [
        ("OK", "fix"),
        ("WARN", "no_fix"),
        ("ERROR", "silent"),
        ("WARN", "time_jump"),
        ("OK", "fix"),
    ]
    last = values_of(seen[-1])
    assert values_of(seen[3])["time_offset_s"] == "3600.0"
    assert (last["bursts"], last["bursts_dropped"]) == ("4", "0")  # none while silent
    assert last["sentences_written"] == "13"  # 3 a burst, and $PGRMT on the whole minute
    assert int(last["bytes_written"]) == gps.pty.bytes_written > 0
    distance = math.hypot(
        float(last["north_m"]) - config.anchor_north_m, float(last["east_m"]) - config.anchor_east_m
    )
    assert distance <= config.anchor_radius_m + 0.01
    row = table_model(Snapshot(statuses={name: (1.0, seen[1])}, now_s=1.0)).rows[0]
    assert (row.node, row.level, row.gps) == ("gps_emulator_1", "WARN", "no_fix")
    # Nobody reads the pty: once it is full, bursts are dropped (the last one maybe in part).
    second = 50
    while gps.dropped_bursts == 0:
        second += 1
        assert second < 10_000, "the pty never filled"
        step(second)
    due = (second // 10 + 1) * 10
    full = listener.at(name, START_NS + due * _S, lambda: step(due))
    values = values_of(full)
    assert level_name(full) == "WARN" and "bursts dropped" in full.message
    assert int(values["bursts_dropped"]) >= 1
    assert int(values["partial_writes"]) <= int(values["bursts_dropped"])
    gps.close(executor)


def _recorder_config(tmp_path: Path, **settings: Any) -> RecorderConfig:
    return RecorderConfig(
        out_dir=str(tmp_path / "bag"),
        topics=("/lbl/ranges lbl_msgs/msg/RangeMeasurement",),
        diagnostics_period_s=0.1,
        **settings,
    )


def _ranges(executor: SingleThreadedExecutor, count: int) -> list[RangeMeasurement]:
    node = rclpy.create_node("ranges_publisher")
    executor.add_node(node)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(RangeMeasurement, TOPICS["ranges"], qos)
    deadline = time.monotonic() + _WAIT_S
    while publisher.get_subscription_count() == 0:
        assert time.monotonic() < deadline, "the recorder never subscribed"
        executor.spin_once(timeout_sec=0.05)
    messages = [
        RangeMeasurement(header=Header(stamp=Time(sec=START_NS // _S + 4 * k)), ping_sequence=k)
        for k in range(count)
    ]
    for message in messages:
        publisher.publish(message)
    return messages


def test_recorder_reports_what_it_wrote_and_low_disk(
    executor: SingleThreadedExecutor, tmp_path: Path
) -> None:
    recorder = RecorderNode(_recorder_config(tmp_path, min_free_disk_mb=1e15))
    executor.add_node(recorder)
    listener = _Listener(executor)
    messages = _ranges(executor, 5)
    _, status = listener.wait_for(
        "recorder: recording", lambda _, status: values_of(status)["messages_written"] == "5"
    )
    values = values_of(status)
    assert (values["messages_written"], values[TOPICS["ranges"]]) == ("5", "5")
    assert values["bytes_written"] == str(sum(len(serialize_message(m)) for m in messages))
    assert (values["split"], values["write_failures"]) == ("split_0000", "0")
    assert values["matched_publishers"] == "1"
    assert float(values["free_disk_mb"]) < 1e15  # the field: free disk reported
    assert level_name(status) == "WARN" and "MB free" in status.message


class _FullDiskWriter(BagWriter):
    """The recorder's bag writer on a full disk: every message write fails (ENOSPC)."""

    def write(self, *args: Any, **kwargs: Any) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_recorder_reports_failed_writes_as_error(
    executor: SingleThreadedExecutor, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(recorder_module, "BagWriter", _FullDiskWriter)
    recorder = RecorderNode(_recorder_config(tmp_path, min_free_disk_mb=0.0))
    executor.add_node(recorder)
    listener = _Listener(executor)
    _ranges(executor, 3)
    _, status = listener.wait_for(
        "recorder: recording", lambda _, status: values_of(status)["write_failures"] == "3"
    )
    values = values_of(status)
    assert level_name(status) == "ERROR"
    assert status.message == "writing failed: [Errno 28] No space left on device"
    assert (values["write_failures"], values["messages_written"]) == ("3", "0")
