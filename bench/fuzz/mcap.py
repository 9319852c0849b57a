"""Structure-aware damage of real MCAP bags the project writes (issue 12), for the fuzz runner.

Seed bags (built once per process, :func:`seed_bags`): a split written by the real recorder node
(rclpy, in a spawned process: the ranging and attitude topics, the day's estimator configuration
on ``/lbl/config``, flushed into several chunks with CRCs), the same split as a SIGKILL leaves it
(no summary), a simulated day and an ``lbl smooth`` output (the project's writer: one chunk,
every CRC), a zstd-compressed bag, a bag as rosbags 0.11 writes it (no CRC at all), and an lz4
bag of the ``mcap`` package's own writer (another layout of the same format).

Each case damages one thing of one seed, knowing where every record lies (:func:`records`):
a record's opcode or length (0, ±1, huge, the file size), truncation at every record boundary
and inside records, a chunk's CRC, compression name, sizes, times or compressed bytes (with the
chunk CRC left stale, or recomputed so that only the deeper checks can see it), the records
inside an uncompressed chunk (schema names and definitions, channel topics and schema ids,
message channels and payloads, zero-filled messages), message indexes, the summary section
(schemas, channels, chunk indexes, statistics, summary offsets; stale or recomputed summary
CRC), the footer, DataEnd, the magic, a zero-filled tail, and plain byte flips, insertions and
deletions. The outer CRCs (data section, summary) are recomputed after a mutation in half of
the cases where they were written, so every layer is reached.

The target (:func:`run`) is what ``lbl smooth`` does to open a bag (``read_day``) and
``lbl bag check``; a case fails when either lets anything but a project error out, when an
error message is not one short line, or when ``read_day`` accepts a bag that ``check`` refuses
for another reason than a message that does not decode on a topic ``read_day`` does not read.
"""

from __future__ import annotations

import os
import random
import struct
import subprocess
import sys
import tempfile
import zlib
from collections.abc import Callable, Iterator
from functools import cache
from pathlib import Path
from typing import NamedTuple

from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as PlainWriter

from bench.fuzz import Case, verdict
from lbl_estimator.constants import DEFAULT_SIM_START_S
from lbl_estimator.errors import LblError
from lbl_nodes.bagfiles.read import DAY_TOPICS, read_day
from lbl_nodes.bagfiles.recover import check_bag
from lbl_nodes.bagfiles.scan import scan_mcap
from lbl_nodes.bagfiles.simulated import SimulatedDay, day_messages, write_simulated_day
from lbl_nodes.bagfiles.smooth import SMOOTHED_BAG, smooth_bag
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import BagWriter
from lbl_nodes.params import RecorderConfig

__all__ = [
    "FORMAT",
    "Record",
    "cases",
    "prepare",
    "recorded_split",
    "records",
    "run",
    "seed_bags",
]

FORMAT = "mcap"

_MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")
_CHUNK, _MESSAGE_INDEX, _DATA_END, _FOOTER = 0x06, 0x07, 0x0F, 0x02
_NAMES = {
    0x01: "header",
    0x02: "footer",
    0x03: "schema",
    0x04: "channel",
    0x05: "message",
    0x06: "chunk",
    0x07: "message-index",
    0x08: "chunk-index",
    0x0B: "statistics",
    0x0C: "metadata",
    0x0D: "metadata-index",
    0x0E: "summary-offset",
    0x0F: "data-end",
}
_PINGS = 9  # in the recorded split: flushed every 8 s of pings 4 s apart, so several chunks
_LENGTHS = ("zero", "minus1", "plus1", "huge", "max", "file")


class Record(NamedTuple):
    """A record of a valid file: its offset, opcode, body length, and whether it lies inside an
    uncompressed chunk (offsets are file offsets either way)."""

    offset: int
    opcode: int
    length: int
    in_chunk: bool

    @property
    def end(self) -> int:
        return self.offset + _RECORD.size + self.length

    @property
    def name(self) -> str:
        return _NAMES.get(self.opcode, f"0x{self.opcode:02x}")


def records(data: bytes) -> list[Record]:
    """Every record of a valid MCAP file, and the records inside its uncompressed chunks."""
    found, offset = [], len(_MAGIC)
    while offset + _RECORD.size <= len(data):
        opcode, length = _RECORD.unpack_from(data, offset)
        record = Record(offset, opcode, length, in_chunk=False)
        found.append(record)
        if opcode == _CHUNK:
            found += _chunk_records(data, record)
        if opcode == _FOOTER:
            break
        offset = record.end
    return found


def _chunk_layout(data: bytes, chunk: Record) -> tuple[int, str, int]:
    """(offset of the CRC field, compression, offset of the records) of a chunk."""
    body = chunk.offset + _RECORD.size
    (name_length,) = struct.unpack_from("<I", data, body + 28)
    compression = data[body + 32 : body + 32 + name_length].decode()
    return body + 24, compression, body + 32 + name_length + 8


def _chunk_records(data: bytes, chunk: Record) -> list[Record]:
    _, compression, at = _chunk_layout(data, chunk)
    if compression:
        return []
    found = []
    while at < chunk.end:
        opcode, length = _RECORD.unpack_from(data, at)
        found.append(Record(at, opcode, length, in_chunk=True))
        at += _RECORD.size + length
    return found


def _chunk_of(layout: list[Record], record: Record) -> Record:
    return next(c for c in layout if c.opcode == _CHUNK and c.offset < record.offset < c.end)


def _fix_chunk_crc(data: bytearray, chunk: Record) -> None:
    """Recompute a chunk's CRC over its (uncompressed) records, when it has one."""
    crc_at, compression, records_at = _chunk_layout(bytes(data), chunk)
    if compression == "" and struct.unpack_from("<I", data, crc_at)[0]:
        struct.pack_into("<I", data, crc_at, zlib.crc32(data[records_at : chunk.end]))


def _reseal(data: bytearray) -> None:
    """Recompute the data-section and summary CRCs that are written (when the file still has
    its footer), so that a mutation is met by the deeper checks."""
    footer_at = len(data) - len(_MAGIC) - _RECORD.size - 20
    if footer_at < 0 or _RECORD.unpack_from(data, footer_at) != (_FOOTER, 20):
        return
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer_at + _RECORD.size)
    data_end_at = (summary_start or footer_at) - _RECORD.size - 4
    crc_at = data_end_at + _RECORD.size
    if (
        0 < data_end_at < footer_at
        and _RECORD.unpack_from(data, data_end_at) == (_DATA_END, 4)
        and struct.unpack_from("<I", data, crc_at)[0]
    ):
        struct.pack_into("<I", data, crc_at, zlib.crc32(data[:data_end_at]))
    if summary_crc and 0 < summary_start <= footer_at:
        covered = data[summary_start : footer_at + _RECORD.size + 16]
        struct.pack_into("<I", data, footer_at + _RECORD.size + 16, zlib.crc32(covered))


def _length_value(choice: str, length: int, size: int, rng: random.Random) -> int:
    return {
        "zero": 0,
        "minus1": max(0, length - 1),
        "plus1": length + 1,
        "huge": 2**63 + rng.randrange(2**20),
        "max": 2**64 - 1,
        "file": size,
    }[choice]


Mutation = Callable[[bytearray, list[Record], random.Random], str]


def _opcode(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    record = rng.choice(layout)
    new = rng.choice([0x00, 0x10, 0x7F, 0x80, 0xFF, *(o for o in _NAMES if o != record.opcode)])
    data[record.offset] = new
    return f"opcode:{record.name}->0x{new:02x}"


def _length(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    record = rng.choice(layout)
    choice = rng.choice(_LENGTHS)
    value = _length_value(choice, record.length, len(data), rng)
    struct.pack_into("<Q", data, record.offset + 1, value)
    return f"length:{record.name}:{choice}"


def _truncate_boundary(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    record = rng.choice(layout)
    at = rng.choice((record.offset, record.end))
    del data[at:]
    return f"truncate@boundary:{record.name}"


def _truncate_inside(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    record = rng.choice(layout)
    del data[rng.randrange(record.offset, record.end) :]
    return f"truncate@inside:{record.name}"


def _flip_in(data: bytearray, start: int, end: int, rng: random.Random) -> int:
    at = rng.randrange(start, end)
    data[at] ^= 1 << rng.randrange(8) if rng.random() < 0.5 else rng.randrange(1, 256)
    return at


def _chunk_field(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    """One field of a chunk: its CRC, sizes, times, compression name or compressed bytes."""
    chunks = [r for r in layout if r.opcode == _CHUNK]
    if not chunks:
        return _opcode(data, layout, rng)
    chunk = rng.choice(chunks)
    body = chunk.offset + _RECORD.size
    crc_at, _, records_at = _chunk_layout(bytes(data), chunk)
    field = rng.choice(("crc-flip", "crc-zero", "size", "times", "compression", "records-length",
                        "data-flip", "data-flip-crc-fixed", "data-zero"))  # fmt: skip
    if field == "crc-flip":
        _flip_in(data, crc_at, crc_at + 4, rng)
    elif field == "crc-zero":
        struct.pack_into("<I", data, crc_at, 0)
    elif field == "size":
        size = struct.unpack_from("<Q", data, body + 16)[0]
        struct.pack_into("<Q", data, body + 16, rng.choice((0, size - 1, size + 1, 2**40)))
    elif field == "times":
        struct.pack_into("<Q", data, body + rng.choice((0, 8)), rng.randrange(2**64))
    elif field == "compression":  # another name of the same length, or another length
        name_length = records_at - 8 - (body + 32)
        if name_length:
            names = (b"lz4", b"zstd", b"\xff\xfe\xfd\xfc")
            current = bytes(data[body + 32 : records_at - 8])
            others = [n[:name_length].ljust(name_length, b"x") for n in names]
            data[body + 32 : records_at - 8] = rng.choice([n for n in others if n != current])
        else:
            struct.pack_into("<I", data, body + 28, rng.randrange(1, 9))
    elif field == "records-length":
        value = _length_value(rng.choice(_LENGTHS), chunk.end - records_at, len(data), rng)
        struct.pack_into("<Q", data, records_at - 8, value)
    elif field == "data-zero":
        start = rng.randrange(records_at, chunk.end)
        end = min(chunk.end, start + rng.choice((1, 8, 64, 512, 4096)))
        data[start:end] = bytes(end - start)
    else:
        _flip_in(data, records_at, chunk.end, rng)
        if field == "data-flip-crc-fixed":
            _fix_chunk_crc(data, chunk)
    return f"chunk:{field}"


def _inner(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    """One record inside an uncompressed chunk: a field, its framing, or zero fill; the chunk's
    CRC recomputed in half of the cases."""
    inner = [r for r in layout if r.in_chunk]
    if not inner:
        return _chunk_field(data, layout, rng)
    record = rng.choice(inner)
    body = record.offset + _RECORD.size
    what = rng.choice(("opcode", "length", "field-flip", "zero-whole", "zero-payload",
                       "zero-tail", "id"))  # fmt: skip
    if what == "opcode":
        data[record.offset] = rng.choice((0x00, 0x06, 0x07, 0xFF))
    elif what == "length":
        value = _length_value(rng.choice(_LENGTHS), record.length, len(data), rng)
        struct.pack_into("<Q", data, record.offset + 1, value)
    elif what == "field-flip":
        _flip_in(data, body, record.end, rng)
    elif what == "id":
        struct.pack_into("<H", data, body, rng.choice((0, 1, 2, 7, 0xFFFF)))
    else:
        start = {"zero-whole": record.offset, "zero-payload": body}.get(
            what, rng.randrange(body, record.end)
        )
        data[start : record.end] = bytes(record.end - start)
    crc_fixed = rng.random() < 0.5
    if crc_fixed:
        _fix_chunk_crc(data, _chunk_of(layout, record))
    return f"inner:{record.name}:{what}" + (":crc-fixed" if crc_fixed else "")


def _outside_chunks(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    """A byte of a record outside the chunks: a message index, metadata, DataEnd, a record of
    the summary section (schemas, channels, chunk indexes, statistics, offsets), the footer."""
    candidates = [r for r in layout if not r.in_chunk and r.opcode not in (_CHUNK, 0x01)]
    if not candidates:
        return _truncate_inside(data, layout, rng)
    record = rng.choice(candidates)
    _flip_in(data, record.offset + _RECORD.size, record.end, rng)
    return f"outside-chunks:{record.name}"


def _magic(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    del layout
    at = rng.choice((0, len(data) - len(_MAGIC)))
    _flip_in(data, at, at + len(_MAGIC), rng)
    return "magic:start" if at == 0 else "magic:end"


def _zero_tail(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    del layout
    start = rng.randrange(len(_MAGIC), len(data))
    data[start:] = bytes(len(data) - start)
    return "zero-tail"


def _bytes(data: bytearray, layout: list[Record], rng: random.Random) -> str:
    del layout
    operation = rng.choice(("flip", "insert", "delete"))
    at = rng.randrange(0, len(data))
    if operation == "flip":
        _flip_in(data, at, at + 1, rng)
    elif operation == "insert":
        data[at:at] = rng.randbytes(rng.randrange(1, 9))
    else:
        del data[at : at + rng.randrange(1, 9)]
    return f"bytes:{operation}"


_MUTATIONS: tuple[tuple[Mutation, int], ...] = (
    (_opcode, 2),
    (_length, 2),
    (_truncate_boundary, 2),
    (_truncate_inside, 1),
    (_chunk_field, 3),
    (_inner, 4),
    (_outside_chunks, 3),
    (_magic, 1),
    (_zero_tail, 1),
    (_bytes, 3),
)


def prepare() -> None:
    """Build the seed bags (a real recorder node in a fresh process: seconds, a minute under
    load) before the runner times any case."""
    seed_bags()


def cases(seed: int) -> Iterator[Case]:
    """Endless damaged copies of the seed bags (see the module docstring), reproducible."""
    rng = random.Random(seed)
    seeds = seed_bags()
    layouts = {name: records(data) for name, data in seeds.items()}
    names = sorted(seeds)
    mutations = [mutation for mutation, weight in _MUTATIONS for _ in range(weight)]
    while True:
        name = rng.choice(names)
        data = bytearray(seeds[name])
        what = rng.choice(mutations)(data, layouts[name], rng)
        if rng.random() < 0.5:
            _reseal(data)
            what += ":resealed"
        yield Case(f"{name}:{what}", bytes(data), ".mcap")


@cache
def _scratch() -> Path:
    return Path(tempfile.mkdtemp(prefix="fuzz-mcap-"))


def run(case: Case) -> object:
    """Open the case as ``lbl smooth`` does (``read_day``) and check it as ``lbl bag check``.

    The bytes go to a temporary ``.mcap`` file. Returns ``"accepted"`` when ``read_day`` reads
    the bag, and raises its error when it refuses it (a refusal the runner counts by reason);
    raises the error of ``check`` when that breaks the one-line rule, and AssertionError when
    ``read_day`` accepts what ``check`` refuses.
    """
    path = _scratch() / f"case{case.suffix or '.mcap'}"
    path.write_bytes(case.data)
    outcomes: dict[str, LblError | None] = {}
    for name, target in (("read", read_day), ("check", check_bag)):
        try:
            target(path)
            outcomes[name] = None
        except LblError as err:
            outcomes[name] = err
    for error in outcomes.values():
        if error is not None and verdict(error) is not None:
            raise error
    if outcomes["read"] is not None:
        raise outcomes["read"]
    if outcomes["check"] is not None:
        problems = scan_mcap(path).problems
        if not all(_undecodable_outside_the_day(problem.text) for problem in problems):
            raise AssertionError(f"read_day accepts what check refuses: {outcomes['check']}")
    return "accepted"


def _undecodable_outside_the_day(problem: str) -> bool:
    """Whether a problem is a message that does not decode on a topic ``read_day`` does not
    read (only ``check`` decodes every message)."""
    topic = problem.removeprefix("corrupt message on ").partition(":")[0]
    return problem.startswith("corrupt message on ") and topic not in DAY_TOPICS


# -- the seed bags ---------------------------------------------------------------------------------
def recorded_split(folder: Path) -> tuple[bytes, bytes]:
    """A split the real recorder node writes (closed), and the same split as a SIGKILL leaves
    it (copied before the close): ranges and attitude, the estimator configuration, flushed
    every 8 s of pings 4 s apart. Runs rclpy in this process (call it in a fresh one)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    import rclpy  # noqa: PLC0415 (ROS only where the recorder runs)
    from builtin_interfaces.msg import Time  # noqa: PLC0415
    from lbl_msgs.msg import GliderAttitude, RangeMeasurement  # noqa: PLC0415
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415
    from std_msgs.msg import Header  # noqa: PLC0415

    from lbl_nodes.nodes.recorder import RecorderNode  # noqa: PLC0415

    estimator = folder / "estimator.yaml"
    estimator.write_text("tat_s: 0.021\nsound_speed:\n  constant_mps: 1478.5\n", encoding="utf-8")
    topics = ("/lbl/ranges lbl_msgs/msg/RangeMeasurement",
              "/lbl/glider/attitude lbl_msgs/msg/GliderAttitude")  # fmt: skip
    config = RecorderConfig(
        out_dir=str(folder / "record"),
        split_minutes=60.0,
        topics=topics,
        flush_seconds=8.0,
        drain_quiet_s=0.05,
        configs=(f"estimator {estimator}",),
    )
    rclpy.init()
    try:
        recorder = RecorderNode(config)
        node = rclpy.create_node("fuzz_seed_publisher")
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        ranges = node.create_publisher(RangeMeasurement, "/lbl/ranges", qos)
        attitude = node.create_publisher(GliderAttitude, "/lbl/glider/attitude", qos)
        executor = SingleThreadedExecutor()
        executor.add_node(recorder)
        executor.add_node(node)
        while ranges.get_subscription_count() == 0 or attitude.get_subscription_count() == 0:
            executor.spin_once(timeout_sec=0.05)
        split = folder / "record" / "split_0000" / "split_0000.mcap"
        killed = b""
        for k in range(_PINGS):
            stamp = Time(sec=int(DEFAULT_SIM_START_S) + 4 * k, nanosec=1000 * k)
            ranges.publish(
                RangeMeasurement(header=Header(stamp=stamp, frame_id="map"), node_id=1 + k % 3,
                                 ping_sequence=k, rtt_s=1.2 + 0.01 * k, valid=True,
                                 north_m=100.0 * k, east_m=-50.0, raw_line=f"RTT {k}")
            )  # fmt: skip
            attitude.publish(
                GliderAttitude(header=Header(stamp=stamp, frame_id="base_link"),
                               depth_m=30.0 + k, heading_rad=0.1 * k)
            )  # fmt: skip
            while sum(recorder.counts.values()) < 2 * (k + 1):
                executor.spin_once(timeout_sec=0.05)
            if k == _PINGS - 2:
                killed = split.read_bytes()
        recorder.close(executor)
        executor.shutdown()
        node.destroy_node()
        recorder.destroy_node()
    finally:
        rclpy.try_shutdown()
    return split.read_bytes(), killed


def _recorded_in_fresh_process() -> tuple[bytes, bytes]:
    """:func:`recorded_split` in a new Python process (rclpy there, not in the caller's)."""
    with tempfile.TemporaryDirectory() as folder:
        script = (
            "import sys; from pathlib import Path; from bench.fuzz.mcap import recorded_split; "
            "folder = Path(sys.argv[1]); closed, killed = recorded_split(folder); "
            "(folder / 'closed.mcap').write_bytes(closed); "
            "(folder / 'killed.mcap').write_bytes(killed)"
        )
        root = str(Path(__file__).resolve().parents[2])
        environment = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))),
        }
        subprocess.run(
            [sys.executable, "-c", script, folder],
            check=True,
            env=environment,
            timeout=120,
            stdout=subprocess.DEVNULL,
        )
        return (Path(folder) / "closed.mcap").read_bytes(), (
            Path(folder) / "killed.mcap"
        ).read_bytes()


@cache
def seed_bags() -> dict[str, bytes]:
    """Name -> bytes of every seed bag (see the module docstring), built once."""
    recorded, killed = _recorded_in_fresh_process()
    seeds = {"recorder": recorded, "recorder-killed": killed}
    day = SimulatedDay(duration_s=120.0, seed=5, shallow_loss_probability=0.0)  # fixes at once
    messages = day_messages(day)
    store = lbl_typestore()
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        write_simulated_day(root / "day", day)
        seeds["simulated"] = next((root / "day").glob("*.mcap")).read_bytes()
        smooth_bag(root / "day", root / "smoothed")
        seeds["smoothed"] = next((root / "smoothed" / SMOOTHED_BAG).glob("*.mcap")).read_bytes()
        for name, writer_class in (("zstd", BagWriter), ("no-crc", PlainWriter)):
            writer = writer_class(root / name, version=9, storage_plugin=StoragePlugin.MCAP)
            if name == "zstd":
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            with writer:
                connections = {
                    topic: writer.add_connection(topic, TOPIC_TYPES[topic], typestore=store)
                    for topic in sorted({topic for topic, _, _ in messages})
                }
                for topic, log_ns, data in messages[:60]:
                    writer.write(connections[topic], log_ns, data)
            seeds[name] = next((root / name).glob("*.mcap")).read_bytes()
        with (root / "lz4.mcap").open("wb") as stream:
            other = Writer(stream, compression=CompressionType.LZ4, chunk_size=4096)
            other.start(profile="ros2", library="mcap")
            channels = {}
            for topic in sorted({topic for topic, _, _ in messages}):
                msgdef = store.generate_msgdef(TOPIC_TYPES[topic], ros_version=2)[0]
                schema = other.register_schema(TOPIC_TYPES[topic], "ros2msg", msgdef.encode())
                channels[topic] = other.register_channel(topic, "cdr", schema)
            for topic, log_ns, data in messages[:60]:
                other.add_message(channels[topic], log_ns, data, log_ns)
            other.finish()
        seeds["lz4"] = (root / "lz4.mcap").read_bytes()
    return seeds
