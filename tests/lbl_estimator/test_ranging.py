"""Ranging: eq. (1) round trip, Appendix A variances, ping_to_range rejections."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lbl_estimator.constants import TAT_S
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.ranging import (
    InPlaneVariance,
    in_plane_range,
    ping_to_range,
    rtt_from_slant_range_s,
    slant_range_m,
    slant_variance_m2,
)
from lbl_estimator.sound_speed import ConstantSoundSpeed, SoundSpeedProfile
from lbl_estimator.types import Ping, RangeMeasurement, Rejection

C = ConstantSoundSpeed(1480.0)


def make_ping(rtt_s, time_s=100.0, depth_m=0.0):
    return Ping(
        time_s=time_s,
        beacon_id=2,
        beacon_north_m=10.0,
        beacon_east_m=-5.0,
        beacon_depth_m=depth_m,
        rtt_s=rtt_s,
    )


def test_default_turn_around_time_is_report_value():
    assert TAT_S == 0.020
    assert slant_range_m(0.020 + 2.0 / 1480.0, 1480.0) == pytest.approx(1.0)  # TAT by default


def test_slant_range_round_trip():
    rtt = rtt_from_slant_range_s(1234.5, 1480.0)
    assert rtt == pytest.approx(0.020 + 2 * 1234.5 / 1480.0)
    assert slant_range_m(rtt, 1480.0) == pytest.approx(1234.5, abs=1e-9)


def test_appendix_a_slant_variance():
    # σ²_RTT = 1.868 ms² at c = 1480 m/s gives σ²_R3D = 1.023 m² (report Appendix A).
    assert slant_variance_m2(1.868e-6, 1480.0) == pytest.approx(1.023, abs=5e-4)


def test_in_plane_range_and_variance_models():
    range_m, first_order = in_plane_range(500.0, 300.0, 0.0, 1.0)
    assert range_m == pytest.approx(400.0)
    cos_gamma = 400.0 / 500.0
    assert first_order == pytest.approx(1.0 / cos_gamma**2)
    _, report = in_plane_range(500.0, 300.0, 0.0, 1.0, InPlaneVariance.REPORT_APPENDIX_A)
    assert report == pytest.approx(cos_gamma**2)
    # Shallow geometry of the report: cos γ ≈ 1 so σ²_R ≈ σ²_R3D = 1.023 m² either way.
    for model in InPlaneVariance:
        assert in_plane_range(1000.0, 30.0, 20.0, 1.023, model)[1] == pytest.approx(1.023, rel=1e-3)


def test_first_order_variance_matches_monte_carlo():
    rng = np.random.default_rng(7)
    slant = 500.0 + rng.normal(0.0, 1.0, 200_000)
    empirical = np.var(np.sqrt(slant**2 - 300.0**2))
    _, first_order = in_plane_range(500.0, 300.0, 0.0, 1.0)
    _, report = in_plane_range(500.0, 300.0, 0.0, 1.0, InPlaneVariance.REPORT_APPENDIX_A)
    assert empirical == pytest.approx(first_order, rel=0.02)
    assert report < 0.5 * empirical


def test_in_plane_range_refuses_slant_shorter_than_depth_difference():
    with pytest.raises(EstimationError):
        in_plane_range(99.0, 100.0, 0.0, 1.0)


def test_ping_to_range_values():
    rtt = rtt_from_slant_range_s(500.0, 1480.0)
    result = ping_to_range(make_ping(rtt), 300.0, C, 1.868e-6)
    assert isinstance(result, RangeMeasurement)
    assert result.range_m == pytest.approx(400.0)
    assert result.slant_range_m == pytest.approx(500.0)
    assert result.variance_m2 == pytest.approx(1.023 * (500 / 400) ** 2, rel=1e-3)
    assert result.time_s == pytest.approx(100.0 + 500.0 / 1480.0)
    assert (result.beacon_id, result.beacon_north_m, result.beacon_east_m) == (2, 10.0, -5.0)


def test_ping_to_range_uses_effective_profile_speed():
    profile = SoundSpeedProfile(np.array([0.0, 200.0]), np.array([1440.0, 1500.0]))
    speed = profile.effective_speed_mps(20.0, 150.0)
    rtt = rtt_from_slant_range_s(800.0, speed)
    result = ping_to_range(make_ping(rtt, depth_m=20.0), 150.0, profile, 1e-6)
    assert isinstance(result, RangeMeasurement)
    assert result.slant_range_m == pytest.approx(800.0)
    assert result.range_m == pytest.approx(math.sqrt(800.0**2 - 130.0**2))


@pytest.mark.parametrize(
    ("ping", "depth", "reason"),
    [
        (make_ping(None), 50.0, Rejection.NO_RESPONSE),
        (make_ping(math.nan), 50.0, Rejection.NON_FINITE),
        (make_ping(0.5, time_s=math.inf), 50.0, Rejection.NON_FINITE),
        (make_ping(0.5), math.nan, Rejection.NON_FINITE),
        (make_ping(0.5), None, Rejection.NO_DEPTH),
        (
            make_ping(rtt_from_slant_range_s(99.0, 1480.0)),
            100.0,
            Rejection.SLANT_SHORTER_THAN_DEPTH,
        ),
        (make_ping(0.010), 0.0, Rejection.SLANT_SHORTER_THAN_DEPTH),
    ],
    ids=[
        "no-response",
        "nan-rtt",
        "inf-time",
        "nan-depth",
        "no-depth",
        "under-node",
        "rtt-below-tat",
    ],
)
def test_ping_to_range_rejections(ping, depth, reason):
    assert ping_to_range(ping, depth, C, 1e-6) is reason


def test_ping_to_range_refuses_bad_variance():
    with pytest.raises(ConfigError, match="rtt_variance_s2"):
        ping_to_range(make_ping(0.5), 10.0, C, -1.0)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    rtt=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 10.0)),
    glider_depth=st.one_of(st.none(), st.floats(-10.0, 3000.0)),
    beacon_depth=st.floats(0.0, 50.0),
)
def test_ping_to_range_never_gives_nan(rtt, glider_depth, beacon_depth):
    ping = make_ping(rtt, depth_m=beacon_depth)
    result = ping_to_range(ping, glider_depth, C, 1.868e-6)
    if isinstance(result, Rejection):
        answered = rtt is not None and glider_depth is not None and math.isfinite(rtt)
        if answered and slant_range_m(rtt, 1480.0) <= abs(glider_depth - beacon_depth):
            assert result is Rejection.SLANT_SHORTER_THAN_DEPTH
        return
    values = (result.time_s, result.range_m, result.variance_m2, result.slant_range_m)
    assert all(math.isfinite(v) for v in values)
    assert result.slant_range_m > abs(glider_depth - beacon_depth)
    assert result.range_m >= 0.0 and result.variance_m2 > 0.0
