"""Room: lbl_nodes (ROS-free), the nodes' and the harness's configuration. Typed configuration of
every node: one frozen dataclass per node, declared with the project's one configuration system
(:mod:`lbl_estimator.config`: :func:`~lbl_estimator.config.setting`, ``Range``, ``load``).

Each key is declared once, with its default, its description (with unit) and the range of a
number; from that declaration come the checks on every construction (type, range, then the
node's own rules, which name the key), the YAML reader (:func:`load_node_config`: errors name
the file, the line and the key), the plain data (:func:`config_to_mapping`) and the ROS
parameters: a node declares one parameter per key with its description
(:func:`lbl_nodes.runtime.declare_config`), takes the values of ``--config FILE`` as parameter
overrides and reads them back into the dataclass once at start. The commented YAML files in
``lbl_nodes/config/`` are :func:`render_node_yaml` of the defaults (a test checks they agree).

Frames: the local frame is north/east metres from the array origin (a WGS-84 point); ROS
outputs use REP 103 ENU in frame ``map`` (x = east, y = north).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from lbl_estimator import config as declared
from lbl_estimator.config import Range, setting, settle
from lbl_estimator.constants import (
    DEFAULT_SIM_START_S,
    DROPOUT_PROBABILITY,
    GLIDER_LOCKOUT_S,
    MULTIPATH_MEAN_DELAY_S,
    MULTIPATH_PROBABILITY,
    NODE_LOCKOUT_S,
    SOUND_SPEED_MPS,
    SURFACE_LOSS_DEPTH_M,
    SURFACE_LOSS_PROBABILITY,
    TAT_S,
    WINDOW_S,
    WINDOWS_PER_CYCLE,
)
from lbl_estimator.errors import ConfigError
from lbl_nodes.devices.ranging_schedule import ScheduleConfig, validate_schedule_config

__all__ = [
    "CONFIG_DIR",
    "BuoyConfig",
    "DeckBoxEmulatorConfig",
    "EstimatorNodeConfig",
    "GliderNodeConfig",
    "GpsEmulatorConfig",
    "RangingNodeConfig",
    "RecorderConfig",
    "SimClockConfig",
    "SteppedRangingConfig",
    "config_from_mapping",
    "config_to_mapping",
    "field_help",
    "load_node_config",
    "render_node_yaml",
    "schedule_config",
]

CONFIG_DIR = Path(__file__).parent / "config"

#: Ranges of numbers without a natural bound (finiteness is checked for every number).
_POSITIVE = Range(0, math.inf, open_low=True)
_NON_NEGATIVE = Range(0, math.inf)
_AT_LEAST_ONE = Range(1, math.inf)
_ANY = Range(-math.inf, math.inf)


def _origin_latitude_deg() -> Any:
    """The array origin's latitude: one declaration for every node that converts positions
    between WGS-84 and the local frame (they must agree on it)."""
    return setting(
        48.15,
        "array origin latitude, WGS-84 degrees north",
        within=Range(-89, 89, open_low=True, open_high=True),
    )


def _origin_longitude_deg() -> Any:
    """The array origin's longitude (see :func:`_origin_latitude_deg`)."""
    return setting(-122.42, "array origin longitude, WGS-84 degrees east", within=Range(-180, 180))


@dataclass(frozen=True)
class RangingNodeConfig:
    """One surface node: deck box + GPS on serial ports, pinging in its GPS-timed window."""

    node_id: int = setting(
        1, "surface node identifier (1..255), written into every measurement", within=Range(1, 255)
    )
    slot_index: int = setting(
        0, "this node's window in the ranging cycle, 0-based", within=Range(0, 254)
    )
    slot_length_s: float = setting(
        WINDOW_S, "window length, s (report Sec. 2.3: 4 s)", within=Range(0, 60, open_low=True)
    )
    slot_count: int = setting(
        WINDOWS_PER_CYCLE,
        "windows per ranging cycle, one per node (report: 3)",
        within=Range(1, 255),
    )
    gps_timeout_s: float = setting(
        1.5,
        "no GPS sentence for this long = GPS time lost, s",
        within=Range(0, 3600, open_low=True),
    )
    holdover_s: float = setting(
        30.0, "after GPS loss, keep the schedule on the system clock, s", within=Range(0, 86400)
    )
    ping_tolerance_s: float = setting(
        0.5,
        "latest a ping may follow its window start, s (< 1)",
        within=Range(0, 1, open_low=True, open_high=True),
    )
    deck_box_url: str = setting(
        "/dev/ttyUSB0", "deck box serial port (pyserial URL or device path)"
    )
    deck_box_baud: int = setting(9600, "deck box baud rate, bit/s", within=Range(1, 4000000))
    deck_box_dialect: str = setting("native", "deck box reply format: native | ds7000")
    configure_deck_box: bool = setting(True, "send the configuration commands at start")
    deck_box_threshold: int = setting(
        100, "global receive threshold (ats21), box units", within=Range(0, 65535)
    )
    interrogate_khz: float = setting(
        11.0, "interrogation frequency (glider XPDR_INT), kHz", within=Range(0, 100, open_low=True)
    )
    reply_khz: float = setting(
        12.0, "reply frequency (glider XPDR_REP), kHz", within=Range(0, 100, open_low=True)
    )
    deck_box_lockout_s: float = setting(
        NODE_LOCKOUT_S, "replies earlier than this after the ping dropped, s", within=Range(0, 60)
    )
    pre_ping_pause_s: float = setting(
        0.3, "pause between the bare CR and the ping command, s", within=Range(0, 10)
    )
    gps_url: str = setting("/dev/ttyUSB1", "GPS serial port (pyserial URL or device path)")
    gps_baud: int = setting(
        4800, "GPS baud rate, bit/s (Garmin 17x default 4800)", within=Range(1, 4000000)
    )
    transponder_depth_m: float = setting(
        2.0, "depth of the node's transducer, m, positive down", within=Range(0, 11000)
    )
    origin_latitude_deg: float = _origin_latitude_deg()
    origin_longitude_deg: float = _origin_longitude_deg()
    diagnostics_period_s: float = setting(
        1.0,
        "period of /diagnostics, s (simulation: after a measurement, at most this often)",
        within=Range(0, 86400, open_low=True),
    )
    selfcheck_gps_s: float = setting(
        5.0, "start-up self-check (field): listen to the GPS at most, s", within=Range(3, 3600)
    )
    clock_tolerance_s: float = setting(
        0.5,
        "start-up self-check: largest |laptop clock - GPS time|, s",
        within=Range(0, 86400, open_low=True),
    )

    def __post_init__(self) -> None:
        settle(self)
        _validate_ranging(self)


@dataclass(frozen=True)
class BuoyConfig:
    """Where a simulated buoy is anchored and how it swings, and the settings both emulators
    share."""

    node_id: int = setting(1, "surface node identifier", within=Range(1, 255))
    origin_latitude_deg: float = _origin_latitude_deg()
    origin_longitude_deg: float = _origin_longitude_deg()
    anchor_north_m: float = setting(
        1000.0, "anchor position north of the array origin, m", within=_ANY
    )
    anchor_east_m: float = setting(0.0, "anchor position east of the array origin, m", within=_ANY)
    anchor_radius_m: float = setting(
        10.0, "watch circle radius of the buoy on its anchor line, m", within=Range(0, 10000.0)
    )
    swing_period_s: float = setting(
        600.0, "period of the buoy's swing about the anchor, s", within=_POSITIVE
    )
    buoy_seed: int = setting(
        1, "seed of the swing's bearing, amplitude and phases", within=Range(0, 2**63 - 1)
    )
    sim_participant: str = setting("", "participant name ('' = <node kind>_<node_id>)")
    faults: tuple[str, ...] = setting(
        (), "injected faults 'KIND START END JUMP', s (lbl_nodes.nodes.simulated.faults)"
    )
    diagnostics_period_s: float = setting(
        10.0, "period of /diagnostics, s (simulated time)", within=Range(0, 86400, open_low=True)
    )

    def __post_init__(self) -> None:
        settle(self)
        _validate_buoy(self)


@dataclass(frozen=True)
class GpsEmulatorConfig(BuoyConfig):
    """Simulated Garmin 17x on a pty: one NMEA burst per simulated second."""


@dataclass(frozen=True)
class DeckBoxEmulatorConfig(BuoyConfig):
    """Simulated UDB-9000 on a pty; replies come from the glider over the simulated channel."""

    transponder_depth_m: float = setting(
        2.0, "depth of the node's transducer, m, positive down", within=Range(0, 11000)
    )
    deck_box_dialect: str = setting("native", "reply format spoken: native | ds7000")
    reply_khz: float = setting(
        12.0, "frequency written in reply lines, kHz", within=Range(0, 100, open_low=True)
    )
    listen_window_s: float = setting(
        WINDOW_S, "how long the node listens after a ping, s", within=Range(0, 60, open_low=True)
    )
    pty_link: str = setting("", "stable path linked to the pty, re-pointed on replug ('' = none)")
    trace: bool = setting(False, "trace each ping and reply on the harness's channel")
    sim_start_time_s: float = setting(
        DEFAULT_SIM_START_S, "simulated time at the start, s (UTC)", within=_NON_NEGATIVE
    )


@dataclass(frozen=True)
class GliderNodeConfig:
    """Simulated glider: trajectory, attitude log, transponder on the acoustic channel."""

    trajectory: str = setting(
        "profile", "profile (sim.glider dive profile) | seaglider (its files)"
    )
    glider_files: tuple[str, ...] = setting(
        (), "Seaglider dives to fly (trajectory: seaglider): .eng (.log beside it), .nc, folders"
    )
    trajectory_offset_s: float = setting(
        600.0, "trajectory time at the simulation start, s", within=_NON_NEGATIVE
    )
    duration_s: float = setting(
        7200.0,
        "length of trajectory simulated after the offset, s",
        within=_POSITIVE,
    )
    start_north_m: float = setting(
        0.0, "glider position north of the origin at trajectory t=0, m", within=_ANY
    )
    start_east_m: float = setting(
        0.0, "glider position east of the origin at trajectory t=0, m", within=_ANY
    )
    initial_heading_deg: float = setting(
        30.0, "heading at trajectory t=0, deg from north, clockwise", within=Range(-360, 360)
    )
    turn_rate_dps: float = setting(
        0.1, "constant turn rate (profile), deg/s, positive clockwise", within=Range(-90, 90)
    )
    speed_mps: float = setting(
        0.3, "flow-relative horizontal speed (profile), m/s", within=Range(0, 10)
    )
    dive_depth_m: float = setting(
        100.0, "dive depth (profile), m", within=Range(0, 11000, open_low=True)
    )
    surface_s: float = setting(
        600.0, "time at the surface between dives (profile), s", within=_NON_NEGATIVE
    )
    current_north_mps: float = setting(0.05, "current, north component, m/s", within=Range(-10, 10))
    current_east_mps: float = setting(-0.1, "current, east component, m/s", within=Range(-10, 10))
    live_attitude: bool = setting(
        False, "publish GliderAttitude live (no real glider can under water; tests of that path)"
    )
    attitude_interval_s: float = setting(
        5.0, "interval of live GliderAttitude records, s", within=_POSITIVE
    )
    files_dir: str = setting("", "write each dive's .eng + .log here at its surfacing ('' = none)")
    glider_id: int = setting(
        561, "Seaglider serial number in the files (%glider, $ID)", within=Range(1, 999)
    )
    glider_clock_offset_s: float = setting(
        0.0, "the glider's clock ahead of UTC in its files, s", within=_ANY
    )
    magnetic_variation_deg: float = setting(
        16.0,
        "magnetic variation written in the files, deg east (Puget Sound: about 16)",
        within=Range(-90, 90, open_low=True, open_high=True),
    )
    origin_latitude_deg: float = _origin_latitude_deg()
    origin_longitude_deg: float = _origin_longitude_deg()
    truth_interval_s: float = setting(
        1.0, "interval of GliderTruth on /sim/glider/truth, s", within=_POSITIVE
    )
    compass_noise_rad: float = setting(
        0.0087, "std of the compass noise, rad (√7.6e-5)", within=Range(0, 3.15)
    )
    tat_s: float = setting(
        TAT_S, "transponder turn-around time, s (report: 20 ms)", within=Range(0, 10)
    )
    sound_speed_mps: float = setting(
        SOUND_SPEED_MPS,
        "speed of sound, m/s (report App. A)",
        within=Range(0, 10000.0, open_low=True),
    )
    timing_noise_s: float = setting(
        0.0013668, "std of the RTT noise, s (√1.868e-6, App. A)", within=Range(0, 1)
    )
    multipath_probability: float = setting(
        MULTIPATH_PROBABILITY, "chance a detected reply is a reflected arrival", within=Range(0, 1)
    )
    multipath_mean_delay_s: float = setting(
        MULTIPATH_MEAN_DELAY_S, "mean extra delay of a reflected arrival, s", within=Range(0, 10)
    )
    surface_loss_depth_m: float = setting(
        SURFACE_LOSS_DEPTH_M, "glider shallower than this loses replies, m", within=Range(0, 11000)
    )
    surface_loss_probability: float = setting(
        SURFACE_LOSS_PROBABILITY, "chance of losing a reply while shallower", within=Range(0, 1)
    )
    dropout_probability: float = setting(
        DROPOUT_PROBABILITY, "chance of losing a reply at any depth", within=Range(0, 1)
    )
    node_lockout_s: float = setting(
        NODE_LOCKOUT_S, "node ignores detections earlier than this, s", within=Range(0, 60)
    )
    glider_lockout_s: float = setting(
        GLIDER_LOCKOUT_S, "glider ignores pings within this of the last, s", within=Range(0, 60)
    )
    window_s: float = setting(
        WINDOW_S,
        "replies later than this after the ping are lost, s",
        within=Range(0, 60, open_low=True),
    )
    seed: int = setting(
        0, "seed of the channel noise and the compass noise", within=Range(0, 2**63 - 1)
    )
    diagnostics_period_s: float = setting(
        10.0, "period of /diagnostics, s (simulated time)", within=Range(0, 86400, open_low=True)
    )
    sim_start_time_s: float = setting(
        DEFAULT_SIM_START_S, "simulated time at the start, s (UTC)", within=_NON_NEGATIVE
    )
    sim_participant: str = setting("glider", "participant name")

    def __post_init__(self) -> None:
        settle(self)
        _validate_glider(self)


@dataclass(frozen=True)
class EstimatorNodeConfig:
    """The estimator node: lbl_estimator's RangePreprocessor + TrackFilter on live topics."""

    estimator_config: str = setting("", "lbl_estimator YAML (as for `lbl estimate`); '' = defaults")
    latency_s: float = setting(
        8.0,
        "hold input this long (node clock) to sort it by stamp, s",
        within=_POSITIVE,
    )
    attitude_history_s: float = setting(
        600.0, "attitude records kept for depth lookup, s", within=_POSITIVE
    )
    release_period_s: float = setting(
        0.5, "how often the queue is checked, s (node clock)", within=Range(0, 3600, open_low=True)
    )
    diagnostics_period_s: float = setting(
        1.0, "period of /diagnostics, s (node clock)", within=Range(0, 86400, open_low=True)
    )
    frame_id: str = setting("map", "frame of the outputs: REP 103 ENU, x east, y north")
    child_frame_id: str = setting("base_link", "body frame of the odometry")
    track_every: int = setting(
        10, "every this many pose updates one pose joins /lbl/track, updates", within=_AT_LEAST_ONE
    )
    track_length: int = setting(
        1000, "poses kept in /lbl/track (the newest), poses", within=_AT_LEAST_ONE
    )
    state_file: str = setting(
        "", "save the filter state (time, x, P) here; loaded at start ('' = no)"
    )
    state_every: int = setting(
        10, "write the state file every this many filter updates", within=_AT_LEAST_ONE
    )
    state_max_age_s: float = setting(
        300.0,
        "use a saved state only this long before the first input, s",
        within=_POSITIVE,
    )
    trace: bool = setting(False, "trace each range and pose on the harness's channel (simulation)")
    ranges_only_depth_m: float = setting(
        50.0,
        "no attitude: glider depth assumed until the ranges give one, m",
        within=Range(0, 11000),
    )
    ranges_only_course_std_deg: float = setting(
        20.0,
        "no attitude: std of the course over ground the filter starts from as heading, deg",
        within=Range(0, 180, open_low=True),
    )

    def __post_init__(self) -> None:
        settle(self)
        _validate_estimator(self)


_DEFAULT_TOPICS = (
    "/lbl/ranges lbl_msgs/msg/RangeMeasurement",
    "/lbl/glider/attitude lbl_msgs/msg/GliderAttitude",
    "/lbl/pose geometry_msgs/msg/PoseWithCovarianceStamped",
    "/lbl/odometry nav_msgs/msg/Odometry",
    "/lbl/current geometry_msgs/msg/TwistWithCovarianceStamped",
    "/diagnostics diagnostic_msgs/msg/DiagnosticArray",
    "/lbl/track nav_msgs/msg/Path",
    "/lbl/nodes geometry_msgs/msg/PoseArray",
    "/sim/glider/truth lbl_msgs/msg/GliderTruth",
    "/sim/interrogations lbl_msgs/msg/Interrogation",
    "/sim/glider/replies lbl_msgs/msg/TransponderReply",
)


@dataclass(frozen=True)
class RecorderConfig:
    """Records topics into rosbag2 MCAP folders, one per split."""

    out_dir: str = setting("bags/record", "output directory; splits go to OUT/split_NNNN/")
    split_minutes: float = setting(
        5.0,
        "start a new split every this many minutes of record time",
        within=_POSITIVE,
    )
    topics: tuple[str, ...] = setting(_DEFAULT_TOPICS, "'TOPIC TYPE' entries to record")
    configs: tuple[str, ...] = setting(
        (),
        "'NAME PATH' entries: files stored on /lbl/config in every split "
        "('estimator': the lbl estimate YAML)",
    )
    queue_depth: int = setting(
        1000, "subscription queue depth (reliable), messages", within=_AT_LEAST_ONE
    )
    drain_quiet_s: float = setting(
        0.5,
        "at shutdown, close once nothing arrived for this long, s",
        within=Range(0, 3600, open_low=True),
    )
    drain_max_s: float = setting(
        5.0, "at shutdown, close after this long at most, s", within=Range(0, 3600, open_low=True)
    )
    continue_splits: bool = setting(False, "restart after a crash: number on from out_dir's splits")
    flush_seconds: float = setting(
        10.0,
        "write the open split's data to disk every this many seconds of record time, s",
        within=_POSITIVE,
    )
    diagnostics_period_s: float = setting(
        1.0, "period of /diagnostics, s (node clock)", within=Range(0, 86400, open_low=True)
    )
    min_free_disk_mb: float = setting(
        1000.0,
        "/diagnostics WARN below this much free disk at out_dir, MB (field only)",
        within=_NON_NEGATIVE,
    )

    def __post_init__(self) -> None:
        settle(self)
        _validate_recorder(self)


@dataclass(frozen=True)
class SteppedRangingConfig:
    """The harness's part of a ranging node in step with the simulation
    (:mod:`lbl_nodes.harness.stepped_ranging`; the node itself reads a RangingNodeConfig)."""

    participant: str = setting("", "participant name in the step protocol ('' = ranging_<node_id>)")
    gps_peer: str = setting("", "participant writing its GPS port ('' = gps_emulator_<node_id>)")
    deck_box_peer: str = setting(
        "", "participant writing its deck box port ('' = deck_box_emulator_<node_id>)"
    )
    ready_subscribers: int = setting(
        1, "join once this many subscribers of /lbl/ranges are matched", within=Range(1, 1000)
    )

    def __post_init__(self) -> None:
        settle(self)


@dataclass(frozen=True)
class SimClockConfig:
    """The step master of the simulated graph."""

    participants: tuple[str, ...] = setting((), "names of every participant to wait for")
    start_time_s: float = setting(
        DEFAULT_SIM_START_S, "simulated time of the first step, s (UTC)", within=_NON_NEGATIVE
    )
    duration_s: float = setting(600.0, "simulated duration, s", within=_POSITIVE)
    ack_timeout_s: float = setting(
        10.0, "wall time to wait for all acks of one phase, s", within=_POSITIVE
    )
    hello_timeout_s: float = setting(
        30.0,
        "wall time to wait for every participant to join, s",
        within=_POSITIVE,
    )

    def __post_init__(self) -> None:
        settle(self)
        _validate_sim_clock(self)


C = TypeVar("C")


def field_help(cls: type) -> dict[str, str]:
    """Key -> description (with unit) of a node's configuration dataclass."""
    return {key: meta.description for key, meta in declared.describe(cls).items()}


def config_from_mapping(cls: type[C], mapping: dict[str, Any] | None) -> C:
    """Build ``cls`` from a mapping of some of its keys (the others default).

    Raises:
        ConfigError: an unknown key, a wrong type, a number out of its range, or a rule of the
            node broken; naming the key.
    """
    return declared.from_mapping(cls, mapping)


def config_to_mapping(config: Any) -> dict[str, Any]:
    """Plain mapping of a config (tuples as lists), e.g. for ROS parameter overrides."""
    return declared.to_mapping(config)


def load_node_config(cls: type[C], path: str | Path | None) -> C:
    """Read a node's YAML of some of its keys (None: the defaults).

    Raises:
        ConfigError: naming the file, the line and the key.
    """
    if path is None:
        return config_from_mapping(cls, None)
    return declared.load(cls, path)


def render_node_yaml(cls: type, header: str) -> str:
    """The commented YAML of every key of ``cls`` with its default (``lbl_nodes/config/``)."""
    return declared.render_yaml(cls(), header)


def _require(ok: bool, key: str, reason: str) -> None:
    if not ok:
        raise ConfigError(key, reason)


_DIALECTS = ("native", "ds7000")


def _validate_ranging(c: RangingNodeConfig) -> None:
    _require(c.deck_box_dialect in _DIALECTS, "deck_box_dialect", "native | ds7000")
    _require(bool(c.deck_box_url), "deck_box_url", "must not be empty")
    _require(bool(c.gps_url), "gps_url", "must not be empty")
    _require(
        c.deck_box_lockout_s < c.slot_length_s,
        "deck_box_lockout_s",
        "must be in [0, slot_length_s)",
    )
    validate_schedule_config(schedule_config(c))


def _validate_buoy(c: BuoyConfig) -> None:
    if isinstance(c, DeckBoxEmulatorConfig):
        _require(c.deck_box_dialect in _DIALECTS, "deck_box_dialect", "native|ds7000")


def _validate_glider(c: GliderNodeConfig) -> None:
    _require(c.trajectory in ("profile", "seaglider"), "trajectory", "profile | seaglider")
    _require(
        c.trajectory != "seaglider" or bool(c.glider_files), "glider_files", "needed for seaglider"
    )


def _validate_estimator(c: EstimatorNodeConfig) -> None:
    _require(bool(c.frame_id), "frame_id", "must not be empty")


def _validate_recorder(c: RecorderConfig) -> None:
    _require(bool(c.out_dir), "out_dir", "must not be empty")
    _require(c.drain_max_s >= c.drain_quiet_s, "drain_quiet_s", "0 < quiet <= max")
    for entry in c.topics:
        parts = entry.split()
        _require(
            len(parts) == 2 and parts[0].startswith("/") and parts[1].count("/") == 2,
            "topics",
            f"entry {entry!r} is not '/topic package/msg/Type'",
        )


def _validate_sim_clock(c: SimClockConfig) -> None:
    _require(len(set(c.participants)) == len(c.participants), "participants", "duplicates")


def schedule_config(config: RangingNodeConfig) -> ScheduleConfig:
    """The ranging schedule's part of a ranging node's config."""
    return ScheduleConfig(
        node_id=config.node_id,
        slot_index=config.slot_index,
        slot_length_s=config.slot_length_s,
        slot_count=config.slot_count,
        gps_timeout_s=config.gps_timeout_s,
        holdover_s=config.holdover_s,
        ping_tolerance_s=config.ping_tolerance_s,
    )
