"""What the tests of recorded simulated days share (the multi-process graph, the in-process
day, the fault run, the silent glider): the bag's messages decoded by the independent reader
(mcap_ros2), message times, the ranging windows, the poses against the truth, and the
configurations the launcher wrote."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap_ros2.reader import read_ros2_messages

from lbl_nodes.runtime import stamp_s

#: 2-D Mahalanobis distance of 3 σ (chi-square, 2 degrees of freedom, 99.73 %).
MAHALANOBIS_3SIGMA = math.sqrt(11.829)
#: The ranging window, s (report Sec. 2: a 12 s cycle of three 4 s windows).
SLOT_S = 4.0


def stamp(message: Any) -> float:
    """The message's header stamp, s since the epoch."""
    return stamp_s(message.header.stamp)


def decoded(paths: Iterable[Path]) -> dict[str, list[Any]]:
    """Topic -> the messages of the MCAP files ``paths``, in file order."""
    messages: dict[str, list[Any]] = defaultdict(list)
    for path in paths:
        for record in read_ros2_messages(str(path)):
            messages[record.channel.topic].append(record.ros_msg)
    return messages


def written_configs(out: Path) -> tuple[dict[str, Any], dict[str, str]]:
    """The configurations a multi-process run wrote under ``out/config`` (file stem -> mapping),
    and the ptys its ranging nodes were given (emulator process name -> pty path)."""
    written = {
        path.stem: yaml.safe_load(path.read_text(encoding="utf-8"))
        for path in (out / "config").glob("*.yaml")
    }
    ptys = {}
    for node_id in (1, 2, 3):
        ranging = written[f"ranging_{node_id}"]
        ptys[f"deck_box_emulator_{node_id}"] = ranging["deck_box_url"]
        ptys[f"gps_emulator_{node_id}"] = ranging["gps_url"]
    return written, ptys


def assert_pings_in_their_windows(messages: dict[str, list[Any]], start_s: float) -> None:
    """Every range and interrogation at the start of its node's window (within 50 ms), the
    windows taken in turn by nodes 1, 2, 3 from ``start_s``, never two nodes in one."""
    for topic in ("/lbl/ranges", "/sim/interrogations"):
        windows: dict[int, set[int]] = defaultdict(set)
        for message in messages[topic]:
            since_start = stamp(message) - start_s
            window = round(since_start / SLOT_S)
            assert abs(since_start - window * SLOT_S) <= 0.050, (topic, message)
            assert window % 3 == message.node_id - 1, (topic, message)
            windows[window].add(message.node_id)
        assert all(len(nodes) == 1 for nodes in windows.values()), topic


def truth_at(truth: Sequence[Any], times_s: np.ndarray, field: str) -> np.ndarray:
    """``field`` of the glider's truth messages interpolated at ``times_s``."""
    ordered = sorted(truth, key=stamp)
    return np.interp(times_s, [stamp(m) for m in ordered], [getattr(m, field) for m in ordered])


def pose_errors_m(poses: Sequence[Any], truth: Sequence[Any]) -> np.ndarray:
    """(east, north) error of each pose (REP 103 ENU: x east, y north) from the truth, m."""
    times = np.array([stamp(p) for p in poses])
    return np.column_stack(
        [
            [p.pose.pose.position.x for p in poses] - truth_at(truth, times, "east_m"),
            [p.pose.pose.position.y for p in poses] - truth_at(truth, times, "north_m"),
        ]
    )


def pose_mahalanobis(poses: Sequence[Any], truth: Sequence[Any]) -> np.ndarray:
    """Each pose's 2-D Mahalanobis distance from the truth under its own covariance."""
    distances = []
    for pose, error in zip(poses, pose_errors_m(poses, truth), strict=True):
        covariance = np.array(pose.pose.covariance).reshape(6, 6)[:2, :2]
        distances.append(math.sqrt(error @ np.linalg.solve(covariance, error)))
    return np.array(distances)
