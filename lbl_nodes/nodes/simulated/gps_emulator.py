"""Room: simulated nodes. The GPS emulator node: a Garmin 17x on a pty, one NMEA burst per
simulated second. ``in_process``: its participant is driven by an in-process master.

Owns a pty and sends its slave path as ``pty`` on the coordination channel
(:func:`lbl_nodes.runtime.channel`; the launcher gives it to the ranging node as its ``gps_url``;
run on its own, it logs it). The buoy swings on its anchor line (:func:`~lbl_nodes.devices.
gps_emulator.drifting_buoy`, anchored at ``anchor_north_m``/``anchor_east_m`` from the array
origin). Steps with :mod:`lbl_nodes.harness.protocol`: in phase 1 of a step at a whole second t it
writes the burst for t; its next event is always the next whole second.

Faults (``faults`` entries, :mod:`lbl_nodes.nodes.simulated.faults`), each sent on the channel
as ``fault`` (kind, ``begin``/``end``, simulated ns): ``gps_fix_lost`` (bursts with time but no
fix), ``gps_silent`` (no bursts), ``gps_time_jump`` (the bursts' time is off by the entry's
jump, s).

While nobody reads the port (its ranging node killed) and the pty buffer is full, bursts are
dropped (counted, logged once) as a serial line overruns; the emulator never blocks.

``/diagnostics`` after the burst of the first whole second at or after each multiple of
``diagnostics_period_s`` of simulated time (stamped with that second), status
``gps_emulator_<id>: emulated GPS``: ``fix_state`` (``fix``, or the fault in force: ``no_fix``,
``silent``, ``time_jump`` with ``time_offset_s``), ``bursts`` (one a second, dropped ones too),
``sentences_written``, ``bytes_written``, ``bursts_dropped`` and ``partial_writes`` (bursts
the full pty took only part of), ``pty``, and the buoy's true position (``latitude_deg``,
``longitude_deg``, ``north_m``, ``east_m`` from the array origin). Level ERROR while silent,
WARN without a fix, with a time jump or while bursts are dropped; else OK.
"""

from __future__ import annotations

import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.devices.pty import PtyFullError, open_pty
from lbl_nodes.diagnostics import key_values, next_due_ns
from lbl_nodes.harness.ports import CountingPty
from lbl_nodes.harness.protocol import Phase, SimParticipant, StepRequest
from lbl_nodes.nodes.simulated.buoy import buoy_track
from lbl_nodes.nodes.simulated.faults import (
    DeviceFault,
    FaultKind,
    active_fault,
    parse_device_faults,
)
from lbl_nodes.params import GpsEmulatorConfig
from lbl_nodes.runtime import (
    NS_PER_S,
    FaultEdge,
    Pty,
    channel,
    declare_config,
    ns_to_s,
    run_node,
    stamp_of_ns,
)
from lbl_nodes.topics import TOPICS

__all__ = ["GpsEmulatorNode", "main"]

_NS = NS_PER_S


class GpsEmulatorNode(Node):
    """See the module docstring."""

    def __init__(self, config: GpsEmulatorConfig, *, in_process: bool = False) -> None:
        super().__init__(f"gps_emulator_{config.node_id}")
        self.config = config = declare_config(self, config)
        self.pty = CountingPty(open_pty())
        self.faults = parse_device_faults(config.faults)
        self.dropped_bursts = 0
        self.partial_writes = 0
        self.last_burst_dropped = False
        self.sentences_written = 0
        self.plane = LocalTangentPlane(config.origin_latitude_deg, config.origin_longitude_deg)
        self.diagnostics_due_ns = 0
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
        self.emulator = GpsEmulator(
            self,
            buoy_track(config),
            fix_lost=(
                (lambda t: self._active(FaultKind.GPS_FIX_LOST, t) is not None)
                if self.faults
                else None  # no faults: always a fix
            ),
        )
        self.in_force: set[FaultKind] = set()
        self.participant = SimParticipant(
            self,
            config.sim_participant or f"gps_emulator_{config.node_id}",
            self._on_step,
            bytes_written=lambda: self.pty.bytes_written,
            phases=(Phase.DEVICES_WRITE,),
            in_process=in_process,
        )
        channel().send(Pty(self.pty.slave_path))

    def write(self, data: bytes) -> None:
        """The emulator's sink: the pty, or nothing when its buffer is full."""
        try:
            self.pty.write(data, timeout_s=0.0)
        except PtyFullError as err:
            self.dropped_bursts += 1
            if err.written:
                self.partial_writes += 1
            self.last_burst_dropped = True
            if self.dropped_bursts == 1:
                self.get_logger().warning("GPS pty full (nobody reading): dropping bursts")
            return
        self.last_burst_dropped = False
        self.sentences_written += data.count(b"\n")

    def _active(self, kind: FaultKind, time_s: float) -> object:
        return active_fault(self.faults, kind, time_s)

    def _trace_faults(self, request: StepRequest) -> set[FaultKind]:
        if not self.faults:
            return self.in_force  # empty, as it stays
        now = {f.kind for f in self.faults if f.start_s <= request.time_s < f.end_s}
        for kind in sorted(now ^ self.in_force, key=lambda k: k.value):
            edge = "begin" if kind in now else "end"
            channel().send(FaultEdge(kind.value, edge, request.time_ns))
        self.in_force = now
        return now

    def _on_step(self, request: StepRequest) -> int:
        if request.phase == Phase.DEVICES_WRITE and request.time_ns % _NS == 0:
            now = self._trace_faults(request)
            t = float(request.time_ns // _NS)
            jump = active_fault(self.faults, FaultKind.GPS_TIME_JUMP, t)
            if FaultKind.GPS_SILENT not in now:
                self.emulator.emit(t + (jump.jump_s if jump is not None else 0.0))
            if request.time_ns >= self.diagnostics_due_ns:
                self._publish_diagnostics(request.time_ns, now, jump)
        return (request.time_ns // _NS + 1) * _NS

    def _publish_diagnostics(
        self, time_ns: int, in_force: set[FaultKind], jump: DeviceFault | None
    ) -> None:
        """The emulated receiver's state (see the module docstring) at whole second ``time_ns``."""
        self.diagnostics_due_ns = next_due_ns(time_ns, self.config.diagnostics_period_s)
        ok, warn, error = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
        if FaultKind.GPS_SILENT in in_force:
            state, level, message = "silent", error, "silent (fault gps_silent): no sentences"
        elif FaultKind.GPS_FIX_LOST in in_force:
            state, level, message = "no_fix", warn, "no fix (fault gps_fix_lost): time only"
        elif jump is not None:
            state, level = "time_jump", warn
            message = f"time off by {jump.jump_s:+.0f} s (fault gps_time_jump)"
        else:
            state, level, message = "fix", ok, "fix, one burst a second"
        if self.last_burst_dropped and level != error:
            level, message = warn, f"{message}; pty full (nobody reading): bursts dropped"
        latitude, longitude = self.emulator.position_source(ns_to_s(time_ns))
        north, east = self.plane.to_north_east(latitude, longitude)
        status = DiagnosticStatus(
            level=level,
            name=f"{self.get_name()}: emulated GPS",
            message=message,
            hardware_id=self.pty.slave_path,
            values=key_values(
                fix_state=state,
                time_offset_s=jump.jump_s if jump is not None else 0.0,
                bursts=self.emulator.bursts_written,
                sentences_written=self.sentences_written,
                bytes_written=self.pty.bytes_written,
                bursts_dropped=self.dropped_bursts,
                partial_writes=self.partial_writes,
                pty=self.pty.slave_path,
                latitude_deg=round(latitude, 7),
                longitude_deg=round(longitude, 7),
                north_m=round(north, 2),
                east_m=round(east, 2),
            ),
        )
        header = Header(stamp=stamp_of_ns(time_ns))
        self.diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def close(self, executor: Any) -> None:
        """Release the pty."""
        self.pty.close()


def main(argv: list[str] | None = None) -> int:
    """``lbl-gps-emulator-node --config FILE``."""

    def standalone(config: GpsEmulatorConfig) -> GpsEmulatorNode:
        node = GpsEmulatorNode(config)
        node.get_logger().info(f"pty {node.pty.slave_path}: the ranging node's gps_url")
        return node

    return run_node("lbl-gps-emulator-node", GpsEmulatorConfig, standalone, argv)


if __name__ == "__main__":
    sys.exit(main())
