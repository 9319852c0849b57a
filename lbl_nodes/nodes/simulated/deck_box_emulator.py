"""Room: simulated nodes. The deck-box emulator node: a UDB-9000 on a pty, answered by the
simulated glider. ``in_process``: its participant is driven by an in-process master.

Owns a pty through :class:`~lbl_nodes.devices.udb9000_emulator.DeckBoxEmulator` and sends its
path as ``pty`` on the coordination channel (:func:`lbl_nodes.runtime.channel`; the launcher
gives it to the ranging node as ``deck_box_url``; run on its own, it logs it): the slave path,
or ``pty_link``, a symbolic link to it (a stable name like ``/dev/serial/by-id/...``).
It answers configuration commands on the wall clock (a 20 ms poll, also while the simulation
runs, so that a ranging node can configure the box again after a restart or a replug); it
steps with :mod:`lbl_nodes.harness.protocol`:

- phase 1: writes the reply lines whose arrival time is the step time;
- phase 3: reads the port (when its ranging node announced bytes not read yet); for each ping
  it publishes the ``lbl_msgs/Interrogation`` on ``/sim/interrogations`` (stamp: the time the
  ping command was received, the test's check of the ranging windows), asks the glider through
  the ``/sim/interrogate`` service, and schedules the reply (if any) at ping time + RTT. The
  step is acknowledged once every service call of the step has returned.

Faults (``faults`` entries ``unplug_deck_box``, :mod:`lbl_nodes.nodes.simulated.faults`): in
phase 1 of the first step inside the outage the pty is closed and the link removed; in phase 1
of the first step after it a new pty is opened, the link re-pointed (``fault``
``unplug_deck_box`` ``begin``/``end`` on the channel). Replies due meanwhile are lost; the byte
count of the new pty starts from the ranging node's announced total, as nothing of the old one
can arrive any more.

The node's transducer position at the ping is the buoy's true position (the same
:func:`~lbl_nodes.nodes.simulated.buoy.buoy_track` as its GPS emulator) at the configured
depth.
With ``trace: true`` (the fault analysis and the latency figures of ``lbl launch sim``) each
ping received is traced on the channel (``trace`` ``ping``: the node and the ping's stamp), and
each reply written (``reply``, with the wall time).

``/diagnostics`` in phase 1 every ``diagnostics_period_s`` of simulated time (stamped with it),
status ``deck_box_emulator_<id>: emulated deck box``: ``plugged``, ``pty`` (the path a ranging
node opens), ``unplugs``, ``commands_received`` and ``commands_refused`` (configuration lines,
and those answered ``ERROR``: unknown or malformed), ``pings`` received, ``replies_scheduled``
and ``no_replies`` (what the glider's channel answered), ``replies_written``,
``replies_lost_unplugged``, ``response_rate`` (replies scheduled / pings answered) and
``bytes_missing`` (steps whose announced ping bytes did not all arrive). Level WARN while
unplugged by a fault, after a refused command or missing bytes; else OK.
"""

from __future__ import annotations

import heapq
import os
import queue
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lbl_msgs.msg import Interrogation
from lbl_msgs.srv import Interrogate
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.devices.pty import open_pty
from lbl_nodes.devices.udb9000_dialect import DS7000_DIALECT, NATIVE_DIALECT
from lbl_nodes.devices.udb9000_emulator import DeckBoxEmulator
from lbl_nodes.diagnostics import key_values, next_due_ns
from lbl_nodes.harness.ports import CountingPty, wait_until_received
from lbl_nodes.harness.protocol import DEFER, Phase, SimParticipant, StepRequest
from lbl_nodes.nodes.simulated.buoy import buoy_track
from lbl_nodes.nodes.simulated.faults import FaultKind, active_fault, parse_device_faults
from lbl_nodes.params import DeckBoxEmulatorConfig
from lbl_nodes.runtime import (
    FaultEdge,
    Pty,
    Trace,
    channel,
    declare_config,
    ns_to_s,
    run_node,
    s_to_ns,
    stamp_of,
    steady_clock,
)
from lbl_nodes.topics import TOPICS

__all__ = ["DeckBoxEmulatorNode", "main"]

_BYTES_TIMEOUT_S = 2.0


class DeckBoxEmulatorNode(Node):
    """See the module docstring."""

    def __init__(self, config: DeckBoxEmulatorConfig, *, in_process: bool = False) -> None:
        super().__init__(f"deck_box_emulator_{config.node_id}")
        self.config = config = declare_config(self, config)
        self.sim_time_s = config.sim_start_time_s
        dialect = NATIVE_DIALECT if config.deck_box_dialect == "native" else DS7000_DIALECT
        self.emulator = DeckBoxEmulator(
            dialect, reply_khz=config.reply_khz, clock=lambda: self.sim_time_s
        )
        # Adapter: count the emulator's pty traffic for the step protocol's byte barrier.
        self.pty = CountingPty(self.emulator.pty)
        self.emulator.pty = self.pty  # type: ignore[assignment]
        self.buoy = buoy_track(config)
        self.plane = LocalTangentPlane(config.origin_latitude_deg, config.origin_longitude_deg)
        self.due: list[tuple[int, int, float]] = []  # (arrival ns, ping sequence, rtt s)
        self.sequence = 0
        self.in_flight = 0
        self.replies_scheduled = 0
        self.no_replies = 0
        self.unplugs = 0
        self.bytes_missing = 0
        self.diagnostics_due_ns = 0
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.interrogation_pub = self.create_publisher(Interrogation, TOPICS["interrogations"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
        self.client = self.create_client(Interrogate, TOPICS["interrogate"])
        name = config.sim_participant or f"deck_box_emulator_{config.node_id}"
        self.participant = SimParticipant(
            self,
            name,
            self._on_step,
            bytes_written=lambda: self.pty.bytes_written,
            ready=self.ready,
            phases=(Phase.DEVICES_WRITE, Phase.DECK_BOX_READ),
            in_process=in_process,
        )
        self.peer = f"ranging_{config.node_id}"
        self.faults = parse_device_faults(config.faults)
        self.create_timer(0.02, self.emulator.poll, clock=steady_clock())
        self._link()
        channel().send(Pty(self.pty_path))

    @property
    def pty_path(self) -> str:
        """The path a ranging node opens: ``pty_link``, or the pty's slave path."""
        return self.config.pty_link or self.pty.slave_path

    def ready(self) -> bool:
        """Its pings are heard and the glider's service answers."""
        return (
            self.interrogation_pub.get_subscription_count() > 0 and self.client.service_is_ready()
        )

    def _link(self) -> None:
        """Point ``pty_link`` at the current pty (atomically)."""
        link = self.config.pty_link
        if link:
            os.makedirs(os.path.dirname(os.path.abspath(link)), exist_ok=True)
            os.symlink(self.pty.slave_path, f"{link}.new")
            os.replace(f"{link}.new", link)

    def _plug_faults(self, request: StepRequest) -> None:
        """Unplug or replug as the fault schedule says at this step."""
        outage = active_fault(self.faults, FaultKind.UNPLUG_DECK_BOX, request.time_s)
        if outage is not None and self.emulator.plugged:
            self.emulator.unplug()
            self.unplugs += 1
            if self.config.pty_link:
                os.unlink(self.config.pty_link)
            channel().send(FaultEdge(FaultKind.UNPLUG_DECK_BOX.value, "begin", request.time_ns))
        elif outage is None and not self.emulator.plugged:
            pty = CountingPty(open_pty())
            pty.bytes_written = self.pty.bytes_written
            pty.bytes_read = request.bytes_written.get(self.peer, 0)
            self.pty = pty
            self.emulator.replug(pty)  # type: ignore[arg-type]
            self._link()
            channel().send(FaultEdge(FaultKind.UNPLUG_DECK_BOX.value, "end", request.time_ns))

    def _next_event_ns(self) -> int | None:
        return self.due[0][0] if self.due else None

    def _on_step(self, request: StepRequest) -> object:
        self.sim_time_s = request.time_s
        if request.phase == Phase.DEVICES_WRITE:
            self._plug_faults(request)
            while self.due and self.due[0][0] <= request.time_ns:
                _, ping_ns, rtt_s = heapq.heappop(self.due)
                self.emulator.write_reply(rtt_s)
                if self.emulator.plugged and self.config.trace:
                    reply = Trace("reply", self.config.node_id, ping_ns, time.time_ns())
                    channel().send(reply)
            if request.time_ns >= self.diagnostics_due_ns:
                self._publish_diagnostics(request)
        elif request.phase == Phase.DECK_BOX_READ:
            target = request.bytes_written.get(self.peer, 0)
            nothing_new = self.emulator.plugged and self.pty.bytes_read >= target
            if nothing_new and self.emulator.pings.empty():
                return self._next_event_ns()  # no ping written, none read by the wall-clock poll
            if self.emulator.plugged and not wait_until_received(
                self.pty.master_fd, self.pty.bytes_read, target, _BYTES_TIMEOUT_S
            ):
                self.bytes_missing += 1
                self.get_logger().error(f"{self.peer}: {target} bytes announced, not received")
            self.emulator.poll()
            pings = []
            while True:
                try:
                    pings.append(self.emulator.pings.get_nowait())
                except queue.Empty:
                    break
            if pings:
                for ping_time_s in pings:
                    self._interrogate(s_to_ns(ping_time_s))
                return DEFER
        return self._next_event_ns()

    def _interrogate(self, ping_ns: int) -> None:
        if self.config.trace:
            channel().send(Trace("ping", self.config.node_id, ping_ns))
        self.sequence += 1
        lat, lon = self.buoy(ns_to_s(ping_ns))
        north, east = self.plane.to_north_east(lat, lon)
        interrogation = Interrogation(
            header=Header(stamp=stamp_of(ns_to_s(ping_ns)), frame_id="map"),
            node_id=self.config.node_id,
            ping_sequence=self.sequence,
            north_m=north,
            east_m=east,
            transponder_depth_m=self.config.transponder_depth_m,
            listen_window_s=self.config.listen_window_s,
        )
        self.interrogation_pub.publish(interrogation)
        self.in_flight += 1
        future = self.client.call_async(Interrogate.Request(interrogation=interrogation))
        future.add_done_callback(lambda done: self._on_reply(ping_ns, done))

    def _on_reply(self, ping_ns: int, future: Any) -> None:
        response = future.result()
        if response.replied:
            rtt_s = float(response.reply.rtt_s)
            heapq.heappush(self.due, (ping_ns + s_to_ns(rtt_s), ping_ns, rtt_s))
            self.replies_scheduled += 1
        else:
            self.no_replies += 1
        self.in_flight -= 1
        if self.in_flight == 0:
            self.participant.complete(self._next_event_ns())

    def _publish_diagnostics(self, request: StepRequest) -> None:
        """The emulated box's counts (see the module docstring), stamped ``request``'s time."""
        self.diagnostics_due_ns = next_due_ns(request.time_ns, self.config.diagnostics_period_s)
        emulator = self.emulator
        prefixes = emulator.dialect.command_prefixes()
        commands = emulator.commands_received
        refused = sum(not command.startswith(prefixes) for command in commands)
        answered = self.replies_scheduled + self.no_replies
        if not emulator.plugged:
            level, message = DiagnosticStatus.WARN, "unplugged by a fault: replies are lost"
        elif refused or self.bytes_missing:
            level = DiagnosticStatus.WARN
            message = f"{refused} commands refused, {self.bytes_missing} steps missing bytes"
        else:
            level = DiagnosticStatus.OK
            message = f"{emulator.ping_count} pings, {self.replies_scheduled} replies"
        pty = self.pty_path
        status = DiagnosticStatus(
            level=level,
            name=f"{self.get_name()}: emulated deck box",
            message=message,
            hardware_id=pty,
            values=key_values(
                plugged=emulator.plugged,
                pty=pty,
                unplugs=self.unplugs,
                commands_received=len(commands),
                commands_refused=refused,
                pings=emulator.ping_count,
                replies_scheduled=self.replies_scheduled,
                no_replies=self.no_replies,
                replies_written=emulator.replies_written,
                replies_lost_unplugged=emulator.replies_lost,
                response_rate=self.replies_scheduled / answered if answered else 0.0,
                bytes_missing=self.bytes_missing,
            ),
        )
        header = Header(stamp=stamp_of(request.time_s))
        self.diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def close(self, executor: Any) -> None:
        """Release the pty and the link."""
        self.emulator.close()
        if self.config.pty_link and os.path.lexists(self.config.pty_link):
            os.unlink(self.config.pty_link)


def main(argv: list[str] | None = None) -> int:
    """``lbl-deck-box-emulator-node --config FILE``."""

    def standalone(config: DeckBoxEmulatorConfig) -> DeckBoxEmulatorNode:
        node = DeckBoxEmulatorNode(config)
        node.get_logger().info(f"pty {node.pty_path}: the ranging node's deck_box_url")
        return node

    return run_node("lbl-deck-box-emulator-node", DeckBoxEmulatorConfig, standalone, argv)


if __name__ == "__main__":
    sys.exit(main())
