"""Flight parameters from a track: a synthetic dive flown exactly by the flight model, tracked
without error, gives back the model's speed and glide angle; the turn-rate table recovers a
known turn-rate-per-roll law; the CSV files read back."""

import csv
import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.errors import InputError
from lbl_estimator.flight_model import steady_flight_from_buoyancy
from lbl_estimator.flight_parameters import (
    flight_parameters,
    turn_rate_by_roll,
    write_flight_parameters_csv,
    write_turn_rate_table_csv,
)
from lbl_estimator.glider_dives import GliderRecord
from lbl_estimator.pipeline import Track
from lbl_estimator.readers.seaglider import DiveRecord
from lbl_estimator.types import StateIndex
from lbl_nodes.bagfiles.glider_files import track_flight
from sim.seaglider_writer import SG561_FLIGHT_MODEL as PARAMS

START = datetime(2010, 7, 15, 18, 0, 0, tzinfo=UTC)
CURRENT = (0.05, -0.08)  # north, east, m/s


def _dive(time_s, depth_m, heading_deg, pitch_deg, roll_deg) -> DiveRecord:
    return DiveRecord(
        source="synthetic",
        glider_id=1,
        dive_number=7,
        start_utc=START,
        time_s=time_s,
        depth_m=depth_m,
        heading_magnetic_deg=heading_deg,
        heading_true_deg=heading_deg % 360.0,
        pitch_deg=pitch_deg,
        roll_deg=roll_deg,
        magnetic_variation_deg=0.0,
        gps_start=None,
        gps_end=None,
        rows_dropped=0,
        flight_model=PARAMS,
    )


def _flown_dive(seed: int = 0):
    """A descent then a climb at the model's own steady flight, turning 0.3 °/s, sampled
    irregularly (5-30 s); the true track every 4 s with a constant current."""
    rng = np.random.default_rng(seed)
    time_s = np.concatenate(([0.0], np.cumsum(rng.uniform(5.0, 30.0, 140))))
    half = time_s[-1] / 2.0
    descending = time_s < half
    pitch_deg = np.where(descending, -20.0, 20.0)
    flight = steady_flight_from_buoyancy(
        np.where(descending, -0.2, 0.2), np.radians(pitch_deg), PARAMS
    )
    w = flight.vertical_speed_mps
    # Depth from w (piecewise constant, continuous at the turn) and heading from the turn rate.
    depth = np.concatenate(([0.0], np.cumsum(-w[:-1] * np.diff(time_s)))) + 5.0
    heading_deg = 30.0 + 0.3 * time_s
    roll_deg = np.full(time_s.size, 10.0)
    track_t = np.arange(0.0, time_s[-1], 4.0)
    horizontal = np.interp(track_t, time_s, flight.horizontal_speed_mps)
    psi = np.radians(30.0 + 0.3 * track_t)
    north_rate = horizontal * np.cos(psi) + CURRENT[0]
    east_rate = horizontal * np.sin(psi) + CURRENT[1]
    north = np.concatenate(([0.0], np.cumsum(0.5 * (north_rate[1:] + north_rate[:-1]) * 4.0)))
    east = np.concatenate(([0.0], np.cumsum(0.5 * (east_rate[1:] + east_rate[:-1]) * 4.0)))
    dive = _dive(time_s, depth, heading_deg, pitch_deg, roll_deg)
    record = GliderRecord((dive,), (), (), 0.0)
    return record, dive.start_s + track_t, north, east, flight


def test_tracked_speed_and_glide_angle_match_the_model() -> None:
    record, track_t, north, east, _ = _flown_dive()
    n = track_t.size
    result = flight_parameters(
        record,
        track_t,
        north,
        east,
        current_north_mps=np.full(n, CURRENT[0]),
        current_east_mps=np.full(n, CURRENT[1]),
    )
    assert result.time_s.size > 100
    assert np.all(result.dive == 7)
    # Away from the turn at apogee (where w changes sign), the track gives the model back.
    steady = np.abs(result.time_s - result.time_s.mean()) > 120.0
    np.testing.assert_allclose(
        result.track_horizontal_speed_mps[steady],
        result.model_horizontal_speed_mps[steady],
        atol=0.002,
    )
    np.testing.assert_allclose(
        result.track_glide_angle_deg[steady], result.model_glide_angle_deg[steady], atol=0.3
    )
    np.testing.assert_allclose(
        result.track_speed_mps[steady], result.model_speed_mps[steady], atol=0.002
    )
    np.testing.assert_allclose(result.turn_rate_dps, 0.3, atol=1e-9)
    # Without the current the track's speed is over ground: off by up to |current| = 9.4 cm/s.
    over_ground = flight_parameters(record, track_t, north, east)
    difference = over_ground.track_horizontal_speed_mps - result.track_horizontal_speed_mps
    assert 0.05 < np.nanmax(np.abs(difference)) <= math.hypot(*CURRENT) + 0.002


def test_samples_outside_the_track_are_left_out() -> None:
    record, track_t, north, east, _ = _flown_dive()
    middle = slice(track_t.size // 4, track_t.size // 2)
    result = flight_parameters(record, track_t[middle], north[middle], east[middle])
    assert result.time_s.min() >= track_t[middle][0] and result.time_s.max() <= track_t[middle][-1]
    assert 0 < result.time_s.size < record.dives[0].time_s.size / 2


def test_turn_rate_table_recovers_a_roll_law() -> None:
    rng = np.random.default_rng(3)
    time_s = np.arange(0.0, 6000.0, 10.0)
    climbing = time_s >= 3000.0
    # Roll held for 200 s at a time (the glider rolls, then holds), in bins of 5°.
    block_roll = np.round(rng.uniform(-22.0, 22.0, 30) / 5.0) * 5.0 + rng.uniform(-1, 1, 30)
    roll = np.repeat(block_roll, 20)
    # Turn left descending and right climbing for the same roll (sg561: 0.003-0.038 and
    # 0.043-0.052 1/s); the heading integrates the rate exactly between samples.
    per_roll = np.where(climbing, 0.045, -0.02)
    rate = per_roll * roll
    heading = 100.0 + np.concatenate(([0.0], np.cumsum(rate[:-1] * 10.0)))
    depth = np.where(climbing, 100.0 - 0.1 * (time_s - 3000.0), 0.1 * time_s) + 1.0
    dive = _dive(time_s, depth, heading, np.where(climbing, 18.0, -18.0), roll)
    record = GliderRecord((dive,), (), (), 0.0)
    result = flight_parameters(
        record, dive.start_s + time_s, np.zeros(time_s.size), np.zeros(time_s.size)
    )
    table = turn_rate_by_roll(result)
    assert {b.phase for b in table} == {"descent", "climb"}
    for entry in table:
        assert entry.roll_low_deg < entry.roll_mean_deg < entry.roll_high_deg
        if entry.samples >= 20:
            expected = (0.045 if entry.phase == "climb" else -0.02) * entry.roll_mean_deg
            # The compass rate is a central difference: the first sample after a roll change
            # (1 in 20) averages the two rolls' rates, biasing a bin by up to 0.05 °/s.
            assert entry.turn_rate_mean_dps == pytest.approx(expected, abs=0.06)
    assert sum(b.samples for b in table) >= time_s.size - 4


def test_csv_files_read_back(tmp_path: Path) -> None:
    record, track_t, north, east, _ = _flown_dive()
    result = flight_parameters(record, track_t, north, east)
    write_flight_parameters_csv(tmp_path / "flight.csv", result)
    with open(tmp_path / "flight.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == result.time_s.size
    assert rows[0]["dive"] == "7"
    assert float(rows[5]["model_speed_mps"]) == pytest.approx(result.model_speed_mps[5], rel=1e-9)
    assert float(rows[5]["time_s"]) == pytest.approx(result.time_s[5], abs=1e-3)
    table = turn_rate_by_roll(result)
    write_turn_rate_table_csv(tmp_path / "turn.csv", table)
    with open(tmp_path / "turn.csv", newline="") as handle:
        read = list(csv.DictReader(handle))
    assert [row["phase"] for row in read] == [b.phase for b in table]
    assert [int(row["samples"]) for row in read] == [b.samples for b in table]


def test_a_track_with_an_epoch_given_twice_counts_it_once() -> None:
    """A smoothed track holds an epoch twice at a restart or a surfacing (seen on sg236 dive 3):
    the track's flight counts it once, with its later row, as the same track without it."""
    record, track_t, north, east, _ = _flown_dive()
    n = track_t.size
    x = np.zeros((n, StateIndex.CURRENT_EAST + 1))
    x[:, StateIndex.NORTH], x[:, StateIndex.EAST] = north, east
    x[:, StateIndex.CURRENT_NORTH], x[:, StateIndex.CURRENT_EAST] = CURRENT
    twice = n // 2
    doubled = np.insert(x, twice, x[twice] + 50.0, axis=0)  # an earlier row at the same time
    time_doubled = np.insert(track_t, twice, track_t[twice])
    with pytest.raises(InputError, match="not strictly increasing"):
        flight_parameters(record, time_doubled, doubled[:, 0], doubled[:, 1])
    empty = np.zeros((len(time_doubled), 0, 0))
    once = track_flight(record, Track(time_doubled, doubled, empty))
    plain = track_flight(record, Track(track_t, x, np.zeros((n, 0, 0))))
    np.testing.assert_array_equal(once.track_speed_mps, plain.track_speed_mps)
