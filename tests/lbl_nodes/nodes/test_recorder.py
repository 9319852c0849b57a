"""The recorder as its own process: raw CDR into split MCAP bags with every CRC and the day's
configuration, closed cleanly on SIGTERM; a SIGKILL loses at most the last flush."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import rclpy
import yaml
from builtin_interfaces.msg import Time
from lbl_msgs.msg import RangeMeasurement
from mcap_ros2.reader import read_ros2_messages
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import Header

from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.configs import ESTIMATOR, parse_document
from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.recover import check_bag, recover_bag
from lbl_nodes.bagfiles.scan import scan_mcap
from lbl_nodes.harness.channel import ChannelPipe, parse_event
from lbl_nodes.nodes.recorder import header_stamp_ns
from lbl_nodes.runtime import Ready

START_S = 1_279_216_800


def test_header_stamp_is_read_from_cdr() -> None:
    message = RangeMeasurement(header=Header(stamp=Time(sec=START_S, nanosec=123)))
    assert header_stamp_ns(serialize_message(message)) == START_S * 10**9 + 123


def _start_recorder(tmp_path: Path, **settings: Any) -> tuple[Path, subprocess.Popen[str]]:
    """The recorder in its own process, recording /lbl/ranges into tmp_path/bag; once it said
    it is ready on its coordination channel (the rest of which a thread reads until it ends)."""
    out = tmp_path / "bag"
    config = tmp_path / "recorder.yaml"
    mapping = {"out_dir": str(out), "topics": ["/lbl/ranges lbl_msgs/msg/RangeMeasurement"]}
    config.write_text(yaml.safe_dump({**mapping, **settings}), encoding="utf-8")
    pipe = ChannelPipe()
    recorder = subprocess.Popen(
        [sys.executable, "-m", "lbl_nodes.nodes.recorder", "--config", str(config)],
        env=pipe.env(dict(os.environ, PYTHONUNBUFFERED="1")),
        pass_fds=pipe.pass_fds,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    pipe.close_writer()
    events = pipe.reader()
    while not isinstance(parse_event(events.readline()), Ready):  # "" if it died: an error
        pass
    threading.Thread(target=events.read, name="recorder-channel", daemon=True).start()
    return out, recorder


@contextlib.contextmanager
def _ranges_publisher() -> Iterator[tuple[Any, SingleThreadedExecutor]]:
    """A /lbl/ranges publisher matched with the recorder (rclpy shut down on exit)."""
    rclpy.init()
    node = rclpy.create_node("publisher")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(RangeMeasurement, "/lbl/ranges", qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        yield publisher, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def _publish_pings(publisher: Any, count: int) -> None:
    """Pings 0..count-1 stamped every 4 s of record time, delivered before returning."""
    for k in range(count):
        stamp = Header(stamp=Time(sec=START_S + 4 * k))
        publisher.publish(RangeMeasurement(header=stamp, node_id=1, ping_sequence=k))
    publisher.wait_for_all_acked()


def test_records_splits_and_closes_on_sigterm(tmp_path: Path) -> None:
    (tmp_path / "estimator.yaml").write_text("sound_speed:\n  constant_mps: 1475.0\n")
    configs = [f"estimator {tmp_path / 'estimator.yaml'}"]
    out, recorder = _start_recorder(tmp_path, split_minutes=1.0, configs=configs)
    with _ranges_publisher() as (publisher, _):
        _publish_pings(publisher, 38)  # 150 s of record time: three one-minute splits
    recorder.send_signal(signal.SIGTERM)
    output, _ = recorder.communicate(timeout=30)
    assert recorder.returncode == 0, output
    splits = sorted(out.glob("split_*"))
    assert [s.name for s in splits] == ["split_0000", "split_0001", "split_0002"]
    recorded = []
    with AnyReader(splits) as reader:  # rosbags opens every split: each one is complete
        ranges = [c for c in reader.connections if c.topic == "/lbl/ranges"]
        for connection, timestamp, raw in reader.messages(connections=ranges):
            message = reader.deserialize(raw, connection.msgtype)
            assert timestamp == message.header.stamp.sec * 10**9
            recorded.append(message.ping_sequence)
    assert recorded == list(range(38))
    assert check_bag(out).unverified == ()  # every chunk, data-section and summary CRC written
    for split in splits:  # each split begins with the configuration (independent decoder)
        (mcap,) = split.glob("*.mcap")
        stamps, configs_found = [], []
        for record in read_ros2_messages(str(mcap)):
            if record.channel.topic == "/lbl/config":
                configs_found.append((record.log_time_ns, record.ros_msg.data))
            else:
                stamps.append(record.log_time_ns)
        ((log_ns, text),) = configs_found
        assert log_ns == min(stamps)
        name, mapping = parse_document(text)
        assert (name, mapping["sound_speed"]["constant_mps"]) == (ESTIMATOR, 1475.0)
    assert len(read_day(out).configs[ESTIMATOR]) == 1  # the same in every split


def _flushed_messages(mcap: Path) -> int:
    """Messages of ``mcap`` on disk so far (0 while the recorder has not written its header)."""
    try:
        return len(scan_mcap(mcap).messages)
    except (FileNotFoundError, BagError):
        return 0


def test_sigkill_loses_at_most_the_last_flush(tmp_path: Path) -> None:
    """A SIGKILLed recorder's open split is on disk up to its last flush: recover salvages it."""
    out, recorder = _start_recorder(tmp_path, split_minutes=60.0, flush_seconds=10.0)
    mcap = out / "split_0000" / "split_0000.mcap"
    try:
        with _ranges_publisher() as (publisher, executor):
            # 148 s of pings every 4 s in one split; flushes at the first message, then at the
            # first one 10 s or more after the previous flush: 0, 12, 24, ..., 144 s.
            _publish_pings(publisher, 38)
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline:  # until the flush at 144 s is on disk
                if _flushed_messages(mcap) >= 37:
                    break
                executor.spin_once(timeout_sec=0.05)
    finally:
        recorder.kill()
        recorder.communicate(timeout=30)
    scan = scan_mcap(mcap)
    assert not scan.complete  # killed: no summary, no footer
    assert scan.unverified == ()  # each chunk on disk with its CRC
    report = recover_bag(out, tmp_path / "recovered")
    assert report.counts == {"/lbl/ranges": 37}  # pings 0..36; the one at 148 s is lost
    with AnyReader([tmp_path / "recovered"]) as reader:
        sequences = [
            reader.deserialize(raw, c.msgtype).ping_sequence for c, _, raw in reader.messages()
        ]
    assert sequences == list(range(37))
