"""The step protocol over DDS: a participant acts only on phases that list it, and says hello
until listed; the step master (:mod:`lbl_nodes.harness.master`) lists whom it waits for."""

from __future__ import annotations

from typing import Any

import pytest
import rclpy
from lbl_msgs.msg import SimAck, SimStep

from lbl_nodes.harness.master import _Master
from lbl_nodes.harness.protocol import Phase, SimParticipant, StepRequest
from lbl_nodes.params import SimClockConfig

pytestmark = pytest.mark.graph


class _Published(list[Any]):
    """Stands in for a publisher: keeps what it would have sent."""

    def publish(self, msg: Any) -> None:
        self.append(msg)


def _step(step: int, phase: Phase, expected: list[str]) -> SimStep:
    return SimStep(time_ns=step * 10**9, step=step, phase=int(phase), expected=expected)


def test_a_participant_acts_only_on_phases_that_list_it_and_says_hello_until_listed() -> None:
    rclpy.init()
    node = rclpy.create_node("participant_under_test")
    handled: list[tuple[int, int]] = []

    def handler(request: StepRequest) -> int:
        handled.append((request.step, int(request.phase)))
        return request.time_ns + 1

    try:
        participant = SimParticipant(node, "me", handler)
        sent = _Published()
        participant._publisher = sent  # type: ignore[assignment]

        def acks() -> list[tuple[int, int]]:
            return [(int(m.step), int(m.phase)) for m in sent]

        hello = int(Phase.HELLO)
        others, listed = ["other"], ["me", "other"]
        participant._on_step(_step(10, Phase.DEVICES_WRITE, others))  # started mid-run
        participant._on_step(_step(10, Phase.RANGING_ACT, others))  # one hello per step
        participant._on_step(_step(11, Phase.DEVICES_WRITE, others))  # not heard: again
        participant._on_step(_step(11, Phase.RANGING_ACT, listed))  # listed mid-step: wait
        assert handled == [] and acks() == [(10, hello), (11, hello)]
        participant._on_step(_step(12, Phase.DEVICES_WRITE, listed))
        participant._on_step(_step(12, Phase.RANGING_ACT, listed))
        assert handled == [(12, 1), (12, 2)]
        participant._on_step(_step(13, Phase.DEVICES_WRITE, others))  # declared gone
        participant._on_step(_step(14, Phase.DEVICES_WRITE, listed))
        assert handled[2:] == [(14, 1)]
        assert acks() == [(10, hello), (11, hello), (12, 1), (12, 2), (13, hello), (14, 1)]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def test_the_master_lists_whom_it_waits_for_and_takes_a_hello_as_a_wish_to_rejoin() -> None:
    rclpy.init()
    node = rclpy.create_node("master_under_test")
    try:
        master = _Master(node, None, SimClockConfig(participants=("a", "b", "c")))
        published = _Published()
        master.step_pub = published
        master.gone = {"b"}
        master._on_ack(SimAck(participant="b", step=7, phase=int(Phase.HELLO)))
        master.publish_step(StepRequest(7 * 10**9, 7, Phase.RANGING_ACT, {"a": 1, "c": 2}))
        assert master.rejoining == {"b"} and list(published[0].expected) == ["a", "c"]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
