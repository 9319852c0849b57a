"""From a round-trip time to a slant range and an in-plane range with its variance.

Report eq. (1): t_RTT = t_TAT + 2 R3D / c + ε, so R3D = c (t_RTT − t_TAT) / 2.
Report Sec. 3.1: with the depth difference δz known, the in-plane range is
R = sqrt(R3D² − δz²). Appendix A: σ²_R3D = (c/2)² σ²_RTT.

In-plane variance. Appendix A writes R = R3D cos γ with sin γ = δz / R3D and concludes
σ²_R = cos²γ σ²_R3D, which vanishes under the node. That treats γ as known; but γ is computed
from the same noisy R3D. Propagating the error through R = sqrt(R3D² − δz²) gives
dR/dR3D = R3D / R = 1 / cos γ, hence σ²_R = σ²_R3D / cos²γ, which *grows* under the node where
the range carries little horizontal information. Both agree when cos γ ≈ 1 (the report's
case: σ²_R ≈ σ²_R3D = 1.023 m²). The first-order form is the default; the report's form is
kept as ``InPlaneVariance.REPORT_APPENDIX_A`` so results can be compared with scripts that
follow the report.

The slant-range model (:func:`round_trip_range`) keeps the 3-D round trip instead: an
interrogator at p_tx when it transmits, a replier at q, the interrogator at p_rx when the reply
arrives, t_RTT = t_TAT + (|p_tx − q| + |q − p_rx|) / c_eff; the measured range is half the path,
c_eff (t_RTT − t_TAT) / 2, with c_eff the mean of the two legs' harmonic-mean speeds.

Units: s, m, m/s, s², m². Depth positive down.
"""

from __future__ import annotations

import enum
import math

from lbl_estimator.constants import TAT_S
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.sound_speed import SoundSpeedModel
from lbl_estimator.types import Ping, RangeMeasurement, Rejection, RoundTrip

__all__ = [
    "InPlaneVariance",
    "in_plane_range",
    "lever_arm_ned",
    "ping_to_range",
    "round_trip_range",
    "rtt_from_slant_range_s",
    "slant_range_m",
    "slant_variance_m2",
]


class InPlaneVariance(enum.Enum):
    """How the slant-range variance is carried to the in-plane range."""

    FIRST_ORDER = "first_order"  # σ²_R = σ²_R3D / cos²γ (linearised R = sqrt(R3D² − δz²))
    REPORT_APPENDIX_A = "report_appendix_a"  # σ²_R = cos²γ σ²_R3D (report, Appendix A)


def slant_range_m(rtt_s: float, sound_speed_mps: float, tat_s: float = TAT_S) -> float:
    """Slant range R3D = c (t_RTT − t_TAT) / 2, m (report eq. 1 without the error term)."""
    return sound_speed_mps * (rtt_s - tat_s) / 2.0


def rtt_from_slant_range_s(
    slant_range_m: float, sound_speed_mps: float, tat_s: float = TAT_S
) -> float:
    """Round-trip time t_RTT = t_TAT + 2 R3D / c, s (report eq. 1); inverse of slant_range_m."""
    return tat_s + 2.0 * slant_range_m / sound_speed_mps


def slant_variance_m2(rtt_variance_s2: float, sound_speed_mps: float) -> float:
    """Slant-range variance σ²_R3D = (c/2)² σ²_RTT, m² (report Appendix A)."""
    return (sound_speed_mps / 2.0) ** 2 * rtt_variance_s2


def in_plane_range(
    slant_range_m: float,
    glider_depth_m: float,
    beacon_depth_m: float,
    slant_variance_m2: float,
    variance_model: InPlaneVariance = InPlaneVariance.FIRST_ORDER,
) -> tuple[float, float]:
    """Project a slant range onto the horizontal plane (report Sec. 3.1, Appendix A).

    R = sqrt(R3D² − δz²) with δz = glider depth − beacon depth; the variance follows
    ``variance_model`` (see the module docstring; sin γ = δz / R3D).

    Returns:
        (in-plane range m, its variance m²).

    Raises:
        EstimationError: R3D ≤ |δz| (no horizontal solution: glider under the node, or a bad
            reply); ping_to_range turns this case into Rejection.SLANT_SHORTER_THAN_DEPTH.
    """
    depth_difference = glider_depth_m - beacon_depth_m
    if not slant_range_m > abs(depth_difference):
        raise EstimationError(
            f"slant range {slant_range_m} m is not longer than the depth difference "
            f"{abs(depth_difference)} m"
        )
    range_m = math.sqrt((slant_range_m - depth_difference) * (slant_range_m + depth_difference))
    cos_gamma_sq = (range_m / slant_range_m) ** 2
    if variance_model is InPlaneVariance.FIRST_ORDER:
        return range_m, slant_variance_m2 / cos_gamma_sq
    return range_m, slant_variance_m2 * cos_gamma_sq


def _measured(
    ping: Ping,
    time_s: float,
    range_m: float,
    variance_m2: float,
    slant_m: float,
    *,
    round_trip: RoundTrip | None = None,
) -> RangeMeasurement:
    """The range of ``ping``'s beacon at ``time_s`` (m, m², s)."""
    return RangeMeasurement(
        time_s=time_s,
        beacon_id=ping.beacon_id,
        beacon_north_m=ping.beacon_north_m,
        beacon_east_m=ping.beacon_east_m,
        range_m=range_m,
        variance_m2=variance_m2,
        slant_range_m=slant_m,
        round_trip=round_trip,
    )


def ping_to_range(
    ping: Ping,
    glider_depth_m: float | None,
    sound_speed: SoundSpeedModel,
    rtt_variance_s2: float,
    tat_s: float = TAT_S,
    *,
    variance_model: InPlaneVariance = InPlaneVariance.FIRST_ORDER,
) -> RangeMeasurement | Rejection:
    """Turn one ping into an in-plane range measurement, or say why it cannot be used.

    The sound speed is the effective (harmonic-mean) speed between the beacon depth and the
    glider depth. The measurement time is the instant the glider heard the interrogation:
    ping time + (t_RTT − t_TAT) / 2.

    Args:
        ping: The interrogation and its reply.
        glider_depth_m: Glider depth at the ping, m, or None if unknown.
        sound_speed: ConstantSoundSpeed or SoundSpeedProfile.
        rtt_variance_s2: Variance of the round-trip time, s² (report Appendix A: 1.868e-6 s²).
        tat_s: Turn-around time, s.
        variance_model: How σ²_R3D maps to σ²_R (see in_plane_range).

    Returns:
        A RangeMeasurement, or the Rejection (in this order of checks): NO_RESPONSE (rtt is
        None), NON_FINITE (a non-finite number in the ping or the depth), NO_DEPTH (depth is
        None), SLANT_SHORTER_THAN_DEPTH (R3D ≤ |δz|). Never a NaN.

    Raises:
        ConfigError: negative or non-finite rtt_variance_s2 or tat_s.
    """
    if not (math.isfinite(rtt_variance_s2) and rtt_variance_s2 >= 0.0):
        raise ConfigError("rtt_variance_s2", f"must be finite and >= 0, got {rtt_variance_s2}")
    if not math.isfinite(tat_s):
        raise ConfigError("tat_s", f"must be finite, got {tat_s}")
    if ping.rtt_s is None:
        return Rejection.NO_RESPONSE
    numbers = (
        ping.rtt_s,
        ping.time_s,
        ping.beacon_north_m,
        ping.beacon_east_m,
        ping.beacon_depth_m,
        0.0 if glider_depth_m is None else glider_depth_m,
    )
    if not all(math.isfinite(value) for value in numbers):
        return Rejection.NON_FINITE
    if glider_depth_m is None:
        return Rejection.NO_DEPTH
    speed = sound_speed.effective_speed_mps(ping.beacon_depth_m, glider_depth_m)
    slant = slant_range_m(ping.rtt_s, speed, tat_s)
    if not slant > abs(glider_depth_m - ping.beacon_depth_m):
        return Rejection.SLANT_SHORTER_THAN_DEPTH
    range_m, variance = in_plane_range(
        slant,
        glider_depth_m,
        ping.beacon_depth_m,
        slant_variance_m2(rtt_variance_s2, speed),
        variance_model,
    )
    if not (math.isfinite(range_m) and math.isfinite(variance)):
        return Rejection.NON_FINITE
    return _measured(ping, ping.time_s + (ping.rtt_s - tat_s) / 2.0, range_m, variance, slant)


def lever_arm_ned(
    offset_frd_m: tuple[float, ...], heading_rad: float, pitch_rad: float, roll_rad: float
) -> tuple[float, float, float]:
    """A body-frame offset (forward, rightward, downward; m) in north, east, down, m:
    R = Rz(heading) · Ry(pitch) · Rx(roll), heading from north clockwise, pitch bow up, roll
    starboard down."""
    forward, rightward, downward = offset_frd_m
    cy, sy = math.cos(heading_rad), math.sin(heading_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    north = cy * cp * forward + (cy * sp * sr - sy * cr) * rightward
    north += (cy * sp * cr + sy * sr) * downward
    east = sy * cp * forward + (sy * sp * sr + cy * cr) * rightward
    east += (sy * sp * cr - cy * sr) * downward
    down = -sp * forward + cp * sr * rightward + cp * cr * downward
    return north, east, down


def round_trip_range(
    ping: Ping,
    *,
    epoch_s: float,
    delays_s: tuple[float, float],
    offsets_ned_m: tuple[tuple[float, float, float], tuple[float, float, float]],
    vehicle_depths_m: tuple[float, float] | None,
    speed_depths_m: tuple[float, float],
    sound_speed: SoundSpeedModel,
    rtt_variance_s2: float,
    tat_s: float,
    variance_m2: float | None = None,
) -> RangeMeasurement | Rejection:
    """One ping as a slant-range measurement with its 3-D round trip (module docstring).

    Args:
        ping: The interrogation and its reply (rtt_s not None).
        epoch_s: The range's epoch, s (see VehicleRole).
        delays_s: The vehicle's instant on leg 1 and leg 2 minus the epoch, s.
        offsets_ned_m: The vehicle's transducer minus its reference point on each leg, m.
        vehicle_depths_m: The reference point's depth on each leg, m, or None (depth state).
        speed_depths_m: The vehicle transducer's depth on each leg for the sound speed, m.
        sound_speed: ConstantSoundSpeed or SoundSpeedProfile.
        rtt_variance_s2: Round-trip-time variance, s².
        tat_s: Turn-around time, s.
        variance_m2: The range variance, m², instead of (c/2)² σ²_RTT.

    Returns:
        The RangeMeasurement (range_m the mean slant range), or NON_FINITE, or OUT_OF_RANGE
        (an RTT shorter than the turn-around time).
    """
    assert ping.rtt_s is not None
    beacon_out = (ping.beacon_north_m, ping.beacon_east_m, ping.beacon_depth_m)
    beacon_back = (
        ping.beacon_north_m if ping.beacon_north_rx_m is None else ping.beacon_north_rx_m,
        ping.beacon_east_m if ping.beacon_east_rx_m is None else ping.beacon_east_rx_m,
        ping.beacon_depth_m,
    )
    speed = 0.5 * sum(
        sound_speed.effective_speed_mps(ping.beacon_depth_m, depth) for depth in speed_depths_m
    )
    slant = slant_range_m(ping.rtt_s, speed, tat_s)
    variance = slant_variance_m2(rtt_variance_s2, speed) if variance_m2 is None else variance_m2
    numbers = (epoch_s, slant, variance, *beacon_back, *delays_s, *offsets_ned_m[0])
    numbers += (*offsets_ned_m[1], *(vehicle_depths_m or ()))
    if not all(math.isfinite(value) for value in numbers):
        return Rejection.NON_FINITE
    if slant < 0.0:
        return Rejection.OUT_OF_RANGE
    round_trip = RoundTrip(
        beacon_ned_m=(beacon_out, beacon_back),
        vehicle_offset_ned_m=offsets_ned_m,
        vehicle_delay_s=delays_s,
        vehicle_depth_m=vehicle_depths_m,
    )
    return _measured(ping, epoch_s, slant, variance, slant, round_trip=round_trip)
