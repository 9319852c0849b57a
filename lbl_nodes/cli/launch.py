"""Room: the command line. ``lbl launch sim``: the whole simulated graph as separate processes.

    lbl launch sim [--minutes M] [--seed S] [--eng DIVE...] [--out DIR] [--faults FAULTS.yaml]
                   [--stop-timeout S]
    lbl launch sim --day FIELD_DAY.yaml [--out DIR] [--faults FAULTS.yaml] [--stop-timeout S]

The day is :class:`sim.scenario.FieldDay`, the one ``lbl field-day`` runs: ``--minutes`` of
it (10), or all of a saved day (the ``config/field_day.yaml`` that every run writes), run by
:func:`lbl_nodes.harness.launch.launch_sim`. The glider's files of ``--eng`` are read here,
before any node starts, so a missing or damaged one is one line and exit status 2. SIGINT
(Ctrl-C) and SIGTERM stop the nodes in order (exit status 130 and 143); a node still running
``--stop-timeout`` seconds after its SIGINT gets SIGKILL. A node name as the first argument
runs that node instead, as ``lbl node NAME`` does.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lbl_estimator.errors import LblError
from lbl_nodes.harness.day import field_day_from_args
from lbl_nodes.harness.launch import STOP_TIMEOUT_S, launch_sim
from lbl_nodes.runtime import NODE_MODULES, node_main
from sim.scenario import FieldDay, load_field_day

__all__ = ["day_of", "main"]

_PROG = "lbl launch sim"
_DEFAULT_MINUTES = 10.0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lbl launch",
        description="The whole simulated node graph as separate processes on loopback DDS.",
    )
    sub = parser.add_subparsers(dest="what", required=True)
    sim = sub.add_parser("sim", help="the whole simulated graph, as separate processes")
    sim.add_argument("--minutes", type=float, help=f"simulated minutes ({_DEFAULT_MINUTES:g})")
    sim.add_argument("--out", type=Path, default=Path("out/sim"), help="output dir (out/sim)")
    sim.add_argument("--seed", type=int, help="seed of the simulation (0)")
    sim.add_argument(
        "--eng",
        nargs="+",
        default=None,
        metavar="DIVE",
        help="fly real Seaglider dives: .eng (its .log beside it), .nc, or folders of them",
    )
    sim.add_argument("--day", metavar="FIELD_DAY.yaml", help="run this saved day (all of it)")
    sim.add_argument("--faults", default=None, help="inject the faults of FAULTS.yaml")
    sim.add_argument(
        "--stop-timeout",
        type=float,
        default=STOP_TIMEOUT_S,
        metavar="S",
        help=f"s a node has to stop after SIGINT before SIGKILL ({STOP_TIMEOUT_S:g})",
    )
    return parser


def day_of(args: argparse.Namespace) -> FieldDay:
    """The day of ``lbl launch sim``'s parsed arguments.

    Raises:
        LblError: an unreadable day file, or a Seaglider record too short.
    """
    if args.day is not None:
        return load_field_day(args.day)
    minutes = _DEFAULT_MINUTES if args.minutes is None else args.minutes
    seed = 0 if args.seed is None else args.seed
    return field_day_from_args(minutes / 60.0, 1, args.eng or (), seed)


def main(argv: Sequence[str] | None = None) -> int:
    """``lbl launch sim ...``; returns the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args and args[0] in NODE_MODULES:
        return node_main(args)
    parser = _parser()
    parsed = parser.parse_args(args)
    if parsed.minutes is not None and not parsed.minutes > 0:
        parser.error("--minutes must be > 0")
    if not parsed.stop_timeout > 0:
        parser.error("--stop-timeout must be > 0")
    if parsed.day is not None and (parsed.minutes, parsed.seed, parsed.eng) != (None, None, None):
        parser.error("--day sets the length, the seed and the glider: no --minutes/--seed/--eng")
    try:
        day = day_of(parsed)
    except LblError as err:
        print(f"{_PROG}: {err}", file=sys.stderr)
        return 2
    return launch_sim(day, parsed.out, parsed.faults, stop_timeout_s=parsed.stop_timeout)


if __name__ == "__main__":
    sys.exit(main())
