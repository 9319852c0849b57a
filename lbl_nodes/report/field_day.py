"""Room: report. The figures of a simulated field day from its bag, and the one-screen summary.

:func:`evaluate_day` reads the bag of a run (pings sent and measured, rejections by the nodes and
by the estimator, poses) and estimates it again offline (static fixes, EKF, RTS smoother) from
the bag and the glider's dive files, as a field team would, for the RMSE of the live EKF and of
the post-dive smoother against the truth, all day and while the glider is deeper than
:data:`DEEP_M` (its files' depth), as the report evaluates its dives (Sec. 6), and the held-out
surfacing check of the glider's GPS fixes (``surfacing_check``). Without any
attitude (no dive surfaced yet) there is no post-dive track: its figures are None.
:func:`summary_text` prints a summary on one screen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lbl_estimator.config import EstimatorConfig
from lbl_estimator.types import StateIndex
from lbl_nodes.bagfiles.glider_files import GliderFiles, estimate_day
from lbl_nodes.bagfiles.read import decode, iter_messages, open_bag, read_day
from lbl_nodes.topics import TOPICS
from sim.scenario import FieldDay

__all__ = ["DEEP_M", "evaluate_day", "hms", "summary_text", "track_rmse_m"]

#: The report evaluates the dives below this depth (poor returns above it, Secs. 2.1 and 6), m.
DEEP_M = 20.0


def _estimator_rejections(bag: Path) -> dict[str, int]:
    """Rejections by reason in the estimator's last /diagnostics (node, preprocessing, filter)."""
    last: dict[str, int] = {}
    with open_bag(bag) as readers:
        for connection, log_ns, data in iter_messages(readers, {TOPICS["diagnostics"]}):
            for status in decode(connection, log_ns, data).status:
                if status.name == "estimator: track filter":
                    last = {
                        v.key.removeprefix("rejected_"): int(v.value)
                        for v in status.values
                        if v.key.startswith("rejected_")
                    }
    return last


def track_rmse_m(
    recorded: Any, time_s: np.ndarray, north_m: np.ndarray, east_m: np.ndarray, deep: bool
) -> float | None:
    """RMS horizontal distance of a track to the truth, m; ``deep``: only while the glider is
    below :data:`DEEP_M` (its attitude depth), as the report evaluates its dives (Sec. 6)."""
    truth = recorded.truth
    if truth is None or time_s.size == 0:
        return None
    keep = (time_s >= truth.time_s[0]) & (time_s <= truth.time_s[-1])
    if deep and recorded.attitude:
        record_t = np.array([a.time_s for a in recorded.attitude])
        depth = np.interp(time_s, record_t, [a.depth_m for a in recorded.attitude])
        keep &= depth > DEEP_M
    if not keep.any():
        return None
    t = time_s[keep]
    d_north = north_m[keep] - np.interp(t, truth.time_s, truth.north_m)
    d_east = east_m[keep] - np.interp(t, truth.time_s, truth.east_m)
    return float(np.sqrt(np.mean(d_north**2 + d_east**2)))


def _rmses(recorded: Any, smoothed: Any | None) -> dict[str, float | None]:
    """RMSE of the live EKF (its poses) and of the RTS smoother (None: no post-dive track),
    all day and with the glider deeper than 20 m."""
    tracks = {}
    if smoothed is not None:
        north, east = smoothed.x[:, StateIndex.NORTH], smoothed.x[:, StateIndex.EAST]
        tracks["smoother"] = (smoothed.time_s, north, east)
    if recorded.pose is not None:
        pose = recorded.pose
        tracks["ekf"] = (pose.time_s, pose.north_m, pose.east_m)
    figures: dict[str, float | None] = {"ekf": None, "smoother": None}
    figures |= {f"{name}_below_20m": None for name in figures}
    for name, track in tracks.items():
        figures[name] = track_rmse_m(recorded, *track, deep=False)
        figures[f"{name}_below_20m"] = track_rmse_m(recorded, *track, deep=True)
    return figures


def evaluate_day(
    day: FieldDay, bag: Path, config: EstimatorConfig, glider: GliderFiles | None = None
) -> dict[str, Any]:
    """The day's figures from its bag and the glider's files (see the module docstring), the
    offline estimate configured by ``config`` (the estimator node's)."""
    recorded = read_day(bag)
    record = None
    if glider is not None:
        recorded, record = glider.attach(recorded)
    post_dive = None
    if recorded.attitude:
        post_dive = estimate_day(recorded, config, record)
    smoothed = None if post_dive is None else post_dive.smoothed
    interrogations = recorded.message_counts.get("/sim/interrogations", 0)
    return {
        "simulated_s": day.duration_s,
        "seed": day.seed,
        "glider": ", ".join(day.glider_files) or "dive profile",
        "pings_sent": interrogations,
        "pings_measured": len(recorded.pings),
        "valid": sum(p.valid for p in recorded.pings),
        "rejected_by_node": dict(sorted(recorded.node_rejections().items())),
        "rejected_by_estimator": dict(sorted(_estimator_rejections(bag).items())),
        "poses": len(recorded.pose.time_s) if recorded.pose is not None else 0,
        "rmse_m": _rmses(recorded, smoothed),
        "surfacing_check": None if post_dive is None else post_dive.summary.get("surfacing_check"),
        "messages": recorded.message_counts,
    }


def _metres(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f} m"


def summary_text(summary: dict[str, Any]) -> str:
    """The one-screen summary."""
    rmse = summary["rmse_m"]
    lines = [
        f"field day: {hms(summary['simulated_s'])} simulated, seed {summary['seed']}, "
        f"glider: {summary['glider']}",
        f"  pings sent       {summary['pings_sent']}  (measured {summary['pings_measured']}, "
        f"valid {summary['valid']})",
        "  rejected by node " + _reasons(summary["rejected_by_node"]),
        "  rejected by est. " + _reasons(summary["rejected_by_estimator"]),
        f"  poses            {summary['poses']}",
        f"  RMSE to truth    live EKF {_metres(rmse['ekf'])} (glider deeper than 20 m "
        f"{_metres(rmse['ekf_below_20m'])}); post-dive smoother (bag + glider files) "
        f"{_metres(rmse['smoother'])} (deeper than 20 m {_metres(rmse['smoother_below_20m'])})",
        f"  surfacing check  {_surfacing(summary.get('surfacing_check'))}",
        f"  wall time        {summary['wall_s']:.1f} s ({summary['speedup']:.0f}x real time); "
        f"graph {summary['graph_wall_s']:.1f} s ({summary['speedup_graph']:.0f}x), "
        f"{summary['steps']} steps",
    ]
    return "\n".join(lines)


def _surfacing(check: dict[str, Any] | None) -> str:
    """The surfacing check's median and count (summary ``surfacing_check``), or why not."""
    if not check:
        return "n/a (no glider GPS fixes)"
    return (
        f"median {_metres(check['median_distance_m'])}, surfacings checked: {check['checked']} "
        "(the glider's GPS fix against the post-dive track without it)"
    )


def _reasons(counts: dict[str, int]) -> str:
    return ", ".join(f"{reason} {count}" for reason, count in counts.items()) or "none"


def hms(seconds: float) -> str:
    """``HH:MM:SS`` of a duration in seconds (whole seconds, negative as 0)."""
    whole = int(max(seconds, 0.0))
    return f"{whole // 3600:02d}:{whole % 3600 // 60:02d}:{whole % 60:02d}"
