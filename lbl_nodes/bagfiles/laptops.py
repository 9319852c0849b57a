"""Room: bagfiles (ROS-free). The laptops' own bags of a simulated day, as a field team brings
them back: each laptop recorded its own ranging node's ``/lbl/ranges`` and ``/diagnostics``
and nothing else (no truth, no glider attitude, no estimator outputs).

:func:`laptop_bags` cuts them out of a simulated day's bag (the one recorder of the graph heard
everything) with each message's own bytes, definition and log time, so the post-dive chain
(``lbl merge``/``lbl smooth``/``lbl report`` with the glider's files) can be rehearsed exactly
as after a real day.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from lbl_estimator.errors import LblError
from lbl_nodes.bagfiles.read import decode, iter_messages, open_bags, topics_of
from lbl_nodes.bagfiles.write import TopicSpec, write_bag
from lbl_nodes.topics import TOPICS

__all__ = ["laptop_bags", "main"]

_RECORDED = (TOPICS["ranges"], TOPICS["diagnostics"])


def _node_of(connection: Any, log_ns: int, data: bytes) -> int | None:
    """The ranging node a /lbl/ranges or /diagnostics message comes from (None: another
    node's diagnostics, e.g. the estimator's or an emulator's)."""
    message = decode(connection, log_ns, data)
    if connection.topic == TOPICS["ranges"]:
        return int(message.node_id)
    names = {status.name.split(":")[0] for status in message.status}
    if len(names) == 1 and (name := names.pop()).startswith("ranging_"):
        return int(name.removeprefix("ranging_"))
    return None


def laptop_bags(day_bag: str | Path, out: str | Path, node_ids: tuple[int, ...]) -> list[Path]:
    """Write ``out/laptop_<id>/`` for each node id: its ranges and its diagnostics from
    ``day_bag`` (module docstring); the bags' paths.

    Raises:
        BagError: an unreadable day bag, or an output bag exists.
    """
    paths = [Path(out) / f"laptop_{node_id}" for node_id in node_ids]
    opened = open_bags([day_bag])
    channels = topics_of(opened)
    topics = {
        topic: TopicSpec(c.msgtype, c.msgdef, c.digest, c.qos)
        for topic, c in channels.items()
        if topic in _RECORDED
    }
    files = [scan for bag in opened for scan in bag.files]
    by_node: dict[int, list[tuple[str, int, bytes]]] = {n: [] for n in node_ids}
    for connection, log_ns, data in iter_messages(files, list(topics)):
        node = _node_of(connection, log_ns, data)
        if node in by_node:
            by_node[node].append((connection.topic, log_ns, bytes(data)))
    for node_id, path in zip(node_ids, paths, strict=True):
        write_bag(path, topics, by_node[node_id])
    return paths


def main(argv: list[str] | None = None) -> int:
    """``python -m lbl_nodes.bagfiles.laptops DAY_BAG --out DIR``: the three laptops' bags."""
    parser = argparse.ArgumentParser(
        prog="lbl_nodes.bagfiles.laptops",
        description="Cut each laptop's own bag (its node's /lbl/ranges and /diagnostics) out "
        "of a simulated day's bag, as a field team brings them back.",
        epilog="Writes DIR/laptop_1/, laptop_2/, laptop_3/. Errors: one line, exit status 2.",
    )
    parser.add_argument("bag", metavar="DAY_BAG", help="the simulated day's bag")
    parser.add_argument("--out", metavar="DIR", required=True, help="folder of the new bags")
    parser.add_argument("--nodes", type=int, nargs="+", default=[1, 2, 3], help="node ids")
    args = parser.parse_args(argv)
    try:
        paths = laptop_bags(args.bag, args.out, tuple(args.nodes))
    except LblError as err:
        print(f"{parser.prog}: {err}", file=sys.stderr)
        return 2
    print("wrote " + ", ".join(f"{path}/" for path in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
