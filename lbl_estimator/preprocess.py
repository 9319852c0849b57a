"""Streaming ping → range stage, shared by the offline pipeline and the estimator node.

For each ping, in this order (the first failing check gives the Rejection):
no response → non-finite time or node position → the node's previous ping again (DUPLICATE) →
older than the node's previous ping (OUT_OF_ORDER) → node moved farther than its drift bound
since its previous ping (BEACON_JUMP) → lockout / window on the RTT (report Sec. 2.3) → per-node
difference filter on the RTT series (Sec. 2.1, Fig. 2) → glider depth known →
``ranging.ping_to_range`` (eq. 1, Sec. 3.1; ``range_model`` in_plane) or
``ranging.round_trip_range`` (``range_model`` slant: the 3-D round trip, its epoch and legs from
``vehicle.role``, the vehicle's depth on each leg from the attitude or the depth state, its
lever arm rotated by the attitude of each leg). A ping's own ``tat_s`` replaces the
configured one.

"Previous ping" is the node's last answered ping that passed the first four checks, so a real
move of a node costs one ping and a one-ping GPS glitch two. A node whose pings are OUT_OF_ORDER
``difference_reanchor_after`` times in a row is forgotten (its previous ping and difference-filter
reference): one wrongly future-stamped ping cannot block it for good.
The glider depth at the reply comes from :class:`AttitudeTrack`, which interpolates the attitude
log without extrapolating across gaps.

Units: s, m, rad.
"""

from __future__ import annotations

import bisect
import dataclasses
import logging
import math
from collections.abc import Sequence
from types import MappingProxyType
from typing import NamedTuple, Protocol

import numpy as np

from lbl_estimator.config import (
    DepthSource,
    EstimatorConfig,
    RangeModel,
    nominal_sound_speed_mps,
    sound_speed_model,
)
from lbl_estimator.errors import EstimationError
from lbl_estimator.outliers import (
    DifferenceFilter,
    DifferenceFilterState,
    RejectionCounter,
    difference_filter_step,
    lockout_reject,
)
from lbl_estimator.ranging import (
    lever_arm_ned,
    ping_to_range,
    round_trip_range,
    slant_range_m,
    slant_variance_m2,
)
from lbl_estimator.types import AttitudeSample, Ping, RangeMeasurement, Rejection, VehicleRole

#: Ping fields that must be finite before a ping is compared with the node's previous one.
_PING_NUMBERS = ("time_s", "beacon_north_m", "beacon_east_m", "beacon_depth_m")

__all__ = [
    "AttitudeTrack",
    "RangePreprocessor",
    "difference_speed_from_data",
    "range_epoch_s",
    "reply_time_s",
]

_LOG = logging.getLogger(__name__)


def reply_time_s(ping: Ping, tat_s: float) -> float:
    """Instant the glider heard (and answered) a ping with a reply, s: time + (RTT − TAT) / 2."""
    assert ping.rtt_s is not None
    return ping.time_s + (ping.rtt_s - tat_s) / 2.0


def range_epoch_s(ping: Ping, tat_s: float, role: VehicleRole) -> float:
    """The epoch of a ping's range, s: when the vehicle heard it (REPLIES, the glider) or the
    mid-point of its own transmit and receive (INTERROGATES); the ping's own TAT first."""
    assert ping.rtt_s is not None
    if role is VehicleRole.INTERROGATES:
        return ping.time_s + ping.rtt_s / 2.0
    return reply_time_s(ping, tat_s if ping.tat_s is None else ping.tat_s)


def _leg_delays_s(ping: Ping, tat_s: float, role: VehicleRole) -> tuple[float, float]:
    """The vehicle's instant on each leg minus the range's epoch, s."""
    assert ping.rtt_s is not None
    if role is VehicleRole.INTERROGATES:
        return -ping.rtt_s / 2.0, ping.rtt_s / 2.0
    return 0.0, tat_s


def difference_speed_from_data(pings: Sequence[Ping], sound_speed_mps: float) -> float | None:
    """Twice the 90th percentile of the slant-range rates between consecutive replies of each
    node less than 120 s apart, m/s (None: fewer than 10 such pairs): the difference filter's
    bound as the record's own vehicle needs it (outliers are rare, so they do not move it)."""
    last: dict[int, Ping] = {}
    rates = []
    for ping in sorted((p for p in pings if p.rtt_s is not None), key=lambda p: p.time_s):
        previous = last.get(ping.beacon_id)
        last[ping.beacon_id] = ping
        if previous is None or previous.rtt_s is None or ping.rtt_s is None:
            continue
        dt = ping.time_s - previous.time_s
        if 0.0 < dt <= 120.0:
            change = slant_range_m(ping.rtt_s, sound_speed_mps, 0.0) - slant_range_m(
                previous.rtt_s, sound_speed_mps, 0.0
            )
            rates.append(abs(change) / dt)
    rates_array = np.array(rates)
    rates_array = rates_array[np.isfinite(rates_array)]
    if rates_array.size < 10:
        return None
    return 2.0 * float(np.percentile(rates_array, 90.0))


class AttitudeTrack:
    """Depth and heading interpolated from time-ordered attitude samples.

    Linear interpolation between the two samples around the query time; the heading is
    unwrapped first so that it interpolates across north. No value (None) when the samples
    around the time are more than ``max_gap_s`` apart, or the time lies more than ``max_gap_s``
    before the first or after the last sample (within that margin the end value is held).
    """

    def __init__(self, samples: Sequence[AttitudeSample], max_gap_s: float) -> None:
        if not samples:
            raise EstimationError("no attitude samples")
        self.time_s = np.array([s.time_s for s in samples], dtype=float)
        if np.any(np.diff(self.time_s) <= 0.0):
            raise EstimationError("attitude sample times must increase strictly")
        self.depth_m = np.array([s.depth_m for s in samples], dtype=float)
        self.heading_rad = np.unwrap(np.array([s.heading_rad for s in samples], dtype=float))
        self.pitch_rad = np.array([s.pitch_rad or 0.0 for s in samples], dtype=float)
        self.roll_rad = np.array([s.roll_rad or 0.0 for s in samples], dtype=float)
        self.max_gap_s = max_gap_s
        for array in (self.time_s, self.depth_m, self.heading_rad, self.pitch_rad, self.roll_rad):
            array.setflags(write=False)
        # The lookups work on Python numbers: one per ping, where numpy's cost per call on a
        # scalar query would be most of the time.
        self._times: list[float] = self.time_s.tolist()
        self._depths: list[float] = self.depth_m.tolist()
        self._headings: list[float] = self.heading_rad.tolist()
        self._pitches: list[float] = self.pitch_rad.tolist()
        self._rolls: list[float] = self.roll_rad.tolist()

    def _bracket(self, time_s: float) -> int | None:
        """Index k of the first sample at or after ``time_s`` (len after the last), or None if
        no sample is close enough."""
        times = self._times
        if not math.isfinite(time_s):
            return None
        if time_s <= times[0]:
            return 0 if times[0] - time_s <= self.max_gap_s else None
        if time_s >= times[-1]:
            return len(times) if time_s - times[-1] <= self.max_gap_s else None
        k = bisect.bisect_left(times, time_s)
        return k if times[k] - times[k - 1] <= self.max_gap_s else None

    def _value(self, values: list[float], time_s: float, k: int) -> float:
        """``values`` linearly interpolated at ``time_s`` between samples k − 1 and k of
        :meth:`_bracket`, the end value held outside (numpy.interp's arithmetic)."""
        if k == 0:
            return values[0]
        if k == len(values):
            return values[-1]
        t0, t1 = self._times[k - 1], self._times[k]
        if time_s == t1:
            return values[k]
        v0, v1 = values[k - 1], values[k]
        return (v1 - v0) / (t1 - t0) * (time_s - t0) + v0

    def depth_at(self, time_s: float) -> float | None:
        """Depth, m, at ``time_s``, or None if no sample is close enough."""
        k = self._bracket(time_s)
        return None if k is None else self._value(self._depths, time_s, k)

    def orientation_at(self, time_s: float) -> tuple[float, float, float] | None:
        """Heading, pitch and roll, rad, at ``time_s`` (pitch and roll 0 where not logged), or
        None if no sample is close enough."""
        k = self._bracket(time_s)
        if k is None:
            return None
        return (
            self._value(self._headings, time_s, k),
            self._value(self._pitches, time_s, k),
            self._value(self._rolls, time_s, k),
        )

    def heading_at(self, time_s: float) -> float | None:
        """Heading, rad in (−π, π], at ``time_s``, or None if no sample is close enough."""
        k = self._bracket(time_s)
        if k is None:
            return None
        unwrapped = self._value(self._headings, time_s, k)
        return math.atan2(math.sin(unwrapped), math.cos(unwrapped))


class RangePreprocessor:
    """Turns pings into in-plane ranges one at a time, counting every rejection by reason.

    The variance of an accepted range is the configured ``range_variance_m2`` if given, else
    the RTT variance carried through ``ranging.ping_to_range``. Pings of one node must come in
    time order (the difference filter compares consecutive replies).
    """

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.sound_speed = sound_speed_model(config.sound_speed)
        nominal_speed = nominal_sound_speed_mps(self.sound_speed)
        noise = config.noise
        if noise.rtt_variance_s2 is not None:
            self._rtt_variance_s2 = noise.rtt_variance_s2
        else:
            assert noise.range_variance_m2 is not None
            self._rtt_variance_s2 = noise.range_variance_m2 / slant_variance_m2(1.0, nominal_speed)
        gates = config.gates
        self._difference = DifferenceFilterState(
            config=DifferenceFilter(
                max_speed_mps=gates.difference_max_speed_mps,
                sound_speed_mps=nominal_speed,
                slack_m=gates.difference_slack_m,
                reanchor_after=gates.difference_reanchor_after,
            )
        )
        self._rejections = RejectionCounter()
        self._accepted = 0
        self._previous: dict[int, Ping] = {}  # per node: its last ping that passed the checks
        self._out_of_order_runs: dict[int, int] = {}

    @property
    def rejections(self) -> RejectionCounter:
        """Rejections so far, by reason."""
        return self._rejections

    @property
    def accepted(self) -> int:
        """Number of pings turned into ranges so far."""
        return self._accepted

    def _check_sequence(self, ping: Ping) -> Rejection | None:
        """NON_FINITE, DUPLICATE, OUT_OF_ORDER or BEACON_JUMP against the node's previous ping."""
        if not all(math.isfinite(getattr(ping, name)) for name in _PING_NUMBERS):
            return Rejection.NON_FINITE
        node = ping.beacon_id
        previous = self._previous.get(node)
        if previous == ping:
            return Rejection.DUPLICATE
        if previous is not None and ping.time_s < previous.time_s:
            run = self._out_of_order_runs.get(node, 0) + 1
            self._out_of_order_runs[node] = run
            if run >= self.config.gates.difference_reanchor_after:
                self._forget(node)
            return Rejection.OUT_OF_ORDER
        self._out_of_order_runs[node] = 0
        self._previous[node] = ping
        if previous is None:
            return None
        gates = self.config.gates
        moved_m = math.hypot(
            ping.beacon_north_m - previous.beacon_north_m,
            ping.beacon_east_m - previous.beacon_east_m,
        )
        allowed_m = gates.beacon_jump_slack_m + gates.beacon_max_drift_mps * (
            ping.time_s - previous.time_s
        )
        return Rejection.BEACON_JUMP if moved_m > allowed_m else None

    def _forget(self, node: int) -> None:
        """Drop a node's previous ping and its difference-filter reference."""
        _LOG.warning("node %d: pings keep arriving out of order; starting it afresh", node)
        del self._previous[node]
        self._out_of_order_runs[node] = 0
        tracks = {k: v for k, v in self._difference.tracks.items() if k != node}
        self._difference = dataclasses.replace(self._difference, tracks=MappingProxyType(tracks))

    def _screen(  # noqa: PLR0911 (one return per check, in order)
        self, ping: Ping, attitude: _AttitudeSource
    ) -> RangeMeasurement | Rejection:
        if ping.rtt_s is None:
            return Rejection.NO_RESPONSE
        sequence = self._check_sequence(ping)
        if sequence is not None:
            return sequence
        gates = self.config.gates
        reason = lockout_reject(ping.rtt_s, gates.lockout_s, gates.window_s)
        if reason is not None:
            return reason
        self._difference, outcome = difference_filter_step(self._difference, ping)
        if isinstance(outcome, Rejection):
            return outcome
        tat_s = self.config.tat_s if ping.tat_s is None else ping.tat_s
        if self.config.range_model is RangeModel.SLANT:
            return self._round_trip(ping, tat_s, attitude)
        measurement = ping_to_range(
            ping,
            attitude.depth_at(reply_time_s(ping, tat_s)),
            self.sound_speed,
            self._rtt_variance_s2,
            tat_s,
        )
        if isinstance(measurement, Rejection) or self.config.noise.range_variance_m2 is None:
            return measurement
        return measurement.with_variance(self.config.noise.range_variance_m2)

    def _round_trip(
        self, ping: Ping, tat_s: float, attitude: _AttitudeSource
    ) -> RangeMeasurement | Rejection:
        """The slant-range measurement of a ping (its legs, depths and lever arm), or NO_DEPTH
        when the attitude does not cover what it needs (the depth; the lever arm's
        orientation)."""
        vehicle = self.config.vehicle
        epoch = range_epoch_s(ping, tat_s, vehicle.role)
        delays = _leg_delays_s(ping, tat_s, vehicle.role)
        instants = [epoch + delay for delay in delays]
        offsets = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        if any(vehicle.transducer_offset_frd_m):
            orientations = [attitude.orientation_at(t) for t in instants]
            if orientations[0] is None or orientations[1] is None:
                return Rejection.NO_DEPTH
            offsets = (
                lever_arm_ned(vehicle.transducer_offset_frd_m, *orientations[0]),
                lever_arm_ned(vehicle.transducer_offset_frd_m, *orientations[1]),
            )
        depths: tuple[float, float] | None = None
        if vehicle.depth is DepthSource.STATE:
            reference = (vehicle.nominal_depth_m, vehicle.nominal_depth_m)
        else:
            first, second = attitude.depth_at(instants[0]), attitude.depth_at(instants[1])
            if first is None or second is None:
                return Rejection.NO_DEPTH
            depths = reference = (first, second)
        return round_trip_range(
            ping,
            epoch_s=epoch,
            delays_s=delays,
            offsets_ned_m=offsets,
            vehicle_depths_m=depths,
            speed_depths_m=(reference[0] + offsets[0][2], reference[1] + offsets[1][2]),
            sound_speed=self.sound_speed,
            rtt_variance_s2=self._rtt_variance_s2,
            tat_s=tat_s,
            variance_m2=self.config.noise.range_variance_m2,
        )

    def _counted(self, outcome: RangeMeasurement | Rejection) -> RangeMeasurement | Rejection:
        if isinstance(outcome, Rejection):
            self._rejections = self._rejections.add(outcome)
        else:
            self._accepted += 1
        return outcome

    def process(self, ping: Ping, glider_depth_m: float | None) -> RangeMeasurement | Rejection:
        """One ping → a range, or the Rejection (counted). ``glider_depth_m`` None: unknown (it
        is the depth on both legs; a lever arm needs :meth:`process_with_track`)."""
        return self._counted(self._screen(ping, _FixedDepth(glider_depth_m)))

    def process_with_track(self, ping: Ping, track: AttitudeTrack) -> RangeMeasurement | Rejection:
        """Like :meth:`process`, with the depth (and the lever arm's orientation) looked up in
        ``track`` at each instant it is needed."""
        return self._counted(self._screen(ping, track))


class _AttitudeSource(Protocol):
    def depth_at(self, time_s: float) -> float | None: ...

    def orientation_at(self, time_s: float) -> tuple[float, float, float] | None: ...


class _FixedDepth(NamedTuple):
    """One depth at every instant, and no orientation."""

    depth_m: float | None

    def depth_at(self, time_s: float) -> float | None:
        return self.depth_m

    def orientation_at(self, time_s: float) -> tuple[float, float, float] | None:
        return None
