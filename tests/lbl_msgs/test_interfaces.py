"""The lbl_msgs interfaces: construction in rclpy, CDR round trips with rosbags, and DDS.

Run as a script (``python test_interfaces.py TOPIC``) this file is the publisher process of
the cross-process test.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from typing import Any

import pytest
import rclpy
from builtin_interfaces.msg import Time
from lbl_msgs.definitions import message_definitions
from lbl_msgs.msg import (
    GliderAttitude,
    GliderTruth,
    Interrogation,
    RangeMeasurement,
    TransponderReply,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from std_msgs.msg import Header

MESSAGE_CLASSES = {
    "RangeMeasurement": RangeMeasurement,
    "GliderAttitude": GliderAttitude,
    "Interrogation": Interrogation,
    "TransponderReply": TransponderReply,
    "GliderTruth": GliderTruth,
}

STAMP = (1_700_000_123, 456_000_000)  # sec, nanosec

# float32 fields take values that float32 holds exactly, so every comparison can be exact.
VALID_RANGE = {
    "node_id": 2,
    "ping_sequence": 4_000_000_000,
    "latitude_deg": 47.606209512345,
    "longitude_deg": -122.332070812345,
    "north_m": 1234.5678901,
    "east_m": -876.54321,
    "transponder_depth_m": 4.75,
    "rtt_s": 1.23456789012,
    "valid": True,
    "rejection_reason": "",
    "raw_line": "R2 1.2346 OK",
    "gps_time_degraded": False,
}
CASES = [
    pytest.param("RangeMeasurement", "map", VALID_RANGE, id="range-valid"),
    pytest.param(
        "RangeMeasurement",
        "map",
        {
            **VALID_RANGE,
            "rtt_s": math.nan,
            "valid": False,
            "rejection_reason": "no_response",
            "raw_line": "",
            "gps_time_degraded": True,
        },
        id="range-no-response",
    ),
    pytest.param(
        "GliderAttitude",
        "base_link",
        {
            "depth_m": 151.25,
            "heading_rad": 3.0,
            "pitch_rad": -0.4375,
            "roll_rad": 0.0625,
            "turn_rate_rps": math.nan,
        },
        id="attitude",
    ),
    pytest.param(
        "Interrogation",
        "map",
        {
            "node_id": 3,
            "ping_sequence": 17,
            "north_m": -2500.125,
            "east_m": 999.875,
            "transponder_depth_m": 10.5,
            "listen_window_s": 8.0,
        },
        id="interrogation",
    ),
    pytest.param(
        "TransponderReply",
        "map",
        {"node_id": 1, "ping_sequence": 17, "rtt_s": 2.718281828, "is_multipath": True},
        id="reply",
    ),
    pytest.param(
        "GliderTruth",
        "map",
        {
            "north_m": 100.001,
            "east_m": -200.002,
            "depth_m": 300.003,
            "heading_rad": -1.5707963267948966,
            "speed_mps": 0.25,
            "current_north_mps": -0.05,
            "current_east_mps": 0.125,
        },
        id="truth",
    ),
]


def build(type_name: str, frame_id: str, values: dict[str, Any]) -> Any:
    """An rclpy message of ``lbl_msgs/msg/<type_name>`` with the given fields and STAMP."""
    header = Header(stamp=Time(sec=STAMP[0], nanosec=STAMP[1]), frame_id=frame_id)
    return MESSAGE_CLASSES[type_name](header=header, **values)


def assert_fields_equal(message: Any, frame_id: str, values: dict[str, Any]) -> None:
    """Assert ``message`` (rclpy or rosbags) carries STAMP, ``frame_id`` and ``values``."""
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == STAMP
    assert message.header.frame_id == frame_id
    for name, expected in values.items():
        actual = getattr(message, name)
        if isinstance(expected, float) and math.isnan(expected):
            assert math.isnan(actual), name
        else:
            assert actual == expected, name


@pytest.fixture(scope="module")
def typestore() -> Any:
    """A Jazzy typestore with the lbl_msgs types registered from their installed .msg text."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in message_definitions().items():
        store.register(get_types_from_msg(text, name))
    return store


def test_definitions_name_every_message() -> None:
    assert set(message_definitions()) == {f"lbl_msgs/msg/{name}" for name in MESSAGE_CLASSES}


@pytest.mark.parametrize("type_name", MESSAGE_CLASSES)
def test_definitions_match_generated_fields(typestore: Any, type_name: str) -> None:
    _, fields = typestore.fielddefs[f"lbl_msgs/msg/{type_name}"]
    generated = MESSAGE_CLASSES[type_name].get_fields_and_field_types()
    assert [field_name for field_name, _ in fields] == list(generated)


@pytest.mark.parametrize(("type_name", "frame_id", "values"), CASES)
def test_construct_and_set_fields(type_name: str, frame_id: str, values: dict[str, Any]) -> None:
    message = MESSAGE_CLASSES[type_name]()
    message.header.stamp.sec, message.header.stamp.nanosec = STAMP
    message.header.frame_id = frame_id
    for name, value in values.items():
        setattr(message, name, value)
    assert_fields_equal(message, frame_id, values)


@pytest.mark.parametrize(
    ("field", "value"),
    [("node_id", 256), ("ping_sequence", -1), ("valid", 1), ("rtt_s", 1), ("raw_line", b"R2")],
)
def test_checked_construction_rejects_wrong_types(field: str, value: Any) -> None:
    # Jazzy checks field types only with check_fields=True or ROS_PYTHON_CHECK_FIELDS=1;
    # unchecked, an int in a float64 field serializes as garbage (rtt_s=1 -> 5e-324).
    with pytest.raises(AssertionError, match=field):
        RangeMeasurement(check_fields=True, **{field: value})


@pytest.mark.parametrize(("type_name", "frame_id", "values"), CASES)
def test_rclpy_to_rosbags_round_trip(
    typestore: Any, type_name: str, frame_id: str, values: dict[str, Any]
) -> None:
    raw = serialize_message(build(type_name, frame_id, values))
    decoded = typestore.deserialize_cdr(raw, f"lbl_msgs/msg/{type_name}")
    assert_fields_equal(decoded, frame_id, values)


@pytest.mark.parametrize(("type_name", "frame_id", "values"), CASES)
def test_rosbags_to_rclpy_round_trip(
    typestore: Any, type_name: str, frame_id: str, values: dict[str, Any]
) -> None:
    full_name = f"lbl_msgs/msg/{type_name}"
    decoded_by_rosbags = typestore.deserialize_cdr(
        serialize_message(build(type_name, frame_id, values)), full_name
    )
    raw = typestore.serialize_cdr(decoded_by_rosbags, full_name)
    assert_fields_equal(
        deserialize_message(bytes(raw), MESSAGE_CLASSES[type_name]), frame_id, values
    )


# --- Cross-process publish/subscribe ---------------------------------------------------------

PUBLISH_PERIOD_S = 0.05
RECEIVE_TIMEOUT_S = 30.0


def publish_until_interrupted(topic: str) -> int:
    """Publisher process: publish VALID_RANGE on ``topic`` every PUBLISH_PERIOD_S until SIGINT."""
    rclpy.init()
    node = rclpy.create_node("lbl_msgs_test_publisher")
    publisher = node.create_publisher(RangeMeasurement, topic, 10)
    message = build("RangeMeasurement", "map", VALID_RANGE)
    node.create_timer(PUBLISH_PERIOD_S, lambda: publisher.publish(message))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 1


@pytest.mark.graph
def test_publish_subscribe_across_processes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    topic = f"/lbl_msgs_test/range_{os.getpid()}"
    received: list[RangeMeasurement] = []

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("lbl_msgs_test_subscriber", context=context)
    node.create_subscription(RangeMeasurement, topic, received.append, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    publisher = subprocess.Popen(
        [sys.executable, __file__, topic],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + RECEIVE_TIMEOUT_S
        while not received and publisher.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert publisher.poll() is None, f"publisher died: {publisher.stderr.read()}"
        assert received, f"no message within {RECEIVE_TIMEOUT_S} s"
        assert_fields_equal(received[0], "map", VALID_RANGE)
    finally:
        publisher.send_signal(signal.SIGINT)
        _, stderr = publisher.communicate(timeout=10)
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    assert publisher.returncode == 0, stderr


if __name__ == "__main__":
    sys.exit(publish_until_interrupted(sys.argv[1]))
