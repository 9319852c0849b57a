"""Room: the command line. ``lbl``: one entry point whose subcommands live in their own modules.

Each subcommand module exposes ``main(argv: list[str] | None) -> int`` with its own argparse
parser, and is imported only when its subcommand runs, so ``lbl estimate`` never loads ROS.
Warnings of the library code that no command sends elsewhere are printed on stderr with the
command's name (``lbl smooth: WARNING: ...``).

A reader that closes the standard output early (``lbl estimate ... | head -1``) ends the command
quietly with status 141, 128 + SIGPIPE: what the shell reports for a tool the signal ends
(``yes | head -1``), so a pipeline under ``set -o pipefail`` sees the same as for any Unix tool,
and a script can tell "the output was cut" from success. The exception unwinds the command's
cleanup on the way, so an output folder or file staged when the pipe closed is removed, never
left in place as if complete (they are renamed into place only once written).
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import sys

__all__ = ["COMMANDS", "EXIT_READER_CLOSED", "main"]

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

#: Exit status when the reader of the standard output closed it before the command was done.
EXIT_READER_CLOSED = 128 + signal.SIGPIPE


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: lbl COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in sorted(COMMANDS.items())]
    lines += ["", "Run 'lbl COMMAND --help' for the options of one command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``lbl COMMAND ...`` to the command's module; returns the exit status
    (:data:`EXIT_READER_CLOSED`, nothing said, when the standard output's reader closed it)."""
    try:
        try:
            return _dispatch(sys.argv[1:] if argv is None else argv)
        finally:
            sys.stdout.flush()  # the buffered rest, while a closed reader can still be caught
    except BrokenPipeError:
        # what is still buffered goes nowhere, instead of failing again at the interpreter's exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_READER_CLOSED


def _dispatch(args: list[str]) -> int:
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
