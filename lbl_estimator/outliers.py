"""Outlier rejection on round-trip times: lockout / window screen and a difference filter.

Report Sec. 2.3: a reply earlier than the ping lockout (inhibit) time is not valid (400 ms for
a glider never within 300 m of a node), and the node waits at most one 4 s window for it.
Report Sec. 2.1, Fig. 2: multipath gives isolated spikes in the RTT series of a node; with the
vehicle's maximum speed known, a difference filter on consecutive RTTs removes them.

Difference-filter rule (per node):
  * A reply is accepted when |ΔR3D| ≤ slack_m + max_speed_mps · Δt, where ΔR3D = c ΔRTT / 2
    and Δt are measured against the node's last *accepted* reply (the turn-around time cancels
    in the difference). The allowed change therefore grows with the time since that reply.
  * The first reply of a node is accepted (nothing to compare with).
  * Re-anchoring: once ``reanchor_after`` consecutive replies of a node have been rejected, a
    further rejected reply that agrees (by the same test) with the rejected reply just before it
    is accepted and becomes the new reference. A real jump (e.g. the first reply was itself an
    outlier, or a long gap) persists and is taken back after reanchor_after + 1 replies;
    isolated multipath spikes do not agree with each other and stay rejected.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

from lbl_estimator.constants import NODE_LOCKOUT_S, SOUND_SPEED_MPS, WINDOW_S
from lbl_estimator.errors import ConfigError, EstimationError
from lbl_estimator.types import Ping, Rejection

__all__ = [
    "DifferenceFilter",
    "DifferenceFilterState",
    "NodeTrack",
    "RejectionCounter",
    "apply_difference_filter",
    "difference_filter_step",
    "lockout_reject",
]


def lockout_reject(
    rtt_s: float, lockout_s: float = NODE_LOCKOUT_S, window_s: float = WINDOW_S
) -> Rejection | None:
    """Screen one round-trip time, s: None if acceptable, else the reason.

    NON_FINITE for NaN/inf, LOCKOUT for rtt < lockout_s, BEYOND_WINDOW for rtt > window_s.
    """
    if not math.isfinite(rtt_s):
        return Rejection.NON_FINITE
    if rtt_s < lockout_s:
        return Rejection.LOCKOUT
    if rtt_s > window_s:
        return Rejection.BEYOND_WINDOW
    return None


@dataclass(frozen=True, slots=True)
class DifferenceFilter:
    """Configuration of the RTT difference filter (report Sec. 2.1, Fig. 2).

    Attributes:
        max_speed_mps: Largest rate of change of a slant range, m/s: vehicle speed plus
            current plus node drift.
        sound_speed_mps: Speed of sound used to turn an RTT change into a range change, m/s.
        slack_m: Range change always allowed, m (measurement noise; σ_R3D ≈ 1 m in the report).
        reanchor_after: Consecutive rejections of a node after which a self-consistent reply
            is taken as the new reference (see the module docstring).
    """

    max_speed_mps: float = 1.0
    sound_speed_mps: float = SOUND_SPEED_MPS
    slack_m: float = 5.0
    reanchor_after: int = 3

    def __post_init__(self) -> None:
        for key in ("max_speed_mps", "sound_speed_mps", "slack_m"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(key, f"must be finite and >= 0, got {value}")
        if self.sound_speed_mps <= 0.0:
            raise ConfigError("sound_speed_mps", "must be positive")
        if self.reanchor_after < 1:
            raise ConfigError("reanchor_after", f"must be >= 1, got {self.reanchor_after}")

    def agrees(self, reference: Ping, ping: Ping) -> bool:
        """True if the RTT change from ``reference`` to ``ping`` is physically possible."""
        assert reference.rtt_s is not None and ping.rtt_s is not None
        range_change_m = 0.5 * self.sound_speed_mps * abs(ping.rtt_s - reference.rtt_s)
        allowed_m = self.slack_m + self.max_speed_mps * (ping.time_s - reference.time_s)
        return range_change_m <= allowed_m


@dataclass(frozen=True, slots=True)
class NodeTrack:
    """Difference-filter memory for one node.

    Attributes:
        accepted: Last accepted ping (the reference).
        last_rejected: Last rejected ping since then, or None.
        consecutive_rejections: Rejections since the last accepted ping.
    """

    accepted: Ping
    last_rejected: Ping | None = None
    consecutive_rejections: int = 0


@dataclass(frozen=True, slots=True)
class DifferenceFilterState:
    """Difference-filter state: its configuration and one track per node (read-only)."""

    config: DifferenceFilter = field(default_factory=DifferenceFilter)
    tracks: Mapping[int, NodeTrack] = field(default_factory=lambda: MappingProxyType({}))


def difference_filter_step(
    state: DifferenceFilterState, ping: Ping
) -> tuple[DifferenceFilterState, Ping | Rejection]:
    """Filter one ping; return the new state and the ping (accepted) or the Rejection.

    Pings without a reply give NO_RESPONSE, non-finite times give NON_FINITE; both leave the
    state unchanged. Rejected spikes give DIFFERENCE_FILTER.

    Raises:
        EstimationError: a node's pings are not in time order.
    """
    if ping.rtt_s is None:
        return state, Rejection.NO_RESPONSE
    if not (math.isfinite(ping.rtt_s) and math.isfinite(ping.time_s)):
        return state, Rejection.NON_FINITE
    track = state.tracks.get(ping.beacon_id)
    config = state.config
    if track is None:
        new_track = NodeTrack(accepted=ping)
        outcome: Ping | Rejection = ping
    else:
        if ping.time_s < track.accepted.time_s:
            raise EstimationError(
                f"beacon {ping.beacon_id}: ping at {ping.time_s} s is older than the last "
                f"accepted one at {track.accepted.time_s} s"
            )
        reanchor = (
            track.consecutive_rejections >= config.reanchor_after
            and track.last_rejected is not None
            and config.agrees(track.last_rejected, ping)
        )
        if reanchor or config.agrees(track.accepted, ping):
            new_track = NodeTrack(accepted=ping)
            outcome = ping
        else:
            new_track = replace(
                track, last_rejected=ping, consecutive_rejections=track.consecutive_rejections + 1
            )
            outcome = Rejection.DIFFERENCE_FILTER
    tracks = MappingProxyType({**state.tracks, ping.beacon_id: new_track})
    return replace(state, tracks=tracks), outcome


def apply_difference_filter(
    pings: Iterable[Ping], config: DifferenceFilter | None = None
) -> tuple[list[Ping], list[tuple[Ping, Rejection]]]:
    """Run the difference filter over time-ordered pings (all nodes mixed).

    Returns:
        (accepted pings, [(rejected ping, reason), ...]), both in input order.
    """
    state = DifferenceFilterState(config=config or DifferenceFilter())
    accepted: list[Ping] = []
    rejected: list[tuple[Ping, Rejection]] = []
    for ping in pings:
        state, outcome = difference_filter_step(state, ping)
        if isinstance(outcome, Rejection):
            rejected.append((ping, outcome))
        else:
            accepted.append(outcome)
    return accepted, rejected


@dataclass(frozen=True, slots=True)
class RejectionCounter:
    """Counts of rejections by reason; ``add`` returns a new counter."""

    _counts: Mapping[Rejection, int] = field(default_factory=lambda: MappingProxyType({}))

    def add(self, reason: Rejection, count: int = 1) -> RejectionCounter:
        """A new counter with ``count`` more of ``reason``."""
        counts = {**self._counts, reason: self._counts.get(reason, 0) + count}
        return RejectionCounter(MappingProxyType(counts))

    def add_all(self, reasons: Iterable[Rejection]) -> RejectionCounter:
        """A new counter with each of ``reasons`` added once."""
        counts = dict(self._counts)
        for reason in reasons:
            counts[reason] = counts.get(reason, 0) + 1
        return RejectionCounter(MappingProxyType(counts))

    def merged(self, other: RejectionCounter) -> RejectionCounter:
        """A new counter with the sums of both."""
        reasons = set(self._counts) | set(other._counts)
        counts = {r: self._counts.get(r, 0) + other._counts.get(r, 0) for r in reasons}
        return RejectionCounter(MappingProxyType(counts))

    def counts(self) -> dict[Rejection, int]:
        """Every Rejection member (in declaration order) with its count, zeros included."""
        return {reason: self._counts.get(reason, 0) for reason in Rejection}

    def total(self) -> int:
        """Number of rejections counted."""
        return sum(self._counts.values())
