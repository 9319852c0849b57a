"""The estimator node in one process: shuffled input over DDS gives the offline filter's track."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from lbl_msgs.msg import GliderAttitude, RangeMeasurement
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time as RosTime
from std_msgs.msg import Header

from lbl_estimator.config import load_config
from lbl_estimator.ekf import FilterState
from lbl_estimator.pipeline import estimate
from lbl_estimator.types import StateIndex
from lbl_nodes.diagnostics import values_of
from lbl_nodes.nodes.estimator import EstimatorNode, _load_state, _save_state, enu_pose
from lbl_nodes.params import EstimatorNodeConfig
from lbl_nodes.topics import TOPICS
from sim.section5 import Section5Config, simulate

pytestmark = pytest.mark.graph


def _stamp(time_s: float) -> Header:
    ns = round(time_s * 1e9)
    return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="map")


QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _feeder(node: EstimatorNode, heard_type: Any, heard_topic: str) -> tuple[Any, Any, list[Any]]:
    """A node to feed ``node`` that keeps what it hears on ``heard_topic``, and an executor of
    both: (feeder, executor, heard)."""
    feeder = rclpy.create_node("feeder")
    heard: list[Any] = []
    feeder.create_subscription(heard_type, heard_topic, heard.append, QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(feeder)
    return feeder, executor, heard


def spin_until(executor: SingleThreadedExecutor, done, timeout_s: float = 10.0) -> None:
    """Spin until ``done()`` or the timeout (wall)."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def test_shuffled_input_gives_the_offline_track(ros: None) -> None:
    run = simulate(Section5Config(duration_s=300.0), seed=3)
    offline = estimate(run.pings, run.attitude, load_config())
    # Hold everything until close(): the node must sort the shuffled input itself.
    node = EstimatorNode(EstimatorNodeConfig(latency_s=1e10))
    feeder, executor, poses = _feeder(node, PoseWithCovarianceStamped, TOPICS["pose"])
    range_pub = feeder.create_publisher(RangeMeasurement, TOPICS["ranges"], QOS)
    attitude_pub = feeder.create_publisher(GliderAttitude, TOPICS["attitude"], QOS)
    try:
        spin_until(
            executor,
            lambda: min(p.get_subscription_count() for p in (range_pub, attitude_pub)) > 0,
        )
        messages = [
            (
                range_pub,
                RangeMeasurement(
                    header=_stamp(p.time_s),
                    node_id=p.beacon_id,
                    north_m=p.beacon_north_m,
                    east_m=p.beacon_east_m,
                    transponder_depth_m=p.beacon_depth_m,
                    rtt_s=math.nan if p.rtt_s is None else p.rtt_s,
                    valid=p.rtt_s is not None,
                    rejection_reason="" if p.rtt_s is not None else "no_response",
                ),
            )
            for p in run.pings
        ]
        messages += [
            (
                attitude_pub,
                GliderAttitude(
                    header=_stamp(a.time_s),
                    depth_m=a.depth_m,
                    heading_rad=a.heading_rad,
                    pitch_rad=math.nan,
                    roll_rad=math.nan,
                    turn_rate_rps=math.nan if a.turn_rate_rps is None else a.turn_rate_rps,
                ),
            )
            for a in run.attitude
        ]
        for index in np.random.default_rng(7).permutation(len(messages)):
            publisher, message = messages[index]
            publisher.publish(message)
        spin_until(executor, lambda: len(node.queue) == len(messages))
        assert len(node.queue) == len(messages)
        node.close(executor)
        spin_until(executor, lambda: len(poses) == node.poses_published)
    finally:
        executor.shutdown()
        node.destroy_node()
        feeder.destroy_node()
    assert node.filter_rejections.get("out_of_order", 0) == 0
    assert node.ranges_used == offline.summary["ranges_used"]
    state = node.filter.state
    assert state is not None
    # Stamps go through integer nanoseconds: equal up to that rounding.
    np.testing.assert_allclose(state.x, offline.filter.x[-1], rtol=0.0, atol=1e-5)
    assert len(poses) == node.poses_published
    last = poses[-1].pose
    depth_m = run.config.glider_depth_m  # constant in this scenario
    _, expected_covariance = enu_pose(state, depth_m, "map")
    assert last.pose.position.z == pytest.approx(-depth_m)
    assert last.pose.position.x == pytest.approx(state.x[StateIndex.EAST])
    assert last.pose.position.y == pytest.approx(state.x[StateIndex.NORTH])
    assert list(last.covariance) == pytest.approx(list(expected_covariance))


def test_diagnostics_count_what_is_due_whichever_timer_runs_first(ros: None) -> None:
    """When the release and diagnostics timers fall due together, an executor may run either
    first (rclpy's EventsExecutor takes them from a hash map): the diagnostics release what is
    due before they count."""
    node = EstimatorNode(EstimatorNodeConfig(latency_s=8.0))
    node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
    clock = node.get_clock()
    clock.set_ros_time_override(RosTime(seconds=1000))
    feeder, executor, diagnostics = _feeder(node, DiagnosticArray, TOPICS["diagnostics"])
    range_pub = feeder.create_publisher(RangeMeasurement, TOPICS["ranges"], QOS)
    try:
        spin_until(executor, lambda: range_pub.get_subscription_count() > 0)
        for node_id in (1, 2, 3):  # pings the glider did not answer, 4 s apart
            stamp = _stamp(996.0 + 4.0 * node_id)
            unanswered = RangeMeasurement(
                header=stamp, node_id=node_id, valid=False, rejection_reason="no_response"
            )
            range_pub.publish(unanswered)
        spin_until(executor, lambda: len(node.queue) == 3)
        assert len(node.queue) == 3  # held for the latency
        clock.set_ros_time_override(RosTime(seconds=1020))  # all three are due
        node._publish_diagnostics()  # the diagnostics timer before the release timer
        spin_until(executor, lambda: len(diagnostics) == 1)
    finally:
        executor.shutdown()
        node.destroy_node()
        feeder.destroy_node()
    assert node.queue == []
    assert values_of(diagnostics[0].status[0])["queued"] == "0"


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"\xff\xfe{",
        b'{"time_s": 1.0, "x": [1, 2], "P": [[1]]}',
        b'{"time_s": NaN, "x": [1], "P": [[1]]}',
        b'{"time_s": 1.0, "x": [1e999], "P": [[1]]}',
        b'{"time_s": 1.0, "x": "abc", "P": [[1]]}',
        b'{"time_s": 1' + b"0" * 5000 + b', "x": [1], "P": [[1]]}',
        b"[" * 100_000,
        b" " * (2**20 + 1),
    ],
    ids=["empty", "binary", "shapes", "nan-time", "inf-x", "text-x", "huge-int", "deep", "large"],
)
def test_an_unusable_state_file_is_ignored_with_one_line(
    tmp_path, capsys: pytest.CaptureFixture[str], content: bytes
) -> None:
    path = tmp_path / "state.json"
    path.write_bytes(content)
    assert _load_state(str(path)) is None
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "unusable" in out and len(out) < 250 + len(str(path))


def test_a_saved_state_reads_back(tmp_path) -> None:
    path = str(tmp_path / "state.json")
    assert _load_state(path) is None  # none yet: silently
    x, p = np.arange(6.0), np.eye(6)
    _save_state(path, FilterState(12.5, x, p))
    state = _load_state(path)
    assert state is not None and state.time_s == 12.5
    assert np.array_equal(state.x, x) and np.array_equal(state.P, p)
