"""Room: the command line. ``lbl node NAME --config F [--ros-args ...]``: one node in this
process (e.g. a ranging node on a field laptop; :func:`lbl_nodes.runtime.node_main`).
``lbl node`` or ``lbl node --help`` lists the nodes."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from lbl_nodes.runtime import NODE_MODULES, node_main

__all__ = ["NODE_HELP", "main", "usage"]

#: Node name -> what it is (one line each; the names are :data:`lbl_nodes.runtime.NODE_MODULES`).
NODE_HELP = {
    "ranging": "one surface node: deck box and GPS on serial ports, pinging in its window",
    "estimator": "live tracking: /lbl/ranges and attitude in, /lbl/pose, odometry, current out",
    "recorder": "records the topics into rosbag2 MCAP splits",
    "deck_box_emulator": "simulation: a UDB-9000 on a pty, replies from the simulated glider",
    "gps_emulator": "simulation: a Garmin GPS 17x on a pty, on a swinging buoy",
    "glider": "simulation: the glider, its transponder and the acoustic channel",
    "sim_clock": "simulation: the step master of lbl launch sim (lbl-sim-clock)",
}


def usage() -> str:
    """The usage text, listing every node."""
    width = max(len(name) for name in NODE_HELP)
    lines = ["usage: lbl node NAME [--config F.yaml] [--ros-args -p key:=value ...]", "", "nodes:"]
    lines += [f"  {name:<{width}}  {text}" for name, text in NODE_HELP.items()]
    lines += [
        "",
        "Each key of F.yaml (lbl_nodes/config/NAME.yaml lists them with unit and default) is",
        "also a ROS parameter. 'lbl node NAME --help' shows the options of one node.",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``lbl node NAME ...``; returns the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(usage(), file=sys.stdout if args else sys.stderr)
        return 0 if args else 2
    if args[0] not in NODE_MODULES:
        print(f"lbl node: unknown node {args[0]!r}\n\n{usage()}", file=sys.stderr)
        return 2
    return node_main(args)
