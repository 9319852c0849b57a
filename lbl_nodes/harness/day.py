"""Room: harness. One simulated field day (:class:`FieldDay`) and every node's configuration
for it.

The default day is the report's Port Susan setting (Techy, Morgansen & Woolsey 2010, Secs. 2.3
and 6): three nodes 1 km apart with transponders at 20 m, a 12 s ranging cycle (three 4 s
windows), a glider doing 50-minute dives to 100 m (10 min at the surface between dives), a
semidiurnal tidal current, and a synthetic Port Susan-like CTD cast with a fresh surface lens
(Fig. 3 shows the real one; only its shape is imitated here). The channel uses the cast's
sound-speed profile (harmonic mean along each path), the estimator the same cast through its
effective speed. :func:`field_day_from_args` is the day of a command line: ``dives`` dive
cycles (default 3) or ``hours``, or a real Seaglider dive's record.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from lbl_estimator.errors import ConfigError
from lbl_estimator.sound_speed import SoundSpeedProfile
from lbl_nodes.params import (
    DeckBoxEmulatorConfig,
    EstimatorNodeConfig,
    GliderNodeConfig,
    GpsEmulatorConfig,
    RangingNodeConfig,
)
from lbl_nodes.topics import DEFAULT_SIM_START_S
from sim.glider import GliderParams, TidalCurrent
from sim.seaglider_files import load_dive

__all__ = [
    "PORT_SUSAN_CAST",
    "PORT_SUSAN_TIDE",
    "CtdCast",
    "FieldDay",
    "buoy_configs",
    "dive_cycle_s",
    "estimator_mapping",
    "field_day_from_args",
    "glider_config",
    "ranging_config",
]


class CtdCast(NamedTuple):
    """A CTD cast: depth (m, positive down), in-situ temperature (°C), practical salinity (psu)."""

    depth_m: tuple[float, ...]
    temperature_c: tuple[float, ...]
    salinity_psu: tuple[float, ...]


#: Synthetic Port Susan-like cast (not the report's data): a warm, fresh lens over the top
#: ~10 m (river and snow-melt water, report Secs. 2.1 and 6), then nearly uniform water down
#: to the ~110 m bottom. Mackenzie (1981) gives 1477-1483 m/s.
PORT_SUSAN_CAST = CtdCast(
    depth_m=(0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 50.0, 75.0, 100.0, 110.0),
    temperature_c=(14.0, 13.2, 11.8, 10.6, 10.1, 9.8, 9.6, 9.4, 9.2, 9.1, 9.1),
    salinity_psu=(25.5, 26.6, 28.2, 29.3, 29.7, 29.9, 30.0, 30.1, 30.2, 30.3, 30.3),
)

#: A semidiurnal (M2) tide along the bay (20° from north), 5 cm/s, with a small residual;
#: at phase 0 the glider's tidal excursion (±360 m) stays centred on its start.
PORT_SUSAN_TIDE = TidalCurrent(
    amplitude_mps=0.05, direction_rad=math.radians(20.0), mean_north_mps=0.005, mean_east_mps=-0.01
)


@dataclass(frozen=True)
class FieldDay:
    """One simulated day (defaults: the report's Port Susan setting; see the module docstring).

    Attributes:
        duration_s: Simulated length, s (the last step is at start + duration).
        seed: Seed of everything random (channel, compass, buoy swings, turn noise).
        start_time_s: Simulated UTC time of the first step, s since the epoch.
        eng_path: A Seaglider .eng (with its .log beside it) to fly, or None (dive profile).
        glider_offset_s: Trajectory time at the start, s (profile: 0 = start of a dive).
        dive_depth_m, surface_s, speed_mps, turn_rate_dps: Dive profile (50-minute dives at
            the default 0.068 m/s vertical speed, report Sec. 6; 0.3 m/s, Sec. 2.2).
        node_spacing_m: Side of the equilateral triangle of nodes, m, centred on the origin.
        transponder_depth_m: Depth of the node transducers, m (report Sec. 6: 20 m).
        tide: The current (m/s) at time t since the start.
        cast: The CTD cast for the sound-speed profile (channel and estimator).
        truth_interval_s: Interval of the true state on /sim/glider/truth, s (5 s: linear
            interpolation between records is then within millimetres of the true track).
        estimator_release_period_s: How often the estimator checks its queue without new
            input, s (simulated; every arrival checks it too).
        estimator_diagnostics_period_s: Period of the estimator's /diagnostics, s (simulated).
        diagnostics_period_s: Period of the /diagnostics of the recorder, the emulators and the
            glider, s (simulated; the ranging nodes publish theirs after the first measurement
            in each period).
        split_minutes: Bag split length, minutes of record time.
        recorder_flush_s: The recorder puts the open split on disk every this long of record
            time, s (its default, 10 s, would mean an fsync every ~20 ms of wall time here).
        delivery_interval_s: The estimator and the recorder are drained (and their
            simulated-time timers run) at most this often, s (simulated; see
            :class:`InProcessMaster`): fewer, fuller executor waits.
    """

    duration_s: float
    seed: int = 0
    start_time_s: float = DEFAULT_SIM_START_S
    eng_path: str | None = None
    glider_offset_s: float = 0.0
    dive_depth_m: float = 100.0
    surface_s: float = 600.0
    speed_mps: float = 0.3
    turn_rate_dps: float = 0.1
    node_spacing_m: float = 1000.0
    transponder_depth_m: float = 20.0
    tide: TidalCurrent = PORT_SUSAN_TIDE
    cast: CtdCast = PORT_SUSAN_CAST
    truth_interval_s: float = 5.0
    estimator_release_period_s: float = 5.0
    estimator_diagnostics_period_s: float = 10.0
    diagnostics_period_s: float = 60.0
    split_minutes: float = 60.0
    recorder_flush_s: float = 600.0
    delivery_interval_s: float = 6.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError("duration_s", f"must be > 0 s, got {self.duration_s}")
        # A message waits at most the interval plus the gap to the next step (<= 1 s: the GPS
        # emulators step every second) and must reach the estimator within its latency.
        latency_s = EstimatorNodeConfig.latency_s
        if not 0.0 <= self.delivery_interval_s < latency_s - 1.0:
            raise ConfigError(
                "delivery_interval_s",
                f"must be >= 0 s and < the estimator's latency_s - 1 s ({latency_s - 1.0} s), "
                f"got {self.delivery_interval_s}",
            )

    def sound_speed(self) -> SoundSpeedProfile:
        """The cast's sound-speed profile (Mackenzie 1981)."""
        return SoundSpeedProfile.from_ctd(*self.cast)

    def anchors_ne(self) -> tuple[tuple[float, float], ...]:
        """(north, east) m of the three node anchors: north, then clockwise every 120°."""
        radius = self.node_spacing_m / math.sqrt(3.0)
        bearings = (math.radians(b) for b in (0.0, 120.0, 240.0))
        return tuple((radius * math.cos(b), radius * math.sin(b)) for b in bearings)


def dive_cycle_s(day: FieldDay) -> float:
    """One dive plus its surface interval in the day's profile, s."""
    params = GliderParams(speed_mps=day.speed_mps, dive_depth_m=day.dive_depth_m)
    return params.dive_s + day.surface_s


def field_day_from_args(
    hours: float | None, dives: int, glider_log: str | None, seed: int
) -> FieldDay:
    """The day of the command line: ``hours`` (if given) sets the length, else ``dives``
    cycles of the profile, or the whole ``glider_log`` record (``hours`` may shorten it)."""
    if glider_log is not None:
        dive = load_dive(glider_log)
        offset = math.ceil(float(dive.time_s[0]))
        available = math.floor(float(dive.time_s[-1])) - offset
        duration = available if hours is None else hours * 3600.0
        if duration > available:
            raise ConfigError("--hours", f"{glider_log} covers {available:.0f} s of flight only")
        return FieldDay(duration, seed, eng_path=glider_log, glider_offset_s=float(offset))
    day = FieldDay(1.0, seed)
    duration = hours * 3600.0 if hours is not None else dives * dive_cycle_s(day)
    return dataclasses.replace(day, duration_s=duration)


# -- the node configs of a day ------------------------------------------------------------------
def buoy_configs(day: FieldDay) -> tuple[list[GpsEmulatorConfig], list[DeckBoxEmulatorConfig]]:
    """The GPS and deck-box emulator configs of the three nodes."""
    gps, deck = [], []
    for index, (north, east) in enumerate(day.anchors_ne()):
        node_id = index + 1
        buoy = {
            "node_id": node_id,
            "anchor_north_m": north,
            "anchor_east_m": east,
            "buoy_seed": day.seed * 10 + node_id,
            "diagnostics_period_s": day.diagnostics_period_s,
        }
        gps.append(GpsEmulatorConfig(**buoy))
        deck.append(
            DeckBoxEmulatorConfig(
                **buoy,
                transponder_depth_m=day.transponder_depth_m,
                sim_start_time_s=day.start_time_s,
            )
        )
    return gps, deck


def ranging_config(
    day: FieldDay, node_id: int, deck_box_url: str, gps_url: str
) -> RangingNodeConfig:
    """A ranging node in step with the simulation, on the emulators' ptys."""
    return RangingNodeConfig(
        node_id=node_id,
        slot_index=node_id - 1,
        deck_box_url=deck_box_url,
        gps_url=gps_url,
        transponder_depth_m=day.transponder_depth_m,
        pre_ping_pause_s=0.0,
        diagnostics_period_s=day.diagnostics_period_s,
        sim_sync=True,
    )


def glider_config(day: FieldDay) -> GliderNodeConfig:
    """The glider: the dive profile, or the Seaglider record of ``day.eng_path``."""
    return GliderNodeConfig(
        trajectory="seaglider" if day.eng_path else "profile",
        eng_path=day.eng_path or "",
        trajectory_offset_s=day.glider_offset_s,
        duration_s=day.duration_s + 60.0,
        speed_mps=day.speed_mps,
        dive_depth_m=day.dive_depth_m,
        surface_s=day.surface_s,
        turn_rate_dps=day.turn_rate_dps,
        truth_interval_s=day.truth_interval_s,
        seed=day.seed,
        diagnostics_period_s=day.diagnostics_period_s,
        sim_start_time_s=day.start_time_s,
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
