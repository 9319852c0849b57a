"""Room: harness. ``lbl field-day``'s run: the whole node graph of a day in one process.

The same node classes as ``lbl launch sim`` (3 GPS emulators, 3 deck-box emulators, 3 ranging
nodes, glider, estimator, recorder) run as real rclpy nodes in this process (DDS discovery OFF
unless set otherwise), the drivers and the emulators talking over real ptys. Instead of the DDS
step barrier an in-process master calls each participant's step handler directly, in phase
order (:func:`lbl_nodes.harness.master.run_steps`, the stepping core ``lbl launch sim`` uses
too), and jumps from event to event. Three of rclpy's C++ ``EventsExecutor`` (several times
cheaper a callback than the Python executors) run the nodes' callbacks: one the estimator's and
one the recorder's, both run only after a step in which something was published or a
simulated-time timer fell due; the third the glider's and the deck-box emulators', whose
deferred pings are the glider's service calls. The GPS emulators and the ranging nodes are on
none: they are only stepped. Time never waits for the wall clock; the same seed gives the
same measurements and estimates. Once the run starts the nodes have no parameter services,
type-description services or wall-clock timers (``ros2 param`` could not reach them anyway):
each would lengthen every executor wait. The master counts the wall time of each component
(``component_wall_s`` in ``summary.json``).

Outputs of :func:`run_field_day` in DIR: ``bag/split_NNNN/`` (rosbag2 MCAP, log time = header
stamps), ``glider/`` (the glider's dive files, written at each surfacing), ``report/report.html``
(:func:`lbl_nodes.report.html.write_report`, from the bag and ``glider/``), ``summary.json``
(:func:`lbl_nodes.report.field_day.evaluate_day` and the run's figures), ``config/`` (every
node's YAML and the estimator's), ``logs/nodes.log`` (what the nodes print and log),
``logs/summary.log`` (what the report and the summary's own estimate log, e.g. the EKF's first
rejection of each kind; ``lbl estimate`` prints these on stderr).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import rclpy
import yaml
from rclpy.clock_type import ClockType
from rclpy.event_handler import EventHandler
from rclpy.experimental import EventsExecutor
from rclpy.time import Time

from lbl_estimator.config import config_from_mapping as estimator_config_from_mapping
from lbl_estimator.errors import LblError
from lbl_nodes.bagfiles.glider_files import GliderFiles
from lbl_nodes.harness.day import (
    ESTIMATOR_FILE,
    GLIDER_FILES_DIR,
    IN_PROCESS,
    NODE_IDS,
    DayConfigs,
    RunSettings,
    estimator_mapping,
    node_configs,
    write_day_files,
)
from lbl_nodes.harness.master import run_steps
from lbl_nodes.harness.protocol import (
    DEFER,
    Ack,
    Phase,
    SimParticipant,
    SimulationError,
    StepRequest,
)
from lbl_nodes.harness.stepped_ranging import SteppedRanging
from lbl_nodes.nodes.estimator import EstimatorNode
from lbl_nodes.nodes.recorder import RecorderNode
from lbl_nodes.nodes.simulated.deck_box_emulator import DeckBoxEmulatorNode
from lbl_nodes.nodes.simulated.glider import GliderNode
from lbl_nodes.nodes.simulated.gps_emulator import GpsEmulatorNode
from lbl_nodes.params import SteppedRangingConfig, config_to_mapping
from lbl_nodes.report.field_day import evaluate_day, hms
from lbl_nodes.report.html import write_report
from lbl_nodes.runtime import ns_to_s, s_to_ns
from sim.scenario import FieldDay

__all__ = [
    "GraphRun",
    "InProcessMaster",
    "run_field_day",
    "run_graph",
]

_PROG = "lbl field-day"
#: Longest single wait for a deferred participant's callbacks, s (wall).
_SPIN_TIMEOUT_S = 0.1
#: Components of :attr:`InProcessMaster.wall_s` besides the participants (by kind).
_DEFERRED = "deferred pings (glider service)"
_DRAINS = "executor drains (estimator, recorder)"
_log = logging.getLogger(__name__)


# -- the in-process master ----------------------------------------------------------------------
def _component(participant: str) -> str:
    """A participant's kind: its name without the node number (``ranging_2`` -> ``ranging``)."""
    return re.sub(r"_\d+$", "", participant)


class InProcessMaster:
    """Steps participants that live in this process (see the module docstring).

    ``run_phase`` is the phase runner of :func:`~lbl_nodes.harness.master.run_steps`: it calls the
    handler of each participant that acts in the phase (its ``phases``; the step master keeps
    the others' last answers) in a fixed order. A deferred one is completed before the next is
    called, by spinning the ``deferred`` executor: an ``EventsExecutor`` with the deferred
    participants' nodes and the nodes whose services they call (the glider). It runs callbacks in
    the order their events were queued, and every event is queued in this thread, by the call
    that caused it (a request or reply written is delivered, and its callback queued, before the
    write returns; a done future queues its callbacks as tasks). So the pings run the same way
    every time; a reply another deck box's client reads is dropped at its take.

    After the last phase of a step the master drains the estimator (``estimated``) and the
    recorder (``recorded``) if a participant published or a simulated-time timer is due, and
    the last drain is ``delivery_interval_s`` (simulated) old (a due timer runs that much late at
    most: the estimator's queue release and its and the recorder's diagnostics). Setting their
    clocks queues a task on each executor that, when run, queues the due timers. Both are run
    first; what the participants publish is held and sent after that, in the order it was
    published: so each node's timers run before the messages, as a wait-set executor runs a
    node's timers first. Then the estimator runs its timers and ranges (its diagnostics release
    what is due first, so the order of its two timers, which the executor takes from a hash map,
    does not matter), and the recorder its timer and the messages: the participants', then the
    estimator's outputs. Delivery later than publication changes
    nothing recorded (log time = stamp) or estimated (the estimator holds its input
    ``latency_s``, 8 s, and sorts it), as long as the interval plus the longest gap between
    steps (1 s) stays below that latency (checked by :class:`FieldDay`).
    """

    def __init__(
        self,
        estimated: Any,
        recorded: Any,
        deferred: Any,
        participants: list[SimParticipant],
        *,
        delivery_interval_s: float = 0.0,
        ack_timeout_s: float = 10.0,
    ) -> None:

        self.estimated = estimated
        self.recorded = recorded
        self.deferred = deferred
        self.participants = participants
        self.ack_timeout_s = ack_timeout_s
        # Only the drained nodes read simulated time (their timers, stamps, latencies): each
        # participant is handed its step's time, its ROS clock is never read.
        drained_nodes = estimated.get_nodes() + recorded.get_nodes()
        self.clocks = [node.get_clock() for node in drained_nodes]
        self.sim_timers = [
            timer
            for node in drained_nodes
            for timer in node.timers
            if timer.clock.clock_type == ClockType.ROS_TIME
        ]
        #: What the participants published since the last drain: (publish, message); each
        #: message is built anew for its publish and not touched after. (Serializing it here
        #: would not do: ``serialize_message`` leaves the CDR padding bytes uninitialised.)
        self.held: list[tuple[Callable[[Any], None], Any]] = []
        self.delivery_interval_ns = s_to_ns(delivery_interval_s)
        self.last_drain_ns = -math.inf
        self.time_ns = 0  # the step being run (simulated, ns since the epoch)
        #: When a simulated-time timer falls due next (ns; -inf: now), as of the last drain: a
        #: timer's next call moves only when it runs, and time only moves forward.
        self.next_timer_ns = -math.inf
        self.drains = 0
        #: Wall time (s) of each component: participants by kind, deferred pings, drains.
        self.wall_s: dict[str, float] = defaultdict(float)
        #: phase -> (participant, its component) of those that act in it, in order
        self.acting = {
            phase: [
                (p, _component(p.name))
                for p in participants
                if phase == Phase.HELLO or phase in p.phases
            ]
            for phase in Phase
        }
        for participant in participants:
            for publisher in participant.node.publishers:
                self._watch(publisher)

    def _watch(self, publisher: Any) -> None:
        publish = publisher.publish

        def held(msg: Any) -> None:
            self.held.append((publish, msg))

        publisher.publish = held

    def set_time(self, time_ns: int) -> None:
        """The drained nodes' clocks read ``time_ns`` (simulated time, ns since the epoch)."""
        now = Time(nanoseconds=time_ns)
        for clock in self.clocks:
            clock.set_ros_time_override(now)

    def drain(self) -> None:
        """Send what the participants published and run the estimator's and the recorder's
        callbacks (see the class docstring), their clocks at the step's time (they read no
        other)."""
        started = time.perf_counter()
        self.drains += 1
        self.set_time(self.time_ns)
        for executor in (self.recorded, self.estimated):
            _settle(executor)  # the clock's jump: its due timers are queued, before the messages
        self.send_held()
        _settle(self.estimated)  # its due timers, then the ranges; its outputs are queued
        _settle(self.recorded)  # its timer, the participants' messages, the estimator's outputs
        self.next_timer_ns = self._next_timer_ns()
        self.wall_s[_DRAINS] += time.perf_counter() - started

    def send_held(self) -> None:
        """Publish what the participants published since the last drain, in that order."""
        held, self.held = self.held, []
        for publish, message in held:
            publish(message)

    def _next_timer_ns(self) -> float:
        """When the earliest simulated-time timer falls due (ns; -inf: one is cancelled, as
        such it counts as due at every step)."""
        untils = [timer.time_until_next_call() for timer in self.sim_timers]
        if None in untils:
            return -math.inf
        return self.time_ns + min(untils, default=math.inf)

    def spin_until(self, done: Any, what: str) -> None:
        """Run the deferred executor's callbacks until ``done()``; SimulationError after
        ``ack_timeout_s`` (wall)."""

        deadline = time.monotonic() + self.ack_timeout_s
        while not done():
            if time.monotonic() >= deadline:
                raise SimulationError(f"{what}: not done within {self.ack_timeout_s} s")
            self.deferred.spin_once(timeout_sec=_SPIN_TIMEOUT_S)

    def hello(self, start_ns: int, timeout_s: float) -> None:
        """Wait (spinning) until every participant is ready, then run the hello phase."""
        deadline = time.monotonic() + timeout_s
        while not all(p.ready() for p in self.participants):
            if time.monotonic() > deadline:
                late = [p.name for p in self.participants if not p.ready()]
                raise SimulationError(f"participants never ready: {', '.join(late)}")
            _spin_once((self.estimated, self.recorded, self.deferred), timeout_s=0.05)
        self.run_phase(StepRequest(start_ns, 0, Phase.HELLO, {}))

    def run_phase(self, request: StepRequest) -> dict[str, Ack]:
        """The answers to one phase of every participant that acts in it (see the class
        docstring)."""
        acks = {}
        self.time_ns = request.time_ns
        for participant, component in self.acting[request.phase]:
            started = time.perf_counter()
            answer = participant.handle(request)
            handled = time.perf_counter()
            self.wall_s[component] += handled - started
            if answer is DEFER:
                self.spin_until(
                    lambda p=participant: p.completed is not None,
                    f"{participant.name} at step {request.step} phase {request.phase.name}",
                )
                answer, participant.completed = participant.completed, None
                self.wall_s[_DEFERRED] += time.perf_counter() - handled
            acks[participant.name] = answer
        if (
            request.phase == Phase.DECK_BOX_READ
            and (self.held or request.time_ns >= self.next_timer_ns)
            and request.time_ns - self.last_drain_ns >= self.delivery_interval_ns
        ):
            self.last_drain_ns = request.time_ns
            self.drain()
        return acks  # type: ignore[return-value]


def _spin_once(executors: tuple[Any, ...], timeout_s: float) -> None:
    """Spin each of ``executors`` once, waiting up to ``timeout_s`` (wall) in all."""
    for executor in executors:
        executor.spin_once(timeout_sec=timeout_s / len(executors))


def _settle(executor: Any, timeout_s: float = 10.0) -> None:
    """Run what ``executor`` (an ``EventsExecutor``) has queued, e.g. the update after a node's
    timers or services were destroyed, which stops their callbacks: it runs its queue in order,
    so once a task queued last is done, so is everything queued before it. SimulationError
    after ``timeout_s`` (wall)."""
    marker = executor.create_task(lambda: None)
    executor.spin_until_future_complete(marker, timeout_sec=timeout_s)
    if not marker.done():
        raise SimulationError(f"the executor's queue did not run within {timeout_s} s")


# -- the run ------------------------------------------------------------------------------------
class _InProcessGraph(NamedTuple):
    estimated: Any  # EventsExecutor: the estimator
    recorded: Any  # EventsExecutor: the recorder
    deferred: Any  # EventsExecutor: the glider, the deck-box emulators
    nodes: dict[str, Any]
    participants: list[SimParticipant]


def _write_config(out: Path, name: str, config: Any) -> None:
    mapping = config if isinstance(config, dict) else config_to_mapping(config)
    path = out / "config" / f"{name}.yaml"
    path.write_text(yaml.safe_dump(mapping, sort_keys=False), encoding="utf-8")


def _construct_while_spinning(executors: tuple[Any, ...], factory: Any, timeout_s: float) -> Any:
    """Build a node in a helper thread while this thread spins ``executors`` (its driver's
    start-up talks to an emulator that answers from one)."""
    result: dict[str, Any] = {}

    def build() -> None:
        try:
            result["node"] = factory()
        except LblError as err:
            result["error"] = err

    worker = threading.Thread(target=build, name="field-day-construct", daemon=True)
    worker.start()
    deadline = time.monotonic() + timeout_s
    while worker.is_alive():
        if time.monotonic() > deadline:
            raise SimulationError(f"a node did not start within {timeout_s} s")
        _spin_once(executors, timeout_s=0.01)
    if "error" in result:
        raise result["error"]
    return result["node"]


def graph_configs(configs: DayConfigs, ptys: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Node name -> configuration of every node of the in-process graph of ``configs``; the
    ranging nodes' too once ``ptys`` (emulator name -> the path of its pty) is given."""
    return configs.named(ptys)


def _events_executor() -> Any:
    """rclpy's ``EventsExecutor``. Making one turns ``faulthandler`` on for ``sys.stderr``, which
    needs a file descriptor: under a redirect (or pytest's capture) it has none, the process's
    original stream has."""
    with contextlib.redirect_stderr(sys.__stderr__):
        return EventsExecutor()


def _build_graph(day: FieldDay, settings: RunSettings, out: Path) -> _InProcessGraph:
    """Every node of the day, in this process (call inside an rclpy context)."""
    estimated, recorded, deferred = _events_executor(), _events_executor(), _events_executor()
    nodes: dict[str, Any] = {}

    def add(name: str, node: Any, executor: Any) -> None:
        nodes[name] = node
        if executor is not None:
            executor.add_node(node)

    day_configs = node_configs(day, settings, out)
    write_day_files(day_configs, out)
    configs = graph_configs(day_configs)
    for name in ("recorder", "estimator", "glider"):
        _write_config(out, name, configs[name])
    participants: list[SimParticipant] = []
    add("recorder", RecorderNode(configs["recorder"]), recorded)
    add("estimator", EstimatorNode(configs["estimator"]), estimated)
    glider = GliderNode(
        configs["glider"], current=day.tide, sound_speed=day.sound_speed(), in_process=True
    )
    add("glider", glider, deferred)
    participants.append(glider.participant)
    for node_id in NODE_IDS:
        gps, deck = f"gps_emulator_{node_id}", f"deck_box_emulator_{node_id}"
        add(gps, GpsEmulatorNode(configs[gps], in_process=True), None)
        add(deck, DeckBoxEmulatorNode(configs[deck], in_process=True), deferred)
        participants += [nodes[gps].participant, nodes[deck].participant]
        _write_config(out, gps, configs[gps])
        _write_config(out, deck, configs[deck])
    ptys = {name: nodes[name].pty.slave_path for name in configs if "emulator" in name}
    configs = graph_configs(day_configs, ptys)
    for node_id in NODE_IDS:
        ranging = configs[f"ranging_{node_id}"]
        _write_config(out, f"ranging_{node_id}", ranging)
        stepped = _construct_while_spinning(
            (estimated, recorded, deferred),
            lambda c=ranging: SteppedRanging(c, SteppedRangingConfig(), in_process=True),
            30.0,
        )
        add(f"ranging_{node_id}", stepped.node, None)
        participants.append(stepped.participant)
    return _InProcessGraph(estimated, recorded, deferred, nodes, participants)


class _Progress:
    """One carriage-return line on a stream, at most every ``interval_s`` of wall time."""

    def __init__(
        self, graph: _InProcessGraph, day: FieldDay, stream: TextIO, interval_s: float = 0.25
    ):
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
            f"{hms(elapsed_s)} / {hms(self.day.duration_s)}  pings {pings} (valid {valid})  "
            f"estimate {where}  {elapsed_s / wall_s:5.0f}x"
        )

    def update(self, time_ns: int, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self.last >= self.interval_s:
            self.last = now
            self.stream.write("\r" + self.line(time_ns) + "\x1b[K")
            self.stream.flush()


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
    (the deck-box emulators' 20 ms poll that answers configuration
    commands while the ranging nodes start) and the parameter and type-description services."""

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
    """What the nodes print and log goes to OUT/logs/nodes.log."""
    with _logging_to(out / "logs" / "nodes.log") as log, contextlib.redirect_stdout(log):
        yield


def _close_graph(graph: _InProcessGraph) -> None:
    """Flush the estimator and the recorder, close the ports, destroy the nodes."""
    nodes = graph.nodes
    nodes["estimator"].close(graph.estimated)
    _settle(graph.estimated)  # what reached it last (a failed run's held messages)
    nodes["recorder"].close(graph.recorded)
    for name in [n for n in nodes if n not in ("estimator", "recorder")]:
        nodes[name].close(graph.estimated)
    for executor in (graph.estimated, graph.recorded, graph.deferred):
        executor.shutdown()  # lets go of its nodes' entities, which destroy_node then frees
    for node in nodes.values():
        node.destroy_node()


def _step_through(
    master: InProcessMaster, graph: _InProcessGraph, day: FieldDay, progress: TextIO | None
) -> tuple[int, float, float]:
    """Run every step of the day; the steps run, their wall time and the CPU time of this
    process (every thread: DDS's too) meanwhile, s."""
    start_ns = s_to_ns(day.start_time_s)
    end_ns = start_ns + s_to_ns(day.duration_s)
    bar = _Progress(graph, day, progress) if progress is not None else None

    def before_step(time_ns: int) -> None:
        if bar is not None:
            bar.update(time_ns)

    started, started_cpu = time.monotonic(), time.process_time()
    names = [p.name for p in graph.participants]
    steps = run_steps(names, start_ns, end_ns, master.run_phase, before_step)
    master.drain()
    wall_s, cpu_s = time.monotonic() - started, time.process_time() - started_cpu
    if bar is not None and progress is not None:
        bar.update(end_ns, force=True)
        progress.write("\n")
    return steps, wall_s, cpu_s


class GraphRun(NamedTuple):
    """What running the graph took: steps, executor drains, wall time (s) of the stepping and
    of each component (:attr:`InProcessMaster.wall_s`; the rest is the stepping itself), and
    the CPU time of the process during the stepping (s; on a loaded machine the wall time
    grows, the CPU time much less)."""

    steps: int
    drains: int
    wall_s: float
    component_wall_s: dict[str, float]
    cpu_s: float


def run_graph(
    day: FieldDay,
    out: Path,
    progress: TextIO | None = None,
    settings: RunSettings = IN_PROCESS,
) -> GraphRun:
    """Run the day's node graph in this process; the bag lands in ``out/bag``."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    rclpy.init(args=[_PROG, "--ros-args", "-p", "use_sim_time:=true"])
    start_ns = s_to_ns(day.start_time_s)
    try:
        with _node_output(out):
            graph = _build_graph(day, settings, out)
            master: InProcessMaster | None = None
            try:
                master = InProcessMaster(
                    graph.estimated,
                    graph.recorded,
                    graph.deferred,
                    graph.participants,
                    delivery_interval_s=settings.delivery_interval_s,
                )
                master.set_time(start_ns)
                master.hello(start_ns, timeout_s=30.0)
                executors = (graph.estimated, graph.recorded, graph.deferred)
                with _idle_entities_set_aside([n for e in executors for n in e.get_nodes()]):
                    _settle(graph.deferred)  # no deck-box poll timer fires in the stepping
                    steps, wall_s, cpu_s = _step_through(master, graph, day, progress)
            finally:
                if master is not None:  # what a failed run published still reaches the bag
                    master.send_held()
                _close_graph(graph)
        return GraphRun(steps, master.drains, wall_s, dict(master.wall_s), cpu_s)
    finally:
        rclpy.try_shutdown()


def _glider_files(day: FieldDay, out: Path) -> GliderFiles | None:
    """The glider's dive files the run wrote (OUT/glider/), as a field team gets them; None
    when its attitude was live or no dive surfaced."""
    folder = out / GLIDER_FILES_DIR
    if day.glider_live_attitude or not any(folder.glob("*.eng")):
        return None
    return GliderFiles((str(folder),))


def run_field_day(
    day: FieldDay,
    out: Path,
    *,
    progress: TextIO | None = None,
    report: bool = True,
    settings: RunSettings = IN_PROCESS,
) -> dict[str, Any]:
    """Run the day into ``out`` (bag, report, summary.json; see the module docstring).

    Raises:
        LblError: a node could not start, the simulation got stuck, or the bag is unusable.
    """
    started = time.monotonic()
    (out / "config").mkdir(parents=True, exist_ok=True)
    run = run_graph(day, out, progress, settings)
    glider = _glider_files(day, out)
    with _logging_to(out / "logs" / "summary.log"):  # e.g. the EKF's first rejections
        if report:
            config_path = out / "config" / ESTIMATOR_FILE
            write_report(out / "bag", out / "report", config_path, force=True, glider=glider)
        config = estimator_config_from_mapping(estimator_mapping(day))
        summary = evaluate_day(day, out / "bag", config, glider)
    wall_s = time.monotonic() - started
    summary |= {
        "steps": run.steps,
        "executor_drains": run.drains,
        "graph_wall_s": run.wall_s,
        "graph_cpu_s": run.cpu_s,
        "component_wall_s": run.component_wall_s,
        "speedup_graph": day.duration_s / run.wall_s,
        "wall_s": wall_s,
        "speedup": day.duration_s / wall_s,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary
