"""Room: the node graph's names (ROS-free). Topic and service names, and the simulated day's
start date that the simulated nodes' configurations default to."""

from __future__ import annotations

__all__ = ["DEFAULT_SIM_START_S", "TOPICS"]

#: Topic and service names of the graph.
TOPICS = {
    "ranges": "/lbl/ranges",
    "attitude": "/lbl/glider/attitude",
    "pose": "/lbl/pose",
    "odometry": "/lbl/odometry",
    "current": "/lbl/current",
    "diagnostics": "/diagnostics",
    "track": "/lbl/track",
    "nodes": "/lbl/nodes",
    "config": "/lbl/config",
    "truth": "/sim/glider/truth",
    "interrogations": "/sim/interrogations",
    "replies": "/sim/glider/replies",
    "interrogate": "/sim/interrogate",
    "step": "/sim/step",
    "ack": "/sim/ack",
    "clock": "/clock",
}

#: 2010-07-15 18:00:00 UTC, the day of the report's field data (Sec. 2.1, Fig. 2).
DEFAULT_SIM_START_S = 1_279_216_800.0
