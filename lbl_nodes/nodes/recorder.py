"""Room: nodes (a field node). Recorder node: topics into rosbag2 MCAP folders with rosbags (no
``ros2 bag`` needed).

Subscribes each configured topic with ``raw=True`` (reliable, ``queue_depth``) and writes the
CDR bytes unchanged with :class:`~lbl_nodes.bagfiles.write.BagWriter` (rosbags' writer, MCAP
storage, with every CRC of the format written: each chunk's as it goes to disk, the data
section's and the summary's at close); the lbl_msgs types are registered in the typestore from
:func:`lbl_msgs.definitions.message_definitions`, so the bags carry full definitions.

Every split begins with one chunk that holds the definitions of every recorded topic and the
day's configurations: one ``/lbl/config`` message per ``configs`` entry (``NAME PATH``; the
name ``estimator`` is the ``lbl estimate`` YAML, stored resolved; see
:mod:`lbl_nodes.bagfiles.configs`), stamped with the split's first message. The files are read
once, at start (a bad one stops the recorder before it records).

Log time: the message's ``header.stamp`` (every default topic starts with a Header; read from
the CDR bytes), else the node clock (simulated time with ``use_sim_time``).

Splits: the recording is cut into one complete rosbag2 folder per ``split_minutes`` of record
time (log time), ``OUT/split_0000/``, ``OUT/split_0001/``, ... (split k holds log times from
``first + k·split`` on; a late message goes to the open split). A split is closed (summary and
metadata written) as soon as a message of a later split arrives, so a crash loses at most the
open split. Within a split the data is written to disk every ``flush_seconds`` of record
time (a complete MCAP chunk with its message index), so a SIGKILL loses at most the last
``flush_seconds`` and ``lbl bag recover`` salvages the rest of the open split. rosbags keeps a
chunk in memory until it reaches 1 MiB; the flush closes the chunk early through the MCAP
storage writer of rosbags 0.11 (pinned; the kill test guards this).
An ``out_dir`` that already holds splits is refused, unless ``continue_splits`` (a restart
after a crash): the new splits are then numbered on from the highest one there, so the
recorder never writes into a split of its predecessor.

On SIGINT/SIGTERM it keeps receiving until nothing arrived for ``drain_quiet_s`` (at most
``drain_max_s``), then closes the open split. Started by a harness (a coordination channel,
:func:`lbl_nodes.runtime.channel`), it sends ``matched`` whenever the number of publishers
matched on all its subscriptions changes (so that whoever restarts it can wait until it hears
everyone again).

A message that cannot be written (disk full, a folder that cannot be made) is counted and
logged (once per run of failures) and the recorder keeps receiving. ``/diagnostics`` every
``diagnostics_period_s`` of the node clock (simulated time with ``use_sim_time``; the stamp is
that clock, so it splits like everything else), status ``recorder: recording``: the output
folder, the open split, messages written (in all and per topic, keyed by topic name), bytes
written, flushes and the record time of the last one, publishers matched, write failures, and
in the field (no ``use_sim_time``) the free disk at ``out_dir`` (left out in simulation, so a
simulated day's diagnostics are the same in every run). Level ERROR while writing fails (the
latest write failed), WARN below ``min_free_disk_mb`` free, else OK.
"""

from __future__ import annotations

import functools
import importlib
import math
import os
import shutil
import struct
import sys
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import StoragePlugin, WriterError
from rosbags.rosbag2.storage_mcap import McapWriter
from std_msgs.msg import Header

from lbl_estimator.errors import ConfigError
from lbl_nodes.bagfiles.configs import CONFIG_QOS, CONFIG_TYPE, load_entry
from lbl_nodes.bagfiles.typestore import lbl_typestore
from lbl_nodes.bagfiles.write import BagWriter, serialize
from lbl_nodes.diagnostics import key_values
from lbl_nodes.params import RecorderConfig
from lbl_nodes.runtime import (
    NS_PER_S,
    Matched,
    channel,
    declare_config,
    ns_to_s,
    run_node,
    s_to_ns,
    steady_clock,
)
from lbl_nodes.topics import TOPICS

__all__ = ["RecorderNode", "header_stamp_ns", "main"]

_STAMPED_FIRST_FIELDS = ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")


def header_stamp_ns(raw: bytes) -> int:
    """The leading Header's (or Time's) stamp of a CDR message, ns since the epoch."""
    little_endian = raw[1] == 1  # encapsulation: 0x0001 CDR_LE, 0x0000 CDR_BE
    sec, nanosec = struct.unpack("<iI" if little_endian else ">iI", raw[4:12])
    return sec * NS_PER_S + nanosec


def _first_field_type(typestore: Any, msgtype: str) -> str:
    fields = typestore.fielddefs[msgtype][1]
    _, (_, spec) = fields[0]
    return spec[0] if isinstance(spec, tuple) else str(spec)


class RecorderNode(Node):
    """See the module docstring."""

    def __init__(self, config: RecorderConfig) -> None:
        super().__init__("recorder")
        self.config = config = declare_config(self, config)
        self.typestore = lbl_typestore()
        self.out = Path(config.out_dir)
        if not config.continue_splits and any(self.out.glob("split_*")):
            raise ConfigError("out_dir", f"{self.out} already holds a recording: use a new one")
        self.out.mkdir(parents=True, exist_ok=True)
        self.split_ns = s_to_ns(config.split_minutes * 60.0)
        self.flush_ns = s_to_ns(config.flush_seconds)
        self.flushed_ns = 0
        self.first_ns: int | None = None
        self.split_index = -1
        existing = [int(p.name[len("split_") :]) for p in self.out.glob("split_[0-9]*")]
        self.first_index = max(existing, default=-1) + 1
        self.writer: BagWriter | None = None
        strings = self.typestore.types[CONFIG_TYPE]
        self.config_messages = [
            serialize(strings(data=text)) for _, text in map(load_entry, config.configs)
        ]
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.bytes_written = 0
        self.flushes = 0
        self.write_failures = 0
        self.write_error = ""  # the latest write's error; "" once a write succeeded
        self.last_arrival = time.monotonic()
        self.stamped: dict[str, bool] = {}
        self.types: dict[str, str] = {}
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.matched = -1
        qos = QoSProfile(depth=config.queue_depth, reliability=ReliabilityPolicy.RELIABLE)
        for entry in config.topics:
            topic, msgtype = entry.split()
            package, _, name = msgtype.split("/")
            cls = getattr(importlib.import_module(f"{package}.msg"), name)
            self.types[topic] = msgtype
            self.stamped[topic] = _first_field_type(self.typestore, msgtype) in (
                _STAMPED_FIRST_FIELDS
            )
            self.subscriptions_by_topic[topic] = self.create_subscription(
                cls, topic, functools.partial(self._on_message, topic), qos, raw=True
            )
            self.counts[topic] = 0
        self.in_field = not self.get_parameter("use_sim_time").value
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
        self.create_timer(config.diagnostics_period_s, self._publish_diagnostics)
        if channel().active:
            self.create_timer(0.1, self._report_matched, clock=steady_clock())

    def _report_matched(self) -> None:
        matched = sum(s.get_publisher_count() for s in self.subscriptions_by_topic.values())
        if matched != self.matched:
            self.matched = matched
            channel().send(Matched(matched))

    def _log_time_ns(self, topic: str, raw: bytes) -> int:
        if self.stamped[topic]:
            return header_stamp_ns(raw)
        return int(self.get_clock().now().nanoseconds)

    def _open_split(self, index: int, log_ns: int) -> None:
        """Open split ``index``: its first chunk holds every definition and the configurations
        (stamped ``log_ns``, the split's first message)."""
        self._close_split()
        path = self.out / f"split_{index:04d}"
        self.writer = BagWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.split_index = index
        self.connections = {
            topic: self.writer.add_connection(topic, msgtype, typestore=self.typestore)
            for topic, msgtype in self.types.items()
        }
        if self.config_messages:
            configs = self.writer.add_connection(
                TOPICS["config"],
                CONFIG_TYPE,
                typestore=self.typestore,
                offered_qos_profiles=[CONFIG_QOS],
            )
            for message in self.config_messages:
                self.writer.write(configs, log_ns, message)
        storage = self.writer.storage
        assert isinstance(storage, McapWriter)  # the storage plugin this recorder opens
        storage.close_chunk()

    def _close_split(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def _on_message(self, topic: str, raw: bytes) -> None:
        self.last_arrival = time.monotonic()
        try:
            self._write(topic, self._log_time_ns(topic, raw), raw)
        except (OSError, WriterError) as err:
            self.write_failures += 1
            if not self.write_error:
                self.get_logger().error(f"cannot write {topic} into {self.out}: {err}")
            self.write_error = str(err)
            return
        self.write_error = ""
        self.counts[topic] += 1
        self.bytes_written += len(raw)

    def _write(self, topic: str, log_ns: int, raw: bytes) -> None:
        if self.first_ns is None:
            self.first_ns = log_ns
        index = self.first_index + max(0, (log_ns - self.first_ns) // self.split_ns)
        if self.writer is None or index > self.split_index:
            self._open_split(int(index), log_ns)
        assert self.writer is not None
        self.writer.write(self.connections[topic], log_ns, bytes(raw))
        if log_ns - self.flushed_ns >= self.flush_ns:
            self._flush(log_ns)

    def _flush(self, log_ns: int) -> None:
        """Put the pending chunk of the open split on disk (see the module docstring)."""
        assert self.writer is not None
        storage = self.writer.storage
        assert isinstance(storage, McapWriter)  # the storage plugin this recorder opens
        storage.close_chunk()
        storage.bio.flush()
        os.fsync(storage.bio.fileno())
        self.flushed_ns = log_ns
        self.flushes += 1

    def _publish_diagnostics(self) -> None:
        written = sum(self.counts.values())
        matched = sum(s.get_publisher_count() for s in self.subscriptions_by_topic.values())
        split = f"split_{self.split_index:04d}" if self.split_index >= 0 else "none"
        values: dict[str, object] = {
            "out_dir": self.out,
            "split": split,
            "messages_written": written,
            "bytes_written": self.bytes_written,
            "flushes": self.flushes,
            "last_flush_s": ns_to_s(self.flushed_ns) if self.flushes else math.nan,
            "matched_publishers": matched,
            "write_failures": self.write_failures,
        }
        free_mb = shutil.disk_usage(self.out).free / 1e6 if self.in_field else math.inf
        if self.in_field:
            values["free_disk_mb"] = round(free_mb)
        values.update(self.counts)
        ok, warn, error = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
        if self.write_error:
            level, message = error, f"writing failed: {self.write_error}"
        elif free_mb < self.config.min_free_disk_mb:
            level, message = warn, f"only {free_mb:.0f} MB free at {self.out}"
        else:
            level = ok
            message = f"{split}: {written} messages from {matched} publishers"
        status = DiagnosticStatus(
            level=level,
            name=f"{self.get_name()}: recording",
            message=message,
            hardware_id=str(self.out),
            values=key_values(**values),
        )
        header = Header(stamp=self.get_clock().now().to_msg())
        self.diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def close(self, executor: Any) -> None:
        """Drain what is still arriving, then close the open split."""
        deadline = time.monotonic() + self.config.drain_max_s
        self.last_arrival = time.monotonic()
        while time.monotonic() < deadline:
            quiet_until = self.last_arrival + self.config.drain_quiet_s
            if time.monotonic() >= quiet_until:
                break
            executor.spin_once(timeout_sec=max(0.0, min(quiet_until, deadline) - time.monotonic()))
        self._close_split()
        print(f"recorder: {sum(self.counts.values())} messages {self.counts}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """``lbl-recorder --config FILE [--ros-args -p use_sim_time:=true]``."""
    return run_node("lbl-recorder", RecorderConfig, RecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
