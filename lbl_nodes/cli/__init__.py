"""Room: the command line. ``lbl``: one entry point whose subcommands live in their own modules.

Each subcommand module exposes ``main(argv: list[str] | None) -> int`` with its own argparse
parser, and is imported only when its subcommand runs, so ``lbl estimate`` never loads ROS.
Warnings of the library code that no command sends elsewhere are printed on stderr with the
command's name (``lbl smooth: WARNING: ...``).
"""

from __future__ import annotations

import importlib
import logging
import sys

__all__ = ["COMMANDS", "main"]

#: subcommand -> (module path, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "bag": ("lbl_nodes.bagfiles.recover", "recover|check: salvage a cut MCAP bag, diagnose one"),
    "calibrate": ("lbl_estimator.calibrate_cli", "rtt|compass: TAT, sound speed, noise variances"),
    "estimate": ("lbl_estimator.offline_cli", "filter and smooth logged ranges (CSV in, CSV out)"),
    "field-day": (
        "lbl_nodes.cli.field_day",
        "a simulated day through the node graph, in one process",
    ),
    "launch": (
        "lbl_nodes.cli.launch",
        "launch sim: the simulated node graph, one process per node",
    ),
    "merge": ("lbl_nodes.bagfiles.merge", "merge bags of several laptops into one bag"),
    "monitor": ("lbl_nodes.monitor", "live terminal view of the nodes, ranges and position"),
    "node": ("lbl_nodes.cli.node", "node NAME --config F: run one ROS 2 node (e.g. ranging)"),
    "plan": ("lbl_estimator.plan_cli", "beacon geometry: figure of merit, coverage, added buoy"),
    "report": ("lbl_nodes.report.html", "one HTML page of a recorded day (figures, table)"),
    "replay": ("lbl_nodes.replay", "re-run a bag through a live estimator node into a new bag"),
    "smooth": ("lbl_nodes.bagfiles.smooth", "EKF + RTS smoother on a bag: CSV and a smoothed bag"),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: lbl COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in sorted(COMMANDS.items())]
    lines += ["", "Run 'lbl COMMAND --help' for the options of one command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``lbl COMMAND ...`` to the command's module; returns the exit status."""
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"lbl: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    if logging.lastResort is not None:  # the handler of records no handler takes
        logging.lastResort.setFormatter(
            logging.Formatter(f"lbl {name}: %(levelname)s: %(message)s")
        )
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
