"""Outliers: lockout/window screen, RTT difference filter (Fig. 2), rejection counter."""

import math

import numpy as np
import pytest

from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.outliers import (
    DifferenceFilter,
    DifferenceFilterState,
    RejectionCounter,
    apply_difference_filter,
    difference_filter_step,
    lockout_reject,
)
from lbl_estimator.types import Ping, Rejection

C = 1480.0


def ping(time_s, rtt_s, beacon_id=1):
    return Ping(time_s, beacon_id, 0.0, 0.0, 0.0, rtt_s)


@pytest.mark.parametrize(
    ("rtt", "reason"),
    [
        (0.399, Rejection.LOCKOUT),
        (0.400, None),
        (2.0, None),
        (4.0, None),
        (4.001, Rejection.BEYOND_WINDOW),
        (math.nan, Rejection.NON_FINITE),
    ],
)
def test_lockout_reject(rtt, reason):
    assert lockout_reject(rtt) is reason


def test_lockout_reject_custom_limits():
    assert lockout_reject(0.5, lockout_s=0.6) is Rejection.LOCKOUT
    assert lockout_reject(3.6, window_s=3.5) is Rejection.BEYOND_WINDOW


def rtt_series(seed=3, n=60):
    """A node 1 km away, glider closing at 0.3 m/s, pings every 12 s, σ_R3D = 1 m."""
    rng = np.random.default_rng(seed)
    times = 12.0 * np.arange(n)
    slant = 1000.0 - 0.3 * times + rng.normal(0.0, 1.0, n)
    return times, 0.020 + 2.0 * slant / C


def test_isolated_spike_rejected_and_next_good_reply_accepted():
    times, rtts = rtt_series()
    rtts[20] += 0.3  # multipath: +222 m
    pings = [ping(t, r) for t, r in zip(times, rtts, strict=True)]
    accepted, rejected = apply_difference_filter(pings, DifferenceFilter(sound_speed_mps=C))
    assert rejected == [(pings[20], Rejection.DIFFERENCE_FILTER)]
    assert pings[21] in accepted and len(accepted) == len(pings) - 1


def test_allowed_change_grows_with_time_since_last_accepted():
    config = DifferenceFilter(max_speed_mps=1.0, sound_speed_mps=C, slack_m=5.0)
    jump_rtt = 1.0 + 2.0 * 30.0 / C  # +30 m
    state, _ = difference_filter_step(DifferenceFilterState(config), ping(0.0, 1.0))
    _, soon = difference_filter_step(state, ping(12.0, jump_rtt))
    _, later = difference_filter_step(state, ping(36.0, jump_rtt))
    assert soon is Rejection.DIFFERENCE_FILTER
    assert isinstance(later, Ping)


def test_real_jump_is_taken_back_after_reanchor_rule():
    # The first reply is an outlier: the good ones are rejected until reanchor_after of them
    # agree with each other, then the filter re-anchors on the true series.
    times, rtts = rtt_series(n=10)
    rtts[0] += 0.5
    pings = [ping(t, r) for t, r in zip(times, rtts, strict=True)]
    config = DifferenceFilter(sound_speed_mps=C, reanchor_after=3)
    accepted, rejected = apply_difference_filter(pings, config)
    assert [p for p, _ in rejected] == pings[1:4]
    assert accepted == [pings[0], *pings[4:]]


def test_scattered_spikes_do_not_reanchor():
    rng = np.random.default_rng(11)
    times, rtts = rtt_series(n=30)
    spikes = [5, 6, 7, 8, 9]
    rtts[spikes] += rng.uniform(0.2, 1.5, len(spikes))  # a cluster of mutually inconsistent spikes
    pings = [ping(t, r) for t, r in zip(times, rtts, strict=True)]
    accepted, rejected = apply_difference_filter(pings, DifferenceFilter(sound_speed_mps=C))
    assert [pings.index(p) for p, _ in rejected] == spikes
    assert len(accepted) == 25


def test_nodes_are_filtered_independently_and_state_is_not_mutated():
    state0 = DifferenceFilterState(DifferenceFilter(sound_speed_mps=C))
    state1, first = difference_filter_step(state0, ping(0.0, 1.0, beacon_id=1))
    state2, other = difference_filter_step(state1, ping(4.0, 2.5, beacon_id=2))
    assert isinstance(first, Ping) and isinstance(other, Ping)
    assert dict(state0.tracks) == {} and set(state1.tracks) == {1} and set(state2.tracks) == {1, 2}
    with pytest.raises(TypeError):
        state2.tracks[3] = state2.tracks[1]  # type: ignore[index]


def test_no_response_and_non_finite_leave_state_unchanged():
    state = DifferenceFilterState()
    assert difference_filter_step(state, ping(0.0, None)) == (state, Rejection.NO_RESPONSE)
    assert difference_filter_step(state, ping(0.0, math.inf)) == (state, Rejection.NON_FINITE)


def test_out_of_order_pings_raise():
    state, _ = difference_filter_step(DifferenceFilterState(), ping(10.0, 1.0))
    with pytest.raises(EstimationError, match="older"):
        difference_filter_step(state, ping(5.0, 1.0))


def test_difference_filter_config_validation():
    with pytest.raises(ConfigError, match="max_speed_mps"):
        DifferenceFilter(max_speed_mps=-1.0)
    with pytest.raises(ConfigError, match="reanchor_after"):
        DifferenceFilter(reanchor_after=0)


def test_rejection_counter():
    counter = RejectionCounter().add(Rejection.LOCKOUT).add(Rejection.LOCKOUT)
    counter = counter.add_all([Rejection.NO_RESPONSE, Rejection.LOCKOUT])
    merged = counter.merged(RejectionCounter().add(Rejection.NO_DEPTH, 4))
    assert counter.counts()[Rejection.LOCKOUT] == 3
    assert list(counter.counts()) == list(Rejection)
    assert counter.counts()[Rejection.NO_DEPTH] == 0
    assert merged.counts()[Rejection.NO_DEPTH] == 4 and merged.total() == 8
    assert RejectionCounter().total() == 0
