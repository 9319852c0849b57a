"""Figures of the simulated node graph: wall time, CPU per process, reply-to-pose latency.

Runs ``lbl launch sim`` (or reads the outputs of an earlier run with ``--from DIR``) and prints:
the wall time of the simulated minutes, each process's CPU time (user + system, from wait4 at
exit), and the wall-clock latency from a deck box writing a reply line to the estimator
publishing the pose that used it (the two nodes' ``trace`` events, ``logs/NAME.events.jsonl``,
same machine clock). The estimator holds input ``latency_s`` (8 s) of *simulated* time to sort
it, so the wall latency scales with the simulation speed-up; in the field it is ~8 s plus
processing.

    python bench/sim_graph.py [--minutes 10] [--out out/bench_sim] [--from DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from lbl_nodes.harness.channel import read_events
from lbl_nodes.harness.launch import launch_sim
from lbl_nodes.runtime import Trace
from sim.scenario import FieldDay


def _traces(path: Path, kind: str) -> dict[tuple[int, int], int]:
    """(node, ping ns) -> wall ns of the ``kind`` traces in one process's events file."""
    return {
        (event.node, event.ping_ns): event.wall_ns
        for event in read_events(path)
        if isinstance(event, Trace) and event.what == kind and event.wall_ns is not None
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=Path("out/bench_sim"))
    parser.add_argument("--from", dest="source", type=Path, default=None)
    args = parser.parse_args()
    out = args.source
    if out is None:
        os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 99))
        if launch_sim(FieldDay(args.minutes * 60.0, seed=0), args.out) != 0:
            return 1
        out = args.out
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    print(
        f"simulated {summary['simulated_s']:.0f} s in {summary['sim_wall_s']:.1f} s wall "
        f"({summary['simulated_s'] / summary['sim_wall_s']:.1f}x real time); "
        f"whole launch incl. start/stop {summary['total_wall_s']:.1f} s"
    )
    print("CPU time per process, s:")
    for name, cpu in sorted(summary["cpu_s"].items()):
        print(f"  {name:<22} {cpu:7.2f}")
    print(f"  {'total':<22} {sum(c for c in summary['cpu_s'].values() if c):7.2f}")
    replies: dict[tuple[int, int], int] = {}
    for path in sorted((out / "logs").glob("deck_box_emulator_*.events.jsonl")):
        replies.update(_traces(path, "reply"))
    for kind, what in (("range", "range at the estimator"), ("pose", "pose published")):
        ends = _traces(out / "logs" / "estimator.events.jsonl", kind)
        latency_ms = np.array([(ends[k] - replies[k]) / 1e6 for k in ends if k in replies])
        if latency_ms.size:
            print(
                f"deck-box reply -> {what}, wall ms, {latency_ms.size} ranges: median "
                f"{np.median(latency_ms):.1f}, p95 {np.percentile(latency_ms, 95):.1f}, "
                f"max {latency_ms.max():.1f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
