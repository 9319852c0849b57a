"""Offline estimation: logged pings and attitude → static fixes, EKF track, RTS-smoothed track.

Steps (report Secs. 3-5): every ping goes through :class:`~lbl_estimator.preprocess.
RangePreprocessor` (depth interpolated at the reply time); the accepted ranges and the compass
readings are merged in time order into ``supervisor.TrackSupervisor``, which starts the filter
from the first static fix; its history is smoothed by ``smoother.rts_smooth``. Independently, one
least-squares fix is made per ranging cycle (Sec. 3.1; Sec. 5: after every third range), and a
dead-reckoned track from the compass and the filter's mean speed is kept for comparison
(Sec. 6, Fig. 12c).

Units: s, m, rad, m/s.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from lbl_estimator.config import EstimatorConfig, config_to_mapping
from lbl_estimator.dead_reckoning import dead_reckon
from lbl_estimator.ekf import FilterHistory
from lbl_estimator.errors import EstimationError
from lbl_estimator.outliers import RejectionCounter
from lbl_estimator.preprocess import AttitudeTrack, RangePreprocessor
from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.smoother import rts_smooth
from lbl_estimator.static_fix import StaticFix, fix_from_ranges, group_into_cycles
from lbl_estimator.supervisor import TrackSupervisor
from lbl_estimator.types import AttitudeSample, Ping, RangeMeasurement, Rejection, StateIndex

__all__ = [
    "TRACK_COLUMNS",
    "CycleFix",
    "EstimateResult",
    "Track",
    "TrackRow",
    "estimate",
    "position_error_m",
    "static_fixes",
    "track_rows",
]

#: Columns of ``filter.csv`` and ``smoothed.csv``, in order.
TRACK_COLUMNS = (
    "time_s",
    "north_m",
    "east_m",
    "heading_deg",
    "speed_mps",
    "current_north_mps",
    "current_east_mps",
    "var_north_m2",
    "var_east_m2",
    "cov_north_east_m2",
)


class Track(NamedTuple):
    """State estimates at the measurement epochs: time_s (n,), x (n, d), P (n, d, d)."""

    time_s: np.ndarray
    x: np.ndarray
    P: np.ndarray


class TrackRow(NamedTuple):
    """One row of ``filter.csv`` / ``smoothed.csv`` (heading in degrees, 0-360, clockwise)."""

    time_s: float
    north_m: float
    east_m: float
    heading_deg: float
    speed_mps: float
    current_north_mps: float
    current_east_mps: float
    var_north_m2: float
    var_east_m2: float
    cov_north_east_m2: float


class CycleFix(NamedTuple):
    """A static least-squares fix and the beacons of the ranging cycle it came from."""

    fix: StaticFix
    beacon_ids: tuple[int, ...]


@dataclass(frozen=True)
class EstimateResult:
    """Everything ``lbl estimate`` writes.

    Attributes:
        filter: EKF posterior at every measurement epoch.
        smoothed: RTS-smoothed estimates at the same epochs.
        fixes: Static fixes, one per complete ranging cycle.
        dead_reckoning: (m, 3) time s, north m, east m from the compass and the mean speed.
        truth: The reference track, if one was given.
        summary: Counts, runtime, configuration and (with truth) errors; JSON-ready.
    """

    filter: Track
    smoothed: Track
    fixes: tuple[CycleFix, ...]
    dead_reckoning: np.ndarray
    truth: Truth | None
    summary: dict[str, Any]

    @property
    def filter_rows(self) -> tuple[TrackRow, ...]:
        """The rows of ``filter.csv``."""
        return track_rows(self.filter)

    @property
    def smoothed_rows(self) -> tuple[TrackRow, ...]:
        """The rows of ``smoothed.csv``."""
        return track_rows(self.smoothed)


def track_rows(track: Track) -> tuple[TrackRow, ...]:
    """Convert state estimates to output rows (heading wrapped to [0, 360) degrees)."""
    x, P = track.x, track.P
    heading = np.degrees(x[:, StateIndex.HEADING]) % 360.0
    n, e = StateIndex.NORTH, StateIndex.EAST
    columns = (
        track.time_s,
        x[:, n],
        x[:, e],
        heading,
        x[:, StateIndex.SPEED],
        x[:, StateIndex.CURRENT_NORTH],
        x[:, StateIndex.CURRENT_EAST],
        P[:, n, n],
        P[:, e, e],
        P[:, n, e],
    )
    return tuple(TrackRow(*map(float, values)) for values in zip(*columns, strict=True))


def static_fixes(ranges: Sequence[RangeMeasurement], cycle_s: float) -> tuple[CycleFix, ...]:
    """One least-squares fix per ranging cycle with >= 3 distinct beacons (report Sec. 3.1).

    Each fix starts from the previous one (the report's advice for a slowly moving glider).
    A cycle whose fix fails (singular geometry, no convergence) gives no fix.
    """
    fixes: list[CycleFix] = []
    previous: tuple[float, float] | None = None
    for cycle in group_into_cycles(ranges, cycle_s):
        if len({m.beacon_id for m in cycle}) < 3:
            continue
        try:
            fix = fix_from_ranges(cycle, initial_ne=previous)
        except EstimationError:
            continue
        previous = (fix.north_m, fix.east_m)
        fixes.append(CycleFix(fix, tuple(m.beacon_id for m in cycle)))
    return tuple(fixes)


def position_error_m(
    truth: Truth, time_s: np.ndarray, north_m: np.ndarray, east_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Planar error ‖estimate − truth‖, m, at the estimate times inside the truth's time span.

    The truth is linearly interpolated. Returns (times s, errors m).
    """
    time_s = np.asarray(time_s, dtype=float)
    inside = (time_s >= truth.time_s[0]) & (time_s <= truth.time_s[-1])
    t = time_s[inside]
    d_north = np.asarray(north_m)[inside] - np.interp(t, truth.time_s, truth.north_m)
    d_east = np.asarray(east_m)[inside] - np.interp(t, truth.time_s, truth.east_m)
    return t, np.hypot(d_north, d_east)


def _rmse(errors: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(errors**2))) if errors.size else None


def _truth_summary(
    truth: Truth, fixes: Sequence[CycleFix], filtered: Track, smoothed: Track
) -> dict[str, Any]:
    fix_time = np.array([f.fix.time_s for f in fixes])
    fix_north = np.array([f.fix.north_m for f in fixes])
    fix_east = np.array([f.fix.east_m for f in fixes])
    n, e = StateIndex.NORTH, StateIndex.EAST
    summary: dict[str, Any] = {
        "rmse_fixes_m": _rmse(position_error_m(truth, fix_time, fix_north, fix_east)[1]),
        "rmse_filter_m": _rmse(
            position_error_m(truth, filtered.time_s, filtered.x[:, n], filtered.x[:, e])[1]
        ),
        "rmse_smoother_m": _rmse(
            position_error_m(truth, smoothed.time_s, smoothed.x[:, n], smoothed.x[:, e])[1]
        ),
    }
    final_time = float(smoothed.time_s[-1])
    for column, index in (
        ("speed_mps", StateIndex.SPEED),
        ("current_north_mps", StateIndex.CURRENT_NORTH),
        ("current_east_mps", StateIndex.CURRENT_EAST),
    ):
        values = getattr(truth, column)
        if values is not None:
            true_final = float(np.interp(final_time, truth.time_s, values))
            summary[f"final_{column}"] = {
                "truth": true_final,
                "filter_error": float(filtered.x[-1, index]) - true_final,
                "smoother_error": float(smoothed.x[-1, index]) - true_final,
            }
    return summary


def _run_filter(
    filt: TrackSupervisor, ranges: Sequence[RangeMeasurement], attitude: Sequence[AttitudeSample]
) -> tuple[int, RejectionCounter, RejectionCounter]:
    """Feed ranges and compass readings in time order; count used and rejected of each."""
    events: list[tuple[float, int, RangeMeasurement | AttitudeSample]] = [
        (m.time_s, 1, m) for m in ranges
    ]
    events += [(a.time_s, 0, a) for a in attitude]  # a compass reading first at equal times
    events.sort(key=lambda event: (event[0], event[1]))
    ranges_used = 0
    range_rejections, heading_rejections = RejectionCounter(), RejectionCounter()
    for _, _, item in events:
        if isinstance(item, RangeMeasurement):
            reason = filt.add_range(item)
            if reason is None:
                ranges_used += 1
            else:
                range_rejections = range_rejections.add(reason)
        else:
            reason = filt.add_heading(item.time_s, item.heading_rad, item.turn_rate_rps)
            if reason is not None:
                heading_rejections = heading_rejections.add(reason)
    return ranges_used, range_rejections, heading_rejections


def _track(history: FilterHistory) -> Track:
    return Track(history.time_s, history.x_post, history.P_post)


def _dead_reckoning(attitude: Sequence[AttitudeSample], filtered: Track) -> np.ndarray:
    """Compass + mean filtered speed from the filter's first position, no current (Fig. 12c)."""
    start_time = float(filtered.time_s[0])
    samples = [a for a in attitude if a.time_s >= start_time]
    if not samples:
        return np.empty((0, 3))
    times = np.array([a.time_s for a in samples])
    headings = np.array([a.heading_rad for a in samples])
    speed = float(np.mean(filtered.x[:, StateIndex.SPEED]))
    start_ne = (float(filtered.x[0, StateIndex.NORTH]), float(filtered.x[0, StateIndex.EAST]))
    positions = dead_reckon(times, headings, speed, start_ne)
    return np.column_stack([times, positions])


def _counts(counter: RejectionCounter) -> dict[str, int]:
    return {reason.value: count for reason, count in counter.counts().items()}


def estimate(
    pings: Sequence[Ping],
    attitude: Sequence[AttitudeSample],
    config: EstimatorConfig,
    truth: Truth | None = None,
) -> EstimateResult:
    """Run the whole offline estimation (see the module docstring).

    Args:
        pings: Logged interrogations, time-ordered.
        attitude: Attitude samples (depth, compass, optional turn rate), strictly time-ordered.
        config: Estimator configuration.
        truth: Optional reference track for the error figures.

    Raises:
        EstimationError: No static fix could initialise the filter.
    """
    started = time.perf_counter()
    preprocessor = RangePreprocessor(config)
    track = AttitudeTrack(attitude, config.attitude_max_gap_s)
    outcomes = [preprocessor.process_with_track(ping, track) for ping in pings]
    ranges = sorted(
        (m for m in outcomes if isinstance(m, RangeMeasurement)), key=lambda m: m.time_s
    )
    fixes = static_fixes(ranges, config.cycle_s)
    filt = TrackSupervisor(config)
    ranges_used, filter_rejections, heading_rejections = _run_filter(filt, ranges, attitude)
    history = filt.history()
    if len(history.time_s) == 0:
        raise EstimationError(
            f"no static fix to start the filter: {len(ranges)} usable ranges of "
            f"{len(pings)} pings; need one range from each of >= 3 beacons within "
            f"{config.cycle_s} s"
        )
    filtered = _track(history)
    smoothed_track = rts_smooth(history)
    smoothed = Track(smoothed_track.time_s, smoothed_track.x, smoothed_track.P)
    range_rejections = preprocessor.rejections.merged(filter_rejections)
    last = smoothed.x[-1]
    status = filt.status
    summary: dict[str, Any] = {
        "pings_total": len(pings),
        "no_response": range_rejections.counts()[Rejection.NO_RESPONSE],
        "ranges_used": ranges_used,
        "ranges_rejected": _counts(range_rejections),
        "ranges_rejected_total": range_rejections.total(),
        "headings_total": len(attitude),
        "headings_rejected": {k: v for k, v in _counts(heading_rejections).items() if v},
        "fixes": len(fixes),
        "filter_health": {
            "final": status.health.value,
            "divergences": status.divergences,
            "reinitialisations": status.reinitialisations,
        },
        "epochs": len(filtered.time_s),
        "final_smoothed": {
            "speed_mps": float(last[StateIndex.SPEED]),
            "current_north_mps": float(last[StateIndex.CURRENT_NORTH]),
            "current_east_mps": float(last[StateIndex.CURRENT_EAST]),
        },
        "config": config_to_mapping(config),
    }
    if truth is not None:
        summary["truth"] = _truth_summary(truth, fixes, filtered, smoothed)
    summary["runtime_s"] = time.perf_counter() - started
    return EstimateResult(
        filtered, smoothed, fixes, _dead_reckoning(attitude, filtered), truth, summary
    )
