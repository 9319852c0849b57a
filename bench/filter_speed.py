"""Speed of the EKF + RTS smoother on an 8-hour, three-beacon record (target: < 1 s, one core).

The record is the report's Section 5 scenario stretched to 8 h: 7,200 ranges every 4 s and
7,200 compass readings. Filter and smoother are timed together (best of ``--repeat`` runs).
For comparison, a straightforward loop that Euler-integrates eqs. 17-18 (mean, covariance and
transition) in 50 ms steps runs on a 1 h record and is scaled to 8 h.

The same record is then written as CSV and run through the ``lbl estimate`` command in a fresh
interpreter (start-up, reading, the static-fix check of every cycle, filter, smoother, static
fixes, writing; the default configuration but a listening window of 60 s, since over 8 h the
scenario's current carries the glider kilometres from the beacons and the default 4 s window
would reject more than half of the replies), and its wall and CPU time are compared with the
Euler reference's, both from this one run (issue 11: at least 14x); the reference is timed
just before and just after the command, and their mean is the one compared.

Run: ``.venv/bin/python bench/filter_speed.py [--repeat 5] [--euler-minutes 60]``
"""

from __future__ import annotations

import argparse
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from lbl_estimator import ekf
from lbl_estimator.config import EstimatorConfig, with_settings
from lbl_estimator.ekf import FilterState
from lbl_estimator.smoother import rts_smooth
from lbl_estimator.supervisor import TrackSupervisor
from sim.section5 import Section5Config, Section5Run, filter_config, simulate, write_csv

EIGHT_HOURS_S = 8 * 3600.0


def _events(run) -> list[tuple[float, int, object]]:
    items = [(r.time_s, 0, r) for r in run.ranges] + [(a.time_s, 1, a) for a in run.attitude]
    return sorted(items, key=lambda item: item[:2])


def _filter_and_smooth(events, config: EstimatorConfig) -> tuple[float, float, int]:
    """Seconds for the filter, seconds for the smoother, number of epochs smoothed."""
    start = time.perf_counter()
    track = TrackSupervisor(config)
    for _, kind, item in events:
        if kind == 0:
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
    history = track.history()
    middle = time.perf_counter()
    rts_smooth(history)
    end = time.perf_counter()
    return middle - start, end - middle, len(history.time_s)


def _euler_predict(
    state: FilterState, time_s: float, w: np.ndarray, step_s: float
) -> tuple[FilterState, np.ndarray]:
    """Eqs. 17-19 by forward Euler in steps of ``step_s`` (the approach being replaced)."""
    x, P, phi = state.x.copy(), state.P, np.eye(len(state.x))
    n = max(1, math.ceil((time_s - state.time_s) / step_s))
    h = (time_s - state.time_s) / n
    for _ in range(n):
        s, c = math.sin(x[2]), math.cos(x[2])
        a = np.zeros((6, 6))
        a[0, 2], a[0, 3], a[0, 4] = -x[3] * s, c, 1.0
        a[1, 2], a[1, 3], a[1, 5] = x[3] * c, s, 1.0
        P = P + h * (a @ P + P @ a.T + w)
        phi = phi + h * (a @ phi)
        x[0] += h * (x[3] * c + x[4])
        x[1] += h * (x[3] * s + x[5])
    x[2] = ekf.wrap_angle(x[2])
    return FilterState(time_s, x, P), phi


def _euler_filter(events, config: EstimatorConfig, step_s: float) -> tuple[float, float, int]:
    """Wall seconds, CPU seconds and number of measurements for the Euler reference loop."""
    w = np.diag(config.noise.process_noise_psd)
    gate = ekf.gate_threshold(config.gates.innovation_gate_probability)
    track = TrackSupervisor(config)  # only to initialise exactly as the real filter does
    index = 0
    while not track.initialised:
        _, kind, item = events[index]
        if kind == 0:
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
        index += 1
    state = track.state
    assert state is not None  # the record's first ranges started the filter
    start, start_cpu = time.perf_counter(), time.process_time()
    for time_s, kind, item in events[index:]:
        prior, _ = _euler_predict(state, time_s, w, step_s)
        if kind == 0:
            result = ekf.update_range(prior, item, gate)
        else:
            result = ekf.update_heading(prior, item.heading_rad, config.noise.heading_variance_rad2)
        if result.accepted:
            state = result.state
    return time.perf_counter() - start, time.process_time() - start_cpu, len(events) - index


class EulerTiming(NamedTuple):
    """The Euler reference filter on a short record: wall and CPU seconds, the measurements
    it filtered, and the wall and CPU seconds scaled to the 8-hour record."""

    wall_s: float
    cpu_s: float
    measurements: int
    wall_8h_s: float
    cpu_8h_s: float

    def mean_with(self, other: EulerTiming) -> EulerTiming:
        """The mean of this timing and ``other`` (the reference timed before and after what it
        is compared with: the machine's speed drifts by tens of per cent within minutes)."""
        return EulerTiming(
            (self.wall_s + other.wall_s) / 2.0,
            (self.cpu_s + other.cpu_s) / 2.0,
            self.measurements,
            (self.wall_8h_s + other.wall_8h_s) / 2.0,
            (self.cpu_8h_s + other.cpu_8h_s) / 2.0,
        )


def euler_reference(minutes: float = 60.0, step_s: float = 0.05) -> EulerTiming:
    """Time the Euler reference filter (``step_s`` steps) on a ``minutes`` record of the same
    scenario and scale it to the 8-hour record (the same measurements per second)."""
    short = _events(simulate(Section5Config(duration_s=60.0 * minutes), seed=0))
    wall_s, cpu_s, n_short = _euler_filter(short, filter_config(), step_s)
    scale = len(short) * (EIGHT_HOURS_S / (60.0 * minutes)) / n_short
    return EulerTiming(wall_s, cpu_s, n_short, wall_s * scale, cpu_s * scale)


def _children_cpu_s() -> float:
    """User + system CPU of the finished child processes so far, s."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def estimate_command(run: Section5Run) -> tuple[float, float]:
    """Wall and CPU seconds of ``lbl estimate`` on ``run`` written as CSV (a fresh interpreter,
    the default configuration with a 60 s window, outputs written into a temporary folder)."""
    with tempfile.TemporaryDirectory() as folder:
        paths = write_csv(run, Path(folder) / "inputs")
        config = Path(folder) / "inputs" / "config.yaml"
        config.write_text("gates:\n  window_s: 60.0\n", encoding="utf-8")
        command = [sys.executable, "-m", "lbl_nodes.cli", "estimate", "--config", str(config)]
        command += ["--ranges", str(paths["ranges"]), "--attitude", str(paths["attitude"])]
        command += ["--out", str(Path(folder) / "result")]
        cpu_before, wall_before = _children_cpu_s(), time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        return time.perf_counter() - wall_before, _children_cpu_s() - cpu_before


def main(argv: list[str] | None = None) -> int:
    """Print the timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs (best is reported)")
    parser.add_argument("--euler-minutes", type=float, default=60.0, help="Euler record length")
    parser.add_argument("--euler-step", type=float, default=0.05, help="Euler step, s")
    args = parser.parse_args(argv)
    config = filter_config()

    run = simulate(Section5Config(duration_s=EIGHT_HOURS_S), seed=0)
    events = _events(run)
    n_measurements = len(events)
    runs = [_filter_and_smooth(events, config) for _ in range(args.repeat)]
    filter_s, smoother_s, n_epochs = min(runs, key=lambda r: r[0] + r[1])
    total_s = filter_s + smoother_s
    print(f"record: {EIGHT_HOURS_S / 3600:.0f} h, {n_measurements} measurements "
          f"({n_epochs} accepted epochs)")  # fmt: skip
    print(f"exact EKF + RTS: {total_s:.3f} s total (best of {args.repeat}), "
          f"{EIGHT_HOURS_S / total_s:,.0f}x real time")  # fmt: skip
    print(f"  filter   {filter_s:.3f} s, {1e6 * filter_s / n_measurements:.1f} us per update "
          "(prediction + scalar update)")  # fmt: skip
    print(f"  smoother {smoother_s:.3f} s, {1e6 * smoother_s / n_epochs:.1f} us per step")
    checked = with_settings(config, {"health": {"max_fix_disagreements": 3}})  # lbl estimate's
    checked_s = min(sum(_filter_and_smooth(events, checked)[:2]) for _ in range(args.repeat))
    print(f"  with the static-fix check of each cycle (lbl estimate default): {checked_s:.3f} s, "
          f"{EIGHT_HOURS_S / checked_s:,.0f}x real time")  # fmt: skip

    euler_before = euler_reference(args.euler_minutes, args.euler_step)
    wall_s, cpu_s = estimate_command(run)
    euler_after = euler_reference(args.euler_minutes, args.euler_step)
    euler = euler_before.mean_with(euler_after)
    per_update = euler.wall_s / euler.measurements
    scaled_s = euler.wall_8h_s
    print(f"Euler {1e3 * args.euler_step:.0f} ms reference filter: {euler.wall_s:.3f} s for "
          f"{euler.measurements} measurements ({args.euler_minutes:.0f} min), "
          f"{1e6 * per_update:.0f} us per update (the mean of before and after lbl estimate: "
          f"{euler_before.cpu_8h_s:.1f} and {euler_after.cpu_8h_s:.1f} s CPU "
          "over 8 h)")  # fmt: skip
    print(f"  scaled to 8 h: {scaled_s:.1f} s, {EIGHT_HOURS_S / scaled_s:,.0f}x real time; "
          f"exact filter alone is {scaled_s / filter_s:.0f}x faster")  # fmt: skip
    print(f"lbl estimate on the 8 h record (start-up, static-fix check, smoother, outputs): "
          f"{wall_s:.2f} s wall, {cpu_s:.2f} s CPU")  # fmt: skip
    print(f"  Euler reference over 8 h {euler.wall_8h_s:.1f} s wall, {euler.cpu_8h_s:.1f} s CPU: "
          f"lbl estimate is {euler.wall_8h_s / wall_s:.1f}x faster in wall time, "
          f"{euler.cpu_8h_s / cpu_s:.1f}x in CPU time (goal: 14x)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
