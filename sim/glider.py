"""Room: simulation (ROS-free). The simulated glider's true motion: the report's unicycle
kinematics plus a dive profile.

Horizontal motion (Techy, Morgansen, Woolsey 2010, eqs 8–13, x north, y east):
    dN/dt = Va cos ψ + Vx(t, z),   dE/dt = Va sin ψ + Vy(t, z),   dψ/dt = u(t)
with Va the flow-relative horizontal speed and (Vx, Vy) the current. The current depends only on
time and depth, so position is a quadrature of the velocity, done with the trapezoid rule on a
fixed grid (default 1 s); heading, depth, pitch and roll are known in closed form on the grid.
`state_at` interpolates the grid linearly (heading unwrapped, then wrapped to [0, 2π)).

Units: s, m, m/s, rad; depth positive down; heading from north, clockwise.
"""

from __future__ import annotations

import bisect
import enum
import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lbl_estimator.constants import SECTION5_SPEED_MPS
from lbl_estimator.errors import ConfigError
from lbl_estimator.readers.seaglider import DiveRecord
from lbl_estimator.types import AttitudeSample

__all__ = [
    "DIVE_DEPTH_M",
    "M2_PERIOD_S",
    "SURFACE_S",
    "CurrentField",
    "DivePhase",
    "GliderParams",
    "GliderState",
    "GliderTrajectory",
    "TidalCurrent",
    "attitude_samples",
    "constant_current",
    "dive_depth",
    "dive_phase",
    "trajectory_from_dive",
]

M2_PERIOD_S = 12.42 * 3600.0
"""Period of the principal lunar semidiurnal tide M2, s."""

CurrentField = Callable[[float, float], tuple[float, float]]
"""current_at(t_s, depth_m) -> (north, east) current, m/s."""


def constant_current(north_mps: float, east_mps: float) -> CurrentField:
    """A current field that is the same everywhere and always."""

    def current_at(_t_s: float, _depth_m: float) -> tuple[float, float]:
        return north_mps, east_mps

    return current_at


@dataclass(frozen=True, slots=True)
class TidalCurrent:
    """Mean plus one tidal constituent along a fixed axis, the same at every depth.

    v(t) = mean + amplitude · cos(2π t / period + phase) · (cos direction, sin direction)

    Attributes:
        amplitude_mps: Tidal amplitude, m/s. direction_rad: Flood direction from north, rad.
        mean_north_mps, mean_east_mps: Residual current, m/s.
        period_s: Constituent period, s (default M2, 12.42 h). phase_rad: Phase at t = 0, rad.
    """

    amplitude_mps: float
    direction_rad: float
    mean_north_mps: float = 0.0
    mean_east_mps: float = 0.0
    period_s: float = M2_PERIOD_S
    phase_rad: float = 0.0

    def __call__(self, t_s: float, depth_m: float) -> tuple[float, float]:
        """(north, east) current at time t_s, m/s; depth_m is not used."""
        tide = self.amplitude_mps * math.cos(2.0 * math.pi * t_s / self.period_s + self.phase_rad)
        return (
            self.mean_north_mps + tide * math.cos(self.direction_rad),
            self.mean_east_mps + tide * math.sin(self.direction_rad),
        )


#: Depth of the simulated glider's dives, m (Port Susan, report Sec. 6: 100 m).
DIVE_DEPTH_M = 100.0
#: Time at the surface between two dives (GPS, communications), s.
SURFACE_S = 600.0


class DivePhase(enum.IntEnum):
    """Part of the dive cycle the glider is in."""

    DESCENT = 0
    APOGEE = 1
    CLIMB = 2
    SURFACE = 3


@dataclass(frozen=True, slots=True)
class GliderParams:
    """The simulated glider's flight. Defaults: 0.3 m/s (report Sec 2.2), 50-min dives to
    100 m (Port Susan, report Sec 6): 2 × 100 m / 0.068 m/s + 60 s apogee = 3001 s.

    Attributes:
        speed_mps: Flow-relative horizontal speed while submerged, m/s (0 at the surface).
        descent_rate_mps, climb_rate_mps: Vertical speeds, m/s, both positive.
        dive_depth_m: Depth of each dive, m.
        apogee_s: Time spent at the dive depth turning from descent to climb, s.
        surface_s: Time at the surface between dives (GPS, communications), s.
        turn_schedule: Piecewise-constant turn rate as ((start time s, rate rad/s), ...), first
            start 0, increasing; positive turns clockwise. The report's simulation uses
            0.9 °/s. No turning at the surface.
        turn_noise_rps: Std of a random turn-rate offset redrawn every turn_noise_interval_s
            (seeded), rad/s; 0 for none.
        turn_noise_interval_s: How long each random offset lasts, s.
        turn_rate_per_roll_per_s: |turn rate| / |roll|, 1/s, used to derive roll from the turn
            rate. Sign as the Seaglider flies: climbing, roll to starboard turns right;
            descending it turns left. sg561 dives 2–5 give 0.043–0.052 climbing, 0.003–0.038
            descending.
        max_roll_rad: Roll limit, rad.
    """

    speed_mps: float = SECTION5_SPEED_MPS
    descent_rate_mps: float = 0.068
    climb_rate_mps: float = 0.068
    dive_depth_m: float = DIVE_DEPTH_M
    apogee_s: float = 60.0
    surface_s: float = SURFACE_S
    turn_schedule: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
    turn_noise_rps: float = 0.0
    turn_noise_interval_s: float = 300.0
    turn_rate_per_roll_per_s: float = 0.04
    max_roll_rad: float = math.radians(30.0)

    def __post_init__(self) -> None:
        positive = (
            "descent_rate_mps",
            "climb_rate_mps",
            "dive_depth_m",
            "turn_noise_interval_s",
            "turn_rate_per_roll_per_s",
            "max_roll_rad",
        )
        for key in positive:
            if not getattr(self, key) > 0.0:
                raise ConfigError(key, f"must be > 0, got {getattr(self, key)}")
        for key in ("speed_mps", "apogee_s", "surface_s", "turn_noise_rps"):
            if not getattr(self, key) >= 0.0:
                raise ConfigError(key, f"must be ≥ 0, got {getattr(self, key)}")
        starts = [start for start, _ in self.turn_schedule]
        if not starts or starts[0] != 0.0 or np.any(np.diff(starts) <= 0.0):
            raise ConfigError("turn_schedule", "start times must begin at 0 and increase")
        if not all(math.isfinite(rate) for _, rate in self.turn_schedule):
            raise ConfigError("turn_schedule", "turn rates must be finite")

    @property
    def descent_s(self) -> float:
        """Duration of the descent, s."""
        return self.dive_depth_m / self.descent_rate_mps

    @property
    def climb_s(self) -> float:
        """Duration of the climb, s."""
        return self.dive_depth_m / self.climb_rate_mps

    @property
    def dive_s(self) -> float:
        """Surface to surface, s."""
        return self.descent_s + self.apogee_s + self.climb_s

    @property
    def cycle_s(self) -> float:
        """One dive plus the surface interval, s."""
        return self.dive_s + self.surface_s


@dataclass(frozen=True, slots=True)
class GliderState:
    """The glider's true state at one time (s, m, m/s, rad; heading in [0, 2π))."""

    time_s: float
    north_m: float
    east_m: float
    depth_m: float
    heading_rad: float
    speed_mps: float
    current_north_mps: float
    current_east_mps: float
    pitch_rad: float
    roll_rad: float
    turn_rate_rps: float


def _readonly(values: np.ndarray) -> np.ndarray:
    values = np.array(values, dtype=float)
    values.setflags(write=False)
    return values


@dataclass(frozen=True, eq=False)
class GliderTrajectory:
    """The true trajectory on a time grid. Build with `simulate` or `trajectory_from_dive`.

    Arrays share the grid `time_s`; `heading_rad` is unwrapped (continuous), `turn_rate_rps`
    is its rate on each grid interval (held at the last grid point).
    """

    time_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    depth_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    current_north_mps: np.ndarray
    current_east_mps: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    turn_rate_rps: np.ndarray

    @classmethod
    def from_attitude(
        cls,
        time_s: np.ndarray,
        *,
        depth_m: np.ndarray,
        heading_rad: np.ndarray,
        speed_mps: np.ndarray,
        pitch_rad: np.ndarray,
        roll_rad: np.ndarray,
        current_at: CurrentField,
        start_ne_m: tuple[float, float] = (0.0, 0.0),
    ) -> GliderTrajectory:
        """Integrate eqs 8–9 (trapezoid rule) over a grid of attitude and speed samples.

        heading_rad must be unwrapped; all arrays share the strictly increasing grid time_s.
        """
        time_s = np.asarray(time_s, dtype=float)
        if time_s.ndim != 1 or time_s.size < 2 or np.any(np.diff(time_s) <= 0.0):
            raise ValueError("time_s must be 1-D, at least 2 points, strictly increasing")
        current = np.array(
            [current_at(float(t), float(z)) for t, z in zip(time_s, depth_m, strict=True)]
        )
        velocity_n = speed_mps * np.cos(heading_rad) + current[:, 0]
        velocity_e = speed_mps * np.sin(heading_rad) + current[:, 1]
        dt = np.diff(time_s)
        north = start_ne_m[0] + np.concatenate(
            ([0.0], np.cumsum(0.5 * dt * (velocity_n[1:] + velocity_n[:-1])))
        )
        east = start_ne_m[1] + np.concatenate(
            ([0.0], np.cumsum(0.5 * dt * (velocity_e[1:] + velocity_e[:-1])))
        )
        turn_rate = np.diff(heading_rad) / dt
        arrays = (
            time_s,
            north,
            east,
            depth_m,
            heading_rad,
            speed_mps,
            current[:, 0],
            current[:, 1],
            pitch_rad,
            roll_rad,
            np.append(turn_rate, turn_rate[-1]),
        )
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise ValueError("non-finite value in the trajectory (check the current field)")
        return cls(*(_readonly(a) for a in arrays))

    @classmethod
    def simulate(
        cls,
        params: GliderParams,
        current_at: CurrentField,
        duration_s: float,
        *,
        start_ne_m: tuple[float, float] = (0.0, 0.0),
        initial_heading_rad: float = 0.0,
        dt_s: float = 1.0,
        seed: int = 0,
    ) -> GliderTrajectory:
        """Fly repeated dives (descent, apogee, climb, surface) from the surface at t = 0.

        Pitch is the flight-path angle ±atan(w / Va) (angle of attack neglected); roll follows
        the turn rate (see GliderParams.turn_rate_per_roll_per_s). Deterministic for a seed.
        """
        if not duration_s > 0.0 or not dt_s > 0.0:
            raise ValueError("duration_s and dt_s must be > 0")
        steps = math.ceil(duration_s / dt_s)
        time_s = np.arange(steps + 1) * dt_s
        phase = dive_phase(params, time_s)
        midpoints = time_s[:-1] + 0.5 * dt_s
        rates = _turn_rate(params, midpoints, seed)
        rates[dive_phase(params, midpoints) == DivePhase.SURFACE] = 0.0
        heading = initial_heading_rad + np.concatenate(([0.0], np.cumsum(rates * dt_s)))
        turn_rate = np.append(rates, rates[-1])
        descending = phase == DivePhase.DESCENT
        climbing = phase == DivePhase.CLIMB
        flying = descending | climbing
        pitch = np.zeros_like(time_s)
        pitch[descending] = -math.atan2(params.descent_rate_mps, params.speed_mps)
        pitch[climbing] = math.atan2(params.climb_rate_mps, params.speed_mps)
        roll_per_rate = np.where(descending, -1.0, 1.0) / params.turn_rate_per_roll_per_s
        roll = np.where(
            flying,
            np.clip(turn_rate * roll_per_rate, -params.max_roll_rad, params.max_roll_rad),
            0.0,
        )
        speed = np.where(phase == DivePhase.SURFACE, 0.0, params.speed_mps)
        return cls.from_attitude(
            time_s,
            depth_m=dive_depth(params, time_s),
            heading_rad=heading,
            speed_mps=speed,
            pitch_rad=pitch,
            roll_rad=roll,
            current_at=current_at,
            start_ne_m=start_ne_m,
        )

    @functools.cached_property
    def _grid_s(self) -> list[float]:
        """``time_s`` as a list (for the grid search)."""
        return self.time_s.tolist()  # type: ignore[no-any-return]

    @functools.cached_property
    def _interpolated_columns(self) -> np.ndarray:
        """The columns state_at interpolates, side by side (grid points x 9)."""
        return np.column_stack(
            [
                self.north_m,
                self.east_m,
                self.depth_m,
                self.heading_rad,
                self.speed_mps,
                self.current_north_mps,
                self.current_east_mps,
                self.pitch_rad,
                self.roll_rad,
            ]
        )

    @functools.cached_property
    def _positions(self) -> list[list[float]]:
        """(north, east, depth) at each grid point as lists (for position_at)."""
        return self._interpolated_columns[:, :3].tolist()  # type: ignore[no-any-return]

    def _grid_index(self, t_s: float) -> int:
        """The grid interval holding t_s (the last one for its end); ValueError outside the
        grid. Searched on a list of floats: bisect's index is searchsorted's, found cheaper."""
        grid = self._grid_s
        if not grid[0] <= t_s <= grid[-1]:
            raise ValueError(
                f"t = {t_s} s outside the trajectory [{self.time_s[0]}, {self.time_s[-1]}] s"
            )
        return min(max(bisect.bisect_right(grid, t_s) - 1, 0), len(grid) - 2)

    def position_at(self, t_s: float) -> tuple[float, float, float]:
        """(north, east, depth) of :meth:`state_at`, the same floats, without the rest."""
        grid = self._grid_s
        index = self._grid_index(t_s)
        start, end = self._positions[index : index + 2]
        span_s = grid[index + 1] - grid[index]
        offset_s = t_s - grid[index]
        return (
            (end[0] - start[0]) / span_s * offset_s + start[0],
            (end[1] - start[1]) / span_s * offset_s + start[1],
            (end[2] - start[2]) / span_s * offset_s + start[2],
        )

    def state_at(self, t_s: float) -> GliderState:
        """True state at t_s (linear interpolation of the grid); ValueError outside the grid."""
        grid = self.time_s
        index = self._grid_index(t_s)
        # np.interp's formula on all columns at once (one grid search instead of nine).
        table = self._interpolated_columns
        slope = (table[index + 1] - table[index]) / (grid[index + 1] - grid[index])
        values = slope * (t_s - grid[index]) + table[index]
        north, east, depth, heading, speed, current_n, current_e, pitch, roll = values.tolist()
        return GliderState(
            time_s=t_s,
            north_m=north,
            east_m=east,
            depth_m=depth,
            heading_rad=heading % (2.0 * math.pi),
            speed_mps=speed,
            current_north_mps=current_n,
            current_east_mps=current_e,
            pitch_rad=pitch,
            roll_rad=roll,
            turn_rate_rps=float(self.turn_rate_rps[index]),
        )


def dive_phase(params: GliderParams, time_s: np.ndarray) -> np.ndarray:
    """DivePhase value at each time (s since the first dive began)."""
    in_cycle = np.mod(np.asarray(time_s, dtype=float), params.cycle_s)
    edges = np.cumsum([params.descent_s, params.apogee_s, params.climb_s])
    return np.searchsorted(edges, in_cycle, side="right")


def dive_depth(params: GliderParams, time_s: np.ndarray) -> np.ndarray:
    """Depth of the dive profile at each time, m: down at the descent rate, hold, up, surface."""
    in_cycle = np.mod(np.asarray(time_s, dtype=float), params.cycle_s)
    climb_start = params.descent_s + params.apogee_s
    down = np.minimum(in_cycle * params.descent_rate_mps, params.dive_depth_m)
    up = params.dive_depth_m - (in_cycle - climb_start) * params.climb_rate_mps
    return np.clip(np.where(in_cycle < climb_start, down, up), 0.0, params.dive_depth_m)


def _turn_rate(params: GliderParams, time_s: np.ndarray, seed: int) -> np.ndarray:
    """Scheduled turn rate plus the seeded random offset at each time, rad/s."""
    starts = np.array([start for start, _ in params.turn_schedule])
    rates = np.array([rate for _, rate in params.turn_schedule])
    scheduled = rates[np.searchsorted(starts, time_s, side="right") - 1]
    if params.turn_noise_rps == 0.0:
        return scheduled
    block = (time_s // params.turn_noise_interval_s).astype(int)
    offsets = np.random.default_rng(seed).normal(0.0, params.turn_noise_rps, block.max() + 1)
    return scheduled + offsets[block]


def trajectory_from_dive(
    dive: DiveRecord | Sequence[DiveRecord],
    current_at: CurrentField,
    *,
    start_ne_m: tuple[float, float] = (0.0, 0.0),
    dt_s: float = 1.0,
    min_pitch_rad: float = math.radians(5.0),
    max_speed_mps: float = 0.6,
) -> GliderTrajectory:
    """The glider flying a real dive, or several in time order: depth, true heading, pitch and
    roll from the records.

    Time is s since the (first) dive's start (the record's time_s; a later dive's samples at
    its own start minus the first's, plus its time_s). Between two records the glider has
    the vertical speed w = Δdepth/Δt and the mean pitch θ of the pair; its flow-relative
    horizontal speed follows the glide slope, speed = |w| / tan(max(|θ|, min_pitch_rad)),
    capped at max_speed_mps, and is 0 when w and θ disagree in sign (e.g. pitched down while
    rising at the surface). Heading is interpolated the short way round, depth and attitude
    linearly, on a grid of step ≤ dt_s that contains every record time.
    """
    dives = (dive,) if isinstance(dive, DiveRecord) else tuple(dive)
    record_t = np.concatenate([d.start_s - dives[0].start_s + d.time_s for d in dives])
    if np.any(np.diff(record_t) <= 0.0):
        raise ConfigError("glider_files", "the dives overlap or are not in time order")
    depth_m = np.concatenate([d.depth_m for d in dives])
    heading = np.unwrap(np.radians(np.concatenate([d.heading_true_deg for d in dives])))
    pitch = np.radians(np.concatenate([d.pitch_deg for d in dives]))
    roll = np.radians(np.concatenate([d.roll_deg for d in dives]))
    w = np.diff(depth_m) / np.diff(record_t)
    pitch_mid = 0.5 * (pitch[1:] + pitch[:-1])
    glide_speed = np.minimum(
        np.abs(w) / np.tan(np.maximum(np.abs(pitch_mid), min_pitch_rad)), max_speed_mps
    )
    interval_speed = np.where(w * pitch_mid < 0.0, glide_speed, 0.0)
    time_s = _refine(record_t, dt_s)
    interval = np.clip(np.searchsorted(record_t, time_s, side="right") - 1, 0, w.size - 1)
    return GliderTrajectory.from_attitude(
        time_s,
        depth_m=np.interp(time_s, record_t, depth_m),
        heading_rad=np.interp(time_s, record_t, heading),
        speed_mps=interval_speed[interval],
        pitch_rad=np.interp(time_s, record_t, pitch),
        roll_rad=np.interp(time_s, record_t, roll),
        current_at=current_at,
        start_ne_m=start_ne_m,
    )


def _refine(times: np.ndarray, dt_s: float) -> np.ndarray:
    """The given times plus evenly spaced points so no step exceeds dt_s."""
    pieces = [
        np.linspace(t0, t1, max(1, math.ceil((t1 - t0) / dt_s)), endpoint=False)
        for t0, t1 in itertools.pairwise(times)
    ]
    return np.concatenate([*pieces, times[-1:]])


def attitude_samples(
    trajectory: GliderTrajectory,
    interval_s: float,
    compass_noise_rad: float = 0.0,
    seed: int = 0,
) -> tuple[AttitudeSample, ...]:
    """Attitude records every interval_s from the trajectory's start, with optional Gaussian
    compass noise (std compass_noise_rad, seeded) on the heading, wrapped to [0, 2π)."""
    if not interval_s > 0.0 or not compass_noise_rad >= 0.0:
        raise ValueError("interval_s must be > 0 and compass_noise_rad ≥ 0")
    times = np.arange(trajectory.time_s[0], trajectory.time_s[-1] + 1e-9, interval_s)
    noise = np.random.default_rng(seed).normal(0.0, compass_noise_rad, times.size)
    samples = []
    for t, heading_noise in zip(times, noise, strict=True):
        state = trajectory.state_at(float(t))
        samples.append(
            AttitudeSample(
                time_s=float(t),
                depth_m=state.depth_m,
                heading_rad=(state.heading_rad + heading_noise) % (2.0 * math.pi),
                roll_rad=state.roll_rad,
                pitch_rad=state.pitch_rad,
                turn_rate_rps=state.turn_rate_rps,
            )
        )
    return tuple(samples)
