"""``lbl monitor``: a live terminal view of every LBL node on the ROS graph.

    lbl monitor [--once] [--wait S] [--stale S] [--estimator-config F]

One row per node seen on the graph (its ``/diagnostics``, or just its name): worst status
level, pings, response rate, last RTT and slant range, GPS status (of an emulated GPS: its
``fix_state``), slot timing error and the message of its worst status; below, the estimator's
latest position (ENU ``map``: east, north) with its standard deviations and correlation, from
``/lbl/pose``. The last RTT and range come from ``/lbl/ranges``; the range is
``c (RTT - TAT) / 2`` with the TAT and nominal sound speed of the estimator configuration
(``--estimator-config``, default: the packaged defaults).

``--once`` prints one snapshot and exits: it waits until every node publishing ``/diagnostics``
has been heard from, and a pose and a range of every ranging node if they are published, at
most ``--wait`` s (a node pings once per 12 s cycle); exit status 1 when no node was seen at
all. DDS: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` defaults to LOCALHOST, as for ``lbl node``.

:func:`table_model` (pure) turns the latest messages into :class:`MonitorModel`;
:func:`render` draws it with rich.

Room: the command line (stays here until the command modules move to lbl_nodes/cli/).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from lbl_msgs.msg import RangeMeasurement
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table

from lbl_estimator.config import load_config, nominal_sound_speed_mps, sound_speed_model
from lbl_estimator.constants import SOUND_SPEED_MPS, TAT_S
from lbl_estimator.errors import LblError, one_line
from lbl_estimator.ranging import slant_range_m
from lbl_nodes.diagnostics import LEVEL_NAMES, level_name, node_of, values_of
from lbl_nodes.runtime import stamp_s
from lbl_nodes.topics import TOPICS

__all__ = ["EstimateView", "MonitorModel", "NodeRow", "Snapshot", "main", "render", "table_model"]

_LEVELS = {name: number for number, name in LEVEL_NAMES.items()}
_STYLES = {"OK": "green", "WARN": "yellow", "ERROR": "bold red", "STALE": "dim", "-": "dim"}


@dataclass(frozen=True)
class Snapshot:
    """The latest messages the monitor holds.

    Attributes:
        statuses: Status name -> (monitor time it arrived, s; DiagnosticStatus).
        ranges: Node id -> its latest RangeMeasurement.
        valid_ranges: Node id -> its latest valid RangeMeasurement.
        pose: The latest PoseWithCovarianceStamped, or None.
        graph_nodes: Names of the nodes on the graph (the monitor's own excluded).
        now_s: Monitor time of the snapshot, s (same clock as ``statuses``).
    """

    statuses: Mapping[str, tuple[float, Any]] = field(default_factory=dict)
    ranges: Mapping[int, Any] = field(default_factory=dict)
    valid_ranges: Mapping[int, Any] = field(default_factory=dict)
    pose: Any = None
    graph_nodes: tuple[str, ...] = ()
    now_s: float = 0.0


@dataclass(frozen=True)
class NodeRow:
    """One node's line of the table; None where the node does not report the item."""

    node: str
    level: str  # OK | WARN | ERROR | STALE | - (no /diagnostics heard)
    pings: int | None = None
    response_rate: float | None = None
    last_rtt_s: float | None = None
    last_range_m: float | None = None
    last_rejection: str = ""
    gps: str = ""
    slot_timing_error_s: float | None = None
    message: str = ""
    age_s: float | None = None


@dataclass(frozen=True)
class EstimateView:
    """The estimator's latest pose: ENU position (m), standard deviations (m), correlation."""

    stamp_s: float
    east_m: float
    north_m: float
    sigma_east_m: float
    sigma_north_m: float
    correlation: float


@dataclass(frozen=True)
class MonitorModel:
    """What the view shows: one row per node (sorted by name) and the estimate."""

    rows: tuple[NodeRow, ...]
    estimate: EstimateView | None


def _number(values: Mapping[str, str], key: str) -> float | None:
    try:
        value = float(values[key])
    except (KeyError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _ranging_id(node: str) -> int | None:
    prefix, _, number = node.rpartition("_")
    return int(number) if prefix == "ranging" and number.isdigit() else None


def _gps_text(status: Any) -> str:
    values = values_of(status)
    source = status.message.removeprefix("time source ")
    fix = "fix" if values.get("fix_valid") == "True" else "no fix"
    satellites = values.get("satellites", "-1")
    return f"{source}, {fix}" + (f", {satellites} sats" if satellites != "-1" else "")


def _row(
    node: str,
    statuses: list[tuple[float, Any]],
    snapshot: Snapshot,
    *,
    sound_speed_mps: float,
    tat_s: float,
    stale_after_s: float,
) -> NodeRow:
    by_part = {s.name.split(":", 1)[-1].strip(): s for _, s in statuses}
    values: dict[str, str] = {}
    for _, status in statuses:
        values.update(values_of(status))
    worst = max((s for _, s in statuses), key=lambda s: _LEVELS.get(level_name(s), 3), default=None)
    age_s = snapshot.now_s - max(t for t, _ in statuses) if statuses else None
    level = "-" if worst is None else level_name(worst)
    if age_s is not None and age_s > stale_after_s:
        level = "STALE"
    node_id = _ranging_id(node)
    last = snapshot.ranges.get(node_id) if node_id is not None else None
    valid = snapshot.valid_ranges.get(node_id) if node_id is not None else None
    pings = _number(values, "pings")
    return NodeRow(
        node=node,
        level=level,
        pings=None if pings is None else int(pings),
        response_rate=_number(values, "response_rate"),
        last_rtt_s=float(valid.rtt_s) if valid is not None else None,
        last_range_m=None
        if valid is None
        else slant_range_m(float(valid.rtt_s), sound_speed_mps, tat_s),
        last_rejection="" if last is None or last.valid else str(last.rejection_reason),
        gps=_gps_text(by_part["GPS fix"]) if "GPS fix" in by_part else values.get("fix_state", ""),
        slot_timing_error_s=_number(values, "slot_timing_error_s"),
        message="" if worst is None else str(worst.message),
        age_s=age_s,
    )


def _estimate(pose: Any) -> EstimateView | None:
    if pose is None:
        return None
    cov = pose.pose.covariance  # row-major 6x6 over x (east), y (north), z, roll, pitch, yaw
    var_e, var_n, cov_en = float(cov[0]), float(cov[7]), float(cov[1])
    sigma_e, sigma_n = math.sqrt(max(var_e, 0.0)), math.sqrt(max(var_n, 0.0))
    correlation = cov_en / (sigma_e * sigma_n) if sigma_e > 0 and sigma_n > 0 else 0.0
    position = pose.pose.pose.position
    return EstimateView(
        stamp_s(pose.header.stamp),
        float(position.x),
        float(position.y),
        sigma_e,
        sigma_n,
        correlation,
    )


def table_model(
    snapshot: Snapshot,
    *,
    sound_speed_mps: float = SOUND_SPEED_MPS,
    tat_s: float = TAT_S,
    stale_after_s: float = 5.0,
) -> MonitorModel:
    """The table of ``snapshot`` (pure): a row for every node heard or seen on the graph.

    A node whose newest status is older than ``stale_after_s`` (s) shows as STALE; the slant
    range of the last valid RTT uses ``sound_speed_mps`` (m/s) and ``tat_s`` (s).
    """
    grouped: dict[str, list[tuple[float, Any]]] = {name: [] for name in snapshot.graph_nodes}
    for name, (received_s, status) in snapshot.statuses.items():
        grouped.setdefault(node_of(name), []).append((received_s, status))
    for node_id in snapshot.ranges:
        grouped.setdefault(f"ranging_{node_id}", [])
    rows = tuple(
        _row(
            node,
            statuses,
            snapshot,
            sound_speed_mps=sound_speed_mps,
            tat_s=tat_s,
            stale_after_s=stale_after_s,
        )
        for node, statuses in sorted(grouped.items())
    )
    return MonitorModel(rows, _estimate(snapshot.pose))


# -- rendering ---------------------------------------------------------------------------------
def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def render(model: MonitorModel, title: str = "LBL nodes") -> Any:
    """A rich renderable of the model: the node table and the estimate below it."""
    nodes = Table(title=title, title_justify="left")
    for column in ("node", "status", "pings", "resp.", "last RTT s", "range m", "GPS"):
        nodes.add_column(column, no_wrap=True)
    nodes.add_column("slot err ms", no_wrap=True)
    nodes.add_column("message")
    nodes.add_column("age s", no_wrap=True)
    for row in model.rows:
        rtt = _fmt(row.last_rtt_s, ".4f")
        if row.last_rejection:
            rtt = f"{rtt} ({row.last_rejection})"
        slot_ms = None if row.slot_timing_error_s is None else row.slot_timing_error_s * 1e3
        nodes.add_row(
            row.node,
            f"[{_STYLES.get(row.level, '')}]{row.level}[/]",
            _fmt(row.pings, "d"),
            _fmt(row.response_rate, ".2f"),
            rtt,
            _fmt(row.last_range_m, ".1f"),
            row.gps or "-",
            _fmt(slot_ms, ".1f"),
            row.message,
            _fmt(row.age_s, ".1f"),
        )
    estimate = Table(title="estimator position (map, ENU)", title_justify="left")
    for column in ("stamp UTC", "east m", "north m", "σ east m", "σ north m", "ρ"):
        estimate.add_column(column, no_wrap=True)
    e = model.estimate
    if e is None:
        estimate.add_row("no /lbl/pose yet", "-", "-", "-", "-", "-")
    else:
        stamp = time.strftime("%H:%M:%S", time.gmtime(e.stamp_s))
        estimate.add_row(
            stamp,
            f"{e.east_m:.1f}",
            f"{e.north_m:.1f}",
            f"{e.sigma_east_m:.1f}",
            f"{e.sigma_north_m:.1f}",
            f"{e.correlation:+.2f}",
        )
    return Group(nodes, estimate)


# -- ROS side ----------------------------------------------------------------------------------
class _Monitor:
    """Subscribes to the three topics and keeps the latest messages."""

    def __init__(self) -> None:
        self.node = Node(f"lbl_monitor_{os.getpid()}")
        self.statuses: dict[str, tuple[float, Any]] = {}
        self.ranges: dict[int, Any] = {}
        self.valid_ranges: dict[int, Any] = {}
        self.pose: Any = None
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(
            DiagnosticArray, TOPICS["diagnostics"], self._on_diagnostics, qos
        )
        self.node.create_subscription(RangeMeasurement, TOPICS["ranges"], self._on_range, qos)
        self.node.create_subscription(PoseWithCovarianceStamped, TOPICS["pose"], self._on_pose, qos)
        self.diagnostics_topic = TOPICS["diagnostics"]
        self.ranges_topic, self.pose_topic = TOPICS["ranges"], TOPICS["pose"]

    def _on_diagnostics(self, array: Any) -> None:
        now = time.monotonic()
        for status in array.status:
            self.statuses[status.name] = (now, status)

    def _on_range(self, msg: Any) -> None:
        self.ranges[int(msg.node_id)] = msg
        if msg.valid:
            self.valid_ranges[int(msg.node_id)] = msg

    def _on_pose(self, msg: Any) -> None:
        self.pose = msg

    def graph_nodes(self) -> tuple[str, ...]:
        own = self.node.get_name()
        return tuple(sorted(n for n in set(self.node.get_node_names()) if n != own))

    def all_heard(self) -> bool:
        """True once every publisher of /diagnostics has been heard from (and one exists), and,
        if anyone publishes them, a pose and as many nodes' ranges as there are publishers."""
        infos = self.node.get_publishers_info_by_topic(self.diagnostics_topic)
        heard = {node_of(name) for name in self.statuses}
        range_publishers = self.node.count_publishers(self.ranges_topic)
        return (
            bool(infos)
            and all(info.node_name in heard for info in infos)
            and len(self.ranges) >= range_publishers
            and (self.pose is not None or self.node.count_publishers(self.pose_topic) == 0)
        )

    def snapshot(self) -> Snapshot:
        return Snapshot(
            dict(self.statuses),
            dict(self.ranges),
            dict(self.valid_ranges),
            self.pose,
            self.graph_nodes(),
            time.monotonic(),
        )


def _range_constants(path: str | None) -> tuple[float, float]:
    config = load_config(path)
    return nominal_sound_speed_mps(sound_speed_model(config.sound_speed)), config.tat_s


def main(argv: list[str] | None = None) -> int:
    """``lbl monitor [--once] [--wait S] [--estimator-config F]``."""
    parser = argparse.ArgumentParser(prog="lbl monitor", description=__doc__.split("\n\n")[0])
    parser.add_argument("--once", action="store_true", help="print one snapshot and exit")
    parser.add_argument("--wait", type=float, default=5.0, help="--once: wait at most S s (5)")
    parser.add_argument("--stale", type=float, default=5.0, help="STALE after S s silent (5)")
    parser.add_argument("--estimator-config", default=None, help="for TAT and sound speed")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)

    try:
        sound_speed, tat = _range_constants(args.estimator_config)
    except LblError as err:
        print(f"lbl monitor: {one_line(str(err))}", file=sys.stderr)
        return 2
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    rclpy.init()
    monitor = _Monitor()
    executor = SingleThreadedExecutor()
    executor.add_node(monitor.node)

    def model() -> MonitorModel:
        return table_model(
            monitor.snapshot(), sound_speed_mps=sound_speed, tat_s=tat, stale_after_s=args.stale
        )

    try:
        if args.once:
            deadline = time.monotonic() + args.wait
            while not monitor.all_heard() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            snapshot_model = model()
            console = Console(width=None if sys.stdout.isatty() else 200)
            console.print(render(snapshot_model))
            return 0 if snapshot_model.rows else 1
        with Live(render(model()), refresh_per_second=2, screen=False) as live:
            next_draw = time.monotonic()
            while True:
                executor.spin_once(timeout_sec=0.1)
                if time.monotonic() >= next_draw:
                    live.update(render(model()))
                    next_draw = time.monotonic() + 0.5
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        executor.remove_node(monitor.node)
        monitor.node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
