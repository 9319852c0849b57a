"""Offline estimation: logged pings, attitude and position fixes → fixes, EKF track, RTS track.

Steps (report Secs. 3-5, and beyond them for real data):

1. The difference filter's bound from the record's own slant-range rates
   (``gates.difference_from_data``), then every ping through :class:`~lbl_estimator.preprocess.
   RangePreprocessor` (the vehicle's depth and attitude interpolated where needed).
2. The noise levels from the record itself (``noise.estimate``: :mod:`lbl_estimator.
   noise_estimation`, EM over the filter and the smoother), and the motion model that explains
   the record best (``choose_motion_model``: the report's and the turn-rate state, each with
   its own estimated noise, by their innovation log-likelihood).
3. The accepted ranges, the compass readings and the position fixes merged in time order into
   ``supervisor.TrackSupervisor``; its history smoothed by ``smoother.rts_smooth``. Every epoch
   is marked observed or not (``health.unobserved_after_s``; :func:`observed_epochs`).
4. One least-squares fix per ranging cycle (Sec. 3.1; Sec. 5: after every third range); slant
   ranges give motion-compensated fixes (each range referred to the fix's time with the
   smoothed track's ground velocity), and a fix whose ranges disagree with each other (the
   chi-square gate of ``health.fix_gate_probability``) is left out and counted.
5. A dead-reckoned track from the compass and the filter's mean speed for comparison (Sec. 6,
   Fig. 12c), and ``summary.json``: counts, the noise and model chosen, every start of the
   filter with its cause, the consistency of the smoothed track with the fixes' own ranges, and
   with a truth its errors (over every epoch, the observed ones, the fix epochs) and NEES.

:func:`surfacing_check` is the held-out check of a day with position fixes: each given fix
against the track computed without it.

Units: s, m, rad, m/s.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np

from lbl_estimator.config import (
    EstimatorConfig,
    NoiseConfig,
    RangeBias,
    SmootherMethod,
    config_to_mapping,
    nominal_sound_speed_mps,
    sound_speed_model,
    to_mapping,
)
from lbl_estimator.dead_reckoning import dead_reckon
from lbl_estimator.ekf import FilterHistory, StateLayout, ground_velocity
from lbl_estimator.errors import EstimationError
from lbl_estimator.noise_estimation import estimate_noise, innovation_log_likelihood
from lbl_estimator.outliers import RejectionCounter
from lbl_estimator.preprocess import AttitudeTrack, RangePreprocessor, difference_speed_from_data
from lbl_estimator.ranging import in_plane_range
from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.smoother import rts_smooth
from lbl_estimator.static_fix import (
    StaticFix,
    common_bias_shift_ne,
    fix_from_ranges,
    fix_groups,
    group_into_cycles,
    motion_fix,
)
from lbl_estimator.supervisor import SURFACE_SPEED_STD_MPS, Gates, TrackSupervisor
from lbl_estimator.types import (
    AttitudeSample,
    MotionModel,
    Ping,
    PositionFix,
    RangeMeasurement,
    Rejection,
    StateIndex,
)

if TYPE_CHECKING:
    from lbl_estimator import batch

__all__ = [
    "SURFACING_GAP_S",
    "TRACK_COLUMNS",
    "CycleFix",
    "EstimateResult",
    "SurfacingCheck",
    "Track",
    "TrackRow",
    "estimate",
    "observed_epochs",
    "position_error_m",
    "smoothed_by_batch",
    "static_fixes",
    "surfacing_check",
    "surfacing_summary",
    "surfacings",
    "track_rows",
]

#: Columns of ``filter.csv`` and ``smoothed.csv``, in order (``observed``: 1 or 0).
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
    "observed",
)

#: chi-square (2 dof) 95 % quantile: inside the 2.45-sigma ellipse.
_CHI2_2DOF_95 = 5.991
#: chi-square (2 dof) 99 % quantile: a fix's ranges explained worse than this by the smoothed
#: track than by the fix itself count against the track.
_CHI2_2DOF_99 = 9.210


class Track(NamedTuple):
    """State estimates at the measurement epochs: time_s (n,), x (n, d), P (n, d, d), and
    whether each epoch was observed (n,) bool (None: not computed)."""

    time_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    observed: np.ndarray | None = None


class TrackRow(NamedTuple):
    """One row of ``filter.csv`` / ``smoothed.csv`` (heading in degrees, 0-360, clockwise;
    observed 1 or 0)."""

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
    observed: int


class CycleFix(NamedTuple):
    """A static least-squares fix, the beacons of the ranging cycle it came from, and how far
    a range bias common to the cycle's ranges moves it, (north, east) m per m
    (:func:`static_fix.common_bias_shift_ne`)."""

    fix: StaticFix
    beacon_ids: tuple[int, ...]
    bias_shift_ne: tuple[float, float] = (0.0, 0.0)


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
        config: The configuration the final pass used (the estimated noise and the chosen
            motion model in it).
        history: The final filter pass's history.
    """

    filter: Track
    smoothed: Track
    fixes: tuple[CycleFix, ...]
    dead_reckoning: np.ndarray
    truth: Truth | None
    summary: dict[str, Any]
    config: EstimatorConfig | None = None
    history: FilterHistory | None = None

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
    observed = np.ones(len(track.time_s), dtype=bool) if track.observed is None else track.observed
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
    rows = zip(*(column.tolist() for column in columns), observed.tolist(), strict=True)
    return tuple(TrackRow._make([*values, int(flag)]) for *values, flag in rows)


def _observed_count(track: Track) -> int:
    """How many epochs of ``track`` are observed."""
    assert track.observed is not None  # estimate() computes it for both of its tracks
    return int(np.sum(track.observed))


def observed_epochs(history: FilterHistory, span_s: float, *, smoothed: bool) -> np.ndarray:
    """Whether each epoch of ``history`` is observed: within ``span_s`` (s) after a range or a
    position fix of its own track segment (the filter), or within ``span_s`` of one on either
    side (the smoothed track, which also uses what comes later). An "init" epoch starts from
    ranges or a fix and is observed."""
    times = history.time_s
    observation = np.isin(history.kind, ("range", "position", "init"))
    segment = np.cumsum(history.kind == "init")
    flags = np.zeros(len(times), dtype=bool)
    for label in np.unique(segment):
        rows = np.nonzero(segment == label)[0]
        seen = times[rows[observation[rows]]]
        if seen.size == 0:
            continue
        t = times[rows]
        before = np.searchsorted(seen, t, side="right") - 1
        since = np.where(before >= 0, t - seen[np.maximum(before, 0)], np.inf)
        if smoothed:
            after = np.minimum(before + 1, seen.size - 1)
            until = np.where(seen[after] >= t, seen[after] - t, np.inf)
            since = np.minimum(since, until)
        flags[rows] = since <= span_s
    return flags


def static_fixes(
    ranges: Sequence[RangeMeasurement],
    cycle_s: float,
    track: Track | None = None,
    gates: Gates | None = None,
    *,
    bias_shifts: bool = False,
) -> tuple[tuple[CycleFix, ...], int]:
    """One least-squares fix per ranging cycle with >= 3 distinct beacons (report Sec. 3.1);
    with the number of cycles left out because their ranges disagree with each other. With
    ``bias_shifts`` each fix carries how far a common range bias moves it (``bias_shift_ne``;
    (0, 0) otherwise, and the work, ~0.2 ms a fix, is saved).

    In-plane ranges: the report's cycles (one range per beacon), each fix starting from the
    previous one. Slant ranges: every range of the cycle (a beacon may repeat), each referred to
    the fix's time (the ranges' mean time) with the ground velocity of ``track`` at its nearest
    epoch (motion-compensated; still without a track), and a fix whose normalised residuals fail
    ``gates`` (chi-square, n − 2 dof) is left out. A cycle whose fix fails (singular geometry,
    no convergence) gives no fix.
    """
    fixes: list[CycleFix] = []
    previous: tuple[float, float] | None = None
    inconsistent = 0
    slant = bool(ranges) and ranges[0].round_trip is not None
    groups = fix_groups(ranges, cycle_s) if slant else group_into_cycles(ranges, cycle_s)
    for cycle in groups:
        if len({m.beacon_id for m in cycle}) < 3:
            continue
        velocity = (0.0, 0.0)
        try:
            if slant:
                time_s = float(np.mean([m.time_s for m in cycle]))
                if track is not None:
                    velocity = _velocity_at(track, time_s, cycle_s)
                fix = motion_fix(cycle, time_s, velocity, initial_ne=previous)
            else:
                fix = fix_from_ranges(cycle, initial_ne=previous)
            shift_ne = common_bias_shift_ne(cycle, fix, velocity) if bias_shifts else (0.0, 0.0)
        except EstimationError:
            continue
        if slant and gates is not None:
            variances = np.array([m.variance_m2 for m in cycle])
            residual2 = float(np.sum(fix.residuals_m**2 / variances))
            if not gates.fix_consistent(residual2, len(cycle)):
                inconsistent += 1
                continue
        previous = (fix.north_m, fix.east_m)
        shift_north, shift_east = (float(value) for value in shift_ne)
        fixes.append(CycleFix(fix, tuple(m.beacon_id for m in cycle), (shift_north, shift_east)))
    return tuple(fixes), inconsistent


def _nearest_epoch(times_s: np.ndarray, time_s: float) -> int:
    """Index of the epoch nearest ``time_s`` in the time-ordered ``times_s`` (s; not empty): of
    equally near ones the first, as ``argmin(|times_s − time_s|)`` picks it."""
    after = int(np.searchsorted(times_s, time_s))
    if after == 0:
        return 0
    before = int(np.searchsorted(times_s, times_s[after - 1]))  # the first of equal times
    if after == len(times_s) or time_s - times_s[before] <= times_s[after] - time_s:
        return before
    return after


def _velocity_at(track: Track, time_s: float, within_s: float) -> tuple[float, float]:
    """Ground velocity of the track's epoch nearest ``time_s`` (m/s); 0 if none within
    ``within_s`` (s)."""
    k = _nearest_epoch(track.time_s, time_s) if len(track.time_s) else -1
    if k < 0 or abs(float(track.time_s[k]) - time_s) > within_s:
        return 0.0, 0.0
    return ground_velocity(track.x[k])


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


def _track_errors(truth: Truth, track: Track, fix_times: np.ndarray) -> dict[str, Any]:
    """RMSE over every epoch, the observed ones and the epochs nearest the fixes; the share of
    epochs inside their 2.45σ ellipse and the mean NEES (2 dof), over the observed epochs."""
    n, e = StateIndex.NORTH, StateIndex.EAST
    inside = (track.time_s >= truth.time_s[0]) & (track.time_s <= truth.time_s[-1])
    error = np.column_stack(
        [
            track.x[:, n] - np.interp(track.time_s, truth.time_s, truth.north_m),
            track.x[:, e] - np.interp(track.time_s, truth.time_s, truth.east_m),
        ]
    )
    distance = np.hypot(*error.T)
    observed = inside & (True if track.observed is None else track.observed)
    with np.errstate(all="ignore"):
        nees = np.einsum("ni,nij,nj->n", error, np.linalg.pinv(track.P[:, :2, :2]), error)
    at_fixes = np.array([], dtype=int)
    if fix_times.size and len(track.time_s):
        at_fixes = np.unique(
            np.clip(np.searchsorted(track.time_s, fix_times), 0, len(track.time_s) - 1)
        )
    return {
        "rmse_m": _rmse(distance[inside]),
        "rmse_observed_m": _rmse(distance[observed]),
        "rmse_at_fixes_m": _rmse(distance[at_fixes]) if at_fixes.size else None,
        "inside_2_45_sigma": float(np.mean(nees[observed] <= _CHI2_2DOF_95))
        if observed.any()
        else None,
        "nees_mean": float(np.mean(nees[observed])) if observed.any() else None,
    }


def _truth_summary(
    truth: Truth, fixes: Sequence[CycleFix], filtered: Track, smoothed: Track
) -> dict[str, Any]:
    fix_time = np.array([f.fix.time_s for f in fixes])
    fix_north = np.array([f.fix.north_m for f in fixes])
    fix_east = np.array([f.fix.east_m for f in fixes])
    filter_errors = _track_errors(truth, filtered, fix_time)
    smoother_errors = _track_errors(truth, smoothed, fix_time)
    summary: dict[str, Any] = {
        "rmse_fixes_m": _rmse(position_error_m(truth, fix_time, fix_north, fix_east)[1]),
        "rmse_filter_m": filter_errors["rmse_m"],
        "rmse_smoother_m": smoother_errors["rmse_m"],
        "filter": filter_errors,
        "smoother": smoother_errors,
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


class _Record(NamedTuple):
    """The measurements of a record, time-ordered, as the supervisor takes them, and the ids
    of the beacons its ranges come from."""

    events: list[tuple[float, int, RangeMeasurement | AttitudeSample | PositionFix | float | bool]]
    beacons: tuple[int, ...]


def _record(
    ranges: Sequence[RangeMeasurement],
    attitude: Sequence[AttitudeSample],
    fixes: Sequence[PositionFix],
    epochs_s: Sequence[float] = (),
    dive_spans_s: Sequence[tuple[float, float]] = (),
) -> _Record:
    """Compass readings first at equal times, then position fixes, then ranges, then epochs,
    then each dive's start (the glider leaves the surface) and end (it surfaces)."""
    events: list[tuple[float, int, Any]] = [(a.time_s, 0, a) for a in attitude]
    events += [(f.time_s, 1, f) for f in fixes]
    events += [(m.time_s, 2, m) for m in ranges]
    events += [(t, 3, t) for t in epochs_s]
    for start_s, end_s in dive_spans_s:
        events += [(start_s, 4, False), (end_s, 4, True)]
    events.sort(key=lambda event: (event[0], event[1]))
    return _Record(events, tuple(sorted({m.beacon_id for m in ranges})))


class _Pass(NamedTuple):
    supervisor: TrackSupervisor
    ranges_used: int
    range_rejections: RejectionCounter
    heading_rejections: RejectionCounter
    fixes_used: int
    fix_rejections: RejectionCounter
    fixes_not_applied: dict[str, int]


def _run(record: _Record, config: EstimatorConfig) -> _Pass:
    """One filter pass over the record; counts used and rejected of each kind. A position fix
    neither refused nor applied as an update is counted by what it did instead (the keys of
    ``fixes_not_applied``): ``started_the_filter`` (the filter had no state and started at the
    fix) or ``before_start`` (no state and no compass heading yet: nothing)."""
    filt = TrackSupervisor(config, beacons=record.beacons)
    ranges_used = fixes_used = 0
    fixes_not_applied = {"started_the_filter": 0, "before_start": 0}
    rejections = {kind: RejectionCounter() for kind in (0, 1, 2)}
    for t, kind, item in record.events:
        if kind == 3:
            filt.add_epoch(item)  # type: ignore[arg-type]
            continue
        if kind == 4:
            filt.add_surfacing(t, surfaced=bool(item))
            continue
        if kind == 2:
            reason = filt.add_range(item)  # type: ignore[arg-type]
        elif kind == 1:
            had_state = filt.state is not None
            reason = filt.add_position(item)  # type: ignore[arg-type]
        else:
            sample: AttitudeSample = item  # type: ignore[assignment]
            reason = filt.add_heading(sample.time_s, sample.heading_rad, sample.turn_rate_rps)
        if reason is not None:
            rejections[kind] = rejections[kind].add(reason)
        elif kind == 2:
            ranges_used += 1
        elif kind == 1 and had_state:
            fixes_used += 1
        elif kind == 1:
            started = filt.state is not None
            fixes_not_applied["started_the_filter" if started else "before_start"] += 1
    return _Pass(
        filt,
        ranges_used,
        rejections[2],
        rejections[0],
        fixes_used,
        rejections[1],
        {k: v for k, v in fixes_not_applied.items() if v},
    )


def _with_range_variance(record: _Record, variance_m2: float | None) -> _Record:
    """The record with every range's variance replaced by ``variance_m2`` (m²; None: as the
    preprocessor gave it)."""
    if variance_m2 is None:
        return record
    return _Record(
        [
            (
                t,
                kind,
                cast(RangeMeasurement, item).with_variance(variance_m2) if kind == 2 else item,
            )
            for t, kind, item in record.events
        ],
        record.beacons,
    )


def _history(record: _Record, config: EstimatorConfig) -> FilterHistory:
    record = _with_range_variance(record, config.noise.range_variance_m2)
    history = _run(record, config).supervisor.history()
    if len(history.time_s) == 0:
        raise EstimationError("nothing started the filter")
    return history


def _score(history: FilterHistory, rejected: int, gate_nis: float, parameters: int) -> float:
    """A motion model's score: its innovation log-likelihood, each range it gated counted at
    the gate's value (−gate/2), less the number of noise levels it estimates (Akaike)."""
    penalty = 0.5 * gate_nis * rejected if math.isfinite(gate_nis) else 0.0
    return innovation_log_likelihood(history) - penalty - parameters


#: The expectation-maximisation starts from the configured process noise times this: from an
#: over-estimate the filter follows the data and EM shrinks W in a few passes; from a glider's
#: small defaults it grows W only slowly (on the GNSS-A ship, 6 passes from the defaults left
#: the speed density at 1.4e-6 m²/s³ against the truth's 3e-4, and 45 restarts).
EM_SEED_FACTOR = 1000.0


def _em_seed(noise: NoiseConfig) -> NoiseConfig:
    """The noise levels the estimation starts from (EM_SEED_FACTOR)."""
    return dataclasses.replace(
        noise,
        process_noise_psd=tuple(EM_SEED_FACTOR * q for q in noise.process_noise_psd),
        turn_rate_psd=EM_SEED_FACTOR * noise.turn_rate_psd,
    )


def _estimated_config(
    record: _Record, config: EstimatorConfig
) -> tuple[EstimatorConfig, dict[str, Any]]:
    """The configuration with the noise estimated from the record (and, with
    ``choose_motion_model``, the motion model chosen by its score); the report of it."""
    if not config.noise.estimate:
        return config, {"estimated": False}
    models = (
        (MotionModel.REPORT, MotionModel.TURN_RATE_STATE)
        if config.choose_motion_model
        else (config.motion_model,)
    )
    gate = Gates.from_config(config).range_nis
    candidates: dict[str, dict[str, Any]] = {}
    best: tuple[float, EstimatorConfig] | None = None
    for model in models:
        trial = dataclasses.replace(config, motion_model=model)
        layout = StateLayout.from_config(trial, record.beacons)
        try:
            found = estimate_noise(
                lambda noise, base=trial: _history(  # type: ignore[misc]
                    record, dataclasses.replace(base, noise=noise)
                ),
                layout,
                _em_seed(trial.noise),
                iterations=config.noise.estimate_iterations,
            )
        except EstimationError as err:
            candidates[model.value] = {"failed": str(err)}
            continue
        chosen = dataclasses.replace(trial, noise=found.noise)
        final = _run(_with_range_variance(record, found.noise.range_variance_m2), chosen)
        rejected = final.range_rejections.counts()[Rejection.INNOVATION_GATE]
        parameters = 4 + (layout.core == 7) + 2 * bool(layout.biases) + layout.depth + 2
        score = _score(final.supervisor.history(), rejected, gate, parameters)
        candidates[model.value] = {
            "score": score,
            "passes": found.passes,
            "converged": found.converged,
            "innovation_gated": rejected,
            "noise": to_mapping(found.noise),
        }
        if best is None or score > best[0]:
            best = (score, chosen)
    if best is None:
        raise EstimationError(
            "no motion model could be run on the record: "
            + "; ".join(f"{k}: {v['failed']}" for k, v in candidates.items())
        )
    return best[1], {
        "estimated": True,
        "motion_model": best[1].motion_model.value,
        "candidates": candidates,
    }


def _track(history: FilterHistory, observed: np.ndarray) -> Track:
    return Track(history.time_s, history.x_post, history.P_post, observed)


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


def _with_difference_bound(pings: Sequence[Ping], config: EstimatorConfig) -> EstimatorConfig:
    """``config`` with the difference filter's bound widened to the record's own range rates
    (``gates.difference_from_data``)."""
    if not config.gates.difference_from_data:
        return config
    speed = nominal_sound_speed_mps(sound_speed_model(config.sound_speed))
    from_data = difference_speed_from_data(pings, speed)
    if from_data is None or from_data <= config.gates.difference_max_speed_mps:
        return config
    gates = dataclasses.replace(config.gates, difference_max_speed_mps=min(from_data, 100.0))
    return dataclasses.replace(config, gates=gates)


def _fixes_explained(
    fixes: Sequence[CycleFix], smoothed: Track, bias_std_m: float = 0.0
) -> dict[str, Any]:
    """How well the smoothed track explains each fix's own ranges, against the fix itself: the
    Mahalanobis distance² of the track from the fix is the extra normalised squared range
    residual the track leaves (chi-square, 2 dof, if both are right). The fix's covariance
    here holds, besides its white range noise, a range bias common to its ranges of
    ``bias_std_m`` (m; ``range_bias: common``), which moves the fix by its ``bias_shift_ne``
    per metre while the track estimates it. A share beyond the 99 % quantile far above 1 %
    says the track is worse than the fixes."""
    if not fixes or not len(smoothed.time_s):
        return {"fixes": 0}
    excess = []
    for cycle in fixes:
        fix = cycle.fix
        k = _nearest_epoch(smoothed.time_s, fix.time_s)
        offset = smoothed.x[k, :2] - np.array([fix.north_m, fix.east_m])
        lag = fix.time_s - float(smoothed.time_s[k])
        offset += np.array(ground_velocity(smoothed.x[k])) * lag
        shift = np.array(cycle.bias_shift_ne)
        covariance = fix.covariance + bias_std_m**2 * np.outer(shift, shift)
        try:
            excess.append(float(offset @ np.linalg.solve(covariance, offset)))
        except np.linalg.LinAlgError:
            continue
    values = np.array(excess)
    share = float(np.mean(values > _CHI2_2DOF_99)) if values.size else 0.0
    return {
        "fixes": int(values.size),
        "median_excess": float(np.median(values)) if values.size else None,
        "share_beyond_99": share,
        "track_worse_than_fixes": bool(share > 0.05),
    }


def smoothed_by_batch(summary: Mapping[str, Any]) -> bool:
    """Whether the smoothed track of ``summary`` (summary.json's content) is the batch
    smoother's (``smoother.method`` batch, solved); False for the RTS's, also when the batch
    solve failed and its RTS track was kept."""
    smoother = summary.get("smoother") or {}
    return bool(smoother.get("method") == SmootherMethod.BATCH.value)


def _common_bias_std_m(config: EstimatorConfig) -> float:
    """σ of the range bias common to all ranges, m: ``noise.range_bias_std_m`` with
    ``range_bias: common``, else 0."""
    return config.noise.range_bias_std_m if config.range_bias is RangeBias.COMMON else 0.0


#: The batch smoother needs every process-noise density positive; the filter's N and E
#: densities are 0 by default (noise-free kinematics, as in the report), and so is any the EM
#: drove to 0. Such a density enters the batch as this, per second.
BATCH_PSD_FLOOR = 1e-9


def _batch_config(config: EstimatorConfig) -> batch.BatchConfig:
    """The batch smoother's noise: the filter's (as it used them, estimated or configured):
    W of (N, E, ψ, Va, Vx, Vy) floored at BATCH_PSD_FLOOR, ``noise.turn_rate_psd`` for ω, each
    range's own variance, the compass variance, and ``range_bias: common`` as its Gauss-Markov
    bias state of the same σ and τ; at a glider's dive ends Va's jump of spread
    ``initial_state.std`` and at its surfacings Va = 0 of σ SURFACE_SPEED_STD_MPS, as the
    filter's (:meth:`~lbl_estimator.supervisor.TrackSupervisor.add_surfacing`)."""
    from lbl_estimator.batch import BatchConfig  # noqa: PLC0415 (start-up: see _batch_smoothed)

    noise = config.noise
    psd = (*noise.process_noise_psd, noise.turn_rate_psd)
    return BatchConfig(
        psd=tuple(max(q, BATCH_PSD_FLOOR) for q in psd),
        range_variance_m2=None,
        heading_variance_rad2=noise.heading_variance_rad2,
        max_nfev=config.smoother.max_evaluations,
        range_bias_std_m=_common_bias_std_m(config),
        range_bias_time_s=noise.range_bias_time_s,
        robust_threshold_sigma=config.smoother.robust_threshold_sigma,
        speed_release_std_mps=config.initial_state.std[StateIndex.SPEED],
        surface_speed_std_mps=SURFACE_SPEED_STD_MPS,
    )


def _batch_ranges(
    ranges: Sequence[RangeMeasurement],
) -> tuple[list[RangeMeasurement], np.ndarray, int]:
    """The batch smoother's in-plane ranges: an in-plane range as it is; a slant-model round
    trip (``round_trip``) as the in-plane range between the means of its two legs' beacon and
    vehicle transducer positions, at the mean of the legs' times, its variance carried onto
    the plane to first order, with the vehicle transducer's mean horizontal offset from the
    tracked point (its lever arm). Also the offsets (r, 2), m, and how many round trips had no
    in-plane range (slant ≤ depth difference) and were left out."""
    kept: list[RangeMeasurement] = []
    offsets: list[tuple[float, float]] = []
    for m in ranges:
        trip = m.round_trip
        if trip is None:
            kept.append(m)
            offsets.append((0.0, 0.0))
            continue
        assert trip.vehicle_depth_m is not None  # config: vehicle.depth attitude with batch
        beacon = np.mean(trip.beacon_ned_m, axis=0)
        offset = np.mean(trip.vehicle_offset_ned_m, axis=0)
        vehicle_depth_m = float(np.mean(trip.vehicle_depth_m)) + float(offset[2])
        try:
            range_m, variance_m2 = in_plane_range(
                m.range_m, vehicle_depth_m, float(beacon[2]), m.variance_m2
            )
        except EstimationError:
            continue
        kept.append(
            RangeMeasurement(
                m.time_s + float(np.mean(trip.vehicle_delay_s)),
                m.beacon_id,
                float(beacon[0]),
                float(beacon[1]),
                range_m,
                variance_m2,
                m.range_m,
            )
        )
        offsets.append((float(offset[0]), float(offset[1])))
    return kept, np.array(offsets).reshape(-1, 2), len(ranges) - len(kept)


def _accepted_fixes(fixes: Sequence[PositionFix], history: FilterHistory) -> list[PositionFix]:
    """The position fixes the filter took as updates (the rest its gate refused, or came
    before it started)."""
    taken = set(history.time_s[history.kind == "position"].tolist())
    return [f for f in fixes if f.time_s in taken]


def _batch_smoothed(
    ranges: Sequence[RangeMeasurement],
    attitude: Sequence[AttitudeSample],
    config: EstimatorConfig,
    rts: Track,
    *,
    position_fixes: Sequence[PositionFix] = (),
    dive_spans_s: Sequence[tuple[float, float]] = (),
) -> tuple[Track, dict[str, Any]]:
    """``smoother.method`` batch: the batch MAP smoother over all ranges and compass readings,
    the position fixes given (those the filter took) and the glider's dive spans as the filter
    treats them (:func:`lbl_estimator.batch.build_record`), started from the RTS track ``rts``,
    interpolated onto the RTS track's epochs (its observed flags kept), and the report of it for
    summary.json. On a failed solve: ``rts`` and why."""
    # start-up: the batch module's scipy.sparse and scipy.linalg take about 0.5 s to import
    from lbl_estimator.batch import (  # noqa: PLC0415
        batch_map_smooth,
        build_record,
        initial_from_track,
    )

    batch_config = _batch_config(config)
    in_plane, offsets, not_projected = _batch_ranges(ranges)
    try:
        record = build_record(
            in_plane,
            attitude,
            batch_config,
            offsets,
            position_fixes=position_fixes,
            dive_spans_s=dive_spans_s,
        )
        initial = initial_from_track(record, rts.time_s, rts.x[:, : len(StateIndex)])
        batch = batch_map_smooth(record, initial, batch_config)
    except EstimationError as err:
        return rts, {"method": SmootherMethod.RTS.value, "batch_failed": str(err)}
    times = rts.time_s
    x = np.column_stack([np.interp(times, batch.time_s, column) for column in batch.x.T])
    flat = batch.P.reshape(len(batch.time_s), -1)
    P = np.column_stack([np.interp(times, batch.time_s, column) for column in flat.T])
    report = {
        "method": SmootherMethod.BATCH.value,
        "psd": list(batch_config.psd),
        "heading_variance_rad2": batch_config.heading_variance_rad2,
        "range_bias_std_m": batch_config.range_bias_std_m,
        "range_bias_time_s": batch_config.range_bias_time_s,
        "robust_threshold_sigma": batch_config.robust_threshold_sigma,
        "max_evaluations": batch_config.max_nfev,
        "evaluations": batch.nfev,
        "converged": batch.message.startswith("converged"),
        "message": batch.message,
        "ranges": len(batch.range_weight),
        "ranges_down_weighted": int(np.sum(batch.range_weight < 1.0)),
        "ranges_below_half_weight": int(np.sum(batch.range_weight < 0.5)),
        "round_trips_without_in_plane_range": not_projected,
        "epochs": len(batch.time_s),
        "solve_time_s": batch.solve_time_s,
    }
    if position_fixes or dive_spans_s:  # a glider's day (the keys only then: as before without)
        report["position_fixes"] = len(record.position_epoch)
        report["surfacings"] = len(record.surface_epoch)
    return Track(times, x, P.reshape(len(times), *batch.P.shape[1:]), rts.observed), report


def _smoothed(
    history: FilterHistory,
    ranges: Sequence[RangeMeasurement],
    attitude: Sequence[AttitudeSample],
    config: EstimatorConfig,
    *,
    position_fixes: Sequence[PositionFix],
    dive_spans_s: Sequence[tuple[float, float]],
) -> tuple[Track, dict[str, Any]]:
    """The smoothed track of a filter pass (``history``) by ``smoother.method``, with its
    observed flags, and summary.json's ``smoother`` block: the RTS track, or the batch's
    started from it (:func:`_batch_smoothed`, from the ``position_fixes`` the pass took)."""
    rts = rts_smooth(history)
    observed = observed_epochs(history, config.health.unobserved_after_s, smoothed=True)
    smoothed = Track(rts.time_s, rts.x, rts.P, observed)
    if config.smoother.method is not SmootherMethod.BATCH:
        return smoothed, {"method": SmootherMethod.RTS.value}
    return _batch_smoothed(
        ranges,
        attitude,
        config,
        smoothed,
        position_fixes=_accepted_fixes(position_fixes, history),
        dive_spans_s=dive_spans_s,
    )


def estimate(
    pings: Sequence[Ping],
    attitude: Sequence[AttitudeSample],
    config: EstimatorConfig,
    truth: Truth | None = None,
    position_fixes: Sequence[PositionFix] = (),
    *,
    dive_spans_s: Sequence[tuple[float, float]] = (),
) -> EstimateResult:
    """Run the whole offline estimation (see the module docstring).

    Args:
        pings: Logged interrogations, time-ordered.
        attitude: Attitude samples (depth, compass, optional turn rate), strictly time-ordered.
        config: Estimator configuration.
        truth: Optional reference track for the error figures.
        position_fixes: Direct position measurements (surface GPS fixes), used when
            ``position_fixes.use``.
        dive_spans_s: (first, last sample time) of each of the glider's dives, s (its files):
            outside them it is at the surface and does not fly
            (:meth:`~lbl_estimator.supervisor.TrackSupervisor.add_surfacing`).

    Raises:
        EstimationError: Nothing could start the filter.
    """
    started = time.perf_counter()
    config = _with_difference_bound(pings, config)
    preprocessor = RangePreprocessor(config)
    track = AttitudeTrack(attitude, config.attitude_max_gap_s)
    outcomes = [preprocessor.process_with_track(ping, track) for ping in pings]
    ranges = sorted(
        (m for m in outcomes if isinstance(m, RangeMeasurement)), key=lambda m: m.time_s
    )
    fixes_in = tuple(position_fixes) if config.position_fixes.use else ()
    record = _record(ranges, attitude, fixes_in, (), dive_spans_s)
    try:
        config, noise_report = _estimated_config(record, config)
    except EstimationError:
        noise_report = {"estimated": False, "failed": "nothing started the filter"}
    variance = config.noise.range_variance_m2
    if variance is not None:
        ranges = [m.with_variance(variance) for m in ranges]
    final = _run(_with_range_variance(record, variance), config)
    filt = final.supervisor
    history = filt.history()
    if len(history.time_s) == 0:
        raise EstimationError(
            f"no static fix to start the filter: {len(ranges)} usable ranges of "
            f"{len(pings)} pings; need one range from each of >= 3 beacons within "
            f"{config.cycle_s} s"
        )
    span = config.health.unobserved_after_s
    filtered = _track(history, observed_epochs(history, span, smoothed=False))
    smoothed, smoother_report = _smoothed(
        history, ranges, attitude, config, position_fixes=fixes_in, dive_spans_s=dive_spans_s
    )
    bias_std_m = _common_bias_std_m(config)
    fixes, inconsistent = static_fixes(
        ranges, config.cycle_s, smoothed, Gates.from_config(config), bias_shifts=bias_std_m > 0.0
    )
    range_rejections = preprocessor.rejections.merged(final.range_rejections)
    last = smoothed.x[-1]
    status = filt.status
    starts = filt.starts
    summary: dict[str, Any] = {
        "pings_total": len(pings),
        "no_response": range_rejections.counts()[Rejection.NO_RESPONSE],
        "ranges_used": final.ranges_used,
        "ranges_rejected": _counts(range_rejections),
        "ranges_rejected_total": range_rejections.total(),
        "headings_total": len(attitude),
        "headings_rejected": {k: v for k, v in _counts(final.heading_rejections).items() if v},
        "position_fixes": {
            "given": len(position_fixes),
            "used": final.fixes_used,
            "rejected": {k: v for k, v in _counts(final.fix_rejections).items() if v},
            **({"not_applied": final.fixes_not_applied} if final.fixes_not_applied else {}),
        },
        "fixes": len(fixes),
        "fixes_inconsistent": inconsistent,
        "filter_health": {
            "final": status.health.value,
            "divergences": status.divergences,
            "reinitialisations": status.reinitialisations,
        },
        "starts": [
            {
                "time_s": s.time_s,
                "cause": s.cause.value,
                "divergence": None if s.divergence is None else s.divergence.value,
                "method": s.method,
            }
            for s in starts
        ],
        "epochs": len(filtered.time_s),
        "epochs_observed": {
            "filter": _observed_count(filtered),
            "smoother": _observed_count(smoothed),
        },
        "final_smoothed": {
            "speed_mps": float(last[StateIndex.SPEED]),
            "current_north_mps": float(last[StateIndex.CURRENT_NORTH]),
            "current_east_mps": float(last[StateIndex.CURRENT_EAST]),
        },
        "noise_estimation": noise_report,
        "smoother": smoother_report,
        "smoother_vs_fixes": _fixes_explained(fixes, smoothed, bias_std_m),
        "config": config_to_mapping(config),
    }
    if truth is not None:
        summary["truth"] = _truth_summary(truth, fixes, filtered, smoothed)
    summary["runtime_s"] = time.perf_counter() - started
    return EstimateResult(
        filtered,
        smoothed,
        fixes,
        _dead_reckoning(attitude, filtered),
        truth,
        summary,
        config,
        history,
    )


class SurfacingCheck(NamedTuple):
    """A held-out position fix against the track computed without it.

    Attributes:
        time_s: The fix's time, s.
        fix_north_m, fix_east_m: The fix, m.
        fix_sigma_m: Its stated accuracy per axis, m.
        north_m, east_m: The smoothed track at that time without the fix, m (NaN: no track
            there, e.g. the filter had not started).
        distance_m: Between the two, m (NaN without a track).
        sigma_m: The track's own standard deviation along the direction to the fix, m.
        normalised_distance: distance / sqrt(σ_track² + σ_fix²) along that direction.
        observed: Whether the track was observed at that time (ranges within
            health.unobserved_after_s).
    """

    time_s: float
    fix_north_m: float
    fix_east_m: float
    fix_sigma_m: float
    north_m: float
    east_m: float
    distance_m: float
    sigma_m: float
    normalised_distance: float
    observed: bool


def surfacing_check(
    pings: Sequence[Ping],
    attitude: Sequence[AttitudeSample],
    position_fixes: Sequence[PositionFix],
    config: EstimatorConfig,
    checked: Sequence[PositionFix],
    *,
    withhold_s: float = 0.0,
    dive_spans_s: Sequence[tuple[float, float]] = (),
) -> tuple[SurfacingCheck, ...]:
    """For each fix of ``checked`` (e.g. each dive's first fix at its surfacing): the position
    of the smoothed track at its time computed WITHOUT it (and without every fix within
    ``withhold_s`` of it; without any fix when ``position_fixes.use`` is false), against the
    fix. One filter-and-smoother pass per checked fix (the smoother of ``smoother.method``:
    with the batch, its track from the fixes that pass's filter took, started from its RTS), with
    ``config`` as it is (give it the configuration the full run chose, ``EstimateResult.config``,
    so no noise is re-estimated; ``dive_spans_s`` as given to :func:`estimate`).

    Raises:
        EstimationError: Nothing starts the filter.
    """
    config = dataclasses.replace(
        _with_difference_bound(pings, config),
        noise=dataclasses.replace(config.noise, estimate=False),
    )
    preprocessor = RangePreprocessor(config)
    track = AttitudeTrack(attitude, config.attitude_max_gap_s)
    ranges = sorted(
        (
            m
            for m in (preprocessor.process_with_track(p, track) for p in pings)
            if isinstance(m, RangeMeasurement)
        ),
        key=lambda m: m.time_s,
    )
    used = position_fixes if config.position_fixes.use else ()
    variance = config.noise.range_variance_m2
    batch_ranges = ranges if variance is None else [m.with_variance(variance) for m in ranges]
    results = []
    for target in checked:
        kept = [f for f in used if abs(f.time_s - target.time_s) > withhold_s]
        record = _record(ranges, attitude, kept, (target.time_s,), dive_spans_s)
        history = _run(record, config).supervisor.history()
        rows = np.nonzero((history.kind == "epoch") & (history.time_s == target.time_s))[0]
        if len(history.time_s) == 0 or rows.size == 0:
            results.append(_against_track(target, np.full(2, math.nan), np.full((2, 2), math.nan)))
            continue
        k = int(rows[-1])
        held_out, _ = _smoothed(
            history, batch_ranges, attitude, config, position_fixes=kept, dive_spans_s=dive_spans_s
        )
        x, P, observed = held_out.x[k], held_out.P[k], held_out.observed
        assert observed is not None  # _smoothed's tracks carry their observed flags
        results.append(_against_track(target, x[:2], P[:2, :2], bool(observed[k])))
    return tuple(results)


def _against_track(
    fix: PositionFix, track_ne_m: np.ndarray, covariance_m2: np.ndarray, observed: bool = False
) -> SurfacingCheck:
    """``fix`` against the track's (north, east) there, m, with its covariance, m² (NaN: no
    track there, every figure NaN)."""
    offset = np.array([fix.north_m, fix.east_m]) - track_ne_m
    distance = float(np.hypot(*offset))
    direction = offset / distance if distance > 0.0 else np.array([1.0, 0.0])
    sigma = math.sqrt(float(direction @ covariance_m2 @ direction))
    return SurfacingCheck(
        fix.time_s,
        fix.north_m,
        fix.east_m,
        math.sqrt(fix.variance_m2),
        float(track_ne_m[0]),
        float(track_ne_m[1]),
        distance,
        sigma,
        distance / math.sqrt(sigma**2 + fix.variance_m2),
        observed,
    )


#: Position fixes farther apart than this belong to different surfacings, s (a Seaglider's
#: surface interval lasts minutes; its dives last hours).
SURFACING_GAP_S = 600.0


def surfacings(
    fixes: Sequence[PositionFix], gap_s: float = SURFACING_GAP_S
) -> tuple[tuple[PositionFix, ...], ...]:
    """Time-ordered fixes grouped into surfacings: a new group after a gap longer than
    ``gap_s`` (s). The first fix of a group is the one a dive ends on."""
    groups: list[list[PositionFix]] = []
    for fix in sorted(fixes, key=lambda f: f.time_s):
        if groups and fix.time_s - groups[-1][-1].time_s <= gap_s:
            groups[-1].append(fix)
        else:
            groups.append([fix])
    return tuple(tuple(group) for group in groups)


def surfacing_summary(
    pings: Sequence[Ping],
    attitude: Sequence[AttitudeSample],
    position_fixes: Sequence[PositionFix],
    config: EstimatorConfig,
    gap_s: float = SURFACING_GAP_S,
    *,
    dive_spans_s: Sequence[tuple[float, float]] = (),
) -> dict[str, Any]:
    """The held-out surfacing check of a record, JSON-ready: for each surfacing after the
    first (:func:`surfacings`), its first fix against the smoothed track computed without any
    fix of that surfacing (:func:`surfacing_check`, ``withhold_s`` = ``gap_s``), and the median
    distance over the surfacings the track reached. ``config``: the configuration the full run
    used (``EstimateResult.config``); ``dive_spans_s`` as given to :func:`estimate`."""
    groups = surfacings(position_fixes, gap_s)
    checked = [group[0] for group in groups[1:]]
    spans = dive_spans_s
    checks = surfacing_check(
        pings, attitude, position_fixes, config, checked, withhold_s=gap_s, dive_spans_s=spans
    )
    rows = [check._asdict() for check in checks]
    for row in rows:
        for key, value in row.items():
            if isinstance(value, float) and not math.isfinite(value):
                row[key] = None
    reached = [c.distance_m for c in checks if math.isfinite(c.distance_m)]
    return {
        "surfacings": len(groups),
        "checked": len(checks),
        "median_distance_m": float(np.median(reached)) if reached else None,
        "checks": rows,
    }
