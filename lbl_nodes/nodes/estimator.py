"""Room: nodes (a field node). Estimator node: live LBL tracking with the code of ``lbl estimate``.

Subscribes ``/lbl/ranges`` (lbl_msgs/RangeMeasurement, from every ranging node) and
``/lbl/glider/attitude`` (lbl_msgs/GliderAttitude). Input is held in a time-ordered queue for
``latency_s`` of the node clock (simulated time with ``use_sim_time``) so that what arrives out
of order is processed in time order: attitude by its stamp, a ping by the instant the glider
heard it (ping time + (RTT − TAT)/2, the time of its range, as ``lbl estimate`` orders them);
ties: attitude first, then node id. Input older than the filter state after that is rejected
``out_of_order`` and counted. Each released ping goes
through :class:`~lbl_estimator.preprocess.RangePreprocessor` (the glider depth is interpolated
from all attitude records known, including those still queued), each accepted range and each
compass heading through :class:`~lbl_estimator.supervisor.TrackSupervisor` (with the same
configuration as ``lbl estimate``).

Outputs after every filter update, stamped with the measurement time, frame ``map``. Frames:
REP 103 ENU, **x = east, y = north, z = up** (z = −depth), while the filter works in
north/east; the orientation is the yaw ``π/2 − heading`` (heading clockwise from north):

- ``/lbl/pose`` geometry_msgs/PoseWithCovarianceStamped (covariance of x, y, yaw from the
  filter; z from the attitude depth; roll/pitch unknown: variance 1e6);
- ``/lbl/odometry`` nav_msgs/Odometry, twist in ``base_link`` (x forward, y left): the velocity
  over ground (flow-relative speed along the heading plus the current);
- ``/lbl/current`` geometry_msgs/TwistWithCovarianceStamped, the current in ``map`` (ENU);
- ``/diagnostics``: ranges used, rejected by reason (node-side, preprocessing and filter),
  headings, queue length; every ``diagnostics_period_s``;
- ``/lbl/track`` nav_msgs/Path, a decimated track for viewers (Foxglove): every
  ``track_every``-th pose joins it (the newest ``track_length`` kept), and it is published
  each time one joins and once more at close with the last pose; ``/lbl/nodes``
  geometry_msgs/PoseArray, published with it: the surface nodes' transducers (ENU, by node id)
  as the latest processed ranges give them.

A ping a node already rejected (e.g. ``beyond_window``) is counted under ``node_<reason>`` and
not processed; ``no_response`` pings go to the preprocessor, which counts them as
``no_response`` as ``lbl estimate`` does. With ``trace: true`` (off by default; the simulation
harness turns it on for its latency figures) each range is traced on the coordination channel
(:func:`lbl_nodes.runtime.channel`) on arrival, ``trace`` ``range`` with the node, the ping's
stamp and the wall time, and once it updated the filter as ``pose``. It is ready
(:meth:`EstimatorNode.ready`) once every output has a subscriber.

Ranges only (no attitude on the graph: the glider is silent under water, as a real one is):
a ping whose reply time no attitude record covers takes its glider depth from the ranges
themselves (:class:`~lbl_estimator.range_depth.RangeDepth`: each cycle's depth from the slant
ranges of three nodes whose transducers hang at one depth, a line through the last 3 minutes of
them; ``ranges_only_depth_m`` until there are three cycles), its in-plane variance increased by
(δz/R)² σ_z² for that depth's spread σ_z. Without a compass the filter starts from a static fix
with the course over ground of the same cycles as its heading (std
``ranges_only_course_std_deg``); after that the ranges alone steer it (turn-rate input 0).
The pose's z is then −(the ranges' depth).

Restart: with ``state_file`` set, the filter state (time, x, P) is written there (atomically)
every ``state_every`` filter updates, and read at start. The saved state is used if the first
input processed after the start is no later than ``state_max_age_s`` after the state's time
(and not before it); the filter then continues from it. Otherwise (or without a file) the
filter initialises again from a static fix of the next ranges, as at the start of a day.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import json
import math
import os
import sys
import time
from collections import Counter, deque
from typing import Any, NamedTuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import (
    Point,
    Pose,
    PoseArray,
    PoseStamped,
    PoseWithCovariance,
    PoseWithCovarianceStamped,
    Quaternion,
    TwistWithCovariance,
    TwistWithCovarianceStamped,
)
from lbl_msgs.msg import GliderAttitude, RangeMeasurement
from nav_msgs.msg import Odometry, Path
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from lbl_estimator.config import EstimatorConfig, load_config
from lbl_estimator.ekf import FilterState
from lbl_estimator.errors import LblError, one_line
from lbl_estimator.preprocess import AttitudeTrack, RangePreprocessor, reply_time_s
from lbl_estimator.range_depth import RangeDepth
from lbl_estimator.readers.text_input import read_bytes
from lbl_estimator.supervisor import TrackSupervisor
from lbl_estimator.types import AttitudeSample, Ping, Rejection, StateIndex
from lbl_estimator.types import RangeMeasurement as InPlaneRange
from lbl_nodes.diagnostics import key_values
from lbl_nodes.params import EstimatorNodeConfig
from lbl_nodes.runtime import (
    UNKNOWN_VARIANCE,
    Trace,
    attitude_sample,
    channel,
    declare_config,
    enu_pose_covariance,
    ns_to_s,
    run_node,
    s_to_ns,
    stamp_of,
    stamp_s,
)
from lbl_nodes.topics import TOPICS

__all__ = ["EstimatorNode", "enu_pose", "main"]

#: Largest state file read at start, bytes (a 7-state x and P take about 2 kB).
_MAX_STATE_BYTES = 2**20


class _Queued(NamedTuple):
    time_s: float
    order: int  # 0 attitude, 1 range: a compass reading first at equal times
    source: int  # node id (0 for attitude)
    serial: int  # arrival counter, so equal keys never compare the payload
    item: Ping | AttitudeSample


def enu_pose(state: FilterState, depth_m: float | None) -> PoseWithCovariance:
    """The filter state as an ENU pose with covariance (x east, y north, z −depth, yaw;
    :func:`~lbl_nodes.runtime.enu_pose_covariance`)."""
    (x, y, z), (qx, qy, qz, qw), covariance = enu_pose_covariance(state.x, state.P, depth_m)
    return PoseWithCovariance(
        pose=Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)),
        covariance=covariance,
    )


def _ground_velocity_body(state: FilterState) -> tuple[np.ndarray, np.ndarray]:
    """Velocity over ground in base_link (forward, left) and its 2x2 covariance."""
    x, P = state.x, state.P
    h, s = StateIndex.HEADING, StateIndex.SPEED
    cn, ce = StateIndex.CURRENT_NORTH, StateIndex.CURRENT_EAST
    psi, speed = float(x[h]), float(x[s])
    c, si = math.cos(psi), math.sin(psi)
    vn, ve = float(x[cn]), float(x[ce])
    # forward = v_n cos ψ + v_e sin ψ = Va + Vx cos ψ + Vy sin ψ; left = v_n sin ψ − v_e cos ψ
    forward = speed + vn * c + ve * si
    left = vn * si - ve * c
    J = np.zeros((2, P.shape[0]))  # d(forward, left) / d(state)
    J[0, h], J[0, s], J[0, cn], J[0, ce] = -vn * si + ve * c, 1.0, c, si
    J[1, h], J[1, cn], J[1, ce] = vn * c + ve * si, si, -c
    return np.array([forward, left]), J @ P @ J.T


def _twist_covariance(block: np.ndarray) -> list[float]:
    cov = np.diag([UNKNOWN_VARIANCE] * 6)
    cov[:2, :2] = block
    return [float(v) for v in cov.ravel()]


class EstimatorNode(Node):
    """See the module docstring."""

    def __init__(
        self, config: EstimatorNodeConfig, estimator: EstimatorConfig | None = None
    ) -> None:
        """``estimator``: the lbl_estimator configuration to run instead of the one named by
        ``config.estimator_config`` (``lbl replay``: the one recorded in the bag)."""
        super().__init__("estimator")
        self.config = config = declare_config(self, config)
        if estimator is None:
            estimator = load_config(config.estimator_config or None)
        self.estimator_config = estimator
        self.preprocessor = RangePreprocessor(estimator)
        self.filter = TrackSupervisor(estimator)
        self.range_depth = RangeDepth(estimator.cycle_s)
        self.ranges_only_used = 0  # ranges whose glider depth came from the ranges
        self.saved_state = _load_state(config.state_file) if config.state_file else None
        self.updates_since_save = 0
        self.queue: list[_Queued] = []
        self.serial = itertools.count()
        self.attitude: deque[AttitudeSample] = deque()
        self.track_stale = True  # the attitude known changed since _attitude_track() built it
        self.known_track: AttitudeTrack | None = None
        self.node_rejections: Counter[str] = Counter()
        self.filter_rejections: Counter[str] = Counter()
        self.ranges_used = 0
        self.headings_used = 0
        self.poses_published = 0
        self.inputs_received = 0  # ranges and attitude records taken from DDS
        self.last_pose: PoseStamped | None = None
        self.track: deque[PoseStamped] = deque(maxlen=config.track_length)
        self.node_positions: dict[int, tuple[float, float, float]] = {}  # id -> n, e, depth m
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(RangeMeasurement, TOPICS["ranges"], self._on_range, qos)
        self.create_subscription(GliderAttitude, TOPICS["attitude"], self._on_attitude, qos)
        self.pose_pub = self.create_publisher(PoseWithCovarianceStamped, TOPICS["pose"], qos)
        self.odom_pub = self.create_publisher(Odometry, TOPICS["odometry"], qos)
        self.current_pub = self.create_publisher(TwistWithCovarianceStamped, TOPICS["current"], qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], qos)
        self.track_pub = self.create_publisher(Path, TOPICS["track"], qos)
        self.nodes_pub = self.create_publisher(PoseArray, TOPICS["nodes"], qos)
        self.create_timer(config.release_period_s, self._release_due)
        self.create_timer(config.diagnostics_period_s, self._publish_diagnostics)

    def _outputs(self) -> tuple[Any, ...]:
        return (self.pose_pub, self.odom_pub, self.current_pub, self.diag_pub)

    def ready(self) -> bool:
        """Every output (pose, odometry, current, diagnostics) has a subscriber."""
        return all(p.get_subscription_count() > 0 for p in self._outputs())

    # -- input ------------------------------------------------------------------------------------
    def _push(self, time_s: float, order: int, source: int, item: Ping | AttitudeSample) -> None:
        if isinstance(item, AttitudeSample):
            self.track_stale = True
        heapq.heappush(self.queue, _Queued(time_s, order, source, next(self.serial), item))
        self._release_due()

    def _on_range(self, msg: RangeMeasurement) -> None:
        self.inputs_received += 1
        time_s = stamp_s(msg.header.stamp)
        if not msg.valid and msg.rejection_reason != Rejection.NO_RESPONSE.value:
            self.node_rejections[f"node_{msg.rejection_reason}"] += 1
            return
        if self.config.trace:
            channel().send(Trace("range", int(msg.node_id), s_to_ns(time_s), time.time_ns()))
        ping = Ping(
            time_s=time_s,
            beacon_id=int(msg.node_id),
            beacon_north_m=float(msg.north_m),
            beacon_east_m=float(msg.east_m),
            beacon_depth_m=float(msg.transponder_depth_m),
            rtt_s=float(msg.rtt_s) if msg.valid else None,
        )
        # Ordered by the instant the glider heard the ping, as lbl estimate orders the ranges.
        heard_s = time_s if ping.rtt_s is None else reply_time_s(ping, self.estimator_config.tat_s)
        self._push(heard_s, 1, int(msg.node_id), ping)

    def _on_attitude(self, msg: GliderAttitude) -> None:
        self.inputs_received += 1
        sample = attitude_sample(msg)
        self._push(sample.time_s, 0, 0, sample)

    # -- processing -------------------------------------------------------------------------------
    def _now_s(self) -> float:
        return ns_to_s(self.get_clock().now().nanoseconds)

    def _release_due(self) -> None:
        self._release(self._now_s() - self.config.latency_s)

    def _release(self, up_to_s: float) -> None:
        while self.queue and self.queue[0].time_s <= up_to_s:
            entry = heapq.heappop(self.queue)
            if self.saved_state is not None:
                self._restore(entry.time_s)
            if isinstance(entry.item, AttitudeSample):
                self._process_attitude(entry.item)
            else:
                self._process_ping(entry.item)

    def _process_attitude(self, sample: AttitudeSample) -> None:
        self.track_stale = True  # it leaves the queue, and maybe old records the history
        if self.attitude and sample.time_s <= self.attitude[-1].time_s:
            self.filter_rejections[Rejection.OUT_OF_ORDER.value] += 1
            return
        self.attitude.append(sample)
        while sample.time_s - self.attitude[0].time_s > self.config.attitude_history_s:
            self.attitude.popleft()
        reason = self.filter.add_heading(sample.time_s, sample.heading_rad, sample.turn_rate_rps)
        if reason is None:
            self.headings_used += 1
            self._publish_state()
        else:
            self.filter_rejections[f"heading_{reason.value}"] += 1

    def _attitude_track(self) -> AttitudeTrack | None:
        """All attitude records known (history and queue) as a track; None without any.
        Rebuilt only when they changed (a range and the pose after it share one)."""
        if self.track_stale:
            self.known_track, self.track_stale = self._build_attitude_track(), False
        return self.known_track

    def _build_attitude_track(self) -> AttitudeTrack | None:
        known = {s.time_s: s for s in self.attitude}
        known.update(
            (q.item.time_s, q.item) for q in self.queue if isinstance(q.item, AttitudeSample)
        )
        if not known:
            return None
        samples = [known[t] for t in sorted(known)]
        return AttitudeTrack(samples, self.estimator_config.attitude_max_gap_s)

    def _process_ping(self, ping: Ping) -> None:
        position = (ping.beacon_north_m, ping.beacon_east_m, ping.beacon_depth_m)
        self.node_positions[ping.beacon_id] = position
        track = self._attitude_track()
        heard_s = None if ping.rtt_s is None else reply_time_s(ping, self.estimator_config.tat_s)
        depth = None if track is None or heard_s is None else track.depth_at(heard_s)
        depth_std = 0.0
        if depth is None and heard_s is not None:
            estimate = self.range_depth.depth_at(heard_s)
            depth, depth_std = estimate or (self.config.ranges_only_depth_m, math.inf)
        outcome = self.preprocessor.process(ping, depth)
        if isinstance(outcome, Rejection):
            return
        self.range_depth.add(
            outcome.time_s, ping.beacon_id, position[:2], ping.beacon_depth_m, outcome.slant_range_m
        )
        if depth_std > 0.0:
            assert depth is not None  # the ranges' depth or ranges_only_depth_m
            widened = self._ranges_only(outcome, depth, depth_std, ping.beacon_depth_m)
            if widened is None:
                return
            outcome = widened
        reason = self.filter.add_range(outcome)
        if reason is not None:
            self.filter_rejections[reason.value] += 1
            return
        self.ranges_used += 1  # as lbl estimate counts: ranges of the first static fix too
        if self.filter.initialised:
            self._publish_state()
            if self.config.trace:
                ping_ns = s_to_ns(ping.time_s)
                channel().send(Trace("pose", ping.beacon_id, ping_ns, time.time_ns()))

    def _ranges_only(
        self, m: InPlaneRange, depth_m: float, depth_std_m: float, transducer_depth_m: float
    ) -> InPlaneRange | None:
        """A range whose depth came from the ranges: its variance with the depth's spread
        added, and the course as the starting heading; None before the ranges give a depth."""
        if not math.isfinite(depth_std_m):
            return None  # the assumed depth screens the pings, it does not steer the filter
        self.ranges_only_used += 1
        if not self.filter.initialised:
            course = self.range_depth.course_rad(m.time_s)
            if course is not None:
                std = math.radians(self.config.ranges_only_course_std_deg)
                self.filter.add_start_course(course, std**2)
        slope = (depth_m - transducer_depth_m) / max(m.range_m, 1.0)
        return dataclasses.replace(m, variance_m2=m.variance_m2 + (slope * depth_std_m) ** 2)

    def _restore(self, first_input_s: float) -> None:
        """Continue from the saved state if it is fresh for the first input (module docstring)."""
        saved, self.saved_state = self.saved_state, None
        assert saved is not None
        age_s = first_input_s - saved.time_s
        if 0.0 <= age_s <= self.config.state_max_age_s and not self.filter.initialised:
            self.filter = TrackSupervisor(self.estimator_config, initial=saved)
            self.get_logger().info(f"continuing from the state saved {age_s:.1f} s earlier")
        else:
            self.get_logger().info(f"saved state not used (age {age_s:.1f} s): new static fix")

    # -- output -----------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        state = self.filter.state
        if state is None:
            return
        self.updates_since_save += 1
        if self.config.state_file and self.updates_since_save >= self.config.state_every:
            _save_state(self.config.state_file, state)
            self.updates_since_save = 0
        track = self._attitude_track()
        depth = track.depth_at(state.time_s) if track is not None else None
        if depth is None:
            estimate = self.range_depth.depth_at(state.time_s)
            depth = None if estimate is None else estimate[0]
        header = Header(stamp=stamp_of(state.time_s), frame_id=self.config.frame_id)
        pose = enu_pose(state, depth)
        self.pose_pub.publish(PoseWithCovarianceStamped(header=header, pose=pose))
        self.poses_published += 1
        self.last_pose = PoseStamped(header=header, pose=pose.pose)
        if self.poses_published % self.config.track_every == 0:
            self._publish_track()
        velocity, velocity_cov = _ground_velocity_body(state)
        twist = TwistWithCovariance(covariance=_twist_covariance(velocity_cov))
        twist.twist.linear.x, twist.twist.linear.y = float(velocity[0]), float(velocity[1])
        self.odom_pub.publish(
            Odometry(
                header=header, child_frame_id=self.config.child_frame_id, pose=pose, twist=twist
            )
        )
        cn, ce = StateIndex.CURRENT_NORTH, StateIndex.CURRENT_EAST
        current = TwistWithCovariance()
        current.twist.linear.x = float(state.x[ce])
        current.twist.linear.y = float(state.x[cn])
        P = state.P
        current.covariance = _twist_covariance(
            np.array([[P[ce, ce], P[ce, cn]], [P[cn, ce], P[cn, cn]]])
        )
        self.current_pub.publish(TwistWithCovarianceStamped(header=header, twist=current))

    def _publish_track(self) -> None:
        """Add the last pose to the track (once) and publish the track and the node positions."""
        if self.last_pose is None or (self.track and self.track[-1] is self.last_pose):
            return
        self.track.append(self.last_pose)
        header = self.last_pose.header
        self.track_pub.publish(Path(header=header, poses=list(self.track)))
        nodes = [
            Pose(position=Point(x=east, y=north, z=-depth))
            for _, (north, east, depth) in sorted(self.node_positions.items())
        ]
        self.nodes_pub.publish(PoseArray(header=header, poses=nodes))

    def _publish_diagnostics(self) -> None:
        """The counts after what is due has been processed (so whichever of the two timers,
        release and diagnostics, runs first when both fall due, the counts are the same)."""
        self._release_due()
        rejected: Counter[str] = Counter(self.node_rejections)
        rejected.update({r.value: c for r, c in self.preprocessor.rejections.counts().items() if c})
        rejected.update(self.filter_rejections)
        values = {
            "ranges_used": self.ranges_used,
            "ranges_only_used": self.ranges_only_used,
            "headings_used": self.headings_used,
            "ranges_accepted_by_preprocessor": self.preprocessor.accepted,
            "queued": len(self.queue),
            "initialised": self.filter.initialised,
            **{f"rejected_{reason}": count for reason, count in sorted(rejected.items())},
        }
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if self.filter.initialised else DiagnosticStatus.WARN,
            name="estimator: track filter",
            message=f"{self.ranges_used} ranges used, {sum(rejected.values())} rejected",
            hardware_id="lbl_estimator",
            values=key_values(**values),
        )
        header = Header(stamp=self.get_clock().now().to_msg())
        self.diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def close(self, executor: Any) -> None:
        """Process everything queued, publish the last track and diagnostics, wait for acks."""
        self._release(math.inf)
        self._publish_track()
        self._publish_diagnostics()
        for publisher in (*self._outputs(), self.track_pub, self.nodes_pub):
            publisher.wait_for_all_acked(Duration(seconds=2))


def _save_state(path: str, state: FilterState) -> None:
    """Write time (s), x and P as JSON, atomically (a crash leaves the previous file)."""
    record = {"time_s": state.time_s, "x": state.x.tolist(), "P": state.P.tolist()}
    with open(f"{path}.tmp", "w", encoding="utf-8") as file:
        json.dump(record, file)
    os.replace(f"{path}.tmp", path)


def _load_state(path: str) -> FilterState | None:
    """The state saved by :func:`_save_state`, or None if there is no usable file."""
    if not os.path.exists(path):
        return None
    try:
        record = json.loads(read_bytes(path, max_bytes=_MAX_STATE_BYTES))
        x, p = np.array(record["x"], float), np.array(record["P"], float)
        state = FilterState(float(record["time_s"]), x, p)
        if x.ndim != 1 or p.shape != (x.size, x.size):
            raise ValueError(f"x of shape {x.shape} with P of shape {p.shape}")
        if not (math.isfinite(state.time_s) and np.isfinite(x).all() and np.isfinite(p).all()):
            raise ValueError("a value is not finite")
        return state
    except (LblError, ValueError, KeyError, TypeError, OverflowError, RecursionError) as err:
        reason = one_line(str(err), 120)
        print(f"estimator: state file {path} unusable ({reason}): ignored", flush=True)
        return None


def main(argv: list[str] | None = None) -> int:
    """``lbl-estimator-node --config FILE [--ros-args -p use_sim_time:=true]``."""
    return run_node("lbl-estimator-node", EstimatorNodeConfig, EstimatorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
