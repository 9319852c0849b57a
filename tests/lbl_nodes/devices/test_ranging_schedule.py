"""The ranging schedule state machine, fed with synthetic GPS times and deck-box replies."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lbl_estimator.errors import ConfigError
from lbl_nodes.devices.ranging_schedule import (
    NO_GPS_POSITION,
    DeckBoxReply,
    GpsTime,
    NodePosition,
    PublishMeasurement,
    ScheduleConfig,
    ScheduleState,
    SendPing,
    Tick,
    TimeSource,
    initial_state,
    next_deadline_s,
    step,
    time_source,
    validate_schedule_config,
)

POSITION = NodePosition(47.6, -122.3, 10.0, -20.0)
#: GPS time of a cycle start (a multiple of 12 s), s.
T0 = 1_279_200_000.0
#: System clock offset from GPS time in these tests, s.
LOCAL_OFFSET = -1_279_000_000.0


def node(slot_index: int = 1, **kwargs: float) -> ScheduleConfig:
    return validate_schedule_config(
        ScheduleConfig(node_id=slot_index + 1, slot_index=slot_index, **kwargs)
    )


def gps(t: float, position: NodePosition | None = POSITION) -> GpsTime:
    return GpsTime(t + LOCAL_OFFSET, t, position)


def run(config: ScheduleConfig, events: list, state: ScheduleState | None = None):
    """Feed ``events`` in order; return the final state and all actions."""
    state = initial_state() if state is None else state
    actions = []
    for event in events:
        state, new = step(config, state, event)
        actions.extend(new)
    return state, actions


def outcomes(actions) -> list:
    return [a.outcome for a in actions if isinstance(a, PublishMeasurement)]


def pings(actions) -> list[SendPing]:
    return [a for a in actions if isinstance(a, SendPing)]


def test_pings_at_own_window_start_only() -> None:
    config = node(slot_index=1)
    _, actions = run(config, [gps(T0 + k) for k in range(36)])
    assert [p.ping_time_s for p in pings(actions)] == [T0 + 4, T0 + 16, T0 + 28]
    assert [p.sequence for p in pings(actions)] == [0, 1, 2]


def test_repeated_sentences_of_one_second_ping_once() -> None:
    config = node(slot_index=0)
    _, actions = run(config, [gps(T0 - 1), gps(T0), gps(T0), gps(T0)])
    assert len(pings(actions)) == 1


def test_reply_publishes_valid_measurement_with_fix() -> None:
    config = node(slot_index=0)
    events = [
        gps(T0 - 1),
        gps(T0),
        DeckBoxReply(T0 + LOCAL_OFFSET + 1.3, 1.2875, "12.00 0 0 1287.5"),
    ]
    _, actions = run(config, events)
    (outcome,) = outcomes(actions)
    assert outcome.valid
    assert outcome.rtt_s == 1.2875
    assert outcome.ping_time_s == T0
    assert outcome.position == POSITION
    assert outcome.rejection_reason == ""
    assert not outcome.gps_time_degraded
    assert outcome.timing_error_s == 0.0


def test_window_end_sentence_closes_as_no_response() -> None:
    config = node(slot_index=0)
    state, actions = run(config, [gps(T0 + k) for k in range(-1, 4)])
    assert outcomes(actions) == []
    state, actions = run(config, [gps(T0 + 4)], state)
    (outcome,) = outcomes(actions)
    assert not outcome.valid
    assert outcome.rejection_reason == "no_response"
    assert math.isnan(outcome.rtt_s)
    assert state.counts.response_rate == 0.0


def test_reply_after_window_end_is_stray() -> None:
    config = node(slot_index=0)
    events = [
        *(gps(T0 + k) for k in range(-1, 5)),
        DeckBoxReply(T0 + 4.2 + LOCAL_OFFSET, 4.2, "x"),
    ]
    state, actions = run(config, events)
    assert [o.rejection_reason for o in outcomes(actions)] == ["no_response"]
    assert state.counts.stray_replies == 1


@pytest.mark.parametrize(
    ("rtt_s", "reason"),
    [(4.5, "beyond_window"), (math.nan, "non_finite"), (-0.1, "non_finite")],
)
def test_bad_rtt_is_rejected_with_reason(rtt_s: float, reason: str) -> None:
    config = node(slot_index=0)
    _, actions = run(
        config, [gps(T0 - 1), gps(T0), DeckBoxReply(T0 + LOCAL_OFFSET + 1, rtt_s, "line")]
    )
    (outcome,) = outcomes(actions)
    assert (outcome.valid, outcome.rejection_reason) == (False, reason)


def test_no_position_yet_rejects_measurement() -> None:
    config = node(slot_index=0)
    _, actions = run(
        config, [gps(T0 - 1, None), gps(T0, None), DeckBoxReply(T0 + LOCAL_OFFSET + 1, 1.0, "l")]
    )
    (outcome,) = outcomes(actions)
    assert outcome.rejection_reason == NO_GPS_POSITION


def test_invalid_fix_keeps_last_position() -> None:
    config = node(slot_index=0)
    _, actions = run(
        config, [gps(T0 - 1), gps(T0, None), DeckBoxReply(T0 + LOCAL_OFFSET + 1, 1.0, "l")]
    )
    (outcome,) = outcomes(actions)
    assert outcome.valid
    assert outcome.position == POSITION


def test_late_first_sentence_does_not_ping_late() -> None:
    config = node(slot_index=0)
    # First sentence 1 s after the window start: no ping in this window.
    _, actions = run(config, [gps(T0 + 1), gps(T0 + 2)])
    assert pings(actions) == []


def test_a_single_sentence_does_not_confirm_the_time() -> None:
    config = node(slot_index=0)
    _, actions = run(config, [gps(T0)])
    assert pings(actions) == []  # the next window (T0 + 12) is pinged once a second confirms it


def test_a_backlog_of_sentences_never_pings() -> None:
    """Sentences read late in one burst (a port backlog after a restart) are stale."""
    config = node(slot_index=0)
    now = T0 + 5 + LOCAL_OFFSET  # read 5 s after the window start
    backlog = [GpsTime(now, T0 - 2 + k, POSITION) for k in range(3)]
    state, actions = run(config, backlog)
    assert pings(actions) == []
    # Fresh sentences from then on: the first one still disagrees with the stale reference,
    # the second confirms the time; the next window start is pinged on time.
    state, actions = run(config, [gps(T0 + k) for k in range(6, 13)], state)
    assert [p.ping_time_s for p in pings(actions)] == [T0 + 12]
    assert state.counts.gps_time_jumps == 0


def test_holdover_pings_on_clock_then_stops() -> None:
    config = node(slot_index=0, holdover_s=30.0)
    state, _ = run(config, [gps(T0 - 2), gps(T0 - 1)])  # last GPS sentence at T0 - 1
    local = T0 - 1 + LOCAL_OFFSET
    assert time_source(config, state, local + 1.0) is TimeSource.GPS
    assert time_source(config, state, local + 2.0) is TimeSource.HOLDOVER
    assert time_source(config, state, local + 31.0) is TimeSource.LOST
    actions: list = []
    # Drive the machine at its own deadlines only.
    now = local
    for _ in range(50):
        deadline = next_deadline_s(config, state, now)
        if math.isinf(deadline):
            break
        now = deadline
        state, new = step(config, state, Tick(now))
        actions.extend(new)
    sent = pings(actions)
    # GPS lost at T0 + 0.5: the T0 window start had no sentence, so it was never pinged;
    # holdover pings T0 + 12 and T0 + 24 by the clock, exactly on time; T0 + 36 is past it.
    assert [p.ping_time_s for p in sent] == [T0 + 12, T0 + 24]
    assert all(p.gps_time_degraded for p in sent)
    closed = outcomes(actions)
    assert [o.rejection_reason for o in closed] == ["no_response", "no_response"]
    assert all(o.gps_time_degraded for o in closed)
    assert math.isinf(next_deadline_s(config, state, now))  # nothing left to do on the clock
    assert abs(sent[0].ping_time_s - (T0 + 12)) < 1e-6


def test_gps_returns_after_loss_resumes_on_gps_time() -> None:
    config = node(slot_index=0, holdover_s=5.0)
    state, _ = run(config, [gps(T0)])
    state, actions = run(config, [Tick(T0 + LOCAL_OFFSET + 20.0)], state)  # lost by now
    assert time_source(config, state, T0 + LOCAL_OFFSET + 20.0) is TimeSource.LOST
    state, actions = run(config, [gps(T0 + 24)], state)
    assert [p.ping_time_s for p in pings(actions)] == [T0 + 24]
    assert not pings(actions)[0].gps_time_degraded


def test_reply_in_holdover_is_degraded() -> None:
    config = node(slot_index=0)
    state, _ = run(config, [gps(T0 - 1), gps(T0)])
    _, actions = run(config, [DeckBoxReply(T0 + LOCAL_OFFSET + 2.5, 2.5, "l")], state)
    (outcome,) = outcomes(actions)
    assert outcome.valid
    assert outcome.gps_time_degraded


def test_deadline_with_gps_is_loss_time() -> None:
    config = node(slot_index=0)
    state, _ = run(config, [gps(T0 + 1)])
    local = T0 + 1 + LOCAL_OFFSET
    assert next_deadline_s(config, state, local) == pytest.approx(local + 1.5)
    assert next_deadline_s(config, initial_state(), local) == math.inf


@settings(max_examples=60, deadline=None)
@given(
    start=st.integers(min_value=0, max_value=10_000),
    gaps=st.lists(st.sampled_from([1, 1, 1, 2, 3, 7]), min_size=5, max_size=60),
    slot=st.integers(min_value=0, max_value=2),
    reply_after=st.floats(min_value=0.01, max_value=3.9),
)
def test_never_pings_outside_window_and_one_outcome_per_ping(
    start: int, gaps: list[int], slot: int, reply_after: float
) -> None:
    """Property: pings only at own window starts, and each ping yields exactly one outcome."""
    config = node(slot_index=slot)
    state = initial_state()
    t = T0 + start
    all_actions = []
    for gap in gaps:
        t += gap
        state, actions = step(config, state, gps(t))
        all_actions.extend(actions)
        if pings(actions):
            reply = DeckBoxReply(t + LOCAL_OFFSET + reply_after, reply_after, "r")
            state, actions = step(config, state, reply)
            all_actions.extend(actions)
    for ping in pings(all_actions):
        assert (ping.ping_time_s - T0 - 4.0 * slot) % 12.0 == 0.0
    published = outcomes(all_actions)
    assert len(published) == len(pings(all_actions)) - (state.open_ping is not None)
    assert [o.sequence for o in published] == list(range(len(published)))


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"slot_index": 3}, "slot_index"),
        ({"slot_count": 0}, "slot_count"),
        ({"slot_length_s": 2.5}, "slot_length_s"),
        ({"ping_tolerance_s": 1.0}, "ping_tolerance_s"),
        ({"gps_timeout_s": 1.0}, "gps_timeout_s"),
        ({"holdover_s": 1.2}, "holdover_s"),
        ({"node_id": 300}, "node_id"),
    ],
)
def test_validation_names_bad_key(kwargs: dict, key: str) -> None:
    values = {"node_id": 1, "slot_index": 0} | kwargs
    with pytest.raises(ConfigError) as info:
        validate_schedule_config(ScheduleConfig(**values))
    assert info.value.key == key
