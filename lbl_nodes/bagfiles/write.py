"""Write rosbag2 MCAP bags with every CRC the format has, and build messages.

:class:`BagWriter` is rosbags' ``Writer`` whose MCAP files carry the CRCs rosbags 0.11 leaves
0 (pinned: it extends rosbags' MCAP storage writer): each chunk's CRC of its uncompressed
records is written as the chunk goes to disk (so a file cut by a crash has it too), and the
data-section CRC (DataEnd) and the summary CRC (footer) when the file is closed. The recorder
and every command that writes a bag use it; ``lbl bag check`` then verifies every byte.

:func:`write_bag` writes a new bag all at once, into a hidden staging folder beside the
target renamed into place when complete, so the target never holds a partial bag; an existing
target is refused. A command's output bag is written by :func:`write_bag_output`, under the
output rule of :mod:`lbl_estimator.outputs` (never over an input; ``--force`` replaces only the
command's own earlier bag).
"""

from __future__ import annotations

import shutil
import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import McapWriter

from lbl_estimator.outputs import sibling_folder, write_output_folder
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.typestore import lbl_typestore
from lbl_nodes.runtime import s_to_ns as time_ns  # seconds to ns, the one conversion

__all__ = [
    "BagWriter",
    "TopicSpec",
    "header",
    "serialize",
    "time_ns",
    "write_bag",
    "write_bag_output",
]

_RECORD = struct.Struct("<BQ")  # opcode, length
_CHUNK_CRC_AT = _RECORD.size + 24  # in a chunk record: after the start, end and size fields
_FOOTER_SIZE = _RECORD.size + 20
_DATA_END = (0x0F, 4)  # opcode, length


def _seal(path: Path) -> None:
    """Write the data-section and summary CRCs of the closed MCAP file ``path``."""
    with path.open("r+b") as stream:
        data = stream.read()
        footer_at = len(data) - 8 - _FOOTER_SIZE
        summary_start, _ = struct.unpack_from("<QQ", data, footer_at + _RECORD.size)
        data_end_at = (summary_start or footer_at) - _RECORD.size - 4
        if _RECORD.unpack_from(data, data_end_at) != _DATA_END:
            raise WriterError(f"{path}: no DataEnd record where rosbags writes it")
        stream.seek(data_end_at + _RECORD.size)
        stream.write(zlib.crc32(data[:data_end_at]).to_bytes(4, "little"))
        if summary_start:
            covered = data[summary_start : footer_at + _RECORD.size + 16]
            stream.seek(footer_at + _RECORD.size + 16)
            stream.write(zlib.crc32(covered).to_bytes(4, "little"))


class _McapStorage(McapWriter):
    """rosbags' MCAP storage writer, with the CRCs it leaves 0 filled in."""

    def close_chunk(self) -> None:
        crc = zlib.crc32(self.chunk.bio.getvalue())
        start = self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        self.bio.seek(start + _CHUNK_CRC_AT)
        self.bio.write(crc.to_bytes(4, "little"))
        self.bio.seek(end)

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata)
        _seal(self.path)


class BagWriter(Writer):
    """rosbags' rosbag2 ``Writer`` whose MCAP files carry all their CRCs (module docstring)."""

    STORAGE_PLUGINS: Mapping[StoragePlugin, Any] = {
        **Writer.STORAGE_PLUGINS,
        StoragePlugin.MCAP: _McapStorage,
    }


class TopicSpec(NamedTuple):
    """A topic of a bag to write: its type, and the definition and RIHS01 hash to record.

    ``msgdef``/``digest`` None: take them from the lbl typestore (for messages built here);
    a copy of another bag's messages passes that bag's own definition and hash.
    """

    msgtype: str
    msgdef: str | None = None
    digest: str | None = None
    qos: Sequence[Qos] = ()


def header(time_s: float, frame_id: str) -> Any:
    """A std_msgs/Header with the stamp ``time_s`` (s since the epoch)."""
    store = lbl_typestore()
    sec, nanosec = divmod(time_ns(time_s), 1_000_000_000)
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def serialize(message: Any) -> bytes:
    """CDR bytes of a typestore message."""
    return bytes(lbl_typestore().serialize_cdr(message, message.__msgtype__))


def write_bag(
    path: str | Path,
    topics: Mapping[str, TopicSpec],
    messages: Iterable[tuple[str, int, bytes]],
) -> dict[str, int]:
    """Write ``messages`` (topic, log time ns, CDR bytes) into a new bag; returns counts per topic.

    Every message's topic must be in ``topics``; topics without messages are still declared.

    Raises:
        BagError: ``path`` exists, a message names an undeclared topic, or writing fails.
    """
    target = Path(path)
    if target.exists():
        raise BagError(f"{target} exists; choose a new output folder")
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = sibling_folder(target, "tmp")
    counts = dict.fromkeys(topics, 0)
    try:
        writer = BagWriter(staging / target.name, version=9, storage_plugin=StoragePlugin.MCAP)
        with writer:
            connections = {
                topic: writer.add_connection(
                    topic,
                    spec.msgtype,
                    typestore=lbl_typestore(),
                    msgdef=spec.msgdef,
                    rihs01=spec.digest,
                    offered_qos_profiles=list(spec.qos),
                )
                for topic, spec in topics.items()
            }
            for topic, log_time_ns, data in messages:
                if topic not in connections:
                    raise BagError(f"{target}: message on undeclared topic {topic}")
                writer.write(connections[topic], log_time_ns, data)
                counts[topic] += 1
        (staging / target.name).rename(target)
    except WriterError as err:
        raise BagError(f"{target}: cannot write the bag: {err}") from err
    finally:
        shutil.rmtree(staging)
    return counts


def write_bag_output(
    out: str | Path,
    inputs: Iterable[str | Path | None],
    topics: Mapping[str, TopicSpec],
    messages: Iterable[tuple[str, int, bytes]],
    *,
    command: str,
    force: bool,
) -> dict[str, int]:
    """:func:`write_bag` as a command's output folder ``out`` (the output rule of
    :func:`lbl_estimator.outputs.write_output_folder`: refused when it is, holds or lies in an
    input; an earlier bag of ``command`` replaced with ``force``); counts per topic.

    Raises:
        OutputPathError: ``out`` may not be written. BagError: as :func:`write_bag`.
    """
    counts: dict[str, int] = {}

    def write(folder: Path) -> None:
        folder.rmdir()  # the staging folder given: write_bag makes the bag folder itself
        counts.update(write_bag(folder, topics, messages))

    write_output_folder(out, inputs, command=command, force=force, write=write)
    return counts
