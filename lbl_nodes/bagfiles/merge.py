"""``lbl merge``: one time-ordered bag from the bags each field laptop recorded on its own.

    lbl merge BAG BAG [BAG ...] --out OUT [--force]

Each BAG is a rosbag2 folder, a folder of splits or an .mcap file. The bags are read as
``lbl smooth`` reads several bags (:func:`~lbl_nodes.bagfiles.read.read_day`), so they are
refused when they do not belong together: a bag (or a file of one) given twice, time spans
that do not overlap into one continuous span, a topic with two types or a type with two
definitions, two laptops recording different pings as one node, buoys placed from different
array origins. OUT is a new rosbag2 MCAP folder with every message in log-time order, the CDR
bytes unchanged, a message recorded identically by two laptops once; the output rule of
:mod:`lbl_estimator.outputs` holds (OUT is refused, even with ``--force``, when it is, holds or
lies in a BAG; ``--force`` replaces only an earlier ``lbl merge`` output). Errors print one line
to stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lbl_estimator.errors import LblError, one_line
from lbl_estimator.outputs import check_output_folder
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import day_of, iter_messages, open_bags, topics_of, unique_messages
from lbl_nodes.bagfiles.write import TopicSpec, write_bag_output

__all__ = ["main", "merge_bags"]

_PROG = "lbl merge"


def merge_bags(bags: Sequence[str | Path], out: str | Path, force: bool = False) -> dict[str, int]:
    """Merge ``bags`` into the bag ``out`` (see the module docstring); counts per topic.

    Raises:
        BagError: Fewer than two bags, an unreadable or empty bag, bags that do not belong
            together. OutputPathError: ``out`` may not be written (checked before any bag is
            read).
    """
    if len(bags) < 2:
        raise BagError("give at least two bags to merge")
    check_output_folder(out, bags, command=_PROG, force=force)
    opened = open_bags(bags)
    day_of(opened)  # refuses bags that do not belong together
    topics = {
        topic: TopicSpec(c.msgtype, c.msgdef, c.digest, c.qos)
        for topic, c in topics_of(opened).items()
    }
    files = [scan for bag in opened for scan in bag.files]
    merged = unique_messages(iter_messages(files))
    messages = ((channel.topic, log_ns, data) for channel, log_ns, data in merged)
    return write_bag_output(out, bags, topics, messages, command=_PROG, force=force)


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
