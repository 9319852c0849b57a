"""Room: harness. ``lbl launch sim``: the whole simulated graph as separate processes on
loopback DDS.

:func:`launch_sim` starts, in this order, the recorder (waits until it is subscribed), the
estimator, 3 GPS emulators and 3 deck-box emulators (each sends the path of its pty), the
glider (the day's dive profile or Seaglider record, in its tide), the 3 ranging nodes (given
the pty paths) and last the step master (:mod:`lbl_nodes.harness.master`); each node says it
is ready once its publishers are matched. The processes talk to the launcher on their
coordination channel (:mod:`lbl_nodes.runtime`, parsed by :mod:`lbl_nodes.harness.channel`),
not on their output. At the end it stops the simulation participants,
then the estimator, then the recorder (SIGINT, in that order; a node still running
``stop_timeout_s`` later gets SIGUSR1, which makes it write every thread's stack to its log,
then SIGKILL, and its log says so), and writes ``OUT/summary.json`` with the wall time and each
process's CPU time.

Supervision: the nodes run in a process group of their own, led by the watchdog
(:mod:`lbl_nodes.harness.watchdog`), so a Ctrl-C in the terminal reaches the launcher only and
the nodes stop in order; SIGTERM does the same as SIGINT; if the launcher dies without
stopping them (SIGKILL), the watchdog sees its pipe close and ends the group. A node that exits
while the launcher waits for the graph to be ready is reported at once with its log's last
lines. Outputs: ``OUT/bag/split_NNNN/`` (rosbag2
MCAP), ``OUT/logs/NAME.log``, ``OUT/config/NAME.yaml``. DDS:
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is set; the caller's ``ROS_DOMAIN_ID`` is kept.
With a faults file it injects faults on the simulated clock (:mod:`lbl_nodes.harness.faults`)
and writes ``OUT/faults.json`` and the table ``OUT/faults_table.txt`` (also printed).
:class:`ProcessGraph` holds the child processes; it is the fault injector's
:class:`~lbl_nodes.harness.faults.FaultTarget`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import Any, NamedTuple

import yaml

from lbl_estimator.errors import LblError
from lbl_nodes.harness.channel import ChannelError, ChannelPipe, parse_event
from lbl_nodes.harness.day import (
    DAY_FILE,
    NODE_IDS,
    DayConfigs,
    RunSettings,
    multi_process_settings,
    node_configs,
    write_day_files,
)
from lbl_nodes.harness.faults import (
    Fault,
    FaultInjector,
    analyse_run,
    apply_to_configs,
    format_table,
    load_faults,
)
from lbl_nodes.params import SimClockConfig, SteppedRangingConfig, config_to_mapping
from lbl_nodes.runtime import NODE_MODULES, ChannelEvent, Closed, Matched, Pty, Ready
from sim.scenario import FieldDay

__all__ = [
    "STOP_TIMEOUT_S",
    "ChildProcess",
    "ProcessGraph",
    "ProcessSpec",
    "launch_sim",
    "process_specs",
]

#: Default wall time a node has to stop after SIGINT before it gets SIGKILL, s (a GPS emulator
#: once took more than 10 s; cause not found).
STOP_TIMEOUT_S = 20.0
#: Wall time a node has to write its stacks after SIGUSR1, before SIGKILL, s.
_STACK_DUMP_S = 1.0
_WATCHDOG = (sys.executable, "-m", "lbl_nodes.harness.watchdog")
#: Lines of a node's log shown when it fails to start.
_LOG_TAIL_LINES = 8
#: Lines of a stuck node's log (its threads' stacks) printed before it is killed.
_STUCK_LOG_TAIL_LINES = 60

#: A ranging node joins the simulation only once both subscribers of /lbl/ranges in the graph
#: (estimator, recorder) hear it, also one restarted mid-run, so no range is missed.
_STEPPED = SteppedRangingConfig(ready_subscribers=2)
_STEPPED_RANGING_MODULE = "lbl_nodes.harness.stepped_ranging"


@dataclasses.dataclass
class ChildProcess:
    """One child process of the graph and the events it sent on its coordination channel."""

    name: str
    popen: subprocess.Popen[str]
    log_path: Path
    events: list[ChannelEvent] = dataclasses.field(default_factory=list)
    ready: threading.Event = dataclasses.field(default_factory=threading.Event)
    changed: threading.Condition = dataclasses.field(default_factory=threading.Condition)
    rusage: Any = None
    returncode: int | None = None
    output_done: threading.Event = dataclasses.field(default_factory=threading.Event)

    def pty(self) -> str | None:
        """The pty it opened (an emulator), or None before it said."""
        return next((e.path for e in self.events if isinstance(e, Pty)), None)

    def closed_code(self) -> int | None:
        """The exit status it said it closed with (:class:`Closed`), or None before it said."""
        return next((e.exit_code for e in self.events if isinstance(e, Closed)), None)

    def stalled_in_teardown(self) -> bool:
        """It closed with status 0 and then ended otherwise: its middleware's teardown did not
        finish (see :func:`lbl_nodes.runtime.bounded_teardown`), after its work was done."""
        return self.closed_code() == 0 and self.returncode not in (0, None)

    def matched(self) -> int:
        """The publishers it last said it hears (the recorder; 0 before it said)."""
        counts = [e.publishers for e in self.events if isinstance(e, Matched)]
        return counts[-1] if counts else 0

    def cpu_s(self) -> float | None:
        """User + system CPU time, s (once reaped)."""
        if self.rusage is None:
            return None
        return float(self.rusage.ru_utime + self.rusage.ru_stime)

    def log_tail(self, lines: int = _LOG_TAIL_LINES) -> str:
        """The last ``lines`` lines of its log (once its output ended, or after 2 s)."""
        self.output_done.wait(2.0)
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError as err:
            return f"(no log: {err.strerror})"
        return "\n".join(text.splitlines()[-lines:]) or "(its log is empty)"

    def note(self, text: str) -> None:
        """Append a line of the launcher's to its log (after its own output)."""
        self.output_done.wait(2.0)
        with self.log_path.open("a", encoding="utf-8") as log:
            log.write(f"[lbl launch sim] {text}\n")


class ProcessGraph:
    """The child processes of one simulation run (started with :meth:`start`, each config
    written to ``OUT/config/NAME.yaml``, its output to ``OUT/logs/NAME.log``, its coordination
    channel's events, :mod:`lbl_nodes.harness.channel`, to ``OUT/logs/NAME.events.jsonl``), in
    the process group of the watchdog (:mod:`lbl_nodes.harness.watchdog`), which it starts
    first; :meth:`close` ends the watchdog."""

    def __init__(
        self, out: Path, env: dict[str, str], stop_timeout_s: float = STOP_TIMEOUT_S
    ) -> None:
        self.out = out
        self.env = env
        self.stop_timeout_s = stop_timeout_s
        self.processes: dict[str, ChildProcess] = {}
        self._specs: dict[str, ProcessSpec] = {}
        self._killed: Counter[str] = Counter()
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "config").mkdir(parents=True, exist_ok=True)
        with (out / "logs" / "watchdog.log").open("w", encoding="utf-8") as log:
            self._watchdog = subprocess.Popen(
                [*_WATCHDOG, "--stop-timeout", f"{stop_timeout_s:g}"],
                env=env,
                stdin=subprocess.PIPE,
                stdout=log,
                stderr=subprocess.STDOUT,
                process_group=0,
            )
        #: The process group of the nodes (the watchdog leads it).
        self.pgid = self._watchdog.pid

    def close(self) -> None:
        """End the watchdog (it ends whatever of the group still runs first)."""
        if self._watchdog.stdin is not None:
            self._watchdog.stdin.close()
        try:
            self._watchdog.wait(self.stop_timeout_s + 10.0)
        except subprocess.TimeoutExpired:
            self._watchdog.kill()
            self._watchdog.wait()

    def start(self, name: str, spec: ProcessSpec) -> ChildProcess:
        """Start node ``name`` as ``spec`` says (its configuration in ``OUT/config/NAME.yaml``)."""
        self._specs[name] = spec
        path = self.out / "config" / f"{name}.yaml"
        path.write_text(yaml.safe_dump(config_to_mapping(spec.config), sort_keys=False), "utf-8")
        module = NODE_MODULES[spec.kind] if spec.stepped is None else _STEPPED_RANGING_MODULE
        command = [sys.executable, "-m", module, "--config", str(path)]
        if spec.stepped is not None:
            stepped = self.out / "config" / f"stepped_{name}.yaml"
            mapping = config_to_mapping(spec.stepped)
            stepped.write_text(yaml.safe_dump(mapping, sort_keys=False), "utf-8")
            command += ["--stepped", str(stepped)]
        if spec.day_file is not None:
            command += ["--day", spec.day_file]
        if spec.sim_time:
            command += ["--ros-args", "-p", "use_sim_time:=true"]
        pipe = ChannelPipe()
        try:
            popen = subprocess.Popen(
                command,
                env=pipe.env(self.env),
                pass_fds=pipe.pass_fds,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                process_group=self.pgid,
            )
        finally:
            pipe.close_writer()
        process = ChildProcess(name, popen, self.out / "logs" / f"{name}.log")
        self.processes[name] = process
        threading.Thread(target=self._log_output, args=(process,), daemon=True).start()
        threading.Thread(target=self._take_events, args=(process, pipe), daemon=True).start()
        return process

    def _log_output(self, process: ChildProcess) -> None:
        assert process.popen.stdout is not None
        with process.log_path.open("w", encoding="utf-8") as log:
            for line in process.popen.stdout:
                log.write(line)
                log.flush()
        process.output_done.set()
        with process.changed:
            process.changed.notify_all()

    def _take_events(self, process: ChildProcess, pipe: ChannelPipe) -> None:
        path = self.out / "logs" / f"{process.name}.events.jsonl"
        with pipe.reader() as channel, path.open("w", encoding="utf-8") as kept:
            for line in channel:
                kept.write(line)
                kept.flush()
                try:
                    event = parse_event(line)
                except ChannelError as err:
                    print(f"lbl launch sim: {process.name}: {err}", file=sys.stderr)
                    continue
                with process.changed:
                    process.events.append(event)
                    if isinstance(event, Ready):
                        process.ready.set()
                    process.changed.notify_all()

    def wait_ready(self, names: list[str], timeout_s: float) -> None:
        """Wait until every process of ``names`` said it is ready.

        Raises:
            LblError: at once when one of them, or a node started before, exits (with the last
                lines of its log); or when one is not ready within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while not all(self.processes[name].ready.is_set() for name in names):
            for name, process in self.processes.items():
                if ".killed" not in name and process.popen.poll() is not None:
                    status = process.popen.returncode
                    raise LblError(
                        f"{name} exited (status {status}) before the graph was ready; the end "
                        f"of logs/{name}.log:\n{process.log_tail()}"
                    )
            if time.monotonic() > deadline:
                late = [name for name in names if not self.processes[name].ready.is_set()]
                raise LblError(f"{', '.join(late)} not ready within {timeout_s:g} s")
            self.processes[names[0]].ready.wait(0.1)

    def reap(self, name: str, timeout_s: float) -> None:
        """Wait for one child (its resource usage kept); after ``timeout_s`` have it write its
        stacks to its log (SIGUSR1), then SIGKILL it, and say so in its log."""
        process = self.processes[name]
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                pid, status, rusage = os.wait4(process.popen.pid, os.WNOHANG)
            except ChildProcessError:  # already reaped by Popen.poll(): no resource usage
                process.returncode = process.popen.returncode
                return
            if pid:
                process.rusage = rusage
                process.returncode = os.waitstatus_to_exitcode(status)
                process.popen.returncode = process.returncode
                return
            if time.monotonic() > deadline:
                self._kill_stuck(process, timeout_s)
                deadline = math.inf
            with process.changed:
                process.changed.wait(0.05)

    def _kill_stuck(self, process: ChildProcess, waited_s: float) -> None:
        """SIGUSR1 (the node writes every thread's stack to its log), then SIGKILL."""
        with contextlib.suppress(ProcessLookupError):
            process.popen.send_signal(signal.SIGUSR1)
        try:
            process.popen.wait(_STACK_DUMP_S)  # a node without the handler ends here
            ending = "it ended then"
        except subprocess.TimeoutExpired:
            process.popen.kill()
            ending = "sent SIGKILL"
        reason = (
            f"{process.name} did not stop within {waited_s:g} s of SIGINT (the stop timeout); "
            f"SIGUSR1 had it write its threads' stacks to its log; {ending}"
        )
        print(
            f"lbl launch sim: {reason}; the end of logs/{process.name}.log:\n"
            f"{process.log_tail(_STUCK_LOG_TAIL_LINES)}",
            file=sys.stderr,
        )
        process.note(reason)

    def stop(self, names: list[str], timeout_s: float | None = None) -> None:
        """SIGINT each process of ``names`` that runs, then reap them (SIGKILL after
        ``timeout_s``, default the graph's stop timeout)."""
        for name in names:
            if self.processes[name].popen.poll() is None:
                self.processes[name].popen.send_signal(signal.SIGINT)
        for name in names:
            self.reap(name, self.stop_timeout_s if timeout_s is None else timeout_s)

    # -- the fault injector's target ------------------------------------------------------------
    def running(self, name: str) -> bool:
        """Whether process ``name`` runs."""
        process = self.processes.get(name)
        return process is not None and process.popen.poll() is None

    def kill(self, name: str) -> int:
        """SIGKILL ``name``, reap it and keep it (and its log) as ``NAME.killedK``; the
        publishers it last reported matched."""
        process = self.processes[name]
        matched = self.matched(name)
        process.popen.send_signal(signal.SIGKILL)
        self.reap(name, 10.0)
        self._killed[name] += 1
        renamed = f"{name}.killed{self._killed[name]}"
        self.processes[renamed] = self.processes.pop(name)
        logs = self.out / "logs"
        for suffix in (".log", ".events.jsonl"):
            os.replace(logs / f"{name}{suffix}", logs / f"{renamed}{suffix}")
        return matched

    def restart(self, name: str, timeout_s: float) -> None:
        """Start ``name`` again with the configuration it was first started with; return once
        it is ready."""
        self.start(name, self._specs[name])
        self.wait_ready([name], timeout_s)

    def matched(self, name: str) -> int:
        """The publishers ``name`` last said it hears (0 before it said)."""
        return self.processes[name].matched()

    def wait_changed(self, name: str, timeout_s: float) -> None:
        """Wait until ``name`` sends an event, or ``timeout_s`` passed."""
        process = self.processes[name]
        with process.changed:
            process.changed.wait(timeout_s)


class ProcessSpec(NamedTuple):
    """How the launcher starts one node of the graph: node ``kind``
    (:data:`~lbl_nodes.runtime.NODE_MODULES`) with ``config``, on simulated time
    (``use_sim_time``) or not, for the glider the day's file (its tide and cast), for a ranging
    node the harness's part that keeps it in step (:mod:`lbl_nodes.harness.stepped_ranging`)."""

    kind: str
    config: Any
    sim_time: bool = False
    day_file: str | None = None
    stepped: SteppedRangingConfig | None = None


def process_specs(
    configs: DayConfigs,
    out: Path,
    faults: Sequence[Fault] = (),
    ptys: Mapping[str, str] | None = None,
) -> dict[str, ProcessSpec]:
    """Node name -> how to start it, for every node of the multi-process graph of ``configs``
    (the day's configurations, with ``faults`` applied); the ranging nodes' once ``ptys``
    (emulator name -> the path it printed) is given."""
    named = configs.named(ptys)
    if faults:
        named = apply_to_configs(named, faults, out, configs.day.start_time_s)
    specs = {}
    for name, config in named.items():
        kind = re.sub(r"_\d+$", "", name)
        specs[name] = ProcessSpec(
            kind,
            config,
            sim_time=kind in ("estimator", "recorder"),
            day_file=str(out / "config" / DAY_FILE) if kind == "glider" else None,
            stepped=_STEPPED if kind == "ranging" else None,
        )
    return specs


def launch_sim(
    day: FieldDay,
    out: Path,
    faults_path: str | None = None,
    settings: RunSettings | None = None,
    stop_timeout_s: float = STOP_TIMEOUT_S,
) -> int:
    """Run ``day`` as the multi-process graph into ``out`` (with the faults of ``faults_path``;
    ``settings``: :func:`~lbl_nodes.harness.day.multi_process_settings` of the day; a node
    still running ``stop_timeout_s`` after SIGINT gets SIGKILL); returns the exit status (128 +
    the signal's number when SIGINT or SIGTERM stopped it)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    out.mkdir(parents=True, exist_ok=True)
    schedule = load_faults(faults_path) if faults_path is not None else ()
    configs = node_configs(day, settings or multi_process_settings(day), out)
    write_day_files(configs, out)
    graph = ProcessGraph(out, env, stop_timeout_s)
    wall_start = time.monotonic()
    emulators = [f"{kind}_{i}" for kind in ("gps_emulator", "deck_box_emulator") for i in NODE_IDS]
    ranging = [f"ranging_{i}" for i in NODE_IDS]
    participants = [*emulators, "glider", *ranging]
    injector = _fault_injector(schedule, day.start_time_s, graph, participants=participants)
    status = 1
    sim_wall_s = math.nan
    try:
        with _stopped_by_signals():
            _start_nodes(graph, configs, schedule, emulators, ranging)
            clock_config = SimClockConfig(
                participants=tuple(participants),
                start_time_s=day.start_time_s,
                duration_s=day.duration_s,
                ack_timeout_s=6.0 if injector else SimClockConfig.ack_timeout_s,
            )
            sim_started = time.monotonic()
            graph.start("sim_clock", ProcessSpec("sim_clock", clock_config))
            graph.reap("sim_clock", math.inf)
            sim_wall_s = time.monotonic() - sim_started
            status = graph.processes["sim_clock"].returncode or 0
    except LblError as err:
        print(f"lbl launch sim: {err}", file=sys.stderr)
    except _Stopped as stopped:
        print(f"lbl launch sim: {stopped}; stopping the nodes", file=sys.stderr)
        status = 128 + stopped.signum
    finally:
        with _signals_ignored():
            running = [n for n in graph.processes if graph.processes[n].returncode is None]
            graph.stop([n for n in running if n in participants or n == "sim_clock"])
            graph.stop([n for n in running if n == "estimator"])
            graph.stop([n for n in running if n == "recorder"])
            if injector is not None:
                injector.stop()
            graph.close()
    stalled, failed = _stalled_and_failed(graph)
    exit_codes = {n: p.returncode for n, p in graph.processes.items()}
    summary = {
        "simulated_s": day.duration_s,
        "sim_wall_s": sim_wall_s,
        "total_wall_s": time.monotonic() - wall_start,
        "exit_codes": exit_codes,
        "teardown_stalled": stalled,
        "cpu_s": {n: p.cpu_s() for n, p in graph.processes.items()},
        "ros_domain_id": env.get("ROS_DOMAIN_ID", "0"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2), "utf-8")
    if injector is not None:
        recorder = process_specs(configs, out, schedule)["recorder"].config
        print(_fault_table(injector, out, recorder.split_minutes * 60.0))
    if failed:
        print(f"lbl launch sim: processes failed: {failed}", file=sys.stderr)
        status = status or 1
    print(json.dumps(summary, indent=2))
    return status


def _stalled_and_failed(graph: ProcessGraph) -> tuple[list[str], dict[str, int]]:
    """The processes that closed and then stalled in the middleware's teardown (each said in one
    line; not failures: their work was done), and those that failed: a non-zero exit but these
    and those the fault injector killed on purpose."""
    stalled = [name for name, process in graph.processes.items() if process.stalled_in_teardown()]
    for name in stalled:
        print(
            f"lbl launch sim: {name} closed, then the middleware's teardown did not finish (exit "
            f"{graph.processes[name].returncode}); its threads' stacks are in logs/{name}.log",
            file=sys.stderr,
        )
    failed = {
        name: process.returncode
        for name, process in graph.processes.items()
        if process.returncode and ".killed" not in name and name not in stalled
    }
    return stalled, failed


def _start_nodes(
    graph: ProcessGraph,
    configs: DayConfigs,
    schedule: Sequence[Fault],
    emulators: list[str],
    ranging: list[str],
) -> None:
    """Start every node but the step master, in order, each group once the one before is
    ready (the ranging nodes once the emulators said their ptys)."""
    specs = process_specs(configs, graph.out, schedule)
    graph.start("recorder", specs["recorder"])
    graph.wait_ready(["recorder"], 60.0)
    for name in ["estimator", *emulators, "glider"]:
        graph.start(name, specs[name])
    graph.wait_ready(["estimator", *emulators, "glider"], 90.0)
    ptys = {name: _pty_of(graph, name) for name in emulators}
    specs = process_specs(configs, graph.out, schedule, ptys)
    for name in ranging:
        graph.start(name, specs[name])
    graph.wait_ready(ranging, 90.0)


class _Stopped(Exception):  # noqa: N818 (not an error: the user stopped the run)
    """SIGINT or SIGTERM arrived."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


def _raise_stopped(signum: int, _frame: FrameType | None) -> None:
    raise _Stopped(signum)


@contextlib.contextmanager
def _stopped_by_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`_Stopped` inside (in the main thread; elsewhere
    nothing changes)."""
    with _signal_handlers(_raise_stopped):
        yield


@contextlib.contextmanager
def _signals_ignored() -> Iterator[None]:
    """SIGINT and SIGTERM do not interrupt the teardown inside (main thread only)."""
    with _signal_handlers(signal.SIG_IGN):
        yield


@contextlib.contextmanager
def _signal_handlers(handler: Any) -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, handler) for signum in _STOP_SIGNALS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _fault_injector(
    schedule: Sequence[Fault], start_s: float, graph: ProcessGraph, *, participants: list[str]
) -> FaultInjector | None:
    """The running fault injector of ``schedule`` (joined the participants), or None without
    faults."""
    if not schedule:
        return None
    injector = FaultInjector(schedule, start_s, graph)
    participants.append(injector.participant)
    injector.run_in_thread()
    return injector


def _fault_table(injector: FaultInjector, out: Path, split_s: float) -> str:
    """Save what the injector did (``OUT/faults.json``), check the run and return the table
    (also saved as ``OUT/faults_table.txt``)."""
    injector.write(out / "faults.json")
    table = format_table(analyse_run(out, injector.start_s, split_s))
    (out / "faults_table.txt").write_text(table + "\n", encoding="utf-8")
    return table


def _pty_of(graph: ProcessGraph, name: str) -> str:
    path = graph.processes[name].pty()
    if path is None:
        raise LblError(f"{name} sent no pty before it was ready")
    return path
