"""Start nodes: ``lbl node NAME --config F`` (one node, e.g. on a field laptop) and
``lbl launch sim`` (the whole simulated graph as separate processes on loopback DDS).

Every node runs through :func:`run_node`: its YAML is read into the node's config dataclass,
each key is declared as a ROS parameter with its description (``--ros-args -p key:=value``
overrides the file), SIGINT/SIGTERM end the spin loop, and the node's ``close()`` flushes its
outputs before the context shuts down.

``lbl launch sim [--minutes M] [--out DIR] [--seed S] [--eng DIVE.eng]`` starts, in this
order, the recorder (waits until it is subscribed), the estimator, 3 GPS emulators and 3
deck-box emulators (each prints the path of its pty), the glider (a dive profile, or the real
Seaglider dive of ``--eng``), the 3 ranging nodes (given the pty paths) and last the step
master (lbl_nodes.harness.protocol); each node prints ``READY`` once its publishers are matched.
At the end it stops the simulation participants, then the estimator, then the recorder (SIGINT,
in that order), and writes ``OUT/summary.json`` with the wall time and each process's CPU time.
Outputs: ``OUT/bag/split_NNNN/`` (rosbag2 MCAP), ``OUT/logs/NAME.log``, ``OUT/config/NAME.yaml``.
DDS: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is set; the caller's ``ROS_DOMAIN_ID`` is kept.
``--faults FAULTS.yaml`` injects faults on the simulated clock (:mod:`lbl_nodes.faults`) and
writes ``OUT/faults.json`` and the table ``OUT/faults_table.txt`` (also printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from lbl_estimator.errors import LblError
from lbl_nodes.params import (
    DeckBoxEmulatorConfig,
    EstimatorNodeConfig,
    GliderNodeConfig,
    GpsEmulatorConfig,
    RangingNodeConfig,
    RecorderConfig,
    SimClockConfig,
    config_to_mapping,
)
from lbl_nodes.runtime import NODE_MODULES, node_main
from lbl_nodes.topics import DEFAULT_SIM_START_S

__all__ = ["launch_sim", "main"]


# -- the simulated graph ------------------------------------------------------------------------
#: Node anchors (north, east) m around the array origin: an equilateral triangle of 1 km radius.
ANCHORS_NE = ((1000.0, 0.0), (-500.0, 866.0254), (-500.0, -866.0254))
#: Subscribers of /lbl/ranges in the graph (estimator, recorder): a ranging node, also one
#: restarted mid-run, joins the simulation only once both hear it, so no range is missed.
_RANGE_SUBSCRIBERS = 2


@dataclasses.dataclass
class _Process:
    name: str
    popen: subprocess.Popen[str]
    lines: list[str] = dataclasses.field(default_factory=list)
    ready: threading.Event = dataclasses.field(default_factory=threading.Event)
    changed: threading.Condition = dataclasses.field(default_factory=threading.Condition)
    rusage: Any = None
    returncode: int | None = None

    def value_of(self, prefix: str) -> str | None:
        for line in self.lines:
            if line.startswith(prefix):
                return line[len(prefix) :].strip()
        return None


class _Graph:
    """The child processes of one simulation run."""

    def __init__(self, out: Path, env: dict[str, str]) -> None:
        self.out = out
        self.env = env
        self.processes: dict[str, _Process] = {}
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "config").mkdir(parents=True, exist_ok=True)

    def start(self, name: str, kind: str, config: Any, ros_args: tuple[str, ...] = ()) -> _Process:
        path = self.out / "config" / f"{name}.yaml"
        path.write_text(yaml.safe_dump(config_to_mapping(config), sort_keys=False), "utf-8")
        command = [sys.executable, "-m", NODE_MODULES[kind], "--config", str(path)]
        if ros_args:
            command += ["--ros-args", *ros_args]
        popen = subprocess.Popen(
            command,
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
        )
        process = _Process(name, popen)
        self.processes[name] = process
        threading.Thread(target=self._pump, args=(process,), daemon=True).start()
        return process

    def _pump(self, process: _Process) -> None:
        assert process.popen.stdout is not None
        with (self.out / "logs" / f"{process.name}.log").open("w", encoding="utf-8") as log:
            for line in process.popen.stdout:
                log.write(line)
                log.flush()
                with process.changed:
                    process.lines.append(line.rstrip("\n"))
                    if line.startswith("READY"):
                        process.ready.set()
                    process.changed.notify_all()

    def wait_ready(self, names: list[str], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for name in names:
            process = self.processes[name]
            while not process.ready.wait(0.2):
                if process.popen.poll() is not None:
                    raise LblError(f"{name} exited before READY (see logs/{name}.log)")
                if time.monotonic() > deadline:
                    raise LblError(f"{name} not READY within {timeout_s} s")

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
        for name in names:
            if self.processes[name].popen.poll() is None:
                self.processes[name].popen.send_signal(signal.SIGINT)
        for name in names:
            self.reap(name, timeout_s)


def _sim_configs(
    minutes: float, seed: int, out: Path, eng_path: str | None
) -> dict[str, tuple[str, Any, bool]]:
    """name -> (node kind, config, use_sim_time) of every process of the simulated graph."""
    start_s = DEFAULT_SIM_START_S
    configs: dict[str, tuple[str, Any, bool]] = {}
    for index, (north, east) in enumerate(ANCHORS_NE):
        node_id = index + 1
        buoy = {
            "node_id": node_id,
            "anchor_north_m": north,
            "anchor_east_m": east,
            "buoy_seed": seed * 10 + node_id,
        }
        configs[f"gps_emulator_{node_id}"] = (
            "gps_emulator",
            GpsEmulatorConfig(**buoy, sim_participant=f"gps_emulator_{node_id}"),
            False,
        )
        configs[f"deck_box_emulator_{node_id}"] = (
            "deck_box_emulator",
            DeckBoxEmulatorConfig(
                **buoy, sim_participant=f"deck_box_emulator_{node_id}", sim_start_time_s=start_s
            ),
            False,
        )
    configs["glider"] = (
        "glider",
        GliderNodeConfig(
            seed=seed,
            sim_start_time_s=start_s,
            duration_s=minutes * 60 + 60,
            trajectory="seaglider" if eng_path else "profile",
            eng_path=eng_path or "",
        ),
        False,
    )
    configs["estimator"] = ("estimator", EstimatorNodeConfig(), True)
    configs["recorder"] = (
        "recorder",
        RecorderConfig(out_dir=str(out / "bag"), split_minutes=max(1.0, minutes / 2)),
        True,
    )
    return configs


def _cpu_s(process: _Process) -> float | None:
    if process.rusage is None:
        return None
    return float(process.rusage.ru_utime + process.rusage.ru_stime)


def launch_sim(
    minutes: float,
    out: Path,
    seed: int,
    eng_path: str | None = None,
    faults_path: str | None = None,
) -> int:
    """Run the simulated graph for ``minutes`` of simulated time; returns the exit status."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    out.mkdir(parents=True, exist_ok=True)
    graph = _Graph(out, env)
    configs = _sim_configs(minutes, seed, out, eng_path)
    wall_start = time.monotonic()

    def start(name: str) -> _Process:
        kind, config, sim_time = configs[name]
        return graph.start(name, kind, config, ("-p", "use_sim_time:=true") if sim_time else ())

    emulators = [f"{kind}_{i}" for kind in ("gps_emulator", "deck_box_emulator") for i in (1, 2, 3)]
    ranging = [f"ranging_{i}" for i in (1, 2, 3)]
    participants = [*emulators, "glider", *ranging]
    injector = _fault_injector(faults_path, configs, out, graph, start, participants=participants)
    status = 1
    try:
        start("recorder")
        graph.wait_ready(["recorder"], 60.0)
        start("estimator")
        for name in [*emulators, "glider"]:
            start(name)
        graph.wait_ready(["estimator", *emulators, "glider"], 90.0)
        for index in range(3):
            node_id = index + 1
            configs[f"ranging_{node_id}"] = (
                "ranging",
                RangingNodeConfig(
                    node_id=node_id,
                    slot_index=index,
                    deck_box_url=_pty_of(graph, f"deck_box_emulator_{node_id}"),
                    gps_url=_pty_of(graph, f"gps_emulator_{node_id}"),
                    pre_ping_pause_s=0.0,
                    sim_sync=True,
                    sim_ready_subscribers=_RANGE_SUBSCRIBERS,
                ),
                False,
            )
            start(f"ranging_{node_id}")
        graph.wait_ready(ranging, 90.0)
        clock_config = SimClockConfig(
            participants=tuple(participants),
            start_time_s=DEFAULT_SIM_START_S,
            duration_s=minutes * 60.0,
            ack_timeout_s=6.0 if injector else SimClockConfig.ack_timeout_s,
        )
        sim_started = time.monotonic()
        graph.start("sim_clock", "sim_clock", clock_config)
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
        "simulated_s": minutes * 60.0,
        "sim_wall_s": sim_wall_s,
        "total_wall_s": time.monotonic() - wall_start,
        "exit_codes": {n: p.returncode for n, p in graph.processes.items()},
        "cpu_s": {n: _cpu_s(p) for n, p in graph.processes.items()},
        "ros_domain_id": env.get("ROS_DOMAIN_ID", "0"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2), "utf-8")
    if injector is not None:
        print(injector.report(out, configs["recorder"][1].split_minutes * 60.0))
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
    faults_path: str | None,
    configs: dict[str, Any],
    out: Path,
    graph: _Graph,
    start: Any,
    *,
    participants: list[str],
) -> Any:
    """The running fault injector of ``--faults`` (configs adapted, joined the participants),
    or None without faults."""
    if faults_path is None:
        return None
    from lbl_nodes import faults  # noqa: PLC0415

    schedule = faults.load_faults(faults_path)
    faults.apply_to_configs(configs, schedule, out, DEFAULT_SIM_START_S)
    injector = faults.FaultInjector(schedule, DEFAULT_SIM_START_S, graph, start)
    participants.append(injector.participant)
    injector.run_in_thread()
    return injector


def _pty_of(graph: _Graph, name: str) -> str:
    path = graph.processes[name].value_of("PTY ")
    if path is None:
        raise LblError(f"{name} printed no PTY line")
    return path


def main(argv: list[str] | None = None) -> int:
    """``lbl launch sim [--minutes M] [--out DIR] [--seed S]``; ``lbl node NAME ...``.

    Both ``lbl`` commands land here (the dispatcher calls this module's ``main``): a node
    name as the first argument runs that node, ``sim`` launches the simulated graph.
    """
    args = sys.argv[1:] if argv is None else list(argv)
    if args and args[0] in NODE_MODULES:
        return node_main(args)
    parser = argparse.ArgumentParser(prog="lbl launch", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    sim = sub.add_parser("sim", help="the whole simulated graph, as separate processes")
    sim.add_argument("--minutes", type=float, default=10.0, help="simulated minutes (10)")
    sim.add_argument("--out", type=Path, default=Path("out/sim"), help="output dir (out/sim)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the simulation (0)")
    sim.add_argument("--eng", default=None, help="fly a real Seaglider dive (.eng, .log beside it)")
    sim.add_argument("--faults", default=None, help="inject the faults of FAULTS.yaml")
    args = parser.parse_args(args)
    if not args.minutes > 0:
        parser.error("--minutes must be > 0")
    return launch_sim(args.minutes, args.out, args.seed, args.eng, args.faults)
