"""The project's MCAP reader: every record of a file read with strict framing and verified.

Room: ``bagfiles`` (ROS-free). :mod:`.read` opens bags with it, :mod:`.recover` checks and
salvages them with it; nothing else in the project reads MCAP files.

:func:`scan_mcap` walks the data section record by record. Every record must lie wholly in the
file and its fields must fill its length exactly. A chunk must name a known compression,
decompress to its stated size (at most :data:`MAX_CHUNK_BYTES`) and match its CRC when one was
written; the records inside it (schemas, channels and messages only) are framed the same way,
their log times span exactly the chunk's stated span, and the message index records after it
list exactly its messages. The data-section CRC (DataEnd) and the summary CRC (footer) are
checked when written. The summary section must agree with the data section: the same schemas
and channels, one chunk index per chunk, the statistics, the metadata index and the summary
offsets.

A schema must parse (``ros2msg``/``ros2idl``); one named like a type the project knows
(:func:`~lbl_nodes.bagfiles.typestore.lbl_typestore`) must have that type's definition (same
RIHS01 hash), and a graph topic must carry its type
(:func:`~lbl_nodes.bagfiles.typestore.type_problem`). With ``verify_cdr`` every message is
deserialized with its schema and may hold no NUL inside a string (zero-filled bytes decode
otherwise).

Nothing damaged is passed on. A message is returned when its bytes are vouched for: by its
chunk's CRC where one was written, else by the framing and (``verify_cdr``) the decoding. A
chunk whose CRC does not match loses all its records (which of them holds the damage cannot be
told). A cut chunk (the file ends inside it) gives its whole records: truncation alters no
byte. When the file ends in zero bytes (blocks allocated but never written), a message whose
bytes run into those zeros is left out. After a damaged record the walk resumes at the next
whole chunk that verifies, so one bad spot does not lose the rest of the file; schemas and
channels that the damaged data section lacks are taken from the summary section. When two
copies of a schema or channel record differ (one is damaged), the one a CRC vouches for is
used, else the one that agrees with the project's types (a known type's definition, a graph
topic's type), else neither: its messages are left out.
Everything found is a :class:`Problem` (byte offset and text); what the format did not let this
reader verify is listed apart (:attr:`McapScan.unverified`).

Limits: in a chunk without a CRC (rosbags 0.11 writes none; the project's writer does, see
:mod:`.write`), damage that leaves the framing intact and the message decodable (a flipped bit
of a number) cannot be seen. A file without chunks is read, but damage in it ends the walk
(resuming looks for chunks).
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from operator import attrgetter
from pathlib import Path
from typing import Any, NamedTuple

import lz4.frame
import zstandard
from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as new_typestore
from rosbags.typesys.base import Nodetype

from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, known_hash, lbl_typestore, type_problem

__all__ = [
    "DECODE_ERRORS",
    "MAGIC",
    "MAX_CHUNK_BYTES",
    "ChannelInfo",
    "McapScan",
    "Problem",
    "foreign_file",
    "holds_nul",
    "scan_bytes",
    "scan_mcap",
]

MAGIC = b"\x89MCAP0\r\n"
#: Largest chunk this reader decompresses (rosbags closes a chunk at 1 MiB), bytes.
MAX_CHUNK_BYTES = 64 * 2**20
#: Longest QoS text (YAML) of a channel this reader parses, characters.
_MAX_QOS_CHARS = 16384

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _CHUNK_INDEX, _ATTACHMENT, _ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
_STATISTICS, _METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
_NAMES = {
    _HEADER: "header",
    _FOOTER: "footer",
    _SCHEMA: "schema",
    _CHANNEL: "channel",
    _MESSAGE: "message",
    _CHUNK: "chunk",
    _MESSAGE_INDEX: "message index",
    _CHUNK_INDEX: "chunk index",
    _ATTACHMENT: "attachment",
    _ATTACHMENT_INDEX: "attachment index",
    _STATISTICS: "statistics",
    _METADATA: "metadata",
    _METADATA_INDEX: "metadata index",
    _SUMMARY_OFFSET: "summary offset",
    _DATA_END: "data end",
}
_IN_CHUNK = frozenset((_SCHEMA, _CHANNEL, _MESSAGE))
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_FIXED = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_FOOTER_SIZE = _RECORD.size + 20
_NUMBERS = {fmt: struct.Struct("<" + fmt) for fmt in "BHIQ"}
_COMPRESSIONS = ("", "zstd", "lz4")
_FOREIGN_STARTS = {
    b"SQLite format 3\x00": "an SQLite database (a rosbag2 sqlite3 .db3?), not MCAP",
    b"#ROSBAG": "a ROS 1 bag, not a ROS 2 MCAP bag",
}
#: What rosbags' CDR deserializer raises on bytes that are not the message.
DECODE_ERRORS = (SerdeError, struct.error, ValueError, IndexError, KeyError, UnicodeDecodeError)
_TYPE_ERRORS = (TypesysError, UnicodeDecodeError, ValueError, KeyError, IndexError, RecursionError)


class Problem(NamedTuple):
    """Something wrong in a file: the byte offset of the record, and what."""

    offset: int
    text: str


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
        channels: Channel id -> channel, for the channels whose definitions are trusted.
        messages: (channel id, log time ns, CDR bytes) in file order: those passed on.
        problems: Everything found wrong, in the order found (empty: the file is sound).
        complete: The file runs from its header to its footer and closing magic (closed).
        unverified: What the format did not let this reader verify in this file.
        left_out: Message records found but not passed on (damaged or not vouched for).
    """

    path: Path
    channels: dict[int, ChannelInfo]
    messages: tuple[tuple[int, int, bytes], ...]
    problems: tuple[Problem, ...]
    complete: bool
    unverified: tuple[str, ...]
    left_out: int

    @cached_property
    def counts(self) -> Counter[str]:
        """Messages passed on, per topic."""
        return Counter(self.channels[channel_id].topic for channel_id, _, _ in self.messages)

    def first_problem(self) -> str:
        """The first problem, its byte offset, and how many more there are."""
        offset, text = self.problems[0]
        more = len(self.problems) - 1
        return f"{text} at byte {offset}" + (f" (+{more} more)" if more else "")


class _CorruptError(Exception):
    """A record cannot be read (internal to the scan): the record's offset and why."""

    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(reason)
        self.offset = offset
        self.reason = reason


class _Fields:
    """The little-endian fields of one record body, ``data[start:end]``; reads stay inside."""

    def __init__(self, data: bytes, start: int, end: int, offset: int, what: str) -> None:
        self.data, self.position, self.end = data, start, end
        self.offset, self.what = offset, what

    def corrupt(self, reason: str) -> _CorruptError:
        return _CorruptError(self.offset, f"corrupt {self.what} record ({reason})")

    def take(self, size: int) -> bytes:
        if size > self.end - self.position:
            raise self.corrupt("a field runs past the record's end")
        start, self.position = self.position, self.position + size
        return self.data[start : self.position]

    def number(self, fmt: str) -> int:
        unpacker = _NUMBERS[fmt]
        (value,) = unpacker.unpack(self.take(unpacker.size))
        return int(value)

    def text(self) -> str:
        try:
            return self.take(self.number("I")).decode("utf-8")
        except UnicodeDecodeError as err:
            raise self.corrupt("a string is not UTF-8") from err

    def string_map(self) -> tuple[tuple[str, str], ...]:
        raw = self.take(self.number("I"))
        entries = _Fields(raw, 0, len(raw), self.offset, self.what)
        items = []
        while entries.position < entries.end:
            items.append((entries.text(), entries.text()))
        return tuple(items)

    def array(self, fmt: str) -> list[tuple[int, ...]]:
        """An array of fixed-size entries: its byte length (u32), then the entries."""
        unpacker = struct.Struct("<" + fmt)
        raw = self.take(self.number("I"))
        if len(raw) % unpacker.size:
            raise self.corrupt("an array's length is not a whole number of entries")
        return list(unpacker.iter_unpack(raw))

    def finish(self) -> None:
        if self.position != self.end:
            raise self.corrupt("its fields do not fill its length")


class _SchemaRecord(NamedTuple):
    name: str
    encoding: str
    text: str


class _ChannelRecord(NamedTuple):
    schema_id: int
    topic: str
    encoding: str
    metadata: tuple[tuple[str, str], ...]


class _Definition(NamedTuple):
    """A schema or channel record where it was found; ``vouched``: a CRC covers its bytes."""

    record: _SchemaRecord | _ChannelRecord
    offset: int
    vouched: bool


class _MessageRecord(NamedTuple):
    """A message record: ``offset`` of the record (of its chunk when inside one), ``end`` the
    file offset just past its bytes when they lie in the file as they are (else None)."""

    channel_id: int
    log_ns: int
    data: bytes
    offset: int
    end: int | None
    vouched: bool


@dataclass
class _Summary:
    """The summary section's records, in the shapes the data section is compared in."""

    schemas: dict[int, _SchemaRecord] = field(default_factory=dict)
    channels: dict[int, _ChannelRecord] = field(default_factory=dict)
    chunk_indexes: list[list[Any]] = field(default_factory=list)
    statistics: tuple[Any, ...] | None = None
    metadata_indexes: list[tuple[int, int, str]] = field(default_factory=list)
    attachment_indexes: int = 0
    groups: dict[int, tuple[int, int]] = field(default_factory=dict)  # opcode -> (start, length)
    offsets: list[tuple[int, int, int]] = field(default_factory=list)


def foreign_file(data: bytes) -> str:
    """What a file that does not start with the MCAP magic seems to be."""
    for start, what in _FOREIGN_STARTS.items():
        if data.startswith(start):
            return what
    return f"not an MCAP file (it starts with {data[:8]!r})"


def _zero_tail(data: bytes, position: int) -> int | None:
    """Start of the zero bytes that end ``data`` when everything from ``position`` is zero."""
    if data.count(0, position) != len(data) - position:
        return None
    return len(data[:position].rstrip(b"\x00"))


@lru_cache(maxsize=256)
def _known_definition(name: str) -> str | None:
    """The definition text the project's writers record for type ``name``; None: unknown."""
    store = lbl_typestore()
    if name not in store.fielddefs:
        return None
    return store.generate_msgdef(name, ros_version=2)[0]


@lru_cache(maxsize=256)
def _qos(text: str) -> tuple[Qos, ...]:
    """The QoS profiles of a channel's ``offered_qos_profiles`` (YAML); ValueError and kin."""
    if len(text) > _MAX_QOS_CHARS:
        raise ValueError("longer than this reader takes")
    return tuple(parse_qos(text))


@lru_cache(maxsize=1024)
def _parse_schema(name: str, encoding: str, text: str) -> tuple[dict[str, Any], str]:
    """The types a schema defines and its RIHS01 hash (TypesysError and kin when it is bad)."""
    types = get_types_from_msg(text, name) if encoding == "ros2msg" else get_types_from_idl(text)
    store = new_typestore(Stores.EMPTY)
    store.register(types)
    return types, store.hash_rihs01(name)


def _inflate(compression: str, stored: bytes, cut: bool) -> bytes:
    """A chunk's records decompressed (at most MAX_CHUNK_BYTES + 1 bytes); ``cut``: the data
    end early, return what decompresses. Raises ValueError when they do not decompress."""
    if compression == "":
        return stored
    limit = MAX_CHUNK_BYTES + 1
    if compression == "lz4":
        try:
            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(stored, max_length=limit))
        except RuntimeError as err:
            if cut:
                return b""
            raise ValueError(str(err)) from err
    reader = zstandard.ZstdDecompressor().stream_reader(stored)
    parts: list[bytes] = []
    total = 0
    while total < limit:
        try:
            part = reader.read(limit - total)
        except zstandard.ZstdError as err:
            if cut:
                break
            raise ValueError(str(err) if not parts else "data after the frame") from err
        if not part:
            break
        parts.append(part)
        total += len(part)
    return b"".join(parts)


def _inner_records(records: bytes, offset: int, cut: bool) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, end) of each record inside a chunk; ``cut``: stop at a cut one."""
    position = 0
    while position < len(records):
        if position + _RECORD.size > len(records):
            if cut:
                return
            raise _CorruptError(offset, "corrupt chunk: a record header is cut at its end")
        opcode, length = _RECORD.unpack_from(records, position)
        if opcode not in _IN_CHUNK:
            raise _CorruptError(offset, f"corrupt chunk: record opcode 0x{opcode:02x} inside it")
        start = position + _RECORD.size
        if start + length > len(records):
            if cut:
                return
            raise _CorruptError(offset, "corrupt chunk: a record runs past the chunk's end")
        position = start + length
        yield opcode, start, position


def _message_records(records: bytes) -> int:
    """How many message records a chunk's records hold, as far as their framing goes."""
    count = 0
    try:
        for opcode, _, _ in _inner_records(records, 0, cut=True):
            count += opcode == _MESSAGE
    except _CorruptError:
        pass  # the count so far: what the damaged chunk is known to have held
    return count


@lru_cache(maxsize=512)
def _strings(store: Any, msgtype: str) -> tuple[Callable[[Any], Any] | None, tuple[Any, ...]]:
    """Where ``msgtype`` holds strings: a getter of its strings outside arrays (through nested
    messages), and (getter, element type or None for strings) of each array or sequence of
    strings or of messages that hold strings."""
    single: list[str] = []
    many: list[tuple[Callable[[Any], Any], str | None]] = []

    def walk(prefix: str, typename: str) -> None:
        for name, (field_node, field_spec) in store.fielddefs[typename][1]:
            is_many = field_node in (Nodetype.ARRAY, Nodetype.SEQUENCE)
            node, spec = field_spec[0] if is_many else (field_node, field_spec)
            path = prefix + name
            if node == Nodetype.BASE and spec[0] in ("string", "wstring"):
                if is_many:
                    many.append((attrgetter(path), None))
                else:
                    single.append(path)
            elif node == Nodetype.NAME and _strings(store, spec) != (None, ()):
                if is_many:
                    many.append((attrgetter(path), spec))
                else:
                    walk(path + ".", spec)

    walk("", msgtype)
    getter: Callable[[Any], tuple[Any, ...]] | None = (
        attrgetter(*single) if len(single) > 1 else None
    )
    if len(single) == 1:
        one = attrgetter(single[0])
        getter = lambda message: (one(message),)  # noqa: E731 (attrgetter of one: no tuple)
    return getter, tuple(many)


def holds_nul(store: Any, msgtype: str, message: Any) -> bool:
    """Whether a deserialized message holds a NUL character in a string, at any depth."""
    single, many = _strings(store, msgtype)
    if single is not None and any("\x00" in text for text in single(message)):
        return True
    for items, nested in many:
        for item in items(message):
            if ("\x00" in item) if nested is None else holds_nul(store, nested, item):
                return True
    return False


class _Scanner:
    """One file's scan (see the module docstring): the walk, the summary, the verdicts."""

    def __init__(self, path: Path, data: bytes, verify_cdr: bool) -> None:
        self.path, self.data, self.verify_cdr = path, data, verify_cdr
        self.problems: list[Problem] = []
        self.unverified: set[str] = set()
        self.schemas: defaultdict[int, list[_Definition]] = defaultdict(list)
        self.channels: defaultdict[int, list[_Definition]] = defaultdict(list)
        self.messages: list[_MessageRecord] = []
        self.chunk_indexes: list[list[Any]] = []  # the chunk index each found chunk should have
        self.pending_index: dict[int, list[tuple[int, int]]] | None = None
        self.unchecked_indexes = False  # the message indexes after a chunk that was left out
        self.metadata: list[tuple[int, int, str]] = []
        self.attachments = 0
        self.found: list[tuple[int, int]] = []  # (channel id, log time) of every message record
        self.left_out = 0
        self.data_end: int | None = None  # offset just past the DataEnd record
        self.complete = False
        self.summary: _Summary | None = None
        self.summary_vouched = False
        self.custom: Any = None  # typestore of the file's types the project does not know

    def problem(self, offset: int, text: str) -> None:
        self.problems.append(Problem(offset, text[:100]))

    # -- the data section -------------------------------------------------------------------------
    def walk(self) -> None:
        """Every record from the header to DataEnd, resuming after damage at the next chunk."""
        offset: int | None = len(MAGIC)
        if len(self.data) == len(MAGIC):
            self.problem(len(MAGIC), "truncated: the file holds only the MCAP magic")
            return
        while offset is not None:
            try:
                offset = self._record(offset)
            except _CorruptError as err:
                self.problem(err.offset, err.reason)
                self.pending_index, self.unchecked_indexes = None, False
                offset = self._next_chunk(err.offset + 1)

    def _record(self, offset: int) -> int | None:
        """Read the record at ``offset``; the offset of the next one (None: the walk is over)."""
        data = self.data
        if offset == len(data):
            self.problem(offset, "truncated: the file ends without a footer (recorder killed?)")
            return None
        if data[offset] == 0 and (zeros_from := _zero_tail(data, offset)) is not None:
            self._drop_zero_filled(zeros_from)
            raise _CorruptError(offset, f"the file ends in {len(data) - zeros_from} zero bytes")
        if offset + _RECORD.size > len(data):
            raise _CorruptError(offset, "truncated inside a record header")
        opcode, length = _RECORD.unpack_from(data, offset)
        if opcode not in _NAMES:
            raise _CorruptError(offset, f"corrupt: unknown record opcode 0x{opcode:02x}")
        if offset == len(MAGIC) and opcode != _HEADER:
            self.problem(offset, "corrupt: the file does not begin with a header record")
        if opcode != _MESSAGE_INDEX:
            self._end_of_indexes(offset)
        if opcode == _CHUNK:
            return self._chunk(offset, length)
        body, end = offset + _RECORD.size, offset + _RECORD.size + length
        if end > len(data):
            raise _CorruptError(
                offset,
                f"truncated: a {_NAMES[opcode]} record of {length} bytes is cut after "
                f"{len(data) - body}",
            )
        self._data_record(opcode, _Fields(data, body, end, offset, _NAMES[opcode]))
        return None if opcode == _DATA_END else end

    def _data_record(self, opcode: int, fields: _Fields) -> None:
        """A whole record of the data section other than a chunk."""
        if opcode == _HEADER:
            self._header(fields)
        elif opcode in _IN_CHUNK:
            message = self._take_record(opcode, fields, fields.offset, fields.end, vouched=False)
            if message is not None:
                self.messages.append(message)
        elif opcode == _MESSAGE_INDEX:
            self._message_index(fields)
        elif opcode == _METADATA:
            name = fields.text()
            fields.string_map()
            fields.finish()
            self.metadata.append((fields.offset, fields.end - fields.offset, name))
        elif opcode == _ATTACHMENT:
            self._attachment(fields)
        elif opcode == _DATA_END:
            self._data_end(fields)
        else:
            raise fields.corrupt("not a record of the data section")

    def _header(self, fields: _Fields) -> None:
        if fields.offset != len(MAGIC):
            raise fields.corrupt("a second header")
        profile = fields.text()
        fields.text()  # the library that wrote the file
        fields.finish()
        if profile != "ros2":
            self.problem(fields.offset, f"MCAP profile {profile[:20]!r}: not a ROS 2 bag")

    def _attachment(self, fields: _Fields) -> None:
        fields.number("Q"), fields.number("Q"), fields.text(), fields.text()
        fields.take(fields.number("Q"))
        covered_until = fields.position
        crc = fields.number("I")
        fields.finish()
        if crc and zlib.crc32(fields.data[fields.offset + _RECORD.size : covered_until]) != crc:
            raise fields.corrupt("CRC mismatch")
        self.attachments += 1

    def _data_end(self, fields: _Fields) -> None:
        crc = fields.number("I")
        fields.finish()
        self.data_end = fields.end
        if not crc:
            self.unverified.add("data-section CRC not written")
        elif zlib.crc32(self.data[: fields.offset]) != crc:
            self.problem(fields.offset, "corrupt: data-section CRC mismatch")

    def _take_record(
        self, opcode: int, fields: _Fields, at: int, end: int | None, vouched: bool
    ) -> _MessageRecord | None:
        """A schema, channel or message record found at ``at`` (a record or its chunk)."""
        if opcode == _SCHEMA:
            schema_id = fields.number("H")
            name, encoding = fields.text(), fields.text()
            raw = fields.take(fields.number("I"))
            fields.finish()
            if schema_id == 0:
                raise fields.corrupt("schema id 0")
            try:
                schema = _SchemaRecord(name, encoding, raw.decode("utf-8"))
            except UnicodeDecodeError as err:
                raise fields.corrupt("its definition is not UTF-8") from err
            self.schemas[schema_id].append(_Definition(schema, at, vouched))
            return None
        if opcode == _CHANNEL:
            channel_id, schema_id = fields.number("H"), fields.number("H")
            topic, encoding = fields.text(), fields.text()
            channel = _ChannelRecord(schema_id, topic, encoding, fields.string_map())
            fields.finish()
            self.channels[channel_id].append(_Definition(channel, at, vouched))
            return None
        return self._message(fields.data, fields.position, fields.end, at, end, vouched)

    def _message(  # noqa: PLR0917 (the hot path: one call per message, no keywords)
        self, data: bytes, start: int, end: int, at: int, in_file: int | None, vouched: bool
    ) -> _MessageRecord:
        """The message record whose body is ``data[start:end]`` (the hot path: no _Fields)."""
        if end - start < _MESSAGE_FIXED.size:
            raise _CorruptError(at, "corrupt message record (shorter than its fixed fields)")
        channel_id, _, log_ns, _ = _MESSAGE_FIXED.unpack_from(data, start)
        self.found.append((channel_id, log_ns))
        payload = data[start + _MESSAGE_FIXED.size : end]
        return _MessageRecord(channel_id, log_ns, payload, at, in_file, vouched)

    def _message_index(self, fields: _Fields) -> None:
        channel_id = fields.number("H")
        entries = sorted(fields.array("QQ"))
        fields.finish()
        if self.unchecked_indexes:
            return
        if self.pending_index is None:
            raise fields.corrupt("not after a chunk")
        if self.pending_index.pop(channel_id, None) != entries:
            raise fields.corrupt(f"channel {channel_id}: not the chunk's messages")
        self.chunk_indexes[-1][4][channel_id] = fields.offset
        self.chunk_indexes[-1][5] += fields.end - fields.offset

    def _end_of_indexes(self, offset: int) -> None:
        """The records after a chunk's message indexes begin: each channel had its index."""
        if self.pending_index:
            missing = ", ".join(str(channel_id) for channel_id in sorted(self.pending_index))
            self.problem(offset, f"corrupt: no message index of channel(s) {missing}")
        self.pending_index, self.unchecked_indexes = None, False

    # -- chunks -----------------------------------------------------------------------------------
    def _chunk(self, offset: int, length: int) -> int | None:
        """Read the chunk at ``offset``; the offset after it, or None when the file ends in it."""
        data = self.data
        body = offset + _RECORD.size
        fields = _Fields(data, body, len(data), offset, "chunk")
        try:
            start_ns, end_ns, size, crc = _CHUNK_FIXED.unpack(fields.take(_CHUNK_FIXED.size))
            compression = fields.text()
            records_length = fields.number("Q")
        except _CorruptError as err:
            if body + length > len(data):
                raise _CorruptError(
                    offset, "truncated: a chunk record is cut in its header"
                ) from err
            raise
        if compression not in _COMPRESSIONS:
            raise fields.corrupt(f"compression {compression[:20]!r} is not supported")
        records_at = fields.position
        inner_end, outer_end = records_at + records_length, body + length
        if inner_end > len(data) and outer_end > len(data):
            self._cut_chunk(offset, records_at, compression, size)
            raise _CorruptError(
                offset,
                f"truncated: a chunk record of {length} bytes is cut after {len(data) - body}",
            )
        end = inner_end
        if inner_end != outer_end:
            # One of the two lengths is damaged: the one whose records verify is right.
            ends = [e for e in (inner_end, outer_end) if e <= len(data)]
            verified = [
                e for e in ends if self._verifies(data[records_at:e], compression, size, crc)
            ]
            if not verified:
                raise fields.corrupt("its length does not match its records' length")
            end = verified[0]
            self.problem(offset, "corrupt chunk record (its two length fields disagree)")
        records = self._whole_chunk(offset, data[records_at:end], compression, size, crc)
        self.unchecked_indexes = records is None
        if records is not None:
            base = records_at if compression == "" else None
            times = self._chunk_records(offset, records, base, vouched=bool(crc), cut=False)
            if times and (min(times), max(times)) != (start_ns, end_ns):
                self.problem(offset, "corrupt chunk: its messages' times are not its stated span")
            self.chunk_indexes.append(
                [start_ns, end_ns, offset, end - offset, {}, 0, compression, end - records_at, size]
            )
        return end

    def _verifies(self, stored: bytes, compression: str, size: int, crc: int) -> bool:
        """Whether a chunk's stored records decompress, frame exactly and match their CRC."""
        try:
            records = _inflate(compression, stored, cut=False)
            if (crc and zlib.crc32(records) != crc) or len(records) != size:
                return False
            for _ in _inner_records(records, 0, cut=False):
                pass
        except (ValueError, _CorruptError):
            return False
        return True

    def _whole_chunk(
        self, offset: int, stored: bytes, compression: str, size: int, crc: int
    ) -> bytes | None:
        """A whole chunk's records, or None when they cannot be trusted (a problem then)."""
        try:
            records = _inflate(compression, stored, cut=False)
        except ValueError:
            self.problem(offset, f"corrupt chunk: its {compression} data do not decompress")
            return None
        if len(records) > MAX_CHUNK_BYTES:
            self.problem(offset, "corrupt chunk: larger than this reader takes")
            return None
        if len(records) != size:
            self.problem(offset, f"corrupt chunk: {len(records)} bytes, not the stated {size}")
        if crc and zlib.crc32(records) != crc:
            lost = _message_records(records)
            self.left_out += lost
            self.problem(offset, f"corrupt chunk: CRC mismatch, its {lost} messages left out")
            return None
        if not crc:
            self.unverified.add("chunk CRCs not written")
        return records

    def _cut_chunk(self, offset: int, records_at: int, compression: str, size: int) -> None:
        """The whole records of a chunk the file ends inside (its CRC cannot be checked)."""
        records = _inflate(compression, self.data[records_at:], cut=True)[:size]
        base = records_at if compression == "" else None
        self._chunk_records(offset, records, base, vouched=False, cut=True)

    def _chunk_records(
        self, offset: int, records: bytes, base: int | None, vouched: bool, cut: bool
    ) -> list[int]:
        """Take in a chunk's records (``base``: their file offset when stored as they are);
        the log times of its messages."""
        taken: list[tuple[_MessageRecord, int]] = []  # and the end of its record in ``records``
        index: defaultdict[int, list[tuple[int, int]]] = defaultdict(list)
        read_until = 0
        try:
            for opcode, start, end in _inner_records(records, offset, cut):
                in_file = None if base is None else base + end
                message: _MessageRecord | None
                if opcode == _MESSAGE:
                    message = self._message(records, start, end, offset, in_file, vouched)
                else:
                    fields = _Fields(records, start, end, offset, _NAMES[opcode])
                    message = self._take_record(opcode, fields, offset, in_file, vouched)
                read_until = end
                if message is not None:
                    taken.append((message, end))
                    index[message.channel_id].append((message.log_ns, start - _RECORD.size))
        except _CorruptError as err:
            zeros_from = None if vouched else _zero_tail(records, read_until)
            if zeros_from is not None:  # zero-filled: a message running into the zeros goes
                kept = [(message, end) for message, end in taken if end <= zeros_from]
                self.left_out += len(taken) - len(kept)
                taken = kept
            self.problem(offset, err.reason)
        self.messages += [message for message, _ in taken]
        if not cut:
            self.pending_index = {cid: sorted(entries) for cid, entries in index.items()}
        return [message.log_ns for message, _ in taken]

    def _drop_zero_filled(self, zeros_from: int) -> None:
        """Leave out the messages whose bytes run into the zeros that end the file."""
        kept = [m for m in self.messages if m.vouched or m.end is None or m.end <= zeros_from]
        self.left_out += len(self.messages) - len(kept)
        self.messages = kept

    def _next_chunk(self, offset: int) -> int | None:
        """The offset of the next whole chunk record from ``offset`` that verifies, or None."""
        position = self.data.find(_CHUNK.to_bytes(), offset)
        while position != -1:
            if self._chunk_at(position):
                return position
            position = self.data.find(_CHUNK.to_bytes(), position + 1)
        return None

    def _chunk_at(self, position: int) -> bool:
        """Whether a whole chunk record that verifies starts at ``position``."""
        data = self.data
        if position + _RECORD.size + _CHUNK_FIXED.size + 12 > len(data):
            return False
        _, length = _RECORD.unpack_from(data, position)
        body = position + _RECORD.size
        if body + length > len(data):
            return False
        fields = _Fields(data, body, body + length, position, "chunk")
        try:
            _, _, size, crc = _CHUNK_FIXED.unpack(fields.take(_CHUNK_FIXED.size))
            compression = fields.text()
            records_length = fields.number("Q")
        except _CorruptError:
            return False
        if compression not in _COMPRESSIONS or fields.position + records_length != body + length:
            return False
        return self._verifies(data[fields.position : body + length], compression, size, crc)

    # -- the summary section ----------------------------------------------------------------------
    def read_summary(self) -> None:
        """The footer, the summary section and its CRC, when the file ends with them."""
        data = self.data
        footer_at = len(data) - len(MAGIC) - _FOOTER_SIZE
        if footer_at < len(MAGIC) or not data.endswith(MAGIC):
            if self.data_end is not None:
                self.problem(len(data), "corrupt or truncated: no closing magic after the footer")
            return
        if _RECORD.unpack_from(data, footer_at) != (_FOOTER, 20):
            if self.data_end is not None:
                self.problem(footer_at, "corrupt: no footer record before the closing magic")
            return
        summary_start, offsets_start, crc = struct.unpack_from("<QQI", data, footer_at + 9)
        self.complete = self.data_end is not None
        if summary_start == 0:
            return
        if not len(MAGIC) < summary_start <= footer_at or offsets_start > footer_at:
            self.problem(footer_at, "corrupt footer (its offsets lie outside the file)")
            return
        if not crc:
            self.unverified.add("summary CRC not written")
        elif zlib.crc32(data[summary_start : footer_at + _RECORD.size + 16]) != crc:
            self.problem(footer_at, "corrupt: summary CRC mismatch")
            return
        try:
            self.summary = self._summary_records(summary_start, footer_at)
        except _CorruptError as err:
            self.problem(err.offset, f"{err.reason} in the summary section")
            return
        self.summary_vouched = bool(crc)
        if self.data_end is not None and summary_start != self.data_end:
            self.problem(footer_at, "corrupt footer (the summary does not start after DataEnd)")
        group = self.summary.groups.get(_SUMMARY_OFFSET)
        if (group[0] if group else 0) != offsets_start:
            self.problem(footer_at, "corrupt footer (it points elsewhere than the summary offsets)")

    def _summary_records(self, start: int, end: int) -> _Summary:
        summary, data, offset = _Summary(), self.data, start
        group, group_start = 0, start
        while offset < end:
            if offset + _RECORD.size > end:
                raise _CorruptError(offset, "corrupt: a record header is cut")
            opcode, length = _RECORD.unpack_from(data, offset)
            if opcode not in _NAMES or offset + _RECORD.size + length > end:
                raise _CorruptError(offset, "corrupt record framing")
            if opcode != group:
                if group:
                    summary.groups[group] = (group_start, offset - group_start)
                group, group_start = opcode, offset
            record_end = offset + _RECORD.size + length
            fields = _Fields(data, offset + _RECORD.size, record_end, offset, _NAMES[opcode])
            self._summary_record(summary, opcode, fields)
            offset = record_end
        if group:
            summary.groups[group] = (group_start, offset - group_start)
        return summary

    @staticmethod
    def _summary_record(summary: _Summary, opcode: int, fields: _Fields) -> None:
        if opcode == _SCHEMA:
            schema_id, name, encoding = fields.number("H"), fields.text(), fields.text()
            try:
                text = fields.take(fields.number("I")).decode("utf-8")
            except UnicodeDecodeError as err:
                raise fields.corrupt("its definition is not UTF-8") from err
            summary.schemas[schema_id] = _SchemaRecord(name, encoding, text)
        elif opcode == _CHANNEL:
            channel_id, schema_id = fields.number("H"), fields.number("H")
            topic, encoding = fields.text(), fields.text()
            channel = _ChannelRecord(schema_id, topic, encoding, fields.string_map())
            summary.channels[channel_id] = channel
        elif opcode == _CHUNK_INDEX:
            head = [fields.number("Q") for _ in range(4)]
            index_offsets: dict[int, int] = {
                channel: offset for channel, offset in fields.array("HQ")
            }
            index_length, compression = fields.number("Q"), fields.text()
            sizes = [fields.number("Q"), fields.number("Q")]
            summary.chunk_indexes.append([*head, index_offsets, index_length, compression, *sizes])
        elif opcode == _STATISTICS:
            counts = [fields.number("Q"), fields.number("H"), fields.number("I")]
            counts += [fields.number("I") for _ in range(3)]
            span = [fields.number("Q"), fields.number("Q")]
            per_channel = {channel_id: n for channel_id, n in fields.array("HQ") if n}
            summary.statistics = (*counts, *span, per_channel)
        elif opcode == _METADATA_INDEX:
            at, length = fields.number("Q"), fields.number("Q")
            summary.metadata_indexes.append((at, length, fields.text()))
        elif opcode == _ATTACHMENT_INDEX:
            fields.take(40)
            fields.text(), fields.text()
            summary.attachment_indexes += 1
        elif opcode == _SUMMARY_OFFSET:
            group, start, length = fields.number("B"), fields.number("Q"), fields.number("Q")
            summary.offsets.append((group, start, length))
        else:
            raise fields.corrupt("not a summary record")
        fields.finish()

    def check_summary(self) -> None:
        """The summary agrees with the data section (checked when both were read whole)."""
        summary, at = self.summary, self.data_end
        if summary is None or at is None or self.problems:
            return
        mismatches = []
        if summary.schemas != {sid: found[0].record for sid, found in self.schemas.items()}:
            mismatches.append("schemas")
        if summary.channels != {cid: found[0].record for cid, found in self.channels.items()}:
            mismatches.append("channels")
        if summary.chunk_indexes != self.chunk_indexes:
            mismatches.append("chunk indexes")
        if summary.statistics is not None:
            times = [log_ns for _, log_ns in self.found]
            times = times or [summary.statistics[6], summary.statistics[7]]
            found = (
                len(self.found),
                len(self.schemas),
                len(self.channels),
                self.attachments,
                len(self.metadata),
                len(self.chunk_indexes),
                min(times),
                max(times),
                dict(Counter(channel_id for channel_id, _ in self.found)),
            )
            if summary.statistics != found:
                mismatches.append("statistics")
        if summary.metadata_indexes != self.metadata:
            mismatches.append("metadata index")
        if summary.attachment_indexes != self.attachments:
            mismatches.append("attachment index")
        if any(
            summary.groups.get(group, (start, 0)) != (start, length)
            for group, start, length in summary.offsets
        ):  # an empty group (length 0) may be listed where it would be
            mismatches.append("summary offsets")
        if mismatches:
            self.problem(at, f"corrupt summary: its {', '.join(mismatches)} disagree with the data")

    # -- definitions and messages -----------------------------------------------------------------
    def _chosen(
        self,
        kind: str,
        key: int,
        found: list[_Definition],
        summary: Any,
        known: Callable[[Any], bool],
    ) -> Any:
        """The record to use for schema/channel ``key``: the only copy there is; else (two
        copies differ: one is damaged) the one a CRC vouches for, or the one that agrees with
        the project's types (``known``); None when that does not single one out."""
        copies = {definition.record for definition in found}
        vouched = {definition.record for definition in found if definition.vouched}
        if summary is not None:
            copies.add(summary)
            if self.summary_vouched:
                vouched.add(summary)
        if len(copies) == 1:
            return next(iter(copies))
        if copies:
            at = found[0].offset if found else self.data_end or 0
            self.problem(at, f"corrupt: two different copies of {kind} {key}")
        chosen = vouched or {copy for copy in copies if known(copy)}
        return next(iter(chosen)) if len(chosen) == 1 else None

    def _schema_hash(self, schema: _SchemaRecord, at: int) -> str | None:
        """Make a schema's types decodable; its RIHS01 hash, or None when it is refused."""
        name = schema.name[:60]
        if schema.encoding not in ("ros2msg", "ros2idl"):
            self.problem(at, f"schema {name!r}: encoding {schema.encoding[:20]!r} is not ROS 2")
            return None
        known = _known_definition(schema.name)
        if known is not None and schema.text == known:
            return known_hash(schema.name)
        try:
            types, digest = _parse_schema(schema.name, schema.encoding, schema.text)
            if schema.name not in types:
                raise ValueError("it does not define its own type")
        except _TYPE_ERRORS as err:
            reason = (str(err).splitlines() or [type(err).__name__])[0][:80]
            self.problem(at, f"corrupt schema {name!r} ({reason})")
            return None
        if known is None:
            return self._custom_schema(name, types, digest, at)
        if digest != known_hash(schema.name):
            self.problem(at, f"schema {name!r}: not the known type's definition")
            return None
        return str(digest)

    def _custom_schema(self, name: str, types: dict[str, Any], digest: str, at: int) -> str | None:
        """Register the types of a schema the project does not know; its hash, or None."""
        if self.custom is None:
            self.custom = new_typestore(Stores.EMPTY)
        try:
            self.custom.register(types)
        except _TYPE_ERRORS as err:
            self.problem(at, f"schema {name!r} conflicts with another schema ({err})"[:160])
            return None
        self.unverified.add(f"{name}: not a type known here (its definition not compared)")
        return str(digest)

    def resolve(self) -> dict[int, ChannelInfo]:
        """The channels whose schema and channel records can be trusted."""
        summary = self.summary or _Summary()
        schemas: dict[int, tuple[_SchemaRecord, str]] = {}
        for schema_id in sorted(set(self.schemas) | set(summary.schemas)):
            found = self.schemas.get(schema_id, [])
            schema = self._chosen(
                "schema",
                schema_id,
                found,
                summary.schemas.get(schema_id),
                lambda copy: copy.text == _known_definition(copy.name),
            )
            at = found[0].offset if found else self.data_end or 0
            digest = None if schema is None else self._schema_hash(schema, at)
            if digest is not None:
                schemas[schema_id] = (schema, digest)
        channels = {}
        for channel_id in sorted(set(self.channels) | set(summary.channels)):
            found = self.channels.get(channel_id, [])
            channel = self._chosen(
                "channel",
                channel_id,
                found,
                summary.channels.get(channel_id),
                lambda copy: (
                    copy.schema_id in schemas
                    and TOPIC_TYPES.get(copy.topic) == schemas[copy.schema_id][0].name
                ),
            )
            at = found[0].offset if found else self.data_end or 0
            info = None if channel is None else self._channel_info(channel, schemas, at)
            if info is not None:
                channels[channel_id] = info
        return channels

    def _channel_info(
        self, channel: _ChannelRecord, schemas: dict[int, tuple[_SchemaRecord, str]], at: int
    ) -> ChannelInfo | None:
        topic = channel.topic[:80]
        if channel.encoding != "cdr":
            self.problem(at, f"channel {topic!r}: message encoding {channel.encoding[:20]!r}")
            return None
        if channel.schema_id not in schemas:
            self.problem(at, f"channel {topic!r}: its schema {channel.schema_id} is unusable")
            return None
        schema, digest = schemas[channel.schema_id]
        problem = type_problem(channel.topic, schema.name, digest)
        if problem is not None:
            self.problem(at, problem[:160])
            return None
        qos_text = dict(channel.metadata).get("offered_qos_profiles", "")
        try:
            qos = _qos(qos_text)
        except (ReaderError, ValueError, KeyError, TypeError, AttributeError) as err:
            self.problem(at, f"corrupt QoS of channel {topic!r} ({type(err).__name__})")
            return None
        return ChannelInfo(channel.topic, schema.name, schema.text, digest, qos)

    def passed_on(self, channels: dict[int, ChannelInfo]) -> list[tuple[int, int, bytes]]:
        """The messages on trusted channels that (``verify_cdr``) decode cleanly."""
        orphans = [m for m in self.messages if m.channel_id not in channels]
        trusted = (
            [m for m in self.messages if m.channel_id in channels] if orphans else self.messages
        )
        messages = []
        for message in trusted:
            if self.verify_cdr:
                problem = self._cdr_problem(message.data, channels[message.channel_id])
                if problem is not None:
                    self.problem(message.offset, problem)
                    self.left_out += 1
                    continue
            messages.append((message.channel_id, message.log_ns, message.data))
        if orphans:
            ids = ", ".join(str(i) for i in sorted({m.channel_id for m in orphans})[:5])
            self.problem(
                orphans[0].offset,
                f"{len(orphans)} message(s) of channel(s) {ids}: no usable definition",
            )
            self.left_out += len(orphans)
        return messages

    def _cdr_problem(self, data: bytes, channel: ChannelInfo) -> str | None:
        """Why a message's CDR bytes are not a sound ``channel.msgtype``, or None."""
        known = _known_definition(channel.msgtype) is not None
        store = lbl_typestore() if known else self.custom
        what = f"corrupt message on {channel.topic[:60]}"
        try:
            message = store.deserialize_cdr(data, channel.msgtype)
        except DECODE_ERRORS as err:
            return f"{what}: not a valid {channel.msgtype} ({str(err)[:60]})"
        if holds_nul(store, channel.msgtype, message):
            return f"{what}: a string holds a NUL (zero-filled bytes?)"
        return None


def scan_mcap(path: str | Path, *, verify_cdr: bool = True) -> McapScan:
    """Read and verify one MCAP file (see the module docstring).

    Args:
        path: The file.
        verify_cdr: Deserialize every message with its schema (``lbl bag check`` and
            ``recover`` do; opening a bag to read leaves it to the decoding of what is read).

    Raises:
        BagError: The file cannot be read or is not an MCAP file. Damage is not an error: see
            :attr:`McapScan.problems`.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise BagError(f"{path}: cannot read ({err.strerror})") from err
    return scan_bytes(data, path, verify_cdr=verify_cdr)


def scan_bytes(data: bytes, path: str | Path, *, verify_cdr: bool = True) -> McapScan:
    """:func:`scan_mcap` of the bytes of a file (``path``: its name in the results)."""
    path = Path(path)
    if len(data) < len(MAGIC) and MAGIC.startswith(data):
        raise BagError(f"{path}: truncated: {len(data)} bytes, less than the MCAP magic")
    damaged_magic = sum(a != b for a, b in zip(data, MAGIC, strict=False)) <= 2
    if not data.startswith(MAGIC) and not (damaged_magic and data[8:9] == bytes([_HEADER])):
        raise BagError(f"{path}: {foreign_file(data)}")
    scanner = _Scanner(path, data, verify_cdr)
    if not data.startswith(MAGIC):
        scanner.problem(0, "corrupt MCAP magic at the start")
    scanner.walk()
    scanner.read_summary()
    scanner.check_summary()
    channels = scanner.resolve()
    messages = scanner.passed_on(channels)
    return McapScan(
        path=path,
        channels=channels,
        messages=tuple(messages),
        problems=tuple(scanner.problems),
        complete=scanner.complete,
        unverified=tuple(sorted(scanner.unverified)),
        left_out=scanner.left_out,
    )
