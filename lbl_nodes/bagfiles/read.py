"""Open a recorded bag and extract the day: pings, attitude, truth and the estimator's outputs.

A bag is a rosbag2 folder (``metadata.yaml`` + ``.mcap``), a folder of such folders (the
recorder's ``OUT/split_NNNN/``, read as one bag in time order) or a bare ``.mcap`` file.
Messages are decoded with :func:`~lbl_nodes.bagfiles.typestore.lbl_typestore`; a topic of the
graph recorded with another type or definition is refused (:class:`~lbl_nodes.bagfiles.BagError`).

Units: s (header stamps, since the Unix epoch), m, rad, m/s. The estimator's REP 103 outputs
(x = east, y = north, yaw = π/2 − heading) are turned back into north/east/heading.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError

from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.types import AttitudeSample, Ping, Rejection
from lbl_nodes import runtime
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.typestore import lbl_typestore, type_problem
from lbl_nodes.topics import TOPICS

__all__ = [
    "CurrentTrack",
    "OdometryTrack",
    "PoseTrack",
    "RecordedDay",
    "RecordedPing",
    "bag_parts",
    "decode",
    "heading_from_quaternion",
    "iter_messages",
    "open_bag",
    "read_day",
    "stamp_s",
]

_RECOVER_HINT = "salvage its messages with 'lbl bag recover'"


class RecordedPing(NamedTuple):
    """One RangeMeasurement as recorded: the ping (rtt None when NaN) and the node's verdict."""

    ping: Ping
    sequence: int
    valid: bool
    rejection_reason: str


class PoseTrack(NamedTuple):
    """Positions and headings, arrays of shape (n,): s, m, m, rad (from north, clockwise), m²."""

    time_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    heading_rad: np.ndarray
    var_north_m2: np.ndarray
    var_east_m2: np.ndarray


class OdometryTrack(NamedTuple):
    """The estimator's odometry: pose and speed over ground (|linear twist|, m/s), shape (n,)."""

    pose: PoseTrack
    ground_speed_mps: np.ndarray


class CurrentTrack(NamedTuple):
    """Current estimates, arrays of shape (n,): s, m/s, m/s, (m/s)²."""

    time_s: np.ndarray
    north_mps: np.ndarray
    east_mps: np.ndarray
    var_north: np.ndarray
    var_east: np.ndarray


@dataclass(frozen=True)
class RecordedDay:
    """What a bag holds of a day, each series sorted by stamp.

    Attributes:
        pings: Every ranging outcome, by (stamp, node id).
        attitude: Glider attitude records (strictly increasing stamps).
        truth: The simulated glider's true track, or None in a field bag.
        pose, odometry, current: The live estimator's outputs, or None when not recorded.
        message_counts: Messages per topic in the bag.
        start_s, end_s: First and last record time (bag log time), s.
        duplicates_dropped: Identical records seen twice (e.g. recorded by two laptops).
    """

    pings: tuple[RecordedPing, ...]
    attitude: tuple[AttitudeSample, ...]
    truth: Truth | None
    pose: PoseTrack | None
    odometry: OdometryTrack | None
    current: CurrentTrack | None
    message_counts: dict[str, int]
    start_s: float
    end_s: float
    duplicates_dropped: int

    def estimator_pings(self) -> tuple[Ping, ...]:
        """Pings for ``lbl_estimator``: the valid ones and those without a response.

        A ping the node rejected for another reason (e.g. no GPS position) carries no usable
        RTT; it is left out and counted in :meth:`node_rejections`.
        """
        return tuple(
            p.ping
            for p in self.pings
            if p.valid or p.rejection_reason == Rejection.NO_RESPONSE.value
        )

    def node_rejections(self) -> dict[str, int]:
        """Pings the nodes flagged invalid, by reason (no response included)."""
        return dict(Counter(p.rejection_reason or "unspecified" for p in self.pings if not p.valid))


def bag_parts(path: str | Path) -> tuple[Path, ...]:
    """The rosbag2 folders (or the .mcap file) that make up the bag at ``path``, in order.

    Raises:
        BagError: ``path`` does not exist or holds no bag.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or folder")
    if path.is_file() or (path / "metadata.yaml").is_file():
        return (path,)
    splits = sorted(
        child
        for child in path.iterdir()
        if child.is_dir() and ((child / "metadata.yaml").is_file() or any(child.glob("*.mcap")))
    )
    if splits:
        return tuple(splits)
    if any(path.glob("*.mcap")):
        return (path,)
    raise BagError(f"{path}: not a bag (no metadata.yaml, .mcap file or split folders)")


def _open_part(part: Path) -> Reader:
    if part.is_dir() and not (part / "metadata.yaml").is_file():
        raise BagError(
            f"{part}: metadata.yaml is missing, the recorder did not close this bag "
            f"(killed?); {_RECOVER_HINT}"
        )
    try:
        reader = Reader(part)
        reader.open()
    except (ReaderError, OSError, ValueError, KeyError) as err:
        raise BagError(f"{part}: cannot open as a rosbag2 bag ({err}); {_RECOVER_HINT}") from err
    for connection in reader.connections:
        problem = type_problem(connection.topic, connection.msgtype, connection.digest)
        if problem is not None:
            reader.close()
            raise BagError(f"{part}: {problem}")
    return reader


@contextmanager
def open_bag(path: str | Path) -> Iterator[list[Reader]]:
    """Open every part of a bag (rosbags readers, closed on exit); types are checked.

    Raises:
        BagError: No bag, a part that cannot be opened, or a topic with the wrong type.
    """
    with ExitStack() as stack:
        readers = []
        for part in bag_parts(path):
            reader = _open_part(part)
            stack.callback(reader.close)
            readers.append(reader)
        yield readers


def iter_messages(
    readers: Iterable[Reader], topics: Collection[str] | None = None
) -> Iterator[tuple[Connection, int, bytes]]:
    """(connection, log time ns, CDR bytes) of all parts merged in log-time order."""
    streams = []
    for reader in readers:
        chosen = [c for c in reader.connections if topics is None or c.topic in topics]
        if chosen:
            streams.append(reader.messages(connections=chosen))
    yield from heapq.merge(*streams, key=lambda item: item[1])


def decode(connection: Connection, log_time_ns: int, data: bytes) -> Any:
    """Deserialize one message; BagError names the topic and time when it is malformed."""
    try:
        return lbl_typestore().deserialize_cdr(data, connection.msgtype)
    except (SerdeError, ValueError, IndexError, KeyError, UnicodeDecodeError) as err:
        raise BagError(
            f"message on {connection.topic} at log time {log_time_ns} ns cannot be decoded "
            f"as {connection.msgtype}: {err}"
        ) from err


def stamp_s(header: Any) -> float:
    """A std_msgs/Header stamp in seconds."""
    return runtime.stamp_s(header.stamp)


def _optional(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def heading_from_quaternion(q: Any) -> float:
    """Heading from north, clockwise, rad in (−π, π], of a REP 103 ENU orientation."""
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    heading = math.pi / 2.0 - yaw
    return math.atan2(math.sin(heading), math.cos(heading))


def _ping(msg: Any) -> RecordedPing:
    ping = Ping(
        time_s=stamp_s(msg.header),
        beacon_id=int(msg.node_id),
        beacon_north_m=float(msg.north_m),
        beacon_east_m=float(msg.east_m),
        beacon_depth_m=float(msg.transponder_depth_m),
        rtt_s=_optional(msg.rtt_s),
    )
    return RecordedPing(ping, int(msg.ping_sequence), bool(msg.valid), str(msg.rejection_reason))


def _attitude(msg: Any) -> AttitudeSample:
    return AttitudeSample(
        time_s=stamp_s(msg.header),
        depth_m=float(msg.depth_m),
        heading_rad=float(msg.heading_rad),
        roll_rad=_optional(msg.roll_rad),
        pitch_rad=_optional(msg.pitch_rad),
        turn_rate_rps=_optional(msg.turn_rate_rps),
    )


def _truth_row(msg: Any) -> tuple[float, ...]:
    return (
        stamp_s(msg.header),
        msg.north_m,
        msg.east_m,
        msg.speed_mps,
        msg.current_north_mps,
        msg.current_east_mps,
    )


def _pose_row(header: Any, pose_with_covariance: Any) -> tuple[float, ...]:
    pose, cov = pose_with_covariance.pose, pose_with_covariance.covariance
    return (
        stamp_s(header),
        pose.position.y,
        pose.position.x,
        heading_from_quaternion(pose.orientation),
        cov[7],
        cov[0],
    )


def _odometry_row(msg: Any) -> tuple[float, ...]:
    linear = msg.twist.twist.linear
    return (*_pose_row(msg.header, msg.pose), math.hypot(linear.x, linear.y))


def _current_row(msg: Any) -> tuple[float, ...]:
    linear, cov = msg.twist.twist.linear, msg.twist.covariance
    return (stamp_s(msg.header), linear.y, linear.x, cov[7], cov[0])


def _columns(rows: list[tuple[float, ...]]) -> list[np.ndarray] | None:
    """Columns of the rows sorted by time (first column), identical rows once."""
    if not rows:
        return None
    return list(np.unique(np.array(rows, dtype=float), axis=0).T)


_DAY_TOPICS = {
    TOPICS[name]: name for name in ("ranges", "attitude", "truth", "pose", "odometry", "current")
}


def read_day(path: str | Path) -> RecordedDay:
    """Read a bag's pings, attitude, truth and estimator outputs (see :class:`RecordedDay`).

    Raises:
        BagError: No readable bag, wrong types, undecodable messages, or two different
            records at one stamp (pings: same node; attitude: same time).
    """
    rows: dict[str, list[Any]] = {name: [] for name in _DAY_TOPICS.values()}
    counts: Counter[str] = Counter()
    first_ns, last_ns = None, None
    with open_bag(path) as readers:
        for reader in readers:
            for connection in reader.connections:
                counts[connection.topic] += connection.msgcount
            if reader.message_count:
                first_ns = min(first_ns or reader.start_time, reader.start_time)
                last_ns = max(last_ns or reader.end_time, reader.end_time)
        convert = {
            "ranges": _ping,
            "attitude": _attitude,
            "truth": _truth_row,
            "pose": lambda msg: _pose_row(msg.header, msg.pose),
            "odometry": _odometry_row,
            "current": _current_row,
        }
        for connection, log_time_ns, data in iter_messages(readers, _DAY_TOPICS):
            name = _DAY_TOPICS[connection.topic]
            rows[name].append(convert[name](decode(connection, log_time_ns, data)))
    if first_ns is None or last_ns is None:
        raise BagError(f"{path}: the bag holds no messages")
    pings = sorted(set(rows["ranges"]), key=lambda p: (p.ping.time_s, p.ping.beacon_id))
    attitude = sorted(set(rows["attitude"]), key=lambda a: a.time_s)
    _refuse_clashes(pings, lambda p: (p.ping.time_s, p.ping.beacon_id), "pings of one node")
    _refuse_clashes(attitude, lambda a: a.time_s, "attitude records")
    truth = _columns(rows["truth"])
    pose = _columns(rows["pose"])
    odometry = _columns(rows["odometry"])
    current = _columns(rows["current"])
    kept = len(pings) + len(attitude)
    kept += sum(len(track[0]) for track in (truth, pose, odometry, current) if track is not None)
    return RecordedDay(
        pings=tuple(pings),
        attitude=tuple(attitude),
        truth=None if truth is None else Truth(*truth),
        pose=None if pose is None else PoseTrack(*pose),
        odometry=None if odometry is None else OdometryTrack(PoseTrack(*odometry[:6]), odometry[6]),
        current=None if current is None else CurrentTrack(*current),
        message_counts=dict(counts),
        start_s=first_ns * 1e-9,
        end_s=last_ns * 1e-9,
        duplicates_dropped=sum(map(len, rows.values())) - kept,
    )


def _refuse_clashes(records: list[Any], key: Callable[[Any], Any], what: str) -> None:
    for before, after in itertools.pairwise(records):
        if key(before) == key(after):
            raise BagError(f"two different {what} at stamp {key(before)}: {before} and {after}")
