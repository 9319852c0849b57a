"""lbl monitor: the table model from synthetic messages, its rendering, and --once on DDS."""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
import threading

import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from lbl_msgs.msg import RangeMeasurement
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rich.console import Console
from std_msgs.msg import Header

from lbl_nodes.diagnostics import key_values
from lbl_nodes.monitor import Snapshot, render, table_model
from lbl_nodes.topics import TOPICS

STAMP = Time(sec=1_279_216_800, nanosec=0)


def _ranging_statuses(
    node: str, gps_level: bytes = DiagnosticStatus.WARN
) -> list[DiagnosticStatus]:
    return [
        DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"{node}: deck box link",
            message="replies received",
            values=key_values(bad_lines=0),
        ),
        DiagnosticStatus(
            level=gps_level,
            name=f"{node}: GPS fix",
            message="time source holdover",
            values=key_values(fix_valid=True, satellites=8),
        ),
        DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"{node}: schedule",
            message="12 pings, response rate 0.75",
            values=key_values(pings=12, response_rate=0.75, slot_timing_error_s=0.0123),
        ),
    ]


def _estimator_status() -> DiagnosticStatus:
    return DiagnosticStatus(
        level=DiagnosticStatus.OK,
        name="estimator: track filter",
        message="40 ranges used, 3 rejected",
        values=key_values(ranges_used=40, initialised=True),
    )


def _range(node_id: int, rtt_s: float, *, valid: bool = True) -> RangeMeasurement:
    return RangeMeasurement(
        header=Header(stamp=STAMP, frame_id="map"),
        node_id=node_id,
        rtt_s=rtt_s if valid else math.nan,
        valid=valid,
        rejection_reason="" if valid else "no_response",
    )


def _pose(east_m: float, north_m: float) -> PoseWithCovarianceStamped:
    pose = PoseWithCovarianceStamped(header=Header(stamp=STAMP, frame_id="map"))
    pose.pose.pose.position.x, pose.pose.pose.position.y = east_m, north_m
    covariance = [0.0] * 36
    covariance[0], covariance[7], covariance[1], covariance[6] = 9.0, 4.0, 1.8, 1.8
    pose.pose.covariance = covariance
    return pose


def _snapshot(now_s: float = 100.0) -> Snapshot:
    statuses = {s.name: (99.0, s) for s in _ranging_statuses("ranging_2")}
    statuses["estimator: track filter"] = (50.0, _estimator_status())  # 50 s old: stale
    return Snapshot(
        statuses=statuses,
        ranges={2: _range(2, math.nan, valid=False), 3: _range(3, 1.2)},
        valid_ranges={2: _range(2, 2.0), 3: _range(3, 1.2)},
        pose=_pose(120.0, -35.5),
        graph_nodes=("estimator", "recorder", "ranging_2"),
        now_s=now_s,
    )


def test_table_model_rows_from_diagnostics_ranges_and_graph() -> None:
    model = table_model(_snapshot(), sound_speed_mps=1500.0, tat_s=0.020)
    rows = {row.node: row for row in model.rows}
    assert list(rows) == ["estimator", "ranging_2", "ranging_3", "recorder"]
    ranging = rows["ranging_2"]
    assert ranging.level == "WARN"  # the worst of its three statuses
    assert ranging.message == "time source holdover"
    assert ranging.pings == 12
    assert ranging.response_rate == pytest.approx(0.75)
    assert ranging.slot_timing_error_s == pytest.approx(0.0123)
    assert ranging.last_rtt_s == pytest.approx(2.0)  # the last valid one
    assert ranging.last_range_m == pytest.approx(1500.0 * (2.0 - 0.020) / 2.0)
    assert ranging.last_rejection == "no_response"  # the latest ping got no reply
    assert ranging.gps == "holdover, fix, 8 sats"
    assert ranging.age_s == pytest.approx(1.0)
    assert rows["estimator"].level == "STALE"
    assert rows["ranging_3"].level == "-" and rows["ranging_3"].last_rejection == ""
    assert rows["recorder"].level == "-" and rows["recorder"].pings is None
    estimate = model.estimate
    assert estimate is not None
    assert (estimate.east_m, estimate.north_m) == (120.0, -35.5)
    assert (estimate.sigma_east_m, estimate.sigma_north_m) == (3.0, 2.0)
    assert estimate.correlation == pytest.approx(0.3)
    assert estimate.stamp_s == STAMP.sec


def test_error_level_wins_and_no_pose_means_no_estimate() -> None:
    statuses = {s.name: (10.0, s) for s in _ranging_statuses("ranging_1", DiagnosticStatus.ERROR)}
    model = table_model(Snapshot(statuses=statuses, now_s=10.5))
    assert [(row.node, row.level) for row in model.rows] == [("ranging_1", "ERROR")]
    assert model.estimate is None


def test_render_shows_every_row_and_the_estimate() -> None:
    console = Console(file=io.StringIO(), width=200)
    console.print(render(table_model(_snapshot())))
    text = console.file.getvalue()
    for expected in ("ranging_2", "ranging_3", "recorder", "STALE", "holdover, fix, 8 sats"):
        assert expected in text
    assert "2.0000 (no_response)" in text
    assert "120.0" in text and "-35.5" in text and "+0.30" in text


@pytest.mark.graph
def test_monitor_once_shows_the_nodes_publishing_on_loopback() -> None:
    rclpy.init()
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    ranging = rclpy.create_node("ranging_5")
    estimator = rclpy.create_node("estimator")
    ranging_diag = ranging.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
    ranges = ranging.create_publisher(RangeMeasurement, TOPICS["ranges"], qos)
    estimator_diag = estimator.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
    poses = estimator.create_publisher(PoseWithCovarianceStamped, TOPICS["pose"], qos)

    def publish() -> None:
        ranging_diag.publish(DiagnosticArray(status=_ranging_statuses("ranging_5")))
        ranges.publish(_range(5, 1.5))
        estimator_diag.publish(DiagnosticArray(status=[_estimator_status()]))
        poses.publish(_pose(321.5, 654.25))

    ranging.create_timer(0.1, publish)
    executor = SingleThreadedExecutor()
    executor.add_node(ranging)
    executor.add_node(estimator)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "lbl_nodes.cli", "monitor", "--once", "--wait", "10"],
            env=dict(os.environ),
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
    finally:
        stop.set()
        spinner.join(2.0)
        executor.shutdown()
        ranging.destroy_node()
        estimator.destroy_node()
        rclpy.try_shutdown()
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "ranging_5" in out and "estimator" in out
    assert "holdover, fix, 8 sats" in out
    assert "1.5000" in out  # the last RTT
    assert "321.5" in out and "654.2" in out  # the estimator's position


@pytest.mark.graph
def test_monitor_once_says_when_it_sees_no_node() -> None:
    # A domain of its own, so that nodes of tests running beside it are not seen.
    domain = str(1 + (int(os.environ.get("ROS_DOMAIN_ID", "0")) + 50) % 99)
    result = subprocess.run(
        [sys.executable, "-m", "lbl_nodes.cli", "monitor", "--once", "--wait", "2"],
        env=dict(os.environ, ROS_DOMAIN_ID=domain),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 1
    assert result.stderr.strip() == "lbl monitor: no LBL nodes seen within 2 s"
    assert result.stdout == ""
