"""``lbl bag recover`` and ``lbl bag check``: salvage and diagnose damaged MCAP bags.

    lbl bag recover BAG --out OUT [--force]
    lbl bag check BAG

A SIGKILLed recorder leaves an MCAP file without summary, footer or ``metadata.yaml``;
rosbags cannot open it, but its records are intact up to the cut. :func:`scan_mcap` walks
the file record by record with strict framing (every record and every record inside a chunk
must lie wholly within the data read; mcap's own ``StreamReader`` would hand back the last
message of a cut chunk shortened), parses the records with mcap's record classes,
decompresses chunks (none, zstd, lz4; a cut chunk is decompressed as far as it goes:
zstd in whole blocks of 128 KiB), checks
chunk CRCs when written, and decodes every message's CDR with the file's own schemas. It stops
cleanly at the first record that is cut or corrupt and says why and where (byte offset).

``recover`` writes every message read before that point, from every part of BAG (a rosbag2
folder, a folder of splits or an .mcap file) in order, into the bag OUT with the original
definitions and QoS (the output rule of :mod:`lbl_estimator.outputs`: OUT never is, holds or
lies in BAG; ``--force`` replaces only an earlier ``lbl bag recover`` output). ``check`` raises
:class:`~lbl_nodes.bagfiles.BagError` naming what is wrong: not an MCAP file (foreign: SQLite,
ROS 1, other), a non-ROS 2 MCAP, truncated, corrupt, ``metadata.yaml`` missing or not matching
the file, or a graph topic with the wrong type.

Limits: rosbags writes chunk CRCs as 0 (not computed), so damage that only alters the bytes of
a message's numbers, leaving the record framing and the CDR decodable, cannot be detected.
"""

from __future__ import annotations

import argparse
import struct
import sys
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, NamedTuple

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Message, Schema
from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as new_typestore

from lbl_estimator.errors import LblError, one_line
from lbl_estimator.outputs import check_output_folder
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import bag_parts
from lbl_nodes.bagfiles.typestore import type_problem
from lbl_nodes.bagfiles.write import TopicSpec, write_bag_output

__all__ = [
    "BagCheck",
    "ChannelInfo",
    "McapScan",
    "RecoverReport",
    "check_bag",
    "main",
    "mcap_files",
    "recover_bag",
    "scan_mcap",
]

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_IN_CHUNK = frozenset((Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE))
_OPCODES = frozenset(Opcode)
_FOREIGN_STARTS = {
    b"SQLite format 3\x00": "an SQLite database (a rosbag2 sqlite3 .db3?), not MCAP",
    b"#ROSBAG": "a ROS 1 bag, not a ROS 2 MCAP bag",
}
_DECODE_ERRORS = (SerdeError, struct.error, ValueError, IndexError, KeyError, UnicodeDecodeError)
_RECOVER = "run 'lbl bag recover' to salvage the messages"
#: The command as the marker of its output folder names it.
_RECOVER_COMMAND = "lbl bag recover"


class ChannelInfo(NamedTuple):
    """A channel of an MCAP file: topic, type, definition text, RIHS01 hash, QoS profiles."""

    topic: str
    msgtype: str
    msgdef: str
    digest: str
    qos: tuple[Qos, ...]


@dataclass(frozen=True)
class McapScan:
    """What :func:`scan_mcap` read from one file.

    Attributes:
        path: The file.
        channels: Channel id -> channel.
        messages: (channel id, log time ns, CDR bytes) in file order, all decodable.
        complete: The footer and the closing magic were read (the file is whole).
        problem: Why reading stopped before the end (cut or corrupt), or None.
        stop_offset: Byte offset of the record where reading stopped (file size if complete).
    """

    path: Path
    channels: dict[int, ChannelInfo]
    messages: tuple[tuple[int, int, bytes], ...]
    complete: bool
    problem: str | None
    stop_offset: int


@dataclass
class _ScanState:
    """What the scan of one file has read so far (internal accumulator)."""

    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    store: Any = field(default_factory=lambda: new_typestore(Stores.EMPTY))
    complete: bool = False


class _StopError(Exception):
    """Reading ends at ``offset`` for ``reason`` (internal to the scan)."""

    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(reason)
        self.offset = offset
        self.reason = reason


def _read(parse: Callable[[ReadDataStream], Any], body: bytes, offset: int, what: str) -> Any:
    """Parse one record body with an mcap reader; every byte must belong to the record."""
    stream = ReadDataStream(BytesIO(body))
    try:
        record = parse(stream)
    except (McapError, struct.error, UnicodeDecodeError, ValueError) as err:
        raise _StopError(offset, f"corrupt {what} record ({err or type(err).__name__})") from err
    if stream.count != len(body):
        raise _StopError(offset, f"corrupt {what} record (its fields do not fill its length)")
    return record


def _add_schema(scan: _ScanState, schema: Schema, offset: int) -> None:
    if schema.encoding not in ("ros2msg", "ros2idl"):
        raise BagError(f"{scan.path}: schema encoding {schema.encoding!r}: not a ROS 2 bag")
    try:
        text = schema.data.decode("utf-8")
        if schema.encoding == "ros2msg":
            types = get_types_from_msg(text, schema.name)
        else:
            types = get_types_from_idl(text)
        scan.store.register(types)
    except (UnicodeDecodeError, TypesysError) as err:
        raise _StopError(offset, f"corrupt schema {schema.name!r} ({err})") from err
    scan.schemas[schema.id] = schema


def _add_channel(scan: _ScanState, channel: Channel, offset: int) -> None:
    if channel.message_encoding != "cdr":
        raise BagError(
            f"{scan.path}: {channel.topic} is encoded as {channel.message_encoding!r}, "
            "not CDR: not a ROS 2 bag"
        )
    schema = scan.schemas.get(channel.schema_id)
    if schema is None:
        raise _StopError(
            offset, f"corrupt channel {channel.topic!r}: unknown schema {channel.schema_id}"
        )
    try:
        qos = tuple(parse_qos(channel.metadata.get("offered_qos_profiles", "[]")))
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise _StopError(offset, f"corrupt QoS of channel {channel.topic!r} ({err})") from err
    scan.channels[channel.id] = ChannelInfo(
        channel.topic,
        schema.name,
        schema.data.decode("utf-8"),
        scan.store.hash_rihs01(schema.name),
        qos,
    )


def _add_message(scan: _ScanState, message: Message, offset: int) -> None:
    channel = scan.channels.get(message.channel_id)
    if channel is None:
        raise _StopError(offset, f"corrupt message: unknown channel {message.channel_id}")
    try:
        scan.store.deserialize_cdr(message.data, channel.msgtype)
    except _DECODE_ERRORS as err:
        raise _StopError(
            offset, f"corrupt message on {channel.topic}: not a valid {channel.msgtype} ({err})"
        ) from err
    scan.messages.append((message.channel_id, message.log_time, message.data))


def _handle(scan: _ScanState, opcode: int, body: bytes, offset: int) -> None:
    """Take in one complete record of the data section (chunks: their records)."""
    if opcode == Opcode.HEADER:
        header = _read(Header.read, body, offset, "header")
        if header.profile != "ros2":
            raise BagError(f"{scan.path}: MCAP profile {header.profile!r}: not a ROS 2 bag")
    elif opcode == Opcode.SCHEMA:
        _add_schema(scan, _read(Schema.read, body, offset, "schema"), offset)
    elif opcode == Opcode.CHANNEL:
        _add_channel(scan, _read(Channel.read, body, offset, "channel"), offset)
    elif opcode == Opcode.MESSAGE:
        message = _read(lambda s: Message.read(s, len(body)), body, offset, "message")
        _add_message(scan, message, offset)
    elif opcode == Opcode.CHUNK:
        _read_chunk(scan, body, offset)


def _chunk_records(scan: _ScanState, records: bytes, offset: int, cut: bool) -> None:
    """The records inside a chunk (``cut``: the chunk is truncated, stop at its last whole one)."""
    position = 0
    while position < len(records):
        if position + _RECORD_HEADER.size > len(records):
            if cut:
                return
            raise _StopError(offset, "corrupt chunk: a record header is cut at the chunk's end")
        opcode, length = _RECORD_HEADER.unpack_from(records, position)
        if opcode not in _IN_CHUNK:
            raise _StopError(offset, f"corrupt chunk: record opcode 0x{opcode:02x} inside a chunk")
        start = position + _RECORD_HEADER.size
        if start + length > len(records):
            if cut:
                return
            raise _StopError(offset, "corrupt chunk: a record runs past the chunk's end")
        _handle(scan, opcode, records[start : start + length], offset)
        position = start + length


def _decompress(compression: str, data: bytes, size: int, cut: bool, offset: int) -> bytes:
    try:
        if compression == "":
            return data
        if compression == "zstd":
            if cut:
                return zstandard.ZstdDecompressor().decompressobj().decompress(data)
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except (zstandard.ZstdError, RuntimeError) as err:
        raise _StopError(
            offset, f"corrupt chunk: {compression} data do not decompress ({err})"
        ) from err
    raise _StopError(offset, f"chunk compression {compression!r} is not supported")


def _read_chunk(scan: _ScanState, body: bytes, offset: int, cut: bool = False) -> None:
    """A chunk record's body (``cut``: only its first bytes are in the file)."""
    fixed = _CHUNK_FIXED.size
    if len(body) < fixed + 4:
        return  # cut before the chunk's records begin: nothing to salvage
    _, _, size, crc = _CHUNK_FIXED.unpack_from(body, 0)
    (name_length,) = struct.unpack_from("<I", body, fixed)
    records_at = fixed + 4 + name_length + 8
    if records_at > len(body):
        if cut:
            return
        raise _StopError(offset, "corrupt chunk header")
    try:
        compression = body[fixed + 4 : fixed + 4 + name_length].decode("ascii")
    except UnicodeDecodeError as err:
        raise _StopError(offset, "corrupt chunk header (compression name)") from err
    (records_length,) = struct.unpack_from("<Q", body, records_at - 8)
    if not cut and records_at + records_length != len(body):
        raise _StopError(offset, "corrupt chunk: its records do not fill its length")
    records = _decompress(compression, body[records_at:], size, cut, offset)
    if not cut and crc != 0 and zlib.crc32(records) != crc:
        raise _StopError(offset, "corrupt chunk: CRC mismatch")
    _chunk_records(scan, records, offset, cut)


def _foreign(data: bytes) -> str:
    for start, what in _FOREIGN_STARTS.items():
        if data.startswith(start):
            return what
    return f"not an MCAP file (it starts with {data[:8]!r})"


def _scan_records(scan: _ScanState, data: bytes) -> None:
    offset = len(MAGIC)
    while True:
        if offset == len(data):
            raise _StopError(offset, "truncated: the file ends without a footer (recorder killed?)")
        if offset + _RECORD_HEADER.size > len(data):
            raise _StopError(offset, "truncated inside a record header")
        opcode, length = _RECORD_HEADER.unpack_from(data, offset)
        if opcode not in _OPCODES:
            raise _StopError(offset, f"corrupt: unknown record opcode 0x{opcode:02x}")
        body_at = offset + _RECORD_HEADER.size
        if body_at + length > len(data):
            if opcode == Opcode.CHUNK:
                _read_chunk(scan, data[body_at:], offset, cut=True)
            raise _StopError(
                offset,
                f"truncated: a {Opcode(opcode).name.lower()} record of {length} bytes is cut "
                f"after {len(data) - body_at}",
            )
        end = body_at + length
        if opcode == Opcode.FOOTER:
            if data[end:] != MAGIC:
                raise _StopError(end, "corrupt or truncated after the footer (no closing magic)")
            scan.complete = True
            return
        _handle(scan, opcode, data[body_at:end], offset)
        offset = end


def scan_mcap(path: str | Path) -> McapScan:
    """Read every whole, decodable record of one MCAP file (see the module docstring).

    Raises:
        BagError: The file cannot be read, is not MCAP, or is an MCAP of something else than
            ROS 2 CDR messages. A cut or corrupt file is not an error: see ``problem``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise BagError(f"{path}: cannot read ({err.strerror})") from err
    if not data.startswith(MAGIC):
        raise BagError(f"{path}: {_foreign(data)}")
    state = _ScanState(path)
    problem, stop_offset = None, len(data)
    try:
        _scan_records(state, data)
    except _StopError as stop:
        problem, stop_offset = stop.reason, stop.offset
    return McapScan(
        path, state.channels, tuple(state.messages), state.complete, problem, stop_offset
    )


def mcap_files(part: Path) -> list[Path]:
    """The .mcap files of one bag part (a rosbag2 folder, or the file itself)."""
    files = sorted(part.glob("*.mcap")) if part.is_dir() else [part]
    if not files:
        raise BagError(f"{part}: no .mcap file in the folder")
    return files


class RecoverReport(NamedTuple):
    """Per input file: (path, messages salvaged, why reading stopped or None); counts per topic."""

    files: tuple[tuple[Path, int, str | None], ...]
    counts: dict[str, int]


def _topics(scans: list[McapScan]) -> dict[str, TopicSpec]:
    topics: dict[str, TopicSpec] = {}
    for scan in scans:
        for channel in scan.channels.values():
            spec = TopicSpec(channel.msgtype, channel.msgdef, channel.digest, channel.qos)
            seen = topics.setdefault(channel.topic, spec)
            if (seen.msgtype, seen.digest) != (spec.msgtype, spec.digest):
                raise BagError(
                    f"{scan.path}: {channel.topic} is {spec.msgtype} ({spec.digest}) but "
                    f"{seen.msgtype} ({seen.digest}) in an earlier part"
                )
    return topics


def recover_bag(bag: str | Path, out: str | Path, force: bool = False) -> RecoverReport:
    """Salvage every readable message of ``bag`` into the bag ``out``.

    Raises:
        BagError: No bag or not MCAP, nothing readable, parts that disagree on types.
        OutputPathError: ``out`` may not be written (checked before ``bag`` is read).
    """
    check_output_folder(out, (bag,), command=_RECOVER_COMMAND, force=force)
    scans = [scan_mcap(file) for part in bag_parts(bag) for file in mcap_files(part)]
    if not any(scan.messages for scan in scans):
        problems = "; ".join(f"{s.path}: {s.problem}" for s in scans if s.problem)
        raise BagError(f"{bag}: no readable message ({problems or 'the bag is empty'})")
    topics = _topics(scans)
    messages = (
        (scan.channels[channel_id].topic, log_ns, data)
        for scan in scans
        for channel_id, log_ns, data in scan.messages
    )
    counts = write_bag_output(out, (bag,), topics, messages, command=_RECOVER_COMMAND, force=force)
    files = tuple((scan.path, len(scan.messages), scan.problem) for scan in scans)
    return RecoverReport(files, counts)


class BagCheck(NamedTuple):
    """A sound bag: its MCAP files, messages per topic, first and last log time (ns)."""

    files: tuple[Path, ...]
    counts: dict[str, int]
    start_ns: int
    end_ns: int


def _check_metadata(part: Path, scans: list[McapScan]) -> None:
    if not (part / "metadata.yaml").is_file():
        raise BagError(
            f"{part}: metadata.yaml is missing (the recorder did not close the bag); the MCAP "
            f"data are whole: {_RECOVER}"
        )
    try:
        with Reader(part) as reader:
            listed = reader.message_count
    except (ReaderError, OSError, ValueError, KeyError) as err:
        raise BagError(f"{part}: metadata.yaml or the MCAP summary is unreadable ({err})") from err
    found = sum(len(scan.messages) for scan in scans)
    if listed != found:
        raise BagError(f"{part}: metadata.yaml lists {listed} messages, the files hold {found}")


def check_bag(path: str | Path) -> BagCheck:
    """Check a bag thoroughly (every record, every message decoded); returns its figures.

    Raises:
        BagError: naming the file and what is wrong (see the module docstring).
    """
    files, counts, times = [], Counter[str](), []
    for part in bag_parts(path):
        scans = [scan_mcap(file) for file in mcap_files(part)]
        for scan in scans:
            if scan.problem is not None:
                raise BagError(
                    f"{scan.path}: {scan.problem} (byte {scan.stop_offset}); "
                    f"{len(scan.messages)} messages are readable before it: {_RECOVER}"
                )
            for channel in scan.channels.values():
                problem = type_problem(channel.topic, channel.msgtype, channel.digest)
                if problem is not None:
                    raise BagError(f"{scan.path}: {problem}")
            counts.update(scan.channels[cid].topic for cid, _, _ in scan.messages)
            times += [log_ns for _, log_ns, _ in scan.messages]
            files.append(scan.path)
        if part.is_dir():
            _check_metadata(part, scans)
    if not times:
        raise BagError(f"{path}: the bag holds no messages")
    return BagCheck(tuple(files), dict(counts), min(times), max(times))


def main(argv: list[str] | None = None) -> int:
    """``lbl bag recover|check``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="lbl bag", description="Check or salvage bags.")
    commands = parser.add_subparsers(dest="command", required=True)
    recover = commands.add_parser("recover", help="salvage a truncated or corrupt MCAP bag")
    recover.add_argument("bag", metavar="BAG", help="rosbag2 folder, folder of splits, .mcap")
    recover.add_argument("--out", metavar="OUT", required=True, help="new bag folder")
    recover.add_argument(
        "--force", action="store_true", help="replace an earlier lbl bag recover OUT"
    )
    check = commands.add_parser("check", help="say what is wrong with a bag, if anything")
    check.add_argument("bag", metavar="BAG", help="rosbag2 folder, folder of splits, .mcap")
    args = parser.parse_args(argv)
    try:
        if args.command == "recover":
            report = recover_bag(args.bag, args.out, args.force)
            for file, count, problem in report.files:
                print(f"{file}: {count} messages" + (f" (stopped: {problem})" if problem else ""))
            print(f"wrote {args.out}: {sum(report.counts.values())} messages salvaged")
        else:
            result = check_bag(args.bag)
            span_s = (result.end_ns - result.start_ns) * 1e-9
            print(f"{args.bag}: OK, {sum(result.counts.values())} messages over {span_s:.0f} s")
    except LblError as err:
        print(f"lbl bag {args.command}: {one_line(str(err))}", file=sys.stderr)
        return 2
    return 0
