"""``lbl merge``: one time-ordered bag from the bags each field laptop recorded on its own.

    lbl merge BAG BAG [BAG ...] --out OUT [--force]

Each BAG is a rosbag2 folder, a folder of splits or an .mcap file. Before writing, the bags
are checked to belong together: their time spans (first to last message) must overlap into
one continuous span (sorted by start, each bag starts before all earlier ones have ended), and
a topic must have the same type in every bag, and a type the same definition (RIHS01 hash and
text) everywhere. OUT is a new rosbag2 MCAP folder with every message, in log-time order, the
CDR bytes unchanged; the output rule of :mod:`lbl_estimator.outputs` holds (OUT is refused,
even with ``--force``, when it is, holds or lies in a BAG; ``--force`` replaces only an earlier
``lbl merge`` output). Errors print one line to stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from contextlib import ExitStack
from datetime import UTC, datetime
from pathlib import Path
from typing import NamedTuple

from rosbags.interfaces import Connection, ConnectionExtRosbag2
from rosbags.rosbag2 import Reader

from lbl_estimator.errors import LblError, one_line
from lbl_estimator.outputs import check_output_folder
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import iter_messages, open_bag
from lbl_nodes.bagfiles.write import TopicSpec, write_bag_output

__all__ = ["BagSpan", "check_compatible", "check_overlap", "main", "merge_bags"]

_PROG = "lbl merge"


class BagSpan(NamedTuple):
    """One input bag: its path, first and last log time (ns) and its connections."""

    path: Path
    start_ns: int
    end_ns: int
    connections: tuple[Connection, ...]


def _utc(time_ns: int) -> str:
    return datetime.fromtimestamp(time_ns * 1e-9, UTC).isoformat(timespec="seconds")


def _span(path: Path, readers: Sequence[Reader]) -> BagSpan:
    recorded = [reader for reader in readers if reader.message_count]
    if not recorded:
        raise BagError(f"{path}: the bag holds no messages")
    return BagSpan(
        path,
        min(reader.start_time for reader in recorded),
        max(reader.end_time for reader in recorded),
        tuple(c for reader in readers for c in reader.connections),
    )


def check_overlap(spans: Sequence[BagSpan]) -> None:
    """Raise BagError unless the spans overlap into one continuous time span."""
    ordered = sorted(spans, key=lambda span: span.start_ns)
    covered_until, last = ordered[0].end_ns, ordered[0]
    for span in ordered[1:]:
        if span.start_ns > covered_until:
            gap_s = (span.start_ns - covered_until) * 1e-9
            raise BagError(
                f"{span.path} (from {_utc(span.start_ns)}) starts {gap_s:.0f} s after "
                f"{last.path} and every earlier bag ended ({_utc(covered_until)}): the bags do "
                "not overlap in time (not the same day or deployment?)"
            )
        if span.end_ns > covered_until:
            covered_until, last = span.end_ns, span


def _definition(connection: Connection) -> tuple[str, str, str]:
    return connection.msgtype, connection.digest, connection.msgdef.data


def check_compatible(spans: Sequence[BagSpan]) -> dict[str, TopicSpec]:
    """The topics to write, after checking types across the bags.

    Raises:
        BagError: A topic with different types in two bags, or a type with two definitions.
    """
    topics: dict[str, tuple[Path, Connection]] = {}
    types: dict[str, tuple[Path, Connection]] = {}
    for span in spans:
        for connection in span.connections:
            seen = topics.setdefault(connection.topic, (span.path, connection))
            if seen[1].msgtype != connection.msgtype:
                raise BagError(
                    f"topic {connection.topic} is {seen[1].msgtype} in {seen[0]} but "
                    f"{connection.msgtype} in {span.path}"
                )
            seen = types.setdefault(connection.msgtype, (span.path, connection))
            if _definition(seen[1]) != _definition(connection):
                raise BagError(
                    f"{connection.msgtype} has another definition in {span.path} (hash "
                    f"{connection.digest}) than in {seen[0]} (hash {seen[1].digest}): recorded "
                    "with different message versions"
                )
    specs = {}
    for topic, (_, connection) in topics.items():
        ext = connection.ext
        qos = ext.offered_qos_profiles if isinstance(ext, ConnectionExtRosbag2) else []
        specs[topic] = TopicSpec(connection.msgtype, connection.msgdef.data, connection.digest, qos)
    return specs


def merge_bags(bags: Sequence[str | Path], out: str | Path, force: bool = False) -> dict[str, int]:
    """Merge ``bags`` into the bag ``out`` (see the module docstring); counts per topic.

    Raises:
        BagError: Fewer than two bags, an unreadable or empty bag, bags that do not overlap in
            time or disagree on types. OutputPathError: ``out`` may not be written (checked
            before any bag is read).
    """
    if len(bags) < 2:
        raise BagError("give at least two bags to merge")
    check_output_folder(out, bags, command=_PROG, force=force)
    with ExitStack() as stack:
        spans, readers = [], []
        for bag in bags:
            bag_readers = stack.enter_context(open_bag(bag))
            spans.append(_span(Path(bag), bag_readers))
            readers.extend(bag_readers)
        check_overlap(spans)
        topics = check_compatible(spans)
        messages = ((c.topic, log_ns, data) for c, log_ns, data in iter_messages(readers))
        return write_bag_output(out, bags, topics, messages, command=_PROG, force=force)


def main(argv: list[str] | None = None) -> int:
    """``lbl merge``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Merge bags recorded on several laptops into one time-ordered bag.",
        epilog="The bags must overlap in time and agree on topic types and definitions. "
        "Errors: one line on stderr, exit status 2.",
    )
    parser.add_argument("bags", metavar="BAG", nargs="+", help="rosbag2 folder, splits, .mcap")
    parser.add_argument("--out", metavar="OUT", required=True, help="new bag folder")
    parser.add_argument("--force", action="store_true", help="replace an earlier lbl merge OUT")
    args = parser.parse_args(argv)
    try:
        counts = merge_bags(args.bags, args.out, args.force)
    except LblError as err:
        print(f"{_PROG}: {one_line(str(err))}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {sum(counts.values())} messages")
    for topic, count in sorted(counts.items()):
        print(f"  {topic}: {count}")
    return 0
