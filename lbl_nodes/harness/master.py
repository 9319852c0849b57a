"""Room: harness. The step master: ``lbl-sim-clock`` over DDS, and the stepping core both
masters share.

:func:`run_steps` is the stepping core (time, steps, phases, the next event from the answers,
everyone's byte totals). :func:`run_master` carries the phases of :mod:`.protocol` over DDS
(``lbl-sim-clock --config sim_clock.yaml``, started by ``lbl launch sim``) and publishes
``/clock`` (rosgraph_msgs/Clock) at every step, so nodes with ``use_sim_time`` follow simulated
time; the in-process master of ``lbl field-day`` (:mod:`.in_process`) calls the participants'
handlers directly. The run fails only when every participant is gone.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from lbl_msgs.msg import SimAck, SimStep
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from lbl_nodes.harness.protocol import STEP_PHASES, Ack, Phase, SimulationError, StepRequest
from lbl_nodes.params import SimClockConfig
from lbl_nodes.runtime import run_plain, s_to_ns, stamp_of_ns
from lbl_nodes.topics import TOPICS

__all__ = ["main", "run_master", "run_steps"]

_log = logging.getLogger(__name__)

_HELLO_RESEND_S = 0.5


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
