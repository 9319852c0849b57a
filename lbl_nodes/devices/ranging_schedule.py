"""Room: devices (ROS-free). The ranging node's time-window schedule as a pure state machine (no
ROS, no serial ports).

Ranging cycle (report Sec. 2.3, Fig. 5b): a cycle of ``slot_count`` windows of
``slot_length_s`` each (3 x 4 s = 12 s), aligned to GPS time: window ``k`` of node slot ``i``
starts at GPS time ``k * slot_count * slot_length_s + i * slot_length_s`` (GPS seconds since
the GPS epoch the caller uses; any whole-second epoch works since the cycle divides a minute).

Behaviour:

- **Ping** exactly at the start of the node's own window: on the GPS sentence whose time is the
  window start (GPS receivers report each whole second, so the sentence of the window start
  exists). A window start is never caught up late: a ping is sent only when the time estimate is
  within ``ping_tolerance_s`` of the window start, so a node never pings outside its window.
- **Listen** until the reply arrives or the window ends, at most. The window ends by GPS time:
  the sentence whose time is the window end closes it, not a wall-clock sleep. Every ping yields
  exactly one measurement: valid (RTT in (0, slot_length_s]), or rejected with a reason
  (``no_response``, ``beyond_window``, ``non_finite``, ``no_gps_position``).
- **GPS time lost**: GPS time counts as lost when no sentence arrived for ``gps_timeout_s`` of
  the system clock. The schedule is then held on the system clock (GPS time = last sentence's
  time + system time elapsed since it) for at most ``holdover_s`` after the last sentence; pings
  and window ends follow that estimate and every measurement taken meanwhile is flagged
  ``gps_time_degraded`` (its position is the last GPS fix). After ``holdover_s`` the node stops
  pinging (an open window is closed as ``no_response``) until a GPS sentence returns; the next
  ping is then at the node's next window start by GPS time.
- **GPS time jumps**: a sentence whose time differs by more than ``time_jump_tolerance_s``
  from the time held (last sentence + system time elapsed) is not trusted: it is counted
  (``gps_time_jumps``) and ignored, so the schedule goes on in holdover on the time held (and
  stops after ``holdover_s``). Once the held time is lost, the next sentence is trusted again
  (a lasting jump is thereby adopted after ``holdover_s``). Pings are also at least
  ``cycle - ping_tolerance_s`` apart by the system clock, so no jump, forward or backward,
  can make the node ping a wrong window or twice in one cycle.
- **Confirmed time only**: the node pings only once GPS time is confirmed, i.e. two sentences
  of different seconds advanced exactly as the system clock did (within ``ping_tolerance_s``).
  Sentences read late in one burst (a backlog on the port after a restart or a stall) never
  confirm it, so a node never pings on a stale sentence; a fresh start costs at most the first
  window. Jumps are judged against a confirmed time only.
- A GPS sentence with a time but no valid position still keeps time; the measurement then
  carries the last valid position, or is rejected as ``no_gps_position`` if there never was one.

Use: feed events to :func:`step` (``GpsTime``, ``DeckBoxReply``, ``Tick``) with the system
clock reading ``local_time_s`` of each, act on the returned actions (``SendPing``: write the
ping command now; ``PublishMeasurement``: publish it), and call the node again at
:func:`next_deadline_s` (a ``Tick``), the only times the machine acts without new input.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from lbl_estimator.constants import WINDOW_S, WINDOWS_PER_CYCLE
from lbl_estimator.errors import ConfigError
from lbl_estimator.types import Rejection

__all__ = [
    "NO_GPS_POSITION",
    "Action",
    "DeckBoxReply",
    "Event",
    "GpsTime",
    "NodePosition",
    "PingOutcome",
    "PublishMeasurement",
    "ScheduleConfig",
    "ScheduleCounts",
    "ScheduleState",
    "SendPing",
    "Tick",
    "TimeSource",
    "Transition",
    "initial_state",
    "next_deadline_s",
    "step",
    "time_source",
    "validate_schedule_config",
]

#: Rejection reason of a ping made before any valid GPS position was known.
NO_GPS_POSITION = "no_gps_position"


@dataclass(frozen=True)
class ScheduleConfig:
    """Timing parameters of one node's schedule.

    Attributes:
        node_id: Surface node identifier (1, 2, 3, ...).
        slot_index: This node's window in the cycle, 0-based (< slot_count).
        slot_length_s: Window length, s (report: 4 s).
        slot_count: Windows per cycle, one per node (report: 3).
        gps_timeout_s: System-clock time without a GPS sentence after which GPS time is lost, s.
        holdover_s: How long after the last GPS sentence the schedule runs on the system
            clock before pinging stops, s.
        ping_tolerance_s: Latest a ping may follow its window start, s (< 1 s so a missed
            window-start sentence is never pinged late).
        time_jump_tolerance_s: A sentence further than this from the time held is a jump, s
            (smaller differences are taken as the latency of reading the port; as long as
            ``gps_timeout_s`` by default).
    """

    node_id: int
    slot_index: int
    slot_length_s: float = WINDOW_S
    slot_count: int = WINDOWS_PER_CYCLE
    gps_timeout_s: float = 1.5
    holdover_s: float = 30.0
    ping_tolerance_s: float = 0.5
    time_jump_tolerance_s: float = 1.5

    @property
    def cycle_s(self) -> float:
        """Length of one ranging cycle, s."""
        return self.slot_length_s * self.slot_count


def validate_schedule_config(config: ScheduleConfig) -> ScheduleConfig:
    """Return ``config`` unchanged if consistent; raise ConfigError naming the bad key."""
    if config.node_id < 0 or config.node_id > 255:
        raise ConfigError("node_id", f"must be in 0..255 (uint8), got {config.node_id}")
    if config.slot_count < 1:
        raise ConfigError("slot_count", f"must be >= 1, got {config.slot_count}")
    if not 0 <= config.slot_index < config.slot_count:
        raise ConfigError(
            "slot_index", f"must be in 0..{config.slot_count - 1}, got {config.slot_index}"
        )
    if not (math.isfinite(config.slot_length_s) and config.slot_length_s >= 1.0):
        raise ConfigError("slot_length_s", f"must be >= 1 s, got {config.slot_length_s}")
    if not config.slot_length_s.is_integer():
        raise ConfigError(
            "slot_length_s",
            f"must be a whole number of seconds (GPS reports whole seconds), got "
            f"{config.slot_length_s}",
        )
    if not 0.0 < config.ping_tolerance_s < 1.0:
        raise ConfigError("ping_tolerance_s", f"must be in (0, 1) s, got {config.ping_tolerance_s}")
    if not config.time_jump_tolerance_s > 0.0:
        raise ConfigError(
            "time_jump_tolerance_s", f"must be > 0 s, got {config.time_jump_tolerance_s}"
        )
    if not config.gps_timeout_s > 1.0:
        raise ConfigError(
            "gps_timeout_s", f"must exceed the 1 s GPS interval, got {config.gps_timeout_s}"
        )
    if not config.holdover_s >= config.gps_timeout_s:
        raise ConfigError(
            "holdover_s",
            f"must be >= gps_timeout_s ({config.gps_timeout_s} s), got {config.holdover_s}",
        )
    return config


class TimeSource(enum.Enum):
    """Where the schedule takes GPS time from."""

    NONE = "none"  # no GPS sentence seen yet
    GPS = "gps"  # GPS sentences arriving
    HOLDOVER = "holdover"  # GPS lost; system clock for at most holdover_s
    LOST = "lost"  # holdover expired; not pinging


class NodePosition(NamedTuple):
    """The node's GPS position: WGS84 degrees and local-frame metres from the array origin."""

    latitude_deg: float
    longitude_deg: float
    north_m: float
    east_m: float


class GpsTime(NamedTuple):
    """A GPS sentence with time: ``gps_time_s`` (s), the fix's position or None if invalid."""

    local_time_s: float
    gps_time_s: float
    position: NodePosition | None


class DeckBoxReply(NamedTuple):
    """A deck-box detection line: round-trip time ``rtt_s`` (s) and the line as received."""

    local_time_s: float
    rtt_s: float
    raw_line: str


class Tick(NamedTuple):
    """No input, just the system clock (call at :func:`next_deadline_s`)."""

    local_time_s: float


Event = GpsTime | DeckBoxReply | Tick


@dataclass(frozen=True)
class PingOutcome:
    """One ping and its result: what the node publishes as a RangeMeasurement.

    ``ping_time_s`` is the GPS time of the ping (the window start); ``rtt_s`` is NaN when no
    valid reply; ``rejection_reason`` is "" when ``valid``. ``timing_error_s`` is how late the
    ping was against its window start by the schedule's own clock, s.
    """

    node_id: int
    sequence: int
    ping_time_s: float
    position: NodePosition | None
    rtt_s: float
    valid: bool
    rejection_reason: str
    raw_line: str
    gps_time_degraded: bool
    timing_error_s: float


class SendPing(NamedTuple):
    """Write the ping command now. ``ping_time_s``: the window start (GPS time), s."""

    sequence: int
    ping_time_s: float
    gps_time_degraded: bool


class PublishMeasurement(NamedTuple):
    """Publish ``outcome`` as a RangeMeasurement."""

    outcome: PingOutcome


Action = SendPing | PublishMeasurement


@dataclass(frozen=True)
class ScheduleCounts:
    """Counters for diagnostics."""

    pings: int = 0
    valid_replies: int = 0
    rejected: tuple[tuple[str, int], ...] = ()  # (reason, count), sorted by reason
    stray_replies: int = 0  # replies with no open window
    degraded_pings: int = 0
    gps_time_jumps: int = 0  # sentences ignored for disagreeing with the time held

    def with_rejection(self, reason: str) -> ScheduleCounts:
        """Counts with one more rejection of ``reason``."""
        counts = dict(self.rejected)
        counts[reason] = counts.get(reason, 0) + 1
        return replace(self, rejected=tuple(sorted(counts.items())))

    @property
    def response_rate(self) -> float:
        """Valid replies per completed ping (0 before the first)."""
        done = self.valid_replies + sum(count for _, count in self.rejected)
        return self.valid_replies / done if done else 0.0


class _OpenPing(NamedTuple):
    sequence: int
    window_start_s: float
    position: NodePosition | None
    degraded: bool
    timing_error_s: float


class _TimeReference(NamedTuple):
    gps_time_s: float
    local_time_s: float
    confirmed: bool  # the sentence before it (of another second) agreed with the system clock


class ScheduleState(NamedTuple):
    """Everything the machine remembers between events (immutable; each event makes the next
    one with ``_replace``: one per GPS sentence, ~1 µs, where a frozen dataclass's
    ``dataclasses.replace`` took ~12 µs)."""

    reference: _TimeReference | None = None  # last GPS sentence
    position: NodePosition | None = None  # last valid GPS position
    open_ping: _OpenPing | None = None
    last_window_start_s: float = -math.inf  # window start of the last ping
    last_ping_local_s: float = -math.inf  # system time of the last ping
    next_sequence: int = 0
    counts: ScheduleCounts = ScheduleCounts()  # immutable, so one default serves all


class Transition(NamedTuple):
    """Result of one :func:`step`: the new state and the actions to take, in order."""

    state: ScheduleState
    actions: tuple[Action, ...]


def initial_state() -> ScheduleState:
    """State before any input."""
    return ScheduleState()


def time_source(config: ScheduleConfig, state: ScheduleState, local_time_s: float) -> TimeSource:
    """Where GPS time comes from at system time ``local_time_s``."""
    if state.reference is None:
        return TimeSource.NONE
    elapsed = local_time_s - state.reference.local_time_s
    if elapsed <= config.gps_timeout_s:
        return TimeSource.GPS
    if elapsed <= config.holdover_s:
        return TimeSource.HOLDOVER
    return TimeSource.LOST


def _estimated_gps_time(state: ScheduleState, local_time_s: float) -> float:
    assert state.reference is not None
    return state.reference.gps_time_s + (local_time_s - state.reference.local_time_s)


def _window_start_at_or_before(config: ScheduleConfig, gps_time_s: float) -> float:
    """Start of this node's latest window starting at or before ``gps_time_s``, s."""
    offset = config.slot_index * config.slot_length_s
    cycle_s = config.cycle_s
    return math.floor((gps_time_s - offset) / cycle_s) * cycle_s + offset


def _close(
    config: ScheduleConfig, state: ScheduleState, rtt_s: float, raw_line: str, degraded: bool
) -> Transition:
    """Close the open window with a reply's RTT (NaN: no response)."""
    ping = state.open_ping
    assert ping is not None
    if not raw_line:
        reason = Rejection.NO_RESPONSE.value
    elif not math.isfinite(rtt_s) or rtt_s <= 0.0:
        reason = Rejection.NON_FINITE.value
    elif rtt_s > config.slot_length_s:
        reason = Rejection.BEYOND_WINDOW.value
    elif ping.position is None:
        reason = NO_GPS_POSITION
    else:
        reason = ""
    valid = reason == ""
    outcome = PingOutcome(
        node_id=config.node_id,
        sequence=ping.sequence,
        ping_time_s=ping.window_start_s,
        position=ping.position,
        rtt_s=rtt_s if valid else math.nan,
        valid=valid,
        rejection_reason=reason,
        raw_line=raw_line,
        gps_time_degraded=ping.degraded or degraded,
        timing_error_s=ping.timing_error_s,
    )
    counts = (
        replace(state.counts, valid_replies=state.counts.valid_replies + 1)
        if valid
        else state.counts.with_rejection(reason)
    )
    return Transition(state._replace(open_ping=None, counts=counts), (PublishMeasurement(outcome),))


def _maybe_ping(
    config: ScheduleConfig,
    state: ScheduleState,
    gps_time_s: float,
    local_time_s: float,
    degraded: bool,
) -> Transition:
    start = _window_start_at_or_before(config, gps_time_s)
    late_s = gps_time_s - start
    if state.reference is None or not state.reference.confirmed:
        return Transition(state, ())
    if state.open_ping is not None or start <= state.last_window_start_s:
        return Transition(state, ())
    if local_time_s - state.last_ping_local_s < config.cycle_s - config.ping_tolerance_s:
        return Transition(state, ())
    if late_s >= config.ping_tolerance_s:
        return Transition(state, ())
    ping = _OpenPing(state.next_sequence, start, state.position, degraded, late_s)
    counts = replace(
        state.counts,
        pings=state.counts.pings + 1,
        degraded_pings=state.counts.degraded_pings + int(degraded),
    )
    new_state = state._replace(
        open_ping=ping,
        last_window_start_s=start,
        last_ping_local_s=local_time_s,
        next_sequence=state.next_sequence + 1,
        counts=counts,
    )
    return Transition(new_state, (SendPing(ping.sequence, start, degraded),))


def _on_time(
    config: ScheduleConfig,
    state: ScheduleState,
    gps_time_s: float,
    local_time_s: float,
    degraded: bool,
) -> Transition:
    """Close an ended window, then ping if a window of ours starts now."""
    actions: tuple[Action, ...] = ()
    ping = state.open_ping
    if ping is not None and gps_time_s >= ping.window_start_s + config.slot_length_s:
        state, actions = _close(config, state, math.nan, "", degraded)
    if not actions:
        return _maybe_ping(config, state, gps_time_s, local_time_s, degraded)
    state, ping_actions = _maybe_ping(config, state, gps_time_s, local_time_s, degraded)
    return Transition(state, actions + ping_actions)


def _on_reply(config: ScheduleConfig, state: ScheduleState, event: DeckBoxReply) -> Transition:
    source = time_source(config, state, event.local_time_s)
    actions: tuple[Action, ...] = ()
    if state.open_ping is not None and source is TimeSource.HOLDOVER:
        # The window may have ended by the clock before this line arrived: close it first.
        state, actions = _on_time(
            config,
            state,
            _estimated_gps_time(state, event.local_time_s),
            event.local_time_s,
            degraded=True,
        )
    if state.open_ping is None or source in (TimeSource.NONE, TimeSource.LOST):
        counts = replace(state.counts, stray_replies=state.counts.stray_replies + 1)
        return Transition(state._replace(counts=counts), actions)
    return _close(
        config, state, event.rtt_s, event.raw_line, degraded=source is TimeSource.HOLDOVER
    )


def step(config: ScheduleConfig, state: ScheduleState, event: Event) -> Transition:
    """Advance the machine by one event; pure (returns the new state and the actions)."""
    if isinstance(event, GpsTime):
        source = time_source(config, state, event.local_time_s)
        if _is_time_jump(config, state, event, source):
            counts = replace(state.counts, gps_time_jumps=state.counts.gps_time_jumps + 1)
            return step(config, state._replace(counts=counts), Tick(event.local_time_s))
        reference = _new_reference(config, state, event)
        position = event.position if event.position is not None else state.position
        if source is TimeSource.LOST:  # a new time base
            state = state._replace(
                reference=reference, position=position, last_window_start_s=-math.inf
            )
        else:
            state = state._replace(reference=reference, position=position)
        return _on_time(config, state, event.gps_time_s, event.local_time_s, degraded=False)
    if isinstance(event, DeckBoxReply):
        return _on_reply(config, state, event)
    # Tick: only the system clock acts, and only once GPS time is lost.
    source = time_source(config, state, event.local_time_s)
    if source is TimeSource.HOLDOVER:
        return _on_time(
            config,
            state,
            _estimated_gps_time(state, event.local_time_s),
            event.local_time_s,
            degraded=True,
        )
    if source is TimeSource.LOST and state.open_ping is not None:
        return _close(config, state, math.nan, "", degraded=True)
    return Transition(state, ())


def _new_reference(config: ScheduleConfig, state: ScheduleState, event: GpsTime) -> _TimeReference:
    """The time reference a sentence gives: confirmed once two seconds agree with the clock.

    A sentence of the same second as the reference (GGA after RMC) keeps its confirmation.
    One of another second confirms the time when the GPS time and the system clock advanced
    alike since the reference (within ``ping_tolerance_s``). Sentences read late in a burst
    (a backlog on the port, e.g. after a restart or a stall) advance GPS time faster than the
    clock, so they never confirm it, and a node never pings on a stale sentence.
    """
    ref = state.reference
    if ref is not None and event.gps_time_s == ref.gps_time_s:
        confirmed = ref.confirmed
    else:
        confirmed = (
            ref is not None
            and abs((event.gps_time_s - ref.gps_time_s) - (event.local_time_s - ref.local_time_s))
            <= config.ping_tolerance_s
        )
    return _TimeReference(event.gps_time_s, event.local_time_s, confirmed)


def _is_time_jump(
    config: ScheduleConfig, state: ScheduleState, event: GpsTime, source: TimeSource
) -> bool:
    """Whether a sentence disagrees with the confirmed time still held (GPS or holdover);
    ``source``: the time source at the sentence's system time."""
    if state.reference is None or not state.reference.confirmed:
        return False
    if source not in (TimeSource.GPS, TimeSource.HOLDOVER):
        return False
    held_s = _estimated_gps_time(state, event.local_time_s)
    return abs(event.gps_time_s - held_s) > config.time_jump_tolerance_s


def next_deadline_s(config: ScheduleConfig, state: ScheduleState, after_s: float) -> float:
    """First system time after ``after_s`` at which a Tick can act, s (inf: wait for input).

    Candidates: the moment GPS counts as lost; then, in holdover, the open window's end, the
    next own window start and the end of the holdover.
    """
    if state.reference is None:
        return math.inf
    ref = state.reference
    loss_s = math.nextafter(ref.local_time_s + config.gps_timeout_s, math.inf)
    holdover_end_s = math.nextafter(ref.local_time_s + config.holdover_s, math.inf)

    def local(gps_time_s: float) -> float:
        return ref.local_time_s + (gps_time_s - ref.gps_time_s)

    candidates = [loss_s]
    if state.open_ping is not None:
        candidates += [local(state.open_ping.window_start_s + config.slot_length_s), holdover_end_s]
    else:
        start = _window_start_at_or_before(config, _estimated_gps_time(state, after_s))
        while local(start) <= after_s or start <= state.last_window_start_s:
            start += config.cycle_s
        if local(start) < holdover_end_s:
            candidates.append(local(start))
    later = [time_s for time_s in candidates if time_s > after_s and time_s >= loss_s]
    return min(later, default=math.inf)
