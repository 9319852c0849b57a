"""Room: simulation (ROS-free). The report's Section 5 simulation: a glider turning at a constant
rate in a constant current.

Techy, Morgansen, Woolsey (2010), Section 5: Va = 0.3 m/s, Vx = 0.1 m/s, Vy = -0.2 m/s, constant
turn u = 0.9 deg/s, 20 minutes, one in-plane range every 4 s in round robin over three nodes about
1 km from the start, a compass reading every 4 s, measurement noise v ~ N(0, V) with
V = diag(10 m², 7.6e-5 rad²).

The motion is the report's unicycle model (eqs. 8-13) solved in closed form, so the truth is exact
at any instant. Ranges are produced both as logged pings (round-trip times, for the offline
pipeline) and as in-plane range measurements (for the filter alone); the two agree: the RTT noise
is scaled so that the range noise has the report's variance.

Run ``python -m sim.section5 --out DIR [--seed S]`` to write ``ranges.csv``, ``attitude.csv`` and
``truth.csv`` in the formats ``lbl estimate`` reads.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lbl_estimator.config import EstimatorConfig, with_settings
from lbl_estimator.constants import (
    HEADING_VARIANCE_RAD2,
    RANGE_VARIANCE_M2,
    SECTION5_CURRENT_EAST_MPS,
    SECTION5_CURRENT_NORTH_MPS,
    SECTION5_DURATION_S,
    SECTION5_MEASUREMENT_INTERVAL_S,
    SECTION5_NODE_DISTANCE_M,
    SECTION5_SPEED_MPS,
    SECTION5_TURN_RATE_RPS,
    SOUND_SPEED_MPS,
    TAT_S,
    TRANSPONDER_DEPTH_M,
)
from lbl_estimator.types import AttitudeSample, Ping, RangeMeasurement

__all__ = [
    "Section5Config",
    "Section5Run",
    "filter_config",
    "main",
    "simulate",
    "truth_state",
    "write_csv",
]


#: The filter's initial standard deviations of (N, E, ψ, Va, Vx, Vy, ω) in the report's
#: scenario (m, m, rad, m/s, m/s, m/s, rad/s): a glider's speed prior.
REPORT_INITIAL_STD = (10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02)


def _triangle(radius_m: float) -> tuple[tuple[float, float], ...]:
    bearings = np.radians([0.0, 120.0, 240.0])
    return tuple((radius_m * math.cos(b), radius_m * math.sin(b)) for b in bearings)


def filter_config(changes: Mapping[str, Any] | None = None) -> EstimatorConfig:
    """The estimator configured as the report's Section 5 filter: the defaults (its W, V, Va0),
    started as the report starts it (one static fix, the glider's speed prior) and without the
    supervision the report does not have (no static-fix cross-checks, no restart when ranges
    resume after a gap), then ``changes`` (nested keys of ``default_config.yaml``)."""
    report = {
        "range_model": "in_plane",
        "noise": {"estimate": False},
        "gates": {"difference_from_data": False},
        "initial_state": {"start": "static_fix", "std": list(REPORT_INITIAL_STD)},
        "health": {"max_fix_disagreements": None, "max_range_gap_s": None},
    }
    return with_settings(with_settings(EstimatorConfig(), report), changes)


@dataclass(frozen=True)
class Section5Config:
    """Scenario parameters; defaults are the report's Section 5 values.

    Attributes:
        duration_s: Length of the run, s.
        speed_mps: Flow-relative speed Va, m/s.
        current_north_mps, current_east_mps: Current Vx, Vy, m/s.
        turn_rate_rps: True (constant) turn rate, rad/s.
        initial_heading_rad: Heading at t = 0, rad from north, clockwise.
        start_north_m, start_east_m: Position at t = 0, m.
        beacons_ne: Node positions (north, east), m.
        beacon_depth_m, glider_depth_m: Depths, m; equal by default, so the problem is planar
            as in the report and in-plane range equals slant range.
        range_interval_s: Time between consecutive pings (round robin), s.
        compass_interval_s: Time between compass readings, s.
        range_variance_m2: Variance of the in-plane range noise, m².
        heading_variance_rad2: Variance of the compass noise, rad².
        sound_speed_mps: Sound speed used to turn ranges into round-trip times, m/s.
        tat_s: Transponder turn-around time, s.
    """

    duration_s: float = SECTION5_DURATION_S
    speed_mps: float = SECTION5_SPEED_MPS
    current_north_mps: float = SECTION5_CURRENT_NORTH_MPS
    current_east_mps: float = SECTION5_CURRENT_EAST_MPS
    turn_rate_rps: float = SECTION5_TURN_RATE_RPS
    initial_heading_rad: float = 0.0
    start_north_m: float = 0.0
    start_east_m: float = 0.0
    beacons_ne: tuple[tuple[float, float], ...] = _triangle(SECTION5_NODE_DISTANCE_M)
    beacon_depth_m: float = TRANSPONDER_DEPTH_M
    glider_depth_m: float = TRANSPONDER_DEPTH_M
    range_interval_s: float = SECTION5_MEASUREMENT_INTERVAL_S
    compass_interval_s: float = SECTION5_MEASUREMENT_INTERVAL_S
    range_variance_m2: float = RANGE_VARIANCE_M2
    heading_variance_rad2: float = HEADING_VARIANCE_RAD2
    sound_speed_mps: float = SOUND_SPEED_MPS
    tat_s: float = TAT_S


@dataclass(frozen=True)
class Section5Run:
    """One seeded realisation of the scenario.

    Attributes:
        config: The scenario.
        pings: Logged interrogations with round-trip times, one per ping.
        ranges: The same measurements as in-plane ranges (time = instant the glider heard it).
        attitude: Compass readings with the glider's depth.
        truth_time_s: Times of the truth samples (the range times), s.
        truth: True state (N, E, ψ, Va, Vx, Vy) at ``truth_time_s``, shape (n, 6).
    """

    config: Section5Config
    pings: tuple[Ping, ...]
    ranges: tuple[RangeMeasurement, ...]
    attitude: tuple[AttitudeSample, ...]
    truth_time_s: np.ndarray
    truth: np.ndarray


def truth_state(config: Section5Config, time_s: float | np.ndarray) -> np.ndarray:
    """True state (N, E, ψ, Va, Vx, Vy) at ``time_s`` (scalar or array); eqs. 8-13 solved."""
    t = np.asarray(time_s, dtype=float)
    psi0, omega, va = config.initial_heading_rad, config.turn_rate_rps, config.speed_mps
    psi = psi0 + omega * t
    if omega == 0.0:
        north = va * np.cos(psi0) * t
        east = va * np.sin(psi0) * t
    else:
        north = va / omega * (np.sin(psi) - np.sin(psi0))
        east = va / omega * (np.cos(psi0) - np.cos(psi))
    north = config.start_north_m + north + config.current_north_mps * t
    east = config.start_east_m + east + config.current_east_mps * t
    ones = np.ones_like(t)
    return np.stack(
        [
            north,
            east,
            np.angle(np.exp(1j * psi)),
            va * ones,
            config.current_north_mps * ones,
            config.current_east_mps * ones,
        ],
        axis=-1,
    )


def _heard_time_s(config: Section5Config, ping_time_s: float, beacon: np.ndarray) -> float:
    """Instant the glider hears a ping sent at ``ping_time_s`` (fixed point of t = t0 + R(t)/c)."""
    heard = ping_time_s
    for _ in range(3):  # the glider moves < 1 mm during the last correction
        position = truth_state(config, heard)[:2]
        heard = ping_time_s + float(np.hypot(*(position - beacon))) / config.sound_speed_mps
    return heard


def simulate(config: Section5Config = Section5Config(), seed: int = 0) -> Section5Run:
    """Simulate the scenario with seeded Gaussian range and compass noise."""
    rng = np.random.default_rng(seed)
    beacons = np.asarray(config.beacons_ne, dtype=float)
    sigma_r = math.sqrt(config.range_variance_m2)
    c = config.sound_speed_mps
    n_pings = round(config.duration_s / config.range_interval_s)

    pings, ranges, heard_times = [], [], []
    for k in range(n_pings):
        beacon_id = k % len(beacons)
        ping_time = k * config.range_interval_s
        heard = _heard_time_s(config, ping_time, beacons[beacon_id])
        true_range = float(np.hypot(*(truth_state(config, heard)[:2] - beacons[beacon_id])))
        measured = true_range + sigma_r * rng.standard_normal()
        rtt = config.tat_s + 2.0 * measured / c
        north, east = (float(v) for v in beacons[beacon_id])
        pings.append(Ping(ping_time, beacon_id + 1, north, east, config.beacon_depth_m, rtt))
        ranges.append(
            RangeMeasurement(
                heard,
                beacon_id + 1,
                north,
                east,
                measured,
                config.range_variance_m2,
                measured,
            )
        )
        heard_times.append(heard)

    n_compass = round(config.duration_s / config.compass_interval_s)
    compass_times = np.arange(n_compass) * config.compass_interval_s
    true_heading = truth_state(config, compass_times)[:, 2]
    noisy = true_heading + math.sqrt(config.heading_variance_rad2) * rng.standard_normal(n_compass)
    attitude = tuple(
        AttitudeSample(float(t), config.glider_depth_m, float(np.angle(np.exp(1j * h))))
        for t, h in zip(compass_times, noisy, strict=True)
    )
    truth_time = np.asarray(heard_times)
    return Section5Run(
        config, tuple(pings), tuple(ranges), attitude, truth_time, truth_state(config, truth_time)
    )


def write_csv(run: Section5Run, directory: Path) -> dict[str, Path]:
    """Write ``ranges.csv``, ``attitude.csv`` and ``truth.csv`` (the ``lbl estimate`` formats)."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = {name: directory / f"{name}.csv" for name in ("ranges", "attitude", "truth")}
    with paths["ranges"].open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(
            ["time_s", "beacon_id", "beacon_north_m", "beacon_east_m", "beacon_depth_m", "rtt_s"]
        )
        for p in run.pings:
            rtt = "" if p.rtt_s is None else f"{p.rtt_s:.7f}"
            writer.writerow(
                [f"{p.time_s:.3f}", p.beacon_id, p.beacon_north_m, p.beacon_east_m,
                 p.beacon_depth_m, rtt]
            )  # fmt: skip
    with paths["attitude"].open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["time_s", "depth_m", "heading_deg"])
        for a in run.attitude:
            heading_deg = math.degrees(a.heading_rad) % 360.0
            writer.writerow([f"{a.time_s:.3f}", f"{a.depth_m:.3f}", f"{heading_deg:.5f}"])
    with paths["truth"].open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["time_s", "north_m", "east_m"])
        for t, state in zip(run.truth_time_s, run.truth, strict=True):
            writer.writerow([f"{t:.3f}", f"{state[0]:.4f}", f"{state[1]:.4f}"])
    return paths


def main(argv: list[str] | None = None) -> int:
    """Command line: write one seeded realisation of the scenario as CSV files."""
    parser = argparse.ArgumentParser(
        prog="python -m sim.section5", description="Write the report's Section 5 scenario as CSV."
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    args = parser.parse_args(argv)
    for path in write_csv(simulate(seed=args.seed), args.out).values():
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
