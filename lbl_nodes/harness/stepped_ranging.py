"""Room: harness. A field ranging node in step with the simulation.

:class:`SteppedRanging` gives a :class:`~lbl_nodes.nodes.ranging.RangingNode` the simulated
port strategy (:class:`~lbl_nodes.harness.ports.SteppedPorts`: counting ports, the byte
barrier, a node stepped from outside, ready once ``ready_subscribers`` hear its ranges) and
takes part in the step protocol for it (:mod:`lbl_nodes.harness.protocol`): in phase 2 of every
step it hands the ports the byte totals the master announced and calls the node's
:meth:`~lbl_nodes.nodes.ranging.RangingNode.act` at the step's time; every answer is the node's
next deadline. The node's clock is then simulated time, which is GPS time in the simulation.

Joining a running simulation (a restart after ``kill -9``): at the first phase 1 it is listed in,
the deck box's byte count goes on from the total the master announced for this participant (its
previous incarnation's); at the following phase 2 every byte waiting on its ports is discarded
and taken as read up to its peers' announced totals (every byte they counted was written before
this phase began), so the first GPS sentence the node uses is fresh.

``python -m lbl_nodes.harness.stepped_ranging --config RANGING.yaml --stepped STEPPED.yaml``
runs one as a process of ``lbl launch sim`` (over DDS).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from lbl_estimator.errors import ConfigError
from lbl_nodes.devices.ports import DECK_BOX, GPS
from lbl_nodes.harness.ports import SteppedPorts
from lbl_nodes.harness.protocol import Phase, SimParticipant, StepRequest
from lbl_nodes.nodes.ranging import RangingNode
from lbl_nodes.params import RangingNodeConfig, SteppedRangingConfig, load_node_config
from lbl_nodes.runtime import run_node, s_to_ns

__all__ = ["SteppedRanging", "main"]

_PROG = "lbl-stepped-ranging"


class SteppedRanging:
    """A ranging node (``node``) and its participant in the step protocol (``participant``);
    ``in_process``: driven by the in-process master instead of over DDS."""

    def __init__(
        self, config: RangingNodeConfig, stepped: SteppedRangingConfig, *, in_process: bool
    ) -> None:
        node_id = config.node_id
        peers = {
            DECK_BOX: stepped.deck_box_peer or f"deck_box_emulator_{node_id}",
            GPS: stepped.gps_peer or f"gps_emulator_{node_id}",
        }
        # In one process the master holds the ranges until the estimator's process hears them.
        ready_subscribers = 0 if in_process else stepped.ready_subscribers
        self.ports = SteppedPorts(peers, ready_subscribers=ready_subscribers, in_process=in_process)
        self.node = RangingNode(config, self.ports)
        self.ports.log = self.node.get_logger().error
        self.participant = SimParticipant(
            self.node,
            stepped.participant or f"ranging_{node_id}",
            self._on_step,
            bytes_written=self.ports.bytes_written,
            ready=self.node.ready,
            phases=(Phase.RANGING_ACT,),
            in_process=in_process,
        )
        self.join_step: int | None = None  # the step it joined a running simulation at

    def _join_mid_run(self, request: StepRequest) -> None:
        """First steps after joining a running simulation: take over the byte counts."""
        if self.join_step is None:  # phase 1: continue from the announced total written
            self.join_step = request.step
            self.ports.continue_count(request.bytes_written.get(self.participant.name, 0))
        elif request.phase == Phase.RANGING_ACT:  # what waits is from before: discard it
            self.ports.discard_waiting()
            self.join_step = -1

    def _on_step(self, request: StepRequest) -> int | None:
        if request.phase == Phase.RANGING_ACT:
            self.ports.announce(request.bytes_written)
        if request.phase == Phase.HELLO:
            self.join_step = -1  # joined at the start: the counts are right
        elif self.join_step != -1:
            self._join_mid_run(request)
        if request.phase == Phase.RANGING_ACT:
            self.node.act(request.time_s)
        deadline = self.node.next_deadline_s(request.time_s)
        return None if math.isinf(deadline) else s_to_ns(deadline)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lbl_nodes.harness.stepped_ranging --config F --stepped F [--ros-args ...]``."""
    args = sys.argv[1:] if argv is None else list(argv)
    split = args.index("--ros-args") if "--ros-args" in args else len(args)
    parser = argparse.ArgumentParser(prog=_PROG, add_help=False)
    parser.add_argument("--stepped", required=True, help="SteppedRangingConfig YAML")
    known, rest = parser.parse_known_args(args[:split])
    try:
        stepped = load_node_config(SteppedRangingConfig, known.stepped)
    except ConfigError as err:
        print(f"{_PROG}: {err}", file=sys.stderr)
        return 2

    def ranging(config: RangingNodeConfig) -> RangingNode:
        return SteppedRanging(config, stepped, in_process=False).node

    return run_node(_PROG, RangingNodeConfig, ranging, [*rest, *args[split:]])


if __name__ == "__main__":
    sys.exit(main())
