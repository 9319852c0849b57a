"""Open recorded bags and extract the day: pings, attitude, truth, the estimator's outputs and
the configurations recorded with them.

A bag is a rosbag2 folder (``metadata.yaml`` + ``.mcap``), a folder of such folders (the
recorder's ``OUT/split_NNNN/``, read as one bag in time order) or a bare ``.mcap`` file. Every
file is read with :func:`~lbl_nodes.bagfiles.scan.scan_mcap` (strict framing, every CRC,
schemas against the known types) and a folder's ``metadata.yaml`` must agree with its files: a
damaged, cut or foreign bag is refused in one line (:class:`~lbl_nodes.bagfiles.BagError`)
that points at ``lbl bag recover``. Messages are decoded with
:func:`~lbl_nodes.bagfiles.typestore.lbl_typestore`.

Several bags (the field laptops' bags of one day) are read as one time-ordered day, and refused
when they do not belong together (:func:`open_bags`, :func:`day_of`): a file given twice (a bag
twice, or a bag and the folder holding it); time spans that do not overlap into one continuous
span; a topic with two types or a type with two definitions; two different pings of one node
at one stamp, or from two bags less than half a ranging cycle apart (:data:`MIN_PING_SPACING_S`:
two laptops running as one node); buoy positions in other local frames (the same
latitude/longitude made into other north/east metres: another array origin, inferred from the
pings, :data:`ORIGIN_TOLERANCE_M`). Identical records (recorded by two laptops) are kept once.
Which estimator configuration a day uses is :func:`lbl_nodes.bagfiles.configs.estimator_config`
(two different ones recorded are refused there, unless a command is given ``--config``).

Units: s (header stamps, since the Unix epoch), m, rad, m/s. The estimator's REP 103 outputs
(x = east, y = north, yaw = π/2 − heading) are turned back into north/east/heading.
"""

from __future__ import annotations

import heapq
import itertools
import math
import os
from collections import Counter, defaultdict
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.types import AttitudeSample, Ping, Rejection
from lbl_nodes import runtime
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.configs import config_name
from lbl_nodes.bagfiles.scan import DECODE_ERRORS, ChannelInfo, McapScan, holds_nul, scan_mcap
from lbl_nodes.bagfiles.typestore import lbl_typestore
from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.topics import TOPICS

__all__ = [
    "DAY_TOPICS",
    "MIN_PING_SPACING_S",
    "RECOVER_HINT",
    "Bag",
    "BagPaths",
    "CurrentTrack",
    "OdometryTrack",
    "PoseTrack",
    "RecordedDay",
    "RecordedPing",
    "bag_parts",
    "check_metadata",
    "day_of",
    "decode",
    "heading_from_quaternion",
    "iter_messages",
    "mcap_files",
    "open_bag",
    "open_bags",
    "read_day",
    "stamp_s",
    "topics_of",
    "unique_messages",
]

#: What a command tells its user to do with a damaged bag.
RECOVER_HINT = "run 'lbl bag recover'"
#: Two different pings of one node closer than this are two nodes with one id: a node pings
#: once in its window of a cycle (report Sec. 2.3: three 4 s windows, a 12 s cycle), so two
#: nodes sharing an id ping at most 8 s apart in turns (one pair at most 4 s): half a cycle, s.
MIN_PING_SPACING_S = 6.0
#: Two bags' array origins (inferred from their pings) further apart than this differ, m.
ORIGIN_TOLERANCE_M = 1.0
_MAX_METADATA_BYTES = 2**20
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's: metadata.yaml is long

#: One bag, or several bags of one day.
BagPaths = str | Path | Sequence[str | Path]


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
    """What a bag (or several bags of one day) holds of the day, each series sorted by stamp.

    Attributes:
        pings: Every ranging outcome, by (stamp, node id).
        attitude: Glider attitude records (strictly increasing stamps).
        truth: The simulated glider's true track, or None in a field bag.
        pose, odometry, current: The live estimator's outputs, or None when not recorded.
        message_counts: Messages per topic in the bags.
        start_s, end_s: First and last record time (bag log time), s.
        duplicates_dropped: Identical records seen twice (e.g. recorded by two laptops).
        configs: The configurations recorded on ``/lbl/config``: name -> the distinct YAML
            texts, in time order (:mod:`lbl_nodes.bagfiles.configs`; texts that are no
            configuration document under ``UNREADABLE``).
        origin_deg: The array origin (lat, lon, deg) of the local frame the nodes made their
            north/east in, inferred from their fixes; None when no ping has a finite fix.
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
    configs: dict[str, tuple[str, ...]]
    origin_deg: tuple[float, float] | None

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


class Bag(NamedTuple):
    """One bag as given: its path, its MCAP files (read and verified, in time order), its
    first and last log time (ns) and its messages per topic."""

    path: Path
    files: tuple[McapScan, ...]
    start_ns: int
    end_ns: int
    counts: Counter[str]


def _bag(path: Path, files: tuple[McapScan, ...]) -> Bag:
    times = [log_ns for scan in files for _, log_ns, _ in scan.messages]
    if not times:
        raise BagError(f"{path}: the bag holds no messages")
    counts = sum((scan.counts for scan in files), Counter[str]())
    return Bag(path, files, min(times), max(times), counts)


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


def mcap_files(part: Path) -> list[Path]:
    """The .mcap files of one bag part (a rosbag2 folder, or the file itself)."""
    files = sorted(part.glob("*.mcap")) if part.is_dir() else [part]
    if not files:
        raise BagError(f"{part}: no .mcap file in the folder")
    return files


def _metadata(part: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of a folder's metadata.yaml (bounded, checked)."""
    path = part / "metadata.yaml"
    try:
        if path.stat().st_size > _MAX_METADATA_BYTES:
            raise BagError(f"{path}: larger than a metadata.yaml can be")
        document = yaml.load(path.read_text(encoding="utf-8"), Loader=_YAML_LOADER)
        info = document["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
    except (
        OSError,
        UnicodeDecodeError,
        yaml.YAMLError,
        RecursionError,
        KeyError,
        TypeError,
    ) as err:
        raise BagError(f"{path}: unreadable ({type(err).__name__}); {RECOVER_HINT}") from err
    return info


def check_metadata(part: Path, scans: Sequence[McapScan]) -> None:
    """Raise BagError unless the folder's metadata.yaml describes its MCAP files as read."""
    info = _metadata(part)
    counts = sum((scan.counts for scan in scans), Counter[str]())
    channels = {c.topic: c for s in scans for c in s.channels.values()}
    times = [t for s in scans for _, t, _ in s.messages]
    try:
        files = sorted(str(name) for name in info["relative_file_paths"])
        listed = {
            entry["topic_metadata"]["name"]: (
                entry["topic_metadata"]["type"],
                entry["topic_metadata"].get("type_description_hash", ""),
                entry["message_count"],
            )
            for entry in info["topics_with_message_count"]
        }
        start = info["starting_time"]["nanoseconds_since_epoch"]
        duration = info["duration"]["nanoseconds"]
        total = info["message_count"]
    except (KeyError, TypeError, AttributeError) as err:
        reason = f"{type(err).__name__} {str(err)[:40]}"
        raise BagError(f"{part}/metadata.yaml: malformed ({reason}); {RECOVER_HINT}") from err
    found = {topic: (c.msgtype, c.digest, counts[topic]) for topic, c in channels.items()}
    wrong = []
    if files != sorted(s.path.name for s in scans):
        wrong.append("the files")
    if total != len(times):
        wrong.append(f"the message count ({total}, the files hold {len(times)})")
    if listed != found:
        wrong.append("the topics")
    if times and (start, duration) != (min(times), max(times) - min(times)):
        wrong.append("the time span")
    if wrong:
        raise BagError(
            f"{part}/metadata.yaml does not match its MCAP data ({', '.join(wrong)}); "
            f"{RECOVER_HINT}"
        )


def _read_part(part: Path) -> list[McapScan]:
    """The verified files of one part; BagError for anything damaged, cut or missing."""
    if part.is_dir() and not (part / "metadata.yaml").is_file():
        raise BagError(
            f"{part}: metadata.yaml is missing, the recorder did not close this bag "
            f"(killed?); {RECOVER_HINT}"
        )
    scans = [scan_mcap(file, verify_cdr=False) for file in mcap_files(part)]
    for scan in scans:
        if scan.problems:
            raise BagError(f"{scan.path}: {scan.first_problem()}; {RECOVER_HINT}")
    if part.is_dir():
        check_metadata(part, scans)
    return scans


def _same_files(bags: Sequence[Bag]) -> None:
    """Refuse a file that belongs to two of the bags (the same bag given twice)."""
    seen: dict[tuple[int, int], int] = {}
    for index, bag in enumerate(bags):
        for scan in bag.files:
            status = os.stat(scan.path)
            first = seen.setdefault((status.st_dev, status.st_ino), index)
            if first != index:
                raise BagError(
                    f"{bag.path} and {bags[first].path} share {scan.path.name}: one bag twice"
                )


def _utc(time_ns: int) -> str:
    """A log time as UTC clock time (as nanoseconds when no calendar holds it)."""
    try:
        return datetime.fromtimestamp(time_ns * 1e-9, UTC).isoformat(timespec="seconds")
    except (OverflowError, ValueError, OSError):
        return f"{time_ns} ns"


def _check_overlap(bags: Sequence[Bag]) -> None:
    """Refuse bags whose time spans do not overlap into one continuous span."""
    ordered = sorted(bags, key=lambda bag: bag.start_ns)
    covered_until, last = ordered[0].end_ns, ordered[0]
    for bag in ordered[1:]:
        if bag.start_ns > covered_until:
            gap_s = (bag.start_ns - covered_until) * 1e-9
            raise BagError(
                f"{bag.path} (from {_utc(bag.start_ns)}) starts {gap_s:.0f} s after {last.path} "
                f"and every earlier bag ended ({_utc(covered_until)}): the bags do not overlap "
                "in time (not the same day or deployment?)"
            )
        if bag.end_ns > covered_until:
            covered_until, last = bag.end_ns, bag


def topics_of(bags: Sequence[Bag]) -> dict[str, ChannelInfo]:
    """Topic -> channel over all bags, refusing a topic with two types or a type with two
    definitions (RIHS01 hash and text)."""
    topics: dict[str, tuple[Path, ChannelInfo]] = {}
    types: dict[str, tuple[Path, ChannelInfo]] = {}
    for bag in bags:
        for scan in bag.files:
            for channel in scan.channels.values():
                path, seen = topics.setdefault(channel.topic, (bag.path, channel))
                if seen.msgtype != channel.msgtype:
                    raise BagError(
                        f"topic {channel.topic} is {seen.msgtype} in {path} but "
                        f"{channel.msgtype} in {bag.path}"
                    )
                path, seen = types.setdefault(channel.msgtype, (bag.path, channel))
                if (seen.digest, seen.msgdef) != (channel.digest, channel.msgdef):
                    raise BagError(
                        f"{channel.msgtype} has another definition in {bag.path} (hash "
                        f"{channel.digest}) than in {path} (hash {seen.digest}): recorded with "
                        "different message versions"
                    )
    return {topic: channel for topic, (_, channel) in topics.items()}


def open_bags(paths: BagPaths) -> list[Bag]:
    """Open one bag or several bags of one day, every file verified (module docstring).

    Raises:
        BagError: No bag, a damaged, cut or foreign file, an empty bag, or bags that do not
            belong together (the same file twice, no common time span, a topic with two types
            or definitions).
    """
    given = [paths] if isinstance(paths, str | Path) else list(paths)
    if not given:
        raise BagError("no bag given")
    bags = [
        _bag(Path(path), tuple(s for part in bag_parts(path) for s in _read_part(part)))
        for path in given
    ]
    _same_files(bags)
    _check_overlap(bags)
    topics_of(bags)
    return bags


@contextmanager
def open_bag(path: str | Path) -> Iterator[list[McapScan]]:
    """The verified files of one bag, as a context (the files are read whole: nothing stays
    open); each has ``connections`` for :func:`iter_messages`.

    Raises:
        BagError: As :func:`open_bags`.
    """
    (bag,) = open_bags([path])
    yield list(bag.files)


def iter_messages(
    files: Iterable[McapScan], topics: Collection[str] | None = None
) -> Iterator[tuple[ChannelInfo, int, bytes]]:
    """(channel, log time ns, CDR bytes) of the files merged in log-time order (a tie keeps the
    files' and then the file's order)."""
    streams = []
    for order, scan in enumerate(files):
        chosen = {cid for cid, c in scan.channels.items() if topics is None or c.topic in topics}
        streams.append(
            sorted(
                (log_ns, order, k, scan.channels[cid], data)
                for k, (cid, log_ns, data) in enumerate(scan.messages)
                if cid in chosen
            )
        )
    for log_ns, _, _, channel, data in heapq.merge(*streams, key=lambda item: item[:3]):
        yield channel, log_ns, data


def unique_messages(
    messages: Iterable[tuple[ChannelInfo, int, bytes]],
) -> Iterator[tuple[ChannelInfo, int, bytes]]:
    """The messages (in log-time order) without repeats of one (topic, log time, bytes)."""
    seen_at: int | None = None
    seen: set[tuple[str, bytes]] = set()
    for channel, log_ns, data in messages:
        if log_ns != seen_at:
            seen_at, seen = log_ns, set()
        if (channel.topic, data) not in seen:
            seen.add((channel.topic, data))
            yield channel, log_ns, data


def decode(connection: Any, log_time_ns: int, data: bytes) -> Any:
    """Deserialize one message (``connection``: its topic and type); BagError names the topic
    and time when it is malformed (a NUL inside a string included: zero-filled bytes)."""
    store = lbl_typestore()
    where = f"damaged message on {connection.topic[:60]} at log time {log_time_ns} ns"
    try:
        message = store.deserialize_cdr(data, connection.msgtype)
    except DECODE_ERRORS as err:
        raise BagError(
            f"{where} (not a valid {connection.msgtype[:60]}: {str(err)[:40]}); {RECOVER_HINT}"
        ) from err
    if holds_nul(store, connection.msgtype, message):
        raise BagError(f"{where} (a string holds a NUL: zero-filled?); {RECOVER_HINT}")
    return message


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


#: The topics :func:`read_day` reads (and decodes), and their short names.
DAY_TOPICS = {
    TOPICS[name]: name
    for name in ("ranges", "attitude", "truth", "pose", "odometry", "current", "config")
}
_CONVERT: dict[str, Callable[[Any], Any]] = {
    "ranges": _ping,
    "attitude": runtime.attitude_sample,
    "truth": _truth_row,
    "pose": lambda msg: _pose_row(msg.header, msg.pose),
    "odometry": _odometry_row,
    "current": _current_row,
    "config": lambda msg: str(msg.data),
}


class _Position(NamedTuple):
    """Where a bag's node was: its GPS fix and the north/east the node made of it."""

    latitude_deg: float
    longitude_deg: float
    north_m: float
    east_m: float


def _origin_deg(position: _Position) -> tuple[float, float]:
    """The array origin (lat, lon, deg) whose tangent plane maps the fix to its north/east."""
    latitude, longitude, north, east = position
    origin = LocalTangentPlane(latitude, longitude).to_lat_lon(-north, -east)
    for _ in range(3):  # the plane's radii depend on the origin: converges in two steps
        plane = LocalTangentPlane(*origin)
        at_north, at_east = plane.to_north_east(latitude, longitude)
        origin = plane.to_lat_lon(at_north - north, at_east - east)
    return origin


def _array_origin(positions: dict[Path, _Position]) -> tuple[float, float] | None:
    """The array origin (lat, lon, deg) of the bags' nodes, None without a usable fix; refuses
    bags whose nodes placed themselves in different local frames."""
    origins = {}
    for path, position in positions.items():
        try:
            origins[path] = _origin_deg(position)
        except (ValueError, ArithmeticError):
            continue  # a fix out of the plane's range: nothing to compare
    if not origins:
        return None
    (first, reference), *others = origins.items()
    plane = LocalTangentPlane(*reference)
    for path, origin in others:
        distance_m = math.hypot(*plane.to_north_east(*origin))
        if distance_m > ORIGIN_TOLERANCE_M:
            raise BagError(
                f"{path} and {first} place the buoys in frames {distance_m:.0f} m apart "
                f"(array origins {origin[0]:.6f}, {origin[1]:.6f} and {reference[0]:.6f}, "
                f"{reference[1]:.6f}): configured with different origins"
            )
    return reference


def _refuse_node_clashes(pings: list[tuple[RecordedPing, Path]]) -> None:
    """Refuse two different pings of one node at one stamp, or closer than one window when
    they come from two bags (two laptops running as one node)."""
    by_node: defaultdict[int, list[tuple[RecordedPing, Path]]] = defaultdict(list)
    for recorded, path in pings:
        by_node[recorded.ping.beacon_id].append((recorded, path))
    for node, found in by_node.items():
        for (before, path_a), (after, path_b) in itertools.pairwise(found):
            apart_s = after.ping.time_s - before.ping.time_s
            if apart_s == 0.0 or (apart_s < MIN_PING_SPACING_S and path_a != path_b):
                where = "" if path_a == path_b else f" (in {path_a} and {path_b})"
                raise BagError(
                    f"two different pings of node {node} {apart_s:.1f} s apart at "
                    f"{_utc(round(before.ping.time_s * 1e9))}{where}: two nodes with one id?"
                )


def read_day(paths: BagPaths) -> RecordedDay:
    """Read the pings, attitude, truth, estimator outputs and configurations of one bag or of
    several bags of one day (see :class:`RecordedDay` and the module docstring).

    Raises:
        BagError: As :func:`open_bags` and :func:`day_of`.
    """
    return day_of(open_bags(paths))


def day_of(bags: Sequence[Bag]) -> RecordedDay:
    """The day the opened ``bags`` hold (:func:`read_day`).

    Raises:
        BagError: Undecodable messages; two different attitude records at one time; pings of
            one node that clash; bags of different array origins.
    """
    rows: dict[str, list[Any]] = {name: [] for name in DAY_TOPICS.values()}
    counts: Counter[str] = Counter()
    seen: set[tuple[str, int, bytes]] = set()
    duplicates = 0
    pings: list[tuple[RecordedPing, Path]] = []
    positions: dict[Path, _Position] = {}
    for bag in bags:
        counts.update(bag.counts)
        for channel, log_ns, data in iter_messages(bag.files, DAY_TOPICS):
            if (channel.topic, log_ns, data) in seen:
                duplicates += 1
                continue
            seen.add((channel.topic, log_ns, data))
            name = DAY_TOPICS[channel.topic]
            message = decode(channel, log_ns, data)
            rows[name].append(_CONVERT[name](message))
            if name == "ranges":
                pings.append((rows[name][-1], bag.path))
                position = _Position(
                    message.latitude_deg, message.longitude_deg, message.north_m, message.east_m
                )
                if bag.path not in positions and all(map(math.isfinite, position)):
                    positions[bag.path] = position
    pings.sort(key=lambda found: (found[0].ping.time_s, found[0].ping.beacon_id))
    attitude = sorted(rows["attitude"], key=lambda a: a.time_s)
    _refuse_node_clashes(pings)
    for before, after in itertools.pairwise(attitude):
        if before.time_s == after.time_s:
            raise BagError(
                f"two different attitude records at {_utc(round(before.time_s * 1e9))} "
                f"(depth {before.depth_m:.1f} and {after.depth_m:.1f} m): damaged, or two sources?"
            )
    origin_deg = _array_origin(positions)
    configs: dict[str, list[str]] = defaultdict(list)
    for text in rows["config"]:
        name = config_name(text)
        if text not in configs[name]:
            configs[name].append(text)
    truth = _columns(rows["truth"])
    pose = _columns(rows["pose"])
    odometry = _columns(rows["odometry"])
    current = _columns(rows["current"])
    return RecordedDay(
        pings=tuple(ping for ping, _ in pings),
        attitude=tuple(attitude),
        truth=None if truth is None else Truth(*truth),
        pose=None if pose is None else PoseTrack(*pose),
        odometry=None if odometry is None else OdometryTrack(PoseTrack(*odometry[:6]), odometry[6]),
        current=None if current is None else CurrentTrack(*current),
        message_counts=dict(counts),
        start_s=min(bag.start_ns for bag in bags) * 1e-9,
        end_s=max(bag.end_ns for bag in bags) * 1e-9,
        duplicates_dropped=duplicates,
        configs={name: tuple(texts) for name, texts in configs.items()},
        origin_deg=origin_deg,
    )
