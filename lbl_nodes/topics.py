"""Room: the node graph's names (ROS-free): topic and service names."""

from __future__ import annotations

__all__ = ["TOPICS"]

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
