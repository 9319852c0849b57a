"""Speed of sound in seawater and the effective (travel-time) speed between two depths.

Report Sec. 2.1 (Fig. 3): the slant range follows from the round-trip time through the speed of
sound, which depends on temperature, salinity and pressure. Two equations are offered:

* Mackenzie (1981) nine-term equation (the report's reference [18]);
* TEOS-10 via the ``gsw`` package (practical salinity and in-situ temperature are converted to
  Absolute Salinity and Conservative Temperature, depth to sea pressure).

The travel time along a straight acoustic path through a depth-dependent profile c(z) is
∫ ds / c, so the speed that turns path length into travel time is the *harmonic* mean of c(z)
along the path. Because c depends on depth only and depth is linear in arc length on a straight
path, that harmonic mean equals (z_b − z_a) / ∫ dz / c(z) whatever the horizontal distance.

Units: m/s, °C, psu (PSS-78), m (depth positive down), degrees of latitude/longitude.
"""

from __future__ import annotations

import bisect
import enum
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from lbl_estimator.errors import ConfigError, InputError, LblError
from lbl_estimator.readers.csv_logs import cell_number, csv_rows

__all__ = [
    "CTD_COLUMNS",
    "CTD_LIMITS",
    "MACKENZIE_VALIDITY",
    "MIN_DEPTH_STEP_M",
    "PLAUSIBLE_SPEED_MPS",
    "SVP_COLUMNS",
    "ConstantSoundSpeed",
    "SoundSpeedDomainError",
    "SoundSpeedEquation",
    "SoundSpeedModel",
    "SoundSpeedProfile",
    "SoundSpeedRangeWarning",
    "mackenzie_mps",
    "teos10_mps",
]

FloatArray = npt.NDArray[np.float64]

#: Validity of the Mackenzie (1981) equation: (low, high) for T °C, S psu, D m.
MACKENZIE_VALIDITY = {
    "temperature_c": (2.0, 30.0),
    "salinity_psu": (25.0, 40.0),
    "depth_m": (0.0, 8000.0),
}

#: Columns a CTD table must have (header line of the CSV file).
CTD_COLUMNS = ("depth_m", "temperature_c", "salinity_psu")

#: Smallest depth step of a profile, m (a CTD cast is binned far coarser; a step of 1e-320 m
#: made the sound-speed gradient infinite).
MIN_DEPTH_STEP_M = 1e-3

#: Speeds of sound accepted anywhere (a constant, a profile's speeds, a survey's table), m/s:
#: natural waters span about 1400-1650 m/s (fresh at 0 °C to the deep sea), and the bounds
#: leave a wide margin; a speed outside is a fill value, a typo or a unit error, which downstream
#: would divide by zero or overflow (σ² = (c/2)² σ²_RTT).
PLAUSIBLE_SPEED_MPS = (1300.0, 1800.0)

#: Physically possible values of a cast, (low, high) for depth m, temperature °C, salinity psu:
#: the ocean's deepest point is about 11 km; seawater freezes near −2 °C; PSS-78 is defined up to
#: 42. A value outside is a fill value or a wrong column, refused where it is read.
CTD_LIMITS = {
    "depth_m": (0.0, 11000.0),
    "temperature_c": (-2.5, 40.0),
    "salinity_psu": (0.0, 42.0),
}


#: Column pairs (depth m, speed m/s) a sound-velocity table's header may give: this project's
#: names, or GARPOS's ``*-svp.csv``.
SVP_COLUMNS = (("depth_m", "sound_speed_mps"), ("depth", "speed"))


class SoundSpeedDomainError(LblError, ValueError):
    """A sound-speed input is non-finite, or outside the equation's validity in strict mode."""


class SoundSpeedRangeWarning(UserWarning):
    """A sound-speed input lies outside the validity range of the equation (non-strict mode)."""


class SoundSpeedEquation(enum.Enum):
    """Equation used to turn a CTD cast into a sound-speed profile."""

    MACKENZIE = "mackenzie"
    TEOS10 = "teos10"


def _require_finite(name: str, values: FloatArray) -> None:
    if not np.all(np.isfinite(values)):
        raise SoundSpeedDomainError(f"{name} contains non-finite values")


def mackenzie_mps(
    temperature_c: npt.ArrayLike,
    salinity_psu: npt.ArrayLike,
    depth_m: npt.ArrayLike,
    *,
    strict: bool = False,
) -> FloatArray:
    """Speed of sound by Mackenzie (1981), m/s, element-wise over broadcast inputs.

    c = 1448.96 + 4.591 T − 5.304e-2 T² + 2.374e-4 T³ + 1.340 (S − 35) + 1.630e-2 D
        + 1.675e-7 D² − 1.025e-2 T (S − 35) − 7.139e-13 T D³
    Check value: c(10 °C, 35 psu, 1000 m) = 1506.264 m/s.

    Args:
        temperature_c: In-situ temperature, °C.
        salinity_psu: Practical salinity, psu.
        depth_m: Depth, m, positive down.
        strict: If True, inputs outside the validity range (2–30 °C, 25–40 psu, 0–8000 m)
            raise SoundSpeedDomainError; otherwise they give a SoundSpeedRangeWarning.

    Returns:
        Sound speed, m/s, as an array of the broadcast shape (0-d for scalar inputs).

    Raises:
        SoundSpeedDomainError: Non-finite input (always), out-of-range input (strict only).
    """
    inputs = {
        "temperature_c": np.asarray(temperature_c, dtype=float),
        "salinity_psu": np.asarray(salinity_psu, dtype=float),
        "depth_m": np.asarray(depth_m, dtype=float),
    }
    for name, values in inputs.items():
        _require_finite(name, values)
        low, high = MACKENZIE_VALIDITY[name]
        if np.any((values < low) | (values > high)):
            message = f"Mackenzie (1981): {name} outside its validity range [{low}, {high}]"
            if strict:
                raise SoundSpeedDomainError(message)
            warnings.warn(message, SoundSpeedRangeWarning, stacklevel=2)
    t, s, d = inputs["temperature_c"], inputs["salinity_psu"] - 35.0, inputs["depth_m"]
    return np.asarray(
        1448.96
        + 4.591 * t
        - 5.304e-2 * t**2
        + 2.374e-4 * t**3
        + 1.340 * s
        + 1.630e-2 * d
        + 1.675e-7 * d**2
        - 1.025e-2 * t * s
        - 7.139e-13 * t * d**3,
        dtype=float,
    )


def teos10_mps(
    practical_salinity: npt.ArrayLike,
    temperature_c: npt.ArrayLike,
    depth_m: npt.ArrayLike,
    latitude_deg: float = 47.0,
    longitude_deg: float = -122.4,
) -> FloatArray:
    """Speed of sound by TEOS-10 (``gsw.sound_speed``), m/s, element-wise.

    Depth is converted to sea pressure with ``gsw.p_from_z`` at the given latitude, practical
    salinity to Absolute Salinity (``gsw.SA_from_SP``, which needs the position) and in-situ
    temperature to Conservative Temperature (``gsw.CT_from_t``). The defaults are near Puget
    Sound, where the report's field tests took place.

    Args:
        practical_salinity: Practical salinity SP (PSS-78).
        temperature_c: In-situ temperature, °C (ITS-90).
        depth_m: Depth, m, positive down.
        latitude_deg, longitude_deg: Position of the cast, degrees.

    Raises:
        SoundSpeedDomainError: Non-finite input.
    """
    sp = np.asarray(practical_salinity, dtype=float)
    t = np.asarray(temperature_c, dtype=float)
    depth = np.asarray(depth_m, dtype=float)
    for name, values in (("practical_salinity", sp), ("temperature_c", t), ("depth_m", depth)):
        _require_finite(name, values)
    import gsw  # noqa: PLC0415 (start-up: 0.3 s to import, needed for TEOS-10 casts only)

    pressure_dbar = gsw.p_from_z(-depth, latitude_deg)
    absolute_salinity = gsw.SA_from_SP(sp, pressure_dbar, longitude_deg, latitude_deg)
    conservative_temperature = gsw.CT_from_t(absolute_salinity, t, pressure_dbar)
    speed = np.asarray(
        gsw.sound_speed(absolute_salinity, conservative_temperature, pressure_dbar), dtype=float
    )
    _require_finite("TEOS-10 sound speed (inputs outside the gsw domain)", speed)
    return speed


class SoundSpeedModel(Protocol):
    """Anything that gives the speed of sound at a depth and the travel-time speed of a path."""

    def speed_at(self, depth_m: float) -> float:
        """Speed of sound at a depth, m/s."""
        ...

    def effective_speed_mps(self, depth_a_m: float, depth_b_m: float) -> float:
        """Harmonic-mean speed along a straight path between two depths, m/s."""
        ...


@dataclass(frozen=True, slots=True)
class ConstantSoundSpeed:
    """A depth-independent speed of sound (the report's depth-averaged profile, Sec. 2.1).

    Attributes:
        speed_mps: Speed of sound, m/s (within PLAUSIBLE_SPEED_MPS).
    """

    speed_mps: float

    def __post_init__(self) -> None:
        low, high = PLAUSIBLE_SPEED_MPS
        if not low <= self.speed_mps <= high:
            raise ConfigError(
                "speed_mps",
                f"must be a speed of sound in water, {low:g} to {high:g} m/s, "
                f"got {self.speed_mps:g}",
            )

    def speed_at(self, depth_m: float) -> float:
        """Speed of sound, m/s, at any depth."""
        return self.speed_mps

    def effective_speed_mps(self, depth_a_m: float, depth_b_m: float) -> float:
        """Speed of sound, m/s, for any path."""
        return self.speed_mps


@dataclass(frozen=True, slots=True, eq=False)
class SoundSpeedProfile:
    """A piecewise-linear sound-speed profile c(z), constant beyond its first and last depth.

    Attributes:
        depths_m: Strictly increasing depths, m, positive down (read-only array).
        speeds_mps: Sound speed at each depth, m/s (read-only array).
    """

    depths_m: FloatArray
    speeds_mps: FloatArray
    _slowness_integral: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        depths = np.array(self.depths_m, dtype=float).reshape(-1)
        speeds = np.array(self.speeds_mps, dtype=float).reshape(-1)
        if depths.size == 0 or depths.shape != speeds.shape:
            raise ConfigError(
                "depths_m/speeds_mps",
                f"need equally long non-empty arrays, got {depths.size} and {speeds.size}",
            )
        if not (np.all(np.isfinite(depths)) and np.all(np.isfinite(speeds))):
            raise ConfigError("depths_m/speeds_mps", "contain non-finite values")
        if np.any(np.diff(depths) < MIN_DEPTH_STEP_M):
            raise ConfigError("depths_m", f"must increase by at least {MIN_DEPTH_STEP_M} m a row")
        low, high = PLAUSIBLE_SPEED_MPS
        if np.any((speeds < low) | (speeds > high)):
            found = f"{speeds.min():.6g} to {speeds.max():.6g}"
            raise ConfigError("speeds_mps", f"must be within {low:g} to {high:g} m/s, got {found}")
        # Cumulative ∫ dz / c from the first depth to each node, s/m · m = s per metre of depth.
        steps = np.diff(depths)
        gradients = (speeds[1:] - speeds[:-1]) / steps
        segment = [
            _segment_slowness_integral(*row)
            for row in zip(speeds[:-1].tolist(), gradients.tolist(), steps.tolist(), strict=True)
        ]
        cumulative = np.concatenate(([0.0], np.cumsum(segment)))
        for name, values in (
            ("depths_m", depths),
            ("speeds_mps", speeds),
            ("_slowness_integral", cumulative),
        ):
            values.setflags(write=False)
            object.__setattr__(self, name, values)

    @classmethod
    def from_ctd(
        cls,
        depth_m: npt.ArrayLike,
        temperature_c: npt.ArrayLike,
        salinity_psu: npt.ArrayLike,
        equation: SoundSpeedEquation | str = SoundSpeedEquation.MACKENZIE,
        *,
        latitude_deg: float = 47.0,
        longitude_deg: float = -122.4,
    ) -> SoundSpeedProfile:
        """Build a profile from a CTD cast (depth m, in-situ temperature °C, salinity psu).

        ``equation`` is ``"mackenzie"`` (Mackenzie 1981) or ``"teos10"`` (gsw); latitude and
        longitude are used by TEOS-10 only.
        """
        try:
            chosen = SoundSpeedEquation(equation)
        except ValueError as err:
            names = [member.value for member in SoundSpeedEquation]
            raise ConfigError("equation", f"{equation!r} is not one of {names}") from err
        if chosen is SoundSpeedEquation.MACKENZIE:
            speeds = mackenzie_mps(temperature_c, salinity_psu, depth_m)
        else:
            speeds = teos10_mps(salinity_psu, temperature_c, depth_m, latitude_deg, longitude_deg)
        return cls(np.asarray(depth_m, dtype=float), speeds)

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        equation: SoundSpeedEquation | str = SoundSpeedEquation.MACKENZIE,
        *,
        latitude_deg: float = 47.0,
        longitude_deg: float = -122.4,
    ) -> SoundSpeedProfile:
        """Read a CTD table (CSV with header ``depth_m,temperature_c,salinity_psu``).

        Blank lines and lines starting with ``#`` are skipped; other columns are ignored.
        Depths must increase by at least ``MIN_DEPTH_STEP_M`` a row (bin a raw cast first).

        Raises:
            InputError: Missing column, unparsable or non-finite value, a value outside
                :data:`CTD_LIMITS`, depths not increasing by ``MIN_DEPTH_STEP_M``; names the
                file, the 1-based line and the column. ReadError: the file cannot be read.
        """
        path = Path(path)
        table: list[tuple[float, ...]] = []
        for row in csv_rows(path, CTD_COLUMNS, ignore_unknown=True, comment_prefix="#"):
            values = tuple(cell_number(path, row, column) for column in CTD_COLUMNS)
            for column, value in zip(CTD_COLUMNS, values, strict=True):
                low, high = CTD_LIMITS[column]
                if not low <= value <= high:
                    reason = f"{value:g} is outside [{low:g}, {high:g}] (a fill value?)"
                    raise InputError(str(path), row.line, column, reason)
            if table and values[0] < table[-1][0] + MIN_DEPTH_STEP_M:
                reason = f"depth must increase by at least {MIN_DEPTH_STEP_M} m a row"
                raise InputError(str(path), row.line, CTD_COLUMNS[0], reason)
            table.append(values)
        depth, temperature, salinity = np.array(table).T
        return cls.from_ctd(
            depth,
            temperature,
            salinity,
            equation,
            latitude_deg=latitude_deg,
            longitude_deg=longitude_deg,
        )

    @classmethod
    def from_table_csv(cls, path: str | Path) -> SoundSpeedProfile:
        """Read a sound-velocity table: CSV with the header ``depth_m,sound_speed_mps`` (or
        ``depth,speed``, GARPOS's ``*-svp.csv``); ``#`` lines and other columns skipped.

        Raises:
            InputError: Neither header, unparsable or non-finite number, negative or
                non-increasing depth, a speed outside :data:`PLAUSIBLE_SPEED_MPS`;
                names the file, the 1-based line and the column.
        """
        path = Path(path)
        low, high = PLAUSIBLE_SPEED_MPS
        depths: list[float] = []
        speeds: list[float] = []
        columns: tuple[str, str] | None = None
        for row in csv_rows(path, (), ignore_unknown=True, comment_prefix="#"):
            if columns is None:
                columns = next((c for c in SVP_COLUMNS if set(c) <= row.cells.keys()), None)
                if columns is None:
                    names = " or ".join(",".join(c) for c in SVP_COLUMNS)
                    reason = f"a sound-velocity table needs the columns {names}"
                    raise InputError(str(path), row.line - 1, "", reason)
            depth, speed = (cell_number(path, row, column) for column in columns)
            if depth < 0.0 or (depths and depth <= depths[-1]):
                reason = f"depth must be >= 0 and increase strictly: {depth}"
                raise InputError(str(path), row.line, columns[0], reason)
            if not low <= speed <= high:
                reason = f"sound speed {speed} m/s outside [{low}, {high}]"
                raise InputError(str(path), row.line, columns[1], reason)
            depths.append(depth)
            speeds.append(speed)
        return cls(np.array(depths), np.array(speeds))

    def speed_at(self, depth_m: float) -> float:
        """Speed of sound at a depth, m/s (linear interpolation, constant outside the table)."""
        return float(np.interp(depth_m, self.depths_m, self.speeds_mps))

    def _slowness_integral_to(self, depth_m: float) -> float:
        """∫ dz / c(z) from the first table depth to ``depth_m`` (negative above it), s."""
        depths, speeds = self.depths_m, self.speeds_mps
        if depth_m <= depths[0]:
            return (depth_m - depths[0]) / speeds[0]
        if depth_m >= depths[-1]:
            return float(self._slowness_integral[-1] + (depth_m - depths[-1]) / speeds[-1])
        k = bisect.bisect_right(depths, depth_m) - 1  # depths[k] < depth_m < depths[k + 1]
        gradient = (speeds[k + 1] - speeds[k]) / (depths[k + 1] - depths[k])
        partial = _segment_slowness_integral(
            float(speeds[k]), float(gradient), float(depth_m - depths[k])
        )
        return float(self._slowness_integral[k] + partial)

    def effective_speed_mps(self, depth_a_m: float, depth_b_m: float) -> float:
        """Harmonic mean of c(z) along a straight path between two depths, m/s.

        Exact: (z_b − z_a) / ∫ dz / c(z) over the piecewise-linear profile, with constant speed
        outside the table; equal depths give c at that depth (the horizontal-path limit).
        """
        if not (math.isfinite(depth_a_m) and math.isfinite(depth_b_m)):
            raise SoundSpeedDomainError("depths must be finite")
        low, high = sorted((depth_a_m, depth_b_m))
        if high - low <= 1e-9 * max(1.0, abs(high)):
            return self.speed_at(0.5 * (low + high))
        travel = self._slowness_integral_to(high) - self._slowness_integral_to(low)
        return (high - low) / travel


def _segment_slowness_integral(
    start_speed_mps: float, gradient_per_s: float, length_m: float
) -> float:
    """∫₀ᴸ dz / (c₀ + g z) = ln(1 + gL/c₀) / g, s, written stably for g → 0.

    For c₀ in m/s, g in 1/s and L in m. Scalar: it runs for every travel time (one partial
    segment each). The logarithm is numpy's ``log1p``: ``math.log1p`` differs from it in the
    last bit on some inputs, and every travel time would change with it.
    """
    u = gradient_per_s * length_m / start_speed_mps
    ratio = 1.0 if u == 0.0 else float(np.log1p(u)) / u
    return length_m / start_speed_mps * ratio
