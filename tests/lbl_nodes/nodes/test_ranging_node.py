"""The ranging node in field mode: emulated deck box and GPS on real ptys, wall clock, DDS."""

from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.devices.pty import open_pty
from lbl_nodes.devices.udb9000_emulator import DeckBoxEmulator
from lbl_nodes.topics import TOPICS
from tests.lbl_nodes.nodes.field_rig import LISTENER_QOS, POSITION, lone_node_config, ranging_rig

pytestmark = pytest.mark.graph

RTT_S = 0.5


def test_field_mode_pings_on_gps_seconds_and_publishes_replies(ros: None) -> None:
    """Window of 2 s and one node, so a ping comes every 2 s of GPS (= UTC wall) time."""
    with DeckBoxEmulator(reply_source=lambda _t: RTT_S) as deck_box, open_pty() as gps_pty:
        deck_box.start()
        gps = GpsEmulator(gps_pty, lambda _t: POSITION).start()
        config = lone_node_config(deck_box.slave_path, gps_pty.slave_path, 2.0)
        diagnostics: list[DiagnosticArray] = []
        with ranging_rig(config, gps) as rig:
            rig.listener.create_subscription(
                DiagnosticArray, TOPICS["diagnostics"], diagnostics.append, LISTENER_QOS
            )
            rig.spin_until(lambda: len(rig.ranges) >= 2, 15.0)
            rig.node.close(rig.executor)
    ranges = rig.ranges
    assert len(ranges) >= 2
    assert deck_box.commands_received[:2] == ["+++", "ats15=6"]  # configured at start
    for measurement in ranges:
        stamp = measurement.header.stamp
        assert stamp.nanosec == 0 and stamp.sec % 2 == 0  # window starts: even GPS seconds
        assert measurement.valid, measurement
        assert measurement.rtt_s == pytest.approx(RTT_S, abs=1e-4)
        assert measurement.latitude_deg == pytest.approx(POSITION[0], abs=1e-5)
        assert math.hypot(measurement.north_m, measurement.east_m) < 1.0
        assert not measurement.gps_time_degraded
    assert [m.ping_sequence for m in ranges[:2]] == [0, 1]
    names = {status.name for array in diagnostics for status in array.status}
    assert {"ranging_1: deck box link", "ranging_1: GPS fix", "ranging_1: schedule"} <= names


def test_field_mode_holds_over_then_stops_when_gps_goes_quiet(ros: None) -> None:
    with DeckBoxEmulator(reply_source=lambda _t: RTT_S) as deck_box, open_pty() as gps_pty:
        deck_box.start()
        gps = GpsEmulator(gps_pty, lambda _t: POSITION).start()
        config = lone_node_config(
            deck_box.slave_path, gps_pty.slave_path, 2.0, node_id=2, holdover_s=3.5
        )
        sources: list[str] = []
        with ranging_rig(config, gps) as rig:
            rig.listener.create_subscription(
                DiagnosticArray,
                TOPICS["diagnostics"],
                lambda array: sources.extend(
                    s.message for s in array.status if s.name == "ranging_2: GPS fix"
                ),
                LISTENER_QOS,
            )
            ranges, node = rig.ranges, rig.node
            assert rig.spin_until(lambda: any(m.valid for m in ranges), 10.0)
            gps.stop()
            assert rig.spin_until(lambda: any(m.gps_time_degraded for m in ranges), 10.0)
            assert rig.spin_until(lambda: "time source lost" in sources, 10.0)
            pings_when_lost = node.state.counts.pings
            # Once lost, no more pings: the next diagnostics still report the same count.
            seen = len(sources)
            assert rig.spin_until(lambda: len(sources) > seen + 1, 5.0)
            assert node.state.counts.pings == pings_when_lost
            node.close(rig.executor)
    degraded = [m for m in ranges if m.gps_time_degraded]
    assert "time source holdover" in sources
    assert degraded
    for measurement in degraded:  # pinged on the system clock, stamped with its window start
        assert measurement.header.stamp.nanosec == 0
        assert measurement.header.stamp.sec % 2 == 0
