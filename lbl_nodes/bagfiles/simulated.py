"""A recorded bag of a simulated day, without running the graph (for tests, benches, demos).

The horizontal motion and the ranges are the report's Section 5 scenario
(:func:`sim.section5.simulate`: Va = 0.3 m/s, current (0.1, −0.2) m/s, 0.9 °/s turn, a ping
every 4 s in round robin over three nodes); on top of it the glider dives in 50-minute
triangles between ``surface_depth_m`` and ``dive_depth_m`` (report Sec. 6: 50-minute dives),
so each round-trip time is that of the slant range at the glider's depth, and pings fail
like in the field (Fig. 10): a reply is lost with ``shallow_loss_probability`` above 20 m and
``loss_probability`` below; a detected reply is a late multipath arrival with
``multipath_probability`` (extra delay uniform in 0.05-0.3 s, the spikes of Fig. 2).

Topics (the recorder's types): ``/lbl/ranges``, ``/lbl/glider/attitude`` (every 4 s) and
``/sim/glider/truth`` (at every ping's reply), stamped from ``start_s``; log time = stamp.

Run ``python -m lbl_nodes.bagfiles.simulated --out BAG [--minutes 20] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lbl_estimator.constants import (
    DEFAULT_SIM_START_S,
    SECTION5_CURRENT_EAST_MPS,
    SECTION5_CURRENT_NORTH_MPS,
    SECTION5_DURATION_S,
    SURFACE_LOSS_DEPTH_M,
)
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, header, serialize, time_ns, write_bag
from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.params import RangingNodeConfig
from lbl_nodes.topics import TOPICS
from sim.glider import DIVE_DEPTH_M
from sim.section5 import Section5Config, Section5Run, simulate

__all__ = ["SimulatedDay", "day_messages", "dive_depth_m", "main", "write_simulated_day"]

#: Depth above which acoustic replies are mostly lost in the report's data (Sec. 2.1), m.
SHALLOW_DEPTH_M = SURFACE_LOSS_DEPTH_M


@dataclass(frozen=True)
class SimulatedDay:
    """Settings of a simulated day (s, m, m/s, probabilities).

    The report's current (0.1, −0.2) m/s carries the glider ~6 km in 8 h, out of the array:
    give a weaker current for long days.
    """

    duration_s: float = SECTION5_DURATION_S
    seed: int = 0
    start_s: float = DEFAULT_SIM_START_S
    dive_period_s: float = 3000.0
    surface_depth_m: float = 2.0
    dive_depth_m: float = DIVE_DEPTH_M
    shallow_loss_probability: float = 0.8
    loss_probability: float = 0.05
    multipath_probability: float = 0.03
    current_north_mps: float = SECTION5_CURRENT_NORTH_MPS
    current_east_mps: float = SECTION5_CURRENT_EAST_MPS


def dive_depth_m(day: SimulatedDay, time_s: np.ndarray | float) -> np.ndarray:
    """Glider depth, m, at ``time_s`` (s from the start): triangle dives from the surface."""
    phase = np.mod(np.asarray(time_s, dtype=float) / day.dive_period_s, 1.0)
    triangle = 1.0 - np.abs(2.0 * phase - 1.0)
    return day.surface_depth_m + (day.dive_depth_m - day.surface_depth_m) * triangle


def _range_messages(day: SimulatedDay, run: Section5Run) -> Iterator[tuple[float, bytes]]:
    rng = np.random.default_rng(day.seed + 1)
    store = lbl_typestore()
    origin = RangingNodeConfig()
    plane = LocalTangentPlane(origin.origin_latitude_deg, origin.origin_longitude_deg)
    config = run.config
    sequences: dict[int, int] = {}
    for ping, measured, heard in zip(run.pings, run.ranges, run.truth_time_s, strict=True):
        depth = float(dive_depth_m(day, heard))
        slant_m = math.hypot(measured.range_m, depth - ping.beacon_depth_m)
        shallow = depth < SHALLOW_DEPTH_M
        lost = rng.random() < (day.shallow_loss_probability if shallow else day.loss_probability)
        rtt = math.nan if lost else config.tat_s + 2.0 * slant_m / config.sound_speed_mps
        if not lost and rng.random() < day.multipath_probability:
            rtt += rng.uniform(0.05, 0.3)
        sequence = sequences.get(ping.beacon_id, 0)
        sequences[ping.beacon_id] = sequence + 1
        latitude, longitude = plane.to_lat_lon(ping.beacon_north_m, ping.beacon_east_m)
        message = store.types["lbl_msgs/msg/RangeMeasurement"](
            header=header(day.start_s + ping.time_s, "map"),
            node_id=ping.beacon_id,
            ping_sequence=sequence,
            latitude_deg=latitude,
            longitude_deg=longitude,
            north_m=ping.beacon_north_m,
            east_m=ping.beacon_east_m,
            transponder_depth_m=ping.beacon_depth_m,
            rtt_s=rtt,
            valid=not lost,
            rejection_reason="no_response" if lost else "",
            raw_line="" if lost else f"RTT {rtt:.4f}",
            gps_time_degraded=False,
        )
        yield ping.time_s, serialize(message)


def _attitude_messages(day: SimulatedDay, run: Section5Run) -> Iterator[tuple[float, bytes]]:
    store = lbl_typestore()
    for sample in run.attitude:
        message = store.types["lbl_msgs/msg/GliderAttitude"](
            header=header(day.start_s + sample.time_s, "base_link"),
            depth_m=float(dive_depth_m(day, sample.time_s)),
            heading_rad=sample.heading_rad,
            pitch_rad=math.nan,
            roll_rad=math.nan,
            turn_rate_rps=math.nan,
        )
        yield sample.time_s, serialize(message)


def _truth_messages(day: SimulatedDay, run: Section5Run) -> Iterator[tuple[float, bytes]]:
    store = lbl_typestore()
    for time_s, state in zip(run.truth_time_s, run.truth, strict=True):
        message = store.types["lbl_msgs/msg/GliderTruth"](
            header=header(day.start_s + time_s, "map"),
            north_m=state[0],
            east_m=state[1],
            depth_m=float(dive_depth_m(day, time_s)),
            heading_rad=state[2],
            speed_mps=state[3],
            current_north_mps=state[4],
            current_east_mps=state[5],
        )
        yield float(time_s), serialize(message)


def day_messages(day: SimulatedDay) -> list[tuple[str, int, bytes]]:
    """(topic, log time ns, CDR bytes) of the day, in time order."""
    config = dataclasses.replace(
        Section5Config(),
        duration_s=day.duration_s,
        beacon_depth_m=2.0,
        current_north_mps=day.current_north_mps,
        current_east_mps=day.current_east_mps,
    )
    run = simulate(config, seed=day.seed)
    streams = {
        TOPICS["ranges"]: _range_messages(day, run),
        TOPICS["attitude"]: _attitude_messages(day, run),
        TOPICS["truth"]: _truth_messages(day, run),
    }
    messages = [
        (topic, time_ns(day.start_s + time_s), data)
        for topic, stream in streams.items()
        for time_s, data in stream
    ]
    return sorted(messages, key=lambda message: message[1])


def write_simulated_day(path: str | Path, day: SimulatedDay = SimulatedDay()) -> dict[str, int]:
    """Write the day as a new rosbag2 MCAP bag at ``path``; returns the counts per topic."""
    names = ("ranges", "attitude", "truth")
    topics = {TOPICS[name]: TopicSpec(TOPIC_TYPES[TOPICS[name]]) for name in names}
    return write_bag(path, topics, day_messages(day))


def main(argv: list[str] | None = None) -> int:
    """Command line: write one simulated day as a bag."""
    parser = argparse.ArgumentParser(
        prog="python -m lbl_nodes.bagfiles.simulated",
        description="Write a bag of a simulated day (report Sec. 5 motion, 50-min dives).",
    )
    parser.add_argument("--out", type=Path, required=True, help="new bag folder")
    parser.add_argument("--minutes", type=float, default=20.0, help="duration (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    args = parser.parse_args(argv)
    day = SimulatedDay(duration_s=60.0 * args.minutes, seed=args.seed)
    for topic, count in write_simulated_day(args.out, day).items():
        print(f"{topic}: {count} messages")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
