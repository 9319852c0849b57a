"""``lbl estimate``: filter and smooth logged ranges offline (CSV in, CSV/JSON/PNG out).

    lbl estimate --ranges R.csv --attitude A.csv [--config C.yaml] --out DIR [--plot]
                 [--truth T.csv] [--fixes F.csv] [--tat S] [--sound-speed M_S] [--force]
    lbl estimate --ranges R.csv --attitude PATH... [--glider-clock-offset S]
                 [--magnetic-variation DEG] --out DIR ...
    lbl estimate --print-config

``--attitude`` takes an attitude CSV or, in its place, the glider's own dive files (files or
folders: ``.eng`` + ``.log`` pairs and/or ``.nc``, any number of dives;
:func:`lbl_estimator.glider_dives.read_glider_files`), their times on UTC once the glider
clock's lead (``--glider-clock-offset``) is taken off, their compass turned to true north with
each dive's variation from its files (else ``--magnetic-variation``); files whose samples do not
overlap the pings stop it with one line saying both spans.

Input formats: :mod:`lbl_estimator.readers.csv_logs`; configuration: ``default_config.yaml``;
outputs: :mod:`lbl_estimator.outputs`. DIR is written atomically and never over an input:
an existing DIR is refused unless ``--force``, and then replaced only when it holds nothing
but an earlier ``lbl estimate`` output and only when the new result is complete. Any error
(malformed input, bad configuration, a refused DIR, missing matplotlib, no fix to start the
filter) prints one line to stderr and exits with status 2, leaving DIR untouched; a warning
repeated (a degenerate geometry on every cycle) is printed once with its count.
The estimator's modules (numpy, yaml) are imported only once the arguments are parsed:
``--help`` prints at once.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lbl_estimator.errors import LblError, exit_status
from lbl_estimator.readers.csv_columns import (
    ATTITUDE_COLUMNS,
    ATTITUDE_OPTIONAL_COLUMNS,
    PING_COLUMNS,
    PING_OPTIONAL_COLUMNS,
    POSITION_FIX_COLUMNS,
    TRUTH_COLUMNS,
)
from lbl_estimator.types import AttitudeSample, Ping

__all__ = ["main", "summary_text"]

#: The command's name (outputs.ESTIMATE_COMMAND, which marks its output folders; written out
#: here because importing outputs loads numpy, and --help must not).
_PROG = "lbl estimate"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Static LS fixes, hybrid EKF and RTS smoother from logged LBL pings "
        "(Techy, Morgansen, Woolsey 2010).",
        epilog="Writes DIR/filter.csv, smoothed.csv, fixes.csv, summary.json (and PNGs with "
        "--plot) through a temporary sibling folder: an existing DIR is refused unless --force, "
        "and replaced only on success and only if lbl estimate wrote it; DIR may not be or hold "
        "an input. Errors: one line on stderr, exit status 2.",
    )
    files = (
        ("--ranges", "R.csv", "pings CSV: " + ",".join(PING_COLUMNS) + " [,"
         + ",".join(PING_OPTIONAL_COLUMNS) + "] (empty rtt_s: no reply)"),
        ("--config", "C.yaml", "YAML configuration (see --print-config)"),
        ("--out", "DIR", "output folder (written atomically)"),
        ("--truth", "T.csv", "reference CSV: " + ",".join(TRUTH_COLUMNS)),
        ("--fixes", "F.csv", "position fixes CSV (surface GPS, array frame): "
         + ",".join(POSITION_FIX_COLUMNS) + "; used as measurements unless "
         "position_fixes.use is false, and held out per surfacing for the surfacing check"),
    )  # fmt: skip
    for flag, metavar, text in files:
        parser.add_argument(flag, type=Path, metavar=metavar, help=text)
    parser.add_argument(
        "--attitude",
        type=Path,
        nargs="+",
        metavar="A.csv|PATH",
        help="attitude CSV: "
        + ",".join(ATTITUDE_COLUMNS)
        + " [,"
        + ",".join(ATTITUDE_OPTIONAL_COLUMNS)
        + "], or the glider's dive files or folders "
        "(.eng + .log, .nc)",
    )
    parser.add_argument(
        "--glider-clock-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="dive files: how far the glider's clock was ahead of UTC, s (0)",
    )
    parser.add_argument(
        "--magnetic-variation", type=float, default=None, metavar="DEG",
        help="dive files: magnetic variation, deg east, for dives whose files carry none",
    )  # fmt: skip
    parser.add_argument("--plot", action="store_true", help="also write PNG figures")
    parser.add_argument("--tat", type=float, metavar="S", help="turn-around time, s")
    parser.add_argument(
        "--sound-speed", type=float, metavar="M_S", help="constant sound speed, m/s"
    )
    parser.add_argument(
        "--force", action="store_true", help="replace an earlier lbl estimate output at --out"
    )
    parser.add_argument(
        "--print-config", action="store_true", help="print the documented defaults and exit"
    )
    return parser


def _format(value: float | None, unit: str) -> str:
    return "n/a" if value is None else f"{value:.2f} {unit}"


def summary_text(summary: dict[str, Any]) -> str:
    """A few human-readable lines from ``summary.json``'s content."""
    from lbl_estimator.pipeline import smoothed_by_batch  # noqa: PLC0415 (as in _run)

    rejected = {k: v for k, v in summary["ranges_rejected"].items() if v}
    reasons = ", ".join(f"{k} {v}" for k, v in rejected.items()) or "none"
    final = summary["final_smoothed"]
    lines = [
        f"pings {summary['pings_total']} (no response {summary['no_response']}): "
        f"ranges used {summary['ranges_used']}, rejected {summary['ranges_rejected_total']} "
        f"({reasons})",
        f"static fixes {summary['fixes']}, filter epochs {summary['epochs']}, "
        f"runtime {summary['runtime_s']:.2f} s",
        f"final smoothed: speed {final['speed_mps']:.3f} m/s, current north "
        f"{final['current_north_mps']:.3f} m/s, east {final['current_east_mps']:.3f} m/s",
    ]
    check = summary.get("surfacing_check")
    if check is not None:
        lines.append(
            f"surfacing check: {check['checked']} surfacings held out, median distance "
            f"{_format(check['median_distance_m'], 'm')}"
        )
    truth = summary.get("truth")
    if truth is not None:
        lines.append(
            f"RMSE vs truth: fixes {_format(truth['rmse_fixes_m'], 'm')}, "
            f"EKF {_format(truth['rmse_filter_m'], 'm')}, "
            f"{'batch' if smoothed_by_batch(summary) else 'EKF+RTS'} "
            f"{_format(truth['rmse_smoother_m'], 'm')}"
        )
    return "\n".join(lines)


def _attitude(
    args: argparse.Namespace, pings: Sequence[Ping]
) -> tuple[Sequence[AttitudeSample], tuple[tuple[float, float], ...]]:
    """The attitude CSV, or the glider's dive files on the pings' time line; and the dives'
    flying spans (UTC s; none from a CSV): between them the glider is at the surface."""
    from lbl_estimator.readers.csv_logs import read_attitude  # noqa: PLC0415 (as in _run)

    paths: list[Path] = args.attitude
    if len(paths) == 1 and paths[0].suffix.lower() == ".csv":
        return read_attitude(paths[0]), ()
    # the dive-file readers only for dive files (~70 ms of start-up here for a CSV otherwise)
    from lbl_estimator.glider_dives import coverage_problem, read_glider_files  # noqa: PLC0415

    record = read_glider_files(
        paths,
        clock_offset_s=args.glider_clock_offset,
        magnetic_variation_deg=args.magnetic_variation,
    )
    if pings:
        times = [ping.time_s for ping in pings]
        problem = coverage_problem(record, min(times), max(times))
        if problem is not None:
            raise LblError(f"--attitude {' '.join(str(p) for p in paths)}: {problem}")
    return record.attitude, tuple(record.flying_span_s(dive) for dive in record.dives)


def _run(args: argparse.Namespace) -> None:
    # Start-up: the estimator's modules (numpy, yaml) load only for a run, not for --help.
    from lbl_estimator.config import load_config, with_overrides  # noqa: PLC0415
    from lbl_estimator.outputs import check_output_folder, write_result  # noqa: PLC0415
    from lbl_estimator.pipeline import estimate, surfacing_summary  # noqa: PLC0415
    from lbl_estimator.plots import require_matplotlib  # noqa: PLC0415
    from lbl_estimator.readers.csv_logs import (  # noqa: PLC0415
        read_pings,
        read_position_fixes,
        read_truth,
    )

    inputs = [args.ranges, *(args.attitude or []), args.config, args.truth, args.fixes]
    check_output_folder(args.out, inputs, command=_PROG, force=args.force)
    if args.plot:
        require_matplotlib()
    config = with_overrides(
        load_config(args.config), tat_s=args.tat, sound_speed_mps=args.sound_speed
    )
    inputs += [config.sound_speed.ctd_path, config.sound_speed.svp_path]
    pings = read_pings(args.ranges)
    attitude, spans = _attitude(args, pings)
    truth = None if args.truth is None else read_truth(args.truth)
    fixes = () if args.fixes is None else read_position_fixes(args.fixes)
    result = estimate(pings, attitude, config, truth, fixes, dive_spans_s=spans)
    if fixes:
        assert result.config is not None
        result.summary["surfacing_check"] = surfacing_summary(
            pings, attitude, fixes, result.config, dive_spans_s=spans
        )
    write_result(result, args.out, plot=args.plot, force=args.force, inputs=inputs)
    print(summary_text(result.summary))
    print(f"wrote {args.out}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lbl estimate``; returns the exit status (0 ok, 2 on any error)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.print_config:
        from lbl_estimator.config import default_config_text  # noqa: PLC0415 (as in _run)

        print(default_config_text(), end="")
        return 0
    missing = [f"--{name}" for name in ("ranges", "attitude", "out") if getattr(args, name) is None]
    if missing:
        parser.error(f"the following arguments are required: {', '.join(missing)}")
    return exit_status(_PROG, lambda: _run(args))


if __name__ == "__main__":
    sys.exit(main())
