"""The steady-flight model: its solutions satisfy the force balance, the two ways in agree, it
says when the glider is not flying, and it reproduces the basestation's sg236 dive 3."""

import math
from pathlib import Path

import numpy as np
import pytest

from bench.flight_model_check import compare
from lbl_estimator.flight_model import (
    GRAVITY_M_S2,
    MAX_ATTACK_DEG,
    SteadyFlight,
    lagged_flight,
    steady_flight_from_buoyancy,
    steady_flight_from_vertical_speed,
)
from sim.seaglider_writer import SG561_FLIGHT_MODEL as SG561


def _grid() -> tuple[np.ndarray, np.ndarray]:
    """Net buoyancy (kg) and pitch (rad) over descents and climbs, every combination."""
    buoyancy = np.array([-0.4, -0.25, -0.1, -0.03, 0.03, 0.1, 0.25, 0.4])
    pitch_deg = np.array([15.0, 20.0, 30.0, 45.0, 60.0])
    b, p = np.meshgrid(buoyancy, pitch_deg)
    return b.ravel(), np.radians(np.copysign(p.ravel(), b.ravel()))


def test_solutions_satisfy_lift_and_drag_balance() -> None:
    buoyancy, pitch = _grid()
    flight = steady_flight_from_buoyancy(buoyancy, pitch, SG561)
    assert flight.flying.all()
    p, theta = SG561, flight.glide_angle_rad
    alpha_deg = np.degrees(flight.attack_angle_rad)
    q = 0.5 * p.rho_kg_m3 * flight.speed_mps**2
    area = p.length_m**2
    lift = p.hd_a * alpha_deg * q * area
    drag = (p.hd_b * q**p.hd_s + p.hd_c * alpha_deg**2) * q * area
    force = buoyancy * GRAVITY_M_S2
    np.testing.assert_allclose(lift, -force * np.cos(theta), rtol=1e-7)
    np.testing.assert_allclose(drag, force * np.sin(theta), rtol=1e-7)
    np.testing.assert_allclose(flight.attack_angle_rad, pitch - theta, atol=1e-12)
    # Descending the path is steeper than the nose (α > 0); climbing too (α < 0).
    assert np.all(np.sign(theta) == np.sign(buoyancy))
    assert np.all(np.abs(theta) > np.abs(pitch))
    assert np.all(np.sign(flight.attack_angle_rad) == -np.sign(buoyancy))
    # Speeds of a Seaglider, from 9 cm/s (30 g, pitch 15°) to 98 cm/s (400 g, 60°), at attack
    # angles of a few degrees.
    assert 0.05 < flight.speed_mps.min() < flight.speed_mps.max() < 1.0
    assert np.abs(alpha_deg).max() < 6.0


def test_vertical_speed_model_inverts_the_buoyancy_model() -> None:
    buoyancy, pitch = _grid()
    from_buoyancy = steady_flight_from_buoyancy(buoyancy, pitch, SG561)
    from_w = steady_flight_from_vertical_speed(from_buoyancy.vertical_speed_mps, pitch, SG561)
    np.testing.assert_allclose(from_w.speed_mps, from_buoyancy.speed_mps, rtol=1e-8)
    np.testing.assert_allclose(from_w.glide_angle_rad, from_buoyancy.glide_angle_rad, atol=1e-10)
    np.testing.assert_allclose(
        from_w.horizontal_speed_mps**2 + from_w.vertical_speed_mps**2, from_w.speed_mps**2
    )


def test_more_buoyancy_flies_faster_as_eriksen_scaling() -> None:
    # At a fixed attack angle q ∝ |B|^(1/(1+s)): U ∝ |B|^(2/3) for s = −1/4; the glide angle
    # changes a little with q, so the exponent is close to, not exactly, 2/3.
    pitch = np.radians(np.full(2, -20.0))
    flight = steady_flight_from_buoyancy(np.array([-0.1, -0.2]), pitch, SG561)
    exponent = math.log(flight.speed_mps[1] / flight.speed_mps[0]) / math.log(2.0)
    assert exponent == pytest.approx(2.0 / 3.0, abs=0.02)


@pytest.mark.parametrize(
    ("value", "pitch_deg"),
    [
        (-0.2, 20.0),  # nose up but heavy
        (0.2, -20.0),  # nose down but light
        (0.0, -20.0),
        (np.nan, -20.0),
        (-0.2, np.nan),
    ],
)
def test_no_steady_flight_is_nan(value: float, pitch_deg: float) -> None:
    flight = steady_flight_from_buoyancy(np.array([value]), np.radians([pitch_deg]), SG561)
    assert not flight.flying[0]
    assert math.isnan(flight.speed_mps[0]) and math.isnan(flight.glide_angle_rad[0])


def test_attack_angle_cap_applies_to_the_vertical_speed_model() -> None:
    # sg236 dive 3 at 2101 s: sinking 0.05 cm/s at pitch -1.2°: only an attack angle of ~40°
    # would balance it; at -4° and 8 cm/s a normal glide is found.
    flight = steady_flight_from_vertical_speed(
        np.array([-0.0005, -0.08]), np.radians([-1.2, -20.0]), SG561
    )
    assert not flight.flying[0] and flight.flying[1]
    assert abs(math.degrees(flight.attack_angle_rad[1])) < MAX_ATTACK_DEG


def test_lag_keeps_a_steady_glide_and_smooths_a_step() -> None:
    time_s = np.arange(0.0, 400.0, 5.0)
    speed = np.where(time_s < 200.0, 0.3, 0.2)
    angle = np.radians(np.where(time_s < 200.0, -20.0, -25.0))
    gap = (time_s > 350.0) & (time_s < 370.0)
    flight = SteadyFlight(
        np.where(gap, np.nan, speed), np.where(gap, np.nan, angle), np.zeros(time_s.size)
    )
    lagged = lagged_flight(time_s, flight, 20.0)
    steady = np.abs(time_s - 200.0) > 25.0
    np.testing.assert_allclose(lagged.speed_mps[steady & ~gap], speed[steady & ~gap], rtol=1e-12)
    assert np.all(np.isnan(lagged.speed_mps[gap]))
    step = lagged.speed_mps[(time_s > 180.0) & (time_s < 220.0)]
    assert np.all(np.diff(step) <= 0.0) and step.min() > 0.2 and step.max() < 0.3


def test_against_the_basestation_sg236_dive3(seaglider_dir: Path) -> None:
    result = compare(seaglider_dir / "p2360003.nc")
    # The target: within 1 cm/s and 0.5° RMS of speed / glide_angle, steady or lagged.
    for figures in (result.hdm_steady, result.hdm_lagged):
        assert figures.samples > 770
        assert figures.speed_cm_s < 1.0 and figures.angle_deg < 0.5
    # The residual is the basestation's lag at flare and apogee: away from its stalls, exact.
    assert result.hdm_lagged_away_from_stalls.speed_cm_s < 0.1
    assert result.hdm_lagged_away_from_stalls.angle_deg < 0.05
    assert result.hdm_lagged.angle_deg < 0.15
    # The glide-slope model fed the basestation's own vertical speed gives its own answer.
    assert result.gsm_given_its_w.speed_cm_s < 0.01 and result.gsm_given_its_w.angle_deg < 0.01
    assert result.gsm_own_w.speed_cm_s < 1.0
