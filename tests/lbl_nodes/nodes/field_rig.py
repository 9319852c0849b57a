"""What the ranging-node tests on real ptys share: the buoy's position, the field
configuration of one node alone in its cycle, on an emulated deck box and GPS, and the node
spun with a listener of its ranges."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import rclpy
from lbl_msgs.msg import RangeMeasurement
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.nodes.ranging import RangingNode
from lbl_nodes.params import RangingNodeConfig
from lbl_nodes.topics import TOPICS

#: The buoy's (latitude, longitude), deg: Port Susan, also the array's origin.
POSITION = (48.1501, -122.4210)


def lone_node_config(
    deck_box_path: str, gps_path: str, slot_length_s: float, **overrides: Any
) -> RangingNodeConfig:
    """A ranging node alone in its cycle (one window of ``slot_length_s``), pinging at once at
    the window start, on the ptys ``deck_box_path`` and ``gps_path``; ``overrides`` other keys."""
    return RangingNodeConfig(
        **{
            "node_id": 1,
            "slot_index": 0,
            "slot_count": 1,
            "slot_length_s": slot_length_s,
            "deck_box_url": deck_box_path,
            "gps_url": gps_path,
            "pre_ping_pause_s": 0.0,
            "origin_latitude_deg": POSITION[0],
            "origin_longitude_deg": POSITION[1],
            **overrides,
        }
    )


#: The listener's subscriptions: reliable, deep enough for a test's messages.
LISTENER_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class RangingRig:
    """A ranging node and a listener node on one executor; ``ranges`` fills from /lbl/ranges."""

    node: RangingNode
    listener: Node
    executor: SingleThreadedExecutor
    ranges: list[RangeMeasurement] = field(default_factory=list)

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``done()`` or ``timeout_s`` of wall time; ``done()`` at the end."""
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.1)
        return bool(done())


@contextmanager
def ranging_rig(config: RangingNodeConfig, gps: GpsEmulator) -> Iterator[RangingRig]:
    """The ranging node of ``config`` and a listener of its ranges, spun by the test; on leaving,
    ``gps`` stopped, then the executor shut down and both nodes destroyed."""
    node = RangingNode(config)
    listener = rclpy.create_node("listener")
    executor = SingleThreadedExecutor()
    rig = RangingRig(node, listener, executor)
    listener.create_subscription(
        RangeMeasurement, TOPICS["ranges"], rig.ranges.append, LISTENER_QOS
    )
    executor.add_node(node)
    executor.add_node(listener)
    try:
        yield rig
    finally:
        gps.stop()
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
