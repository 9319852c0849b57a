"""Acoustic channel: geometry, a moving glider, lockouts, surface losses, the window, seeds."""

import dataclasses
import math

import numpy as np
import pytest

from lbl_estimator.errors import ConfigError
from lbl_estimator.sound_speed import ConstantSoundSpeed
from sim.channel import AcousticChannel, ChannelConfig, LossReason

C = 1480.0
NODE = (0.0, 0.0, 1.0)  # transponder 1 m below the buoy
QUIET = ChannelConfig(timing_noise_s=0.0, multipath_probability=0.0, surface_loss_probability=0.0)


def static(north, east, depth):
    return lambda t: (north, east, depth)


@pytest.mark.parametrize(
    "position", [(800.0, 0.0, 60.0), (-1200.0, 900.0, 150.0), (300.0, 400.0, 25.0)]
)
def test_static_glider_rtt_is_equation_1(position):
    reply = AcousticChannel(QUIET, seed=1).interrogate(1, 100.0, NODE, static(*position))
    expected = 0.020 + 2.0 * math.dist(NODE, position) / C
    assert reply.delivered
    assert reply.rtt_s == pytest.approx(expected, abs=1e-9)
    assert reply.arrival_time_s == pytest.approx(100.0 + expected, abs=1e-9)


def test_noise_has_the_configured_sigma_and_no_bias():
    config = dataclasses.replace(QUIET, timing_noise_s=1.367e-3, glider_lockout_s=0.0)
    channel = AcousticChannel(config, seed=5)
    position = (1000.0, 500.0, 80.0)
    expected = 0.020 + 2.0 * math.dist(NODE, position) / C
    errors = np.array(
        [
            channel.interrogate(1, 12.0 * k, NODE, static(*position)).rtt_s - expected
            for k in range(4000)
        ]
    )
    assert abs(errors.mean()) < 4 * 1.367e-3 / math.sqrt(len(errors))
    assert errors.std() == pytest.approx(1.367e-3, rel=0.05)


def test_moving_glider_matches_the_closed_form():
    """Glider receding along x at v: t_a = x0 / (c - v), reply from x0 + v (t_a + TAT)."""
    x0, v, tat = 1000.0, 0.5, 0.020
    track = lambda t: (x0 + v * t, 0.0, 0.0)  # noqa: E731
    reply = AcousticChannel(QUIET, seed=0).interrogate(2, 0.0, (0.0, 0.0, 0.0), track)
    outbound = x0 / (C - v)
    expected = outbound + tat + (x0 + v * (outbound + tat)) / C
    assert reply.rtt_s == pytest.approx(expected, abs=1e-9)
    assert reply.rtt_s - (tat + 2 * x0 / C) == pytest.approx(
        2 * v * x0 / C**2 + v * tat / C, rel=1e-3
    )


def test_sound_speed_model_is_used_by_duck_typing():
    class Profile:
        def effective_speed_mps(self, depth_a_m, depth_b_m):
            return 1500.0 if {depth_a_m, depth_b_m} == {1.0, 100.0} else math.nan

    config = dataclasses.replace(QUIET, sound_speed=Profile())
    reply = AcousticChannel(config, seed=0).interrogate(1, 0.0, NODE, static(0.0, 0.0, 100.0))
    assert reply.rtt_s == pytest.approx(0.020 + 2 * 99.0 / 1500.0)


def test_the_estimators_sound_speed_objects_fit():
    config = dataclasses.replace(QUIET, sound_speed=ConstantSoundSpeed(1450.0))
    reply = AcousticChannel(config, seed=0).interrogate(1, 0.0, NODE, static(0.0, 0.0, 101.0))
    assert reply.rtt_s == pytest.approx(0.020 + 2 * 100.0 / 1450.0)


def test_glider_lockout_ignores_a_second_interrogation_within_3_5_s():
    channel = AcousticChannel(QUIET, seed=0)
    glider = static(1000.0, 0.0, 50.0)
    first = channel.interrogate(1, 0.0, NODE, glider)
    too_soon = channel.interrogate(2, 3.0, (500.0, 800.0, 1.0), glider)
    next_window = channel.interrogate(2, 4.0, (500.0, 800.0, 1.0), glider)
    assert first.delivered
    assert too_soon.lost_reason is LossReason.GLIDER_LOCKOUT
    assert next_window.delivered


def test_node_lockout_drops_replies_earlier_than_0_4_s():
    reply = AcousticChannel(QUIET, seed=0).interrogate(1, 0.0, NODE, static(200.0, 0.0, 30.0))
    assert reply.rtt_s < 0.4
    assert reply.lost_reason is LossReason.NODE_LOCKOUT


def test_reply_after_the_window_is_lost():
    reply = AcousticChannel(QUIET, seed=0).interrogate(1, 0.0, NODE, static(3100.0, 0.0, 50.0))
    assert reply.rtt_s > 4.0
    assert reply.lost_reason is LossReason.BEYOND_WINDOW


def test_multipath_is_late_and_never_delivered_after_the_window():
    config = dataclasses.replace(
        QUIET, multipath_probability=0.5, multipath_mean_delay_s=0.5, glider_lockout_s=0.0
    )
    channel = AcousticChannel(config, seed=9)
    direct = 0.020 + 2.0 * 2500.0 / C  # 3.40 s: a long reflected path can push it past 4 s
    replies = [
        channel.interrogate(1, 12.0 * k, (0.0, 0.0, 0.0), static(2500.0, 0.0, 30.0))
        for k in range(400)
    ]
    multipath = [r for r in replies if r.is_multipath]
    assert 150 < len(multipath) < 250
    assert all(r.rtt_s > direct for r in multipath)
    assert any(r.lost_reason is LossReason.BEYOND_WINDOW for r in multipath)
    assert all(r.rtt_s <= 4.0 for r in replies if r.delivered)


def test_replies_are_mostly_lost_above_20_m():
    config = dataclasses.replace(QUIET, surface_loss_probability=0.9, glider_lockout_s=0.0)
    channel = AcousticChannel(config, seed=3)
    shallow = [channel.interrogate(1, 12.0 * k, NODE, static(900.0, 0.0, 12.0)) for k in range(500)]
    channel = AcousticChannel(config, seed=4)
    deep = [channel.interrogate(1, 12.0 * k, NODE, static(900.0, 0.0, 40.0)) for k in range(500)]
    lost_shallow = sum(r.lost_reason is LossReason.NEAR_SURFACE for r in shallow)
    assert 0.85 * 500 < lost_shallow < 0.95 * 500
    assert all(r.delivered for r in deep)


def test_ping_times_going_back_are_refused():
    channel = AcousticChannel(QUIET, seed=0)
    channel.interrogate(1, 100.0, NODE, static(900.0, 0.0, 40.0))
    with pytest.raises(ConfigError, match="goes back"):
        channel.interrogate(1, 50.0, NODE, static(900.0, 0.0, 40.0))


def test_far_glider_with_replies_beyond_the_window_does_not_trip_the_time_check():
    channel = AcousticChannel(QUIET, seed=0)
    far = static(12000.0, 0.0, 60.0)  # one way alone is over 8 s
    replies = [channel.interrogate(1 + k % 3, 4.0 * k, NODE, far) for k in range(6)]
    assert {r.lost_reason for r in replies} <= {LossReason.BEYOND_WINDOW, LossReason.GLIDER_LOCKOUT}


def test_same_seed_same_replies_different_seed_different():
    config = ChannelConfig()  # defaults: noise, multipath, surface losses all on

    def run(seed):
        channel = AcousticChannel(config, seed=seed)
        track = lambda t: (800.0 + 0.3 * t, 200.0, 10.0 + 0.1 * t)  # noqa: E731
        return [channel.interrogate(1 + k % 3, 4.0 * k, NODE, track) for k in range(60)]

    assert run(42) == run(42)
    assert run(42) != run(43)


@pytest.mark.parametrize(
    "changes",
    [
        {"tat_s": -0.01},
        {"multipath_probability": 1.5},
        {"window_s": 0.1},
        {"sound_speed": 0.0},
        {"sound_speed": "fast"},
    ],
    ids=["tat", "probability", "window", "speed", "speed-type"],
)
def test_invalid_config_is_rejected(changes):
    with pytest.raises(ConfigError):
        ChannelConfig(**changes)
