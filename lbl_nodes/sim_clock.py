"""Simulated time for the node graph: a step master, and the helper each participant uses.

Design (deterministic, as fast as the machine allows; the wall clock never paces anything):
the master advances simulated time from event to event. Each step at time t has three phases,
published on ``/sim/step`` (``lbl_msgs/SimStep``, reliable) and answered by every participant
on ``/sim/ack`` (``lbl_msgs/SimAck``) with the time of its next own event:

1. devices write: GPS emulators write the NMEA burst if t is a whole second; deck-box
   emulators write the replies due at t; the glider publishes attitude / truth due at t.
2. ranging nodes read their ports and act (they may write the ping command).
3. deck-box emulators read their ports; each ping goes to the glider through the
   ``/sim/interrogate`` service and its reply is scheduled at its arrival time.

The next step is at the earliest next event any participant reported. Before the first step a
hello round (phase 0, repeated until everyone answered) waits for every participant to join.
Bytes written to a pty reach the other side a little later (measured here: up to 4 ms), so
each ack also carries the participant's total bytes written, every SimStep carries everyone's
latest totals, and a reader first waits (:func:`wait_until_received`) until it has everything
its peer wrote. The master publishes ``/clock`` (rosgraph_msgs/Clock) at every step, so nodes
with ``use_sim_time`` follow simulated time. A participant whose ack of a phase does not
arrive within ``ack_timeout_s`` (wall) is treated as gone (logged) and the run goes on without
it. Every SimStep lists the participants it waits for (``expected``); one not listed (started
mid-run, or declared gone) acts on nothing and says hello (an ack of phase HELLO) on every step
until the master, having heard it, lists it from its next phase 1 on (a late ack of a
participant declared gone counts as a hello too). So a participant only ever acts on phases
the master waits for it in, and a hello lost before DDS matched the two is simply repeated.
The run fails only when every participant is gone.

Two masters share the stepping core :func:`run_steps` (time, steps, phases, the next event
from the answers, everyone's byte totals): :func:`run_master` carries the phases over DDS
(``lbl-sim-clock --config sim_clock.yaml``, started by ``lbl launch sim``), and
:mod:`lbl_nodes.field_day` calls the handlers directly in one process: participants created
inside :func:`collect_participants` join its list instead of subscribing to ``/sim/step``.
"""

from __future__ import annotations

import contextlib
import contextvars
import enum
import fcntl
import logging
import select
import struct
import sys
import termios
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, NamedTuple

from lbl_estimator.errors import LblError
from lbl_nodes.devices.pty import PtyFullError
from lbl_nodes.params import SimClockConfig
from lbl_nodes.runtime import ns_to_s, run_plain, s_to_ns, stamp_of_ns
from lbl_nodes.topics import TOPICS

__all__ = [
    "DEFER",
    "STEP_PHASES",
    "Ack",
    "CountingPort",
    "CountingPty",
    "Phase",
    "SimParticipant",
    "SimulationError",
    "StepRequest",
    "collect_participants",
    "main",
    "run_master",
    "run_steps",
    "wait_until_received",
]

_log = logging.getLogger(__name__)

#: Returned by a step handler that will acknowledge later with SimParticipant.complete().
DEFER = object()

_HELLO_RESEND_S = 0.5


class Phase(enum.IntEnum):
    """Phases of one step."""

    HELLO = 0
    DEVICES_WRITE = 1
    RANGING_ACT = 2
    DECK_BOX_READ = 3


STEP_PHASES = (Phase.DEVICES_WRITE, Phase.RANGING_ACT, Phase.DECK_BOX_READ)


class SimulationError(LblError):
    """The simulation cannot go on: a participant is stuck or nobody has a next event."""


class Ack(NamedTuple):
    """A participant's answer to one (step, phase)."""

    next_event_ns: int | None  # its next own event (None: none), > the step time
    bytes_written: int  # total bytes it wrote to its serial ports so far


class StepRequest(NamedTuple):
    """One (step, phase) as a participant's handler sees it."""

    time_ns: int
    step: int
    phase: Phase
    bytes_written: dict[str, int]  # participant -> total bytes written to its ports

    @property
    def time_s(self) -> float:
        """Simulated time, s since the Unix epoch."""
        return ns_to_s(self.time_ns)


def _inq(fd: int) -> int:
    """Bytes waiting to be read on a tty file descriptor (FIONREAD)."""
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def wait_until_received(fd: int, already_read: int, target: int, timeout_s: float) -> bool:
    """Wait until ``already_read`` + bytes waiting on ``fd`` >= ``target``; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while already_read + _inq(fd) < target:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        select.select([fd], [], [], min(remaining, 0.001))
    return True


class CountingPort:
    """A pyserial port wrapper counting the bytes read and written (sim byte barrier)."""

    def __init__(self, port: Any) -> None:
        self._port = port
        self.bytes_read = 0
        self.bytes_written = 0

    @property
    def in_waiting(self) -> int:
        """Bytes waiting in the receive buffer."""
        return int(self._port.in_waiting)

    @property
    def timeout(self) -> float | None:
        """Read timeout of the wrapped port, s."""
        return self._port.timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self._port.timeout = value

    def reset_input_buffer(self) -> None:
        """Discard everything received and not read, in the driver's buffers too (tcflush)."""
        self._port.reset_input_buffer()

    def read(self, size: int = 1) -> bytes:
        """Read like pyserial, counting."""
        data = self._port.read(size)
        self.bytes_read += len(data)
        return bytes(data)

    def write(self, data: bytes) -> int | None:
        """Write like pyserial, counting."""
        written = self._port.write(data)
        self.bytes_written += len(data) if written is None else written
        return written

    def flush(self) -> None:
        """Flush the wrapped port."""
        self._port.flush()

    def fileno(self) -> int:
        """File descriptor of the wrapped port."""
        return int(self._port.fileno())

    def close(self) -> None:
        """Close the wrapped port."""
        self._port.close()


class CountingPty:
    """A :class:`~lbl_nodes.devices.pty.PtyPair` wrapper counting bytes read and written."""

    def __init__(self, pty: Any) -> None:
        self._pty = pty
        self.bytes_read = 0
        self.bytes_written = 0

    @property
    def master_fd(self) -> int:
        """Master side file descriptor."""
        return int(self._pty.master_fd)

    @property
    def slave_path(self) -> str:
        """Device path a driver opens."""
        return str(self._pty.slave_path)

    @property
    def closed(self) -> bool:
        """Whether the pty is closed."""
        return bool(self._pty.closed)

    def read_available(self) -> bytes:
        """Everything the slave side wrote so far, counting."""
        data = self._pty.read_available()
        self.bytes_read += len(data)
        return bytes(data)

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until readable or timeout."""
        return bool(self._pty.wait_readable(timeout_s))

    def write(self, data: bytes, timeout_s: float = 1.0) -> None:
        """Write all of ``data``, counting (a partial write too: the reader gets those bytes)."""
        try:
            self._pty.write(data, timeout_s)
        except PtyFullError as err:
            self.bytes_written += err.written
            raise
        self.bytes_written += len(data)

    def close(self) -> None:
        """Close the pty."""
        self._pty.close()


#: (request) -> next event time in ns (None: none), or DEFER
StepHandler = Callable[[StepRequest], object]

#: Set inside collect_participants(): participants created then are driven in-process.
_COLLECTING: contextvars.ContextVar[list[SimParticipant] | None] = contextvars.ContextVar(
    "lbl_sim_participants", default=None
)


@contextlib.contextmanager
def collect_participants() -> Iterator[list[SimParticipant]]:
    """Participants created inside this block (in this context) are appended to the list
    yielded and create no DDS entities: an in-process master calls :meth:`SimParticipant.handle`.
    """
    collected: list[SimParticipant] = []
    token = _COLLECTING.set(collected)
    try:
        yield collected
    finally:
        _COLLECTING.reset(token)


class SimParticipant:
    """Takes part in the step protocol on behalf of one node.

    ``handler(request)`` is called once per (step, phase) and returns the participant's next
    event time (ns) or None, or :data:`DEFER` and later calls :meth:`complete`. ``ready()``
    gates the hello answer (e.g. until the node's publishers are matched).
    ``bytes_written()`` returns the total bytes written to the node's serial ports.
    Over DDS it answers ``/sim/step`` on ``/sim/ack``; created inside
    :func:`collect_participants` it is driven through :meth:`handle` instead.
    """

    def __init__(
        self,
        node: Any,
        name: str,
        handler: StepHandler,
        *,
        bytes_written: Callable[[], int] = lambda: 0,
        ready: Callable[[], bool] = lambda: True,
    ) -> None:
        self.name = name
        self.node = node
        self.ready = ready
        self._handler = handler
        self._bytes_written = bytes_written
        self._pending: StepRequest | None = None
        self.completed: Ack | None = None  # in-process: the answer to a deferred step
        self.finished = False
        self.last_time_ns: int | None = None
        collecting = _COLLECTING.get()
        self.in_process = collecting is not None
        if collecting is not None:
            collecting.append(self)
            return
        from lbl_msgs.msg import SimAck, SimStep  # noqa: PLC0415 (keep this module ROS-light)
        from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415

        self._ack_type = SimAck
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._publisher = node.create_publisher(SimAck, TOPICS["ack"], qos)
        self._subscription = node.create_subscription(SimStep, TOPICS["step"], self._on_step, qos)
        self._last_key: tuple[int, int] | None = None
        self._last_ack: Any = None
        self._joined = False  # answered the hello round, or listed from a phase 1 on since
        self._hello_step: int | None = None  # the last step it said hello on

    def handle(self, request: StepRequest) -> object:
        """Run the handler for one (step, phase): its :class:`Ack`, or :data:`DEFER`."""
        self.last_time_ns = request.time_ns if request.phase != Phase.HELLO else None
        result = self._handler(request)
        if result is DEFER:
            self._pending = request
            return DEFER
        return self._ack(request, result)  # type: ignore[arg-type]

    def complete(self, next_event_ns: int | None) -> None:
        """Acknowledge a deferred step."""
        request, self._pending = self._pending, None
        if request is None:
            raise RuntimeError(f"{self.name}: complete() without a deferred step")
        ack = self._ack(request, next_event_ns)
        if self.in_process:
            self.completed = ack
        else:
            self._send(request, ack)

    def _ack(self, request: StepRequest, next_event_ns: int | None) -> Ack:
        following = None if next_event_ns is None else max(next_event_ns, request.time_ns + 1)
        return Ack(following, self._bytes_written())

    # -- over DDS ---------------------------------------------------------------------------------
    def _on_step(self, msg: Any) -> None:
        if msg.finished:
            self.finished = True
            return
        key = (int(msg.step), int(msg.phase))
        if key == self._last_key:
            if self._last_ack is not None:
                self._publisher.publish(self._last_ack)  # a resent hello: answer again
            return
        if msg.phase == Phase.HELLO:
            if not self.ready():
                return  # the master resends the hello
        elif self.name not in msg.expected:  # started mid-run, or declared gone
            self._say_hello(msg)
            return
        elif not self._joined and msg.phase != Phase.DEVICES_WRITE:
            return  # listed from the middle of a step (a restart not yet declared gone)
        self._joined = True
        self._last_key, self._last_ack = key, None
        request = StepRequest(
            int(msg.time_ns),
            int(msg.step),
            Phase(msg.phase),
            dict(zip(msg.writers, (int(b) for b in msg.bytes_written), strict=True)),
        )
        result = self.handle(request)
        if result is not DEFER:
            self._send(request, result)  # type: ignore[arg-type]

    def _say_hello(self, msg: Any) -> None:
        """Not waited for at this step: say hello (once per step, once ready)."""
        if self._joined:
            self._joined = False
            self.node.get_logger().warning(
                f"{self.name}: not waited for at step {msg.step} (declared gone); saying hello"
            )
        if self._hello_step != int(msg.step) and self.ready():
            self._hello_step = int(msg.step)
            hello = StepRequest(int(msg.time_ns), int(msg.step), Phase.HELLO, {})
            self._send(hello, Ack(None, self._bytes_written()))

    def _send(self, request: StepRequest, ack: Ack) -> None:
        msg = self._ack_type(
            participant=self.name,
            step=request.step,
            phase=int(request.phase),
            next_event_ns=-1 if ack.next_event_ns is None else ack.next_event_ns,
            bytes_written=ack.bytes_written,
        )
        self._last_ack = msg
        self._publisher.publish(msg)


#: (request of one phase) -> every participant's answer to it
PhaseRunner = Callable[[StepRequest], Mapping[str, Ack]]


def run_steps(
    participants: Sequence[str],
    start_ns: int,
    end_ns: int,
    run_phase: PhaseRunner,
    before_step: Callable[[int], None] = lambda _time_ns: None,
) -> int:
    """Step from ``start_ns`` to ``end_ns`` (inclusive), event to event; returns the steps run.

    Each step calls ``before_step(time_ns)`` and then ``run_phase`` for the three phases in
    order; every request carries everyone's latest byte totals. The next step is at the
    earliest next event any participant reported (its latest answer counts).

    Raises:
        SimulationError: when no participant has an event after a step.
    """
    bytes_written = dict.fromkeys(participants, 0)
    next_event: dict[str, int | None] = {}
    time_ns, step = start_ns, 1
    while time_ns <= end_ns:
        before_step(time_ns)
        for phase in STEP_PHASES:
            acks = run_phase(StepRequest(time_ns, step, phase, dict(bytes_written)))
            for name, ack in acks.items():
                next_event[name] = ack.next_event_ns
                bytes_written[name] = ack.bytes_written
        upcoming = [t for t in next_event.values() if t is not None and t > time_ns]
        if not upcoming:
            raise SimulationError(f"no participant has a next event after t={time_ns} ns")
        time_ns, step = min(upcoming), step + 1
    return step - 1


class _Master:
    """The DDS transport of the step master; :func:`run_master` drives it."""

    def __init__(self, node: Any, executor: Any, config: SimClockConfig) -> None:
        from lbl_msgs.msg import SimAck, SimStep  # noqa: PLC0415
        from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415
        from rosgraph_msgs.msg import Clock  # noqa: PLC0415

        self.executor = executor
        self.config = config
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.step_type, self.clock_type = SimStep, Clock
        self.step_pub = node.create_publisher(SimStep, TOPICS["step"], qos)
        self.clock_pub = node.create_publisher(Clock, TOPICS["clock"], 10)
        node.create_subscription(SimAck, TOPICS["ack"], self._on_ack, qos)
        self.key: tuple[int, int] = (-1, -1)
        self.acks: dict[str, Ack] = {}
        self.known = set(config.participants)
        self.gone: set[str] = set()  # no ack within ack_timeout_s; not waited for
        self.rejoining: set[str] = set()  # said hello mid-run; admitted at the next phase 1

    def _on_ack(self, msg: Any) -> None:
        if msg.participant not in self.known:
            _log.warning("ack from unknown participant %r ignored", msg.participant)
            return
        if msg.participant in self.gone or (int(msg.phase) == Phase.HELLO and int(msg.step) > 0):
            self.rejoining.add(msg.participant)  # a mid-run start, or alive after all
            return
        if (int(msg.step), int(msg.phase)) != self.key:
            return
        next_event_ns = None if msg.next_event_ns < 0 else int(msg.next_event_ns)
        self.acks[msg.participant] = Ack(next_event_ns, int(msg.bytes_written))

    def publish_step(self, request: StepRequest, finished: bool = False) -> None:
        writers = sorted(request.bytes_written)
        self.step_pub.publish(
            self.step_type(
                time_ns=request.time_ns,
                step=request.step,
                phase=int(request.phase),
                writers=writers,
                bytes_written=[request.bytes_written[w] for w in writers],
                expected=sorted(self.known - self.gone),
                finished=finished,
            )
        )

    def missing(self) -> list[str]:
        return sorted(self.known - self.gone - set(self.acks))

    def hello(self, start_ns: int) -> None:
        """Resend the hello until every participant answered (SimulationError on timeout)."""
        self.key, self.acks = (0, int(Phase.HELLO)), {}
        request = StepRequest(start_ns, 0, Phase.HELLO, dict.fromkeys(self.known, 0))
        deadline = time.monotonic() + self.config.hello_timeout_s
        while self.missing():
            if time.monotonic() > deadline:
                raise SimulationError(f"participants never joined: {', '.join(self.missing())}")
            self.publish_step(request)
            _spin_until(self.executor, lambda: not self.missing(), _HELLO_RESEND_S)

    def publish_clock(self, time_ns: int) -> None:
        self.clock_pub.publish(self.clock_type(clock=stamp_of_ns(time_ns)))

    def run_phase(self, request: StepRequest) -> dict[str, Ack]:
        """Publish one phase and wait for every ack; who does not answer in time is gone."""
        if request.phase == Phase.DEVICES_WRITE and self.rejoining:
            for name in sorted(self.rejoining):
                _log.warning("participant %s joined again at step %d", name, request.step)
            self.gone -= self.rejoining
            self.rejoining = set()
        self.key, self.acks = (request.step, int(request.phase)), {}
        self.publish_step(request)
        if not _spin_until(self.executor, lambda: not self.missing(), self.config.ack_timeout_s):
            stuck = self.missing()
            _log.error(
                "step %d phase %s at t=%d ns: no ack within %.1f s from %s: treated as gone",
                request.step,
                request.phase.name,
                request.time_ns,
                self.config.ack_timeout_s,
                ", ".join(stuck),
            )
            self.gone.update(stuck)
            if self.gone == self.known:
                raise SimulationError("every participant is gone")
        return self.acks


def _spin_until(executor: Any, done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        executor.spin_once(timeout_sec=min(remaining, 0.1))
    return True


def run_master(config: SimClockConfig) -> int:
    """Run the whole simulation over DDS; returns 0, or 1 when a participant got stuck."""
    import rclpy  # noqa: PLC0415
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

    node = rclpy.create_node("sim_clock")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    master = _Master(node, executor, config)
    start_ns = s_to_ns(config.start_time_s)
    end_ns = start_ns + s_to_ns(config.duration_s)
    wall_start = time.monotonic()
    try:
        master.hello(start_ns)
        print(f"sim_clock: all {len(config.participants)} participants joined", flush=True)
        steps = run_steps(
            config.participants, start_ns, end_ns, master.run_phase, master.publish_clock
        )
        master.key = (steps + 1, -1)
        finish = StepRequest(end_ns, steps + 1, Phase.HELLO, dict.fromkeys(master.known, 0))
        master.publish_step(finish, finished=True)
        wall_s = time.monotonic() - wall_start
        print(
            f"sim_clock: {config.duration_s:.0f} s simulated in {steps} steps, "
            f"{wall_s:.1f} s wall ({config.duration_s / wall_s:.1f}x real time)",
            flush=True,
        )
        return 0
    except SimulationError as err:
        _log.error("%s", err)
        return 1
    finally:
        executor.remove_node(node)
        node.destroy_node()


def main(argv: list[str] | None = None) -> int:
    """``lbl-sim-clock --config FILE``: run the step master."""
    return run_plain("sim_clock", SimClockConfig, run_master, argv)


if __name__ == "__main__":
    sys.exit(main())
