"""Speed of ``lbl replay --rate 0`` (bag -> live estimator node -> recorder, as fast as possible).

A bag of a simulated day (:mod:`lbl_nodes.bagfiles.simulated`: a ping every 4 s, attitude every
4 s, truth at every reply; weak current (0.02, −0.01) m/s so the glider stays in the array) of
``--hours`` hours is written into a temporary folder and replayed; prints the messages replayed
per second of wall time and the bag time per wall time (× real time). The wall time includes
the recorder's 0.5 s quiet drain at the end, not the process start.

Run: ``.venv/bin/python bench/bag_replay.py [--hours 1]`` (sets ROS_DOMAIN_ID=73 unless given).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from lbl_nodes.bagfiles.simulated import SimulatedDay, write_simulated_day
from lbl_nodes.replay import replay_bag


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "73")
    day = SimulatedDay(
        duration_s=args.hours * 3600.0, current_north_mps=0.02, current_east_mps=-0.01
    )
    with tempfile.TemporaryDirectory() as folder:
        bag = Path(folder) / "day"
        counts = write_simulated_day(bag, day)
        started = time.perf_counter()
        result = replay_bag(bag, Path(folder) / "out", rate=0.0)
        total_s = time.perf_counter() - started
    print(f"bag: {args.hours:g} h, {sum(counts.values())} input messages {counts}")
    print(f"outputs recorded: {sum(result.recorded.values())} messages")
    print(
        f"replay: {result.wall_s:.2f} s wall ({total_s:.2f} s with reading the bag and node "
        f"start), {result.messages_per_s:.0f} input msg/s, {result.speedup:.0f}x real time"
    )


if __name__ == "__main__":
    main()
