"""``lbl merge``: one time-ordered bag from the bags each field laptop recorded on its own.

    lbl merge BAG BAG [BAG ...] --out OUT

Each BAG is a rosbag2 folder, a folder of splits or an .mcap file. The bags are read as
``lbl smooth`` reads several bags (:func:`~lbl_nodes.bagfiles.read.read_day`), so they are
refused when they do not belong together: a bag (or a file of one) given twice, time spans
that do not overlap into one continuous span, a topic with two types or a type with two
definitions, two laptops recording different pings as one node, buoys placed from different
array origins. OUT is a new rosbag2 MCAP folder with every message in log-time order, the CDR
bytes unchanged, a message recorded identically by two laptops once. Errors print one line to
stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import day_of, iter_messages, open_bags, topics_of, unique_messages
from lbl_nodes.bagfiles.write import TopicSpec, write_bag

__all__ = ["main", "merge_bags"]

_PROG = "lbl merge"


def merge_bags(bags: Sequence[str | Path], out: str | Path) -> dict[str, int]:
    """Merge ``bags`` into the new bag ``out`` (see the module docstring); counts per topic.

    Raises:
        BagError: Fewer than two bags, an unreadable or empty bag, bags that do not belong
            together, or ``out`` exists.
    """
    if len(bags) < 2:
        raise BagError("give at least two bags to merge")
    opened = open_bags(bags)
    day_of(opened)  # refuses bags that do not belong together
    topics = {
        topic: TopicSpec(c.msgtype, c.msgdef, c.digest, c.qos)
        for topic, c in topics_of(opened).items()
    }
    files = [scan for bag in opened for scan in bag.files]
    merged = unique_messages(iter_messages(files))
    messages = ((channel.topic, log_ns, data) for channel, log_ns, data in merged)
    return write_bag(out, topics, messages)


def main(argv: list[str] | None = None) -> int:
    """``lbl merge``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Merge bags recorded on several laptops into one time-ordered bag.",
        epilog="The bags must belong together (one day, one array, one set of message "
        "versions). Errors: one line on stderr, exit status 2.",
    )
    parser.add_argument("bags", metavar="BAG", nargs="+", help="rosbag2 folder, splits, .mcap")
    parser.add_argument("--out", metavar="OUT", required=True, help="new bag folder")
    args = parser.parse_args(argv)
    try:
        counts = merge_bags(args.bags, args.out)
    except BagError as err:
        print(f"{_PROG}: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {sum(counts.values())} messages")
    for topic, count in sorted(counts.items()):
        print(f"  {topic}: {count}")
    return 0
