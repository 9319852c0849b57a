"""Room: harness (simulation orchestration). The step protocol of simulated time.

Design (deterministic, as fast as the machine allows; the wall clock never paces anything):
a step master (:mod:`.master`) advances simulated time from event to event. Each step at time t
has three phases, published on ``/sim/step`` (``lbl_msgs/SimStep``, reliable) and answered by
every participant on ``/sim/ack`` (``lbl_msgs/SimAck``) with the time of its next own event:

1. devices write: GPS emulators write the NMEA burst if t is a whole second; deck-box
   emulators write the replies due at t; the glider publishes attitude / truth due at t.
2. ranging nodes read their ports and act (they may write the ping command).
3. deck-box emulators read their ports; each ping goes to the glider through the
   ``/sim/interrogate`` service and its reply is scheduled at its arrival time.

The next step is at the earliest next event any participant reported. Before the first step a
hello round (phase 0, repeated until everyone answered) waits for every participant to join.
Bytes written to a pty reach the other side a little later (measured here: up to 4 ms), so
each ack also carries the participant's total bytes written, every SimStep carries everyone's
latest totals, and a reader first waits (:func:`~lbl_nodes.harness.ports.wait_until_received`)
until it has everything its peer wrote. A participant whose ack of a phase does not arrive
within ``ack_timeout_s`` (wall) is treated as gone (logged) and the run goes on without it.
Every SimStep lists the participants it waits for (``expected``); one not listed (started
mid-run, or declared gone) acts on nothing and says hello (an ack of phase HELLO) on every step
until the master, having heard it, lists it from its next phase 1 on (a late ack of a
participant declared gone counts as a hello too). So a participant only ever acts on phases
the master waits for it in, and a hello lost before DDS matched the two is simply repeated.

:class:`SimParticipant` takes part on behalf of one node: over DDS (``lbl launch sim``), or,
created with ``in_process=True``, driven directly by the in-process master of ``lbl field-day``
(:mod:`.in_process`) instead of subscribing to ``/sim/step``; whoever creates the node decides.
Each participant names the phases it acts in (a GPS emulator only phase 1): the in-process
master calls it only in those, the others would change nothing and answer the same.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any, NamedTuple

from lbl_msgs.msg import SimAck, SimStep
from rclpy.qos import QoSProfile, ReliabilityPolicy

from lbl_estimator.errors import LblError
from lbl_nodes.runtime import ns_to_s
from lbl_nodes.topics import TOPICS

__all__ = [
    "DEFER",
    "STEP_PHASES",
    "Ack",
    "Phase",
    "SimParticipant",
    "SimulationError",
    "StepHandler",
    "StepRequest",
]

#: Returned by a step handler that will acknowledge later with SimParticipant.complete().
DEFER = object()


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


#: (request) -> next event time in ns (None: none), or DEFER
StepHandler = Callable[[StepRequest], object]


class SimParticipant:
    """Takes part in the step protocol on behalf of one node.

    ``handler(request)`` is called once per (step, phase) and returns the participant's next
    event time (ns) or None, or :data:`DEFER` and later calls :meth:`complete`. ``ready()``
    gates the hello answer (e.g. until the node's publishers are matched).
    ``bytes_written()`` returns the total bytes written to the node's serial ports.
    ``phases``: the step phases it acts in; in the others its handler changes nothing and
    answers as in the last one it acted in. Over DDS it answers ``/sim/step`` on ``/sim/ack``
    in every phase; ``in_process``: it is driven through :meth:`handle` by an in-process
    master instead, which calls it only in its ``phases``, and creates no DDS entities.
    """

    def __init__(
        self,
        node: Any,
        name: str,
        handler: StepHandler,
        *,
        bytes_written: Callable[[], int] = lambda: 0,
        ready: Callable[[], bool] = lambda: True,
        phases: tuple[Phase, ...] = STEP_PHASES,
        in_process: bool = False,
    ) -> None:
        self.name = name
        self.node = node
        self.ready = ready
        self.phases = phases
        self._handler = handler
        self._bytes_written = bytes_written
        self._pending: StepRequest | None = None
        self.completed: Ack | None = None  # in-process: the answer to a deferred step
        self.finished = False
        self.in_process = in_process
        if in_process:
            return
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
