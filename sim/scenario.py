"""Room: simulation (ROS-free). The one definition of a simulated field day.

A :class:`FieldDay` is pure data: how long, which seed, where the three surface nodes are and
how deep their transducers hang, how the glider flies (a dive profile or a real Seaglider
dive's record), the tide and the CTD cast. Every run of a day (``lbl field-day`` in one process,
``lbl launch sim`` and ``--faults`` as separate processes) turns it into the nodes'
configurations the same way (:mod:`lbl_nodes.harness.day`).

The default day is the report's Port Susan setting (Techy, Morgansen & Woolsey 2010, Secs. 2.3
and 6): three nodes 1 km apart with transponders at 20 m, a glider doing 50-minute dives to
100 m (10 min at the surface between dives), a semidiurnal tidal current, and a synthetic Port
Susan-like CTD cast with a fresh surface lens (Fig. 3 shows the real one; only its shape is
imitated here). The acoustic channel uses the cast's sound-speed profile (harmonic mean along
each path), the estimator the same cast through its effective speed. The day starts at
:data:`~lbl_estimator.constants.DEFAULT_SIM_START_S`, the date of the report's field data, which
the simulated nodes' configurations default to too.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from lbl_estimator.constants import (
    DEFAULT_SIM_START_S,
    SECTION5_SPEED_MPS,
    TRANSPONDER_DEPTH_M,
)
from lbl_estimator.errors import ConfigError, ReadError
from lbl_estimator.readers.yaml_input import load_yaml
from lbl_estimator.sound_speed import SoundSpeedProfile
from sim.glider import DIVE_DEPTH_M, SURFACE_S, GliderParams, TidalCurrent

__all__ = [
    "PORT_SUSAN_CAST",
    "PORT_SUSAN_TIDE",
    "CtdCast",
    "FieldDay",
    "load_field_day",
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
        glider_files: Seaglider dives to fly, joined in time order (files or folders: a .eng
            with its .log beside it, or a basestation .nc); empty: the dive profile.
        glider_offset_s: Trajectory time at the start, s (profile: 0 = start of a dive).
        dive_depth_m, surface_s, speed_mps, turn_rate_dps: Dive profile (50-minute dives at
            the default 0.068 m/s vertical speed, report Sec. 6; 0.3 m/s, Sec. 2.2).
        node_spacing_m: Side of the equilateral triangle of nodes, m, centred on the origin.
        transponder_depth_m: Depth of the node transducers, m (report Sec. 6: 20 m).
        tide: The current (m/s) at time t since the start.
        cast: The CTD cast for the sound-speed profile (channel and estimator).
        glider_live_attitude: The glider publishes its attitude live under water, which no
            real glider can (for the tests of that path); by default it is silent and writes
            each dive's files at its surfacing, as a real one.
    """

    duration_s: float
    seed: int = 0
    start_time_s: float = DEFAULT_SIM_START_S
    glider_files: tuple[str, ...] = ()
    glider_offset_s: float = 0.0
    dive_depth_m: float = DIVE_DEPTH_M
    surface_s: float = SURFACE_S
    speed_mps: float = SECTION5_SPEED_MPS
    turn_rate_dps: float = 0.1
    node_spacing_m: float = 1000.0
    transponder_depth_m: float = TRANSPONDER_DEPTH_M
    tide: TidalCurrent = PORT_SUSAN_TIDE
    cast: CtdCast = PORT_SUSAN_CAST
    glider_live_attitude: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError("duration_s", f"must be > 0 s, got {self.duration_s}")

    def sound_speed(self) -> SoundSpeedProfile:
        """The cast's sound-speed profile (Mackenzie 1981)."""
        return SoundSpeedProfile.from_ctd(*self.cast)

    def anchors_ne(self) -> tuple[tuple[float, float], ...]:
        """(north, east) m of the three node anchors: north, then clockwise every 120°."""
        radius = self.node_spacing_m / math.sqrt(3.0)
        bearings = (math.radians(b) for b in (0.0, 120.0, 240.0))
        return tuple((radius * math.cos(b), radius * math.sin(b)) for b in bearings)

    def dive_cycle_s(self) -> float:
        """One dive plus its surface interval in the day's profile, s."""
        params = GliderParams(speed_mps=self.speed_mps, dive_depth_m=self.dive_depth_m)
        return params.dive_s + self.surface_s

    def to_mapping(self) -> dict[str, Any]:
        """The day as plain data (YAML): the tide and the cast as mappings, tuples as lists."""
        mapping = dataclasses.asdict(self)
        mapping["tide"] = dataclasses.asdict(self.tide)
        mapping["glider_files"] = list(self.glider_files)
        mapping["cast"] = {key: list(values) for key, values in self.cast._asdict().items()}
        return mapping

    @classmethod
    def from_mapping(cls, mapping: Any, source: str = "day") -> FieldDay:
        """The day of :meth:`to_mapping`'s data (missing keys: the defaults).

        Raises:
            ConfigError: naming the key (``day.tide.period_s``) of anything unknown or wrong.
        """
        fields = _fields(cls, mapping, source)
        values: dict[str, Any] = {}
        for name, value in fields.items():
            key = f"{source}.{name}"
            if name == "tide":
                tide = _fields(TidalCurrent, value, key)
                values[name] = TidalCurrent(
                    **{k: _number(v, f"{key}.{k}") for k, v in tide.items()}
                )
            elif name == "cast":
                values[name] = _cast(value, key)
            elif name == "seed":
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ConfigError(key, f"must be an integer, got {value!r}")
                values[name] = value
            elif name == "glider_files":
                if not isinstance(value, list | tuple) or not all(
                    isinstance(path, str) for path in value
                ):
                    raise ConfigError(key, f"must be a list of file names, got {value!r}")
                values[name] = tuple(value)
            elif name == "glider_live_attitude":
                if not isinstance(value, bool):
                    raise ConfigError(key, f"must be true or false, got {value!r}")
                values[name] = value
            else:
                values[name] = _number(value, key)
        return cls(**values)


def load_field_day(path: str | Path) -> FieldDay:
    """The day saved in a YAML file (:meth:`FieldDay.to_mapping`); ConfigError names what is
    wrong."""
    try:
        data = load_yaml(path)
    except ReadError as err:
        raise ConfigError.unreadable(err) from err
    return FieldDay.from_mapping(data, str(path))


def _fields(cls: type, mapping: Any, source: str) -> dict[str, Any]:
    """``mapping`` checked against the fields of ``cls`` (a dataclass or NamedTuple)."""
    if not isinstance(mapping, dict):
        raise ConfigError(source, f"must be a mapping, got {mapping!r}")
    known = set(typing.get_type_hints(cls))
    unknown = sorted(set(mapping) - known)
    if unknown:
        raise ConfigError(f"{source}.{unknown[0]}", f"unknown key (known: {sorted(known)})")
    return dict(mapping)


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(key, f"must be a finite number, got {value!r}")
    return float(value)


def _cast(value: Any, key: str) -> CtdCast:
    columns = _fields(CtdCast, value, key)
    if set(columns) != set(CtdCast._fields):
        raise ConfigError(key, f"needs {list(CtdCast._fields)}")
    parsed = {}
    for name, column in columns.items():
        if not isinstance(column, list | tuple) or not column:
            raise ConfigError(f"{key}.{name}", f"must be a list of numbers, got {column!r}")
        parsed[name] = tuple(_number(v, f"{key}.{name}") for v in column)
    if len({len(column) for column in parsed.values()}) != 1:
        raise ConfigError(key, "its columns must have one length")
    return CtdCast(**parsed)
