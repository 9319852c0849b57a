"""Speed of ``lbl field-day``: wall time and × real time of simulated days, and ``lbl smooth``.

Targets (2-core machine): an 8-hour day through the real node graph in at most 60 s of wall time
(≥ 480× real time), and within 4.5× the wall time of ``bench/filter_speed.py``'s Euler reference
filter over 8 h, timed in the same run (issue 13; the ratio is what travels between machines and
loads); ``lbl smooth`` on that day's bag in at most 5 s. Runs a 1-hour and an 8-hour default day
(``lbl_nodes.harness.in_process``, no HTML report), prints for each the load average before it
(the machine is shared: a loaded machine gives a slower figure), the wall time and the CPU time
of the stepping (of both processes, all their threads: the estimator and the recorder run in a
second one), the wall time of the whole run (start-up, stepping, closing, reading the bag and
smoothing for the summary), × real time, and where the stepping time went by component (the
master's own wall-time counters: each kind of participant, deferred pings, drains (handing
over to the estimator and recorder, and waiting for them), the rest is the stepping itself);
times the Euler reference (wall and CPU) before the days and after them and prints each day's
ratio to their mean over the same simulated time, and times ``lbl smooth`` on the last bag.
``--profile H`` also runs an H-hour day under cProfile (the master's process) and prints its
most expensive functions.

    python bench/field_day_speed.py [--hours 1 8] [--out out/bench_field_day] [--profile 2]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from filter_speed import EIGHT_HOURS_S, EulerTiming, euler_reference

from lbl_nodes.bagfiles.smooth import main as smooth_main
from lbl_nodes.harness.in_process import run_field_day, run_graph
from sim.scenario import FieldDay

TARGET_8H_WALL_S = 60.0
#: Goal: the stepping of a day at most this many times the Euler reference over the same time.
TARGET_EULER_RATIO = 4.5
TARGET_SMOOTH_S = 5.0

#: Labels of the components: what each participant kind does in its steps.
_KINDS = {
    "ranging": "ranging nodes (read + parse GPS and deck box)",
    "gps_emulator": "GPS emulators (NMEA bursts)",
    "deck_box_emulator": "deck-box emulators",
    "glider": "glider (trajectory, publishing)",
    "rest": "stepping itself (clocks, acks, the master)",
}


def _day(hours: float) -> FieldDay:
    return FieldDay(hours * 3600.0)


def _breakdown(summary: dict[str, Any]) -> None:
    total = summary["graph_wall_s"]
    components = summary["component_wall_s"]
    rest = total - sum(components.values())
    for name, seconds in [*sorted(components.items(), key=lambda c: -c[1]), ("rest", rest)]:
        print(f"    {_KINDS.get(name, name):<50} {seconds:6.2f} s  {100 * seconds / total:4.0f} %")


def _load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def _run(hours: float, out: Path) -> dict[str, Any]:
    shutil.rmtree(out, ignore_errors=True)
    load = _load()
    summary = run_field_day(_day(hours), out, report=False)
    simulated, rmse = summary["simulated_s"], summary["rmse_m"]
    print(
        f"{hours:g} h day (load average before: {load}): "
        f"stepping {summary['graph_wall_s']:.1f} s wall, {summary['graph_cpu_s']:.1f} s CPU "
        f"({summary['speedup_graph']:.0f}x real time, {summary['steps']} steps, "
        f"{summary['executor_drains']} executor drains); whole run {summary['wall_s']:.1f} s "
        f"({simulated / summary['wall_s']:.0f}x)\n  RMSE below 20 m: EKF "
        f"{rmse['ekf_below_20m']:.2f} m, smoother {rmse['smoother_below_20m']:.2f} m; all day: "
        f"EKF {rmse['ekf']:.2f} m, smoother {rmse['smoother']:.2f} m"
    )
    if hours == 8.0:
        verdict = "meets" if summary["graph_wall_s"] <= TARGET_8H_WALL_S else "MISSES"
        print(f"  {verdict} the 8 h target of {TARGET_8H_WALL_S:.0f} s wall")
    print("  stepping wall time by component:")
    _breakdown(summary)
    return summary


def _euler_ratios(days: dict[float, dict[str, Any]], euler_before: EulerTiming) -> None:
    """Time the Euler reference again and print each day's stepping against the mean of that
    and ``euler_before`` (timed before the days), over the same simulated time."""
    load = _load()
    euler = euler_before.mean_with(euler_reference())
    print(
        f"Euler reference filter (bench/filter_speed.py; the mean of before the days and after "
        f"them, load average before the second: {load}): {euler.wall_8h_s:.1f} s wall, "
        f"{euler.cpu_8h_s:.1f} s CPU over 8 h (before: {euler_before.cpu_8h_s:.1f} s CPU; "
        f"scaled from {euler.measurements} measurements)"
    )
    for hours, summary in days.items():
        share = 3600.0 * hours / EIGHT_HOURS_S
        wall = summary["graph_wall_s"] / (euler.wall_8h_s * share)
        cpu = summary["graph_cpu_s"] / (euler.cpu_8h_s * share)
        verdict = "meets" if wall <= TARGET_EULER_RATIO else "MISSES"
        print(
            f"  {hours:g} h day / Euler reference over {hours:g} h: {wall:.2f}x wall "
            f"({verdict} {TARGET_EULER_RATIO}x), {cpu:.2f}x CPU"
        )


def _smooth(bag: Path, out: Path) -> None:
    """``lbl smooth`` of the day's bag with the glider's files, as a field team runs it (the
    simulated glider is silent under water: its attitude is only in its files)."""
    glider = bag.parent / "glider"
    started = time.perf_counter()
    status = smooth_main([str(bag), "--glider", str(glider), "--out", str(out), "--force"])
    wall_s = time.perf_counter() - started
    verdict = "meets" if wall_s <= TARGET_SMOOTH_S and status == 0 else "MISSES"
    print(f"lbl smooth on {bag}: {wall_s:.2f} s (status {status}; {verdict} {TARGET_SMOOTH_S} s)")


def _profile(hours: float, out: Path) -> None:
    shutil.rmtree(out, ignore_errors=True)
    (out / "config").mkdir(parents=True)
    profiler = cProfile.Profile()
    profiler.enable()
    run = run_graph(_day(hours), out)
    profiler.disable()
    print(f"{hours:g} h day under cProfile: stepping {run.wall_s:.1f} s; most expensive functions:")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(20)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hours", type=float, nargs="+", default=[1.0, 8.0])
    parser.add_argument("--out", type=Path, default=Path("out/bench_field_day"))
    parser.add_argument("--profile", type=float, metavar="H", help="profile an H-hour day too")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 99))
    euler_before = euler_reference()
    days = {hours: _run(hours, args.out / f"{hours:g}h") for hours in args.hours}
    if days:
        _euler_ratios(days, euler_before)
        _smooth(args.out / f"{args.hours[-1]:g}h" / "bag", args.out / "smoothed")
    if args.profile:
        _profile(args.profile, args.out / "profile")
    return 0


if __name__ == "__main__":
    sys.exit(main())
