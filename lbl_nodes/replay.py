"""``lbl replay``: re-run a recorded day through a live estimator node, into a new bag.

    lbl replay BAG [BAG ...] --out OUT [--rate R] [--config estimator.yaml] [--force]
                [--glider PATH... [--glider-clock-offset S] [--magnetic-variation DEG]]

The bags' ``/lbl/ranges`` and ``/lbl/glider/attitude`` (and ``/sim/glider/truth`` when a bag
holds it, for ``lbl report``; several bags of one day, e.g. one per field laptop, are read as one
time-ordered day, as ``lbl smooth`` reads them, a message recorded by two laptops once) are
published again as their recorded CDR bytes (raw publishers: byte-identical messages; with
``--glider`` the attitude is the glider's own dive files' instead,
:mod:`lbl_nodes.bagfiles.glider_files`, at their sample times) into a live
:class:`~lbl_nodes.nodes.estimator.EstimatorNode`
configured by ``--config`` (the node YAML of ``lbl node estimator``; its ``estimator_config``
key names the ``lbl estimate`` YAML, so a field day can be re-run with new filter settings).
Without ``--config`` the node runs with its defaults and the estimator configuration recorded
in the bags (:func:`lbl_nodes.bagfiles.configs.estimator_config`, as ``lbl smooth`` uses it;
the defaults when none is recorded); ``--config`` wins. The command says which it used.
The project's :class:`~lbl_nodes.nodes.recorder.RecorderNode` writes the replayed inputs and the
estimator's outputs (``/lbl/pose``, ``/lbl/odometry``, ``/lbl/current``, ``/diagnostics``,
``/lbl/track``, ``/lbl/nodes``) into OUT (one split, ``OUT/split_0000/``): a new folder, or
with ``--force`` an earlier ``lbl replay`` output (the rule of :mod:`lbl_estimator.outputs`;
never the input bag).

Timing: the bag's log time is the timeline. The estimator runs on simulated time
(``use_sim_time``) and this command publishes ``/clock`` from that timeline. ``--rate R``
paces the messages at R times their recorded speed (R = 1 real time, R = 10 ten times faster;
``/clock`` ticks every 0.1 s of wall time); ``--rate 0`` replays as fast as possible (the
default is 1, as ``ros2 bag play``). After the last message the clock jumps past the
estimator's hold (``latency_s``) at once, whatever the rate, so its queue drains.

Nothing is dropped, at any rate: every topic is reliable (depth 1000), publishing starts once
every publisher is matched, at most 256 messages are in flight, and ``/clock`` only advances to
a time T after the estimator and the recorder have taken every message published so far (and
the recorder every output made so far), so no input can arrive after the estimator's hold
released its time. ``/clock`` is republished until the estimator's clock reads it. The end
compares the counts (published, taken by the estimator, recorded) and fails if they differ.

One process, by design: the replay publisher, the estimator and the recorder are three rclpy
nodes on one :class:`~rclpy.executors.SingleThreadedExecutor`, still talking through DDS. In
one process the flow control reads the consumers' own counters (messages taken, queue length)
instead of guessing from acknowledgements, and the clock steps are lock-step (across processes
``/clock`` is best-effort depth 1 and ticks get lost); it also saves three process starts and
their 0.1-1.6 s discovery each. The price is one core for all three nodes. DDS stays on
loopback: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``OFF`` if the caller chose it), the
caller's ``ROS_DOMAIN_ID`` is kept, so another graph on the same domain would see the replay.
The nodes' own stdout lines are discarded.

Exit status: 0 done, 1 the replay failed (stuck, or messages lost), 2 bad arguments or bag.

Room: the command line (stays here until the command modules move to lbl_nodes/cli/).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from lbl_estimator.config import EstimatorConfig
from lbl_estimator.errors import LblError, one_line
from lbl_estimator.outputs import clear_output_folder, mark_output_folder
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.configs import estimator_config as recorded_estimator_config
from lbl_nodes.bagfiles.glider_files import GliderFiles, add_glider_arguments, attitude_messages
from lbl_nodes.bagfiles.read import (
    BagPaths,
    RecordedDay,
    day_of,
    iter_messages,
    open_bags,
    unique_messages,
)
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES
from lbl_nodes.nodes.estimator import EstimatorNode
from lbl_nodes.nodes.recorder import RecorderNode
from lbl_nodes.params import EstimatorNodeConfig, RecorderConfig, load_node_config
from lbl_nodes.runtime import ns_to_s, s_to_ns, stamp_of_ns
from lbl_nodes.topics import TOPICS

__all__ = [
    "ESTIMATOR_OUTPUTS",
    "REPLAYED_TOPICS",
    "ReplayError",
    "ReplayResult",
    "main",
    "replay_bag",
]

_PROG = "lbl replay"

#: Topics republished from the bag (truth only when recorded; nobody but the recorder reads it).
REPLAYED_TOPICS = (TOPICS["ranges"], TOPICS["attitude"], TOPICS["truth"])
_ESTIMATOR_INPUTS = (TOPICS["ranges"], TOPICS["attitude"])

#: Topics of the estimator recorded into OUT.
ESTIMATOR_OUTPUTS = tuple(
    TOPICS[name] for name in ("pose", "odometry", "current", "diagnostics", "track", "nodes")
)
_PER_UPDATE = (TOPICS["pose"], TOPICS["odometry"], TOPICS["current"])  # one each per update

_QUEUE_DEPTH = 1000
_WINDOW = 256  # messages in flight at most, well below the queue depth
_CLOCK_TICK_WALL_S = 0.1  # /clock period when paced, s of wall time
_CLOCK_RESEND_S = 0.05  # republish /clock while the estimator has not read it, s
_SPLIT_MINUTES = 24 * 60.0  # one split: a replay can be re-run, no crash safety needed


class ReplayError(LblError):
    """The replay got stuck or lost messages; the message says where."""


class ReplayResult(NamedTuple):
    """What a replay did.

    Attributes:
        published: Messages published per replayed topic.
        recorded: Messages written into OUT per topic.
        wall_s: Wall time from the nodes made (matching included) to OUT closed, s.
        span_s: The bag's timeline replayed (first to last message), s.
        config_source: Where the estimator configuration came from (``--config``'s file, the
            bags, the defaults).
    """

    published: dict[str, int]
    recorded: dict[str, int]
    wall_s: float
    span_s: float
    config_source: str

    @property
    def messages_per_s(self) -> float:
        """Replayed messages per second of wall time."""
        return sum(self.published.values()) / self.wall_s

    @property
    def speedup(self) -> float:
        """Bag time replayed per wall time (× real time)."""
        return self.span_s / self.wall_s


@dataclass(frozen=True)
class _Message:
    topic: str
    log_ns: int
    data: bytes


def _read_inputs(
    bags: BagPaths, glider: GliderFiles | None = None
) -> tuple[list[_Message], dict[str, str], RecordedDay]:
    """The replayed topics' messages in log-time order (the attitude of the glider's files
    instead of the bags', when given), topic -> type, and the bags' day."""
    opened = open_bags(bags)
    day = day_of(opened)  # refuses bags that do not belong together
    files = [scan for bag in opened for scan in bag.files]
    types = {c.topic: c.msgtype for scan in files for c in scan.channels.values()}
    chosen = [t for t in REPLAYED_TOPICS if t in types]
    if glider is not None:
        chosen = [t for t in chosen if t != TOPICS["attitude"]]
    messages = [
        _Message(c.topic, log_ns, bytes(data))
        for c, log_ns, data in unique_messages(iter_messages(files, chosen))
    ]
    ranges = [m.log_ns for m in messages if m.topic == TOPICS["ranges"]]
    if not ranges:
        names = ", ".join(str(bag.path) for bag in opened)
        raise BagError(f"{names}: no {TOPICS['ranges']} messages to replay")
    if glider is not None:
        record = glider.read(ns_to_s(ranges[0]), ns_to_s(ranges[-1]))
        topic = TOPICS["attitude"]
        attitude = [_Message(topic, ns, cdr) for ns, cdr in attitude_messages(record.attitude)]
        messages = sorted(messages + attitude, key=lambda m: m.log_ns)
        types[topic], chosen = TOPIC_TYPES[topic], [*chosen, topic]
    return messages, {t: types[t] for t in chosen}, day


def _message_class(msgtype: str) -> Any:
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class _Replay:
    """The three nodes of one replay and the waits between them (see the module docstring)."""

    def __init__(
        self,
        out: Path,
        types: dict[str, str],
        node_config: EstimatorNodeConfig,
        estimator: EstimatorConfig | None,
    ) -> None:
        topics = (*types, *ESTIMATOR_OUTPUTS)
        self.recorder = RecorderNode(
            RecorderConfig(
                out_dir=str(out),
                split_minutes=_SPLIT_MINUTES,
                topics=tuple(f"{topic} {TOPIC_TYPES[topic]}" for topic in topics),
                queue_depth=_QUEUE_DEPTH,
            )
        )
        self.estimator = EstimatorNode(node_config, estimator)
        self.node = Node("replay")
        qos = QoSProfile(depth=_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers = {
            topic: self.node.create_publisher(_message_class(msgtype), topic, qos)
            for topic, msgtype in types.items()
        }
        self.clock_type = Clock
        self.clock_pub = self.node.create_publisher(Clock, TOPICS["clock"], 10)
        self.clock_ns = 0
        self.published = dict.fromkeys(types, 0)
        self.executor = SingleThreadedExecutor()
        for node in (self.recorder, self.estimator, self.node):
            self.executor.add_node(node)

    def destroy(self) -> None:
        self.executor.shutdown()
        for node in (self.node, self.estimator, self.recorder):
            node.destroy_node()

    # -- waiting ----------------------------------------------------------------------------------
    def spin_until(self, done: Callable[[], bool], what: str, timeout_s: float) -> None:
        """Spin the nodes until ``done()``; ReplayError naming ``what`` after ``timeout_s``."""
        if not self._spin(done, timeout_s):
            raise ReplayError(f"no progress within {timeout_s:.0f} s: {what}")

    def _spin(self, done: Callable[[], bool], wall_s: float) -> bool:
        """Spin the nodes (their callbacks run) until ``done()`` or ``wall_s``; ``done()``."""
        deadline = time.monotonic() + wall_s
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(remaining, 0.01))
        return True

    def matched(self) -> bool:
        """Every replay publisher and every estimator output has its subscribers."""
        inputs = all(
            pub.get_subscription_count() >= (2 if topic in _ESTIMATOR_INPUTS else 1)
            for topic, pub in self.publishers.items()
        )
        e = self.estimator
        outputs = (e.pose_pub, e.odom_pub, e.current_pub, e.diag_pub, e.track_pub, e.nodes_pub)
        return inputs and all(pub.get_subscription_count() > 0 for pub in outputs)

    def consumed(self) -> bool:
        """The estimator and the recorder took everything published so far, and the recorder
        every pose, odometry and current the estimator made."""
        counts = self.recorder.counts
        inputs = sum(self.published[t] for t in _ESTIMATOR_INPUTS if t in self.published)
        return (
            self.estimator.inputs_received == inputs
            and all(counts[topic] == n for topic, n in self.published.items())
            and all(counts[topic] == self.estimator.poses_published for topic in _PER_UPDATE)
        )

    # -- acting -----------------------------------------------------------------------------------
    def publish(self, message: _Message) -> None:
        self.publishers[message.topic].publish(message.data)
        self.published[message.topic] += 1

    def advance_clock(self, time_ns: int, timeout_s: float) -> None:
        """Publish /clock = ``time_ns`` (never backwards) until the estimator's clock reads it."""
        self.clock_ns = max(self.clock_ns, time_ns)
        message = self.clock_type(clock=stamp_of_ns(self.clock_ns))
        clock = self.estimator.get_clock()
        deadline = time.monotonic() + timeout_s
        while True:
            self.clock_pub.publish(message)
            if self._spin(lambda: clock.now().nanoseconds >= self.clock_ns, _CLOCK_RESEND_S):
                return
            if time.monotonic() > deadline:
                raise ReplayError(f"the estimator's clock did not reach {self.clock_ns} ns")

    def run(
        self, messages: Sequence[_Message], rate: float, stop: threading.Event, timeout_s: float
    ) -> None:
        """Publish ``messages`` (see the module docstring), drain the estimator, close OUT."""
        self.spin_until(self.matched, "publishers and subscribers matching", timeout_s)
        first_ns = messages[0].log_ns
        self.advance_clock(first_ns, timeout_s)
        wall_start = time.monotonic()
        index = 0
        while index < len(messages) and not stop.is_set():
            if rate > 0:
                due_wall = wall_start + ns_to_s(messages[index].log_ns - first_ns) / rate
                self._spin(stop.is_set, min(due_wall - time.monotonic(), _CLOCK_TICK_WALL_S))
                up_to_ns = first_ns + s_to_ns((time.monotonic() - wall_start) * rate)
            else:
                up_to_ns = messages[min(index + _WINDOW, len(messages)) - 1].log_ns
            end = index
            while end < len(messages) and end - index < _WINDOW:
                if messages[end].log_ns > up_to_ns:
                    break
                self.publish(messages[end])
                end += 1
            index = end
            self.spin_until(self.consumed, "estimator and recorder taking the messages", timeout_s)
            if index < len(messages):
                up_to_ns = min(up_to_ns, messages[index].log_ns)
            self.advance_clock(up_to_ns, timeout_s)
        self._drain(timeout_s)

    def _drain(self, timeout_s: float) -> None:
        """Move the clock past the estimator's hold, close the estimator, then the recorder."""
        estimator = self.estimator
        config = estimator.config
        held_s = max((entry.time_s for entry in estimator.queue), default=0.0)
        release_ns = s_to_ns(held_s + config.latency_s + config.release_period_s)
        self.advance_clock(release_ns, timeout_s)
        self.spin_until(lambda: not estimator.queue, "the estimator releasing its queue", timeout_s)
        estimator.close(self.executor)
        self.spin_until(self.consumed, "the recorder taking the last outputs", timeout_s)
        self.recorder.close(self.executor)


def _discovery_on_loopback() -> None:
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "OFF":
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def replay_bag(
    bags: BagPaths,
    out: str | Path,
    *,
    rate: float = 1.0,
    estimator_config: EstimatorNodeConfig | None = None,
    stop: threading.Event | None = None,
    timeout_s: float = 30.0,
    glider: GliderFiles | None = None,
    force: bool = False,
) -> ReplayResult:
    """Replay ``bags`` through a live estimator into the new bag ``out`` (module docstring).

    Args:
        bags: rosbag2 folder, folder of splits or .mcap file; or several (one day).
        out: Output folder: new, or with ``force`` an earlier ``lbl replay`` output (the rule
            of :mod:`lbl_estimator.outputs`; never an input, never inside one).
        rate: Speed factor over the recording (1 = real time); 0 = as fast as possible.
        estimator_config: The estimator node's configuration (None: the node's defaults and
            the estimator configuration recorded in the bags, else the defaults).
        stop: When set (e.g. by SIGINT), publishing stops and OUT is closed with what was sent.
        timeout_s: Wall time any one wait may take without progress, s.
        glider: The glider's dive files, whose attitude replaces the bag's.
        force: Replace an earlier output of ``lbl replay`` at ``out``.

    Runs in its own rclpy context (``rclpy.init`` of the default context: call it where rclpy
    is not initialised).

    Raises:
        BagError: The bag cannot be read or holds no ranges. OutputPathError: ``out`` may
            not be written (checked before anything is read).
        ReplayError: A bad rate, a stuck wait or lost messages.
    """

    out = Path(out)
    if not (math.isfinite(rate) and rate >= 0):
        raise ReplayError(f"rate must be a finite number >= 0, got {rate}")
    given = [bags] if isinstance(bags, str | Path) else list(bags)
    inputs = (*given, *(glider.paths if glider is not None else ()))
    clear_output_folder(out, inputs, command=_PROG, force=force)
    messages, types, day = _read_inputs(given, glider)
    if estimator_config is None:
        estimator, config_source = recorded_estimator_config(day.configs, None)
    else:
        estimator, config_source = None, estimator_config.estimator_config or "defaults"
    _discovery_on_loopback()
    rclpy.init(
        args=[_PROG, "--ros-args", "-p", "use_sim_time:=true"],
        signal_handler_options=SignalHandlerOptions.NO,
    )
    replay = None
    try:
        with (
            open(os.devnull, "w", encoding="utf-8") as devnull,
            contextlib.redirect_stdout(devnull),
        ):
            replay = _Replay(out, types, estimator_config or EstimatorNodeConfig(), estimator)
            started = time.monotonic()
            replay.run(messages, rate, stop or threading.Event(), timeout_s)
            wall_s = time.monotonic() - started
        published = dict(replay.published)
        recorded = dict(replay.recorder.counts)
        taken = replay.estimator.inputs_received
    finally:
        if replay is not None:
            replay.destroy()
        rclpy.try_shutdown()
        if out.is_dir():  # all of it this run's, even cut short: a later --force may replace it
            mark_output_folder(out, _PROG)
    lost = {t: (n, recorded.get(t, 0)) for t, n in published.items() if recorded.get(t, 0) != n}
    sent = sum(n for t, n in published.items() if t in _ESTIMATOR_INPUTS)
    if lost or taken != sent:
        raise ReplayError(
            f"messages lost: (published, recorded) {lost}; estimator took {taken} of {sent}"
        )
    span_s = ns_to_s(messages[-1].log_ns - messages[0].log_ns)
    return ReplayResult(published, recorded, wall_s, span_s, config_source)


def main(argv: list[str] | None = None) -> int:
    """``lbl replay``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Replay a bag's ranges and attitude into a live estimator node and record "
        "its outputs with the inputs into a new bag.",
        epilog="Exit status: 0 done, 1 replay failed, 2 bad arguments or bag.",
    )
    parser.add_argument(
        "bags", metavar="BAG", nargs="+", help="rosbag2 folder, folder of splits, .mcap"
    )
    parser.add_argument("--out", metavar="OUT", type=Path, required=True, help="new bag folder")
    parser.add_argument("--force", action="store_true", help="replace an earlier lbl replay OUT")
    parser.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="speed over the recording: 1 real time, 10 ten times faster, 0 as fast as "
        "possible (default 1)",
    )
    parser.add_argument(
        "--config",
        metavar="YAML",
        help="estimator node YAML (as for lbl node estimator; default: the node's defaults and "
        "the estimator configuration in the bags)",
    )
    add_glider_arguments(parser)
    args = parser.parse_args(argv)
    if not (math.isfinite(args.rate) and args.rate >= 0):
        parser.error("--rate must be >= 0 (0: as fast as possible)")
    try:
        config = None if args.config is None else load_node_config(EstimatorNodeConfig, args.config)
        stop = threading.Event()
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
        result = replay_bag(
            args.bags, args.out, rate=args.rate, estimator_config=config, stop=stop,
            force=args.force, glider=GliderFiles.of(args),
        )  # fmt: skip
    except ReplayError as err:
        print(f"{_PROG}: {one_line(str(err))}", file=sys.stderr)
        return 1
    except LblError as err:
        print(f"{_PROG}: {one_line(str(err))}", file=sys.stderr)
        return 2
    print(
        f"wrote {args.out}: {sum(result.recorded.values())} messages; replayed "
        f"{sum(result.published.values())} in {result.wall_s:.1f} s "
        f"({result.messages_per_s:.0f} msg/s, {result.speedup:.1f}x real time)"
    )
    print(f"estimator configuration: {result.config_source}")
    for topic, count in sorted(result.recorded.items()):
        print(f"  {topic}: {count}")
    return 0
