"""Simulated glider kinematics: unicycle turns, dive profile, currents, real-dive replay."""

import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.errors import ConfigError
from lbl_estimator.readers.seaglider import load_dive, read_nc
from sim.glider import (
    M2_PERIOD_S,
    DivePhase,
    GliderParams,
    GliderTrajectory,
    TidalCurrent,
    attitude_samples,
    constant_current,
    dive_phase,
    trajectory_from_dive,
)

STILL = constant_current(0.0, 0.0)
TURN_RPS = math.radians(0.9)  # the report's simulated turn rate (Sec 5)


def test_state_at_interpolates_every_column_linearly_like_np_interp() -> None:
    params = GliderParams(turn_schedule=((0.0, TURN_RPS),))
    trajectory = GliderTrajectory.simulate(params, constant_current(0.1, -0.05), params.cycle_s)
    grid = trajectory.time_s
    times = np.concatenate(([grid[0]], np.random.default_rng(3).uniform(grid[0], grid[-1], 200)))
    for t in times:
        state = trajectory.state_at(float(t))
        for name in ("north_m", "east_m", "depth_m", "speed_mps", "pitch_rad", "roll_rad"):
            expected = np.interp(t, grid, getattr(trajectory, name))
            assert getattr(state, name) == pytest.approx(expected, abs=1e-9), name
        heading = np.interp(t, grid, trajectory.heading_rad) % (2.0 * math.pi)
        assert state.heading_rad == pytest.approx(heading, abs=1e-9)
        assert state.current_north_mps == pytest.approx(0.1) and state.time_s == t


def test_constant_turn_flies_a_circle_of_radius_v_over_omega() -> None:
    params = GliderParams(turn_schedule=((0.0, TURN_RPS),))
    heading0 = math.radians(30.0)
    trajectory = GliderTrajectory.simulate(
        params, STILL, params.descent_s, start_ne_m=(5.0, -7.0), initial_heading_rad=heading0
    )
    radius = params.speed_mps / TURN_RPS  # 19.1 m
    # Turning clockwise from heading ψ0, the centre lies to starboard.
    centre_n = 5.0 - radius * math.sin(heading0)
    centre_e = -7.0 + radius * math.cos(heading0)
    distance = np.hypot(trajectory.north_m - centre_n, trajectory.east_m - centre_e)
    np.testing.assert_allclose(distance, radius, atol=0.005)
    period_s = 2.0 * math.pi / TURN_RPS
    assert trajectory.time_s[-1] > 3.0 * period_s
    later = trajectory.state_at(period_s)
    assert (later.north_m, later.east_m) == pytest.approx((5.0, -7.0), abs=0.01)
    assert later.heading_rad == pytest.approx(heading0, abs=1e-9)
    assert later.turn_rate_rps == pytest.approx(TURN_RPS)


def test_straight_flight_adds_the_current() -> None:
    params = GliderParams()
    current = constant_current(0.1, -0.2)  # the report's Vx, Vy (Sec 5)
    trajectory = GliderTrajectory.simulate(params, current, 1000.0, initial_heading_rad=math.pi / 2)
    state = trajectory.state_at(1000.0)
    assert state.north_m == pytest.approx(0.1 * 1000.0, abs=1e-9)
    assert state.east_m == pytest.approx((0.3 - 0.2) * 1000.0, abs=1e-9)
    assert (state.current_north_mps, state.current_east_mps) == (0.1, -0.2)


def test_dive_profile_reaches_target_depth_and_returns_to_surface() -> None:
    params = GliderParams()
    assert params.dive_s / 60.0 == pytest.approx(50.0, abs=0.1)  # Port Susan dives, Sec 6
    trajectory = GliderTrajectory.simulate(params, STILL, 2.0 * params.cycle_s)
    assert trajectory.depth_m.max() == pytest.approx(params.dive_depth_m)
    assert trajectory.depth_m.min() == 0.0
    bottom = trajectory.state_at(params.descent_s + 0.5 * params.apogee_s)
    assert bottom.depth_m == pytest.approx(100.0)
    descending = trajectory.state_at(0.5 * params.descent_s)
    assert descending.depth_m == pytest.approx(50.0)
    assert descending.pitch_rad == pytest.approx(-math.atan2(0.068, 0.3))
    climbing = trajectory.state_at(params.dive_s - 0.5 * params.climb_s)
    assert climbing.depth_m == pytest.approx(50.0) and climbing.pitch_rad > 0.0
    surfaced = trajectory.state_at(params.dive_s + 0.5 * params.surface_s)
    assert surfaced.depth_m == 0.0 and surfaced.speed_mps == 0.0
    second = trajectory.state_at(params.cycle_s + 100.0)
    assert second.depth_m == pytest.approx(6.8)
    phases = dive_phase(params, np.array([10.0, params.descent_s + 1.0, params.dive_s - 1.0]))
    assert list(phases) == [DivePhase.DESCENT, DivePhase.APOGEE, DivePhase.CLIMB]


def test_roll_follows_turn_direction_rule() -> None:
    params = GliderParams(turn_schedule=((0.0, 0.01),))
    trajectory = GliderTrajectory.simulate(params, STILL, params.dive_s)
    descending = trajectory.state_at(100.0)
    climbing = trajectory.state_at(params.dive_s - 100.0)
    # Turning right: roll to port descending, to starboard climbing (Seaglider behaviour).
    assert descending.roll_rad == pytest.approx(-0.01 / 0.04)
    assert climbing.roll_rad == pytest.approx(0.01 / 0.04)


def test_turn_schedule_and_noise_are_deterministic_for_a_seed() -> None:
    params = GliderParams(turn_schedule=((0.0, 0.0), (200.0, 0.01)), turn_noise_rps=0.002)
    first = GliderTrajectory.simulate(params, STILL, 900.0, seed=7)
    again = GliderTrajectory.simulate(params, STILL, 900.0, seed=7)
    other = GliderTrajectory.simulate(params, STILL, 900.0, seed=8)
    np.testing.assert_array_equal(first.north_m, again.north_m)
    assert not np.allclose(first.heading_rad, other.heading_rad)
    quiet = GliderTrajectory.simulate(
        GliderParams(turn_schedule=params.turn_schedule), STILL, 900.0
    )
    assert quiet.state_at(150.0).turn_rate_rps == 0.0
    assert quiet.state_at(250.0).turn_rate_rps == pytest.approx(0.01)


def test_tidal_current_is_an_m2_oscillation() -> None:
    tide = TidalCurrent(amplitude_mps=0.5, direction_rad=math.radians(30.0), mean_north_mps=0.05)
    north, east = tide(0.0, 50.0)
    assert north == pytest.approx(0.05 + 0.5 * math.cos(math.radians(30.0)))
    assert east == pytest.approx(0.5 * math.sin(math.radians(30.0)))
    ebb = tide(0.5 * M2_PERIOD_S, 50.0)
    assert ebb == pytest.approx((0.05 - 0.5 * math.cos(math.radians(30.0)), -0.25))
    assert math.isclose(M2_PERIOD_S, 12.42 * 3600.0)


@pytest.mark.parametrize(
    ("key", "value"),
    [("descent_rate_mps", 0.0), ("speed_mps", -0.1), ("turn_schedule", ((5.0, 0.0),))],
)
def test_invalid_params_raise_config_error(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as info:
        GliderParams(**{key: value})  # type: ignore[arg-type]
    assert info.value.key == key


def test_position_at_is_state_at_position_to_the_bit() -> None:
    params = GliderParams(turn_schedule=((0.0, TURN_RPS),))
    trajectory = GliderTrajectory.simulate(params, constant_current(0.1, -0.05), params.cycle_s)
    grid = trajectory.time_s
    times = [*grid[:3], grid[-1], *np.random.default_rng(4).uniform(grid[0], grid[-1], 500)]
    for t in map(float, times):
        state = trajectory.state_at(t)
        assert trajectory.position_at(t) == (state.north_m, state.east_m, state.depth_m)


def test_state_outside_trajectory_raises() -> None:
    trajectory = GliderTrajectory.simulate(GliderParams(), STILL, 60.0)
    with pytest.raises(ValueError, match="outside"):
        trajectory.state_at(61.0)
    with pytest.raises(ValueError, match="outside"):
        trajectory.position_at(-0.5)


@pytest.mark.parametrize("name", ["p5610004.eng", "p2360003.nc"])
def test_real_dive_trajectory_has_record_depth_and_heading(seaglider_dir: Path, name: str) -> None:
    path = seaglider_dir / name
    dive = read_nc(path) if path.suffix == ".nc" else load_dive(path)
    trajectory = trajectory_from_dive(dive, STILL)
    for k in range(0, dive.time_s.size, 7):
        state = trajectory.state_at(float(dive.time_s[k]))
        assert state.depth_m == pytest.approx(dive.depth_m[k], abs=1e-9)
        assert math.degrees(state.heading_rad) == pytest.approx(dive.heading_true_deg[k], abs=1e-6)
        assert math.degrees(state.pitch_rad) == pytest.approx(dive.pitch_deg[k], abs=1e-9)
    assert np.all(np.diff(trajectory.time_s) <= 1.0 + 1e-9)
    assert trajectory.speed_mps.min() >= 0.0
    assert trajectory.speed_mps.max() <= 0.6
    mean_speed = float(np.mean(trajectory.speed_mps))
    assert 0.1 < mean_speed < 0.45  # a Seaglider's horizontal speed through water


def test_real_dive_current_shifts_the_end_point(seaglider_dir: Path) -> None:
    dive = load_dive(seaglider_dir / "p5610002.eng")
    still = trajectory_from_dive(dive, STILL, start_ne_m=(10.0, 20.0))
    drifting = trajectory_from_dive(dive, constant_current(0.1, -0.05), start_ne_m=(10.0, 20.0))
    span_s = dive.time_s[-1] - dive.time_s[0]
    assert drifting.north_m[-1] - still.north_m[-1] == pytest.approx(0.1 * span_s)
    assert drifting.east_m[-1] - still.east_m[-1] == pytest.approx(-0.05 * span_s)
    assert (still.north_m[0], still.east_m[0]) == (10.0, 20.0)


def test_attitude_samples_with_seeded_compass_noise() -> None:
    params = GliderParams(turn_schedule=((0.0, TURN_RPS),))
    trajectory = GliderTrajectory.simulate(params, STILL, 1200.0, initial_heading_rad=6.2)
    clean = attitude_samples(trajectory, 2.0)
    noisy = attitude_samples(trajectory, 2.0, compass_noise_rad=0.05, seed=3)
    assert len(clean) == len(noisy) == 601
    assert noisy == attitude_samples(trajectory, 2.0, compass_noise_rad=0.05, seed=3)
    errors = np.array(
        [
            (n.heading_rad - c.heading_rad + math.pi) % (2 * math.pi) - math.pi
            for n, c in zip(noisy, clean, strict=True)
        ]
    )
    assert np.std(errors) == pytest.approx(0.05, rel=0.15)
    assert all(0.0 <= s.heading_rad < 2.0 * math.pi for s in noisy)
    state = trajectory.state_at(100.0)
    assert clean[50].time_s == 100.0
    assert clean[50].heading_rad == pytest.approx(state.heading_rad)
    assert clean[50].depth_m == pytest.approx(state.depth_m)
    assert clean[50].turn_rate_rps == pytest.approx(TURN_RPS)
