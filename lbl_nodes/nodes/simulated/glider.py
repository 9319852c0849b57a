"""Room: simulated nodes. The glider transponder node: the glider's motion, attitude log and
transponder.

The glider flies a :mod:`sim.glider` trajectory: a dive profile (``trajectory: profile``) or a
real Seaglider dive (``trajectory: seaglider``, the ``.eng`` file with its ``.log``), in a
constant current; given a day (``--day FIELD_DAY.yaml``, :class:`sim.scenario.FieldDay`, as
``lbl launch sim`` starts it) in the day's tide, its channel on the day's cast, as in one
process (any :data:`sim.glider.CurrentField`, and any sound-speed model for the channel instead
of the constant ``sound_speed_mps``). Simulated time t maps to
trajectory time ``t - sim_start_time_s + trajectory_offset_s``. It answers the
``/sim/interrogate`` service through :class:`sim.channel.AcousticChannel` (20 ms TAT, both
lockouts, timing noise, multipath, losses near the surface and beyond the window), and
publishes each delivered reply on ``/sim/glider/replies`` (with its multipath flag, for
tests). In phase 1 of the steps at its record times it publishes the true state
``lbl_msgs/GliderTruth`` on ``/sim/glider/truth`` (every ``truth_interval_s``).

Under water it is silent, as a real Seaglider is: its attitude reaches the team only in its own
files. With ``files_dir`` set, at the first step :data:`FILES_AFTER_SURFACING_S` after each
dive's surfacing (its last surface GPS fix is taken by then) it writes that dive's
``pNNNDDDD.eng`` + ``.log`` there (:func:`sim.seaglider_writer.write_dive_files`: sampled as
sg561 samples, on the glider's clock ``glider_clock_offset_s`` ahead of UTC, compass minus
``magnetic_variation_deg``, noisy surface fixes), dated with the simulated day's date (trajectory
time 0 is UTC ``sim_start_time_s - trajectory_offset_s``). Dives that surfaced before the run
started or after it ended are not written. A flown real dive (``trajectory: seaglider``) keeps
its own files: its ``.eng`` and ``.log`` are copied there, as they are, when the run reaches
the record's end (the surfacing). The harness keeps 60 s of trajectory beyond a run, so a run
of a whole record stops that much short of it today and no file is copied: post-process such
a day with the dive's own files (``--glider p5610002.eng p5610002.log``). Only with
``live_attitude`` (for the tests of that path) does it also publish ``lbl_msgs/GliderAttitude``
on ``/lbl/glider/attitude`` every ``attitude_interval_s`` (compass noise added).

``/diagnostics`` in phase 1 of the first step at or after each multiple of
``diagnostics_period_s`` of simulated time (stamped with it), status ``glider: simulated
glider``: the true ``depth_m``, ``heading_deg``, ``north_m``, ``east_m``, the ``phase``
(:func:`flight_phase`: ``surface``, ``diving``, ``climbing`` or ``level``) and
``vertical_speed_mps``; ``pings`` (interrogations answered by the channel),
``replies_delivered``, ``replies_lost`` and ``lost_<reason>`` for each
:class:`~sim.channel.LossReason`, ``multipath_replies``, ``response_rate`` (delivered / pings),
``attitude_records`` and ``truth_records`` published, ``dive_files_written``. Level OK (the
glider is simulated; the
channel's losses are its physics, not a fault).
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from collections import Counter, deque
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lbl_msgs.msg import GliderAttitude, GliderTruth, TransponderReply
from lbl_msgs.srv import Interrogate
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from lbl_estimator.errors import ConfigError
from lbl_estimator.glider_dives import read_glider_files
from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.diagnostics import key_values, next_due_ns
from lbl_nodes.harness.protocol import Phase, SimParticipant, StepRequest
from lbl_nodes.params import GliderNodeConfig
from lbl_nodes.runtime import (
    declare_config,
    ns_to_s,
    run_node,
    s_to_ns,
    stamp_ns,
    stamp_of,
)
from lbl_nodes.topics import TOPICS
from sim.channel import AcousticChannel, ChannelConfig, LossReason, SoundSpeedModel
from sim.glider import (
    CurrentField,
    GliderParams,
    GliderState,
    GliderTrajectory,
    constant_current,
    trajectory_from_dive,
)
from sim.scenario import load_field_day
from sim.seaglider_writer import GliderFileSpec, SimulatedDive, dives_of, write_dive_files

__all__ = ["FILES_AFTER_SURFACING_S", "GliderNode", "build_trajectory", "flight_phase", "main"]

#: A dive's files are written this long after it surfaced, s: its last fix (``$GPS``, 30-120 s
#: after the surfacing, :mod:`sim.seaglider_writer`) is in them.
FILES_AFTER_SURFACING_S = 120.0

#: Shallower than this the glider is at the surface, m.
_SURFACE_DEPTH_M = 1.0
#: Slower vertical speeds than this are level flight (the apogee), m/s.
_LEVEL_MPS = 0.01
#: The vertical speed is the depth change over this interval before the time, s.
_VERTICAL_INTERVAL_S = 10.0


def flight_phase(depth_m: float, vertical_speed_mps: float) -> str:
    """``surface``, ``diving``, ``climbing`` or ``level`` from the depth (m) and the vertical
    speed (m/s, positive down)."""
    if depth_m < _SURFACE_DEPTH_M:
        return "surface"
    if vertical_speed_mps > _LEVEL_MPS:
        return "diving"
    if vertical_speed_mps < -_LEVEL_MPS:
        return "climbing"
    return "level"


def build_trajectory(
    config: GliderNodeConfig, current: CurrentField | None = None
) -> GliderTrajectory:
    """The glider's true trajectory from its config (trajectory time from 0); ``current``
    replaces the config's constant current."""
    if current is None:
        current = constant_current(config.current_north_mps, config.current_east_mps)
    start = (config.start_north_m, config.start_east_m)
    if config.trajectory == "seaglider":
        dives = read_glider_files(config.glider_files).dives
        trajectory = trajectory_from_dive(dives, current, start_ne_m=start)
        needed = (config.trajectory_offset_s, config.trajectory_offset_s + config.duration_s)
        covered = (float(trajectory.time_s[0]), float(trajectory.time_s[-1]))
        if needed[0] < covered[0] or needed[1] > covered[1]:
            raise ConfigError(
                "trajectory_offset_s",
                f"{', '.join(config.glider_files)} cover {covered[0]:.0f}-{covered[1]:.0f} s "
                f"of flight; the run needs {needed[0]:.0f}-{needed[1]:.0f} s "
                "(offset + duration_s)",
            )
        return trajectory
    params = GliderParams(
        speed_mps=config.speed_mps,
        dive_depth_m=config.dive_depth_m,
        surface_s=config.surface_s,
        turn_schedule=((0.0, math.radians(config.turn_rate_dps)),),
    )
    return GliderTrajectory.simulate(
        params,
        current,
        config.trajectory_offset_s + config.duration_s,
        start_ne_m=start,
        initial_heading_rad=math.radians(config.initial_heading_deg),
        seed=config.seed,
    )


class GliderNode(Node):
    """See the module docstring."""

    def __init__(
        self,
        config: GliderNodeConfig,
        *,
        current: CurrentField | None = None,
        sound_speed: SoundSpeedModel | None = None,
        in_process: bool = False,
    ) -> None:
        super().__init__("glider")
        self.config = config = declare_config(self, config)
        self.trajectory = build_trajectory(config, current)
        self.start_ns = s_to_ns(config.sim_start_time_s)
        self.channel = AcousticChannel(
            ChannelConfig(
                tat_s=config.tat_s,
                sound_speed=config.sound_speed_mps if sound_speed is None else sound_speed,
                timing_noise_s=config.timing_noise_s,
                multipath_probability=config.multipath_probability,
                multipath_mean_delay_s=config.multipath_mean_delay_s,
                surface_loss_depth_m=config.surface_loss_depth_m,
                surface_loss_probability=config.surface_loss_probability,
                dropout_probability=config.dropout_probability,
                node_lockout_s=config.node_lockout_s,
                glider_lockout_s=config.glider_lockout_s,
                window_s=config.window_s,
            ),
            seed=config.seed,
        )
        self.compass_rng = np.random.default_rng(config.seed + 1)
        self.losses: Counter[str] = Counter()
        self.pings = 0
        self.replies_delivered = 0
        self.multipath_replies = 0
        self.attitude_records = 0
        self.truth_records = 0
        self.diagnostics_due_ns = 0
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.attitude_pub = self.create_publisher(GliderAttitude, TOPICS["attitude"], qos)
        self.truth_pub = self.create_publisher(GliderTruth, TOPICS["truth"], qos)
        self.reply_pub = self.create_publisher(TransponderReply, TOPICS["replies"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
        self.create_service(Interrogate, TOPICS["interrogate"], self._on_interrogate)
        self.attitude_ns = s_to_ns(config.attitude_interval_s)
        self.truth_ns = s_to_ns(config.truth_interval_s)
        real = config.trajectory == "seaglider"
        self.dives_to_write: deque[SimulatedDive] = deque(
            dive
            for dive in (dives_of(self.trajectory, _SURFACE_DEPTH_M) if config.files_dir else ())
            if dive.end_s >= config.trajectory_offset_s and not real
        )
        self.real_files_due = real and bool(config.files_dir)
        self.dive_files_written = 0
        self.participant = SimParticipant(
            self,
            config.sim_participant,
            self._on_step,
            ready=self.ready,
            phases=(Phase.DEVICES_WRITE,),
            in_process=in_process,
        )

    def ready(self) -> bool:
        """Its truth and replies are heard (and its attitude, when live)."""
        publishers = [self.truth_pub, self.reply_pub]
        if self.config.live_attitude:
            publishers.append(self.attitude_pub)
        return all(p.get_subscription_count() > 0 for p in publishers)

    def _write_surfaced_dives(self, trajectory_s: float) -> None:
        """Write the files of every dive that surfaced FILES_AFTER_SURFACING_S ago."""
        config = self.config
        if self.real_files_due and trajectory_s >= float(self.trajectory.time_s[-1]) - 1.0:
            self.real_files_due = False
            folder = Path(config.files_dir)
            folder.mkdir(parents=True, exist_ok=True)
            for given in map(Path, config.glider_files):
                files = sorted(given.iterdir()) if given.is_dir() else [given]
                for path in files + [f.with_suffix(".log") for f in files if f.suffix == ".eng"]:
                    if path.is_file() and path.suffix in (".eng", ".log", ".nc"):
                        shutil.copy(path, folder / path.name)
            self.dive_files_written += 1
        while self.dives_to_write and (
            trajectory_s >= self.dives_to_write[0].end_s + FILES_AFTER_SURFACING_S
        ):
            dive = self.dives_to_write.popleft()
            folder = Path(config.files_dir)
            folder.mkdir(parents=True, exist_ok=True)
            plane = LocalTangentPlane(config.origin_latitude_deg, config.origin_longitude_deg)
            spec = GliderFileSpec(
                glider_id=config.glider_id,
                clock_offset_s=config.glider_clock_offset_s,
                magnetic_variation_deg=config.magnetic_variation_deg,
            )
            eng, _ = write_dive_files(
                folder,
                dive,
                epoch_s=config.sim_start_time_s - config.trajectory_offset_s,
                to_lat_lon=plane.to_lat_lon,
                spec=spec,
                seed=config.seed * 1000 + dive.dive_number,
            )
            self.dive_files_written += 1
            self.get_logger().info(f"dive {dive.dive_number} surfaced: wrote {eng} and .log")

    def _relative_s(self, time_ns: int) -> float:
        """Simulated time since the start, s."""
        return ns_to_s(time_ns - self.start_ns)

    def _position(self, relative_s: float) -> tuple[float, float, float]:
        return self.trajectory.position_at(self.config.trajectory_offset_s + relative_s)

    def _on_step(self, request: StepRequest) -> int:
        elapsed = request.time_ns - self.start_ns
        if request.phase == Phase.DEVICES_WRITE and elapsed >= 0:
            trajectory_s = self.config.trajectory_offset_s + self._relative_s(request.time_ns)
            self._write_surfaced_dives(trajectory_s)
            self._publish_records(request, elapsed)
        intervals = [self.truth_ns] + ([self.attitude_ns] if self.config.live_attitude else [])
        following = [
            self.start_ns + (max(elapsed, -1) // interval + 1) * interval for interval in intervals
        ]
        return min(following)

    def _publish_records(self, request: StepRequest, elapsed_ns: int) -> None:
        """The truth, attitude and diagnostics due at ``elapsed_ns`` after the start, if any
        (the state is computed only then: most steps are other participants' events)."""
        truth_due = elapsed_ns % self.truth_ns == 0
        attitude_due = self.config.live_attitude and elapsed_ns % self.attitude_ns == 0
        diagnostics_due = request.time_ns >= self.diagnostics_due_ns
        if not (truth_due or attitude_due or diagnostics_due):
            return
        state = self.trajectory.state_at(
            self.config.trajectory_offset_s + self._relative_s(request.time_ns)
        )
        header = Header(stamp=stamp_of(request.time_s), frame_id="map")
        if truth_due:
            self.truth_pub.publish(
                GliderTruth(
                    header=header,
                    north_m=state.north_m,
                    east_m=state.east_m,
                    depth_m=state.depth_m,
                    heading_rad=state.heading_rad,
                    speed_mps=state.speed_mps,
                    current_north_mps=state.current_north_mps,
                    current_east_mps=state.current_east_mps,
                )
            )
            self.truth_records += 1
        if attitude_due:
            noise = self.compass_rng.normal(0.0, self.config.compass_noise_rad)
            self.attitude_pub.publish(
                GliderAttitude(
                    header=Header(stamp=header.stamp, frame_id="base_link"),
                    depth_m=state.depth_m,
                    heading_rad=(state.heading_rad + noise) % (2.0 * math.pi),
                    pitch_rad=state.pitch_rad,
                    roll_rad=state.roll_rad,
                    turn_rate_rps=state.turn_rate_rps,
                )
            )
            self.attitude_records += 1
        if diagnostics_due:
            self._publish_diagnostics(request, state)

    def _on_interrogate(self, request: Any, response: Any) -> Any:
        ping = request.interrogation
        ping_ns = stamp_ns(ping.header.stamp)
        ping_s = self._relative_s(ping_ns)
        reply = self.channel.interrogate(
            ping.node_id,
            ping_s,
            (ping.north_m, ping.east_m, float(ping.transponder_depth_m)),
            self._position,
        )
        self.pings += 1
        response.replied = bool(reply.delivered)
        if not reply.delivered:
            assert reply.lost_reason is not None
            self.losses[reply.lost_reason.value] += 1
            return response
        arrival_s = self.config.sim_start_time_s + reply.arrival_time_s
        response.reply = TransponderReply(
            header=Header(stamp=stamp_of(arrival_s), frame_id="map"),
            node_id=ping.node_id,
            ping_sequence=ping.ping_sequence,
            rtt_s=float(reply.rtt_s),
            is_multipath=bool(reply.is_multipath),
        )
        self.reply_pub.publish(response.reply)
        self.replies_delivered += 1
        if reply.is_multipath:
            self.multipath_replies += 1
        return response

    def _publish_diagnostics(self, request: StepRequest, state: GliderState) -> None:
        """The glider's state and the channel's counts (see the module docstring)."""
        self.diagnostics_due_ns = next_due_ns(request.time_ns, self.config.diagnostics_period_s)
        trajectory = self.trajectory
        earlier_s = max(state.time_s - _VERTICAL_INTERVAL_S, float(trajectory.time_s[0]))
        interval_s = state.time_s - earlier_s
        earlier_depth_m = float(np.interp(earlier_s, trajectory.time_s, trajectory.depth_m))
        vertical_mps = (state.depth_m - earlier_depth_m) / interval_s if interval_s > 0 else 0.0
        phase = flight_phase(state.depth_m, vertical_mps)
        lost = sum(self.losses.values())
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"{self.get_name()}: simulated glider",
            message=f"{phase} at {state.depth_m:.1f} m; "
            f"{self.replies_delivered} of {self.pings} replies delivered",
            hardware_id=self.config.trajectory,
            values=key_values(
                depth_m=round(state.depth_m, 2),
                heading_deg=round(math.degrees(state.heading_rad), 1),
                north_m=round(state.north_m, 2),
                east_m=round(state.east_m, 2),
                phase=phase,
                vertical_speed_mps=round(vertical_mps, 4),
                pings=self.pings,
                replies_delivered=self.replies_delivered,
                replies_lost=lost,
                **{f"lost_{reason.value}": self.losses[reason.value] for reason in LossReason},
                multipath_replies=self.multipath_replies,
                response_rate=self.replies_delivered / self.pings if self.pings else 0.0,
                attitude_records=self.attitude_records,
                truth_records=self.truth_records,
                dive_files_written=self.dive_files_written,
            ),
        )
        header = Header(stamp=stamp_of(request.time_s))
        self.diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def close(self, executor: Any) -> None:
        """Report the lost replies by reason."""
        print(f"glider: lost replies by reason {dict(self.losses)}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """``lbl-glider-node --config FILE [--day FIELD_DAY.yaml] [--ros-args ...]``."""
    prog = "lbl-glider-node"
    args = sys.argv[1:] if argv is None else list(argv)
    split = args.index("--ros-args") if "--ros-args" in args else len(args)
    parser = argparse.ArgumentParser(prog=prog, add_help=False)
    parser.add_argument("--day", help="fly in this day's tide, the channel on its cast")
    known, rest = parser.parse_known_args(args[:split])
    if known.day is None:
        return run_node(prog, GliderNodeConfig, GliderNode, args)
    try:
        day = load_field_day(known.day)
    except ConfigError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2

    def glider(config: GliderNodeConfig) -> GliderNode:
        return GliderNode(config, current=day.tide, sound_speed=day.sound_speed())

    return run_node(prog, GliderNodeConfig, glider, [*rest, *args[split:]])


if __name__ == "__main__":
    sys.exit(main())
