"""``lbl smooth``: filter and RTS-smooth a recorded day straight from its bags (no ROS graph).

    lbl smooth BAG [BAG ...] --out DIR [--config C.yaml] [--force]
               [--glider PATH... [--glider-clock-offset S] [--magnetic-variation DEG]]

Reads the pings, attitude and (simulated day) truth of the BAGs (:mod:`~lbl_nodes.bagfiles.read`;
several bags, e.g. one per field laptop, are read as one time-ordered day and refused when they
do not belong together); with ``--glider`` the attitude comes from the glider's own dive files
instead (:mod:`~lbl_nodes.bagfiles.glider_files`), as on a real day, when the bags have none. It
runs :func:`lbl_estimator.pipeline.estimate` (static fixes, EKF, RTS smoother or with
``smoother.method: batch`` the batch smoother, dead reckoning) and writes what ``lbl estimate``
writes (:mod:`lbl_estimator.outputs`: DIR/filter.csv, smoothed.csv, fixes.csv, summary.json,
atomically) plus a new bag ``DIR/smoothed_bag/``:

- ``/lbl/smoothed/pose`` geometry_msgs/PoseWithCovarianceStamped, one per filter epoch;
- ``/lbl/smoothed/path`` nav_msgs/Path, once, stamped at the last epoch, all the poses;

and with ``--glider`` the glider's flight parameters along the smoothed track
(:data:`~lbl_nodes.bagfiles.glider_files.FLIGHT_FILES`: speed through the water and glide-path
angle from the track against the Seaglider flight model from pitch, vertical speed and the
dive's ``$HD_A``/``$HD_B``/``$HD_C``/``$RHO``, per sample and per dive; the compass turn rate
binned by roll for descents and climbs; report Secs. 1, 6, 7, Fig. 12f).

Frames as the estimator node's: ``map`` is REP 103 ENU, x = east, y = north, z = −depth (the
attitude depth at the epoch; variance 0.01 m², or z = 0 with variance 1e6 when unknown),
orientation yaw = π/2 − heading; the covariance holds x, y, yaw from the smoother
(roll/pitch unknown: 1e6). Pings a node rejected for a reason other than no response are
left out (their RTT is unusable) and listed in summary.json under ``node_rejections``.

The estimator configuration is ``--config`` when given, else the one the recorder stored in the
bags (:mod:`~lbl_nodes.bagfiles.configs`), else the defaults; summary.json says which
(``config_source``). DIR follows the output rule of :mod:`lbl_estimator.outputs`, checked before
anything is computed: never a BAG or the configuration, nor inside them; ``--force`` replaces
only an earlier ``lbl smooth`` output. Errors print one line to stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lbl_estimator.errors import LblError, one_line, warnings_summarised
from lbl_estimator.outputs import check_output_folder, write_result
from lbl_estimator.pipeline import EstimateResult, Track, smoothed_by_batch
from lbl_estimator.preprocess import AttitudeTrack
from lbl_estimator.types import AttitudeSample
from lbl_nodes.bagfiles.configs import estimator_config
from lbl_nodes.bagfiles.glider_files import (
    HINT,
    GliderFiles,
    add_post_dive_arguments,
    estimate_day,
    track_flight,
    write_flight_files,
)
from lbl_nodes.bagfiles.read import BagPaths, read_day
from lbl_nodes.bagfiles.typestore import SMOOTHED_TOPICS, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, header, serialize, time_ns, write_bag
from lbl_nodes.runtime import enu_pose_covariance

__all__ = ["SMOOTHED_BAG", "enu_pose", "main", "smooth_bag", "smoothed_messages"]

#: Name of the bag folder ``lbl smooth`` writes inside DIR.
SMOOTHED_BAG = "smoothed_bag"

_PROG = "lbl smooth"
_POSE_TOPIC, _PATH_TOPIC = "/lbl/smoothed/pose", "/lbl/smoothed/path"


def enu_pose(x: np.ndarray, P: np.ndarray, depth_m: float | None) -> Any:
    """A geometry_msgs/PoseWithCovariance in ENU of a state (N, E, ψ, ...) and its covariance
    (:func:`~lbl_nodes.runtime.enu_pose_covariance`)."""
    types = lbl_typestore().types
    (px, py, pz), (qx, qy, qz, qw), covariance = enu_pose_covariance(x, P, depth_m)
    position = types["geometry_msgs/msg/Point"](x=px, y=py, z=pz)
    orientation = types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)
    return types["geometry_msgs/msg/PoseWithCovariance"](
        pose=types["geometry_msgs/msg/Pose"](position=position, orientation=orientation),
        covariance=np.array(covariance),
    )


def smoothed_messages(
    track: Track, attitude: Sequence[AttitudeSample], max_gap_s: float
) -> list[tuple[str, int, bytes]]:
    """(topic, log time ns, CDR) of the smoothed poses, then the path at the last epoch."""
    types = lbl_typestore().types
    depth = AttitudeTrack(attitude, max_gap_s)
    messages, stamped = [], []
    for time_s, x, P in zip(track.time_s, track.x, track.P, strict=True):
        stamp = header(float(time_s), "map")
        pose = enu_pose(x, P, depth.depth_at(float(time_s)))
        message = types["geometry_msgs/msg/PoseWithCovarianceStamped"](header=stamp, pose=pose)
        messages.append((_POSE_TOPIC, time_ns(float(time_s)), serialize(message)))
        stamped.append(types["geometry_msgs/msg/PoseStamped"](header=stamp, pose=pose.pose))
    last_s = float(track.time_s[-1])
    path = types["nav_msgs/msg/Path"](header=header(last_s, "map"), poses=stamped)
    messages.append((_PATH_TOPIC, time_ns(last_s), serialize(path)))
    return messages


def smooth_bag(
    bags: BagPaths,
    out_dir: str | Path,
    config_path: str | Path | None = None,
    force: bool = False,
    glider: GliderFiles | None = None,
) -> EstimateResult:
    """Estimate from ``bags`` (one or several; and the glider's files, when given) and write
    DIR (module docstring); the result.

    Raises:
        LblError: unreadable bags, glider file or configuration, bags that do not belong
            together, glider files not overlapping the pings, no attitude at all, no fix to
            start the filter.
        OutputPathError: DIR may not be written (the rule of ``lbl_estimator.outputs``;
            checked before anything is computed).
    """
    given = [bags] if isinstance(bags, str | Path) else list(bags)
    inputs = (*given, config_path, *(glider.paths if glider is not None else ()))
    check_output_folder(out_dir, inputs, command=_PROG, force=force)
    day = read_day(given)
    config, config_source = estimator_config(day.configs, config_path)
    record = None
    if glider is not None:
        day, record = glider.attach(day)
    if not day.attitude:
        names = " ".join(str(bag) for bag in given)
        raise LblError(f"{names}: no glider attitude in the bag; give the glider's files: {HINT}")
    result = estimate_day(day, config, record)
    summary = {
        **result.summary,
        "bags": [str(bag) for bag in given],
        "config_source": config_source,
        "node_rejections": day.node_rejections(),
        "duplicates_dropped": day.duplicates_dropped,
    }
    result = dataclasses.replace(result, summary=summary)
    flight = None if record is None else track_flight(record, result.smoothed)
    topics = {topic: TopicSpec(msgtype) for topic, msgtype in SMOOTHED_TOPICS.items()}
    messages = smoothed_messages(result.smoothed, day.attitude, config.attitude_max_gap_s)

    def more(folder: Path) -> None:
        write_bag(folder / SMOOTHED_BAG, topics, messages)
        if flight is not None:
            write_flight_files(folder, flight)

    write_result(result, out_dir, force=force, inputs=inputs, command=_PROG, more=more)
    return result


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="EKF + RTS smoother on a recorded bag; CSV and a bag of the smoothed track.",
        epilog="Writes DIR/filter.csv, smoothed.csv, fixes.csv, summary.json and "
        f"DIR/{SMOOTHED_BAG}/ (/lbl/smoothed/pose, /lbl/smoothed/path; REP 103 ENU, map). "
        "Errors: one line on stderr, exit status 2.",
    )
    add_post_dive_arguments(
        parser, out_help="output folder (new)", force_help="replace an existing DIR"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """``lbl smooth``; returns the exit status."""
    args = _parser().parse_args(argv)
    started = time.perf_counter()
    try:
        with warnings_summarised(_PROG):  # a degenerate cycle repeated: one line, counted
            glider = GliderFiles.of(args)
            result = smooth_bag(args.bags, args.out, args.config, args.force, glider)
    except LblError as err:
        print(f"{_PROG}: {one_line(str(err))}", file=sys.stderr)
        return 2
    summary = result.summary
    line = (
        f"{summary['pings_total']} pings, {summary['ranges_used']} ranges used, "
        f"{summary['epochs']} epochs in {time.perf_counter() - started:.2f} s"
    )
    truth = summary.get("truth") or {}
    if truth.get("rmse_filter_m") is not None and truth.get("rmse_smoother_m") is not None:
        smoother = "batch" if smoothed_by_batch(summary) else "RTS"
        line += f"; RMSE EKF {truth['rmse_filter_m']:.2f} m, {smoother} "
        line += f"{truth['rmse_smoother_m']:.2f} m"
    check = summary.get("surfacing_check")
    if check is not None:
        median = (
            "n/a" if check["median_distance_m"] is None else f"{check['median_distance_m']:.2f} m"
        )
        line += f"; surfacing check median {median} (surfacings checked: {check['checked']})"
    print(f"{line}\nestimator configuration: {summary['config_source']}")
    print(f"wrote {Path(args.out)}/ and {Path(args.out) / SMOOTHED_BAG}/")
    return 0
