"""Room: harness. A simulated day (:class:`sim.scenario.FieldDay`) as every node's configuration.

``lbl field-day`` (one process), ``lbl launch sim`` and ``--faults`` (separate processes) all
build their nodes' configurations here, from the day and the :class:`RunSettings` of the run:
how often things are reported, recorded and delivered, which is not the day itself (the
in-process run reports less often, for speed; the multi-process graph keeps the nodes'
defaults). :func:`node_configs` gives them all but the ranging nodes', whose serial ports are
known once the emulators have opened their ptys (:meth:`DayConfigs.ranging`).
:func:`field_day_from_args` is the day of a command line.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from lbl_estimator.errors import ConfigError
from lbl_estimator.glider_dives import read_glider_files
from lbl_nodes.params import (
    BuoyConfig,
    DeckBoxEmulatorConfig,
    EstimatorNodeConfig,
    GliderNodeConfig,
    GpsEmulatorConfig,
    RangingNodeConfig,
    RecorderConfig,
)
from sim.scenario import FieldDay

__all__ = [
    "GLIDER_FILES_DIR",
    "GLIDER_RUN_ON_S",
    "IN_PROCESS",
    "NODE_IDS",
    "DayConfigs",
    "RunSettings",
    "duration_text",
    "estimator_mapping",
    "field_day_from_args",
    "multi_process_settings",
    "node_configs",
    "write_day_files",
]

#: The simulated glider's trajectory runs this much past the end of the day, s: the replies to
#: the day's last pings come after it. A flown record must cover it too.
GLIDER_RUN_ON_S = 60.0

#: Where the simulated glider writes its dive files in a run's OUT folder.
GLIDER_FILES_DIR = "glider"
#: The surface nodes of a day.
NODE_IDS = (1, 2, 3)
#: The files of a run's day in OUT/config/: the day itself, the estimator's configuration, the
#: run's settings.
DAY_FILE, ESTIMATOR_FILE, RUN_SETTINGS_FILE = (
    "field_day.yaml",
    "estimator_config.yaml",
    "run_settings.yaml",
)


@dataclass(frozen=True)
class RunSettings:
    """How a run reports, records and delivers a day (not the day itself).

    Attributes:
        truth_interval_s: Interval of the true state on /sim/glider/truth, s.
        device_diagnostics_period_s: Period of the emulators' and the glider's /diagnostics, s
            (simulated time).
        ranging_diagnostics_period_s: A ranging node publishes its /diagnostics after the first
            measurement in each such period, s (simulated time).
        recorder_diagnostics_period_s: Period of the recorder's /diagnostics, s (node clock).
        estimator_release_period_s: How often the estimator checks its queue without new
            input, s (node clock; every arrival checks it too).
        estimator_diagnostics_period_s: Period of the estimator's /diagnostics, s (node clock).
        split_minutes: Bag split length, minutes of record time.
        recorder_flush_s: The recorder puts the open split on disk every this long of record
            time, s.
        recorder_drain_quiet_s: At close the recorder waits until nothing arrived this long, s.
        delivery_interval_s: In one process: the estimator and the recorder are drained (and
            their simulated-time timers run) at most this often, s (simulated; see
            :class:`~lbl_nodes.harness.in_process.InProcessMaster`).
        trace: The deck-box emulators trace pings and replies, the estimator ranges and poses,
            on the coordination channel (the fault analysis, the latency figures).
    """

    truth_interval_s: float
    device_diagnostics_period_s: float
    ranging_diagnostics_period_s: float
    recorder_diagnostics_period_s: float
    estimator_release_period_s: float
    estimator_diagnostics_period_s: float
    split_minutes: float
    recorder_flush_s: float
    recorder_drain_quiet_s: float
    delivery_interval_s: float = 0.0
    trace: bool = False

    def __post_init__(self) -> None:
        # A message waits at most the interval plus the gap to the next step (<= 1 s: the GPS
        # emulators step every second) and must reach the estimator within its latency.
        latency_s = EstimatorNodeConfig.latency_s
        if not 0.0 <= self.delivery_interval_s < latency_s - 1.0:
            raise ConfigError(
                "delivery_interval_s",
                f"must be >= 0 s and < the estimator's latency_s - 1 s ({latency_s - 1.0} s), "
                f"got {self.delivery_interval_s}",
            )


#: ``lbl field-day``: fewer reports and fsyncs, fuller executor waits. Truth every 5 s (linear
#: interpolation between records is then within millimetres of the true track); the recorder's
#: default flush, 10 s, would mean an fsync every ~20 ms of wall time here.
IN_PROCESS = RunSettings(
    truth_interval_s=5.0,
    device_diagnostics_period_s=60.0,
    ranging_diagnostics_period_s=60.0,
    recorder_diagnostics_period_s=60.0,
    estimator_release_period_s=5.0,
    estimator_diagnostics_period_s=10.0,
    split_minutes=60.0,
    recorder_flush_s=600.0,
    recorder_drain_quiet_s=0.05,
    delivery_interval_s=6.0,
)


def multi_process_settings(day: FieldDay) -> RunSettings:
    """``lbl launch sim``: the nodes' own defaults, the bag split in two at least, traces on."""
    return RunSettings(
        truth_interval_s=GliderNodeConfig.truth_interval_s,
        device_diagnostics_period_s=BuoyConfig.diagnostics_period_s,
        ranging_diagnostics_period_s=RangingNodeConfig.diagnostics_period_s,
        recorder_diagnostics_period_s=RecorderConfig.diagnostics_period_s,
        estimator_release_period_s=EstimatorNodeConfig.release_period_s,
        estimator_diagnostics_period_s=EstimatorNodeConfig.diagnostics_period_s,
        split_minutes=max(1.0, day.duration_s / 60.0 / 2.0),
        recorder_flush_s=RecorderConfig.flush_seconds,
        recorder_drain_quiet_s=RecorderConfig.drain_quiet_s,
        trace=True,
    )


class DayConfigs(NamedTuple):
    """Every node's configuration for one run of a day (see :func:`node_configs`)."""

    day: FieldDay
    settings: RunSettings
    recorder: RecorderConfig
    estimator: EstimatorNodeConfig
    #: The estimator's ``lbl estimate`` configuration (written to ``estimator.estimator_config``).
    estimator_mapping: dict[str, Any]
    glider: GliderNodeConfig
    gps_emulators: tuple[GpsEmulatorConfig, ...]
    deck_box_emulators: tuple[DeckBoxEmulatorConfig, ...]

    def ranging(self, node_id: int, deck_box_url: str, gps_url: str) -> RangingNodeConfig:
        """Ranging node ``node_id`` in step with the simulation, on its emulators' ptys."""
        return RangingNodeConfig(
            node_id=node_id,
            slot_index=node_id - 1,
            deck_box_url=deck_box_url,
            gps_url=gps_url,
            transponder_depth_m=self.day.transponder_depth_m,
            pre_ping_pause_s=0.0,
            diagnostics_period_s=self.settings.ranging_diagnostics_period_s,
        )

    def named(self, ptys: Mapping[str, str] | None = None) -> dict[str, Any]:
        """Node name (``recorder``, ``gps_emulator_2``, ...) -> configuration of every node;
        the ranging nodes' too once ``ptys`` (emulator name -> the path of its pty) is given."""
        named: dict[str, Any] = {
            "recorder": self.recorder,
            "estimator": self.estimator,
            "glider": self.glider,
        }
        for gps, deck in zip(self.gps_emulators, self.deck_box_emulators, strict=True):
            named[f"gps_emulator_{gps.node_id}"] = gps
            named[f"deck_box_emulator_{deck.node_id}"] = deck
        if ptys is not None:
            for node_id in NODE_IDS:
                named[f"ranging_{node_id}"] = self.ranging(
                    node_id, ptys[f"deck_box_emulator_{node_id}"], ptys[f"gps_emulator_{node_id}"]
                )
        return named


def node_configs(day: FieldDay, settings: RunSettings, out: Path) -> DayConfigs:
    """Every node's configuration for running ``day`` into ``out`` with ``settings``: the bag
    goes to ``out/bag``, the glider's dive files to ``out/glider``, the estimator reads
    ``out/config/estimator_config.yaml`` (:func:`write_day_files`), which the recorder also
    stores in the bag (``/lbl/config``)."""
    gps, deck = [], []
    for node_id, (north, east) in zip(NODE_IDS, day.anchors_ne(), strict=True):
        buoy: dict[str, Any] = {
            "node_id": node_id,
            "anchor_north_m": north,
            "anchor_east_m": east,
            "buoy_seed": day.seed * 10 + node_id,
            "diagnostics_period_s": settings.device_diagnostics_period_s,
        }
        gps.append(GpsEmulatorConfig(**buoy))
        deck.append(
            DeckBoxEmulatorConfig(
                **buoy,
                transponder_depth_m=day.transponder_depth_m,
                sim_start_time_s=day.start_time_s,
                trace=settings.trace,
            )
        )
    return DayConfigs(
        day=day,
        settings=settings,
        recorder=RecorderConfig(
            out_dir=str(out / "bag"),
            split_minutes=settings.split_minutes,
            drain_quiet_s=settings.recorder_drain_quiet_s,
            flush_seconds=settings.recorder_flush_s,
            diagnostics_period_s=settings.recorder_diagnostics_period_s,
            # the bag carries the day's estimator configuration (its sound-speed cast)
            configs=(f"estimator {out / 'config' / ESTIMATOR_FILE}",),
        ),
        estimator=EstimatorNodeConfig(
            estimator_config=str(out / "config" / ESTIMATOR_FILE),
            release_period_s=settings.estimator_release_period_s,
            diagnostics_period_s=settings.estimator_diagnostics_period_s,
            trace=settings.trace,
        ),
        estimator_mapping=estimator_mapping(day),
        glider=GliderNodeConfig(
            trajectory="seaglider" if day.glider_files else "profile",
            glider_files=day.glider_files,
            trajectory_offset_s=day.glider_offset_s,
            duration_s=day.duration_s + GLIDER_RUN_ON_S,
            speed_mps=day.speed_mps,
            dive_depth_m=day.dive_depth_m,
            surface_s=day.surface_s,
            turn_rate_dps=day.turn_rate_dps,
            live_attitude=day.glider_live_attitude,
            files_dir=str(out / GLIDER_FILES_DIR),
            truth_interval_s=settings.truth_interval_s,
            seed=day.seed,
            diagnostics_period_s=settings.device_diagnostics_period_s,
            sim_start_time_s=day.start_time_s,
        ),
        gps_emulators=tuple(gps),
        deck_box_emulators=tuple(deck),
    )


def estimator_mapping(day: FieldDay) -> dict[str, Any]:
    """The estimator's configuration (as ``lbl estimate`` reads it): the day's CTD cast."""
    return {
        "sound_speed": {
            "depth_m": list(day.cast.depth_m),
            "temperature_c": list(day.cast.temperature_c),
            "salinity_psu": list(day.cast.salinity_psu),
            "equation": "mackenzie",
        }
    }


def write_day_files(configs: DayConfigs, out: Path) -> Path:
    """Write the day (``out/config/field_day.yaml``, which the glider of a multi-process run
    reads for its tide and cast), the estimator's configuration and the run's settings; the
    day file's path."""
    folder = out / "config"
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        DAY_FILE: configs.day.to_mapping(),
        ESTIMATOR_FILE: configs.estimator_mapping,
        RUN_SETTINGS_FILE: dataclasses.asdict(configs.settings),
    }
    for name, mapping in files.items():
        (folder / name).write_text(yaml.safe_dump(mapping, sort_keys=False), encoding="utf-8")
    return folder / DAY_FILE


def field_day_from_args(
    hours: float | None, dives: int, glider_files: Sequence[str], seed: int
) -> FieldDay:
    """The day of the command line: ``hours`` (if given) sets the length, else ``dives``
    cycles of the profile, or the whole record of the Seaglider dives ``glider_files`` (files
    or folders, :func:`~lbl_estimator.glider_dives.read_glider_files`; ``hours`` may shorten
    it), dated with the record's own date (its first ``%start`` on UTC, the glider clock
    taken as UTC).

    Raises:
        LblError: a glider file missing or unreadable (naming it), or ``hours`` longer than
            the glider's record (giving its length).
    """
    if glider_files:
        flown = read_glider_files(glider_files).dives
        first, last = flown[0], flown[-1]
        offset = math.ceil(float(first.time_s[0]))
        end = last.start_s - first.start_s + float(last.time_s[-1])
        available = math.floor(end) - offset - GLIDER_RUN_ON_S
        duration = available if hours is None else hours * 3600.0
        if duration > available:
            dives_text = f"{len(flown)} dive{'s' if len(flown) > 1 else ''}"
            raise ConfigError(
                "--hours",
                f"{hours:g} h is longer than the glider's record ({dives_text}, "
                f"{duration_text(available)})",
            )
        start_s = first.start_s + offset  # the dive's own date
        return FieldDay(
            duration,
            seed,
            start_s,
            glider_files=tuple(glider_files),
            glider_offset_s=float(offset),
        )
    day = FieldDay(1.0, seed)
    duration = hours * 3600.0 if hours is not None else dives * day.dive_cycle_s()
    return dataclasses.replace(day, duration_s=duration)


def duration_text(seconds: float) -> str:
    """A duration as people say it: ``1 h 52 min``, ``12 min 5 s``, ``40 s``."""
    whole = round(seconds)
    hours, minutes, secs = whole // 3600, whole % 3600 // 60, whole % 60
    if hours:
        return f"{hours} h {minutes} min"
    return f"{minutes} min {secs} s" if minutes else f"{secs} s"
