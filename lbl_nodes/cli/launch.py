"""Room: the command line. ``lbl launch sim``: the whole simulated graph as separate processes.

    lbl launch sim [--minutes M] [--out DIR] [--seed S] [--eng DIVE.eng] [--faults FAULTS.yaml]

(:func:`lbl_nodes.harness.launch.launch_sim`). A node name as the first argument runs that
node instead, as ``lbl node NAME`` does.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lbl_nodes.harness.launch import launch_sim
from lbl_nodes.runtime import NODE_MODULES, node_main

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """``lbl launch sim [--minutes M] [--out DIR] [--seed S]``; returns the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args and args[0] in NODE_MODULES:
        return node_main(args)
    parser = argparse.ArgumentParser(
        prog="lbl launch",
        description="The whole simulated node graph as separate processes on loopback DDS.",
    )
    sub = parser.add_subparsers(dest="what", required=True)
    sim = sub.add_parser("sim", help="the whole simulated graph, as separate processes")
    sim.add_argument("--minutes", type=float, default=10.0, help="simulated minutes (10)")
    sim.add_argument("--out", type=Path, default=Path("out/sim"), help="output dir (out/sim)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the simulation (0)")
    sim.add_argument("--eng", default=None, help="fly a real Seaglider dive (.eng, .log beside it)")
    sim.add_argument("--faults", default=None, help="inject the faults of FAULTS.yaml")
    parsed = parser.parse_args(args)
    if not parsed.minutes > 0:
        parser.error("--minutes must be > 0")
    return launch_sim(parsed.minutes, parsed.out, parsed.seed, parsed.eng, parsed.faults)


if __name__ == "__main__":
    sys.exit(main())
