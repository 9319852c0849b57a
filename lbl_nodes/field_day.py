"""``lbl field-day``: a whole simulated field day through the real node graph, in one process.

    lbl field-day [--hours H] [--dives N] [--glider-log FILE.eng] [--seed S] --out DIR

The same node classes as ``lbl launch sim`` (3 GPS emulators, 3 deck-box emulators, 3 ranging
nodes, glider, estimator, recorder) run as real rclpy nodes in this process, on one
``SingleThreadedExecutor`` (DDS discovery OFF unless set otherwise), the drivers and the
emulators talking over real ptys. Instead of the DDS step barrier an in-process master calls
each participant's step handler directly, in phase order (:func:`lbl_nodes.sim_clock.run_steps`,
the stepping core ``lbl launch sim`` uses too), jumps from event to event and drains the
executor (until a round finds no work) only after a step in which something was published or
a simulated-time timer fell due. Time never waits for the wall clock; the same seed gives the
same measurements and estimates. Once the run starts the nodes have no parameter services,
type-description services or wall-clock timers (``ros2 param`` could not reach them anyway):
each would lengthen every executor wait. The master counts the wall time of each component
(``component_wall_s`` in ``summary.json``).

The default day is the report's Port Susan setting (Techy, Morgansen & Woolsey 2010, Secs. 2.3
and 6): three nodes 1 km apart with transponders at 20 m, a 12 s ranging cycle (three 4 s
windows), a glider doing 50-minute dives to 100 m (10 min at the surface between dives), a
semidiurnal tidal current, and a synthetic Port Susan-like CTD cast with a fresh surface lens
(Fig. 3 shows the real one; only its shape is imitated here). The channel uses the cast's
sound-speed profile (harmonic mean along each path), the estimator the same cast through its
effective speed. Length: ``--dives N`` dive cycles (default 3); ``--hours H`` sets the length
instead (the glider keeps diving as long as the day lasts). With ``--glider-log`` the glider
flies a real Seaglider dive (``.eng`` with its ``.log``) and the day lasts as long as the
record (or ``--hours``, if shorter).

Outputs in DIR: ``bag/split_NNNN/`` (rosbag2 MCAP, log time = header stamps),
``report/report.html`` (:func:`lbl_nodes.report.html.write_report`), ``summary.json``,
``config/`` (every node's YAML and the estimator's), ``logs/nodes.log`` (what the nodes print
and log), ``logs/summary.log`` (what the report and the summary's own estimate log, e.g. the
EKF's first rejection of each kind; ``lbl estimate`` prints these on stderr).
A previous DIR is replaced. A progress line on stderr shows simulated time, pings and the
current estimate; the summary (pings, rejections by reason, RMSE of the EKF and the smoother
against the truth, wall time, speed-up) is printed at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import dataclasses
import json
import logging
import math
import os
import re
import shutil
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import numpy as np
import yaml

from lbl_estimator.config import config_from_mapping as estimator_config_from_mapping
from lbl_estimator.errors import ConfigError, LblError
from lbl_estimator.pipeline import estimate
from lbl_estimator.sound_speed import SoundSpeedProfile
from lbl_nodes.params import (
    DEFAULT_SIM_START_S,
    DeckBoxEmulatorConfig,
    EstimatorNodeConfig,
    GliderNodeConfig,
    GpsEmulatorConfig,
    RangingNodeConfig,
    RecorderConfig,
    config_to_mapping,
)
from lbl_nodes.sim_clock import (
    DEFER,
    Ack,
    Phase,
    SimParticipant,
    SimulationError,
    StepRequest,
    collect_participants,
    ns_to_s,
    run_steps,
    s_to_ns,
)
from sim.glider import GliderParams, TidalCurrent
from sim.seaglider_files import load_dive

__all__ = [
    "DEEP_M",
    "PORT_SUSAN_CAST",
    "PORT_SUSAN_TIDE",
    "CtdCast",
    "FieldDay",
    "GraphRun",
    "InProcessMaster",
    "drain_executor",
    "field_day_from_args",
    "main",
    "run_field_day",
    "run_graph",
    "summarize",
]

_PROG = "lbl field-day"
#: The report evaluates the dives below this depth (poor returns above it, Secs. 2.1 and 6), m.
DEEP_M = 20.0
#: Longest single wait for a deferred participant's callbacks, s (wall).
_SPIN_TIMEOUT_S = 0.1
#: Components of :attr:`InProcessMaster.wall_s` besides the participants (by kind).
_DEFERRED = "deferred pings (glider service)"
_DRAINS = "executor drains (estimator, recorder)"
_log = logging.getLogger(__name__)


class CtdCast(NamedTuple):
    """A CTD cast: depth (m, positive down), in-situ temperature (°C), practical salinity (psu)."""

    depth_m: tuple[float, ...]
    temperature_c: tuple[float, ...]
    salinity_psu: tuple[float, ...]


#: Synthetic Port Susan-like cast (not the report's data): a warm, fresh lens over the top
#: ~10 m (river and snow-melt water, report Secs. 2.1 and 6), then nearly uniform water down
#: to the ~110 m bottom. Mackenzie (1981) gives 1477-1483 m/s.
PORT_SUSAN_CAST = CtdCast(
    depth_m=(0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 50.0, 75.0, 100.0, 110.0),
    temperature_c=(14.0, 13.2, 11.8, 10.6, 10.1, 9.8, 9.6, 9.4, 9.2, 9.1, 9.1),
    salinity_psu=(25.5, 26.6, 28.2, 29.3, 29.7, 29.9, 30.0, 30.1, 30.2, 30.3, 30.3),
)

#: A semidiurnal (M2) tide along the bay (20° from north), 5 cm/s, with a small residual;
#: at phase 0 the glider's tidal excursion (±360 m) stays centred on its start.
PORT_SUSAN_TIDE = TidalCurrent(
    amplitude_mps=0.05, direction_rad=math.radians(20.0), mean_north_mps=0.005, mean_east_mps=-0.01
)


@dataclass(frozen=True)
class FieldDay:
    """One simulated day (defaults: the report's Port Susan setting; see the module docstring).

    Attributes:
        duration_s: Simulated length, s (the last step is at start + duration).
        seed: Seed of everything random (channel, compass, buoy swings, turn noise).
        start_time_s: Simulated UTC time of the first step, s since the epoch.
        eng_path: A Seaglider .eng (with its .log beside it) to fly, or None (dive profile).
        glider_offset_s: Trajectory time at the start, s (profile: 0 = start of a dive).
        dive_depth_m, surface_s, speed_mps, turn_rate_dps: Dive profile (50-minute dives at
            the default 0.068 m/s vertical speed, report Sec. 6; 0.3 m/s, Sec. 2.2).
        node_spacing_m: Side of the equilateral triangle of nodes, m, centred on the origin.
        transponder_depth_m: Depth of the node transducers, m (report Sec. 6: 20 m).
        tide: The current (m/s) at time t since the start.
        cast: The CTD cast for the sound-speed profile (channel and estimator).
        truth_interval_s: Interval of the true state on /sim/glider/truth, s (5 s: linear
            interpolation between records is then within millimetres of the true track).
        estimator_release_period_s: How often the estimator checks its queue without new
            input, s (simulated; every arrival checks it too).
        estimator_diagnostics_period_s: Period of the estimator's /diagnostics, s (simulated).
        diagnostics_period_s: Period of the /diagnostics of the recorder, the emulators and the
            glider, s (simulated; the ranging nodes publish theirs after the first measurement
            in each period).
        split_minutes: Bag split length, minutes of record time.
        recorder_flush_s: The recorder puts the open split on disk every this long of record
            time, s (its default, 10 s, would mean an fsync every ~20 ms of wall time here).
        delivery_interval_s: The estimator and the recorder are drained (and their
            simulated-time timers run) at most this often, s (simulated; see
            :class:`InProcessMaster`): fewer, fuller executor waits.
    """

    duration_s: float
    seed: int = 0
    start_time_s: float = DEFAULT_SIM_START_S
    eng_path: str | None = None
    glider_offset_s: float = 0.0
    dive_depth_m: float = 100.0
    surface_s: float = 600.0
    speed_mps: float = 0.3
    turn_rate_dps: float = 0.1
    node_spacing_m: float = 1000.0
    transponder_depth_m: float = 20.0
    tide: TidalCurrent = PORT_SUSAN_TIDE
    cast: CtdCast = PORT_SUSAN_CAST
    truth_interval_s: float = 5.0
    estimator_release_period_s: float = 5.0
    estimator_diagnostics_period_s: float = 10.0
    diagnostics_period_s: float = 60.0
    split_minutes: float = 60.0
    recorder_flush_s: float = 600.0
    delivery_interval_s: float = 6.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError("duration_s", f"must be > 0 s, got {self.duration_s}")
        # A message waits at most the interval plus the gap to the next step (<= 1 s: the GPS
        # emulators step every second) and must reach the estimator within its latency.
        latency_s = EstimatorNodeConfig.latency_s
        if not 0.0 <= self.delivery_interval_s < latency_s - 1.0:
            raise ConfigError(
                "delivery_interval_s",
                f"must be >= 0 s and < the estimator's latency_s - 1 s ({latency_s - 1.0} s), "
                f"got {self.delivery_interval_s}",
            )

    def sound_speed(self) -> SoundSpeedProfile:
        """The cast's sound-speed profile (Mackenzie 1981)."""
        return SoundSpeedProfile.from_ctd(*self.cast)

    def anchors_ne(self) -> tuple[tuple[float, float], ...]:
        """(north, east) m of the three node anchors: north, then clockwise every 120°."""
        radius = self.node_spacing_m / math.sqrt(3.0)
        bearings = (math.radians(b) for b in (0.0, 120.0, 240.0))
        return tuple((radius * math.cos(b), radius * math.sin(b)) for b in bearings)


def dive_cycle_s(day: FieldDay) -> float:
    """One dive plus its surface interval in the day's profile, s."""
    params = GliderParams(speed_mps=day.speed_mps, dive_depth_m=day.dive_depth_m)
    return params.dive_s + day.surface_s


def field_day_from_args(
    hours: float | None, dives: int, glider_log: str | None, seed: int
) -> FieldDay:
    """The day of the command line: ``hours`` (if given) sets the length, else ``dives``
    cycles of the profile, or the whole ``glider_log`` record (``hours`` may shorten it)."""
    if glider_log is not None:
        dive = load_dive(glider_log)
        offset = math.ceil(float(dive.time_s[0]))
        available = math.floor(float(dive.time_s[-1])) - offset
        duration = available if hours is None else hours * 3600.0
        if duration > available:
            raise ConfigError("--hours", f"{glider_log} covers {available:.0f} s of flight only")
        return FieldDay(duration, seed, eng_path=glider_log, glider_offset_s=float(offset))
    day = FieldDay(1.0, seed)
    duration = hours * 3600.0 if hours is not None else dives * dive_cycle_s(day)
    return dataclasses.replace(day, duration_s=duration)


# -- the node configs of a day ------------------------------------------------------------------
def buoy_configs(day: FieldDay) -> tuple[list[GpsEmulatorConfig], list[DeckBoxEmulatorConfig]]:
    """The GPS and deck-box emulator configs of the three nodes."""
    gps, deck = [], []
    for index, (north, east) in enumerate(day.anchors_ne()):
        node_id = index + 1
        buoy = {
            "node_id": node_id,
            "anchor_north_m": north,
            "anchor_east_m": east,
            "buoy_seed": day.seed * 10 + node_id,
            "diagnostics_period_s": day.diagnostics_period_s,
        }
        gps.append(GpsEmulatorConfig(**buoy))
        deck.append(
            DeckBoxEmulatorConfig(
                **buoy,
                transponder_depth_m=day.transponder_depth_m,
                sim_start_time_s=day.start_time_s,
            )
        )
    return gps, deck


def ranging_config(
    day: FieldDay, node_id: int, deck_box_url: str, gps_url: str
) -> RangingNodeConfig:
    """A ranging node in step with the simulation, on the emulators' ptys."""
    return RangingNodeConfig(
        node_id=node_id,
        slot_index=node_id - 1,
        deck_box_url=deck_box_url,
        gps_url=gps_url,
        transponder_depth_m=day.transponder_depth_m,
        pre_ping_pause_s=0.0,
        diagnostics_period_s=day.diagnostics_period_s,
        sim_sync=True,
    )


def glider_config(day: FieldDay) -> GliderNodeConfig:
    """The glider: the dive profile, or the Seaglider record of ``day.eng_path``."""
    return GliderNodeConfig(
        trajectory="seaglider" if day.eng_path else "profile",
        eng_path=day.eng_path or "",
        trajectory_offset_s=day.glider_offset_s,
        duration_s=day.duration_s + 60.0,
        speed_mps=day.speed_mps,
        dive_depth_m=day.dive_depth_m,
        surface_s=day.surface_s,
        turn_rate_dps=day.turn_rate_dps,
        truth_interval_s=day.truth_interval_s,
        seed=day.seed,
        diagnostics_period_s=day.diagnostics_period_s,
        sim_start_time_s=day.start_time_s,
    )


def estimator_mapping(day: FieldDay) -> dict[str, Any]:
    """The estimator's configuration (as ``lbl estimate`` reads it): the day's CTD cast."""
    return {
        "sound_speed": {
            "depth_m": list(day.cast.depth_m),
            "temperature_c": list(day.cast.temperature_c),
            "salinity_psu": list(day.cast.salinity_psu),
            "equation": "mackenzie",
        }
    }


# -- the in-process master ----------------------------------------------------------------------
def _component(participant: str) -> str:
    """A participant's kind: its name without the node number (``ranging_2`` -> ``ranging``)."""
    return re.sub(r"_\d+$", "", participant)


def drain_executor(executor: Any, nodes: list[Any] | None = None) -> int:
    """Run ready callbacks (of ``nodes``, default all) until a round of waits finds none;
    returns the number run.

    One ``wait_for_ready_callbacks(0)`` round yields what a single wait found and then times
    out, so a round that ran something is followed by another one.
    """
    from rclpy.executors import TimeoutException  # noqa: PLC0415

    total = 0
    while True:
        ran = 0
        while True:
            try:
                handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0, nodes=nodes)
            except TimeoutException:
                break
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            ran += 1
        if ran == 0:
            return total
        total += ran


class InProcessMaster:
    """Steps participants that live in this process (see the module docstring).

    ``run_phase`` is the phase runner of :func:`~lbl_nodes.sim_clock.run_steps`: it calls each
    participant's handler in a fixed order (a deferred one is completed before the next is
    called, by spinning its node and the ``servers``, the nodes whose services it calls: the
    glider), and after the last phase of a step drains the other nodes of the executor (the
    estimator, the recorder) if a participant published or a simulated-time timer is due, and
    the last drain is ``delivery_interval_s`` (simulated) old (a due timer runs that much late
    at most: the estimator's queue release and its and the recorder's diagnostics). Each wait
    covers only the nodes that can have work, which keeps it short. Delivery later than
    publication changes nothing recorded (log time = stamp) or estimated (the estimator holds
    its input ``latency_s``, 8 s, and sorts it), as long as the interval plus the longest gap
    between steps (1 s) stays below that latency (checked by :class:`FieldDay`).
    """

    def __init__(
        self,
        executor: Any,
        nodes: list[Any],
        participants: list[SimParticipant],
        *,
        servers: list[Any] = (),  # type: ignore[assignment]
        delivery_interval_s: float = 0.0,
        ack_timeout_s: float = 10.0,
    ) -> None:
        from rclpy.clock import ClockType  # noqa: PLC0415

        self.executor = executor
        self.participants = participants
        self.ack_timeout_s = ack_timeout_s
        spun = executor.get_nodes()
        stepped = {id(p.node) for p in participants}
        self.servers = list(servers)
        self.data_nodes = [node for node in spun if id(node) not in stepped]
        self.clocks = [node.get_clock() for node in nodes]
        self.sim_timers = [
            timer
            for node in executor.get_nodes()
            for timer in node.timers
            if timer.clock.clock_type == ClockType.ROS_TIME
        ]
        self.published = False
        self.delivery_interval_ns = s_to_ns(delivery_interval_s)
        self.last_drain_ns = -math.inf
        self.drains = 0
        #: Wall time (s) of each component: participants by kind, deferred pings, drains.
        self.wall_s: Counter[str] = Counter()
        self.components = [_component(p.name) for p in participants]
        for participant in participants:
            for publisher in participant.node.publishers:
                self._watch(publisher)

    def _watch(self, publisher: Any) -> None:
        publish = publisher.publish

        def watched(msg: Any) -> None:
            self.published = True
            publish(msg)

        publisher.publish = watched

    def set_time(self, time_ns: int) -> None:
        """Every node's clock reads ``time_ns`` (simulated time, ns since the epoch)."""
        from rclpy.time import Time  # noqa: PLC0415

        now = Time(nanoseconds=time_ns)
        for clock in self.clocks:
            clock.set_ros_time_override(now)

    def drain(self) -> int:
        """Run callbacks until a round of the executor finds no work; the number run."""
        started = time.perf_counter()
        self.drains += 1
        ran = drain_executor(self.executor, self.data_nodes)
        self.wall_s[_DRAINS] += time.perf_counter() - started
        return ran

    def spin_until(self, nodes: list[Any], done: Any, what: str) -> None:
        """Run the callbacks of ``nodes`` until ``done()``; SimulationError after
        ``ack_timeout_s`` (wall)."""
        from rclpy.executors import TimeoutException  # noqa: PLC0415

        deadline = time.monotonic() + self.ack_timeout_s
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SimulationError(f"{what}: not done within {self.ack_timeout_s} s")
            try:  # the same arguments every time: the executor keeps yielding from one wait
                handler, _, _ = self.executor.wait_for_ready_callbacks(
                    timeout_sec=_SPIN_TIMEOUT_S, nodes=nodes
                )
            except TimeoutException:
                continue
            handler()
            if handler.exception() is not None:
                raise handler.exception()

    def hello(self, start_ns: int, timeout_s: float) -> None:
        """Wait (spinning) until every participant is ready, then run the hello phase."""
        deadline = time.monotonic() + timeout_s
        while not all(p.ready() for p in self.participants):
            if time.monotonic() > deadline:
                late = [p.name for p in self.participants if not p.ready()]
                raise SimulationError(f"participants never ready: {', '.join(late)}")
            self.executor.spin_once(timeout_sec=0.05)
        self.run_phase(StepRequest(start_ns, 0, Phase.HELLO, {}))

    def run_phase(self, request: StepRequest) -> dict[str, Ack]:
        """Every participant's answer to one phase (see the class docstring)."""
        acks = {}
        for participant, component in zip(self.participants, self.components, strict=True):
            started = time.perf_counter()
            answer = participant.handle(request)
            handled = time.perf_counter()
            self.wall_s[component] += handled - started
            if answer is DEFER:
                self.spin_until(
                    [participant.node, *self.servers],
                    lambda p=participant: p.completed is not None,
                    f"{participant.name} at step {request.step} phase {request.phase.name}",
                )
                answer, participant.completed = participant.completed, None
                self.wall_s[_DEFERRED] += time.perf_counter() - handled
            acks[participant.name] = answer
        if (
            request.phase == Phase.DECK_BOX_READ
            and (self.published or self._timer_due())
            and request.time_ns - self.last_drain_ns >= self.delivery_interval_ns
        ):
            self.published, self.last_drain_ns = False, request.time_ns
            self.drain()
        return acks  # type: ignore[return-value]

    def _timer_due(self) -> bool:
        return any((t.time_until_next_call() or 0) <= 0 for t in self.sim_timers)


# -- the run ------------------------------------------------------------------------------------
class _Graph(NamedTuple):
    executor: Any
    nodes: dict[str, Any]
    participants: list[SimParticipant]


def _write_config(out: Path, name: str, config: Any) -> None:
    mapping = config if isinstance(config, dict) else config_to_mapping(config)
    path = out / "config" / f"{name}.yaml"
    path.write_text(yaml.safe_dump(mapping, sort_keys=False), encoding="utf-8")


def _construct_while_spinning(executor: Any, factory: Any, timeout_s: float) -> Any:
    """Build a node in a helper thread while this thread spins (its driver's start-up talks
    to an emulator that answers from the executor); participants still join the collection."""
    result: dict[str, Any] = {}
    context = contextvars.copy_context()

    def build() -> None:
        try:
            result["node"] = context.run(factory)
        except LblError as err:
            result["error"] = err

    worker = threading.Thread(target=build, name="field-day-construct", daemon=True)
    worker.start()
    deadline = time.monotonic() + timeout_s
    while worker.is_alive():
        if time.monotonic() > deadline:
            raise SimulationError(f"a node did not start within {timeout_s} s")
        executor.spin_once(timeout_sec=0.01)
    if "error" in result:
        raise result["error"]
    return result["node"]


def _build_graph(day: FieldDay, out: Path) -> _Graph:
    """Every node of the day, in this process (call inside an rclpy context)."""
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

    from lbl_nodes.deck_box_emulator_node import DeckBoxEmulatorNode  # noqa: PLC0415
    from lbl_nodes.estimator_node import EstimatorNode  # noqa: PLC0415
    from lbl_nodes.glider_node import GliderNode  # noqa: PLC0415
    from lbl_nodes.gps_emulator_node import GpsEmulatorNode  # noqa: PLC0415
    from lbl_nodes.ranging_node import RangingNode  # noqa: PLC0415
    from lbl_nodes.recorder import RecorderNode  # noqa: PLC0415

    executor = SingleThreadedExecutor()
    nodes: dict[str, Any] = {}

    def add(name: str, node: Any, spun: bool) -> None:
        nodes[name] = node
        if spun:
            executor.add_node(node)

    estimator_yaml = out / "config" / "estimator_config.yaml"
    _write_config(out, "estimator_config", estimator_mapping(day))
    recorder = RecorderConfig(
        out_dir=str(out / "bag"),
        split_minutes=day.split_minutes,
        drain_quiet_s=0.05,
        flush_seconds=day.recorder_flush_s,
        diagnostics_period_s=day.diagnostics_period_s,
        configs=(f"estimator {estimator_yaml}",),  # the bag carries the day's estimator config
    )
    estimator = EstimatorNodeConfig(
        estimator_config=str(estimator_yaml),
        release_period_s=day.estimator_release_period_s,
        diagnostics_period_s=day.estimator_diagnostics_period_s,
    )
    glider = glider_config(day)
    gps_configs, deck_configs = buoy_configs(day)
    for name, config in [("recorder", recorder), ("estimator", estimator), ("glider", glider)]:
        _write_config(out, name, config)
    with collect_participants() as participants:
        add("recorder", RecorderNode(recorder), spun=True)
        add("estimator", EstimatorNode(estimator), spun=True)
        add("glider", GliderNode(glider, current=day.tide, sound_speed=day.sound_speed()), True)
        for gps, deck in zip(gps_configs, deck_configs, strict=True):
            node_id = gps.node_id
            add(f"gps_emulator_{node_id}", GpsEmulatorNode(gps), spun=False)
            add(f"deck_box_emulator_{node_id}", DeckBoxEmulatorNode(deck), spun=True)
            _write_config(out, f"gps_emulator_{node_id}", gps)
            _write_config(out, f"deck_box_emulator_{node_id}", deck)
        for node_id in (1, 2, 3):
            ranging = ranging_config(
                day,
                node_id,
                nodes[f"deck_box_emulator_{node_id}"].pty.slave_path,
                nodes[f"gps_emulator_{node_id}"].pty.slave_path,
            )
            _write_config(out, f"ranging_{node_id}", ranging)
            node = _construct_while_spinning(executor, lambda c=ranging: RangingNode(c), 30.0)
            add(f"ranging_{node_id}", node, spun=False)
    return _Graph(executor, nodes, participants)


class _Progress:
    """One carriage-return line on a stream, at most every ``interval_s`` of wall time."""

    def __init__(self, graph: _Graph, day: FieldDay, stream: TextIO, interval_s: float = 0.25):
        self.graph, self.day, self.stream, self.interval_s = graph, day, stream, interval_s
        self.wall_start = time.monotonic()
        self.last = -math.inf

    def line(self, time_ns: int) -> str:
        elapsed_s = ns_to_s(time_ns) - self.day.start_time_s
        counts = [self.graph.nodes[f"ranging_{i}"].state.counts for i in (1, 2, 3)]
        pings = sum(c.pings for c in counts)
        valid = sum(c.valid_replies for c in counts)
        state = self.graph.nodes["estimator"].filter.state
        where = "no fix yet" if state is None else f"N {state.x[0]:7.1f} E {state.x[1]:7.1f} m"
        wall_s = max(time.monotonic() - self.wall_start, 1e-9)
        return (
            f"{_hms(elapsed_s)} / {_hms(self.day.duration_s)}  pings {pings} (valid {valid})  "
            f"estimate {where}  {elapsed_s / wall_s:5.0f}x"
        )

    def update(self, time_ns: int, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self.last >= self.interval_s:
            self.last = now
            self.stream.write("\r" + self.line(time_ns) + "\x1b[K")
            self.stream.flush()


def _hms(seconds: float) -> str:
    whole = int(max(seconds, 0.0))
    return f"{whole // 3600:02d}:{whole % 3600 // 60:02d}:{whole % 60:02d}"


#: Services rclpy gives every node (parameters, type descriptions): discovery is OFF here, so
#: nobody can call them, and every executor wait checks each.
_NODE_SERVICE_SUFFIXES = (
    "/describe_parameters",
    "/get_parameters",
    "/get_parameter_types",
    "/list_parameters",
    "/set_parameters",
    "/set_parameters_atomically",
    "/get_type_description",
)


@contextlib.contextmanager
def _idle_entities_set_aside(nodes: list[Any]) -> Iterator[None]:
    """Take out of ``nodes``, while the simulation runs, what every executor wait would check
    in vain: the QoS event handlers (incompatible QoS / type warnings; this fixed graph is all
    matched before the first step; put back afterwards), and, for good, the wall-clock timers
    (READY announcements, the deck-box emulators' 20 ms poll that answers configuration
    commands while the ranging nodes start) and the parameter and type-description services."""
    from rclpy.clock_type import ClockType  # noqa: PLC0415
    from rclpy.event_handler import EventHandler  # noqa: PLC0415

    for node in nodes:
        for timer in list(node.timers):
            if timer.clock.clock_type == ClockType.STEADY_TIME:
                node.destroy_timer(timer)
        for service in list(node.services):
            if service.srv_name.endswith(_NODE_SERVICE_SUFFIXES):
                node.destroy_service(service)
    removed = [(n, w) for n in nodes for w in list(n.waitables) if isinstance(w, EventHandler)]
    for node, handler in removed:
        node.remove_waitable(handler)
    try:
        yield
    finally:
        for node, handler in removed:
            node.add_waitable(handler)


@contextlib.contextmanager
def _logging_to(path: Path) -> Iterator[TextIO]:
    """Python log records (of every logger that propagates to the root) go to ``path``, and
    not to stderr, meanwhile; yields the open file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as log:
        handler = logging.StreamHandler(log)
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root = logging.getLogger()
        root.addHandler(handler)
        try:
            yield log
        finally:
            root.removeHandler(handler)


@contextlib.contextmanager
def _node_output(out: Path) -> Iterator[None]:
    """What the nodes print (PTY, READY, TRACE) and log goes to OUT/logs/nodes.log."""
    with _logging_to(out / "logs" / "nodes.log") as log, contextlib.redirect_stdout(log):
        yield


def _close_graph(graph: _Graph) -> None:
    """Flush the estimator and the recorder, close the ports, destroy the nodes."""
    nodes, executor = graph.nodes, graph.executor
    order = ["estimator", "recorder"] + [n for n in nodes if n not in ("estimator", "recorder")]
    for name in order:
        nodes[name].close(executor)
        if name == "estimator":
            drain_executor(executor)  # its last outputs reach the recorder
    for node in nodes.values():
        if node in executor.get_nodes():
            executor.remove_node(node)
        node.destroy_node()


def _step_through(
    master: InProcessMaster, graph: _Graph, day: FieldDay, progress: TextIO | None
) -> tuple[int, float]:
    """Run every step of the day; the steps run and their wall time, s."""
    start_ns = s_to_ns(day.start_time_s)
    end_ns = start_ns + s_to_ns(day.duration_s)
    bar = _Progress(graph, day, progress) if progress is not None else None

    def before_step(time_ns: int) -> None:
        master.set_time(time_ns)
        if bar is not None:
            bar.update(time_ns)

    started = time.monotonic()
    names = [p.name for p in graph.participants]
    steps = run_steps(names, start_ns, end_ns, master.run_phase, before_step)
    master.drain()
    wall_s = time.monotonic() - started
    if bar is not None and progress is not None:
        bar.update(end_ns, force=True)
        progress.write("\n")
    return steps, wall_s


class GraphRun(NamedTuple):
    """What running the graph took: steps, executor drains, wall time (s) of the stepping and
    of each component (:attr:`InProcessMaster.wall_s`; the rest is the stepping itself)."""

    steps: int
    drains: int
    wall_s: float
    component_wall_s: dict[str, float]


def run_graph(day: FieldDay, out: Path, progress: TextIO | None = None) -> GraphRun:
    """Run the day's node graph in this process; the bag lands in ``out/bag``."""
    import rclpy  # noqa: PLC0415

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    rclpy.init(args=[_PROG, "--ros-args", "-p", "use_sim_time:=true"])
    start_ns = s_to_ns(day.start_time_s)
    try:
        with _node_output(out):
            graph = _build_graph(day, out)
            try:
                master = InProcessMaster(
                    graph.executor,
                    list(graph.nodes.values()),
                    graph.participants,
                    servers=[graph.nodes["glider"]],
                    delivery_interval_s=day.delivery_interval_s,
                )
                master.set_time(start_ns)
                master.hello(start_ns, timeout_s=30.0)
                with _idle_entities_set_aside(graph.executor.get_nodes()):
                    steps, wall_s = _step_through(master, graph, day, progress)
            finally:
                _close_graph(graph)
        return GraphRun(steps, master.drains, wall_s, dict(master.wall_s))
    finally:
        rclpy.try_shutdown()


# -- results ------------------------------------------------------------------------------------
def _estimator_rejections(bag: Path) -> dict[str, int]:
    """Rejections by reason in the estimator's last /diagnostics (node, preprocessing, filter)."""
    from lbl_nodes.bagfiles.read import decode, iter_messages, open_bag  # noqa: PLC0415
    from lbl_nodes.params import TOPICS  # noqa: PLC0415

    last: dict[str, int] = {}
    with open_bag(bag) as readers:
        for connection, log_ns, data in iter_messages(readers, {TOPICS["diagnostics"]}):
            for status in decode(connection, log_ns, data).status:
                if status.name == "estimator: track filter":
                    last = {
                        v.key.removeprefix("rejected_"): int(v.value)
                        for v in status.values
                        if v.key.startswith("rejected_")
                    }
    return last


def _rmse_m(
    recorded: Any, time_s: np.ndarray, north_m: np.ndarray, east_m: np.ndarray, deep: bool
) -> float | None:
    """RMS horizontal distance of a track to the truth, m; ``deep``: only while the glider is
    below :data:`DEEP_M` (its attitude depth), as the report evaluates its dives (Sec. 6)."""
    truth = recorded.truth
    if truth is None or time_s.size == 0:
        return None
    keep = (time_s >= truth.time_s[0]) & (time_s <= truth.time_s[-1])
    if deep and recorded.attitude:
        record_t = np.array([a.time_s for a in recorded.attitude])
        depth = np.interp(time_s, record_t, [a.depth_m for a in recorded.attitude])
        keep &= depth > DEEP_M
    if not keep.any():
        return None
    t = time_s[keep]
    d_north = north_m[keep] - np.interp(t, truth.time_s, truth.north_m)
    d_east = east_m[keep] - np.interp(t, truth.time_s, truth.east_m)
    return float(np.sqrt(np.mean(d_north**2 + d_east**2)))


def _rmses(recorded: Any, smoothed: Any) -> dict[str, float | None]:
    """RMSE of the live EKF (its poses) and of the RTS smoother, all day and below 20 m."""
    from lbl_estimator.types import StateIndex  # noqa: PLC0415

    north, east = smoothed.x[:, StateIndex.NORTH], smoothed.x[:, StateIndex.EAST]
    tracks = {"smoother": (smoothed.time_s, north, east)}
    if recorded.pose is not None:
        pose = recorded.pose
        tracks["ekf"] = (pose.time_s, pose.north_m, pose.east_m)
    figures: dict[str, float | None] = {"ekf": None, "smoother": None}
    figures |= {f"{name}_below_20m": None for name in figures}
    for name, track in tracks.items():
        figures[name] = _rmse_m(recorded, *track, deep=False)
        figures[f"{name}_below_20m"] = _rmse_m(recorded, *track, deep=True)
    return figures


def summarize(day: FieldDay, out: Path, run: GraphRun, wall_s: float) -> dict[str, Any]:
    """The day's figures from its bag (see the module docstring); also the smoother's RMSE."""
    from lbl_nodes.bagfiles.read import read_day  # noqa: PLC0415

    recorded = read_day(out / "bag")
    config = estimator_config_from_mapping(estimator_mapping(day))
    result = estimate(recorded.estimator_pings(), recorded.attitude, config, recorded.truth)
    interrogations = recorded.message_counts.get("/sim/interrogations", 0)
    return {
        "simulated_s": day.duration_s,
        "seed": day.seed,
        "glider": day.eng_path or "dive profile",
        "pings_sent": interrogations,
        "pings_measured": len(recorded.pings),
        "valid": sum(p.valid for p in recorded.pings),
        "rejected_by_node": dict(sorted(recorded.node_rejections().items())),
        "rejected_by_estimator": dict(sorted(_estimator_rejections(out / "bag").items())),
        "poses": len(recorded.pose.time_s) if recorded.pose is not None else 0,
        "rmse_m": _rmses(recorded, result.smoothed),
        "steps": run.steps,
        "executor_drains": run.drains,
        "graph_wall_s": run.wall_s,
        "component_wall_s": run.component_wall_s,
        "speedup_graph": day.duration_s / run.wall_s,
        "wall_s": wall_s,
        "speedup": day.duration_s / wall_s,
        "messages": recorded.message_counts,
    }


def _metres(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f} m"


def summary_text(summary: dict[str, Any]) -> str:
    """The one-screen summary."""
    rmse = summary["rmse_m"]
    lines = [
        f"field day: {_hms(summary['simulated_s'])} simulated, seed {summary['seed']}, "
        f"glider: {summary['glider']}",
        f"  pings sent       {summary['pings_sent']}  (measured {summary['pings_measured']}, "
        f"valid {summary['valid']})",
        "  rejected by node " + _reasons(summary["rejected_by_node"]),
        "  rejected by est. " + _reasons(summary["rejected_by_estimator"]),
        f"  poses            {summary['poses']}",
        f"  RMSE to truth    EKF (live) {_metres(rmse['ekf'])}, smoother "
        f"{_metres(rmse['smoother'])}; below 20 m: EKF {_metres(rmse['ekf_below_20m'])}, "
        f"smoother {_metres(rmse['smoother_below_20m'])}",
        f"  wall time        {summary['wall_s']:.1f} s ({summary['speedup']:.0f}x real time); "
        f"graph {summary['graph_wall_s']:.1f} s ({summary['speedup_graph']:.0f}x), "
        f"{summary['steps']} steps",
    ]
    return "\n".join(lines)


def _reasons(counts: dict[str, int]) -> str:
    return ", ".join(f"{reason} {count}" for reason, count in counts.items()) or "none"


def run_field_day(
    day: FieldDay, out: Path, *, progress: TextIO | None = None, report: bool = True
) -> dict[str, Any]:
    """Run the day into ``out`` (bag, report, summary.json; see the module docstring).

    Raises:
        LblError: a node could not start, the simulation got stuck, or the bag is unusable.
    """
    from lbl_nodes.report.html import write_report  # noqa: PLC0415

    started = time.monotonic()
    (out / "config").mkdir(parents=True, exist_ok=True)
    _write_config(out, "field_day", _day_mapping(day))
    run = run_graph(day, out, progress)
    with _logging_to(out / "logs" / "summary.log"):  # e.g. the EKF's first rejections
        if report:
            write_report(
                out / "bag", out / "report", out / "config" / "estimator_config.yaml", force=True
            )
        summary = summarize(day, out, run, time.monotonic() - started)
    summary["wall_s"] = time.monotonic() - started
    summary["speedup"] = day.duration_s / summary["wall_s"]
    (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def _day_mapping(day: FieldDay) -> dict[str, Any]:
    mapping = dataclasses.asdict(day)
    mapping["tide"] = dataclasses.asdict(day.tide)
    mapping["cast"] = {key: list(values) for key, values in day.cast._asdict().items()}
    return mapping


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="A simulated field day through the whole node graph, in one process.",
        epilog="Length: --dives N dive cycles of 50 min + 10 min at the surface (default 3); "
        "--hours H sets the length instead (the glider keeps diving). With --glider-log the "
        "day lasts as long as the record, or --hours if shorter. Errors: one line on stderr, "
        "exit status 2.",
    )
    parser.add_argument("--hours", type=float, default=None, help="simulated hours")
    parser.add_argument("--dives", type=int, default=3, help="dive cycles (3)")
    parser.add_argument("--glider-log", metavar="FILE.eng", help="fly a real Seaglider dive")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation (0)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR")
    parser.add_argument("--no-report", action="store_true", help="skip the HTML report")
    parser.add_argument(
        "--faults",
        metavar="FAULTS.yaml",
        help="inject the faults of FAULTS.yaml: delegates to the multi-process graph of "
        "'lbl launch sim --faults' (kill -9 needs separate processes), for --hours or "
        "--dives x 60 min; writes its outputs and fault table to DIR (no HTML report)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:  # noqa: PLR0911 (one return per outcome)
    """``lbl field-day``; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.hours is not None and not args.hours > 0:
        print(f"{_PROG}: --hours must be > 0", file=sys.stderr)
        return 2
    if args.dives < 1:
        print(f"{_PROG}: --dives must be >= 1", file=sys.stderr)
        return 2
    out: Path = args.out
    if out.exists() and any(out.iterdir()):
        if not args.force:
            print(f"{_PROG}: {out} exists and is not empty; use --force", file=sys.stderr)
            return 2
        shutil.rmtree(out)
    if args.faults is not None:
        from lbl_nodes.launcher import launch_sim  # noqa: PLC0415

        minutes = args.hours * 60.0 if args.hours is not None else args.dives * 60.0
        return launch_sim(minutes, out, args.seed, args.glider_log, args.faults)
    try:
        day = field_day_from_args(args.hours, args.dives, args.glider_log, args.seed)
        if args.hours is not None and args.glider_log is None and args.dives != 3:
            print(f"{_PROG}: --hours sets the length; --dives {args.dives} is ignored")
        summary = run_field_day(day, out, progress=sys.stderr, report=not args.no_report)
    except LblError as err:
        print(f"\n{_PROG}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\n{_PROG}: interrupted; the bag in {out / 'bag'} is closed", file=sys.stderr)
        return 130
    print(summary_text(summary))
    print(f"wrote {out / 'bag'}/, {out / 'report' / 'report.html'}, {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
