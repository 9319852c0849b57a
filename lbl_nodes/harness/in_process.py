"""Room: harness. ``lbl field-day``'s run: the node graph of a day stepped in one process.

The same node classes as ``lbl launch sim`` (3 GPS emulators, 3 deck-box emulators, 3 ranging
nodes, glider, estimator, recorder) run as real rclpy nodes, all but the estimator and the
recorder in this process (DDS discovery OFF unless set otherwise), the drivers and the
emulators talking over real ptys. Instead of the DDS step barrier an in-process master calls
each participant's step handler directly, in phase order
(:func:`lbl_nodes.harness.master.run_steps`, the stepping core ``lbl launch sim`` uses too),
and jumps from event to event. The estimator and the recorder, which nothing in the stepping
waits for, run in a second process (:mod:`lbl_nodes.harness.sinks`), on another core: the
master hands them what the participants published, after a step in which something was
published or a simulated-time timer fell due. rclpy's C++ ``EventsExecutor`` (several times
cheaper a callback than the Python executors) runs the glider's and the deck-box emulators'
callbacks, whose deferred pings are the glider's service calls. The GPS emulators and the
ranging nodes are on no executor: they are only stepped. Time never waits for the wall clock;
the same seed gives the same measurements and estimates. Once the run starts the nodes have no
parameter services, type-description services or wall-clock timers (``ros2 param`` could not
reach them anyway): each would lengthen every executor wait. The master counts the wall time of
each component (``component_wall_s`` in ``summary.json``).

Outputs of :func:`run_field_day` in DIR: ``bag/split_NNNN/`` (rosbag2 MCAP, log time = header
stamps), ``glider/`` (the glider's dive files, written at each surfacing), ``report/report.html``
(:func:`lbl_nodes.report.html.write_report`, from the bag and ``glider/``), ``summary.json``
(:func:`lbl_nodes.report.field_day.evaluate_day` and the run's figures), ``config/`` (every
node's YAML and the estimator's), ``logs/nodes.log`` (what the nodes print and log),
``logs/sinks.log`` (what the estimator and the recorder print and log), ``logs/summary.log``
(what the report and the summary's own estimate log, e.g. the EKF's first
rejection of each kind; ``lbl estimate`` prints these on stderr).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import threading
import time
from collections import defaultdict
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import rclpy
import yaml
from rclpy.clock_type import ClockType
from rclpy.event_handler import EventHandler
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions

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
from lbl_nodes.harness.sinks import SinkProcess, events_executor, settle
from lbl_nodes.harness.stepped_ranging import SteppedRanging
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
_DRAINS = "drains (handing over to the estimator and recorder)"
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

    After the last phase of a step the master drains (hands the estimator and the recorder,
    ``sinks``, the step's time and what the participants published since the last drain, in
    publication order; :func:`lbl_nodes.harness.sinks.drain`) if a participant published or a
    simulated-time timer is due, and the last drain is ``delivery_interval_s`` (simulated) old
    (a due timer runs that much late at most: the estimator's queue release and its and the
    recorder's diagnostics). Delivery later than publication changes nothing recorded (log
    time = stamp) or estimated (the estimator holds its input ``latency_s``, 8 s, and sorts it),
    as long as the interval plus the longest gap between steps (1 s) stays below that latency
    (checked by :class:`FieldDay`).
    """

    def __init__(
        self,
        sinks: SinkProcess,
        deferred: Any,
        participants: list[SimParticipant],
        start_ns: int,
        *,
        delivery_interval_s: float = 0.0,
        ack_timeout_s: float = 10.0,
    ) -> None:

        self.sinks = sinks
        self.deferred = deferred
        self.participants = participants
        self.ack_timeout_s = ack_timeout_s
        #: What the participants published since the last drain: (publisher, message); each
        #: message is built anew for its publish and not touched after.
        self.held: list[tuple[Any, Any]] = []
        self.delivery_interval_ns = s_to_ns(delivery_interval_s)
        self.last_drain_ns = -math.inf
        self.time_ns = 0  # the step being run (simulated, ns since the epoch)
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
        publishers = [(p.node.get_name(), pub) for p in participants for pub in p.node.publishers]
        for _, publisher in publishers:
            self._watch(publisher)
        sinks.stand_in(start_ns, publishers)

    def _watch(self, publisher: Any) -> None:
        def held(msg: Any) -> None:
            self.held.append((publisher, msg))

        publisher.publish = held

    def take_held(self) -> list[tuple[Any, bytes]]:
        """What the participants published since the last drain, serialized, in that order."""
        held, self.held = self.held, []
        return [(publisher, serialize_message(message)) for publisher, message in held]

    def drain(self) -> None:
        """Hand the estimator and the recorder the step's time and what the participants
        published (see the class docstring)."""
        started = time.perf_counter()
        self.drains += 1
        self.sinks.drain(self.time_ns, self.take_held())
        self.wall_s[_DRAINS] += time.perf_counter() - started

    def _timer_due(self, time_ns: int) -> bool:
        """Whether a simulated-time timer of the estimator or the recorder is due at
        ``time_ns`` (waits for them to finish the last drain)."""
        started = time.perf_counter()
        due = time_ns >= self.sinks.next_timer_ns()
        self.wall_s[_DRAINS] += time.perf_counter() - started
        return due

    def spin_until(self, done: Any, what: str) -> None:
        """Run the deferred executor's callbacks until ``done()``; SimulationError after
        ``ack_timeout_s`` (wall)."""

        deadline = time.monotonic() + self.ack_timeout_s
        while not done():
            if time.monotonic() >= deadline:
                raise SimulationError(f"{what}: not done within {self.ack_timeout_s} s")
            self.deferred.spin_once(timeout_sec=_SPIN_TIMEOUT_S)

    def hello(self, start_ns: int, timeout_s: float) -> None:
        """Wait (spinning) until every participant is ready and the estimator and the recorder
        hear them, then run the hello phase."""
        deadline = time.monotonic() + timeout_s
        while not all(p.ready() for p in self.participants):
            if time.monotonic() > deadline:
                late = [p.name for p in self.participants if not p.ready()]
                raise SimulationError(f"participants never ready: {', '.join(late)}")
            self.deferred.spin_once(timeout_sec=0.05)
        self.sinks.wait_ready()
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
            and request.time_ns - self.last_drain_ns >= self.delivery_interval_ns
            and (self.held or self._timer_due(request.time_ns))
        ):
            self.last_drain_ns = request.time_ns
            self.drain()
        return acks  # type: ignore[return-value]


# -- the run ------------------------------------------------------------------------------------
class _InProcessGraph(NamedTuple):
    sinks: SinkProcess  # the estimator and the recorder, in their process
    deferred: Any  # EventsExecutor: the glider, the deck-box emulators
    nodes: dict[str, Any]
    participants: list[SimParticipant]


def _write_config(out: Path, name: str, config: Any) -> None:
    mapping = config if isinstance(config, dict) else config_to_mapping(config)
    path = out / "config" / f"{name}.yaml"
    path.write_text(yaml.safe_dump(mapping, sort_keys=False), encoding="utf-8")


def _construct_while_spinning(executor: Any, factory: Any, timeout_s: float) -> Any:
    """Build a node in a helper thread while this thread spins ``executor`` (its driver's
    start-up talks to an emulator that answers from it)."""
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
        executor.spin_once(timeout_sec=0.01)
    if "error" in result:
        raise result["error"]
    return result["node"]


def graph_configs(configs: DayConfigs, ptys: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Node name -> configuration of every node of the in-process graph of ``configs``; the
    ranging nodes' too once ``ptys`` (emulator name -> the path of its pty) is given."""
    return configs.named(ptys)


def _build_graph(day: FieldDay, settings: RunSettings, out: Path) -> _InProcessGraph:
    """Every node of the day: the estimator and the recorder in their process (started first:
    its start-up overlaps the rest's), the others in this one (call inside an rclpy context)."""
    day_configs = node_configs(day, settings, out)
    write_day_files(day_configs, out)
    configs = graph_configs(day_configs)
    for name in ("recorder", "estimator", "glider"):
        _write_config(out, name, configs[name])
    sinks = SinkProcess(out)
    try:
        return _build_participants(day, day_configs, out, sinks)
    except BaseException:
        sinks.close()
        raise


def _build_participants(
    day: FieldDay, day_configs: DayConfigs, out: Path, sinks: SinkProcess
) -> _InProcessGraph:
    """The stepped nodes of the day, in this process, and the graph with ``sinks``."""
    deferred = events_executor()
    nodes: dict[str, Any] = {}

    def add(name: str, node: Any, executor: Any) -> None:
        nodes[name] = node
        if executor is not None:
            executor.add_node(node)

    configs = graph_configs(day_configs)
    participants: list[SimParticipant] = []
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
            deferred,
            lambda c=ranging: SteppedRanging(c, SteppedRangingConfig(), in_process=True),
            30.0,
        )
        add(f"ranging_{node_id}", stepped.node, None)
        participants.append(stepped.participant)
    return _InProcessGraph(sinks, deferred, nodes, participants)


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
        estimate = self.graph.sinks.estimate
        where = "no fix yet" if estimate is None else f"N {estimate[0]:7.1f} E {estimate[1]:7.1f} m"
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
    """Close the ports, destroy the nodes, stop the estimator's and recorder's process if it
    still runs."""
    for node in graph.nodes.values():
        node.close(graph.deferred)
    graph.deferred.shutdown()  # lets go of its nodes' entities, which destroy_node then frees
    for node in graph.nodes.values():
        node.destroy_node()
    graph.sinks.close()


def _step_through(
    master: InProcessMaster, graph: _InProcessGraph, day: FieldDay, progress: TextIO | None
) -> tuple[int, float, float]:
    """Run every step of the day, until the estimator and the recorder have taken the last
    drain; the steps run, their wall time and the CPU time of this process (every thread: DDS's
    too) and theirs meanwhile, s."""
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
    sinks_cpu_s = graph.sinks.wait_drained()
    wall_s, cpu_s = time.monotonic() - started, time.process_time() - started_cpu + sinks_cpu_s
    if bar is not None and progress is not None:
        bar.update(end_ns, force=True)
        progress.write("\n")
    return steps, wall_s, cpu_s


class GraphRun(NamedTuple):
    """What running the graph took: steps, executor drains, wall time (s) of the stepping and
    of each component (:attr:`InProcessMaster.wall_s`; the rest is the stepping itself), and
    the CPU time of both processes during the stepping (s; on a loaded machine the wall time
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
    # No rclpy signal handler: it would end the context at a Ctrl-C, and the nodes could not
    # close (the bag's last messages, the ports); Python's KeyboardInterrupt lets them.
    rclpy.init(
        args=[_PROG, "--ros-args", "-p", "use_sim_time:=true"],
        signal_handler_options=SignalHandlerOptions.NO,
    )
    start_ns = s_to_ns(day.start_time_s)
    try:
        with _node_output(out):
            graph = _build_graph(day, settings, out)
            master: InProcessMaster | None = None
            try:
                master = InProcessMaster(
                    graph.sinks,
                    graph.deferred,
                    graph.participants,
                    start_ns,
                    delivery_interval_s=settings.delivery_interval_s,
                )
                master.hello(start_ns, timeout_s=30.0)
                with _idle_entities_set_aside(graph.deferred.get_nodes()):
                    settle(graph.deferred)  # no deck-box poll timer fires in the stepping
                    steps, wall_s, cpu_s = _step_through(master, graph, day, progress)
                graph.sinks.finish(master.take_held())
            except BaseException:
                if master is not None:  # what a failed run published still reaches the bag
                    with contextlib.suppress(SimulationError):
                        graph.sinks.finish(master.take_held())
                raise
            finally:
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
