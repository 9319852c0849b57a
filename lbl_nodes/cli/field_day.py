"""Room: the command line. ``lbl field-day``: a whole simulated field day through the real node
graph, in one process.

    lbl field-day [--hours H] [--dives N] [--glider-log DIVE...] [--seed S] [--live-attitude]
                  --out DIR [--force]

The day is :class:`lbl_nodes.harness.day.FieldDay` (the report's Port Susan setting). Length:
``--dives N`` dive cycles (default 3); ``--hours H`` sets the length instead (the glider keeps
diving as long as the day lasts). With ``--glider-log`` the glider flies real Seaglider dives
(``.eng`` with its ``.log`` beside it, the basestation's ``.nc``, or folders of them; several
dives are joined in time order) and the day lasts as long as the record (or ``--hours``, if
shorter). It runs in this process (:func:`lbl_nodes.harness.in_process.run_field_day`; outputs
in DIR: the bag, ``glider/`` (the glider's dive files, written at each surfacing: under water
it is silent unless ``--live-attitude``), ``report/report.html`` and ``summary.json`` (from the
bag and ``glider/``, as a field team would post-process the day), ``config/``, ``logs/``); DIR
follows the output rule of :mod:`lbl_estimator.outputs` (never an input; ``--force`` replaces
only an earlier ``lbl field-day`` output). On a terminal, a progress line on stderr shows
simulated time, pings and the current estimate (not in a pipe or a log file); the summary
(pings, rejections by reason, RMSE of the live EKF and of the post-dive smoother against the
truth, wall time, speed-up) is printed at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from lbl_estimator.errors import LblError, one_line
from lbl_estimator.outputs import clear_output_folder, mark_output_folder
from lbl_nodes.harness.day import field_day_from_args
from lbl_nodes.harness.in_process import run_field_day
from lbl_nodes.harness.launch import launch_sim
from lbl_nodes.report.field_day import summary_text
from sim.scenario import FieldDay

__all__ = ["day_of", "main"]

_PROG = "lbl field-day"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="A simulated field day through the whole node graph, in one process.",
        epilog="Length: --dives N dive cycles of 50 min + 10 min at the surface (default 3); "
        "--hours H sets the length instead (the glider keeps diving). With --glider-log the "
        "day lasts as long as the record of its dives, or --hours if shorter. Errors: one line "
        "on stderr, exit status 2.",
    )
    parser.add_argument("--hours", type=float, default=None, help="simulated hours")
    parser.add_argument("--dives", type=int, default=3, help="dive cycles (3)")
    parser.add_argument(
        "--glider-log",
        nargs="+",
        default=[],
        metavar="DIVE",
        help="fly real Seaglider dives: .eng (its .log beside it), .nc, or folders of them",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation (0)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR")
    parser.add_argument("--no-report", action="store_true", help="skip the HTML report")
    parser.add_argument(
        "--live-attitude",
        action="store_true",
        help="the glider publishes its attitude live under water (no real glider can); by "
        "default it is silent and writes its dive files into DIR/glider/ at each surfacing",
    )
    parser.add_argument(
        "--faults",
        metavar="FAULTS.yaml",
        help="inject the faults of FAULTS.yaml: runs the same day as the multi-process graph "
        "of 'lbl launch sim --faults' (kill -9 needs separate processes); writes its outputs "
        "and fault table to DIR (no HTML report)",
    )
    return parser


def day_of(args: argparse.Namespace) -> FieldDay:
    """The day of ``lbl field-day``'s parsed arguments (the same with ``--faults``)."""
    day = field_day_from_args(args.hours, args.dives, args.glider_log, args.seed)
    return dataclasses.replace(day, glider_live_attitude=args.live_attitude)


def main(argv: list[str] | None = None) -> int:
    """``lbl field-day``; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.hours is not None and not args.hours > 0:
        print(f"{_PROG}: --hours must be > 0", file=sys.stderr)
        return 2
    if args.dives < 1:
        print(f"{_PROG}: --dives must be >= 1", file=sys.stderr)
        return 2
    out: Path = args.out
    inputs = (*args.glider_log, args.faults)
    ours = False  # whether DIR is this run's to mark at the end
    try:
        clear_output_folder(out, inputs, command=_PROG, force=args.force)
        ours = True
        day = day_of(args)
        if args.hours is not None and not args.glider_log and args.dives != 3:
            print(f"{_PROG}: --hours sets the length; --dives {args.dives} is ignored")
        if args.faults is not None:
            return launch_sim(day, out, args.faults)
        progress = sys.stderr if sys.stderr.isatty() else None
        summary = run_field_day(day, out, progress=progress, report=not args.no_report)
    except LblError as err:
        print(f"\n{_PROG}: {one_line(str(err))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\n{_PROG}: interrupted; the bag in {out / 'bag'} is closed", file=sys.stderr)
        return 130
    finally:
        if ours and out.is_dir():  # all of it this run's, even cut short
            mark_output_folder(out, _PROG)
    print(summary_text(summary))
    print(f"wrote {out / 'bag'}/, {out / 'report' / 'report.html'}, {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
