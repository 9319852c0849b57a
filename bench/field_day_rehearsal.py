"""The simulated day as the rehearsal of a real one (issue 10): accuracy of the live track from
ranges alone and of the post-dive track from the laptops' bags and the glider's files.

Runs the ``make demo`` day (1 hour, seed 0: the Port Susan profile, one 50-minute dive to
100 m; the glider silent under water, its dive files written at the surfacing), cuts the three
laptops' bags (each node's ranges and diagnostics only) out of the day's bag, merges them and
smooths them with the glider's files and the day's estimator configuration (its CTD cast:
``lbl merge`` + ``lbl smooth --glider --config``), and prints
against the simulated truth, while the glider is deeper than 20 m by its files' depth:

- post-dive RMSE (EKF + RTS smoother; target at most 0.5 m);
- the live estimator's RMSE from ranges alone (its ``/lbl/pose``), and over every pose;
- the surfacing check's median (target at most 3 m; ``surfacing_check`` in ``summary.json``:
  each surfacing's GPS fix against the track computed without that surfacing's fixes), and
  each check, with the track's and the fix's own distance from the truth at the fix.

    python bench/field_day_rehearsal.py [--hours 1] [--seed 0] [--out out/bench_rehearsal]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from lbl_estimator.types import StateIndex
from lbl_nodes.bagfiles.glider_files import GliderFiles
from lbl_nodes.bagfiles.laptops import laptop_bags
from lbl_nodes.bagfiles.merge import merge_bags
from lbl_nodes.bagfiles.read import RecordedDay, read_day
from lbl_nodes.bagfiles.smooth import smooth_bag
from lbl_nodes.harness.day import ESTIMATOR_FILE, GLIDER_FILES_DIR, NODE_IDS
from lbl_nodes.harness.in_process import run_field_day
from lbl_nodes.report.field_day import track_rmse_m
from sim.scenario import FieldDay

TARGET_POST_DIVE_M = 0.5
TARGET_SURFACING_M = 3.0


def _metres(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f} m"


def _off_truth(
    day: RecordedDay, time_s: float, north_m: float | None, east_m: float | None
) -> float | None:
    """Horizontal distance of a position at ``time_s`` from the simulated truth, m."""
    if day.truth is None or north_m is None or east_m is None:
        return None
    truth = day.truth
    true_north = np.interp(time_s, truth.time_s, truth.north_m)
    return float(
        np.hypot(north_m - true_north, east_m - np.interp(time_s, truth.time_s, truth.east_m))
    )


def main(argv: list[str] | None = None) -> int:
    """Run the rehearsal and print its figures; 1 if a target is missed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/bench_rehearsal"))
    args = parser.parse_args(argv)
    out: Path = args.out
    shutil.rmtree(out, ignore_errors=True)
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"{args.hours:g}-hour day, seed {args.seed} (load average before: {load})")
    run_field_day(FieldDay(args.hours * 3600.0, args.seed), out / "day", report=False)
    laptops = laptop_bags(out / "day" / "bag", out / "laptops", NODE_IDS)
    merge_bags(laptops, out / "merged")
    glider = GliderFiles((str(out / "day" / GLIDER_FILES_DIR),))
    config = out / "day" / "config" / ESTIMATOR_FILE  # the day's own (its sound-speed cast)
    result = smooth_bag(out / "merged", out / "post_dive", config, glider=glider)

    day, _ = glider.attach(read_day(out / "day" / "bag"))  # truth and the files' depth
    smoothed = result.smoothed
    north, east = smoothed.x[:, StateIndex.NORTH], smoothed.x[:, StateIndex.EAST]
    post_dive = track_rmse_m(day, smoothed.time_s, north, east, deep=True)
    live_deep = live_all = None
    if day.pose is not None:
        pose = (day.pose.time_s, day.pose.north_m, day.pose.east_m)
        live_deep = track_rmse_m(day, *pose, deep=True)
        live_all = track_rmse_m(day, *pose, deep=False)
    check = result.summary.get("surfacing_check") or {}
    surfacing = check.get("median_distance_m")

    print(f"  laptops' bags  {', '.join(p.name for p in laptops)} merged, + {len(day.attitude)} "
          f"glider samples from {glider.paths[0]}")  # fmt: skip
    print(f"  post-dive RMSE deeper than 20 m   {_metres(post_dive)}  (target <= "
          f"{TARGET_POST_DIVE_M} m)")  # fmt: skip
    print(f"  live, ranges only, deeper than 20 m {_metres(live_deep)}; all poses "
          f"{_metres(live_all)}")  # fmt: skip
    print(f"  surfacing check median {_metres(surfacing)} (target <= {TARGET_SURFACING_M} m), "
          f"surfacings checked: {check.get('checked', 0)}")  # fmt: skip
    for row in check.get("checks", ()):
        track, fix = _metres(row["sigma_m"]), _metres(row["fix_sigma_m"])
        track_off = _off_truth(day, row["time_s"], row["north_m"], row["east_m"])
        fix_off = _off_truth(day, row["time_s"], row["fix_north_m"], row["fix_east_m"])
        print(f"    fix at {row['time_s']:.0f} s: {_metres(row['distance_m'])} from the track "
              f"(sigma: track {track}, fix {fix}); from the truth: the track "
              f"{_metres(track_off)}, the fix {_metres(fix_off)}")  # fmt: skip
    missed = post_dive is None or post_dive > TARGET_POST_DIVE_M
    missed |= surfacing is None or surfacing > TARGET_SURFACING_M
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
