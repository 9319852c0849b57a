"""The glider's own dive files as the estimator takes them: any number of dives, joined in time
order on the GPS/UTC time line, as `AttitudeSample` records, with each dive's metadata and its
surface GPS fixes.

Estimation-core room (lbl_estimator): no ROS, no simulation. The file formats are read by
``lbl_estimator.readers.seaglider``; this module decides what the estimator sees:

- **Time.** A sample's time is the dive's `%start` (`.nc`: `start_time`) plus its `elaps_t`,
  both on the glider's clock, minus ``clock_offset_s`` (how far the glider's clock is ahead of
  UTC, s). GPS fix times come from the receiver and are UTC already: the offset is not applied
  to them.
- **Heading** is true: compass + magnetic variation, from the files where they carry it (`.log`
  `$GPS2`/`$GPS1`/`$GPS` field 8, `.nc` `magnetic_variation`), else the configured value; each
  dive records which (`DiveRecord.magnetic_variation_source`).
- **Turn rate** (the filter's input u, eq. 10) comes from the heading history, not from roll:
  the roll → turn-rate relation is what the flight-parameter table measures (it differs between
  descent and climb, and from glider to glider), so deriving u from roll would assume the
  answer. At each sample it is the slope of heading over the neighbouring samples (the
  second-order central difference on an irregular grid; one-sided at a dive's ends or next to a
  gap longer than ``TURN_RATE_MAX_GAP_S``; unknown with gaps on both sides), each interval's
  heading change taken the short way round (|rate| < 180°/Δt: 6 °/s at 30 s). Its noise, for a
  compass noise σψ and even spacing Δt, is σψ/(√2 Δt): with σψ = 0.5° (the report's V,
  Sec. 5) 0.012 °/s at the sg561 logs' 30 s and 0.07 °/s at sg236's 5 s, against turns of
  0.5–3 °/s.
- **Sampling** is the glider's own (5–60 s, longer near apogee): passed on as it is.

Surface fixes: every `$GPS1`/`$GPS2`/`$GPS` (`.nc` `log_gps_*`) of every dive, the same fix
logged twice (a dive's `$GPS` and the next dive's `$GPS1` can be one fix) kept once. Their
accuracy: horizontal RMS error (DRMS) = HDOP × UERE, with UERE = ``GPS_UERE_M`` (5 m 1σ, the
usual single-frequency L1 C/A error budget, e.g. Kaplan & Hegarty, *Understanding GPS*, 2nd ed.,
ch. 7) and HDOP floored at ``GPS_HDOP_FLOOR`` (a glider's short fix at the sea surface is never
better than that); each of north and east then has variance DRMS²/2.

Units: s (UTC epoch), m, rad in the records; degrees only in the readers' DiveRecord fields.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from lbl_estimator.errors import InputError, ReadError
from lbl_estimator.readers.seaglider import DiveRecord, load_dive, read_nc
from lbl_estimator.types import AttitudeSample, PositionFix

__all__ = [
    "GPS_HDOP_FLOOR",
    "GPS_UERE_M",
    "SURFACE_EXTRAPOLATION_MAX_S",
    "TURN_RATE_MAX_GAP_S",
    "GliderRecord",
    "SurfaceFix",
    "coverage_problem",
    "dive_files",
    "fixes_north_east",
    "rate_of_change",
    "read_glider_files",
    "turn_rate_rps",
]

#: User-equivalent range error of a single-frequency GPS fix, m (1σ).
GPS_UERE_M = 5.0
#: Smallest HDOP credited to a surface fix.
GPS_HDOP_FLOOR = 0.8
#: Longest interval between two samples that the turn rate is differenced over, s.
TURN_RATE_MAX_GAP_S = 120.0
#: Longest a dive's first or last sample is extended to the surface, s (sg561 logs every 30 s,
#: its first sample 42.6 s into the dive).
SURFACE_EXTRAPOLATION_MAX_S = 120.0


@dataclass(frozen=True, slots=True)
class SurfaceFix:
    """One surface GPS fix of the glider.

    Attributes:
        time_s: Fix time, s since the Unix epoch, UTC.
        lat_deg, lon_deg: WGS-84 position, deg (north / east positive).
        hdop: As logged.
        drms_m: Horizontal RMS error, m (HDOP × UERE, HDOP floored; see the module docstring).
        name: "GPS1", "GPS2" or "GPS". dive_number: The dive whose files logged it.
    """

    time_s: float
    lat_deg: float
    lon_deg: float
    hdop: float
    drms_m: float
    name: str
    dive_number: int


@dataclass(frozen=True, eq=False)
class GliderRecord:
    """The glider's dives in time order, as the estimator takes them.

    Attributes:
        dives: Each dive's record and metadata (number, start on the glider's clock, magnetic
            variation and where it came from, flight-model constants, the files read).
        attitude: Every sample of every dive, UTC epoch s, in time order.
        fixes: The surface GPS fixes of all dives, in time order, duplicates removed.
        clock_offset_s: The glider clock's lead over UTC that was removed, s.
    """

    dives: tuple[DiveRecord, ...]
    attitude: tuple[AttitudeSample, ...]
    fixes: tuple[SurfaceFix, ...]
    clock_offset_s: float

    def dive_span_s(self, dive: DiveRecord) -> tuple[float, float]:
        """(first, last) sample time of one of the dives, UTC epoch s."""
        start = dive.start_s - self.clock_offset_s
        return start + float(dive.time_s[0]), start + float(dive.time_s[-1])

    def flying_span_s(self, dive: DiveRecord) -> tuple[float, float]:
        """(left the surface, reached it) of one of the dives, UTC epoch s: its first and last
        samples extended to depth 0 at the vertical speed of its first two and last two
        samples, by at most ``SURFACE_EXTRAPOLATION_MAX_S`` (a Seaglider's first sample comes
        some seconds into the dive, its last shortly before it surfaces)."""
        first_s, last_s = self.dive_span_s(dive)
        t, z = dive.time_s, dive.depth_m
        if t.size < 2:
            return first_s, last_s

        def to_surface_s(depth_m: float, dz_m: float, dt_s: float) -> float:
            rate = dz_m / dt_s if dt_s > 0.0 else 0.0
            if rate <= 0.0 or depth_m <= 0.0:
                return 0.0
            return min(depth_m / rate, SURFACE_EXTRAPOLATION_MAX_S)

        before = to_surface_s(float(z[0]), float(z[1] - z[0]), float(t[1] - t[0]))
        after = to_surface_s(float(z[-1]), float(z[-2] - z[-1]), float(t[-1] - t[-2]))
        return first_s - before, last_s + after

    @property
    def span_s(self) -> tuple[float, float]:
        """(first, last) sample time over all dives, UTC epoch s."""
        return self.attitude[0].time_s, self.attitude[-1].time_s


def rate_of_change(
    time_s: np.ndarray, changes: np.ndarray, max_gap_s: float = TURN_RATE_MAX_GAP_S
) -> np.ndarray:
    """Rate at each sample from the changes over each interval (len(time_s) − 1 of them), per s
    (NaN where unknown): the second-order central difference on an irregular grid, one-sided
    next to an interval longer than max_gap_s and at the ends. time_s strictly increasing, s."""
    interval = np.diff(np.asarray(time_s, dtype=float))
    slope = np.where(interval <= max_gap_s, np.asarray(changes, dtype=float) / interval, np.nan)
    before = np.concatenate(([np.nan], slope))  # slope of the interval ending at each sample
    after = np.concatenate((slope, [np.nan]))
    dt_before = np.concatenate(([np.nan], interval))
    dt_after = np.concatenate((interval, [np.nan]))
    central = (dt_after * before + dt_before * after) / (dt_before + dt_after)
    return np.where(
        np.isfinite(before) & np.isfinite(after),
        central,
        np.where(np.isfinite(before), before, after),
    )


def turn_rate_rps(
    time_s: np.ndarray, heading_rad: np.ndarray, max_gap_s: float = TURN_RATE_MAX_GAP_S
) -> np.ndarray:
    """Turn rate at each sample from a heading history (rad), rad/s (NaN where unknown), each
    interval's heading change taken the short way round; see rate_of_change."""
    change = np.diff(np.asarray(heading_rad, dtype=float))
    return rate_of_change(time_s, (change + math.pi) % (2.0 * math.pi) - math.pi, max_gap_s)


def _dive_attitude(dive: DiveRecord, clock_offset_s: float) -> list[AttitudeSample]:
    time_s = dive.start_s - clock_offset_s + dive.time_s
    heading = np.radians(dive.heading_true_deg)
    rate = turn_rate_rps(dive.time_s, heading)
    pitch, roll = np.radians(dive.pitch_deg), np.radians(dive.roll_deg)
    return [
        AttitudeSample(
            time_s=float(time_s[i]),
            depth_m=float(dive.depth_m[i]),
            heading_rad=float(heading[i]),
            roll_rad=float(roll[i]),
            pitch_rad=float(pitch[i]),
            turn_rate_rps=float(rate[i]) if math.isfinite(rate[i]) else None,
        )
        for i in range(time_s.size)
    ]


def _surface_fixes(dives: Sequence[DiveRecord]) -> tuple[SurfaceFix, ...]:
    fixes: dict[tuple[float, float, float], SurfaceFix] = {}
    for dive in dives:
        for fix in dive.gps_fixes:
            drms = max(fix.hdop, GPS_HDOP_FLOOR) * GPS_UERE_M
            key = (fix.time_s, fix.lat_deg, fix.lon_deg)
            fixes.setdefault(
                key,
                SurfaceFix(
                    fix.time_s, fix.lat_deg, fix.lon_deg, fix.hdop, drms, fix.name, dive.dive_number
                ),
            )
    return tuple(sorted(fixes.values(), key=lambda fix: fix.time_s))


def fixes_north_east(
    fixes: Iterable[SurfaceFix], to_north_east: Callable[[float, float], tuple[float, float]]
) -> tuple[PositionFix, ...]:
    """The surface fixes in the local frame as position measurements.

    to_north_east(lat_deg, lon_deg) -> (north_m, east_m) is the frame's projection (the
    estimator's local tangent plane at the array origin, supplied by the caller). Each of north
    and east gets variance DRMS²/2."""
    result = []
    for fix in fixes:
        north, east = to_north_east(fix.lat_deg, fix.lon_deg)
        result.append(PositionFix(fix.time_s, north, east, 0.5 * fix.drms_m**2))
    return tuple(result)


def _dive_file_sets_in(folder: Path) -> list[tuple[Path, Path | None]]:
    """(.nc, None) or (.eng, .log) for each dive in a folder, the `.nc` preferred when the
    basestation left both for a dive."""
    by_stem: dict[str, dict[str, Path]] = {}
    for entry in sorted(folder.iterdir()):
        suffix = entry.suffix.lower()
        if suffix in (".eng", ".log", ".nc") and entry.is_file():
            by_stem.setdefault(entry.stem, {})[suffix] = entry
    sets: list[tuple[Path, Path | None]] = []
    for stem, files in by_stem.items():
        if ".nc" in files:
            sets.append((files[".nc"], None))
        elif ".eng" in files:
            if ".log" not in files:
                raise ReadError(str(files[".eng"]), f"no {stem}.log beside it", place="file")
            sets.append((files[".eng"], files[".log"]))
    if not sets:
        raise ReadError(str(folder), "no .eng + .log or .nc dive files in it", place="folder")
    return sets


def dive_files(paths: Sequence[str | Path]) -> list[tuple[Path, Path | None]]:
    """The dive files named by paths (files or folders): (.nc, None) or (.eng, .log) each.

    A `.eng` takes the `.log` of the same name beside it (or given in paths); a `.log` alone,
    another suffix or a missing path is an error."""
    given = [Path(p) for p in paths]
    logs = {p.with_suffix(""): p for p in given if p.suffix.lower() == ".log"}
    sets: list[tuple[Path, Path | None]] = []
    for path in given:
        suffix = path.suffix.lower()
        if path.is_dir():
            sets.extend(_dive_file_sets_in(path))
        elif not path.exists():
            raise ReadError(str(path), "no such file or folder", place="file")
        elif suffix == ".nc":
            sets.append((path, None))
        elif suffix == ".eng":
            log = logs.pop(path.with_suffix(""), path.with_suffix(".log"))
            if not log.is_file():
                raise ReadError(str(path), f"no {log.name} beside it", place="file")
            sets.append((path, log))
        elif suffix != ".log":
            raise ReadError(str(path), "not a Seaglider .eng, .log or .nc", place="file")
    if logs:
        path = next(iter(logs.values()))
        raise ReadError(str(path), "a .log needs its .eng (the samples are there)", place="file")
    if not sets:
        raise ReadError(", ".join(map(str, given))[:80], "no dive files given", place="file")
    return sets


def _in_time_order(dives: list[DiveRecord]) -> tuple[DiveRecord, ...]:
    """The dives sorted by start; InputError for a repeated dive, two gliders, or overlap."""
    dives = sorted(dives, key=lambda dive: dive.start_s + float(dive.time_s[0]))
    seen: dict[int, DiveRecord] = {}
    for dive in dives:
        if dive.glider_id != dives[0].glider_id:
            reason = (
                f"glider {dive.glider_id}, but {dives[0].source} is glider {dives[0].glider_id}"
            )
            raise InputError(dive.source, 0, "glider", reason)
        if dive.dive_number in seen:
            reason = f"dive {dive.dive_number} again (also in {seen[dive.dive_number].source})"
            raise InputError(dive.source, 0, "dive", reason)
        seen[dive.dive_number] = dive
    for earlier, later in itertools.pairwise(dives):
        if later.start_s + later.time_s[0] <= earlier.start_s + earlier.time_s[-1]:
            reason = f"starts before dive {earlier.dive_number} ({earlier.source}) ends"
            raise InputError(later.source, 0, "start", reason)
    return tuple(dives)


def read_glider_files(
    paths: Sequence[str | Path],
    *,
    clock_offset_s: float = 0.0,
    magnetic_variation_deg: float | None = None,
) -> GliderRecord:
    """Read any number of dives (files or folders: `.eng` + `.log` and/or `.nc`) into one
    GliderRecord in time order.

    clock_offset_s: how far the glider's clock is ahead of UTC, s (subtracted from its sample
    times, not from GPS fix times). magnetic_variation_deg: used for a dive whose files carry
    no variation (deg, positive east). Raises the project's errors (InputError /
    ReadError) naming the file and the problem."""
    if not (math.isfinite(clock_offset_s) and abs(clock_offset_s) <= 86_400.0 * 366):
        raise InputError("glider clock offset", 0, "clock_offset_s", f"{clock_offset_s!r}")
    dives = []
    for first, log in dive_files(paths):
        if log is None:
            dives.append(read_nc(first, magnetic_variation_deg=magnetic_variation_deg))
        else:
            dives.append(load_dive(first, log, magnetic_variation_deg=magnetic_variation_deg))
    ordered = _in_time_order(dives)
    attitude = [sample for dive in ordered for sample in _dive_attitude(dive, clock_offset_s)]
    return GliderRecord(ordered, tuple(attitude), _surface_fixes(ordered), clock_offset_s)


def _utc_text(time_s: float) -> str:
    return datetime.fromtimestamp(time_s, UTC).strftime("%Y-%m-%d %H:%M:%S")


def coverage_problem(record: GliderRecord, ping_start_s: float, ping_end_s: float) -> str | None:
    """One line saying that the glider's samples do not overlap the pings' span (UTC epoch s),
    or None when they do. The commonest mistake: files of another day, or a wrong clock offset."""
    start, end = record.span_s
    if end >= ping_start_s and start <= ping_end_s:
        return None
    offset = (
        f" (glider clock offset {record.clock_offset_s:+.0f} s)" if record.clock_offset_s else ""
    )
    return (
        f"glider files cover {_utc_text(start)} to {_utc_text(end)} UTC{offset}, pings cover "
        f"{_utc_text(ping_start_s)} to {_utc_text(ping_end_s)} UTC: no overlap"
    )
