"""Room: harness. The estimator and the recorder of ``lbl field-day``'s day, in a second process.

Nothing in the stepped graph waits for the estimator or the recorder: they only take what the
field nodes publish. So the in-process run (:mod:`lbl_nodes.harness.in_process`) gives them a
process of their own, :class:`SinkProcess`, which runs on another core while the stepping goes
on. The master holds what its participants publish; at each drain it hands the child the step's
time and those messages (CDR), in publication order, and steps on. The child runs the drain the
master used to run (:func:`drain`): the two nodes' clocks set to that time, their due timers,
the messages published in order by a stand-in for each of the participants' publishers (same
node name, topic, type and QoS: the recorder counts the publishers it hears), then the
estimator's callbacks (its outputs queued for the recorder), then the recorder's. So the bag is
the one the graph in a single process recorded, but for the start: the two nodes' timers
restart there (:meth:`_Sinks.start`), so their first statuses come one period in. The child's
DDS discovers no other process (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``): what it takes comes
only through the pipe; its BLAS is single-threaded (``OPENBLAS_NUM_THREADS=1``: idle worker
threads spinning took a core from the master).

The protocol: the master writes frames on the child's stdin, each a kind byte, a payload length
(4 bytes, big-endian) and the payload; the child answers one JSON object a line on the pipe
whose file descriptor is in ``LBL_SINKS_FD`` (its stdout and stderr go to ``OUT/logs/sinks.log``).

=====  ==========================================================================================
frame  payload, and the answer
=====  ==========================================================================================
``P``  the day's start (ns) and the publishers to stand in for, a JSON object ``{"start_ns": T,
       "publishers": [[node, topic, type, depth, reliability, durability], ...]}``;
       ``{"ready": true}`` once the estimator and the recorder hear them all, their clocks at
       the start and their timers restarted there
``D``  a drain: the time (ns, 8 bytes), then per message its publisher's index (2 bytes), its
       length (4 bytes) and its CDR bytes; ``{"done": N, "next_timer_ns": T, "estimate": [north,
       east] or null, "cpu_s": C}`` (N counts the drains, T is when a timer falls due next, C
       the CPU time of the child since it was ready, s)
``S``  messages as in ``D`` without the time, published as they are (what a failed run held)
``F``  finish: the estimator and the recorder close; ``{"closed": true}``
=====  ==========================================================================================

A node that cannot start (e.g. the recorder's folder holds a recording) is answered
``{"error": "..."}`` and the child exits with status 1. The child ignores SIGINT (a Ctrl-C
reaches the whole process group; the master then finishes it); if the master's pipe ends (the
master killed), it closes the estimator and the recorder, so the bag is closed, and exits with
status 1.

``python -m lbl_nodes.harness.sinks OUT`` is the child (``OUT/config/estimator.yaml`` and
``recorder.yaml`` configure its nodes).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO

import rclpy
from rclpy.clock_type import ClockType
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time

from lbl_estimator.errors import LblError, one_line
from lbl_nodes.harness.protocol import SimulationError
from lbl_nodes.nodes.estimator import EstimatorNode
from lbl_nodes.nodes.recorder import RecorderNode
from lbl_nodes.params import EstimatorNodeConfig, RecorderConfig, load_node_config

__all__ = ["SINKS_LOG", "SinkProcess", "drain", "events_executor", "main", "settle"]

#: Environment variable naming the child's answer pipe (a file descriptor).
SINKS_FD_ENV = "LBL_SINKS_FD"
#: The child's output, under the run's folder.
SINKS_LOG = Path("logs") / "sinks.log"
#: Drains the child may be behind the master (its answers stay far below a pipe's buffer).
MAX_DRAINS_AHEAD = 4
#: The child's environment. Its DDS finds no other process: everything it takes comes through
#: the pipe (and so another day on the same domain can never reach its bag or its counts). Its
#: BLAS runs in its own thread: the estimator's matrices are 6x6 or 7x7, and OpenBLAS's worker
#: threads, which spin a while after each call, took a core from the master (the 1 h day's
#: stepping in bench/field_day_speed.py: 13.4-14.2 s wall with them, 7.0 s without).
_CHILD_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "OPENBLAS_NUM_THREADS": "1"}
_FRAME = struct.Struct(">cI")
_TIME = struct.Struct(">q")
_MESSAGE = struct.Struct(">HI")


# -- executors ----------------------------------------------------------------------------------
def events_executor() -> Any:
    """rclpy's ``EventsExecutor``. Making one turns ``faulthandler`` on for ``sys.stderr``, which
    needs a file descriptor: under a redirect (or pytest's capture) it has none, the process's
    original stream has."""

    with contextlib.redirect_stderr(sys.__stderr__):
        return EventsExecutor()


def settle(executor: Any, timeout_s: float = 10.0) -> None:
    """Run what ``executor`` (an ``EventsExecutor``) has queued: it runs its queue in order, so
    once a task queued last is done, so is everything queued before it. SimulationError after
    ``timeout_s`` (wall)."""
    marker = executor.create_task(lambda: None)
    executor.spin_until_future_complete(marker, timeout_sec=timeout_s)
    if not marker.done():
        raise SimulationError(f"the executor's queue did not run within {timeout_s} s")


def drain(estimated: Any, recorded: Any, time_ns: int, send: Callable[[], None]) -> None:
    """One drain of the estimator's and the recorder's executors at ``time_ns`` (simulated, ns
    since the epoch; their nodes read no other time), ``send()`` publishing its messages.

    Setting a node's clock queues a task on its executor that, when run, queues the timers then
    due: both are run before ``send()``, so each node's timers run before the messages, as a
    wait-set executor runs a node's timers first. Then the estimator runs its timers and ranges
    (its diagnostics release what is due first, so the order of its two timers, which the
    executor takes from a hash map, does not matter), and the recorder its timer and the
    messages: the participants', then the estimator's outputs.
    """
    set_clocks((recorded, estimated), time_ns)
    for executor in (recorded, estimated):
        settle(executor)
    send()
    settle(estimated)
    settle(recorded)


def set_clocks(executors: tuple[Any, ...], time_ns: int) -> None:
    """The clocks of the executors' nodes read ``time_ns`` (simulated, ns since the epoch)."""
    now = Time(nanoseconds=time_ns)
    for executor in executors:
        for node in executor.get_nodes():
            node.get_clock().set_ros_time_override(now)


def _sim_timers(executors: tuple[Any, ...]) -> list[Any]:
    """The simulated-time timers of the executors' nodes."""
    return [
        timer
        for executor in executors
        for node in executor.get_nodes()
        for timer in node.timers
        if timer.clock.clock_type == ClockType.ROS_TIME
    ]


def next_timer_ns(executors: tuple[Any, ...], time_ns: int) -> float:
    """When the earliest simulated-time timer of the executors' nodes falls due (ns; -inf: one
    is cancelled, and such counts as due at every step)."""
    untils = [timer.time_until_next_call() for timer in _sim_timers(executors)]
    if None in untils:
        return -math.inf
    return time_ns + min(untils, default=math.inf)


# -- frames -------------------------------------------------------------------------------------
def _frame(kind: bytes, payload: bytes) -> bytes:
    return _FRAME.pack(kind, len(payload)) + payload


def _messages(held: list[tuple[int, bytes]]) -> bytes:
    return b"".join(_MESSAGE.pack(index, len(data)) + data for index, data in held)


class _PipeEndedError(SimulationError):
    """The master's pipe ended (the master is gone, or it ended within a frame)."""


def _read_exactly(stream: BinaryIO, size: int) -> bytes:
    data = stream.read(size)
    if len(data) != size:
        raise _PipeEndedError(f"the master's pipe ended {size - len(data)} bytes short")
    return data


def _read_frame(stream: BinaryIO) -> tuple[bytes, bytes]:
    kind, size = _FRAME.unpack(_read_exactly(stream, _FRAME.size))
    return kind, _read_exactly(stream, size)


def _parse_messages(payload: bytes) -> Iterator[tuple[int, bytes]]:
    offset = 0
    while offset < len(payload):
        index, size = _MESSAGE.unpack_from(payload, offset)
        offset += _MESSAGE.size
        yield index, payload[offset : offset + size]
        offset += size


def _child_said(error: str) -> str:
    """The master's message for an error the child answered."""
    return f"the estimator and recorder process: {error}"


def _type_name(msg_type: Any) -> str:
    """``package/msg/Name`` of a generated message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


# -- the master's side --------------------------------------------------------------------------
class SinkProcess:
    """The child process of the estimator and the recorder (module docstring), seen from the
    master; started at once, so that its start-up overlaps the graph's.

    Raises:
        SimulationError: the child could not start, failed, or said why it stopped.
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        self.index: dict[int, int] = {}
        self.drains_sent = 0
        self.done: dict[str, Any] = {
            "done": 0,
            "next_timer_ns": -math.inf,
            "estimate": None,
            "cpu_s": 0.0,
        }
        self.answers: IO[str] | None = None
        self.listener: Any = None
        (out / SINKS_LOG).parent.mkdir(parents=True, exist_ok=True)
        self.log_file = (out / SINKS_LOG).open("wb")
        read_fd, write_fd = os.pipe()
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "lbl_nodes.harness.sinks", str(out)],
                stdin=subprocess.PIPE,
                stdout=self.log_file,
                stderr=subprocess.STDOUT,
                pass_fds=(write_fd,),
                env={**os.environ, SINKS_FD_ENV: str(write_fd), **_CHILD_ENV},
            )
        finally:
            os.close(write_fd)
        self.answers = os.fdopen(read_fd, "r", encoding="utf-8")

    def stand_in(self, start_ns: int, publishers: list[tuple[str, Any]]) -> None:
        """The day's start (simulated, ns since the epoch) and the publishers (node name,
        publisher) the child stands in for; held messages name their publisher. A subscription
        on each of their topics, never read, stands in here for the child's (a participant is
        ready once its publications are heard; the child's are checked by :meth:`wait_ready`)."""
        self.index = {id(publisher): i for i, (_, publisher) in enumerate(publishers)}
        self.listener = rclpy.create_node("estimator_and_recorder")
        for topic, publisher in {p.topic_name: p for _, p in publishers}.items():
            self.listener.create_subscription(
                publisher.msg_type, topic, lambda _: None, publisher.qos_profile
            )
        table = [
            [
                node_name,
                p.topic_name,
                _type_name(p.msg_type),
                p.qos_profile.depth,
                int(p.qos_profile.reliability),
                int(p.qos_profile.durability),
            ]
            for node_name, p in publishers
        ]
        self._send(b"P", json.dumps({"start_ns": start_ns, "publishers": table}).encode())

    def wait_ready(self) -> None:
        """Wait until the child's nodes hear every publisher they stand in for."""
        self._answer("ready")

    def _send(self, kind: bytes, payload: bytes) -> None:
        assert self.process.stdin is not None
        try:
            self.process.stdin.write(_frame(kind, payload))
            self.process.stdin.flush()
        except BrokenPipeError:
            raise SimulationError(self._last_words()) from None

    def _last_words(self) -> str:
        """Why the child stopped reading: the error it answered, else how it ended."""
        assert self.answers is not None
        for line in self.answers:
            answer = json.loads(line)
            if "error" in answer:
                return _child_said(answer["error"])
        return self._failed("ended")

    def _answer(self, key: str) -> dict[str, Any]:
        """The child's next answer, which must hold ``key``."""
        assert self.answers is not None
        line = self.answers.readline()
        if not line:
            raise SimulationError(self._failed("ended"))
        answer = json.loads(line)
        if "error" in answer:
            raise SimulationError(_child_said(answer["error"]))
        if key not in answer:
            raise SimulationError(f"the estimator and recorder process answered {line.strip()}")
        return dict(answer)

    def _failed(self, what: str) -> str:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout=10.0)
        return (
            f"the estimator and recorder process {what} (status {self.process.returncode}; "
            f"its output: {self.out / SINKS_LOG})"
        )

    def _held(self, held: list[tuple[Any, bytes]]) -> bytes:
        return _messages([(self.index[id(publisher)], data) for publisher, data in held])

    def drain(self, time_ns: int, held: list[tuple[Any, bytes]]) -> None:
        """Hand the child a drain at ``time_ns`` of ``held`` ((publisher, CDR bytes) in
        publication order); it runs while the master steps on, at most
        :data:`MAX_DRAINS_AHEAD` drains behind."""
        self._wait_done(self.drains_sent - MAX_DRAINS_AHEAD)
        self._send(b"D", _TIME.pack(time_ns) + self._held(held))
        self.drains_sent += 1

    def _wait_done(self, drains: int) -> None:
        while self.done["done"] < drains:
            self.done = self._answer("done")

    def wait_drained(self) -> float:
        """Wait until the child has run every drain sent; the CPU time (s) it used since it was
        ready."""
        self._wait_done(self.drains_sent)
        return float(self.done["cpu_s"])

    def next_timer_ns(self) -> float:
        """When the child's next simulated-time timer falls due (ns), as of the last drain
        (waits for the child to finish it)."""
        self._wait_done(self.drains_sent)
        return float(self.done["next_timer_ns"])

    @property
    def estimate(self) -> tuple[float, float] | None:
        """The estimator's (north, east) m as of the latest drain answered, None before a fix."""
        estimate = self.done["estimate"]
        return None if estimate is None else (float(estimate[0]), float(estimate[1]))

    def finish(self, held: list[tuple[Any, bytes]]) -> None:
        """Publish ``held`` as it is, close the estimator and the recorder and wait for the child
        to exit."""
        self._send(b"S", self._held(held))
        self._send(b"F", b"")
        self._wait_done(self.drains_sent)
        self._answer("closed")
        if self.process.wait(timeout=30.0) != 0:
            raise SimulationError(self._failed("failed"))

    def close(self) -> None:
        """Stop the child if it still runs; close the pipes and the log."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        if self.process.stdin is not None:
            with contextlib.suppress(BrokenPipeError):
                self.process.stdin.close()
        if self.answers is not None:
            self.answers.close()
        if self.listener is not None:
            self.listener.destroy_node()
        self.log_file.close()


# -- the child ----------------------------------------------------------------------------------
class _Sinks:
    """The child's nodes, executors and stand-in publishers."""

    def __init__(self, out: Path) -> None:
        config = out / "config"
        self.recorder = RecorderNode(load_node_config(RecorderConfig, config / "recorder.yaml"))
        self.estimator = EstimatorNode(
            load_node_config(EstimatorNodeConfig, config / "estimator.yaml")
        )
        self.recorded, self.estimated = events_executor(), events_executor()
        self.recorded.add_node(self.recorder)
        self.estimated.add_node(self.estimator)
        self.stand_in_nodes: dict[str, Any] = {}
        self.publishers: list[tuple[Any, Any]] = []  # (publisher, message class)

    def stand_in(self, table: list[list[Any]]) -> None:
        """A publisher for each row of the ``P`` frame, on a node of the row's name."""
        for node_name, topic, type_name, depth, reliability, durability in table:
            node = self.stand_in_nodes.get(node_name)
            if node is None:
                node = self.stand_in_nodes[node_name] = rclpy.create_node(node_name)
            package, _, name = type_name.split("/")
            cls = getattr(importlib.import_module(f"{package}.msg"), name)
            qos = QoSProfile(
                depth=depth,
                reliability=ReliabilityPolicy(reliability),
                durability=DurabilityPolicy(durability),
            )
            self.publishers.append((node.create_publisher(cls, topic, qos), cls))

    def start(self, start_ns: int) -> None:
        """Wait until the graph is heard (matching needs no spinning, so nothing runs before),
        set the clocks to the day's start (ns) and restart the timers there: each first falls
        due one period after the start. (Made at clock 0, they would be overdue by decades, and
        rcl's catch-up lets such a timer fall due again at once: whether one fired once or twice
        at the start then depended on the order the executor takes timers from a hash map.)"""
        deadline = time.monotonic() + 30.0
        while not self.heard():
            if time.monotonic() > deadline:
                raise SimulationError("the estimator and the recorder never heard the graph")
            time.sleep(0.01)
        executors = (self.recorded, self.estimated)
        set_clocks(executors, start_ns)
        for timer in _sim_timers(executors):
            timer.reset()
        for executor in executors:
            settle(executor)

    def heard(self) -> bool:
        """The estimator's outputs are heard, and every stand-in publisher on a topic the
        estimator or the recorder takes."""
        taken = {s.topic_name for n in (self.estimator, self.recorder) for s in n.subscriptions}
        return self.estimator.ready() and all(
            p.get_subscription_count() > 0 for p, _ in self.publishers if p.topic_name in taken
        )

    def publish(self, payload: bytes) -> None:
        for index, data in _parse_messages(payload):
            publisher, cls = self.publishers[index]
            # Published as a message, not as the bytes: the master's serialization leaves the
            # CDR padding uninitialised, a publish writes it as zeros.
            publisher.publish(deserialize_message(data, cls))

    def answer_done(self, drains: int, time_ns: int, cpu_s: float) -> dict[str, Any]:
        state = self.estimator.filter.state
        return {
            "done": drains,
            "next_timer_ns": next_timer_ns((self.estimated, self.recorded), time_ns),
            "estimate": None if state is None else [float(state.x[0]), float(state.x[1])],
            "cpu_s": cpu_s,
        }

    def close(self) -> None:
        self.estimator.close(self.estimated)
        settle(self.estimated)  # what reached it last (a failed run's held messages)
        self.recorder.close(self.recorded)

    def destroy(self) -> None:
        for executor in (self.estimated, self.recorded):
            executor.shutdown()
        for node in (self.estimator, self.recorder, *self.stand_in_nodes.values()):
            node.destroy_node()


def _serve(out: Path, frames: BinaryIO, answer: Callable[..., None]) -> int:
    sinks = _Sinks(out)
    try:
        kind, payload = _read_frame(frames)
        if kind != b"P":
            raise SimulationError(f"expected the publishers, got frame {kind!r}")
        setup = json.loads(payload)
        sinks.stand_in(setup["publishers"])
        sinks.start(int(setup["start_ns"]))
        answer(ready=True)
        ready_cpu_s = time.process_time()
        drains = 0
        while True:
            try:
                kind, payload = _read_frame(frames)
            except _PipeEndedError:
                sinks.close()  # the master is gone: what was recorded stays, the bag is closed
                raise
            if kind == b"D":
                (time_ns,) = _TIME.unpack_from(payload)
                messages = payload[_TIME.size :]
                send = functools.partial(sinks.publish, messages)
                drain(sinks.estimated, sinks.recorded, time_ns, send)
                drains += 1
                answer(**sinks.answer_done(drains, time_ns, time.process_time() - ready_cpu_s))
            elif kind == b"S":
                sinks.publish(payload)
            elif kind == b"F":
                sinks.close()
                answer(closed=True)
                return 0
            else:
                raise SimulationError(f"unknown frame {kind!r}")
    finally:
        sinks.destroy()


def main(argv: list[str] | None = None) -> int:
    """``python -m lbl_nodes.harness.sinks OUT`` (started by :class:`SinkProcess`)."""
    # A Ctrl-C reaches the whole process group: the master then finishes this process, which
    # closes the bag, as it would stop its own nodes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    args = sys.argv[1:] if argv is None else argv
    answers = os.fdopen(int(os.environ[SINKS_FD_ENV]), "w", encoding="utf-8")

    def answer(**items: Any) -> None:
        with contextlib.suppress(BrokenPipeError):  # the master is gone: no one to tell
            answers.write(json.dumps(items) + "\n")
            answers.flush()

    rclpy.init(
        args=["lbl field-day", "--ros-args", "-p", "use_sim_time:=true"],
        signal_handler_options=SignalHandlerOptions.NO,
    )
    try:
        return _serve(Path(args[0]), sys.stdin.buffer, answer)
    except LblError as err:
        answer(error=one_line(str(err)))
        return 1
    finally:
        rclpy.try_shutdown()
        with contextlib.suppress(BrokenPipeError):
            answers.close()


if __name__ == "__main__":
    sys.exit(main())
