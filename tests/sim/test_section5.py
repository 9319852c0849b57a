"""The Section 5 scenario matches the report's setting and is reproducible."""

import math

import numpy as np

from lbl_estimator.types import StateIndex
from sim.section5 import Section5Config, simulate, truth_state, write_csv


def test_truth_follows_the_unicycle_model() -> None:
    config = Section5Config()
    t = np.linspace(0.0, 600.0, 60001)
    states = truth_state(config, t)
    dt = t[1] - t[0]
    velocity = np.gradient(states[:, :2], dt, axis=0)[1:-1]
    heading = config.initial_heading_rad + config.turn_rate_rps * t[1:-1]
    expected_north = config.speed_mps * np.cos(heading) + config.current_north_mps
    expected_east = config.speed_mps * np.sin(heading) + config.current_east_mps
    np.testing.assert_allclose(velocity[:, 0], expected_north, atol=1e-6)
    np.testing.assert_allclose(velocity[:, 1], expected_east, atol=1e-6)


def test_run_has_the_reports_measurement_plan() -> None:
    run = simulate(seed=3)
    assert len(run.pings) == 300  # 20 min, one range every 4 s
    assert [p.beacon_id for p in run.pings[:6]] == [1, 2, 3, 1, 2, 3]
    assert len(run.attitude) == 300
    errors = np.array([r.range_m for r in run.ranges]) - np.hypot(
        run.truth[:, 0] - [r.beacon_north_m for r in run.ranges],
        run.truth[:, 1] - [r.beacon_east_m for r in run.ranges],
    )
    assert abs(np.var(errors) - 10.0) < 3.0  # report: V_R = 10 m²
    assert abs(np.mean(errors)) < 0.6


def test_rtt_and_range_agree() -> None:
    run = simulate(seed=1)
    config = run.config
    for ping, measurement in zip(run.pings, run.ranges, strict=True):
        assert ping.rtt_s is not None
        slant = (ping.rtt_s - config.tat_s) * config.sound_speed_mps / 2.0
        assert math.isclose(slant, measurement.range_m, abs_tol=1e-9)
        assert measurement.time_s > ping.time_s


def test_same_seed_same_run_and_csv(tmp_path) -> None:
    first, second = simulate(seed=7), simulate(seed=7)
    assert first.pings == second.pings
    assert first.pings != simulate(seed=8).pings
    paths = write_csv(first, tmp_path)
    lines = paths["ranges"].read_text().splitlines()
    assert lines[0] == "time_s,beacon_id,beacon_north_m,beacon_east_m,beacon_depth_m,rtt_s"
    assert len(lines) == 301
    assert np.all(np.abs(first.truth[:, StateIndex.SPEED] - 0.3) < 1e-12)
