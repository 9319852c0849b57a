"""Round trip: a simulated dive written as `.eng` + `.log` and read back by the project's
readers gives the dive back at every sample (to the files' precision) and within the sampling
between samples, on UTC with the glider's clock offset removed, with realistic fixes."""

import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.glider_dives import fixes_north_east, read_glider_files
from lbl_estimator.readers.seaglider import read_eng
from sim.glider import GliderParams, GliderTrajectory, TidalCurrent
from sim.seaglider_writer import (
    SG236_SAMPLING,
    SG561_SAMPLING,
    GliderFileSpec,
    SimulatedDive,
    dives_of,
    write_dive_files,
)

EPOCH_S = 1_279_216_800.0  # 2010-07-15 18:00:00 UTC, the report's field day
ORIGIN = (48.2, -122.4)  # Port Susan
METRES_PER_DEG = 111_195.0
SPEC = GliderFileSpec(clock_offset_s=3.7, magnetic_variation_deg=16.43)
FIX_SEEDS = 150  # dives written, 3 fixes each


def to_lat_lon(north: float, east: float) -> tuple[float, float]:
    east_scale = METRES_PER_DEG * math.cos(math.radians(ORIGIN[0]))
    return ORIGIN[0] + north / METRES_PER_DEG, ORIGIN[1] + east / east_scale


def to_north_east(lat: float, lon: float) -> tuple[float, float]:
    east_scale = METRES_PER_DEG * math.cos(math.radians(ORIGIN[0]))
    return (lat - ORIGIN[0]) * METRES_PER_DEG, (lon - ORIGIN[1]) * east_scale


@pytest.fixture(scope="module")
def dive() -> SimulatedDive:
    """The second dive of a simulated day: turning, with tidal current and turn noise."""
    params = GliderParams(
        turn_schedule=((0.0, math.radians(0.9)), (4500.0, math.radians(-0.6))),
        turn_noise_rps=math.radians(0.2),
    )
    current = TidalCurrent(amplitude_mps=0.15, direction_rad=math.radians(120.0))
    trajectory = GliderTrajectory.simulate(params, current, 2 * params.cycle_s, seed=4)
    return SimulatedDive(trajectory, 2, params.cycle_s, params.cycle_s + params.dive_s)


def _write(folder: Path, dive: SimulatedDive, seed: int = 1, spec: GliderFileSpec = SPEC):
    folder.mkdir(exist_ok=True)
    return write_dive_files(
        folder, dive, epoch_s=EPOCH_S, to_lat_lon=to_lat_lon, spec=spec, seed=seed
    )


def test_round_trip_gives_the_dive_at_every_sample(tmp_path: Path, dive: SimulatedDive) -> None:
    eng_path, _ = _write(tmp_path / "files", dive)
    record = read_glider_files([tmp_path / "files"], clock_offset_s=SPEC.clock_offset_s)
    (read,) = record.dives
    assert (read.glider_id, read.dive_number) == (561, 2)
    assert read.magnetic_variation_deg == 16.4  # written with one decimal, like the glider
    # Dated with the simulated day's date, on the glider's clock (3.7 s ahead of UTC).
    start = datetime.fromtimestamp(EPOCH_S + dive.start_s + 3.7, UTC).replace(microsecond=0)
    assert read_eng(eng_path).start_utc == start
    times = np.array([s.time_s for s in record.attitude]) - EPOCH_S
    assert dive.start_s < times[0] and times[-1] <= dive.end_s
    truth = [dive.trajectory.state_at(float(t)) for t in times]
    depth_error = [s.depth_m - t.depth_m for s, t in zip(record.attitude, truth, strict=True)]
    heading_error = [
        (s.heading_rad - t.heading_rad + math.pi) % (2 * math.pi) - math.pi
        for s, t in zip(record.attitude, truth, strict=True)
    ]
    pitch_error = [s.pitch_rad - t.pitch_rad for s, t in zip(record.attitude, truth, strict=True)]
    roll_error = [s.roll_rad - t.roll_rad for s, t in zip(record.attitude, truth, strict=True)]
    # Each sample is the truth to the files' precision: elaps_t 1 ms (0.03 mm of depth at
    # 0.07 m/s), depth 0.01 mm, angles 0.001°.
    assert np.max(np.abs(depth_error)) < 1e-4
    assert np.degrees(np.max(np.abs(heading_error))) < 2e-3
    assert np.degrees(np.max(np.abs(pitch_error))) < 1e-3
    assert np.degrees(np.max(np.abs(roll_error))) < 1e-3


def test_between_samples_the_dive_is_within_the_sampling(
    tmp_path: Path, dive: SimulatedDive
) -> None:
    _write(tmp_path / "files", dive)
    record = read_glider_files([tmp_path / "files"], clock_offset_s=SPEC.clock_offset_s)
    times = np.array([s.time_s for s in record.attitude]) - EPOCH_S
    grid = dive.trajectory.time_s
    inside = (grid >= times[0]) & (grid <= times[-1])
    depth = np.interp(grid[inside], times, [s.depth_m for s in record.attitude])
    depth_rms = np.sqrt(np.mean((depth - dive.trajectory.depth_m[inside]) ** 2))
    heading = np.interp(grid[inside], times, np.unwrap([s.heading_rad for s in record.attitude]))
    truth = np.unwrap(dive.trajectory.heading_rad[inside])
    heading_error = (heading - truth + math.pi) % (2 * math.pi) - math.pi
    heading_rms = np.degrees(np.sqrt(np.mean(heading_error**2)))
    # Linear profile: exact but at apogee; a turn of 0.9°/s with noise: a fraction of a degree.
    assert depth_rms < 0.2
    assert heading_rms < 1.0
    rate = np.array([s.turn_rate_rps for s in record.attitude], dtype=float)
    true_rate = np.interp(times, grid, dive.trajectory.turn_rate_rps)
    assert np.degrees(np.sqrt(np.nanmean((rate - true_rate) ** 2))) < 0.15


def test_sampling_imitates_sg561(tmp_path: Path, dive: SimulatedDive) -> None:
    _write(tmp_path / "files", dive)
    record = read_glider_files([tmp_path / "files"], clock_offset_s=SPEC.clock_offset_s)
    times = np.array([s.time_s for s in record.attitude]) - EPOCH_S
    intervals = np.diff(times)
    assert np.median(intervals) == pytest.approx(30.0, abs=0.1)
    assert intervals.min() > 29.9 and intervals.max() <= 30.2 + 3.0 + 15.0
    apogee = dive.trajectory.time_s[
        np.argmax(dive.trajectory.depth_m * (dive.trajectory.time_s >= dive.start_s))
    ]
    across = np.searchsorted(times, apogee) - 1
    assert intervals[across] >= 35.0  # the VBD pump at apogee
    assert 5.0 <= times[0] - dive.start_s <= 45.0
    assert SG236_SAMPLING.interval_at(60.0) == 5.0 and SG236_SAMPLING.interval_at(150.0) == 10.0
    assert SG561_SAMPLING.interval_at(500.0) == 30.0


def test_fixes_are_realistic(tmp_path: Path, dive: SimulatedDive) -> None:
    _write(tmp_path / "files", dive)
    record = read_glider_files([tmp_path / "files"], clock_offset_s=SPEC.clock_offset_s)
    names = [fix.name for fix in record.fixes]
    assert names == ["GPS1", "GPS2", "GPS"]
    first, last = record.span_s
    gps1, gps2, gps = record.fixes
    assert gps1.time_s < gps2.time_s < first - 15.0 + 1.0 and gps.time_s > last
    assert all(fix.time_s == round(fix.time_s) for fix in record.fixes)
    for local, fix in zip(fixes_north_east(record.fixes, to_north_east), record.fixes, strict=True):
        true = dive.trajectory.state_at(fix.time_s - EPOCH_S)
        error = math.hypot(local.north_m - true.north_m, local.east_m - true.east_m)
        assert 0.8 <= fix.hdop <= 2.0
        assert error < 4.0 * fix.drms_m + 2.0  # noise, plus DDMM.mmm's 1.85 m steps


def test_fixes_scatter_as_their_stated_accuracy(tmp_path: Path, dive: SimulatedDive) -> None:
    """Over many seeds the fixes read back (variance DRMS²/2 per axis) are as noisy as stated:
    the normalised squared error (NEES, χ² with 2 degrees of freedom) has mean 2, and 5 % of
    fixes lie beyond 2.45σ. Bounds: 4 standard errors (450 fixes: NEES mean ±0.38, share
    ±4.1 %)."""
    nees = []
    for seed in range(FIX_SEEDS):
        folder = tmp_path / str(seed)
        _write(folder, dive, seed=seed)
        record = read_glider_files([folder], clock_offset_s=SPEC.clock_offset_s)
        for local in fixes_north_east(record.fixes, to_north_east):
            true = dive.trajectory.state_at(local.time_s - EPOCH_S)
            error_m2 = (local.north_m - true.north_m) ** 2 + (local.east_m - true.east_m) ** 2
            nees.append(error_m2 / local.variance_m2)
    assert len(nees) == 3 * FIX_SEEDS
    assert abs(np.mean(nees) - 2.0) < 4.0 * 2.0 / math.sqrt(len(nees))
    beyond = np.mean(np.array(nees) > 2.45**2)
    assert abs(beyond - 0.05) < 4.0 * math.sqrt(0.05 * 0.95 / len(nees)), beyond


def test_files_are_deterministic_for_a_seed(tmp_path: Path, dive: SimulatedDive) -> None:
    first = [p.read_bytes() for p in _write(tmp_path / "a", dive, seed=5)]
    again = [p.read_bytes() for p in _write(tmp_path / "b", dive, seed=5)]
    other = [p.read_bytes() for p in _write(tmp_path / "c", dive, seed=6)]
    assert first == again and first != other


def test_dives_of_finds_each_complete_dive_of_a_day() -> None:
    params = GliderParams()
    current = TidalCurrent(amplitude_mps=0.05, direction_rad=0.0)
    trajectory = GliderTrajectory.simulate(params, current, 2.5 * params.cycle_s, seed=0)
    dives = dives_of(trajectory)
    assert [d.dive_number for d in dives] == [1, 2]  # the third is still under water at the end
    below_1m_s = 1.0 / params.descent_rate_mps  # a dive starts where the glider passes 1 m
    for number, found in enumerate(dives):
        assert found.start_s == pytest.approx(number * params.cycle_s + below_1m_s, abs=1.0)
        assert found.end_s == pytest.approx(
            number * params.cycle_s + params.dive_s - below_1m_s, abs=1.0
        )
