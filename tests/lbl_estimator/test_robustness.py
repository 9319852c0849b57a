"""Estimator robustness: bad numbers, duplicates, disorder, jumps, spikes, divergence, recovery."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lbl_estimator import supervisor
from lbl_estimator.config import EstimatorConfig, config_from_mapping, load_config
from lbl_estimator.ekf import FilterState
from lbl_estimator.errors import ConfigError
from lbl_estimator.pipeline import estimate
from lbl_estimator.preprocess import RangePreprocessor
from lbl_estimator.supervisor import DivergenceCause, FilterHealth, TrackSupervisor
from lbl_estimator.types import Ping, RangeMeasurement, Rejection
from sim.section5 import Section5Run, filter_config, simulate, truth_state


@pytest.fixture(scope="module")
def run() -> Section5Run:
    return simulate(seed=11)


def _events(run: Section5Run):
    items = [(r.time_s, 1, r) for r in run.ranges] + [(a.time_s, 0, a) for a in run.attitude]
    return sorted(items, key=lambda item: item[:2])


def _feed(track: TrackSupervisor, item) -> Rejection | None:
    if isinstance(item, RangeMeasurement):
        return track.add_range(item)
    return track.add_heading(item.time_s, item.heading_rad)


def _tracked(
    run: Section5Run, until_s: float, config: EstimatorConfig | None = None, turn_rate_rps=None
):
    """A filter fed with the run up to ``until_s`` and the remaining events."""
    track = TrackSupervisor(config or filter_config())
    events = _events(run)
    rest = [item for time_s, _, item in events if time_s > until_s]
    for time_s, _, item in events:
        if time_s > until_s:
            break
        if isinstance(item, RangeMeasurement):
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad, turn_rate_rps)
    assert track.health is FilterHealth.OK
    return track, rest


def _position_error_m(run: Section5Run, track: TrackSupervisor) -> float:
    truth = truth_state(run.config, track.state.time_s)
    return float(np.hypot(*(track.state.x[:2] - truth[:2])))


# --- preprocessor -----------------------------------------------------------------------------


def _ping(time_s: float, rtt_s: float | None, node: int = 1, north_m: float = 1000.0) -> Ping:
    return Ping(time_s, node, north_m, 0.0, 20.0, rtt_s)


@pytest.mark.parametrize(
    ("rtt_s", "reason"),
    [
        (math.nan, Rejection.NON_FINITE),
        (math.inf, Rejection.NON_FINITE),
        (-math.inf, Rejection.NON_FINITE),
        (-1.37, Rejection.LOCKOUT),
        (0.0, Rejection.LOCKOUT),
        (1.0e9, Rejection.BEYOND_WINDOW),
    ],
)
def test_bad_round_trip_times_are_rejected_with_their_reason(rtt_s, reason) -> None:
    preprocessor = RangePreprocessor(load_config())
    assert preprocessor.process(_ping(0.0, rtt_s), 20.0) is reason
    assert preprocessor.rejections.counts()[reason] == 1


def test_non_finite_ping_time_or_position_is_rejected() -> None:
    preprocessor = RangePreprocessor(load_config())
    assert preprocessor.process(_ping(math.nan, 1.37), 20.0) is Rejection.NON_FINITE
    assert preprocessor.process(_ping(0.0, 1.37, north_m=math.inf), 20.0) is Rejection.NON_FINITE
    assert isinstance(preprocessor.process(_ping(0.0, 1.37), 20.0), RangeMeasurement)


def test_duplicated_ping_is_counted_once_as_duplicate() -> None:
    preprocessor = RangePreprocessor(load_config())
    assert isinstance(preprocessor.process(_ping(0.0, 1.37), 20.0), RangeMeasurement)
    assert preprocessor.process(_ping(0.0, 1.37), 20.0) is Rejection.DUPLICATE
    assert isinstance(preprocessor.process(_ping(0.0, 1.37, node=2), 20.0), RangeMeasurement)
    assert preprocessor.accepted == 2
    assert preprocessor.rejections.counts()[Rejection.DUPLICATE] == 1


def test_out_of_order_ping_is_rejected_not_raised() -> None:
    preprocessor = RangePreprocessor(load_config())
    preprocessor.process(_ping(12.0, 1.37), 20.0)
    assert preprocessor.process(_ping(0.0, 1.37), 20.0) is Rejection.OUT_OF_ORDER
    assert isinstance(preprocessor.process(_ping(24.0, 1.371), 20.0), RangeMeasurement)


def test_a_future_stamped_ping_does_not_block_its_node_for_good() -> None:
    preprocessor = RangePreprocessor(load_config())  # difference_reanchor_after = 3
    preprocessor.process(_ping(1.0e6, 1.37), 20.0)  # a wrong time stamp
    outcomes = [preprocessor.process(_ping(12.0 * k, 1.37), 20.0) for k in range(1, 5)]
    assert outcomes[:3] == [Rejection.OUT_OF_ORDER] * 3
    assert isinstance(outcomes[3], RangeMeasurement)


def test_beacon_jump_glitch_costs_two_pings_a_real_move_one() -> None:
    preprocessor = RangePreprocessor(load_config())  # 20 m + 1 m/s × 12 s = 32 m allowed
    positions = [1000.0, 1010.0, 1500.0, 1010.0, 1020.0, 2000.0, 2005.0]
    outcomes = [
        preprocessor.process(_ping(12.0 * k, 1.37, north_m=north), 20.0)
        for k, north in enumerate(positions)
    ]
    jumps = [k for k, outcome in enumerate(outcomes) if outcome is Rejection.BEACON_JUMP]
    assert jumps == [2, 3, 5]
    assert preprocessor.rejections.counts()[Rejection.BEACON_JUMP] == 3


def test_beacon_drift_bound_grows_with_the_time_between_pings() -> None:
    preprocessor = RangePreprocessor(load_config())
    preprocessor.process(_ping(0.0, 1.37), 20.0)
    # 200 m in 300 s: within 20 m + 1 m/s × 300 s
    moved = preprocessor.process(_ping(300.0, 1.37, north_m=1200.0), 20.0)
    assert isinstance(moved, RangeMeasurement)


# --- filter: single bad inputs ----------------------------------------------------------------


def test_duplicated_range_and_heading_are_not_used_twice(run: Section5Run) -> None:
    track, rest = _tracked(run, 600.0)
    range_item = next(item for item in rest if isinstance(item, RangeMeasurement))
    heading_item = next(item for item in rest if not isinstance(item, RangeMeasurement))
    for item in sorted((range_item, heading_item), key=lambda i: i.time_s):
        assert _feed(track, item) is None
    epochs = len(track.history().time_s)
    state = track.state
    assert track.add_range(range_item) is Rejection.DUPLICATE
    assert track.add_heading(heading_item.time_s, heading_item.heading_rad) is Rejection.DUPLICATE
    assert track.state is state
    assert len(track.history().time_s) == epochs
    assert track.rejections[Rejection.DUPLICATE] == 2


def test_negative_range_and_absurd_turn_rate_are_out_of_range(run: Section5Run) -> None:
    track, rest = _tracked(run, 600.0)
    state = track.state
    m = next(item for item in rest if isinstance(item, RangeMeasurement))
    assert track.add_range(dataclasses.replace(m, range_m=-5.0)) is Rejection.OUT_OF_RANGE
    assert track.add_heading(m.time_s, 0.0, turn_rate_rps=50.0) is Rejection.OUT_OF_RANGE
    assert track.set_turn_rate(-1.0) is Rejection.OUT_OF_RANGE
    assert track.state is state
    assert track.rejections[Rejection.OUT_OF_RANGE] == 3


@pytest.mark.parametrize(
    ("gate_headings", "spike_deg", "error_deg", "expected"),
    [
        (False, 45.0, 90.0, Rejection.HEADING_SPIKE),
        (False, 45.0, 20.0, None),  # below the spike bound, no gate: used
        (True, 45.0, 20.0, Rejection.INNOVATION_GATE),
        (True, 45.0, 90.0, Rejection.HEADING_SPIKE),
        (False, None, 90.0, None),  # no spike check, no gate: used
    ],
)
def test_heading_spike_is_gated_or_bounded(
    run: Section5Run, gate_headings, spike_deg, error_deg, expected
) -> None:
    config = filter_config(
        {"gates": {"gate_headings": gate_headings, "heading_spike_deg": spike_deg}}
    )
    track, rest = _tracked(run, 600.0, config, run.config.turn_rate_rps)  # no lag to gate
    reading = next(item for item in rest if not isinstance(item, RangeMeasurement))
    heading_before = float(track.state.x[2])
    spike = reading.heading_rad + math.radians(error_deg)
    assert track.add_heading(reading.time_s, spike) is expected
    if expected is None:
        assert abs(float(track.state.x[2]) - heading_before) > 0.01
    else:
        assert float(track.state.x[2]) == heading_before


def test_non_finite_step_is_rejected_and_the_state_kept(run: Section5Run) -> None:
    track, rest = _tracked(
        run, 600.0, filter_config({"gates": {"innovation_gate_probability": 1.0}})
    )
    state = track.state
    m = next(item for item in rest if isinstance(item, RangeMeasurement))
    absurd = dataclasses.replace(m, range_m=1e300)  # NIS overflows; no gate to stop it
    assert track.add_range(absurd) is Rejection.NUMERICAL_FAILURE
    far_future = dataclasses.replace(m, time_s=1e300, range_m=1e300)
    assert track.add_range(far_future) is Rejection.NUMERICAL_FAILURE
    on_beacon = dataclasses.replace(
        m, beacon_north_m=float(state.x[0]), beacon_east_m=float(state.x[1]), time_s=state.time_s
    )
    assert track.add_range(on_beacon) is Rejection.NUMERICAL_FAILURE
    assert track.state is state
    assert track.rejections[Rejection.NUMERICAL_FAILURE] == 3
    assert track.add_range(m) is None


# --- filter: divergence and recovery ----------------------------------------------------------


def test_run_of_gated_ranges_diverges_then_the_filter_recovers(run: Section5Run) -> None:
    track, rest = _tracked(run, 400.0)
    statuses = []
    ranges_seen = 0
    for item in rest:
        if isinstance(item, RangeMeasurement) and ranges_seen < 12:
            ranges_seen += 1
            _feed(track, dataclasses.replace(item, range_m=item.range_m + 300.0))  # wrong array
        else:
            _feed(track, item)
        statuses.append(track.status)
    healths = [s.health for s in statuses]
    assert FilterHealth.DEGRADED in healths[: healths.index(FilterHealth.DIVERGED)]
    assert FilterHealth.REINITIALISED in healths
    final = track.status
    assert final.health is FilterHealth.OK
    assert (final.divergences, final.reinitialisations) == (1, 1)
    assert final.last_divergence is DivergenceCause.REJECTION_RUN
    assert (track.history().kind == "init").sum() == 2
    assert _position_error_m(run, track) < 10.0


def _stuck_filter(run: Section5Run, health: dict) -> TrackSupervisor:
    """An overconfident filter 150 m off at 300 s that takes every range (no innovation gate),
    fed the rest of the run."""
    config = filter_config({"gates": {"innovation_gate_probability": 1.0}, "health": health})
    track, rest = _tracked(run, 300.0, config)
    state = track.state
    stuck = state.x.copy()
    stuck[:2] += 150.0
    track = TrackSupervisor(config, FilterState(state.time_s, stuck, state.P / 100.0))
    for item in rest:
        _feed(track, item)
    return track


def test_a_filter_stuck_off_the_static_fixes_restarts_from_them(run: Section5Run) -> None:
    """It would crawl back for minutes; the static fixes of three cycles in a row disagree
    with it and restart it."""
    track = _stuck_filter(run, {"max_fix_disagreements": 3})
    status = track.status
    assert status.last_divergence is DivergenceCause.FIX_DISAGREEMENT
    assert status.divergences == 1
    assert _position_error_m(run, track) < 5.0


def test_the_fix_check_interval_spaces_the_checks(run: Section5Run) -> None:
    """One check per hour: never three disagreeing cycles in a row within the 15 minutes."""
    track = _stuck_filter(run, {"max_fix_disagreements": 3, "fix_check_interval_s": 3600.0})
    assert track.status.last_divergence is not DivergenceCause.FIX_DISAGREEMENT


def test_a_cycle_with_an_outlier_gives_no_verdict_on_the_filter(run: Section5Run) -> None:
    track, rest = _tracked(run, 300.0)
    shifted = 0
    for item in rest:
        if isinstance(item, RangeMeasurement) and item.beacon_id == 1 and shifted < 5:
            shifted += 1  # five multipath replies of one node: the fixes' residuals betray them
            _feed(track, dataclasses.replace(item, range_m=item.range_m + 80.0))
        else:
            _feed(track, item)
    assert track.status.divergences == 0
    assert _position_error_m(run, track) < 5.0


def test_position_variance_beyond_its_bound_diverges(run: Section5Run) -> None:
    track, rest = _tracked(
        run, 300.0, filter_config({"health": {"max_position_variance_m2": 50.0}})
    )
    for item in rest:  # compass only: the position variance grows with the current's
        if not isinstance(item, RangeMeasurement):
            track.add_heading(item.time_s, item.heading_rad)
    status = track.status
    assert status.health is FilterHealth.DIVERGED
    assert status.last_divergence is DivergenceCause.POSITION_VARIANCE
    assert track.state is None


def test_nis_far_above_its_expectation_diverges_without_a_gate(run: Section5Run) -> None:
    config = filter_config({"gates": {"innovation_gate_probability": 1.0}})
    track, rest = _tracked(run, 300.0, config)
    noise = np.random.default_rng(3).normal(0.0, 30.0, len(rest))  # 10× the assumed std
    for item, extra in zip(rest, noise, strict=True):
        if isinstance(item, RangeMeasurement):
            _feed(track, dataclasses.replace(item, range_m=abs(item.range_m + extra)))
        else:
            _feed(track, item)
        if track.status.divergences:
            break
    assert track.status.last_divergence is DivergenceCause.NIS


def test_future_time_stamp_diverges_and_recovers_instead_of_blocking(run: Section5Run) -> None:
    track, rest = _tracked(run, 300.0)
    wrong_clock_s = rest[0].time_s + 2000.0
    assert track.add_heading(wrong_clock_s, float(track.state.x[2])) is None  # the state jumps
    for item in rest:
        _feed(track, item)
    status = track.status
    assert status.divergences == 1
    assert status.last_divergence is DivergenceCause.REJECTION_RUN
    assert status.health is FilterHealth.OK
    assert track.rejections[Rejection.OUT_OF_ORDER] >= 12
    assert _position_error_m(run, track) < 10.0


# --- configuration and pipeline ---------------------------------------------------------------


def test_turn_rate_bound_and_nis_window_come_from_the_configuration(run: Section5Run) -> None:
    config = filter_config({"gates": {"max_turn_rate_dps": 5.0}, "health": {"nis_window": 10}})
    track, _ = _tracked(run, 300.0, config)
    assert track.set_turn_rate(math.radians(6.0)) is Rejection.OUT_OF_RANGE
    assert track.set_turn_rate(math.radians(4.0)) is None
    assert track.status.nis_mean is not None  # ten accepted ranges fill the window
    assert TrackSupervisor(filter_config()).set_turn_rate(math.radians(6.0)) is None  # 11.5 °/s


@pytest.mark.parametrize(
    ("user", "key"),
    [
        ({"gates": {"heading_spike_deg": 200.0}}, "gates.heading_spike_deg"),
        ({"gates": {"beacon_max_drift_mps": -1.0}}, "gates.beacon_max_drift_mps"),
        ({"health": {"nis_window": 0}}, "health.nis_window"),
        ({"health": {"max_consecutive_rejections": 2.5}}, "health.max_consecutive_rejections"),
        ({"health": {"nis_mean_limit": 0.0}}, "health.nis_mean_limit"),
    ],
)
def test_bad_robustness_settings_name_their_key(user, key) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_mapping(user)
    assert err.value.key == key


def test_supervision_settings_are_validated() -> None:
    for changes in (
        {"gates": {"heading_spike_deg": 0.0}},
        {"gates": {"max_turn_rate_dps": math.inf}},
        {"health": {"nis_window": 0}},
        {"health": {"max_consecutive_rejections": True}},
    ):
        with pytest.raises(ConfigError):
            filter_config(changes)


@pytest.mark.slow
def test_pipeline_survives_faulty_logs_and_counts_every_fault() -> None:
    run = simulate(seed=12)
    pings = list(run.pings)
    pings[40] = dataclasses.replace(pings[40], rtt_s=math.nan)
    pings[50] = dataclasses.replace(pings[50], rtt_s=-0.5)
    pings[60] = dataclasses.replace(pings[60], beacon_north_m=pings[60].beacon_north_m + 400.0)
    pings.insert(71, pings[70])  # duplicated message
    pings[80], pings[83] = pings[83], pings[80]  # node of pings[80] now out of order
    result = estimate(pings, run.attitude, load_config())
    rejected = result.summary["ranges_rejected"]
    assert rejected["non_finite"] == 1
    assert rejected["lockout"] == 1
    assert rejected["beacon_jump"] == 2  # the glitch and the ping back
    assert rejected["duplicate"] == 1
    assert rejected["out_of_order"] == 1
    assert result.summary["filter_health"] == {
        "final": "ok",
        "divergences": 0,
        "reinitialisations": 0,
    }
    assert np.isfinite(result.filter.x).all()


# --- property: nothing crashes the filter, nothing non-finite comes out ----------------------

_BEACONS = ((1000.0, 0.0), (-500.0, 866.0), (-500.0, -866.0))
_ODD_NUMBERS = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e300, -1e300, 1e-300])
_TIMES = st.one_of(st.floats(min_value=-10.0, max_value=5000.0), _ODD_NUMBERS)
_RANGES = st.one_of(st.floats(min_value=0.0, max_value=3000.0), _ODD_NUMBERS)
_HEADINGS = st.one_of(st.floats(min_value=-10.0, max_value=10.0), _ODD_NUMBERS)
_TURN_RATES = st.one_of(st.none(), st.floats(min_value=-0.3, max_value=0.3), _ODD_NUMBERS)

_RANGE_EVENT = st.tuples(
    st.just("range"),
    _TIMES,
    st.integers(min_value=0, max_value=2),
    _RANGES,
    st.one_of(st.floats(min_value=0.1, max_value=100.0), _ODD_NUMBERS),
)
_HEADING_EVENT = st.tuples(st.just("heading"), _TIMES, _HEADINGS, _TURN_RATES)
_TURN_EVENT = st.tuples(st.just("turn"), _TURN_RATES.filter(lambda u: u is not None))


def _apply(track: TrackSupervisor, event) -> Rejection | None:
    if event[0] == "range":
        _, time_s, beacon, range_m, variance = event
        north, east = _BEACONS[beacon]
        measurement = RangeMeasurement(time_s, beacon, north, east, range_m, variance, range_m)
        return track.add_range(measurement)
    if event[0] == "heading":
        return track.add_heading(*event[1:])
    return track.set_turn_rate(event[1])


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(
    events=st.lists(st.one_of(_RANGE_EVENT, _HEADING_EVENT, _TURN_EVENT), max_size=60),
    started=st.booleans(),
)
def test_random_input_never_raises_and_the_state_stays_finite(events, started):
    initial = (
        FilterState(0.0, np.array([0.0, 0.0, 0.5, 0.2, 0.0, 0.0]), np.eye(6)) if started else None
    )
    track = TrackSupervisor(load_config(), initial)  # with every check lbl estimate runs
    for event in events:
        outcome = _apply(track, event)
        assert outcome is None or isinstance(outcome, Rejection)
        state = track.state
        if state is not None:
            assert math.isfinite(state.time_s)
            assert np.isfinite(state.x).all() and np.isfinite(state.P).all()
        status = track.status
        assert status.nis_mean is None or math.isfinite(status.nis_mean)
    history = track.history()
    assert np.isfinite(history.x_post).all() and np.isfinite(history.P_post).all()


def test_ground_velocity_variance_is_half_the_trace_of_its_covariance():
    """The fix check's velocity allowance: half the trace of J P Jᵀ, J the Jacobian of
    Va (cos ψ, sin ψ) + (Vx, Vy) by the state."""
    rng = np.random.default_rng(5)
    for psi in (0.3, 2.5, -1.2):
        root = rng.normal(size=(6, 6))
        x = np.array([10.0, -4.0, psi, 0.35, 0.1, -0.2])
        state = FilterState(0.0, x, root @ root.T)
        jacobian = np.zeros((2, 6))
        jacobian[:, 2] = (-x[3] * math.sin(psi), x[3] * math.cos(psi))
        jacobian[:, 3] = (math.cos(psi), math.sin(psi))
        jacobian[0, 4] = jacobian[1, 5] = 1.0
        expected = np.trace(jacobian @ state.P @ jacobian.T) / 2.0
        assert supervisor._ground_velocity_variance(state) == pytest.approx(expected, rel=1e-12)
