"""Domain records shared by the estimator, the offline tools and the ROS nodes.

Units: seconds, metres, radians; north/east/depth with depth positive down.
"""

from __future__ import annotations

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
    "StateIndex",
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


class Rejection(enum.Enum):
    """Why a ping did not become a range update. Values are stable strings for logs and CSV."""

    NO_RESPONSE = "no_response"
    NON_FINITE = "non_finite"
    LOCKOUT = "lockout"
    BEYOND_WINDOW = "beyond_window"
    BELOW_BEACON = "slant_shorter_than_depth_difference"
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
    """

    time_s: float
    beacon_id: int
    beacon_north_m: float
    beacon_east_m: float
    beacon_depth_m: float
    rtt_s: float | None


@dataclass(frozen=True, slots=True)
class RangeMeasurement:
    """An accepted in-plane range, ready for a fix or a filter update.

    Attributes:
        time_s: Time the range refers to, s (the ping time plus half the travel time).
        beacon_id: Node identifier.
        beacon_north_m, beacon_east_m: Transponder position, m.
        range_m: In-plane (horizontal) range, m.
        variance_m2: Variance of the in-plane range, m².
        slant_range_m: Slant range the in-plane range was projected from, m.
    """

    time_s: float
    beacon_id: int
    beacon_north_m: float
    beacon_east_m: float
    range_m: float
    variance_m2: float
    slant_range_m: float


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
