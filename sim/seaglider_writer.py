"""Simulated Seaglider dive files: one simulated dive written as the basestation's `.eng` and
`.log`, sampled as a Seaglider samples, so that the simulated day is post-processed from the
glider's files exactly as a real one (issue 10 item 5).

Simulation room (sim/): imports only lbl_estimator. The files are what
``lbl_estimator.readers.seaglider`` reads (formats documented there and in the shared real
files); every value is written at the precision the real files use (elaps_t, depth in cm,
angles: 3 decimals; GPS DDMM.mmm: 3 decimals of minute, 1.85 m of latitude).

Sampling, imitating the shared real files (seeded):

- the interval is set by depth band (the glider's science table): sg561 (Lofoten 2016) logs
  every 30 s at every depth (`SG561_SAMPLING`, the default); sg236 (NANOOS 2023) every 5 s
  above 120 m and 10 s below (`SG236_SAMPLING`);
- each interval has a jitter of a few ms (sg236: 4.99–5.09 s) and, with the probability the
  real files show, a motor move delays a sample by 1–9 s (sg236: 14.2 s and 13.0 s among 676
  intervals of 5–10 s; sg561: 31–33 s among 30 s);
- across apogee the VBD pump delays the sample by 5–15 s more (sg236: 17.9 s at 181 m);
- the first sample comes 5–45 s after the dive starts (sg561: 42.6 s).

Clock and date: `%start` and `elaps_t` are written on the glider's own clock, ahead of UTC by
``clock_offset_s`` (a reader given the same offset gets UTC back); `%start` is whole seconds,
as the glider writes it. Trajectory time 0 is UTC ``epoch_s`` (the simulated day's real date).

Surface fixes: `$GPS1` 2–5 min and `$GPS2` 15–40 s before the dive starts, `$GPS` 30–120 s
after it ends (within the trajectory), at whole seconds of UTC, at the true position plus
Gaussian noise of HDOP × UERE / √2 per axis with HDOP drawn from 0.8–2.0 (the shared fixes
show 0.8–2.0) — the rule the reader's DRMS assumes.

No `.nc`: h5py writes HDF5, and our reader would take it, but a faithful basestation netCDF-4
needs the netCDF library's dimension bookkeeping (`_Netcdf4Dimid`, `_Netcdf4Coordinates`,
`DIMENSION_LIST` references; not checkable here without netCDF-C) and about 560 products of the
basestation's processing (corrected CTD, its flight models, QC flags) that the simulation does
not compute; a file with only the attitude variables would look like a basestation product
without being one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from lbl_estimator.errors import ConfigError
from lbl_estimator.glider_dives import GPS_UERE_M
from lbl_estimator.readers.seaglider import FlightModelParams
from sim.glider import GliderTrajectory

__all__ = [
    "SG236_SAMPLING",
    "SG561_SAMPLING",
    "GliderFileSpec",
    "SamplingPlan",
    "SimulatedDive",
    "dives_of",
    "sample_times",
    "write_dive_files",
]

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


@dataclass(frozen=True, slots=True)
class SamplingPlan:
    """When the simulated glider logs a sample.

    Attributes:
        bands: ((from depth m, interval s), ...), first depth 0, increasing: the interval used
            below each depth.
        jitter_s: Std of the Gaussian jitter of each interval, s.
        pause_probability: Chance that a motor move delays a sample.
        pause_s: (min, max) of that delay, s (uniform).
        apogee_pause_s: (min, max) extra delay of the interval across apogee, s (uniform).
        first_sample_s: (min, max) time of the first sample after the dive start, s (uniform).
    """

    bands: tuple[tuple[float, float], ...]
    jitter_s: float = 0.02
    pause_probability: float = 0.01
    pause_s: tuple[float, float] = (1.0, 9.0)
    apogee_pause_s: tuple[float, float] = (5.0, 15.0)
    first_sample_s: tuple[float, float] = (5.0, 45.0)

    def __post_init__(self) -> None:
        depths = [depth for depth, _ in self.bands]
        if not depths or depths[0] != 0.0 or np.any(np.diff(depths) <= 0.0):
            raise ConfigError("bands", "depths must start at 0 and increase")
        if not all(interval > 0.0 for _, interval in self.bands):
            raise ConfigError("bands", "intervals must be > 0")
        for key in ("pause_s", "apogee_pause_s", "first_sample_s"):
            low, high = getattr(self, key)
            if not 0.0 <= low <= high:
                raise ConfigError(key, f"need 0 ≤ min ≤ max, got {low}, {high}")
        if not (self.jitter_s >= 0.0 and 0.0 <= self.pause_probability <= 1.0):
            raise ConfigError("jitter_s", "jitter ≥ 0 and probability in [0, 1]")

    def interval_at(self, depth_m: float) -> float:
        """The band interval at a depth, s."""
        return next(interval for depth, interval in reversed(self.bands) if depth_m >= depth)


#: sg561, Lofoten 2016: every 30 s at every depth, motor moves delaying a sample by 1–3 s.
SG561_SAMPLING = SamplingPlan(bands=((0.0, 30.0),), pause_probability=0.03, pause_s=(1.0, 3.0))
#: sg236, NANOOS 2023: every 5 s above 120 m, 10 s below.
SG236_SAMPLING = SamplingPlan(bands=((0.0, 5.0), (120.0, 10.0)))
#: sg561's logged flight-model constants (p5610002.log).
SG561_FLIGHT_MODEL = FlightModelParams(
    hd_a=0.0038360001, hd_b=0.010078, hd_c=9.8500004e-06, mass_kg=53.425, rho_kg_m3=1028.0
)


@dataclass(frozen=True, slots=True)
class GliderFileSpec:
    """The simulated glider as its files describe it.

    Attributes:
        glider_id: Serial number (`%glider`, `$ID`).
        clock_offset_s: How far the glider's clock is ahead of UTC, s.
        magnetic_variation_deg: Variation written in the fixes (1 decimal, positive east); the
            compass heading written is true minus it.
        sampling: When samples are logged.
        flight_model: The constants written (`$HD_A`, `$HD_B`, `$HD_C`, `$MASS`, `$RHO`).
        hdop_range: (min, max) of the fixes' HDOP (uniform, 1 decimal).
    """

    glider_id: int = 561
    clock_offset_s: float = 0.0
    magnetic_variation_deg: float = 0.0
    sampling: SamplingPlan = SG561_SAMPLING
    flight_model: FlightModelParams = SG561_FLIGHT_MODEL
    hdop_range: tuple[float, float] = (0.8, 2.0)


@dataclass(frozen=True, slots=True)
class SimulatedDive:
    """One dive of a simulated trajectory (trajectory times, s).

    Attributes:
        trajectory: The true motion (sim.glider); it must cover start_s to end_s, and the fixes
            fall inside it (clipped to its ends).
        dive_number: `%dive`, `$DIVE`.
        start_s, end_s: Dive start (leaving the surface) and end (back at the surface).
    """

    trajectory: GliderTrajectory
    dive_number: int
    start_s: float
    end_s: float

    def __post_init__(self) -> None:
        grid = self.trajectory.time_s
        if not grid[0] <= self.start_s < self.end_s <= grid[-1]:
            raise ConfigError("start_s/end_s", f"need {grid[0]} ≤ start < end ≤ {grid[-1]} s")


def dives_of(trajectory: GliderTrajectory, surface_depth_m: float = 1.0) -> list[SimulatedDive]:
    """The complete dives of a trajectory, numbered from 1: each from the last grid time at or
    above ``surface_depth_m`` (m) before it goes deeper to the first grid time back at or above
    it. A dive under way at the trajectory's start or end is not one (no surfacing to time)."""
    under = trajectory.depth_m > surface_depth_m
    steps = np.diff(under.astype(int))
    starts = np.flatnonzero(steps == 1)
    ends = np.flatnonzero(steps == -1) + 1
    dives: list[SimulatedDive] = []
    for start in starts:
        later = ends[ends > start]
        if later.size:
            dive_start_s = float(trajectory.time_s[start])
            dive_end_s = float(trajectory.time_s[later[0]])
            dives.append(SimulatedDive(trajectory, len(dives) + 1, dive_start_s, dive_end_s))
    return dives


def sample_times(dive: SimulatedDive, plan: SamplingPlan, rng: np.random.Generator) -> np.ndarray:
    """Trajectory times of the logged samples of a dive (see the module docstring)."""
    trajectory = dive.trajectory
    inside = (trajectory.time_s >= dive.start_s) & (trajectory.time_s <= dive.end_s)
    apogee_s = float(trajectory.time_s[inside][np.argmax(trajectory.depth_m[inside])])
    times = []
    t = dive.start_s + rng.uniform(*plan.first_sample_s)
    while t <= dive.end_s:
        times.append(t)
        interval = plan.interval_at(trajectory.state_at(t).depth_m)
        interval += rng.normal(0.0, plan.jitter_s)
        if rng.random() < plan.pause_probability:
            interval += rng.uniform(*plan.pause_s)
        if t < apogee_s <= t + interval:
            interval += rng.uniform(*plan.apogee_pause_s)
        t += max(interval, 0.5)
    return np.array(times)


def _ddmm(value_deg: float, degree_digits: int) -> str:
    """Signed DDMM.mmm / DDDMM.mmm (the sign on the whole value), 3 decimals of minute."""
    minutes = round(abs(value_deg) * 60.0, 3)
    degrees, minutes = divmod(minutes, 60.0)
    sign = "-" if value_deg < 0.0 else ""
    return f"{sign}{int(degrees):0{degree_digits}d}{minutes:06.3f}"


def _gps_line(name: str, time_utc: datetime, lat_lon: tuple[float, float], hdop: float) -> str:
    """A fix line without its last three fields (time to first fix, HDOP, time to fix, ...)."""
    return (
        f"${name},{time_utc:%d%m%y},{time_utc:%H%M%S},{_ddmm(lat_lon[0], 2)},{_ddmm(lat_lon[1], 3)}"
    )


def _fixes(
    dive: SimulatedDive,
    epoch_s: float,
    to_lat_lon: Callable[[float, float], tuple[float, float]],
    spec: GliderFileSpec,
    rng: np.random.Generator,
) -> list[str]:
    """The `$GPS1`, `$GPS2`, `$GPS` lines: whole UTC seconds, true position plus noise."""
    grid = dive.trajectory.time_s
    times = {
        "GPS2": dive.start_s - rng.uniform(15.0, 40.0),
        "GPS": dive.end_s + rng.uniform(30.0, 120.0),
    }
    times["GPS1"] = times["GPS2"] - rng.uniform(120.0, 300.0)
    lines = {}
    variation = round(spec.magnetic_variation_deg, 1)
    for name in ("GPS1", "GPS2", "GPS"):
        utc_s = round(epoch_s + float(np.clip(times[name], grid[0], grid[-1])))
        state = dive.trajectory.state_at(float(np.clip(utc_s - epoch_s, grid[0], grid[-1])))
        hdop = round(rng.uniform(*spec.hdop_range), 1)
        sigma = hdop * GPS_UERE_M / math.sqrt(2.0)
        north, east = state.north_m + rng.normal(0.0, sigma), state.east_m + rng.normal(0.0, sigma)
        fix_time = _EPOCH + timedelta(seconds=utc_s)
        first_fix = int(rng.integers(10, 42))  # s to the first fix (sg561: 13-41 s)
        lines[name] = (
            _gps_line(name, fix_time, to_lat_lon(north, east), hdop)
            + f",{first_fix},{hdop:.1f},{first_fix + int(rng.integers(0, 2))},{variation:.1f}"
        )
    return [lines["GPS1"], lines["GPS2"], lines["GPS"]]


def _gc_phase(roll_deg: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """GC_phase codes: 2 (VBD) at the deepest sample, 4 (roll) where roll moved over 2° since
    the last sample, else 6 (passive)."""
    phase = np.full(roll_deg.size, 6.0)
    moved = np.abs(np.diff(roll_deg, prepend=roll_deg[0])) > 2.0
    phase[moved] = 4.0
    phase[int(np.argmax(depth_m))] = 2.0
    return phase


def write_dive_files(
    folder: str | Path,
    dive: SimulatedDive,
    *,
    epoch_s: float,
    to_lat_lon: Callable[[float, float], tuple[float, float]],
    spec: GliderFileSpec | None = None,
    seed: int = 0,
) -> tuple[Path, Path]:
    """Write `p<glider:03d><dive:04d>.eng` and `.log` of one simulated dive into folder.

    epoch_s: UTC of trajectory time 0, s since the Unix epoch. to_lat_lon(north m, east m) ->
    (lat deg, lon deg): the frame's inverse projection (the caller's local tangent plane).
    spec: the glider (default GliderFileSpec()). Deterministic for a seed. Returns the two
    paths."""
    spec = GliderFileSpec() if spec is None else spec
    rng = np.random.default_rng(seed)
    times = sample_times(dive, spec.sampling, rng)
    states = [dive.trajectory.state_at(float(t)) for t in times]
    variation = round(spec.magnetic_variation_deg, 1)
    start_glider = _EPOCH + timedelta(
        seconds=math.floor(epoch_s + dive.start_s + spec.clock_offset_s)
    )
    elapsed = epoch_s + times + spec.clock_offset_s - (start_glider - _EPOCH).total_seconds()
    midnight = start_glider.hour * 3600 + start_glider.minute * 60 + start_glider.second
    depth = np.array([s.depth_m for s in states])
    roll = np.degrees([s.roll_rad for s in states])
    columns = {
        "elaps_t_0000": elapsed + midnight,
        "elaps_t": elapsed,
        "depth": depth * 100.0,
        "head": np.mod(np.degrees([s.heading_rad for s in states]) - variation, 360.0),
        "pitchAng": np.degrees([s.pitch_rad for s in states]),
        "rollAng": roll,
        "GC_phase": _gc_phase(roll, depth),
    }
    start_text = (
        start_glider.strftime("%m %d ")
        + f"{start_glider.year - 1900} "
        + (start_glider.strftime("%H %M %S"))
    )
    ids = {"glider": spec.glider_id, "mission": 1, "dive": dive.dive_number}
    eng_lines = [
        "%version: 66.11",
        *(f"%{key}: {value}" for key, value in ids.items()),
        "%basestation_version: simulated",
        f"%start: {start_text}",
        "%columns: " + ",".join(columns),
        "%data:",
        *(
            " ".join(f"{value:.3f}" for value in row) + " "
            for row in np.column_stack(list(columns.values()))
        ),
    ]
    stem = f"p{spec.glider_id:03d}{dive.dive_number:04d}"
    folder = Path(folder)
    eng_path, log_path = folder / f"{stem}.eng", folder / f"{stem}.log"
    eng_path.write_text("\n".join(eng_lines) + "\n", encoding="ascii")
    gps1, gps2, gps = _fixes(dive, epoch_s, to_lat_lon, spec, rng)
    model = spec.flight_model
    log_lines = [
        "version: 66.11",
        *(f"{key}: {value}" for key, value in ids.items()),
        "start: " + " ".join(str(int(field)) for field in start_text.split()),
        "data:",
        f"$ID,{spec.glider_id}",
        "$MISSION,1",
        f"$DIVE,{dive.dive_number}",
        f"$D_TGT,{round(float(depth.max()))}",
        f"$T_DIVE,{round((dive.end_s - dive.start_s) / 60.0)}",
        f"$RHO,{model.rho_kg_m3 / 1000.0:.4f}",
        f"$MASS,{round(model.mass_kg * 1000.0)}",
        f"$HD_A,{model.hd_a:.8g}",
        f"$HD_B,{model.hd_b:.8g}",
        f"$HD_C,{model.hd_c:.8g}",
        f"$HD_S,{model.hd_s:.8g}",
        "$XPDR_VALID,2",
        "$XPDR_INHIBIT,35",
        gps1,
        gps2,
        f"$STATE,{round(times[0] - dive.start_s)},begin dive",
        f"$STATE,{round(dive.end_s - dive.start_s)},end climb,SURFACE_DEPTH_REACHED",
        gps,
    ]
    log_path.write_text("\n".join(log_lines) + "\n", encoding="ascii")
    return eng_path, log_path
