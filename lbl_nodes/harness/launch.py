"""Room: harness. ``lbl launch sim``: the whole simulated graph as separate processes on
loopback DDS.

:func:`launch_sim` starts, in this order, the recorder (waits until it is subscribed), the
estimator, 3 GPS emulators and 3 deck-box emulators (each sends the path of its pty), the
glider (the day's dive profile or Seaglider record, in its tide), the 3 ranging nodes (given
the pty paths) and last the step master (:mod:`lbl_nodes.harness.master`); each node says it
is ready once its publishers are matched. The processes talk to the launcher on their
coordination channel (:mod:`lbl_nodes.runtime`, parsed by :mod:`lbl_nodes.harness.channel`),
not on their output. At the end it stops the simulation participants,
then the estimator, then the recorder (SIGINT, in that order), and writes ``OUT/summary.json``
with the wall time and each process's CPU time. Outputs: ``OUT/bag/split_NNNN/`` (rosbag2
MCAP), ``OUT/logs/NAME.log``, ``OUT/config/NAME.yaml``. DDS:
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is set; the caller's ``ROS_DOMAIN_ID`` is kept.
With a faults file it injects faults on the simulated clock (:mod:`lbl_nodes.harness.faults`)
and writes ``OUT/faults.json`` and the table ``OUT/faults_table.txt`` (also printed).
:class:`ProcessGraph` holds the child processes; it is the fault injector's
:class:`~lbl_nodes.harness.faults.FaultTarget`.
"""

from __future__ import annotations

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
from collections.abc import Mapping, Sequence
from pathlib import Path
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
from lbl_nodes.runtime import NODE_MODULES, ChannelEvent, Matched, Pty, Ready
from sim.scenario import FieldDay

__all__ = ["ChildProcess", "ProcessGraph", "ProcessSpec", "launch_sim", "process_specs"]

#: A ranging node joins the simulation only once both subscribers of /lbl/ranges in the graph
#: (estimator, recorder) hear it, also one restarted mid-run, so no range is missed.
_STEPPED = SteppedRangingConfig(ready_subscribers=2)
_STEPPED_RANGING_MODULE = "lbl_nodes.harness.stepped_ranging"


@dataclasses.dataclass
class ChildProcess:
    """One child process of the graph and the events it sent on its coordination channel."""

    name: str
    popen: subprocess.Popen[str]
    events: list[ChannelEvent] = dataclasses.field(default_factory=list)
    ready: threading.Event = dataclasses.field(default_factory=threading.Event)
    changed: threading.Condition = dataclasses.field(default_factory=threading.Condition)
    rusage: Any = None
    returncode: int | None = None

    def pty(self) -> str | None:
        """The pty it opened (an emulator), or None before it said."""
        return next((e.path for e in self.events if isinstance(e, Pty)), None)

    def matched(self) -> int:
        """The publishers it last said it hears (the recorder; 0 before it said)."""
        counts = [e.publishers for e in self.events if isinstance(e, Matched)]
        return counts[-1] if counts else 0

    def cpu_s(self) -> float | None:
        """User + system CPU time, s (once reaped)."""
        if self.rusage is None:
            return None
        return float(self.rusage.ru_utime + self.rusage.ru_stime)


class ProcessGraph:
    """The child processes of one simulation run (started with :meth:`start`, each config
    written to ``OUT/config/NAME.yaml``, its output to ``OUT/logs/NAME.log``, its coordination
    channel's events, :mod:`lbl_nodes.harness.channel`, to ``OUT/logs/NAME.events.jsonl``)."""

    def __init__(self, out: Path, env: dict[str, str]) -> None:
        self.out = out
        self.env = env
        self.processes: dict[str, ChildProcess] = {}
        self._specs: dict[str, ProcessSpec] = {}
        self._killed: Counter[str] = Counter()
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "config").mkdir(parents=True, exist_ok=True)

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
            )
        finally:
            pipe.close_writer()
        process = ChildProcess(name, popen)
        self.processes[name] = process
        threading.Thread(target=self._log_output, args=(process,), daemon=True).start()
        threading.Thread(target=self._take_events, args=(process, pipe), daemon=True).start()
        return process

    def _log_output(self, process: ChildProcess) -> None:
        assert process.popen.stdout is not None
        with (self.out / "logs" / f"{process.name}.log").open("w", encoding="utf-8") as log:
            for line in process.popen.stdout:
                log.write(line)
                log.flush()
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
        """Wait until every process of ``names`` said it is ready (LblError if one exits or is
        late)."""
        deadline = time.monotonic() + timeout_s
        for name in names:
            process = self.processes[name]
            while not process.ready.wait(0.2):
                if process.popen.poll() is not None:
                    raise LblError(f"{name} exited before it was ready (see logs/{name}.log)")
                if time.monotonic() > deadline:
                    raise LblError(f"{name} not ready within {timeout_s} s")

    def reap(self, name: str, timeout_s: float) -> None:
        """Wait for one child (its resource usage kept); SIGKILL it after timeout_s."""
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
                process.popen.kill()
                deadline = math.inf
            with process.changed:
                process.changed.wait(0.05)

    def stop(self, names: list[str], timeout_s: float = 10.0) -> None:
        """SIGINT each process of ``names`` that runs, then reap them."""
        for name in names:
            if self.processes[name].popen.poll() is None:
                self.processes[name].popen.send_signal(signal.SIGINT)
        for name in names:
            self.reap(name, timeout_s)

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
) -> int:
    """Run ``day`` as the multi-process graph into ``out`` (with the faults of ``faults_path``;
    ``settings``: :func:`~lbl_nodes.harness.day.multi_process_settings` of the day); returns
    the exit status."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    out.mkdir(parents=True, exist_ok=True)
    graph = ProcessGraph(out, env)
    schedule = load_faults(faults_path) if faults_path is not None else ()
    configs = node_configs(day, settings or multi_process_settings(day), out)
    write_day_files(configs, out)
    specs = process_specs(configs, out, schedule)
    wall_start = time.monotonic()
    emulators = [f"{kind}_{i}" for kind in ("gps_emulator", "deck_box_emulator") for i in NODE_IDS]
    ranging = [f"ranging_{i}" for i in NODE_IDS]
    participants = [*emulators, "glider", *ranging]
    injector = _fault_injector(schedule, day.start_time_s, graph, participants=participants)
    status = 1
    try:
        graph.start("recorder", specs["recorder"])
        graph.wait_ready(["recorder"], 60.0)
        for name in ["estimator", *emulators, "glider"]:
            graph.start(name, specs[name])
        graph.wait_ready(["estimator", *emulators, "glider"], 90.0)
        ptys = {name: _pty_of(graph, name) for name in emulators}
        specs = process_specs(configs, out, schedule, ptys)
        for name in ranging:
            graph.start(name, specs[name])
        graph.wait_ready(ranging, 90.0)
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
        sim_wall_s = math.nan
    finally:
        running = [n for n in graph.processes if graph.processes[n].returncode is None]
        # 20 s: a GPS emulator once did not stop within 10 s (cause not found).
        graph.stop([n for n in running if n in participants or n == "sim_clock"], timeout_s=20.0)
        graph.stop([n for n in running if n == "estimator"])
        graph.stop([n for n in running if n == "recorder"], timeout_s=20.0)
        if injector is not None:
            injector.stop()
    summary = {
        "simulated_s": day.duration_s,
        "sim_wall_s": sim_wall_s,
        "total_wall_s": time.monotonic() - wall_start,
        "exit_codes": {n: p.returncode for n, p in graph.processes.items()},
        "cpu_s": {n: p.cpu_s() for n, p in graph.processes.items()},
        "ros_domain_id": env.get("ROS_DOMAIN_ID", "0"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2), "utf-8")
    if injector is not None:
        print(_fault_table(injector, out, specs["recorder"].config.split_minutes * 60.0))
    failed = {
        n: c
        for n, c in summary["exit_codes"].items()
        if c not in (0, None) and ".killed" not in n  # killed on purpose by the fault injector
    }
    if failed:
        print(f"lbl launch sim: processes failed: {failed}", file=sys.stderr)
        status = status or 1
    print(json.dumps(summary, indent=2))
    return status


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
