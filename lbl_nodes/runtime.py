"""Room: what every node needs to run, and the one module of time and frame conversions.

- Start-up: :func:`run_node` (one rclpy node until SIGINT/SIGTERM, its YAML read into the
  node's config dataclass), :func:`declare_config` (each key a ROS parameter with its
  description; ``--ros-args -p key:=value`` overrides the file), :func:`run_plain` (a body in an
  rclpy context, for the step master), :func:`node_main` (``lbl node NAME``), the steady clock
  for wall-clock timers (:func:`steady_clock`).
- Time: seconds and integer nanoseconds since the epoch (:func:`s_to_ns`, :func:`ns_to_s`),
  ``builtin_interfaces/Time`` stamps (:func:`stamp_of`, :func:`stamp_of_ns`, :func:`stamp_s`,
  :func:`stamp_ns`; any object with ``sec`` and ``nanosec``: rclpy, rosbags or mcap messages).
- Messages: a ``lbl_msgs/GliderAttitude`` as the estimator's record (:func:`attitude_sample`),
  for the estimator node and the bag reader alike.
- Frames: the filter's north/east/heading state as a REP 103 ENU pose (x = east, y = north,
  z = up = −depth, yaw = π/2 − heading) with its covariance (:func:`enu_pose_covariance`),
  shared by the estimator node and ``lbl smooth``.
- The coordination channel (:func:`channel`), the writing end of the pipe a harness that
  starts the process passes in ``LBL_CHANNEL_FD`` (a file descriptor number; without it nothing
  is sent). Protocol: one JSON object per line, UTF-8, ``{"event": NAME, FIELD: VALUE, ...}``,
  the event and its fields one of the records of :data:`CHANNEL_EVENTS`: ``ready`` (the node
  is ready: its publishers matched; :func:`run_node` sends it), ``pty`` (``path``: the pty an
  emulator opened), ``matched`` (``publishers``: how many the recorder hears), ``trace``
  (``what``: ``ping``, ``reply``, ``range``, ``pose``; ``node``; ``ping_ns``; ``wall_ns`` or
  null: when it happened, wall clock), ``fault`` (``kind``, ``edge``: ``begin`` or ``end``,
  ``time_ns``: simulated time), ``closed`` (``exit_code``: the node closed its files and ports
  and will exit with it once the middleware is torn down; :func:`run_node` sends it). The one
  parser is :mod:`lbl_nodes.harness.channel`.

rclpy is imported inside the start-up functions only: the bag tools (``lbl smooth``, ``lbl
report``) use this module's conversions and start without loading ROS.
"""

from __future__ import annotations

import argparse
import faulthandler
import functools
import importlib
import json
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, TypeVar

import numpy as np
from builtin_interfaces.msg import Time

from lbl_estimator.errors import LblError, one_line
from lbl_estimator.types import AttitudeSample, StateIndex
from lbl_nodes.params import config_from_mapping, config_to_mapping, field_help, load_node_config

__all__ = [
    "CHANNEL_EVENTS",
    "CHANNEL_FD_ENV",
    "DEPTH_VARIANCE_M2",
    "NODE_MODULES",
    "NS_PER_S",
    "TEARDOWN_STALLED_EXIT",
    "TEARDOWN_TIMEOUT_S",
    "UNKNOWN_VARIANCE",
    "Channel",
    "ChannelEvent",
    "Closed",
    "FaultEdge",
    "Matched",
    "Pty",
    "Ready",
    "Trace",
    "attitude_sample",
    "bounded_teardown",
    "channel",
    "declare_config",
    "enu_pose_covariance",
    "enu_yaw_quaternion",
    "node_main",
    "ns_to_s",
    "run_node",
    "run_plain",
    "s_to_ns",
    "stamp_ns",
    "stamp_of",
    "stamp_of_ns",
    "stamp_s",
    "steady_clock",
]

#: ``lbl node NAME`` -> module with main(argv)
NODE_MODULES = {
    "ranging": "lbl_nodes.nodes.ranging",
    "deck_box_emulator": "lbl_nodes.nodes.simulated.deck_box_emulator",
    "gps_emulator": "lbl_nodes.nodes.simulated.gps_emulator",
    "glider": "lbl_nodes.nodes.simulated.glider",
    "estimator": "lbl_nodes.nodes.estimator",
    "recorder": "lbl_nodes.nodes.recorder",
    "sim_clock": "lbl_nodes.harness.master",
}

NS_PER_S = 1_000_000_000
#: Variance of what a pose does not know (roll, pitch; depth without attitude), m² or rad².
UNKNOWN_VARIANCE = 1.0e6
#: Variance of the attitude depth in a pose, m².
DEPTH_VARIANCE_M2 = 0.01

C = TypeVar("C")
_log = logging.getLogger(__name__)
#: Wall-clock interval of run_node's check whether its node is ready, s.
_READY_POLL_S = 0.1


# -- time ---------------------------------------------------------------------------------------
def s_to_ns(time_s: float) -> int:
    """Seconds to integer nanoseconds (rounded)."""
    return round(time_s * 1e9)


def ns_to_s(time_ns: int) -> float:
    """Integer nanoseconds to seconds."""
    return time_ns / 1e9


def stamp_of_ns(time_ns: int) -> Time:
    """A builtin_interfaces/Time of nanoseconds since the epoch."""
    sec, nanosec = divmod(time_ns, NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def stamp_of(time_s: float) -> Time:
    """A builtin_interfaces/Time of seconds since the epoch (nanoseconds rounded)."""
    return stamp_of_ns(s_to_ns(time_s))


def stamp_ns(stamp: Any) -> int:
    """A stamp (``sec``, ``nanosec``) as nanoseconds since the epoch."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_s(stamp: Any) -> float:
    """A stamp (``sec``, ``nanosec``) as seconds since the epoch."""
    return stamp.sec + stamp.nanosec * 1e-9


# -- messages -----------------------------------------------------------------------------------
def attitude_sample(msg: Any) -> AttitudeSample:
    """A ``lbl_msgs/GliderAttitude`` (rclpy or decoded from a bag) as an attitude record: roll,
    pitch and turn rate None where the message gives no finite value (NaN: unknown)."""

    def known(value: float) -> float | None:
        return float(value) if math.isfinite(value) else None

    return AttitudeSample(
        time_s=stamp_s(msg.header.stamp),
        depth_m=float(msg.depth_m),
        heading_rad=float(msg.heading_rad),
        roll_rad=known(msg.roll_rad),
        pitch_rad=known(msg.pitch_rad),
        turn_rate_rps=known(msg.turn_rate_rps),
    )


# -- frames -------------------------------------------------------------------------------------
def enu_yaw_quaternion(heading_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ENU orientation of a heading (rad from north, clockwise):
    yaw = π/2 − heading about z."""
    yaw = math.pi / 2.0 - heading_rad
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def enu_pose_covariance(
    x: np.ndarray, P: np.ndarray, depth_m: float | None
) -> tuple[tuple[float, float, float], tuple[float, float, float, float], np.ndarray]:
    """A filter state (N, E, ψ, ...) and its covariance as an ENU pose: position (x east,
    y north, z −depth or 0 when unknown), orientation quaternion (x, y, z, w) and the 6×6
    covariance of (x, y, z, roll, pitch, yaw), row-major, shape (36,) (roll, pitch unknown:
    variance 1e6)."""
    n, e, h = StateIndex.NORTH, StateIndex.EAST, StateIndex.HEADING
    position = (float(x[e]), float(x[n]), -depth_m if depth_m is not None else 0.0)
    z_variance = DEPTH_VARIANCE_M2 if depth_m is not None else UNKNOWN_VARIANCE
    unknown = UNKNOWN_VARIANCE
    # The heading terms change sign in yaw: d(yaw) = −d(heading).
    cov = np.array(
        [
            [P[e, e], P[e, n], 0.0, 0.0, 0.0, -P[e, h]],
            [P[n, e], P[n, n], 0.0, 0.0, 0.0, -P[n, h]],
            [0.0, 0.0, z_variance, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, unknown, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, unknown, 0.0],
            [-P[e, h], -P[n, h], 0.0, 0.0, 0.0, P[h, h]],
        ],
        dtype=float,
    )
    return position, enu_yaw_quaternion(float(x[h])), cov.ravel()


# -- the coordination channel -------------------------------------------------------------------
#: The environment variable holding the channel's file descriptor (see the module docstring).
CHANNEL_FD_ENV = "LBL_CHANNEL_FD"


class Ready(NamedTuple):
    """The node is ready: what it publishes (or, a ranging node, its ranges) is heard."""


class Pty(NamedTuple):
    """An emulator's pty, the serial port its ranging node opens."""

    path: str


class Matched(NamedTuple):
    """The recorder hears this many publishers (summed over its subscriptions)."""

    publishers: int


class Trace(NamedTuple):
    """A ping received or a reply written (deck-box emulator), a range received or the pose it
    gave (estimator): the node, the ping's stamp (ns) and when, on the wall clock (ns)."""

    what: str
    node: int
    ping_ns: int
    wall_ns: int | None = None


class FaultEdge(NamedTuple):
    """An injected device fault began or ended (``edge``) at simulated ``time_ns``."""

    kind: str
    edge: str
    time_ns: int


class Closed(NamedTuple):
    """The node closed (its files, its ports); it exits with ``exit_code`` after the
    middleware's teardown (which :func:`bounded_teardown` bounds)."""

    exit_code: int


ChannelEvent = Ready | Pty | Matched | Trace | FaultEdge | Closed
#: Event name on the channel -> its record.
CHANNEL_EVENTS: dict[str, type[ChannelEvent]] = {
    "ready": Ready,
    "pty": Pty,
    "matched": Matched,
    "trace": Trace,
    "fault": FaultEdge,
    "closed": Closed,
}
_EVENT_NAMES = {record: name for name, record in CHANNEL_EVENTS.items()}


class Channel:
    """The writing end of the coordination channel (see the module docstring); ``fd`` None:
    nothing to write to, :meth:`send` does nothing."""

    def __init__(self, fd: int | None) -> None:
        self._fd = fd
        self._lock = threading.Lock()

    @property
    def active(self) -> bool:
        """Whether a harness reads this channel."""
        return self._fd is not None

    def send(self, event: ChannelEvent) -> None:
        """Write one event as a JSON line (one write: atomic on a pipe for a short line)."""
        if self._fd is None:
            return
        line = json.dumps({"event": _EVENT_NAMES[type(event)], **event._asdict()}) + "\n"
        with self._lock:
            try:
                os.write(self._fd, line.encode("utf-8"))
            except OSError as err:  # the harness is gone: nobody to tell any more
                _log.warning("coordination channel closed (%s): no more events sent", err)
                self._fd = None


@functools.cache
def channel() -> Channel:
    """This process's coordination channel (from ``LBL_CHANNEL_FD``; inactive without it)."""
    value = os.environ.get(CHANNEL_FD_ENV)
    if value is None:
        return Channel(None)
    try:
        return Channel(int(value))
    except ValueError:
        _log.warning(
            "%s=%r is not a file descriptor: no coordination channel", CHANNEL_FD_ENV, value
        )
        return Channel(None)


# -- start-up -----------------------------------------------------------------------------------
@functools.cache
def steady_clock() -> Any:
    """The steady (wall) clock for timers that must not follow /clock (readiness polls, a
    device's poll before the simulation runs)."""
    from rclpy.clock import Clock, ClockType  # noqa: PLC0415 (ROS only where a node runs)

    return Clock(clock_type=ClockType.STEADY_TIME)


def _split_args(prog: str, argv: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    args = sys.argv[1:] if argv is None else list(argv)
    ros_args: list[str] = []
    if "--ros-args" in args:
        index = args.index("--ros-args")
        args, ros_args = args[:index], args[index:]
    parser = argparse.ArgumentParser(prog=prog)
    parser.add_argument("--config", help="node YAML (defaults for missing keys)")
    return parser.parse_args(args), ros_args


def declare_config(node: Any, config: C) -> C:
    """Declare every config field as a ROS parameter (value from the file, or a ``-p``
    override) with its description, and return the config read back from the parameters."""
    from rcl_interfaces.msg import ParameterDescriptor  # noqa: PLC0415 (ROS only in a node)
    from rclpy.parameter import Parameter  # noqa: PLC0415 (ROS only in a node)

    helps = field_help(type(config))
    values: dict[str, Any] = {}
    for key, value in config_to_mapping(config).items():
        descriptor = ParameterDescriptor(description=helps[key])
        if isinstance(value, list) and not value:
            # An empty list has no type of its own: declare it as a string array.
            declared = node.declare_parameter(key, Parameter.Type.STRING_ARRAY, descriptor)
            values[key] = [] if declared.value is None else list(declared.value)
        else:
            declared = node.declare_parameter(key, value, descriptor).value
            values[key] = list(declared) if isinstance(value, list) else declared
    return config_from_mapping(type(config), values)


def run_node(
    prog: str, cls: type[C], factory: Callable[[C], Any], argv: Sequence[str] | None
) -> int:
    """Run one node until SIGINT/SIGTERM; the node's ``close()`` runs before shutdown, which is
    bounded (:func:`bounded_teardown`).

    ``factory(config)`` returns an rclpy Node (created after rclpy.init) with ``close()``.
    Once the node's ``ready()`` (if it has one) is true, it logs ``ready`` and sends
    :class:`Ready` on the coordination channel.
    """
    import rclpy  # noqa: PLC0415 (ROS only in a node)
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 (ROS only in a node)
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 (ROS only in a node)

    started = _start_process(prog, cls, argv)
    if started is None:
        return 2
    config, ros_args = started
    stop = threading.Event()
    rclpy.init(args=[prog, *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    node = None
    executor = SingleThreadedExecutor()
    code = 1
    try:
        node = factory(config)
        executor.add_node(node)
        _announce_when_ready(node)
        while not stop.is_set() and not getattr(node, "done", False):
            executor.spin_once(timeout_sec=0.1)
        node.close(executor)
        code = int(getattr(node, "exit_code", 0))
        channel().send(Closed(code))
    except LblError as err:
        print(f"{prog}: {one_line(str(err))}", file=sys.stderr)
    finally:

        def teardown() -> None:
            if node is not None:
                executor.remove_node(node)
                node.destroy_node()
            rclpy.try_shutdown()

        bounded_teardown(teardown)
    return code


#: Wall time the middleware's teardown (node and context) may take after the node closed, s.
TEARDOWN_TIMEOUT_S = 5.0
#: Exit status of a process whose middleware teardown did not finish in time (faulthandler's).
TEARDOWN_STALLED_EXIT = 1


def bounded_teardown(teardown: Callable[[], None], timeout_s: float = TEARDOWN_TIMEOUT_S) -> None:
    """Run ``teardown``; if it has not returned within ``timeout_s``, write every thread's
    stack to stderr (after faulthandler's ``Timeout`` line) and end the process (status
    :data:`TEARDOWN_STALLED_EXIT`); a harness knows it by the :class:`Closed` event before.

    The node's own work is done and closed by then (its files, its ports); what is left is the
    middleware's. Seen: after nodes of its domain were killed (SIGKILL), an emulator's
    ``destroy_node`` at 100 % CPU past the launcher's 20 s stop timeout, holding the GIL; the
    likely cause is Fast DDS's shared-memory transport (which the LOCALHOST discovery range
    always adds) and the ports a killed process leaves in /dev/shm. A Python thread cannot run
    then: the bound is faulthandler's own thread, which needs no GIL.
    """
    faulthandler.dump_traceback_later(timeout_s, exit=True)
    try:
        teardown()
    finally:
        faulthandler.cancel_dump_traceback_later()


def _start_process(
    prog: str, cls: type[C], argv: Sequence[str] | None
) -> tuple[C, list[str]] | None:
    """The process's configuration (``--config``) and ROS arguments, with its stacks on
    SIGUSR1; None (after one line on stderr) when the configuration is unusable."""
    args, ros_args = _split_args(prog, argv)
    try:
        config = load_node_config(cls, args.config)
    except LblError as err:
        print(f"{prog}: {one_line(str(err))}", file=sys.stderr)
        return None
    _stacks_on_sigusr1()
    return config, ros_args


def _stacks_on_sigusr1() -> None:
    """SIGUSR1 writes every thread's stack to stderr and the process goes on: the launcher sends
    it to a node that does not stop in time, before SIGKILL, so its log says where it hung."""
    if hasattr(signal, "SIGUSR1"):
        faulthandler.register(signal.SIGUSR1, all_threads=True)


def _announce_when_ready(node: Any) -> None:
    """Poll ``node.ready()`` on the steady clock until it is true, then say so, once."""
    ready = getattr(node, "ready", lambda: True)
    timer: Any = None

    def check() -> None:
        if ready():
            timer.cancel()
            node.get_logger().info("ready")
            channel().send(Ready())

    timer = node.create_timer(_READY_POLL_S, check, clock=steady_clock())


def run_plain(prog: str, cls: type[C], body: Callable[[C], int], argv: Sequence[str] | None) -> int:
    """Run ``body(config)`` inside an rclpy context (for the step master); SIGINT ends it."""
    import rclpy  # noqa: PLC0415 (ROS only in a node)

    started = _start_process(prog, cls, argv)
    if started is None:
        return 2
    config, ros_args = started
    rclpy.init(args=[prog, *ros_args])
    try:
        return body(config)
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown()


def node_main(argv: Sequence[str] | None = None) -> int:
    """``lbl node NAME --config F``: run one node in this process."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] not in NODE_MODULES:
        print(f"usage: lbl node {{{','.join(NODE_MODULES)}}} [--config F]", file=sys.stderr)
        return 2
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    module = importlib.import_module(NODE_MODULES[args[0]])
    return int(module.main(args[1:]) or 0)
