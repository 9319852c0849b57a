"""Ping preprocessing, attitude interpolation and the offline pipeline on the Section 5 run."""

import dataclasses
import math

import numpy as np
import pytest

from lbl_estimator import pipeline
from lbl_estimator.config import config_from_mapping, load_config, with_overrides
from lbl_estimator.errors import EstimationError
from lbl_estimator.pipeline import TRACK_COLUMNS, EstimateResult, estimate, position_error_m
from lbl_estimator.preprocess import AttitudeTrack, RangePreprocessor
from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.types import AttitudeSample, Ping, RangeMeasurement, Rejection, StateIndex
from sim.section5 import Section5Run, simulate


@pytest.fixture(scope="module")
def run() -> Section5Run:
    return simulate(seed=11)


def full_truth(run: Section5Run) -> Truth:
    states = run.truth
    return Truth(
        run.truth_time_s,
        states[:, StateIndex.NORTH],
        states[:, StateIndex.EAST],
        states[:, StateIndex.SPEED],
        states[:, StateIndex.CURRENT_NORTH],
        states[:, StateIndex.CURRENT_EAST],
    )


@pytest.fixture(scope="module")
def result(run: Section5Run) -> EstimateResult:
    return estimate(run.pings, run.attitude, load_config(), full_truth(run))


def test_attitude_track_unwraps_heading_and_refuses_gaps() -> None:
    samples = [
        AttitudeSample(0.0, 10.0, math.radians(350.0)),
        AttitudeSample(10.0, 20.0, math.radians(10.0)),
        AttitudeSample(100.0, 30.0, math.radians(20.0)),
    ]
    track = AttitudeTrack(samples, max_gap_s=30.0)
    assert track.depth_at(5.0) == pytest.approx(15.0)
    assert track.heading_at(5.0) == pytest.approx(0.0, abs=1e-12)
    assert track.depth_at(50.0) is None  # inside a 90 s gap
    assert track.depth_at(-20.0) == 10.0  # held within max_gap_s of the ends
    assert track.depth_at(131.0) is None
    assert track.heading_at(math.nan) is None


def test_attitude_track_lookups_equal_numpy_interp() -> None:
    """The scalar lookups give numpy.interp's values exactly, and None at a gap on either side
    of the query (also at a sample time just after a gap)."""
    rng = np.random.default_rng(3)
    times = np.concatenate([np.cumsum(rng.uniform(0.5, 8.0, 300)), [3000.0, 3004.0]])
    samples = [
        AttitudeSample(t, rng.uniform(0.0, 200.0), rng.uniform(-3.0, 3.0), rng.uniform(-0.5, 0.5))
        for t in times
    ]
    track = AttitudeTrack(samples, max_gap_s=30.0)
    queries = [*rng.uniform(times[0] - 40.0, times[-1] + 40.0, 2000), *times, times[-1] + 30.0]
    for t in queries:
        k = int(np.searchsorted(times, t))
        inside = 0 < k < len(times)
        covered = times[k] - times[k - 1] <= 30.0 if inside else min(abs(t - times[[0, -1]])) <= 30
        expected = float(np.interp(t, track.time_s, track.depth_m)) if covered else None
        assert track.depth_at(t) == expected
        orientation = track.orientation_at(t)
        if covered:
            assert orientation == tuple(
                float(np.interp(t, track.time_s, values))
                for values in (track.heading_rad, track.pitch_rad, track.roll_rad)
            )
        else:
            assert orientation is None
    assert track.depth_at(3000.0) is None  # a sample time, 30+ s after the one before


def ping(time_s: float, beacon_id: int, rtt_s: float | None) -> Ping:
    return Ping(time_s, beacon_id, 1000.0, 0.0, 20.0, rtt_s)


def test_preprocessor_applies_the_gates_in_order_and_counts() -> None:
    preprocessor = RangePreprocessor(load_config())
    outcomes = [
        preprocessor.process(ping(0.0, 1, None), 20.0),
        preprocessor.process(ping(4.0, 1, 0.1), 20.0),  # shorter than the 0.4 s lockout
        preprocessor.process(ping(8.0, 1, 4.5), 20.0),  # beyond the 4 s window
        preprocessor.process(ping(12.0, 1, 1.37), 20.0),
        preprocessor.process(ping(24.0, 1, 1.50), 20.0),  # 96 m in 12 s: multipath spike
        preprocessor.process(ping(36.0, 1, 1.371), None),
    ]
    assert outcomes[:3] == [Rejection.NO_RESPONSE, Rejection.LOCKOUT, Rejection.BEYOND_WINDOW]
    accepted = outcomes[3]
    assert isinstance(accepted, RangeMeasurement)
    assert accepted.range_m == pytest.approx(1480.0 * (1.37 - 0.02) / 2.0)
    assert accepted.variance_m2 == 10.0  # the configured range variance
    assert accepted.time_s == pytest.approx(12.0 + (1.37 - 0.02) / 2.0)
    assert outcomes[4:] == [Rejection.DIFFERENCE_FILTER, Rejection.NO_DEPTH]
    counts = preprocessor.rejections.counts()
    assert preprocessor.accepted == 1
    assert preprocessor.rejections.total() == 5
    assert counts[Rejection.LOCKOUT] == counts[Rejection.NO_DEPTH] == 1


def test_rtt_variance_gives_each_range_its_own_variance() -> None:
    config = config_from_mapping(
        {"noise": {"rtt_variance_s2": 1.868e-6, "range_variance_m2": None}}
    )
    measurement = RangePreprocessor(config).process(ping(0.0, 1, 1.37), 20.0)
    assert isinstance(measurement, RangeMeasurement)
    assert measurement.variance_m2 == pytest.approx((1480.0 / 2) ** 2 * 1.868e-6)


def test_tat_and_sound_speed_overrides_change_the_ranges() -> None:
    def range_m(config) -> float:
        measurement = RangePreprocessor(config).process(ping(0.0, 1, 1.37), 20.0)
        assert isinstance(measurement, RangeMeasurement)
        return measurement.range_m

    base = load_config()
    assert range_m(with_overrides(base, tat_s=0.03)) == pytest.approx(
        range_m(base) - 1480.0 * 0.01 / 2.0
    )
    assert range_m(with_overrides(base, sound_speed_mps=1500.0)) == pytest.approx(
        range_m(base) * 1500.0 / 1480.0
    )


def test_counts_add_up_and_the_smoother_beats_the_filter_beats_the_fixes(
    run: Section5Run, result: EstimateResult
) -> None:
    summary = result.summary
    assert summary["pings_total"] == 300
    assert summary["ranges_used"] + summary["ranges_rejected_total"] == 300
    assert sum(summary["ranges_rejected"].values()) == summary["ranges_rejected_total"]
    assert summary["ranges_used"] >= 295
    assert summary["fixes"] == len(result.fixes) == 100  # one per 12 s cycle
    truth = summary["truth"]
    assert truth["rmse_smoother_m"] < truth["rmse_filter_m"] < truth["rmse_fixes_m"] < 6.0
    assert truth["rmse_smoother_m"] < 2.0
    assert abs(truth["final_speed_mps"]["smoother_error"]) < 0.03
    assert abs(truth["final_current_east_mps"]["smoother_error"]) < 0.03
    assert summary["runtime_s"] > 0.0


def test_rows_are_one_per_epoch_with_wrapped_heading(result: EstimateResult) -> None:
    rows = result.smoothed_rows
    assert len(rows) == len(result.filter_rows) == result.summary["epochs"]
    assert rows[0]._fields == TRACK_COLUMNS
    times = np.array([r.time_s for r in rows])
    assert np.all(np.diff(times) >= 0.0)
    headings = np.array([r.heading_deg for r in rows])
    assert np.all((headings >= 0.0) & (headings < 360.0))
    assert all(r.var_north_m2 > 0.0 and r.var_east_m2 > 0.0 for r in rows)


def test_dead_reckoning_drifts_without_current(result: EstimateResult) -> None:
    dr = result.dead_reckoning
    assert dr.shape[1] == 3
    assert dr[0, 1:] == pytest.approx(result.filter.x[0, :2])
    truth = result.truth
    assert truth is not None
    _, error = position_error_m(truth, dr[:, 0], dr[:, 1], dr[:, 2])
    assert error[-1] > 100.0  # 0.22 m/s of current ignored for 20 min


@pytest.mark.slow
def test_outliers_and_silences_are_rejected_and_counted(run: Section5Run) -> None:
    rng = np.random.default_rng(5)
    pings = list(run.pings)
    silent = rng.choice(np.arange(30, 300), size=20, replace=False)
    for k in silent[:12]:
        pings[k] = dataclasses.replace(pings[k], rtt_s=None)
    for k in silent[12:]:
        assert pings[k].rtt_s is not None
        pings[k] = dataclasses.replace(pings[k], rtt_s=pings[k].rtt_s + 0.2)  # 148 m multipath
    clean = estimate(run.pings, run.attitude, load_config(), full_truth(run))
    dirty = estimate(pings, run.attitude, load_config(), full_truth(run))
    summary = dirty.summary
    assert summary["no_response"] == 12
    rejected = summary["ranges_rejected"]
    assert rejected["difference_filter"] + rejected["innovation_gate"] >= 8
    assert summary["ranges_used"] + summary["ranges_rejected_total"] == 300
    assert (
        dirty.summary["truth"]["rmse_smoother_m"]
        < 1.5 * clean.summary["truth"]["rmse_smoother_m"] + 0.5
    )


@pytest.mark.slow
def test_turn_rate_input_helps_the_report_model(run: Section5Run) -> None:
    rate = run.config.turn_rate_rps
    with_rate = [dataclasses.replace(a, turn_rate_rps=rate) for a in run.attitude]
    config = load_config()
    blind = estimate(run.pings, run.attitude, config, full_truth(run)).summary["truth"]
    informed = estimate(run.pings, with_rate, config, full_truth(run)).summary["truth"]
    assert informed["rmse_filter_m"] < blind["rmse_filter_m"]


@pytest.mark.slow
def test_turn_rate_state_model_runs(run: Section5Run) -> None:
    config = config_from_mapping({"motion_model": "turn_rate_state"})
    result = estimate(run.pings, run.attitude, config, full_truth(run))
    assert result.filter.x.shape[1] == 7
    assert result.summary["truth"]["rmse_smoother_m"] < 3.0


def test_two_beacons_cannot_start_the_filter(run: Section5Run) -> None:
    pings = [p for p in run.pings if p.beacon_id != 3]
    with pytest.raises(EstimationError, match="no static fix"):
        estimate(pings, run.attitude, load_config())


def test_nearest_epoch_is_argmin_of_the_distance():
    """The nearest epoch by bisection is the one argmin(|t_k − t|) picks, the first of equally
    near ones, also among repeated epoch times and at either end."""
    rng = np.random.default_rng(3)
    times = np.sort(np.repeat(rng.integers(0, 40, 60).astype(float), rng.integers(1, 4, 60)))
    queries = np.concatenate([rng.uniform(-5.0, 45.0, 400), times, (times[:-1] + times[1:]) / 2])
    for query in queries:
        expected = int(np.argmin(np.abs(times - query)))
        assert pipeline._nearest_epoch(times, float(query)) == expected, query


def test_a_failed_batch_solve_keeps_the_rts_track_and_says_why() -> None:
    """smoother.method batch: when the batch cannot be solved (here: no range at all), the
    RTS track stays the smoothed track and summary.json's smoother says why."""
    config = config_from_mapping({"smoother": {"method": "batch"}})
    times = np.array([0.0, 10.0])
    rts = pipeline.Track(times, np.zeros((2, 6)), np.tile(np.eye(6), (2, 1, 1)), np.ones(2, bool))
    attitude = [AttitudeSample(t, 100.0, 0.0) for t in times]
    track, report = pipeline._batch_smoothed([], attitude, config, rts)
    assert track is rts
    assert report == {"method": "rts", "batch_failed": "the record holds no ranges"}
    assert not pipeline.smoothed_by_batch({"smoother": report})
    assert pipeline.smoothed_by_batch({"smoother": {"method": "batch"}})
