"""The glider's flight parameters from a tracked dive (report Secs. 1, 6, 7; Fig. 12f): speed
through the water from the track against the flight model's, the glide-path angle, and turn
rate against roll as a binned lookup table; written as CSV.

Estimation-core room (lbl_estimator): NumPy in, records and CSV out; no ROS, no plotting.

At each glider sample inside the track:

- **From the track**: velocity over ground is the central difference of the smoothed track
  (``rate_of_change`` on the track's own times, no difference across a gap longer than
  ``TRACK_MAX_GAP_S``), interpolated to the sample time; minus the current estimate when given
  (the smoother's `current_north/east_mps`) it is the horizontal velocity through the water.
  Vertical speed w = −dz/dt from the glider's own depth record. Speed through the water is
  √(horizontal² + w²), the glide-path angle atan2(w, horizontal), climbing positive.
- **From the model**: ``steady_flight_from_vertical_speed`` with the same w and the logged
  pitch and the dive's `.log` (or `.nc`) constants HD_A, HD_B, HD_C, RHO (report Fig. 12f:
  "vertical descent rate, pitch angle and hydrodynamic parameters").
- **Turn rate** is the compass's (``GliderRecord.attitude``), binned against roll separately for
  descents (pitch and w both negative) and climbs (both positive), since the Seaglider turns the
  other way for the same roll when climbing.

Units in the records and CSV columns: s, m, m/s, degrees where the column says `_deg`/`_dps`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from lbl_estimator.errors import InputError
from lbl_estimator.flight_model import SteadyFlight, steady_flight_from_vertical_speed
from lbl_estimator.glider_dives import GliderRecord, rate_of_change, turn_rate_rps
from lbl_estimator.readers.seaglider import DiveRecord, FlightModelParams

__all__ = [
    "ROLL_BIN_DEG",
    "TRACK_MAX_GAP_S",
    "DiveFlight",
    "FlightParameters",
    "TurnRateBin",
    "by_dive",
    "flight_parameters",
    "turn_rate_by_roll",
    "write_by_dive_csv",
    "write_flight_parameters_csv",
    "write_turn_rate_table_csv",
]

#: Longest interval between two track epochs that the track velocity is differenced over, s
#: (the ranging cycle is 12 s; longer gaps are surfacings or lost ranges).
TRACK_MAX_GAP_S = 60.0
#: Width of the roll bins of the turn-rate table, deg (centred on multiples of it).
ROLL_BIN_DEG = 5.0


@dataclass(frozen=True, eq=False)
class FlightParameters:
    """One row per glider sample inside the track (arrays of equal length).

    Attributes:
        dive: Dive number. time_s: UTC epoch s. depth_m: m.
        pitch_deg, roll_deg, heading_deg: As logged (heading true). turn_rate_dps: Compass.
        vertical_speed_mps: −dz/dt from the glider's depth, up positive.
        track_horizontal_speed_mps, track_speed_mps, track_glide_angle_deg: From the track
            (through the water when a current was given, else over ground).
        model_speed_mps, model_horizontal_speed_mps, model_glide_angle_deg: The flight model
            from w and pitch (NaN where it has no steady flight).
    """

    dive: np.ndarray
    time_s: np.ndarray
    depth_m: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    heading_deg: np.ndarray
    turn_rate_dps: np.ndarray
    vertical_speed_mps: np.ndarray
    track_horizontal_speed_mps: np.ndarray
    track_speed_mps: np.ndarray
    track_glide_angle_deg: np.ndarray
    model_speed_mps: np.ndarray
    model_horizontal_speed_mps: np.ndarray
    model_glide_angle_deg: np.ndarray


@dataclass(frozen=True, slots=True)
class TurnRateBin:
    """Turn rate for one roll bin and phase.

    Attributes:
        phase: "descent" or "climb". roll_low_deg, roll_high_deg: Bin edges, deg.
        samples: Samples in the bin. roll_mean_deg: Their mean roll, deg.
        turn_rate_mean_dps, turn_rate_std_dps: Mean and standard deviation of the compass turn
            rate, deg/s (std NaN with one sample).
    """

    phase: str
    roll_low_deg: float
    roll_high_deg: float
    samples: int
    roll_mean_deg: float
    turn_rate_mean_dps: float
    turn_rate_std_dps: float


@dataclass(frozen=True, slots=True)
class DiveFlight:
    """One dive's flight parameters in brief: means over its samples with both the track's and
    the model's values, and their RMS differences (m/s, deg; glide angles as magnitudes)."""

    dive: int
    samples: int
    track_speed_mps: float
    model_speed_mps: float
    speed_rms_difference_mps: float
    track_glide_angle_deg: float
    model_glide_angle_deg: float
    glide_angle_rms_difference_deg: float


def by_dive(params: FlightParameters) -> tuple[DiveFlight, ...]:
    """Per dive (in dive order): the track against the flight model (see DiveFlight)."""
    both = np.isfinite(params.track_speed_mps) & np.isfinite(params.model_speed_mps)
    both &= np.isfinite(params.track_glide_angle_deg) & np.isfinite(params.model_glide_angle_deg)
    rows = []
    for dive in np.unique(params.dive):
        use = both & (params.dive == dive)
        if not use.any():
            continue
        track_angle = np.abs(params.track_glide_angle_deg[use])
        model_angle = np.abs(params.model_glide_angle_deg[use])
        speed_difference = params.track_speed_mps[use] - params.model_speed_mps[use]
        rows.append(
            DiveFlight(
                dive=int(dive),
                samples=int(use.sum()),
                track_speed_mps=float(np.mean(params.track_speed_mps[use])),
                model_speed_mps=float(np.mean(params.model_speed_mps[use])),
                speed_rms_difference_mps=float(np.sqrt(np.mean(speed_difference**2))),
                track_glide_angle_deg=float(np.mean(track_angle)),
                model_glide_angle_deg=float(np.mean(model_angle)),
                glide_angle_rms_difference_deg=float(
                    np.sqrt(np.mean((track_angle - model_angle) ** 2))
                ),
            )
        )
    return tuple(rows)


def _checked_track(columns: dict[str, np.ndarray]) -> None:
    lengths = {name: values.shape for name, values in columns.items()}
    if len(set(lengths.values())) != 1 or next(iter(lengths.values()))[0] < 2:
        raise InputError("track", 0, "columns", f"need ≥ 2 rows of equal length: {lengths}")
    if not np.all(np.isfinite(np.vstack(list(columns.values())))):
        raise InputError("track", 0, "columns", "non-finite values")
    if np.any(np.diff(columns["time_s"]) <= 0.0):
        raise InputError("track", 0, "time_s", "not strictly increasing")


def flight_parameters(
    glider: GliderRecord,
    track_time_s: np.ndarray,
    track_north_m: np.ndarray,
    track_east_m: np.ndarray,
    *,
    current_north_mps: np.ndarray | None = None,
    current_east_mps: np.ndarray | None = None,
    flight_model: FlightModelParams | None = None,
) -> FlightParameters:
    """The flight parameters of every glider sample inside the track (UTC epoch s, m; the
    current, m/s, on the track's epochs). flight_model overrides each dive's own constants; a
    dive with neither gets NaN model columns."""
    columns = {
        "time_s": np.asarray(track_time_s, dtype=float),
        "north_m": np.asarray(track_north_m, dtype=float),
        "east_m": np.asarray(track_east_m, dtype=float),
    }
    if (current_north_mps is None) != (current_east_mps is None):
        raise InputError("track", 0, "current", "give both current components or neither")
    if current_north_mps is not None:
        columns["current_north_mps"] = np.asarray(current_north_mps, dtype=float)
        columns["current_east_mps"] = np.asarray(current_east_mps, dtype=float)
    _checked_track(columns)
    time_s = columns["time_s"]
    north = rate_of_change(time_s, np.diff(columns["north_m"]), TRACK_MAX_GAP_S)
    east = rate_of_change(time_s, np.diff(columns["east_m"]), TRACK_MAX_GAP_S)
    if current_north_mps is not None:
        north, east = north - columns["current_north_mps"], east - columns["current_east_mps"]
    parts = [
        _dive_rows(dive, glider.clock_offset_s, (time_s, north, east), flight_model)
        for dive in glider.dives
    ]
    names = [field.name for field in fields(FlightParameters)]
    return FlightParameters(
        **{name: np.concatenate([part[name] for part in parts]) for name in names}
    )


def _dive_rows(
    dive: DiveRecord,
    clock_offset_s: float,
    velocity: tuple[np.ndarray, np.ndarray, np.ndarray],
    flight_model: FlightModelParams | None,
) -> dict[str, np.ndarray]:
    """The FlightParameters columns of one dive's samples inside the track; velocity is the
    track's (time s, north m/s, east m/s) through the water."""
    track_time_s, velocity_north, velocity_east = velocity
    sample_s = dive.start_s - clock_offset_s + dive.time_s
    w = -rate_of_change(dive.time_s, np.diff(dive.depth_m))  # the turn rate's gap rule
    # Track velocity at the sample: linear between epochs, unknown next to a gap.
    after = np.searchsorted(track_time_s, sample_s).clip(1, track_time_s.size - 1)
    gap = (track_time_s[after] - track_time_s[after - 1]) > TRACK_MAX_GAP_S
    north = np.interp(sample_s, track_time_s, velocity_north)
    east = np.interp(sample_s, track_time_s, velocity_east)
    horizontal = np.where(gap, np.nan, np.hypot(north, east))
    params = flight_model or dive.flight_model
    nan = np.full(w.shape, np.nan)
    model = (
        steady_flight_from_vertical_speed(w, np.radians(dive.pitch_deg), params)
        if params is not None
        else SteadyFlight(nan, nan, nan)
    )
    heading = dive.heading_true_deg
    rows = {
        "dive": np.full(w.shape, float(dive.dive_number)),
        "time_s": sample_s,
        "depth_m": dive.depth_m,
        "pitch_deg": dive.pitch_deg,
        "roll_deg": dive.roll_deg,
        "heading_deg": heading,
        "turn_rate_dps": np.degrees(turn_rate_rps(dive.time_s, np.radians(heading))),
        "vertical_speed_mps": w,
        "track_horizontal_speed_mps": horizontal,
        "track_speed_mps": np.hypot(horizontal, w),
        "track_glide_angle_deg": np.degrees(np.arctan2(w, horizontal)),
        "model_speed_mps": model.speed_mps,
        "model_horizontal_speed_mps": model.horizontal_speed_mps,
        "model_glide_angle_deg": np.degrees(model.glide_angle_rad),
    }
    inside = (sample_s >= track_time_s[0]) & (sample_s <= track_time_s[-1])
    return {name: np.asarray(values, dtype=float)[inside] for name, values in rows.items()}


def _phase(params: FlightParameters) -> np.ndarray:
    descent = (params.pitch_deg < 0.0) & (params.vertical_speed_mps < 0.0)
    climb = (params.pitch_deg > 0.0) & (params.vertical_speed_mps > 0.0)
    return np.where(descent, "descent", np.where(climb, "climb", ""))


def turn_rate_by_roll(
    params: FlightParameters, bin_deg: float = ROLL_BIN_DEG
) -> tuple[TurnRateBin, ...]:
    """The compass turn rate binned by roll (bins centred on multiples of bin_deg), for
    descents and climbs apart; samples with an unknown turn rate or neither phase left out."""
    phase = _phase(params)
    known = np.isfinite(params.turn_rate_dps) & np.isfinite(params.roll_deg)
    bins = []
    for name in ("descent", "climb"):
        use = known & (phase == name)
        index = np.round(params.roll_deg[use] / bin_deg).astype(int)
        for centre in np.unique(index):
            in_bin = index == centre
            rates = params.turn_rate_dps[use][in_bin]
            bins.append(
                TurnRateBin(
                    phase=name,
                    roll_low_deg=(centre - 0.5) * bin_deg,
                    roll_high_deg=(centre + 0.5) * bin_deg,
                    samples=int(rates.size),
                    roll_mean_deg=float(np.mean(params.roll_deg[use][in_bin])),
                    turn_rate_mean_dps=float(np.mean(rates)),
                    turn_rate_std_dps=float(np.std(rates, ddof=1)) if rates.size > 1 else math.nan,
                )
            )
    return tuple(bins)


def _cell(value: object) -> object:
    """A CSV cell: floats to 13 significant digits (epoch times to 1 ms), NaN empty."""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.13g}"
    return value


def _write_csv(path: str | Path, header: Sequence[str], rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in rows:
            writer.writerow([_cell(value) for value in row])


def write_flight_parameters_csv(path: str | Path, params: FlightParameters) -> None:
    """One row per sample; the columns are FlightParameters' attributes (NaN left empty)."""
    names = [field.name for field in fields(FlightParameters)]
    table = np.column_stack([getattr(params, name) for name in names])
    rows = ([int(row[0]), *(float(value) for value in row[1:])] for row in table)
    _write_csv(path, names, rows)


def write_turn_rate_table_csv(path: str | Path, bins: Sequence[TurnRateBin]) -> None:
    """The turn-rate lookup table, one row per phase and roll bin (NaN left empty)."""
    names = [field.name for field in fields(TurnRateBin)]
    _write_csv(path, names, ([getattr(b, name) for name in names] for b in bins))


def write_by_dive_csv(path: str | Path, dives: Sequence[DiveFlight]) -> None:
    """One row per dive (see DiveFlight)."""
    names = [field.name for field in fields(DiveFlight)]
    _write_csv(path, names, ([getattr(d, name) for name in names] for d in dives))
