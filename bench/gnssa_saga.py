"""Real acoustic ranging with GNSS truth: the shared GNSS-A survey at site SAGA (two campaigns
of a survey ship ranging four seafloor transponders, GARPOS sample data) converted into the
inputs of ``lbl estimate`` and run through it, with the figures that explain the result.

The "vehicle" is the ship's transducer (GNSS antenna + lever arm rotated by the attitude,
``lbl_estimator.readers.gnssa``), the "beacons" are the transponders ~1,330-1,355 m deep. The
conversion, and what today's inputs cannot say:

* ``R.csv``: one row per shot. ``TT`` is the net two-way travel time (the response time
  RT − ST − TT ≈ 1.0615 s is already removed), so ``rtt_s`` = TT and the configuration sets
  ``tat_s`` = 0. Here the vehicle interrogates and the beacon replies, the reverse of the
  glider case, so the estimator's range epoch "ping time + (RTT − TAT)/2" (when a glider heard
  the buoy) would be TAT/2 = 0.53 s early; ``time_s`` is written as ST + (RT − ST − TT)/2 so
  that the estimator's epoch becomes (ST + RT)/2, the mid-point of the two legs, whose mean
  length c·TT/2 is to first order the distance from the mid-point position.
* ``A.csv``: transducer depth (−U), heading, pitch and roll at every ST and RT; the vehicle
  depth is taken from here as "glider depth".
* ``T.csv``: the transducer's north/east at the same instants (GNSS truth).
* Sound speed: the configuration takes a constant or a temperature/salinity cast, not a
  (depth, c) table, so the bench computes the profile's harmonic mean between the mean
  transducer depth and the mean transponder depth and passes it as ``constant_mps``.

Everything else is the default configuration. The bench prints, per campaign: the data
(shots, schedule, gaps, ship speed, turn rates), the travel-time residuals against the truth
geometry, the noise levels the truth suggests for the motion models, the static fixes (the
pipeline's own and the bench's grouping, with and without motion compensation), the EKF and
RTS results of ``pipeline.estimate`` (RMSE, restarts, gated fraction, covariance
consistency, what happens after each gap), and a few one-change-at-a-time variants as a
diagnosis (not a tuning: the values come from the truth).

Run: ``.venv/bin/python bench/gnssa_saga.py [--data DIR] [--out DIR] [--no-variants]``
(about 6 minutes of CPU: per campaign the noise estimation's EM for both motion models, the
final pass, and the batch smoother run to its criterion; then ``pipeline.estimate`` once more
with ``smoother.method: batch``). Writes ``R.csv``, ``A.csv``, ``T.csv``
and ``C.yaml`` per campaign under ``--out`` (default ``out/gnssa_saga``); ``lbl estimate`` on
them gives the same figures as the default run here.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import itertools
import logging
import math
import re
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from lbl_estimator.batch import BatchConfig, batch_map_smooth, build_record, initial_from_track
from lbl_estimator.config import RangeBias, config_from_mapping
from lbl_estimator.errors import EstimationError
from lbl_estimator.pipeline import EstimateResult, Track, estimate
from lbl_estimator.ranging import ping_to_range, slant_variance_m2
from lbl_estimator.readers.csv_columns import PING_COLUMNS
from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.readers.gnssa import (
    GnssaShot,
    GnssaSite,
    read_gnssa_shots,
    read_gnssa_site,
    read_sound_velocity_table,
    transducer_offset_enu,
    transducer_positions_enu,
)
from lbl_estimator.sound_speed import ConstantSoundSpeed, SoundSpeedProfile
from lbl_estimator.static_fix import least_squares_fix
from lbl_estimator.types import AttitudeSample, Ping, RangeMeasurement

CAMPAIGNS = ("1903.kaiyo_k4", "1905.meiyo_m5")
DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "gnssa_saga"

#: A gap in the shots longer than this splits the record into survey lines, s.
LINE_GAP_S = 30.0
#: Bench grouping for static fixes: the shots whose transmit times lie within this of the
#: group's first shot (the ship pings twice every 10 s, 1.09 s apart: two pairs, 4 shots).
FIX_GROUP_S = 15.0
#: Half-width of the window of the local straight-line fits that give the truth velocity, s.
VELOCITY_HALF_WINDOW_S = 10.0
#: Lags at which velocity increments are turned into process-noise densities, s.
NOISE_LAGS_S = (20.0, 60.0, 300.0)
#: Evaluations the batch smoother may take: from the RTS track on these 6 h records its
#: Levenberg-Marquardt needs a few hundred to meet its own criterion (a χ² decrease below 0.01);
#: the library's default of 50 stopped it early.
BATCH_MAX_EVALUATIONS = 2000
#: chi-square(2) 95 % quantile: inside the 2.45-sigma ellipse.
CHI2_2DOF_95 = 5.991


@dataclass(frozen=True)
class Campaign:
    """One campaign converted (arrays: one row per shot unless said otherwise)."""

    name: str
    shots: tuple[GnssaShot, ...]
    site: GnssaSite
    transmit_enu: np.ndarray  # transducer at ST, m
    receive_enu: np.ndarray  # transducer at RT, m
    beacon_enu: np.ndarray  # the shot's transponder, m
    profile: SoundSpeedProfile
    sound_speed_mps: float  # harmonic mean used as the estimator's constant
    pings: tuple[Ping, ...]  # phase-1 conversion (net TT, epoch shifted), for the diagnosis
    shots_as_pings: tuple[Ping, ...]  # as recorded: ST, RT - ST, the response time as tat_s
    svp_path: Path
    attitude: tuple[AttitudeSample, ...]
    truth: Truth
    skipped: Mapping[str, int]

    @property
    def config(self) -> dict[str, Any]:
        """The configuration keys that describe this data (everything else: defaults): the
        sound-velocity table, the ship interrogating, a listening window for 1,350 m deep
        transponders (round trips up to ~5.5 s with their 1.06 s response), and a range bias
        common to every transponder (the travel-time errors are correlated in time: lag-1
        0.88 / 0.79; GARPOS models them as one sound-speed perturbation in time)."""
        return {
            "sound_speed": {"svp_path": str(self.svp_path)},
            "vehicle": {"role": "interrogates"},
            "range_model": "slant",
            "range_bias": "common",
            "noise": {"estimate": True},
            "initial_state": {"start": "kinematic_fit", "std": [10, 10, 0.1, 3.0, 0.5, 0.5, 0.02]},
            "gates": {"window_s": 10.0},
        }

    @functools.cached_property
    def attitude_times(self) -> frozenset[float]:
        """Times of the attitude samples, s."""
        return frozenset(a.time_s for a in self.attitude)

    def column(self, name: str) -> np.ndarray:
        """One attribute of every shot, as an array."""
        return np.array([getattr(shot, name) for shot in self.shots])


def load_campaign(directory: Path, name: str) -> Campaign:
    """Read one campaign's three files and convert it (see the module docstring)."""
    site = read_gnssa_site(directory / f"SAGA.{name}-initcfg.ini")
    every = read_gnssa_shots(directory / f"SAGA.{name}-obs.csv")
    table = read_sound_velocity_table(directory / f"SAGA.{name}-svp.csv")
    skipped = Counter(
        "flagged by the source" if s.rejected else "transponder not in the site file"
        for s in every
        if s.rejected or s.transponder not in site.transponders
    )
    shots = tuple(
        sorted(
            (s for s in every if not s.rejected and s.transponder in site.transponders),
            key=lambda s: s.transmit_time_s,
        )
    )
    transmit, receive = transducer_positions_enu(shots, site.antenna_to_transducer_frd_m)
    beacons = np.array([site.transponders[s.transponder] for s in shots])
    profile = SoundSpeedProfile(table.depth_m, table.speed_mps)
    speed = profile.effective_speed_mps(
        float(np.mean(-transmit[:, 2])), float(np.mean(-beacons[:, 2]))
    )
    shots_as_pings = tuple(
        Ping(
            time_s=s.transmit_time_s,
            beacon_id=int(s.transponder.lstrip("M")),
            beacon_north_m=float(b[1]),
            beacon_east_m=float(b[0]),
            beacon_depth_m=float(-b[2]),
            rtt_s=s.receive_time_s - s.transmit_time_s,
            tat_s=s.response_time_s,
        )
        for s, b in zip(shots, beacons, strict=True)
    )
    pings = tuple(
        Ping(
            time_s=s.transmit_time_s + s.response_time_s / 2.0,
            beacon_id=int(s.transponder.lstrip("M")),
            beacon_north_m=float(b[1]),
            beacon_east_m=float(b[0]),
            beacon_depth_m=float(-b[2]),
            rtt_s=s.travel_time_s,
        )
        for s, b in zip(shots, beacons, strict=True)
    )
    samples = sorted(
        [
            (s.transmit_time_s, p, s.attitude_transmit_rad)
            for s, p in zip(shots, transmit, strict=True)
        ]
        + [
            (s.receive_time_s, p, s.attitude_receive_rad)
            for s, p in zip(shots, receive, strict=True)
        ],
        key=lambda sample: sample[0],
    )
    attitude: list[AttitudeSample] = []
    truth_rows: list[tuple[float, float, float]] = []
    for time_s, position, (heading, pitch, roll) in samples:
        if attitude and time_s <= attitude[-1].time_s:
            skipped["attitude sample at a time already taken"] += 1
            continue
        attitude.append(AttitudeSample(time_s, float(-position[2]), heading, roll, pitch))
        truth_rows.append((time_s, float(position[1]), float(position[0])))
    truth = Truth(*(np.array(column) for column in zip(*truth_rows, strict=True)))
    return Campaign(
        name,
        shots,
        site,
        transmit,
        receive,
        beacons,
        profile,
        speed,
        pings,
        shots_as_pings,
        directory / f"SAGA.{name}-svp.csv",
        tuple(attitude),
        truth,
        dict(skipped),
    )


def write_inputs(campaign: Campaign, folder: Path) -> None:
    """``R.csv``, ``A.csv``, ``T.csv`` in the formats ``lbl estimate`` reads, and ``C.yaml``."""
    folder.mkdir(parents=True, exist_ok=True)
    tables: dict[str, tuple[tuple[str, ...], list[tuple[Any, ...]]]] = {
        "R.csv": (
            (*PING_COLUMNS, "tat_s"),
            [
                (
                    p.time_s,
                    p.beacon_id,
                    p.beacon_north_m,
                    p.beacon_east_m,
                    p.beacon_depth_m,
                    p.rtt_s,
                    p.tat_s,
                )
                for p in campaign.shots_as_pings
            ],
        ),
        "A.csv": (
            ("time_s", "depth_m", "heading_deg", "roll_deg", "pitch_deg"),
            [
                (
                    a.time_s,
                    a.depth_m,
                    math.degrees(a.heading_rad),
                    math.degrees(a.roll_rad or 0.0),
                    math.degrees(a.pitch_rad or 0.0),
                )
                for a in campaign.attitude
            ],
        ),
        "T.csv": (("time_s", "north_m", "east_m"), list(zip(*campaign.truth[:3], strict=True))),
    }
    for name, (header, rows) in tables.items():
        with (folder / name).open("w", newline="", encoding="utf-8") as stream:
            writer = csv.writer(stream, lineterminator="\n")
            writer.writerow(header)
            writer.writerows(
                [repr(v) if isinstance(v, int) else repr(float(v)) for v in row] for row in rows
            )
    (folder / "C.yaml").write_text(yaml.safe_dump(campaign.config), encoding="utf-8")


# -- the data --


def _lines(times_s: np.ndarray) -> np.ndarray:
    """Survey-line index of each (sorted) time: a new line after every gap > LINE_GAP_S."""
    return np.concatenate(([0], np.cumsum(np.diff(times_s) > LINE_GAP_S)))


def _samples(c: Campaign) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Time-sorted truth at every ST and RT: time, transducer, antenna, attitude (each (n, 3))."""
    time_s = np.concatenate((c.column("transmit_time_s"), c.column("receive_time_s")))
    order = np.argsort(time_s, kind="stable")
    transducer = np.concatenate((c.transmit_enu, c.receive_enu))[order]
    antenna = np.concatenate(
        (c.column("antenna_transmit_enu_m"), c.column("antenna_receive_enu_m"))
    )[order]
    attitude = np.concatenate(
        (c.column("attitude_transmit_rad"), c.column("attitude_receive_rad"))
    )[order]
    return time_s[order], transducer, antenna, attitude


def _velocity(time_s: np.ndarray, east_north: np.ndarray) -> np.ndarray:
    """Velocity (east, north) m/s at each sample: straight-line fit over ±VELOCITY_HALF_WINDOW_S
    within its survey line (NaN where fewer than 6 samples)."""
    line = _lines(time_s)
    velocity = np.full((len(time_s), 2), np.nan)
    for i, t in enumerate(time_s):
        near = (np.abs(time_s - t) <= VELOCITY_HALF_WINDOW_S) & (line == line[i])
        if near.sum() >= 6:
            design = np.column_stack((np.ones(near.sum()), time_s[near] - t))
            velocity[i] = np.linalg.lstsq(design, east_north[near], rcond=None)[0][1]
    return velocity


def _increment_psd(time_s: np.ndarray, values: np.ndarray, lag_s: float) -> np.ndarray:
    """Mean squared increment over ``lag_s`` within survey lines, divided by the lag: a random
    walk's spectral density per component (units²/s)."""
    line = _lines(time_s)
    later = np.searchsorted(time_s, time_s + lag_s)
    ok = later < len(time_s)
    i, j = np.nonzero(ok)[0], later[ok]
    keep = (line[i] == line[j]) & (np.abs(time_s[j] - time_s[i] - lag_s) < 2.0)
    increments = values[j[keep]] - values[i[keep]]
    increments = increments[np.all(np.isfinite(increments.reshape(len(increments), -1)), axis=1)]
    return np.mean(increments**2, axis=0) / lag_s


def sway_en_m(c: Campaign) -> np.ndarray:
    """The transducer's horizontal (east, north) motion from pitch and roll alone (the lever arm
    swung by the ship's attitude) at every transmit and receive sample, m, shape (2 shots, 2)."""
    _, transducer, antenna, attitude = _samples(c)
    level = transducer_offset_enu(c.site.antenna_to_transducer_frd_m, attitude[:, 0], 0.0, 0.0)
    return (transducer - antenna - level)[:, :2]


def with_sway(c: Campaign, track: Track) -> Track:
    """``track`` with the sway's variance (:func:`sway_en_m`) added to its N and E variances:
    what a smooth path's covariance lacks for the instantaneous transducer position."""
    east_var, north_var = np.var(sway_en_m(c), axis=0)
    covariance = track.P.copy()
    covariance[:, 0, 0] += north_var
    covariance[:, 1, 1] += east_var
    return Track(track.time_s, track.x, covariance)


def describe_data(c: Campaign) -> tuple[list[str], list[float]]:
    """Shots, schedule, gaps, speed, turn rate, and the process noise the truth suggests.

    Returns the printed rows and the report model's W suggested by the truth (N, E, ψ, Va,
    Vx, Vy; the 60 s lag's densities).
    """
    transmit = c.column("transmit_time_s")
    spacing = np.diff(transmit)
    gaps = spacing > LINE_GAP_S
    time_s, transducer, _, attitude = _samples(c)
    heading = np.unwrap(attitude[:, 0])
    velocity = _velocity(time_s, transducer[:, :2])
    speed = np.hypot(*velocity.T)
    line = _lines(time_s)
    same_line = line[1:] == line[:-1]
    turn = np.degrees(np.diff(heading)[same_line] / np.diff(time_s)[same_line])
    across = np.degrees(np.diff(heading)[~same_line])
    counts = Counter(s.transponder for s in c.shots)
    response = c.column("response_time_s")
    rows = [
        f"shots {len(c.shots)} over {(transmit[-1] - transmit[0]) / 3600:.2f} h "
        f"(skipped: {sum(c.skipped.values())}); per transponder "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())),
        f"schedule: shot spacing 5-95 % {np.percentile(spacing[~gaps], 5):.2f}-"
        f"{np.percentile(spacing[~gaps], 95):.2f} s (pairs 1.09 s apart every 10 s); "
        f"response time RT-ST-TT {response.min():.6f}-{response.max():.6f} s",
        f"gaps > {LINE_GAP_S:.0f} s: {gaps.sum()}, lengths "
        + ", ".join(f"{g:.0f}" for g in spacing[gaps])
        + " s; heading change across them "
        + ", ".join(f"{a:+.0f}" for a in across)
        + " deg",
        f"ship speed over ground (transducer): median {np.nanmedian(speed):.2f}, 5-95 % "
        f"{np.nanpercentile(speed, 5):.2f}-{np.nanpercentile(speed, 95):.2f} m/s; turn rate "
        f"within lines |ω| median {np.median(np.abs(turn)):.2f}, 95 % "
        f"{np.percentile(np.abs(turn), 95):.2f}, max {np.abs(turn).max():.2f} deg/s",
        f"transducer depth {np.mean(-transducer[:, 2]):.2f} ± {np.std(-transducer[:, 2]):.2f} m; "
        f"transponders {np.min(-c.beacon_enu[:, 2]):.0f}-{np.max(-c.beacon_enu[:, 2]):.0f} m "
        f"deep; closest horizontal approach "
        f"{np.min(np.hypot(*(c.transmit_enu - c.beacon_enu)[:, :2].T)):.1f} m",
    ]
    offset = c.site.antenna_to_transducer_frd_m
    sway = sway_en_m(c)
    rows.append(
        f"lever arm {offset} m (forward, right, down): pitch/roll sway of the transducer "
        f"{np.std(sway[:, 0]):.2f} m east, {np.std(sway[:, 1]):.2f} m north (std)"
    )
    # Report model: speed along the heading (Va) and the rest of the velocity (the "current").
    direction = np.column_stack((np.sin(heading), np.cos(heading)))  # (east, north)
    along = np.sum(velocity * direction, axis=1)
    rest = velocity - along[:, None] * direction
    rows.append(
        "process noise the truth suggests (mean squared increment / lag, within lines), lags "
        + ", ".join(f"{lag:.0f}" for lag in NOISE_LAGS_S)
        + " s:"
    )
    densities = {}
    for label, values in (
        ("report model: heading random walk (rad²/s)", heading),
        ("report model: speed along the heading Va (m²/s³)", along),
        ("report model: current = velocity - Va·heading, east and north (m²/s³)", rest),
        ("constant velocity: east and north (m²/s³)", velocity),
    ):
        psd = [np.atleast_1d(_increment_psd(time_s, values, lag)) for lag in NOISE_LAGS_S]
        densities[label] = psd[NOISE_LAGS_S.index(60.0)]
        rows.append(f"  {label}: " + "; ".join(", ".join(f"{v:.1e}" for v in p) for p in psd))
    heading_psd = densities["report model: heading random walk (rad²/s)"]
    speed_psd = densities["report model: speed along the heading Va (m²/s³)"]
    current_psd = densities["report model: current = velocity - Va·heading, east and north (m²/s³)"]
    suggested = [
        0.0,
        0.0,
        float(heading_psd[0]),
        float(speed_psd[0]),
        *map(float, current_psd[::-1]),
    ]
    return rows, suggested


# -- ranges against the truth --


def travel_time_residual_s(c: Campaign) -> np.ndarray:
    """TT minus straight rays at each path's harmonic-mean speed, from the true transducer at
    ST to the transponder and back to the transducer at RT, s."""
    modelled = np.zeros(len(c.shots))
    for position in (c.transmit_enu, c.receive_enu):
        speeds = np.array(
            [
                c.profile.effective_speed_mps(-p[2], -b[2])
                for p, b in zip(position, c.beacon_enu, strict=True)
            ]
        )
        modelled += np.linalg.norm(position - c.beacon_enu, axis=1) / speeds
    return c.column("travel_time_s") - modelled


def travel_time_rows(c: Campaign, residual: np.ndarray) -> list[str]:
    """Mean and spread of the travel-time residual, as a TAT or sound-speed error, in time."""
    travel = c.column("travel_time_s")
    transmit = c.column("transmit_time_s")
    slow = np.array([residual[np.abs(transmit - t) <= 150.0].mean() for t in transmit])
    offset, slope = np.polynomial.polynomial.polyfit(travel, residual, 1)
    names = np.array([s.transponder for s in c.shots])
    per = ", ".join(f"{n} {residual[names == n].mean() * 1e3:+.3f}" for n in sorted(set(names)))
    half = c.sound_speed_mps / 2.0
    lag1 = np.corrcoef(residual[:-1], residual[1:])[0, 1]
    return [
        f"TT - straight-ray model: mean {residual.mean() * 1e3:+.3f} ms "
        f"({residual.mean() * half:+.3f} m one way), std {residual.std() * 1e3:.3f} ms "
        f"({residual.std() * half:.3f} m); per transponder {per} ms",
        f"  as offset + slope·TT: offset {offset * 1e3:+.3f} ms (a TAT error), slope "
        f"{slope:+.2e} (a sound-speed error of {-slope * c.sound_speed_mps:+.2f} m/s)",
        f"  in time: 5-min running mean std {slow.std() * 1e3:.3f} ms, the rest "
        f"{np.std(residual - slow) * 1e3:.3f} ms; lag-1 correlation of consecutive shots "
        f"{lag1:.2f}",
    ]


def epoch_rows(c: Campaign) -> list[str]:
    """One slant range c·TT/2 per shot, against the true distance from the transducer at three
    choices of its epoch: the exact two legs (the reference), the mid-point (ST + RT)/2 (what
    the conversion gives the estimator), and ST + TT/2 (the estimator's own "ping time +
    (RTT − TAT)/2" if given RTT = RT − ST and TAT = the response time)."""
    time_s, transducer, _, _ = _samples(c)
    beacons = c.beacon_enu
    slant = c.column("travel_time_s") * c.sound_speed_mps / 2.0
    two_legs = (
        np.linalg.norm(c.transmit_enu - beacons, axis=1)
        + np.linalg.norm(c.receive_enu - beacons, axis=1)
    ) / 2.0
    transmit, receive = c.column("transmit_time_s"), c.column("receive_time_s")
    rows = []
    for label, epoch in (
        ("mid-point (ST + RT)/2", (transmit + receive) / 2.0),
        ("ST + TT/2", transmit + c.column("travel_time_s") / 2.0),
    ):
        position = np.column_stack([np.interp(epoch, time_s, transducer[:, k]) for k in range(3)])
        difference = (slant - np.linalg.norm(position - beacons, axis=1)) - (slant - two_legs)
        rows.append(
            f"  range epoch {label}: distance error against the two legs mean "
            f"{difference.mean():+.3f} m, std {difference.std():.3f} m, largest "
            f"{np.abs(difference).max():.2f} m"
        )
    return ["slant range c·TT/2 referred to one epoch:", *rows]


class BenchRanges(NamedTuple):
    """The estimator's in-plane ranges of the shots, with the shots' transmit times (s) and the
    true transducer (north, east) at each range epoch (m)."""

    ranges: list[RangeMeasurement]
    transmit_s: np.ndarray
    truth_ne: np.ndarray
    slant_std_m: float


def bench_ranges(c: Campaign, slant_std_m: float) -> BenchRanges:
    """Every shot through ``ranging.ping_to_range`` (constant speed, the true transducer depth
    at the range epoch, first-order in-plane variance of a slant error ``slant_std_m``); shots
    whose range cannot be projected are left out."""
    sound = ConstantSoundSpeed(c.sound_speed_mps)
    rtt_variance = slant_std_m**2 / slant_variance_m2(1.0, c.sound_speed_mps)
    time_s, transducer, _, _ = _samples(c)
    ranges, transmit, truth = [], [], []
    for ping, shot in zip(c.pings, c.shots, strict=True):
        if ping.rtt_s is None:  # no reply: nothing to project
            continue
        epoch = ping.time_s + ping.rtt_s / 2.0
        depth = float(np.interp(epoch, time_s, -transducer[:, 2]))
        measurement = ping_to_range(ping, depth, sound, rtt_variance, tat_s=0.0)
        if isinstance(measurement, RangeMeasurement):
            ranges.append(measurement)
            transmit.append(shot.transmit_time_s)
            truth.append(_true_ne(c.truth, epoch))
    return BenchRanges(ranges, np.array(transmit), np.array(truth), slant_std_m)


def _true_ne(truth: Truth, time_s: float) -> np.ndarray:
    """True (north, east) at a time, m (linear interpolation)."""
    return np.array(
        [
            np.interp(time_s, truth.time_s, truth.north_m),
            np.interp(time_s, truth.time_s, truth.east_m),
        ]
    )


def range_residuals(bench: BenchRanges) -> list[str]:
    """In-plane range (what the filter uses) minus the truth geometry, near and far."""
    ranges, truth_ne = bench.ranges, bench.truth_ne
    beacons = np.array([(m.beacon_north_m, m.beacon_east_m) for m in ranges])
    horizontal = np.hypot(*(truth_ne - beacons).T)
    in_plane = np.array([m.range_m for m in ranges]) - horizontal
    sigma = np.sqrt([m.variance_m2 for m in ranges])
    near = horizontal < 300.0
    mad = 1.4826 * np.median(np.abs(in_plane - np.median(in_plane)))
    normalised = in_plane / sigma
    return [
        f"in-plane range - truth ({len(ranges)} ranges): mean {in_plane.mean():+.2f} m, std "
        f"{in_plane.std():.2f} m, robust std {mad:.2f} m; within 300 m horizontally of the "
        f"transponder ({near.sum()}): mean {in_plane[near].mean():+.2f} m, std "
        f"{in_plane[near].std():.2f} m, largest {np.abs(in_plane[near]).max():.1f} m",
        f"  divided by the first-order in-plane sigma of a {bench.slant_std_m:.2f} m slant error: "
        f"mean {normalised.mean():+.2f}, std {np.std(normalised):.2f} (near: mean "
        f"{normalised[near].mean():+.2f}, std {np.std(normalised[near]):.2f})",
    ]


# -- static fixes --


class BenchFixes(NamedTuple):
    """The plain bench fixes: their epochs (s) and errors against the truth (m)."""

    epochs_s: np.ndarray
    errors_m: np.ndarray


def bench_fixes(bench: BenchRanges, truth: Truth) -> tuple[list[str], float, float, BenchFixes]:
    """Least-squares fixes of the bench grouping (FIX_GROUP_S by transmit time), plain and with the
    ship's true motion within the group removed (the error left is range error and geometry).

    Returns the printed rows, the two RMSEs (m) and the plain fixes.
    """
    ranges, transmit_s = bench.ranges, bench.transmit_s
    starts: list[int] = []
    for i, t in enumerate(transmit_s):
        if (
            not starts
            or t - transmit_s[starts[-1]] >= FIX_GROUP_S
            or t - transmit_s[i - 1] > LINE_GAP_S
        ):
            starts.append(i)
    bounds = [*starts, len(ranges)]
    errors: dict[str, list[float]] = {"plain": [], "motion removed": []}
    epochs: list[float] = []
    spans: list[float] = []
    distinct: Counter[int] = Counter()
    for first, end in itertools.pairwise(bounds):
        group = list(ranges[first:end])
        beacons = {m.beacon_id for m in group}
        distinct[len(beacons)] += 1
        if len(beacons) < 3:
            continue
        epoch = float(np.mean([m.time_s for m in group]))
        true_ne = _true_ne(truth, epoch)
        # True displacement from each range's epoch to the fix epoch: moving the beacon by it
        # keeps the range and refers it to the vehicle at the fix epoch.
        shift = np.array([true_ne - _true_ne(truth, m.time_s) for m in group])
        spans.append(group[-1].time_s - group[0].time_s)
        for label, moved in (("plain", np.zeros_like(shift)), ("motion removed", shift)):
            try:
                fix = least_squares_fix(
                    np.array([(m.beacon_north_m, m.beacon_east_m) for m in group]) + moved,
                    [m.range_m for m in group],
                    [m.variance_m2 for m in group],
                    initial_ne=true_ne + 50.0,  # near, not at, the truth: no mirror ambiguity
                )
            except EstimationError:
                continue
            errors[label].append(float(np.hypot(fix.north_m - true_ne[0], fix.east_m - true_ne[1])))
            if label == "plain":
                epochs.append(epoch)
    plain, moved = np.array(errors["plain"]), np.array(errors["motion removed"])
    rmse_plain, rmse_moved = (float(np.sqrt(np.mean(e**2))) for e in (plain, moved))
    rows = [
        f"bench fixes (the shots within {FIX_GROUP_S:.0f} s of a group's first transmit time; "
        f"groups by distinct transponders {dict(sorted(distinct.items()))}): {len(plain)} fixes "
        f"spanning {np.median(spans):.1f} s, RMSE {rmse_plain:.2f} m, median "
        f"{np.median(plain):.2f} m, 95 % {np.percentile(plain, 95):.1f} m",
        f"  the same with the ship's true motion within each group removed: RMSE "
        f"{rmse_moved:.2f} m, median {np.median(moved):.2f} m, 95 % "
        f"{np.percentile(moved, 95):.1f} m",
    ]
    return rows, rmse_plain, rmse_moved, BenchFixes(np.array(epochs), plain)


# -- the estimator --


def _errors(track: Track, truth: Truth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per epoch: planar error vector (n, 2), its NEES with the track's 2×2 covariance, and
    sqrt(trace) of that covariance."""
    north = np.interp(track.time_s, truth.time_s, truth.north_m)
    east = np.interp(track.time_s, truth.time_s, truth.east_m)
    error = np.column_stack((track.x[:, 0] - north, track.x[:, 1] - east))
    covariance = track.P[:, :2, :2]
    nees = np.einsum("ni,nij,nj->n", error, np.linalg.inv(covariance), error)
    return error, nees, np.sqrt(np.trace(covariance, axis1=1, axis2=2))


class _Divergences(logging.Handler):
    """Collects the filter's divergence causes from its log: of every pass of the estimate
    (the EM passes and both motion models' runs), not only the final one, whose restarts are
    ``summary["starts"]``."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.causes: Counter[str] = Counter()

    def emit(self, record: logging.LogRecord) -> None:
        found = re.search(r"^divergence #\d+ at .*\((\w+) at", record.getMessage())
        if found:
            self.causes[found.group(1)] += 1


def run_estimator(
    c: Campaign, changes: Mapping[str, Any] | None = None
) -> tuple[EstimateResult, Counter[str]]:
    """``pipeline.estimate`` on the shots as recorded, the defaults and the data's keys
    (:attr:`Campaign.config`) with ``changes`` (top-level keys) over them; the divergence
    causes from its log."""
    handler = _Divergences()
    logger = logging.getLogger("lbl_estimator")
    logger.addHandler(handler)
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        config = config_from_mapping({**c.config, **(changes or {})})
        result = estimate(c.shots_as_pings, c.attitude, config, c.truth)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    return result, handler.causes


class TrackFigures(NamedTuple):
    """One track against the GNSS truth: horizontal RMSE over every epoch, and at the bench
    fixes' epochs the track covers (m) with the static fixes' own RMSE there and how many
    fixes that is; the share of epochs inside their 2.45σ ellipse, the mean NEES (2 dof), and
    the two-leg slant residual of the shots the track covers (mean, std; m)."""

    rmse_m: float
    rmse_at_fixes_m: float
    static_at_fixes_m: float
    fixes_covered: int
    inside_95: float
    nees_mean: float
    slant_mean_m: float
    slant_std_m: float


def _covered(track_s: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Whether each of ``time_s`` lies between two epochs of the (sorted) track at most
    FIX_GROUP_S apart: not in a data gap, nor in the fit window before a (re)start, where
    the track has nothing to interpolate."""
    after = np.clip(np.searchsorted(track_s, time_s), 1, len(track_s) - 1)
    return (
        (time_s >= track_s[0])
        & (time_s <= track_s[-1])
        & (track_s[after] - track_s[after - 1] <= FIX_GROUP_S)
    )


def track_figures(c: Campaign, track: Track, fixes: BenchFixes) -> TrackFigures:
    """:class:`TrackFigures` of ``track`` (its epochs within the truth's span)."""
    inside = (track.time_s >= c.truth.time_s[0]) & (track.time_s <= c.truth.time_s[-1])
    # a filter restart can be stamped before the epoch it follows: sort for the interpolation
    order = np.argsort(track.time_s[inside], kind="stable")
    clipped = Track(*(a[inside][order] for a in (track.time_s, track.x, track.P)))
    error, nees, _ = _errors(clipped, c.truth)
    covered = _covered(clipped.time_s, fixes.epochs_s)
    epochs = fixes.epochs_s[covered]
    at = np.column_stack(
        [np.interp(epochs, clipped.time_s, clipped.x[:, k]) for k in (0, 1)]
    ) - np.array([_true_ne(c.truth, t) for t in epochs])
    legs = np.zeros(len(c.shots))
    shots = np.ones(len(c.shots), dtype=bool)
    for times, position in (("transmit_time_s", c.transmit_enu), ("receive_time_s", c.receive_enu)):
        t = c.column(times)
        shots &= _covered(clipped.time_s, t)
        east = np.interp(t, clipped.time_s, clipped.x[:, 1])
        north = np.interp(t, clipped.time_s, clipped.x[:, 0])
        estimated = np.column_stack([east, north, position[:, 2]])
        legs += 0.5 * np.linalg.norm(estimated - c.beacon_enu, axis=1)
    slant = (legs - c.column("travel_time_s") * c.sound_speed_mps / 2.0)[shots]
    return TrackFigures(
        float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        float(np.sqrt(np.mean(np.sum(at**2, axis=1)))),
        float(np.sqrt(np.mean(fixes.errors_m[covered] ** 2))),
        int(covered.sum()),
        float(np.mean(nees <= CHI2_2DOF_95)),
        float(np.mean(nees)),
        float(slant.mean()),
        float(slant.std()),
    )


def antenna_truth(c: Campaign) -> Truth:
    """The GNSS antenna's own track at every ST and RT (the first sample of a repeated time)."""
    time_s, _, antenna, _ = _samples(c)
    _, first = np.unique(time_s, return_index=True)
    return Truth(time_s[first], antenna[first, 1], antenna[first, 0])


def lever_arm_ne(c: Campaign) -> np.ndarray:
    """Per shot, the horizontal (north, east) offset from the antenna to the transducer (the
    lever arm rotated by the attitude), the mean of transmit and receive, m, shape (shots, 2)."""
    transmit = c.transmit_enu - c.column("antenna_transmit_enu_m")
    receive = c.receive_enu - c.column("antenna_receive_enu_m")
    return 0.5 * (transmit + receive)[:, [1, 0]]


def batch_track(
    c: Campaign, result: EstimateResult, lever_arm: bool = False
) -> tuple[Track | None, str]:
    """The batch MAP smoother (in-plane ranges, constant-turn model) over the record, started
    from the RTS track, with the noise the estimator chose: each in-plane range's variance the
    first-order projection of the white slant variance, and the estimator's range bias as the
    batch's common Gauss-Markov bias state (same σ and τ); its robust loss at the default
    threshold. With ``lever_arm`` its path is the antenna's, each range predicted from it plus
    :func:`lever_arm_ne` (the transducer's sway is then in the model). None and why if it
    fails."""
    assert result.config is not None
    noise = result.config.noise
    ranges, offsets = [], []
    depth_time = np.array([a.time_s for a in c.attitude])
    depth = np.array([a.depth_m for a in c.attitude])
    rtt_variance_s2 = (noise.range_variance_m2 or 1.0) / (c.sound_speed_mps / 2.0) ** 2
    for ping, offset in zip(c.shots_as_pings, lever_arm_ne(c), strict=True):
        assert ping.rtt_s is not None and ping.tat_s is not None
        epoch = ping.time_s + ping.rtt_s / 2.0
        measurement = ping_to_range(
            ping,
            float(np.interp(epoch, depth_time, depth)),
            ConstantSoundSpeed(c.sound_speed_mps),
            rtt_variance_s2,
            ping.tat_s,
        )
        if isinstance(measurement, RangeMeasurement):
            ranges.append(dataclasses.replace(measurement, time_s=epoch))
            offsets.append(offset)
    psd = (1e-9, 1e-9, *(max(q, 1e-9) for q in noise.process_noise_psd[2:]), 1e-6)
    with_bias = result.config.range_bias != RangeBias.NONE
    config = BatchConfig(
        psd=psd,
        range_variance_m2=None,
        heading_variance_rad2=noise.heading_variance_rad2,
        max_nfev=BATCH_MAX_EVALUATIONS,
        range_bias_std_m=noise.range_bias_std_m if with_bias else 0.0,
        range_bias_time_s=noise.range_bias_time_s,
    )
    try:
        record = build_record(ranges, c.attitude, config, np.array(offsets) if lever_arm else None)
        smoothed = result.smoothed
        initial = initial_from_track(record, smoothed.time_s, smoothed.x[:, :6])
        batch = batch_map_smooth(record, initial, config)
    except EstimationError as err:
        return None, f"failed: {err}"
    weighted = batch.range_weight < 1.0
    return Track(batch.time_s, batch.x, batch.P), (
        f"{batch.nfev} evaluations, {batch.message}; robust loss beyond "
        f"{config.robust_threshold_sigma} σ: {weighted.sum()} of {len(weighted)} ranges "
        f"down-weighted, {np.sum(batch.range_weight < 0.5)} below half weight"
    )


def estimator_batch(c: Campaign) -> Track:
    """The smoothed track of ``pipeline.estimate`` with ``smoother.method: batch`` (its own
    slant ranges taken onto the plane, the filter's noise), after printing its summary line."""
    started = time.process_time()
    result, _ = run_estimator(c, {"smoother": {"method": "batch"}})
    report = result.summary["smoother"]
    print(
        f"lbl estimate's own batch (smoother.method batch; {time.process_time() - started:.0f}"
        f" s CPU): {report.get('evaluations')} evaluations, {report.get('message')}; "
        f"{report.get('ranges_down_weighted')} of {report.get('ranges')} ranges down-weighted"
        f"{'; failed: ' + report['batch_failed'] if 'batch_failed' in report else ''}"
    )
    return result.smoothed


def _noise_text(result: EstimateResult) -> str:
    assert result.config is not None
    noise = result.config.noise
    w = noise.process_noise_psd
    return (
        f"{result.config.motion_model.value}; σ_range {math.sqrt(noise.range_variance_m2 or 0):.2f}"
        f" m, σ_compass {math.degrees(math.sqrt(noise.heading_variance_rad2)):.2f}°, W (ψ, Va, "
        f"Vx, Vy) {w[2]:.1e}, {w[3]:.1e}, {w[4]:.1e}, {w[5]:.1e}; range bias σ "
        f"{noise.range_bias_std_m:.2f} m, τ {noise.range_bias_time_s:.0f} s"
    )


TABLE_HEADER = (
    "| campaign | track | RMSE all epochs (m) | RMSE at the static fixes' epochs it covers (m) | "
    "static fixes there (m, fixes) | slant residual mean ± std (m) | NEES mean | inside 2.45σ |"
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of the SAGA files")
    parser.add_argument(
        "--out", type=Path, default=Path("out/gnssa_saga"), help="R, A, T, C go here"
    )
    args = parser.parse_args(argv)
    table, notes = [], []
    for name in CAMPAIGNS:
        c = load_campaign(args.data, name)
        write_inputs(c, args.out / name)
        print(f"\n=== SAGA {name} (site file {c.site.date}); inputs written to {args.out / name}")
        print(f"sound speed (diagnosis): the profile's harmonic mean {c.sound_speed_mps:.3f} m/s")
        data_rows, suggested_psd = describe_data(c)
        residual = travel_time_residual_s(c)
        slant_std_m = float(residual.std() * c.sound_speed_mps / 2.0)
        bench = bench_ranges(c, slant_std_m)
        fix_rows, rmse_fixes, _, fixes = bench_fixes(bench, c.truth)
        rows = data_rows + travel_time_rows(c, residual) + epoch_rows(c)
        for row in rows + range_residuals(bench) + fix_rows:
            print(row)
        print(
            "W from the truth (N, E, ψ, Va, Vx, Vy): "
            + ", ".join(f"{w:.1e}" for w in suggested_psd)
        )
        started = time.process_time()
        result, causes = run_estimator(c)
        cpu_s = time.process_time() - started
        summary = result.summary
        starts = Counter(start["cause"] for start in summary["starts"])
        print(f"pipeline.estimate ({cpu_s:.0f} s CPU), chosen noise: {_noise_text(result)}")
        rejected = {k: v for k, v in summary["ranges_rejected"].items() if v}
        print(
            f"  ranges used {summary['ranges_used']} of {summary['pings_total']}, rejected "
            f"{rejected}; starts {dict(starts)}, "
            f"divergences in any pass {dict(causes)}; pipeline fixes {summary['fixes']} (RMSE "
            f"{summary['truth']['rmse_fixes_m']:.2f} m, motion-compensated with the RTS velocity)"
        )
        batch, batch_note = batch_track(c, result)
        print(f"  batch MAP smoother: {batch_note}")
        if batch is not None:
            swayed = track_figures(c, with_sway(c, batch), fixes)
            print(
                "  batch with the transducer's pitch/roll sway variance added to its covariance "
                f"(diagnosis): inside 2.45σ {swayed.inside_95:.0%}, NEES {swayed.nees_mean:.1f}"
            )
        antenna, antenna_note = batch_track(c, result, lever_arm=True)
        print(f"  batch with the lever arm in its range model: {antenna_note}")
        if antenna is not None:
            f = track_figures(dataclasses.replace(c, truth=antenna_truth(c)), antenna, fixes)
            print(
                "    its antenna path against the antenna's GNSS truth: RMSE "
                f"{f.rmse_m:.2f} m (at the fixes {f.rmse_at_fixes_m:.2f} m), inside 2.45σ "
                f"{f.inside_95:.0%}, NEES {f.nees_mean:.1f}"
            )
        tracks = {"EKF": result.filter, "RTS": result.smoothed}
        if batch is not None:
            tracks["batch"] = batch
        tracks["lbl estimate, smoother.method batch"] = estimator_batch(c)
        table.append(
            f"| {name} | static fixes | | | {rmse_fixes:.2f}, {len(fixes.epochs_s)} | | | |"
        )
        for label, track in tracks.items():
            f = track_figures(c, track, fixes)
            table.append(
                f"| {name} | {label} | {f.rmse_m:.2f} | {f.rmse_at_fixes_m:.2f} | "
                f"{f.static_at_fixes_m:.2f}, {f.fixes_covered} | "
                f"{f.slant_mean_m:+.2f} ± {f.slant_std_m:.2f} | {f.nees_mean:.1f} | "
                f"{f.inside_95:.0%} |"
            )
        notes.append(f"{name}: {_noise_text(result)}; restarts {dict(starts)}")
    print("\nHorizontal RMSE against the GNSS truth of the transducer; static fixes: one per")
    print(
        f"{FIX_GROUP_S:.0f} s group of shots (no motion compensation); NEES of the 2x2 covariance"
    )
    print(TABLE_HEADER)
    print("|---|---|---|---|---|---|---|---|")
    for row in table:
        print(row)
    print("noise chosen by the estimator:")
    for note in notes:
        print(f"  {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
