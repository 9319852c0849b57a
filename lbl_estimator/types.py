"""Domain records shared by the estimator, the offline tools and the ROS nodes.

Units: seconds, metres, radians; north/east/depth with depth positive down.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

__all__ = [
    "STATE_NAMES",
    "AttitudeSample",
    "MotionModel",
    "Ping",
    "PositionFix",
    "RangeMeasurement",
    "Rejection",
    "RoundTrip",
    "StateIndex",
    "VehicleRole",
]


class StateIndex(enum.IntEnum):
    """Index of each component of the filter state x = (N, E, ψ, Va, Vx, Vy)."""

    NORTH = 0
    EAST = 1
    HEADING = 2
    SPEED = 3
    CURRENT_NORTH = 4
    CURRENT_EAST = 5


STATE_NAMES = tuple(member.name.lower() for member in StateIndex)


class MotionModel(enum.StrEnum):
    """The filter's process model (its value is the configuration's ``motion_model``).

    REPORT: the report's six states (N, E, ψ, Va, Vx, Vy); the turn rate is an input u
        (0 when unknown, as in the report's Section 5).
    TURN_RATE_STATE: seven states, the turn rate ω appended as a random walk; a turn-rate
        input, when given, is ignored (ω is estimated).
    """

    REPORT = "report"
    TURN_RATE_STATE = "turn_rate_state"


class VehicleRole(enum.StrEnum):
    """Which end of each round trip the tracked vehicle is (the configuration's
    ``vehicle.role``); the range's epoch follows from it.

    REPLIES: the beacons interrogate and the vehicle replies (the glider day: buoys ping the
        glider's transponder). Epoch: the instant the vehicle heard the ping, ping time +
        (RTT − TAT) / 2.
    INTERROGATES: the vehicle interrogates and the beacons reply (a survey ship ranging seafloor
        transponders). Epoch: the mid-point of its transmit and receive, ping time + RTT / 2.
    """

    REPLIES = "replies"
    INTERROGATES = "interrogates"


class Rejection(enum.Enum):
    """Why a ping did not become a range update. Values are stable strings for logs and CSV."""

    NO_RESPONSE = "no_response"
    NON_FINITE = "non_finite"
    LOCKOUT = "lockout"
    BEYOND_WINDOW = "beyond_window"
    # the slant range is shorter than the vertical distance between vehicle and beacon (no
    # in-plane range exists: the in_plane range model only)
    SLANT_SHORTER_THAN_DEPTH = "slant_shorter_than_depth_difference"
    NO_DEPTH = "no_glider_depth"
    DIFFERENCE_FILTER = "difference_filter"
    INNOVATION_GATE = "innovation_gate"
    OUT_OF_ORDER = "out_of_order"
    DUPLICATE = "duplicate"  # the same message again (same node or beacon, time and value)
    BEACON_JUMP = "beacon_jump"  # node position moved farther than its drift bound allows
    HEADING_SPIKE = "heading_spike"  # compass innovation beyond the spike bound
    OUT_OF_RANGE = "out_of_range"  # a finite value outside its physical range
    NUMERICAL_FAILURE = "numerical_failure"  # the filter step gave a non-finite state
    DECK_BOX_LOST = "deck_box_lost"  # ping due while the node's deck box was disconnected


@dataclass(frozen=True, slots=True)
class Ping:
    """One interrogation by one surface node, as logged: the raw round-trip time or None.

    Attributes:
        time_s: GPS time of the interrogation, s.
        beacon_id: Node / transponder identifier.
        beacon_north_m, beacon_east_m: Transponder position in the local frame at ping time, m.
        beacon_depth_m: Transponder depth, m, positive down.
        rtt_s: Round-trip time reported by the deck box, s; None means no response.
        tat_s: This beacon's turn-around time, s, or None for the configured ``tat_s``.
        beacon_north_rx_m, beacon_east_rx_m: The beacon's transducer on the return leg of the
            round trip (where a drifting buoy was when the reply reached it), m, or None: where
            it was at ping time.
    """

    time_s: float
    beacon_id: int
    beacon_north_m: float
    beacon_east_m: float
    beacon_depth_m: float
    rtt_s: float | None
    tat_s: float | None = None
    beacon_north_rx_m: float | None = None
    beacon_east_rx_m: float | None = None


_Ned = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class RoundTrip:
    """The 3-D geometry of one round trip, for the slant-range model (README, Methods).

    Leg 1 runs from the interrogator to the replier, leg 2 back. On each leg the vehicle's
    transducer is its reference point (the tracked position at the range's epoch, moved by the
    filter's ground velocity over ``vehicle_delay_s`` of that leg) plus ``vehicle_offset_ned_m``
    (its lever arm rotated by the attitude of that instant); the beacon's transducer is
    ``beacon_ned_m`` of that leg. The measured range is half the path c (RTT − TAT).

    Attributes:
        beacon_ned_m: Beacon transducer (north, east, depth) on leg 1 and on leg 2, m.
        vehicle_offset_ned_m: Vehicle transducer minus its reference point on each leg, m.
        vehicle_delay_s: Instant of each leg at the vehicle minus the range's epoch, s.
        vehicle_depth_m: Depth of the reference point on each leg, m, or None when the filter
            estimates the depth (its depth state).
    """

    beacon_ned_m: tuple[_Ned, _Ned]
    vehicle_offset_ned_m: tuple[_Ned, _Ned]
    vehicle_delay_s: tuple[float, float]
    vehicle_depth_m: tuple[float, float] | None


@dataclass(frozen=True, slots=True)
class RangeMeasurement:
    """An accepted range, ready for a fix or a filter update.

    Without ``round_trip`` it is the report's in-plane range (Sec. 3.1); with it, the mean slant
    range of the round trip that ``round_trip`` describes in 3-D (the slant-range model).

    Attributes:
        time_s: Time the range refers to, s (its epoch: see VehicleRole).
        beacon_id: Node identifier.
        beacon_north_m, beacon_east_m: Transponder position, m.
        range_m: In-plane (horizontal) range, m; with ``round_trip`` the mean slant range
            c (RTT − TAT) / 2, m.
        variance_m2: Variance of ``range_m``, m².
        slant_range_m: Slant range c (RTT − TAT) / 2, m.
        round_trip: The 3-D geometry of the slant-range model, or None (in-plane).
    """

    time_s: float
    beacon_id: int
    beacon_north_m: float
    beacon_east_m: float
    range_m: float
    variance_m2: float
    slant_range_m: float
    round_trip: RoundTrip | None = None

    def with_variance(self, variance_m2: float) -> RangeMeasurement:
        """This range with variance ``variance_m2`` (m²): itself when it already has it (the
        filter passes set the configured variance on every range, usually the one it has)."""
        if self.variance_m2 == variance_m2:
            return self
        return dataclasses.replace(self, variance_m2=variance_m2)


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """One glider attitude record (the glider's .eng / log line).

    Attributes:
        time_s: Time, s.
        depth_m: Depth, m, positive down.
        heading_rad: True heading from north, clockwise, rad.
        roll_rad, pitch_rad: Roll and pitch, rad, or None when not logged.
        turn_rate_rps: Turn rate, rad/s, or None when not known.
    """

    time_s: float
    depth_m: float
    heading_rad: float
    roll_rad: float | None = None
    pitch_rad: float | None = None
    turn_rate_rps: float | None = None


@dataclass(frozen=True, slots=True)
class PositionFix:
    """A direct horizontal position measurement (the glider's surface GPS fix) in the local
    frame.

    Attributes:
        time_s: Fix time, s (UTC).
        north_m, east_m: Position, m.
        variance_m2: Variance of each of north and east, m² (isotropic, uncorrelated).
    """

    time_s: float
    north_m: float
    east_m: float
    variance_m2: float
