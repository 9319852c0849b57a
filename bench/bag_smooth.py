"""Runtime of ``lbl smooth`` (read the bag, EKF + RTS, CSV, smoothed bag) on synthetic bags.

Bags of a simulated day (:mod:`lbl_nodes.bagfiles.simulated`: a ping every 4 s, attitude every
4 s, truth at every reply) of 20 minutes and of 8 hours (weak current (0.02, −0.01) m/s, so the
glider stays in the array) are written into a temporary folder,
then smoothed; the best of ``--repeat`` runs is printed with the time spent reading the bag.

Run: ``.venv/bin/python bench/bag_smooth.py [--repeat 3]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.simulated import SimulatedDay, write_simulated_day
from lbl_nodes.bagfiles.smooth import smooth_bag


def _best(repeat: int, run) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        days = (
            ("20 min", SimulatedDay(duration_s=1200.0)),
            (
                "8 h",
                SimulatedDay(duration_s=8 * 3600.0, current_north_mps=0.02, current_east_mps=-0.01),
            ),
        )
        for label, day in days:
            bag = Path(folder) / label.replace(" ", "")
            counts = write_simulated_day(bag, day)
            size_mb = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
            read_s = _best(args.repeat, lambda bag=bag: read_day(bag))
            outputs = iter(range(args.repeat))
            smooth_s = _best(
                args.repeat,
                lambda bag=bag, k=outputs: smooth_bag(bag, Path(folder) / f"{bag.name}-{next(k)}"),
            )
            print(
                f"{label}: {sum(counts.values())} messages, {size_mb:.1f} MB; "
                f"read {read_s:.2f} s, lbl smooth {smooth_s:.2f} s (best of {args.repeat})"
            )


if __name__ == "__main__":
    main()
