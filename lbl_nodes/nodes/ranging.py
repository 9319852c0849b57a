"""Room: nodes (a field node). The ranging node: one surface node's deck box and GPS, pinging
in its GPS-timed window.

The schedule is :mod:`lbl_nodes.devices.ranging_schedule` (see its docstring for the GPS-loss
policy: holdover on the system clock for ``holdover_s``, flagged ``gps_time_degraded``, then no
pings until GPS time returns). This node only feeds it: GPS fixes from
:class:`~lbl_nodes.devices.nmea.NmeaReader`, detections from
:class:`~lbl_nodes.devices.udb9000.DeckBoxDriver`, and clock ticks at the schedule's
deadlines; it writes the ping when told and publishes every ping's outcome as
``lbl_msgs/RangeMeasurement`` on ``/lbl/ranges`` (stamp: GPS time of the ping, i.e. the window
start; position: the GPS fix, also in local north/east of the array origin), and
``/diagnostics`` after every measurement and every ``diagnostics_period_s`` in the field;
stepped, after the first measurement in each ``diagnostics_period_s`` of its clock (as the
emulators pace theirs, :func:`~lbl_nodes.diagnostics.next_due_ns`).

The node gets its serial ports from a port strategy (:mod:`lbl_nodes.devices.ports`). In the
field (:class:`~lbl_nodes.devices.ports.SerialPorts`, the default) it first runs the start-up
self-check (:mod:`lbl_nodes.devices.selfcheck`: deck box, GPS fix and time, laptop clock) and,
if anything is wrong, prints why and exits with its code; then one I/O thread waits on both
ports and the next deadline with the system clock ``time.monotonic()``. Given a stepped
strategy (the simulation harness's, :mod:`lbl_nodes.harness.stepped_ranging`) it configures the
deck box and runs no loop of its own: its driver calls :meth:`RangingNode.act` at times of its
clock, which is GPS time there, and asks :meth:`RangingNode.next_deadline_s`. It counts as
ready (:meth:`RangingNode.ready`) once the strategy's number of subscribers hear its ranges.

Deck box lost (unplugged, port error): the node logs it, reports it in ``/diagnostics``
(deck box link ERROR, ``deck_box_losses``, ``reconnects``) and keeps its schedule: every ping
whose window falls in the outage is published rejected ``deck_box_lost`` (nothing is written);
it reopens ``deck_box_url`` (a stable name such as ``/dev/serial/by-id/...``) with exponential
backoff (:mod:`lbl_nodes.devices.reconnect`: 1, 2, 4, ... at most 30 s, on the system clock),
configures the box again (``configure_deck_box``) and pings from the next window start on.

Restart (e.g. after ``kill -9``): the node discards every byte that was waiting on its ports
when it opened them (stepped, its strategy flushes them again when the node joins a running
simulation), so the first GPS sentence it uses is fresh; since it pings only on the sentence of
its window start (within ``ping_tolerance_s``), it never pings a window it did not see start,
hence never one its previous incarnation already pinged. No state file is needed.

Field caveat: the ping is written when the window-start sentence arrives, so the NMEA latency
of the receiver (and the driver's ``pre_ping_pause_s``) delays it after the PPS second; the
published stamp is the window start.
"""

from __future__ import annotations

import dataclasses
import math
import select
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import serial
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lbl_msgs.msg import RangeMeasurement
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from lbl_estimator.types import Rejection
from lbl_nodes.devices.framing import DeviceError
from lbl_nodes.devices.nmea import GpsFix, LocalTangentPlane, NmeaReader
from lbl_nodes.devices.ports import DECK_BOX, GPS, SERIAL_PORTS, NodePort, PortStrategy
from lbl_nodes.devices.ranging_schedule import (
    DeckBoxReply,
    Event,
    GpsTime,
    NodePosition,
    PingOutcome,
    PublishMeasurement,
    ScheduleState,
    SendPing,
    Tick,
    initial_state,
    next_deadline_s,
    step,
    time_source,
)
from lbl_nodes.devices.reconnect import Backoff, Outage, attempt_due, failed, lost
from lbl_nodes.devices.selfcheck import run_field_selfcheck
from lbl_nodes.devices.udb9000 import DeckBoxDriver, DeckBoxSettings
from lbl_nodes.devices.udb9000_dialect import DS7000_DIALECT, NATIVE_DIALECT
from lbl_nodes.diagnostics import key_values, next_due_ns
from lbl_nodes.params import RangingNodeConfig, schedule_config
from lbl_nodes.runtime import declare_config, run_node, s_to_ns, stamp_of
from lbl_nodes.topics import TOPICS

__all__ = ["RangingNode", "main"]

#: Read timeout used to drain a port whose bytes are known to be there, s.
_DRAIN_TIMEOUT_S = 1e-4
#: Stepped (the clock is GPS time), a GPS sentence this much older than the clock is stale, s.
_STALE_GPS_S = 0.5


class RangingNode(Node):
    """One node's ranging loop (see the module docstring); ``ports``: its port strategy."""

    def __init__(self, config: RangingNodeConfig, ports: PortStrategy = SERIAL_PORTS) -> None:
        super().__init__(f"ranging_{config.node_id}")
        self.config = config = declare_config(self, config)
        self.ports = ports
        self.schedule = schedule_config(config)
        self.state = initial_state()
        self.plane = LocalTangentPlane(config.origin_latitude_deg, config.origin_longitude_deg)
        dialect = NATIVE_DIALECT if config.deck_box_dialect == "native" else DS7000_DIALECT
        dialect = dataclasses.replace(dialect, pre_ping_pause_s=config.pre_ping_pause_s)
        self.deck_port = ports.open(config.deck_box_url, config.deck_box_baud, DECK_BOX)
        self.gps_port = ports.open(config.gps_url, config.gps_baud, GPS)
        settings = DeckBoxSettings(
            threshold=config.deck_box_threshold,
            interrogate_khz=config.interrogate_khz,
            reply_khz=config.reply_khz,
            listen_timeout_s=config.slot_length_s,
            lockout_s=config.deck_box_lockout_s,
        )
        self.settings, self.dialect = settings, dialect
        self.deck_box = DeckBoxDriver(self.deck_port, settings, dialect)
        self.gps = NmeaReader(self.gps_port)
        self.backoff = Backoff()
        self.outage: Outage | None = None  # the deck box is lost
        self.lost_pings: set[int] = set()  # sequences whose window met an outage
        self.deck_box_losses = 0
        self.reconnects = 0
        self._deadline: tuple[ScheduleState | None, float, float] = (None, 0.0, 0.0)
        # Field: a failed start-up self-check sets exit_code and done (run_node then exits).
        self.exit_code = 0
        if ports.stepped:
            if config.configure_deck_box:
                self.deck_box.configure()
        else:
            self.exit_code = run_field_selfcheck(self.deck_box, self.gps, config).exit_code
        self.done = self.exit_code != 0
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.range_pub = self.create_publisher(RangeMeasurement, TOPICS["ranges"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
        self.last_fix: GpsFix | None = None
        self.last_position: NodePosition | None = None  # of the last valid fix
        self.stale_gps_sentences = 0
        self.last_timing_error_s = math.nan
        self.diagnostics_due_ns = 0  # stepped: the next measurement from then on reports
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.io_thread: threading.Thread | None = None
        if not ports.stepped and not self.done:
            self.io_thread = threading.Thread(target=self._io_loop, name="ranging-io", daemon=True)
            self.io_thread.start()
            self.create_timer(config.diagnostics_period_s, self._publish_diagnostics_now)

    # -- readiness --------------------------------------------------------------------------------
    def ready(self) -> bool:
        """Heard by the strategy's number of subscribers of /lbl/ranges (the field: one)."""
        return self.range_pub.get_subscription_count() >= self.ports.ready_subscribers

    # -- the state machine ------------------------------------------------------------------------
    def _feed(self, event: Event) -> None:
        self.state, actions = step(self.schedule, self.state, event)
        for action in actions:
            if isinstance(action, SendPing):
                self._ping(action.sequence, event.local_time_s)
            elif isinstance(action, PublishMeasurement):
                outcome = action.outcome
                if outcome.sequence in self.lost_pings:
                    self.lost_pings.discard(outcome.sequence)
                    outcome = dataclasses.replace(
                        outcome,
                        valid=False,
                        rtt_s=math.nan,
                        rejection_reason=Rejection.DECK_BOX_LOST.value,
                    )
                self._publish(outcome, event.local_time_s)

    # -- the deck box link ------------------------------------------------------------------------
    def _ping(self, sequence: int, now_s: float) -> None:
        if self.outage is None:
            try:
                self.deck_box.ping()
                return
            except DeviceError as err:
                self._lose_deck_box(err, now_s)
        self.lost_pings.add(sequence)

    def _lose_deck_box(self, err: DeviceError, now_s: float) -> None:
        self.outage = lost(self.backoff, now_s)
        self.deck_box_losses += 1
        if self.state.open_ping is not None:
            self.lost_pings.add(self.state.open_ping.sequence)
        self.get_logger().error(f"deck box lost ({err}); reopening with backoff")
        try:
            self.deck_box.close()
        except (serial.SerialException, OSError) as close_err:
            self.get_logger().warning(f"closing the lost deck box port: {close_err}")
        # Stamp: stepped, the step's time (the node's ROS clock is the wall clock there).
        self._publish_diagnostics(now_s, now_s if self.ports.stepped else None)

    def _reconnect(self, now_s: float) -> None:
        """Try reopening and reconfiguring the deck box if a try is due."""
        if self.outage is None or not attempt_due(self.outage, now_s):
            return
        try:
            port = self.ports.open(self.config.deck_box_url, self.config.deck_box_baud, DECK_BOX)
        except DeviceError as err:
            self.outage = failed(self.backoff, self.outage, now_s)
            self.get_logger().warning(f"deck box still lost: {err}")
            return
        driver = DeckBoxDriver(port, self.settings, self.dialect)
        try:
            if self.config.configure_deck_box:
                driver.configure()
        except DeviceError as err:
            port.close()
            self.outage = failed(self.backoff, self.outage, now_s)
            self.get_logger().warning(f"deck box reopened but not configured: {err}")
            return
        outage, self.outage = self.outage, None
        self.deck_port, self.deck_box = port, driver
        self.reconnects += 1
        self.get_logger().info(
            f"deck box back after {now_s - outage.since_s:.1f} s ({outage.failures + 1} tries), "
            "configured; pinging from the next window"
        )

    def _gps_event(self, fix: GpsFix, gps_time_s: float, local_time_s: float) -> GpsTime:
        """The schedule's event for ``fix``, whose ``gps_time_s`` the caller has read."""
        self.last_fix = fix
        position = None
        if fix.fix_valid and fix.latitude_deg is not None and fix.longitude_deg is not None:
            position = self.last_position  # converted once for a second's RMC and GGA
            if position is None or position[:2] != (fix.latitude_deg, fix.longitude_deg):
                north, east = self.plane.to_north_east(fix.latitude_deg, fix.longitude_deg)
                position = NodePosition(fix.latitude_deg, fix.longitude_deg, north, east)
                self.last_position = position
        return GpsTime(local_time_s, gps_time_s, position)

    def _drain_ports(self, now: Callable[[], float]) -> None:
        """Feed every complete deck-box line, then every GPS fix, available now.

        A port its strategy calls settled (everything that can arrive on it has been read) has
        only the lines already received taken, without waiting for more.
        """

        def timeout_s(port: NodePort) -> float:
            return 0.0 if self.ports.settled(port) else _DRAIN_TIMEOUT_S

        try:
            while (
                self.outage is None
                and (result := self.deck_box.read_reply(timeout_s(self.deck_port))).responded
            ):
                assert result.rtt_s is not None and result.raw is not None
                raw = result.raw.decode("ascii", errors="replace")
                self._feed(DeckBoxReply(now(), result.rtt_s, raw))
        except DeviceError as err:
            self._lose_deck_box(err, now())
        while (fix := self.gps.read_fix(timeout_s(self.gps_port))) is not None:
            gps_time_s = fix.gps_time_s  # a datetime's timestamp(): read once
            if self.ports.stepped and gps_time_s < now() - _STALE_GPS_S:
                # Stepped, the clock is GPS time itself: a sentence stamped before now arrived
                # late (a backlog on the port, e.g. after a restart), never fresh.
                self.stale_gps_sentences += 1
                if self.stale_gps_sentences == 1:
                    self.get_logger().warning(
                        f"GPS sentence of {gps_time_s:.1f} s read at {now():.1f} s: stale"
                    )
                continue
            self._feed(self._gps_event(fix, gps_time_s, now()))

    # -- stepped ----------------------------------------------------------------------------------
    def act(self, now_s: float) -> None:
        """One turn of a stepped node at ``now_s`` (its clock, GPS time): reopen a lost deck box
        if a try is due, read what its devices wrote once its strategy says it has arrived,
        and tick the schedule if a deadline is due."""
        self._reconnect(now_s)
        for port in (self.deck_port, self.gps_port):
            if port is self.deck_port and self.outage is not None:
                continue
            try:
                self.ports.await_peer(port)
            except OSError as err:  # the device is gone (EIO)
                self._lose_deck_box(DeviceError(DECK_BOX, f"port failed: {err}"), now_s)
        self._drain_ports(lambda: now_s)
        if now_s >= self.next_deadline_s(now_s - 1e-9):
            self._feed(Tick(now_s))

    def next_deadline_s(self, after_s: float) -> float:
        """The schedule's next deadline after ``after_s`` (its clock, s; inf: none),
        remembered: a state's deadlines are fixed, so the earliest one after an earlier time
        is still the earliest after a later time that it lies beyond (a stepped node is asked
        at every phase)."""
        state, since_s, deadline = self._deadline
        if not (state is self.state and since_s <= after_s < deadline):
            deadline = next_deadline_s(self.schedule, self.state, after_s)
            self._deadline = (self.state, after_s, deadline)
        return deadline

    # -- field ------------------------------------------------------------------------------------
    def _io_loop(self) -> None:
        while not self.stop_event.is_set():
            with self.lock:
                self._reconnect(time.monotonic())
                deadline = next_deadline_s(self.schedule, self.state, time.monotonic())
                fds = [self.gps_port.fileno()]
                if self.outage is None:
                    fds.append(self.deck_port.fileno())
            wait_s = min(0.5, max(0.0, deadline - time.monotonic()))
            select.select(fds, [], [], wait_s)
            with self.lock:
                try:
                    self._drain_ports(time.monotonic)
                    now = time.monotonic()
                    if now >= deadline:
                        self._feed(Tick(now))
                except DeviceError as err:
                    self.get_logger().error(f"serial port failed: {err}")
                    self.stop_event.wait(1.0)

    # -- outputs ----------------------------------------------------------------------------------
    def _publish(self, outcome: PingOutcome, local_time_s: float) -> None:
        position = outcome.position
        nan = math.nan
        msg = RangeMeasurement(
            header=Header(stamp=stamp_of(outcome.ping_time_s), frame_id="map"),
            node_id=outcome.node_id,
            ping_sequence=outcome.sequence,
            latitude_deg=position.latitude_deg if position else nan,
            longitude_deg=position.longitude_deg if position else nan,
            north_m=position.north_m if position else nan,
            east_m=position.east_m if position else nan,
            transponder_depth_m=self.config.transponder_depth_m,
            rtt_s=outcome.rtt_s,
            valid=outcome.valid,
            rejection_reason=outcome.rejection_reason,
            raw_line=outcome.raw_line,
            gps_time_degraded=outcome.gps_time_degraded,
        )
        self.range_pub.publish(msg)
        self.last_timing_error_s = outcome.timing_error_s
        stamp_ns = s_to_ns(outcome.ping_time_s)
        if not self.ports.stepped or stamp_ns >= self.diagnostics_due_ns:
            self.diagnostics_due_ns = next_due_ns(stamp_ns, self.config.diagnostics_period_s)
            self._publish_diagnostics(local_time_s, outcome.ping_time_s)

    def _publish_diagnostics_now(self) -> None:
        with self.lock:
            self._publish_diagnostics(time.monotonic(), None)

    def _publish_diagnostics(self, local_time_s: float, stamp_s: float | None) -> None:
        counts = self.state.counts
        source = time_source(self.schedule, self.state, local_time_s)
        prefix = f"ranging_{self.config.node_id}"
        fix = self.last_fix
        ok, warn, error = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
        failures = sum(self.deck_box.failure_counts.values())
        rejected = dict(counts.rejected)
        if self.outage is not None:
            deck_level, deck_message = error, "deck box lost: reconnecting"
        elif counts.pings == 0 or counts.valid_replies > 0:
            deck_level = ok
            deck_message = "replies received" if counts.valid_replies else "no reply yet"
        else:
            deck_level, deck_message = warn, "no reply yet"
        deck = DiagnosticStatus(
            level=deck_level,
            name=f"{prefix}: deck box link",
            message=deck_message,
            hardware_id=self.config.deck_box_url,
            values=key_values(
                connected=self.outage is None,
                deck_box_losses=self.deck_box_losses,
                reconnects=self.reconnects,
                bad_lines=failures,
                ignored_lines=self.deck_box.ignored_lines,
                stale_bytes_discarded=self.deck_box.stale_bytes_discarded,
            ),
        )
        gps_level = {"gps": ok, "holdover": warn}.get(source.value, error)
        gps = DiagnosticStatus(
            level=gps_level,
            name=f"{prefix}: GPS fix",
            message=f"time source {source.value}",
            hardware_id=self.config.gps_url,
            values=key_values(
                fix_valid=bool(fix and fix.fix_valid),
                satellites=fix.num_satellites if fix and fix.num_satellites is not None else -1,
                last_fix_time_s=fix.gps_time_s if fix else math.nan,
                fixes_read=self.gps.fixes_read,
                rejected_lines=sum(self.gps.rejection_counts.values()),
            ),
        )
        schedule = DiagnosticStatus(
            level=ok if source.value == "gps" else warn,
            name=f"{prefix}: schedule",
            message=f"{counts.pings} pings, response rate {counts.response_rate:.2f}",
            hardware_id=f"node {self.config.node_id} slot {self.config.slot_index}",
            values=key_values(
                pings=counts.pings,
                valid_replies=counts.valid_replies,
                degraded_pings=counts.degraded_pings,
                gps_time_jumps=counts.gps_time_jumps,
                stray_replies=counts.stray_replies,
                response_rate=counts.response_rate,
                slot_timing_error_s=self.last_timing_error_s,
                **{f"rejected_{reason}": count for reason, count in rejected.items()},
            ),
        )
        stamp = stamp_of(stamp_s) if stamp_s is not None else self.get_clock().now().to_msg()
        self.diag_pub.publish(
            DiagnosticArray(header=Header(stamp=stamp), status=[deck, gps, schedule])
        )

    def close(self, executor: Any) -> None:
        """Stop the I/O thread, wait for the outputs to be acknowledged, close the ports."""
        self.stop_event.set()
        if self.io_thread is not None:
            self.io_thread.join(2.0)
        for publisher in (self.range_pub, self.diag_pub):
            publisher.wait_for_all_acked(Duration(seconds=2))
        self.deck_box.close()
        self.gps.close()


def main(argv: list[str] | None = None) -> int:
    """``lbl-ranging-node --config FILE [--ros-args ...]``."""
    return run_node("lbl-ranging-node", RangingNodeConfig, RangingNode, argv)


if __name__ == "__main__":
    sys.exit(main())
