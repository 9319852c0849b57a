"""Room: lbl_nodes (ROS-free), the nodes' and the harness's configuration. Typed configuration of
every node: one frozen dataclass per node, pure validation, YAML I/O.

Each field carries its description (with unit) in ``metadata["help"]``; nodes declare one ROS
parameter per field with that description, take the values of ``--config FILE`` as parameter
overrides, and read them back into the dataclass once at start. The commented YAML files in
``lbl_nodes/config/`` list every key with its unit and default (a test checks they agree).

Frames: the local frame is north/east metres from the array origin (a WGS-84 point); ROS
outputs use REP 103 ENU in frame ``map`` (x = east, y = north).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from lbl_estimator.errors import ConfigError, ReadError
from lbl_estimator.readers.yaml_input import load_yaml
from lbl_nodes.devices.ranging_schedule import ScheduleConfig, validate_schedule_config
from lbl_nodes.topics import DEFAULT_SIM_START_S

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
    "schedule_config",
    "validate",
]

CONFIG_DIR = Path(__file__).parent / "config"


def _f(default: Any, help_text: str) -> Any:
    return field(default=default, metadata={"help": help_text})


@dataclass(frozen=True)
class RangingNodeConfig:
    """One surface node: deck box + GPS on serial ports, pinging in its GPS-timed window."""

    node_id: int = _f(1, "surface node identifier (1..255), written into every measurement")
    slot_index: int = _f(0, "this node's window in the ranging cycle, 0-based")
    slot_length_s: float = _f(4.0, "window length, s (report Sec. 2.3: 4 s)")
    slot_count: int = _f(3, "windows per ranging cycle, one per node (report: 3)")
    gps_timeout_s: float = _f(1.5, "no GPS sentence for this long = GPS time lost, s")
    holdover_s: float = _f(30.0, "after GPS loss, keep the schedule on the system clock, s")
    ping_tolerance_s: float = _f(0.5, "latest a ping may follow its window start, s (< 1)")
    deck_box_url: str = _f("/dev/ttyUSB0", "deck box serial port (pyserial URL or device path)")
    deck_box_baud: int = _f(9600, "deck box baud rate, bit/s")
    deck_box_dialect: str = _f("native", "deck box reply format: native | ds7000")
    configure_deck_box: bool = _f(True, "send the configuration commands at start")
    deck_box_threshold: int = _f(100, "global receive threshold (ats21), box units")
    interrogate_khz: float = _f(11.0, "interrogation frequency (glider XPDR_INT), kHz")
    reply_khz: float = _f(12.0, "reply frequency (glider XPDR_REP), kHz")
    deck_box_lockout_s: float = _f(0.4, "replies earlier than this after the ping dropped, s")
    pre_ping_pause_s: float = _f(0.3, "pause between the bare CR and the ping command, s")
    gps_url: str = _f("/dev/ttyUSB1", "GPS serial port (pyserial URL or device path)")
    gps_baud: int = _f(4800, "GPS baud rate, bit/s (Garmin 17x default 4800)")
    transponder_depth_m: float = _f(2.0, "depth of the node's transducer, m, positive down")
    origin_latitude_deg: float = _f(48.15, "array origin latitude, WGS-84 degrees north")
    origin_longitude_deg: float = _f(-122.42, "array origin longitude, WGS-84 degrees east")
    diagnostics_period_s: float = _f(
        1.0, "period of /diagnostics, s (simulation: after a measurement, at most this often)"
    )
    selfcheck_gps_s: float = _f(5.0, "start-up self-check (field): listen to the GPS at most, s")
    clock_tolerance_s: float = _f(0.5, "start-up self-check: largest |laptop clock - GPS time|, s")


@dataclass(frozen=True)
class BuoyConfig:
    """Where a simulated buoy is anchored and how it swings, and the settings both emulators
    share."""

    node_id: int = _f(1, "surface node identifier")
    origin_latitude_deg: float = _f(48.15, "array origin latitude, WGS-84 degrees north")
    origin_longitude_deg: float = _f(-122.42, "array origin longitude, WGS-84 degrees east")
    anchor_north_m: float = _f(1000.0, "anchor position north of the array origin, m")
    anchor_east_m: float = _f(0.0, "anchor position east of the array origin, m")
    anchor_radius_m: float = _f(10.0, "watch circle radius of the buoy on its anchor line, m")
    swing_period_s: float = _f(600.0, "period of the buoy's swing about the anchor, s")
    buoy_seed: int = _f(1, "seed of the swing's bearing, amplitude and phases")
    sim_participant: str = _f("", "participant name ('' = <node kind>_<node_id>)")
    faults: tuple[str, ...] = _f(
        (), "injected faults 'KIND START END JUMP', s (lbl_nodes.nodes.simulated.faults)"
    )
    diagnostics_period_s: float = _f(10.0, "period of /diagnostics, s (simulated time)")


@dataclass(frozen=True)
class GpsEmulatorConfig(BuoyConfig):
    """Simulated Garmin 17x on a pty: one NMEA burst per simulated second."""


@dataclass(frozen=True)
class DeckBoxEmulatorConfig(BuoyConfig):
    """Simulated UDB-9000 on a pty; replies come from the glider over the simulated channel."""

    transponder_depth_m: float = _f(2.0, "depth of the node's transducer, m, positive down")
    deck_box_dialect: str = _f("native", "reply format spoken: native | ds7000")
    reply_khz: float = _f(12.0, "frequency written in reply lines, kHz")
    listen_window_s: float = _f(4.0, "how long the node listens after a ping, s")
    pty_link: str = _f("", "stable path linked to the pty, re-pointed on replug ('' = none)")
    trace: bool = _f(False, "trace each ping and reply on the harness's channel")
    sim_start_time_s: float = _f(DEFAULT_SIM_START_S, "simulated time at the start, s (UTC)")


@dataclass(frozen=True)
class GliderNodeConfig:
    """Simulated glider: trajectory, attitude log, transponder on the acoustic channel."""

    trajectory: str = _f("profile", "profile (sim.glider dive profile) | seaglider (.eng file)")
    eng_path: str = _f("", "Seaglider .eng file (trajectory: seaglider), .log beside it")
    trajectory_offset_s: float = _f(600.0, "trajectory time at the simulation start, s")
    duration_s: float = _f(7200.0, "length of trajectory simulated after the offset, s")
    start_north_m: float = _f(0.0, "glider position north of the origin at trajectory t=0, m")
    start_east_m: float = _f(0.0, "glider position east of the origin at trajectory t=0, m")
    initial_heading_deg: float = _f(30.0, "heading at trajectory t=0, deg from north, clockwise")
    turn_rate_dps: float = _f(0.1, "constant turn rate (profile), deg/s, positive clockwise")
    speed_mps: float = _f(0.3, "flow-relative horizontal speed (profile), m/s")
    dive_depth_m: float = _f(100.0, "dive depth (profile), m")
    surface_s: float = _f(600.0, "time at the surface between dives (profile), s")
    current_north_mps: float = _f(0.05, "current, north component, m/s")
    current_east_mps: float = _f(-0.1, "current, east component, m/s")
    live_attitude: bool = _f(
        False, "publish GliderAttitude live (no real glider can under water; tests of that path)"
    )
    attitude_interval_s: float = _f(5.0, "interval of live GliderAttitude records, s")
    files_dir: str = _f("", "write each dive's .eng + .log here at its surfacing ('' = none)")
    glider_id: int = _f(561, "Seaglider serial number in the files (%glider, $ID)")
    glider_clock_offset_s: float = _f(0.0, "the glider's clock ahead of UTC in its files, s")
    magnetic_variation_deg: float = _f(
        16.0, "magnetic variation written in the files, deg east (Puget Sound: about 16)"
    )
    origin_latitude_deg: float = _f(48.15, "array origin latitude, WGS-84 degrees north")
    origin_longitude_deg: float = _f(-122.42, "array origin longitude, WGS-84 degrees east")
    truth_interval_s: float = _f(1.0, "interval of GliderTruth on /sim/glider/truth, s")
    compass_noise_rad: float = _f(0.0087, "std of the compass noise, rad (√7.6e-5)")
    tat_s: float = _f(0.020, "transponder turn-around time, s (report: 20 ms)")
    sound_speed_mps: float = _f(1480.0, "speed of sound, m/s (report App. A)")
    timing_noise_s: float = _f(0.0013668, "std of the RTT noise, s (√1.868e-6, App. A)")
    multipath_probability: float = _f(0.03, "chance a detected reply is a reflected arrival")
    multipath_mean_delay_s: float = _f(0.1, "mean extra delay of a reflected arrival, s")
    surface_loss_depth_m: float = _f(20.0, "glider shallower than this loses replies, m")
    surface_loss_probability: float = _f(0.9, "chance of losing a reply while shallower")
    dropout_probability: float = _f(0.0, "chance of losing a reply at any depth")
    node_lockout_s: float = _f(0.4, "node ignores detections earlier than this, s")
    glider_lockout_s: float = _f(3.5, "glider ignores pings within this of the last, s")
    window_s: float = _f(4.0, "replies later than this after the ping are lost, s")
    seed: int = _f(0, "seed of the channel noise and the compass noise")
    diagnostics_period_s: float = _f(10.0, "period of /diagnostics, s (simulated time)")
    sim_start_time_s: float = _f(DEFAULT_SIM_START_S, "simulated time at the start, s (UTC)")
    sim_participant: str = _f("glider", "participant name")


@dataclass(frozen=True)
class EstimatorNodeConfig:
    """The estimator node: lbl_estimator's RangePreprocessor + TrackFilter on live topics."""

    estimator_config: str = _f("", "lbl_estimator YAML (as for `lbl estimate`); '' = defaults")
    latency_s: float = _f(8.0, "hold input this long (node clock) to sort it by stamp, s")
    attitude_history_s: float = _f(600.0, "attitude records kept for depth lookup, s")
    release_period_s: float = _f(0.5, "how often the queue is checked, s (node clock)")
    diagnostics_period_s: float = _f(1.0, "period of /diagnostics, s (node clock)")
    frame_id: str = _f("map", "frame of the outputs: REP 103 ENU, x east, y north")
    child_frame_id: str = _f("base_link", "body frame of the odometry")
    track_every: int = _f(10, "every this many pose updates one pose joins /lbl/track, updates")
    track_length: int = _f(1000, "poses kept in /lbl/track (the newest), poses")
    state_file: str = _f("", "save the filter state (time, x, P) here; loaded at start ('' = no)")
    state_every: int = _f(10, "write the state file every this many filter updates")
    state_max_age_s: float = _f(300.0, "use a saved state only this long before the first input, s")
    trace: bool = _f(False, "trace each range and pose on the harness's channel (simulation)")
    ranges_only_depth_m: float = _f(
        50.0, "no attitude: glider depth assumed until the ranges give one, m"
    )
    ranges_only_course_std_deg: float = _f(
        20.0, "no attitude: std of the course over ground the filter starts from as heading, deg"
    )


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

    out_dir: str = _f("bags/record", "output directory; splits go to OUT/split_NNNN/")
    split_minutes: float = _f(5.0, "start a new split every this many minutes of record time")
    topics: tuple[str, ...] = _f(_DEFAULT_TOPICS, "'TOPIC TYPE' entries to record")
    configs: tuple[str, ...] = _f(
        (),
        "'NAME PATH' entries: files stored on /lbl/config in every split "
        "('estimator': the lbl estimate YAML)",
    )
    queue_depth: int = _f(1000, "subscription queue depth (reliable), messages")
    drain_quiet_s: float = _f(0.5, "at shutdown, close once nothing arrived for this long, s")
    drain_max_s: float = _f(5.0, "at shutdown, close after this long at most, s")
    continue_splits: bool = _f(False, "restart after a crash: number on from out_dir's splits")
    flush_seconds: float = _f(
        10.0, "write the open split's data to disk every this many seconds of record time, s"
    )
    diagnostics_period_s: float = _f(1.0, "period of /diagnostics, s (node clock)")
    min_free_disk_mb: float = _f(
        1000.0, "/diagnostics WARN below this much free disk at out_dir, MB (field only)"
    )


@dataclass(frozen=True)
class SteppedRangingConfig:
    """The harness's part of a ranging node in step with the simulation
    (:mod:`lbl_nodes.harness.stepped_ranging`; the node itself reads a RangingNodeConfig)."""

    participant: str = _f("", "participant name in the step protocol ('' = ranging_<node_id>)")
    gps_peer: str = _f("", "participant writing its GPS port ('' = gps_emulator_<node_id>)")
    deck_box_peer: str = _f(
        "", "participant writing its deck box port ('' = deck_box_emulator_<node_id>)"
    )
    ready_subscribers: int = _f(1, "join once this many subscribers of /lbl/ranges are matched")


@dataclass(frozen=True)
class SimClockConfig:
    """The step master of the simulated graph."""

    participants: tuple[str, ...] = _f((), "names of every participant to wait for")
    start_time_s: float = _f(DEFAULT_SIM_START_S, "simulated time of the first step, s (UTC)")
    duration_s: float = _f(600.0, "simulated duration, s")
    ack_timeout_s: float = _f(10.0, "wall time to wait for all acks of one phase, s")
    hello_timeout_s: float = _f(30.0, "wall time to wait for every participant to join, s")


C = TypeVar("C")


def field_help(cls: type) -> dict[str, str]:
    """Field name -> description (with unit) of a config dataclass."""
    return {f.name: f.metadata.get("help", "") for f in dataclasses.fields(cls)}


def _coerce(cls: type, key: str, value: Any, kind: Any) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(key, f"must be finite, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}")
        return value
    if kind == tuple[str, ...]:
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(key, f"must be a list of strings, got {value!r}")
        return tuple(value)
    raise ConfigError(key, f"{cls.__name__} has an unsupported field type {kind!r}")


def config_from_mapping(cls: type[C], mapping: dict[str, Any] | None) -> C:
    """Build ``cls`` from a mapping of some of its keys; unknown keys and wrong types raise."""
    mapping = mapping or {}
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(mapping) - names)
    if unknown:
        raise ConfigError(unknown[0], f"unknown key for {cls.__name__} (known: {sorted(names)})")
    values = {key: _coerce(cls, key, value, hints[key]) for key, value in mapping.items()}
    return validate(cls(**values))


def config_to_mapping(config: Any) -> dict[str, Any]:
    """Plain mapping of a config (tuples as lists), e.g. for ROS parameter overrides."""
    return {
        key: list(value) if isinstance(value, tuple) else value
        for key, value in dataclasses.asdict(config).items()
    }


def load_node_config(cls: type[C], path: str | Path | None) -> C:
    """Read a node's YAML (None: defaults). ConfigError names the bad key."""
    if path is None:
        return config_from_mapping(cls, {})
    try:
        data = load_yaml(path)
    except ReadError as err:
        raise ConfigError.unreadable(err) from err
    if data is not None and not isinstance(data, dict):
        raise ConfigError("", "must be a mapping of key: value", path=str(path))
    try:
        return config_from_mapping(cls, data)
    except ConfigError as err:
        raise ConfigError(err.key, err.reason, path=str(path)) from None


def _require(ok: bool, key: str, reason: str) -> None:
    if not ok:
        raise ConfigError(key, reason)


def _validate_ranging(c: RangingNodeConfig) -> None:
    _require(1 <= c.node_id <= 255, "node_id", f"must be 1..255, got {c.node_id}")
    _require(c.deck_box_dialect in ("native", "ds7000"), "deck_box_dialect", "native | ds7000")
    for key in ("deck_box_baud", "gps_baud"):
        _require(getattr(c, key) > 0, key, "must be > 0")
    _require(bool(c.deck_box_url), "deck_box_url", "must not be empty")
    _require(bool(c.gps_url), "gps_url", "must not be empty")
    _require(c.transponder_depth_m >= 0, "transponder_depth_m", "must be >= 0 m")
    _require(abs(c.origin_latitude_deg) < 89, "origin_latitude_deg", "must be within ±89°")
    _require(abs(c.origin_longitude_deg) <= 180, "origin_longitude_deg", "must be within ±180°")
    _require(c.pre_ping_pause_s >= 0, "pre_ping_pause_s", "must be >= 0 s")
    _require(c.diagnostics_period_s > 0, "diagnostics_period_s", "must be > 0 s")
    _require(c.selfcheck_gps_s >= 3.0, "selfcheck_gps_s", "must be >= 3 s (two GPS seconds)")
    _require(c.clock_tolerance_s > 0, "clock_tolerance_s", "must be > 0 s")
    _require(
        0 <= c.deck_box_lockout_s < c.slot_length_s,
        "deck_box_lockout_s",
        "must be in [0, slot_length_s)",
    )


def _validate_buoy(c: BuoyConfig) -> None:
    _require(1 <= c.node_id <= 255, "node_id", f"must be 1..255, got {c.node_id}")
    _require(abs(c.origin_latitude_deg) < 89, "origin_latitude_deg", "must be within ±89°")
    _require(c.anchor_radius_m >= 0, "anchor_radius_m", "must be >= 0 m")
    _require(c.swing_period_s > 0, "swing_period_s", "must be > 0 s")
    _require(c.diagnostics_period_s > 0, "diagnostics_period_s", "must be > 0 s")
    if isinstance(c, DeckBoxEmulatorConfig):
        _require(c.listen_window_s > 0, "listen_window_s", "must be > 0 s")
        _require(c.reply_khz > 0, "reply_khz", "must be > 0 kHz")
        _require(c.deck_box_dialect in ("native", "ds7000"), "deck_box_dialect", "native|ds7000")


def _validate_glider(c: GliderNodeConfig) -> None:
    _require(c.trajectory in ("profile", "seaglider"), "trajectory", "profile | seaglider")
    _require(c.trajectory != "seaglider" or bool(c.eng_path), "eng_path", "needed for seaglider")
    for key in (
        "duration_s",
        "attitude_interval_s",
        "truth_interval_s",
        "sound_speed_mps",
        "diagnostics_period_s",
    ):
        _require(getattr(c, key) > 0, key, "must be > 0")
    _require(c.trajectory_offset_s >= 0, "trajectory_offset_s", "must be >= 0 s")
    _require(c.compass_noise_rad >= 0, "compass_noise_rad", "must be >= 0 rad")
    _require(1 <= c.glider_id <= 999, "glider_id", f"must be 1..999, got {c.glider_id}")
    _require(abs(c.origin_latitude_deg) < 89, "origin_latitude_deg", "must be within ±89°")
    _require(abs(c.magnetic_variation_deg) < 90, "magnetic_variation_deg", "must be within ±90°")


def _validate_estimator(c: EstimatorNodeConfig) -> None:
    _require(c.ranges_only_depth_m >= 0, "ranges_only_depth_m", "must be >= 0 m")
    _require(
        0 < c.ranges_only_course_std_deg <= 180, "ranges_only_course_std_deg", "must be in (0, 180]"
    )
    for key in ("latency_s", "attitude_history_s", "release_period_s", "diagnostics_period_s"):
        _require(getattr(c, key) > 0, key, "must be > 0 s")
    _require(bool(c.frame_id), "frame_id", "must not be empty")
    _require(c.state_max_age_s > 0, "state_max_age_s", "must be > 0 s")
    for key in ("track_every", "track_length", "state_every"):
        _require(getattr(c, key) > 0, key, "must be > 0")


def _validate_recorder(c: RecorderConfig) -> None:
    _require(bool(c.out_dir), "out_dir", "must not be empty")
    _require(c.split_minutes > 0, "split_minutes", "must be > 0 min")
    _require(c.queue_depth > 0, "queue_depth", "must be > 0")
    _require(c.drain_max_s >= c.drain_quiet_s > 0, "drain_quiet_s", "0 < quiet <= max")
    _require(c.diagnostics_period_s > 0, "diagnostics_period_s", "must be > 0 s")
    _require(c.min_free_disk_mb >= 0, "min_free_disk_mb", "must be >= 0 MB")
    for entry in c.topics:
        parts = entry.split()
        _require(
            len(parts) == 2 and parts[0].startswith("/") and parts[1].count("/") == 2,
            "topics",
            f"entry {entry!r} is not '/topic package/msg/Type'",
        )


def _validate_stepped_ranging(c: SteppedRangingConfig) -> None:
    _require(c.ready_subscribers >= 1, "ready_subscribers", "must be >= 1")


def _validate_sim_clock(c: SimClockConfig) -> None:
    _require(len(set(c.participants)) == len(c.participants), "participants", "duplicates")
    _require(c.duration_s > 0, "duration_s", "must be > 0 s")
    _require(c.ack_timeout_s > 0, "ack_timeout_s", "must be > 0 s")
    _require(c.hello_timeout_s > 0, "hello_timeout_s", "must be > 0 s")


_VALIDATORS: dict[type, Any] = {
    RangingNodeConfig: _validate_ranging,
    GpsEmulatorConfig: _validate_buoy,
    DeckBoxEmulatorConfig: _validate_buoy,
    BuoyConfig: _validate_buoy,
    GliderNodeConfig: _validate_glider,
    EstimatorNodeConfig: _validate_estimator,
    RecorderConfig: _validate_recorder,
    SteppedRangingConfig: _validate_stepped_ranging,
    SimClockConfig: _validate_sim_clock,
}


def validate(config: C) -> C:
    """Return ``config`` if valid, else raise ConfigError naming the key (pure)."""
    _VALIDATORS[type(config)](config)
    if isinstance(config, RangingNodeConfig):
        validate_schedule_config(schedule_config(config))
    return config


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
