"""Room: bagfiles (ROS-free). The glider's own dive files beside a day's bag: ``--glider``.

In the field the glider is silent under water; its depth, heading, pitch and roll reach the
team in its files after each surfacing (``pNNNDDDD.eng`` + ``.log``, or the basestation's
``pNNNDDDD.nc``). ``lbl smooth``, ``lbl report`` and ``lbl replay`` take them with
``--glider PATH...`` (files or folders, any number of dives;
:func:`lbl_estimator.glider_dives.read_glider_files`): their samples replace the bag's attitude
records, on the bag's GPS/UTC time line once ``--glider-clock-offset`` (how far the glider's
clock was ahead of UTC, s) is taken off; the compass is turned to true north with each dive's
magnetic variation from its files, else ``--magnetic-variation``. Files whose samples do not
overlap the pings stop the command with one line saying both spans.

The files' surface GPS fixes (``$GPS1``/``$GPS2``/``$GPS``, ``.nc`` ``log_gps_*``) are placed in
the day's local frame (the array origin the nodes used, :attr:`RecordedDay.origin_deg`) and
:func:`estimate_day` gives them to the estimator as position measurements at the surfacings,
each with its stated accuracy (DRMS from its HDOP, :mod:`lbl_estimator.glider_dives`; used
unless the estimator configuration says ``position_fixes.use: false``), and adds the held-out
surfacing check to the summary (``surfacing_check``, :func:`lbl_estimator.pipeline.
surfacing_summary`).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lbl_estimator.config import EstimatorConfig
from lbl_estimator.errors import LblError
from lbl_estimator.flight_parameters import (
    FlightParameters,
    by_dive,
    flight_parameters,
    turn_rate_by_roll,
    write_by_dive_csv,
    write_flight_parameters_csv,
    write_turn_rate_table_csv,
)
from lbl_estimator.glider_dives import (
    GliderRecord,
    coverage_problem,
    fixes_north_east,
    read_glider_files,
)
from lbl_estimator.pipeline import EstimateResult, Track, estimate, surfacing_summary
from lbl_estimator.types import AttitudeSample, PositionFix, StateIndex
from lbl_nodes.bagfiles.read import RecordedDay
from lbl_nodes.bagfiles.typestore import lbl_typestore
from lbl_nodes.bagfiles.write import header, serialize, time_ns
from lbl_nodes.devices.nmea import LocalTangentPlane

__all__ = [
    "FIX_MAX_DISTANCE_M",
    "FLIGHT_FILES",
    "HINT",
    "GliderFiles",
    "add_glider_arguments",
    "add_post_dive_arguments",
    "attitude_messages",
    "estimate_day",
    "surface_fixes",
    "track_flight",
    "write_flight_files",
]

#: The flight-parameter files ``lbl smooth --glider`` writes into DIR: one row per glider
#: sample, one per dive, the turn-rate table by roll (descents and climbs apart).
FLIGHT_FILES = ("flight_parameters.csv", "flight_by_dive.csv", "turn_rate_by_roll.csv")
_LOG = logging.getLogger(__name__)
#: A glider GPS fix farther than this from the array origin belongs to another place, m (a
#: Seaglider covers about 20 km a day; an LBL array tracks it within a few km).
FIX_MAX_DISTANCE_M = 50_000.0
#: What to do when a bag has no attitude (a real day's bag never has).
HINT = "--glider PATH... (their .eng + .log or .nc files, or the folder of them)"


def add_post_dive_arguments(
    parser: argparse.ArgumentParser, *, out_help: str, force_help: str
) -> None:
    """The arguments of a command run on a day's bags after the dive (``lbl smooth``, ``lbl
    report``): ``BAG...``, ``--out DIR``, ``--config C.yaml``, ``--force`` and the glider's
    files (:func:`add_glider_arguments`)."""
    parser.add_argument(
        "bags", metavar="BAG", nargs="+", help="rosbag2 folder, folder of splits or .mcap"
    )
    parser.add_argument("--out", metavar="DIR", required=True, help=out_help)
    parser.add_argument(
        "--config", metavar="C.yaml", help="estimator YAML (default: the one in the bags)"
    )
    parser.add_argument("--force", action="store_true", help=force_help)
    add_glider_arguments(parser)


def add_glider_arguments(parser: argparse.ArgumentParser) -> None:
    """``--glider PATH...``, ``--glider-clock-offset S``, ``--magnetic-variation DEG``."""
    parser.add_argument(
        "--glider",
        nargs="+",
        metavar="PATH",
        help="the glider's dive files or folders (.eng + .log pairs and/or .nc): its attitude "
        "instead of the bag's",
    )
    parser.add_argument(
        "--glider-clock-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="how far the glider's clock was ahead of UTC, s (0)",
    )
    parser.add_argument(
        "--magnetic-variation",
        type=float,
        default=None,
        metavar="DEG",
        help="magnetic variation, deg east, for dives whose files carry none",
    )


@dataclass(frozen=True)
class GliderFiles:
    """The glider's files of a command line: paths (files or folders), the glider clock's lead
    over UTC (s), the magnetic variation for dives whose files carry none (deg east)."""

    paths: tuple[str, ...]
    clock_offset_s: float = 0.0
    magnetic_variation_deg: float | None = None

    @classmethod
    def of(cls, args: argparse.Namespace) -> GliderFiles | None:
        """From the options of :func:`add_glider_arguments`; None without ``--glider``."""
        if not args.glider:
            return None
        return cls(tuple(args.glider), args.glider_clock_offset, args.magnetic_variation)

    def read(self, first_ping_s: float | None, last_ping_s: float | None) -> GliderRecord:
        """The files' dives, attitude and fixes, checked against the pings' span (UTC s; None:
        no pings).

        Raises:
            LblError: a damaged file (naming it and the problem), or samples that do not
                overlap the pings.
        """
        record = read_glider_files(
            self.paths,
            clock_offset_s=self.clock_offset_s,
            magnetic_variation_deg=self.magnetic_variation_deg,
        )
        if first_ping_s is not None and last_ping_s is not None:
            problem = coverage_problem(record, first_ping_s, last_ping_s)
            if problem is not None:
                raise LblError(f"--glider {' '.join(self.paths)}: {problem}")
        return record

    def attach(self, day: RecordedDay) -> tuple[RecordedDay, GliderRecord]:
        """The day with the attitude of the files (module docstring) and the files' record.

        Raises:
            LblError: a damaged file (naming it and the problem), or samples that do not
                overlap the pings.
        """
        times = [p.ping.time_s for p in day.pings]
        record = self.read(min(times, default=None), max(times, default=None))
        return dataclasses.replace(day, attitude=record.attitude), record


def surface_fixes(record: GliderRecord, day: RecordedDay) -> tuple[PositionFix, ...]:
    """The glider's surface GPS fixes in the day's local frame (north/east m from the array
    origin the nodes used; variance DRMS²/2 per axis, :func:`~lbl_estimator.glider_dives.
    fixes_north_east`).

    Fixes farther than :data:`FIX_MAX_DISTANCE_M` from the array are left out, with a warning.

    Raises:
        LblError: fixes, but no node position in the bags to place them by.
    """
    if not record.fixes:
        return ()
    if day.origin_deg is None:
        raise LblError(
            "the bags hold no node GPS position, so the glider's GPS fixes cannot be placed "
            "in the array's frame"
        )
    fixes = fixes_north_east(record.fixes, LocalTangentPlane(*day.origin_deg).to_north_east)
    distance_m = [math.hypot(fix.north_m, fix.east_m) for fix in fixes]
    near = tuple(fix for fix, d in zip(fixes, distance_m, strict=True) if d <= FIX_MAX_DISTANCE_M)
    if len(near) < len(fixes):
        _LOG.warning(
            "%d of the glider's %d GPS fixes lie more than %.0f km from the array (up to "
            "%.0f km): left out (another place's files?)",
            len(fixes) - len(near),
            len(fixes),
            FIX_MAX_DISTANCE_M / 1e3,
            max(distance_m) / 1e3,
        )
    return near


def estimate_day(
    day: RecordedDay, config: EstimatorConfig, record: GliderRecord | None = None
) -> EstimateResult:
    """:func:`~lbl_estimator.pipeline.estimate` of a recorded day (its attitude already the
    files', :meth:`GliderFiles.attach`); with the glider's files their surface fixes as
    position measurements, the glider not flying between its dives (its dives' spans:
    :func:`~lbl_estimator.pipeline.estimate`), and ``summary["surfacing_check"]`` (module
    docstring).

    Raises:
        EstimationError: nothing starts the filter. LblError: as :func:`surface_fixes`.
    """
    fixes = () if record is None else surface_fixes(record, day)
    spans = () if record is None else tuple(record.flying_span_s(dive) for dive in record.dives)
    pings = day.estimator_pings()
    result = estimate(pings, day.attitude, config, day.truth, fixes, dive_spans_s=spans)
    if fixes:
        assert result.config is not None
        check = surfacing_summary(pings, day.attitude, fixes, result.config, dive_spans_s=spans)
        result = dataclasses.replace(result, summary={**result.summary, "surfacing_check": check})
    return result


def attitude_messages(samples: Iterable[AttitudeSample]) -> list[tuple[int, bytes]]:
    """(stamp ns, CDR) of ``lbl_msgs/GliderAttitude`` for each sample (NaN where unknown), as
    ``lbl replay`` publishes the glider's files."""
    message_type = lbl_typestore().types["lbl_msgs/msg/GliderAttitude"]

    def known(value: float | None) -> float:
        return math.nan if value is None else value

    return [
        (
            time_ns(sample.time_s),
            serialize(
                message_type(
                    header=header(sample.time_s, "base_link"),
                    depth_m=sample.depth_m,
                    heading_rad=sample.heading_rad,
                    pitch_rad=known(sample.pitch_rad),
                    roll_rad=known(sample.roll_rad),
                    turn_rate_rps=known(sample.turn_rate_rps),
                )
            ),
        )
        for sample in samples
    ]


def track_flight(record: GliderRecord, track: Track) -> FlightParameters:
    """The flight parameters of the glider's samples along a smoothed track (its velocity
    through the water: over ground minus its current estimate; :mod:`lbl_estimator.
    flight_parameters`). An epoch the track holds twice (a restart, or a surfacing, at the time
    of an estimate) counts once, with its later row."""
    later = np.append(np.diff(track.time_s) != 0.0, True)
    x = track.x[later]
    return flight_parameters(
        record,
        track.time_s[later],
        x[:, StateIndex.NORTH],
        x[:, StateIndex.EAST],
        current_north_mps=x[:, StateIndex.CURRENT_NORTH],
        current_east_mps=x[:, StateIndex.CURRENT_EAST],
    )


def write_flight_files(folder: str | Path, params: FlightParameters) -> None:
    """Write :data:`FLIGHT_FILES` into ``folder``."""
    per_sample, per_dive, by_roll = (Path(folder) / name for name in FLIGHT_FILES)
    write_flight_parameters_csv(per_sample, params)
    write_by_dive_csv(per_dive, by_dive(params))
    write_turn_rate_table_csv(by_roll, turn_rate_by_roll(params))
