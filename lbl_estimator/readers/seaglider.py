"""Readers for Seaglider dive files: engineering `.eng`, dive `.log` and basestation netCDF `.nc`.

Readers room (lbl_estimator/readers): no ROS and no simulation here, so field tools and the
simulation read a dive with the same code. Units in the records: s, m, degrees (as the glider
logs them), UTC datetimes.

Conventions, checked against the real files in shared/data/seaglider:
- `.eng` `%start: MM DD YYY hh mm ss` with YYY = year − 1900. The field order is month then
  day (not day then month): sg561's `05 04 116 17 16 53` is 4 May 2016 17:16:53, 23 s after its
  `$GPS2` fix `040516,171630` (GPS dates are `ddmmyy`); the basestation's netCDF for sg236 gives
  the same ordering (`010623` = 1 June 2023 = its `time_coverage_start`).
- `.eng` `depth` is in cm (netCDF attribute `units: cm`); `head` is the magnetic heading.
- GPS positions are signed `DDMM.mmm` / `DDDMM.mmm`: the sign applies to the whole value, so
  `-12454.679` is 124°54.679' W = −124.911317° (the basestation's own `log_gps_lon` agrees).
- Magnetic variation is in degrees, positive east (netCDF `log_gps_magvar` comment "positive E";
  15.5 at 46.9° N 124.9° W, where the declination is about 15.5° E), so
  true heading = magnetic heading + variation.
- Times: `%start` and `elaps_t` (and the `.nc` `start_time`, `eng_elaps_t`) are on the glider's
  own clock; GPS fix times come from the receiver (UTC).

Hostile input: every reader returns values or raises the project's own error
(:class:`~lbl_estimator.errors.InputError` naming file, line and column for the text files,
:class:`~lbl_estimator.errors.ReadError` naming file and variable / attribute for the
`.nc`, or the file as a whole), with a one-line message. Files are bounded in size
(``MAX_TEXT_BYTES``, ``MAX_NC_BYTES``) and lines in length (``MAX_LINE_CHARS``); only regular
files are opened, never blocking on a FIFO or a device; numbers are range-checked where read.
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from lbl_estimator.errors import InputError, LblError, ReadError

__all__ = [
    "MAX_LINE_CHARS",
    "MAX_NC_BYTES",
    "MAX_TEXT_BYTES",
    "CtdProfile",
    "DiveRecord",
    "EngRecord",
    "FlightModelParams",
    "GpsFix",
    "LogRecord",
    "LogValue",
    "TransponderParams",
    "load_dive",
    "read_eng",
    "read_log",
    "read_nc",
    "true_heading_deg",
]

#: Largest `.eng` / `.log` read, bytes (an 8-hour dive logged every 5 s is about 1.5 MB).
MAX_TEXT_BYTES = 16 * 1024 * 1024
#: Largest `.nc` read, bytes (the shared 70-minute sg236 dive is 1 MB with 562 variables).
MAX_NC_BYTES = 256 * 1024 * 1024
#: Longest line of a `.eng` / `.log`, characters (the longest real ones are about 400).
MAX_LINE_CHARS = 16384
#: Most `.eng` columns, and most values in one `.nc` variable.
MAX_COLUMNS = 512
MAX_NC_VALUES = 10_000_000

LogValue = int | float | str | tuple[int | float | str, ...]

_INT_RE = re.compile(r"^[+-]?\d{1,18}$")
_ID_RE = re.compile(r"^\d{1,6}$")
_NAME_RE = re.compile(r"^[A-Za-z0-9_]{1,64}$")
_GPS_FIELDS = ("date", "time", "lat", "lon", "first_fix_s", "hdop", "final_fix_s", "magvar")
_GPS_NAMES = ("GPS1", "GPS2", "GPS")
_CORE_ENG_COLUMNS = ("elaps_t", "depth", "head", "pitchAng", "rollAng")
#: Physical bounds of the core columns in the units logged (s, cm, deg): a finite value outside
#: them is a damaged file, not a glider.
_CORE_BOUNDS = {
    "elaps_t": (-86_400.0, 30 * 86_400.0),
    "depth": (-10_000.0, 1_200_000.0),
    "head": (-360.0, 720.0),
    "pitchAng": (-180.0, 180.0),
    "rollAng": (-180.0, 180.0),
}
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
#: Plausible dive start times, UTC epoch s (1990 to 2100).
_START_BOUNDS_S = (631_152_000.0, 4_102_444_800.0)


def _excerpt(text: object, limit: int = 24) -> str:
    """A short repr of offending input for a one-line message."""
    shown = repr(text)
    return shown if len(shown) <= limit else shown[: limit - 3] + "..."


def true_heading_deg(magnetic_deg: np.ndarray, variation_east_deg: float) -> np.ndarray:
    """True heading in [0, 360) deg from magnetic heading and variation (deg, positive east)."""
    return np.mod(np.asarray(magnetic_deg, dtype=float) + variation_east_deg, 360.0)


def _readonly(values: np.ndarray) -> np.ndarray:
    values = np.array(values, dtype=float)
    values.setflags(write=False)
    return values


def _read_bounded(path: str, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most max_bytes; ReadError otherwise.

    The file is opened non-blocking and checked to be regular before it is read, so a FIFO or a
    device (/dev/zero) is refused instead of hanging or filling memory."""
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as err:
        raise ReadError(path, err.strerror or type(err).__name__, place="file") from err
    try:
        info = os.fstat(descriptor)
        if not stat.S_ISREG(info.st_mode):
            raise ReadError(path, "not a regular file", place="file")
        if info.st_size > max_bytes:
            raise ReadError(path, f"{info.st_size} bytes, more than {max_bytes}", place="file")
        with os.fdopen(descriptor, "rb", closefd=False) as handle:
            data = handle.read(max_bytes + 1)
    except OSError as err:
        raise ReadError(path, err.strerror or type(err).__name__, place="file") from err
    finally:
        os.close(descriptor)
    if len(data) > max_bytes:
        raise ReadError(path, f"more than {max_bytes} bytes", place="file")
    return data


def _text_lines(path: str) -> list[str]:
    """The lines of a bounded ASCII text file (universal newlines; undecodable bytes become
    U+FFFD and fail later as bad values), each at most MAX_LINE_CHARS long."""
    text = _read_bounded(path, MAX_TEXT_BYTES).decode("ascii", errors="replace")
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    for line_no, line in enumerate(lines, start=1):
        if len(line) > MAX_LINE_CHARS:
            raise InputError(
                path, line_no, "line", f"{len(line)} characters, over {MAX_LINE_CHARS}"
            )
    return lines


def _first_out_of_bounds(values: np.ndarray, bounds: tuple[float, float]) -> int | None:
    """Index of the first finite value outside [low, high], or None."""
    low, high = bounds
    bad = np.isfinite(values) & ((values < low) | (values > high))
    return int(np.argmax(bad)) if bad.any() else None


# --------------------------------------------------------------------------- .eng


@dataclass(frozen=True, eq=False)
class EngRecord:
    """One `.eng` file: header, column names and the data table (one row per sample).

    Attributes:
        path: File read.
        header: `%key: value` header lines, values as strings (without `%columns`/`%data`).
        columns: Column names in file order.
        data: Table, shape (rows, columns), floats; NaN where the file says NaN.
        start_utc: Dive start from `%start`, on the glider's clock.
        glider_id, dive_number: From `%glider` and `%dive`.
    """

    path: str
    header: Mapping[str, str]
    columns: tuple[str, ...]
    data: np.ndarray
    start_utc: datetime
    glider_id: int
    dive_number: int

    def column(self, name: str) -> np.ndarray:
        """The named column as a read-only float array; InputError naming the file if absent."""
        if name not in self.columns:
            raise InputError(self.path, 0, name, f"no such column ({len(self.columns)} columns)")
        return self.data[:, self.columns.index(name)]

    @property
    def time_s(self) -> np.ndarray:
        """Seconds since the dive start (`elaps_t`)."""
        return self.column("elaps_t")

    @property
    def depth_m(self) -> np.ndarray:
        """Depth, m, positive down (`depth` is logged in cm)."""
        return self.column("depth") / 100.0

    @property
    def heading_magnetic_deg(self) -> np.ndarray:
        """Magnetic heading, deg (`head`)."""
        return self.column("head")

    @property
    def pitch_deg(self) -> np.ndarray:
        """Pitch, deg, nose up positive (`pitchAng`)."""
        return self.column("pitchAng")

    @property
    def roll_deg(self) -> np.ndarray:
        """Roll, deg (`rollAng`)."""
        return self.column("rollAng")

    @property
    def gc_phase(self) -> np.ndarray | None:
        """Guidance-and-control phase code (`GC_phase`), or None when not logged."""
        return self.column("GC_phase") if "GC_phase" in self.columns else None


def _parse_eng_start(path: str, line_no: int, text: str) -> datetime:
    fields = text.split()
    if len(fields) != 6 or not all(_ID_RE.match(field) for field in fields):
        raise InputError(path, line_no, "start", f"expected MM DD YYY hh mm ss: {_excerpt(text)}")
    month, day, year_since_1900, hour, minute, second = (int(f) for f in fields)
    try:
        return datetime(1900 + year_since_1900, month, day, hour, minute, second, tzinfo=UTC)
    except (ValueError, OverflowError) as err:  # OverflowError: a number beyond a C int
        raise InputError(path, line_no, "start", f"bad date {_excerpt(text)}: {err}") from err


def _parse_eng_row(path: str, line_no: int, columns: tuple[str, ...], line: str) -> list[float]:
    tokens = line.split()
    if len(tokens) != len(columns):
        raise InputError(path, line_no, "row", f"{len(tokens)} values for {len(columns)} columns")
    row = []
    for column, token in zip(columns, tokens, strict=True):
        try:
            row.append(float(token))  # float() accepts the NaN tokens the glider writes
        except ValueError as err:
            raise InputError(path, line_no, column, f"not a number: {_excerpt(token)}") from err
    return row


def _parse_eng_columns(path: str, line_no: int, text: str) -> tuple[str, ...]:
    columns = tuple(c.strip() for c in text.split(","))
    if len(columns) > MAX_COLUMNS:
        raise InputError(path, line_no, "columns", f"{len(columns)} columns, over {MAX_COLUMNS}")
    if not all(columns) or len(set(columns)) != len(columns):
        raise InputError(path, line_no, "columns", "empty or repeated column name")
    missing = [c for c in _CORE_ENG_COLUMNS if c not in columns]
    if missing:
        raise InputError(path, line_no, "columns", f"missing columns {missing}")
    return columns


def read_eng(path: str | Path) -> EngRecord:
    """Read a Seaglider `.eng` file. Raises InputError naming file, line and column."""
    name = str(path)
    lines = [(n, raw.strip()) for n, raw in enumerate(_text_lines(name), start=1) if raw.strip()]
    data_at = next((i for i, (_, line) in enumerate(lines) if line.startswith("%data")), None)
    if data_at is None:
        raise InputError(name, len(lines), "data", "no %data line")
    header: dict[str, str] = {}
    header_lines: dict[str, int] = {}
    for line_no, line in lines[:data_at]:
        key, sep, value = line[1:].partition(":")
        if not line.startswith("%") or not sep:
            raise InputError(name, line_no, "header", f"expected '%key: value': {_excerpt(line)}")
        header[key.strip()] = value.strip()
        header_lines[key.strip()] = line_no
    for key in ("start", "columns", "glider", "dive"):
        if key not in header:
            raise InputError(name, 0, key, f"no %{key} line")
    start_utc = _parse_eng_start(name, header_lines["start"], header["start"])
    columns = _parse_eng_columns(name, header_lines["columns"], header.pop("columns"))
    for key in ("glider", "dive"):
        if not _ID_RE.match(header[key]):
            raise InputError(name, header_lines[key], key, f"not an id: {_excerpt(header[key])}")
    data_lines = lines[data_at + 1 :]
    rows = [_parse_eng_row(name, n, columns, line) for n, line in data_lines]
    data = _readonly(np.array(rows, dtype=float).reshape(len(rows), len(columns)))
    for column in _CORE_ENG_COLUMNS:
        index = _first_out_of_bounds(data[:, columns.index(column)], _CORE_BOUNDS[column])
        if index is not None:
            value = data[index, columns.index(column)]
            low, high = _CORE_BOUNDS[column]
            reason = f"{value:.6g} outside [{low:g}, {high:g}]"
            raise InputError(name, data_lines[index][0], column, reason)
    return EngRecord(
        name, header, columns, data, start_utc, int(header["glider"]), int(header["dive"])
    )


# --------------------------------------------------------------------------- .log


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One surface GPS fix (`.log` `$GPS1` first before the dive, `$GPS2` last before it,
    `$GPS` first after surfacing; the `.nc` `log_gps_*` variables, in that order).

    Attributes:
        name: "GPS1", "GPS2" or "GPS".
        time_utc: Fix time, UTC (the receiver's time, not the glider's clock).
        lat_deg, lon_deg: Decimal degrees, north / east positive.
        first_fix_s, final_fix_s: Time to first fix and to the fix used, s (NaN: not logged).
        hdop: Horizontal dilution of precision.
        magvar_deg: Magnetic variation, deg, positive east (NaN: not logged).
    """

    name: str
    time_utc: datetime
    lat_deg: float
    lon_deg: float
    first_fix_s: float
    hdop: float
    final_fix_s: float
    magvar_deg: float

    @property
    def time_s(self) -> float:
        """Fix time, s since the Unix epoch (UTC)."""
        return (self.time_utc - _EPOCH).total_seconds()


@dataclass(frozen=True, slots=True)
class TransponderParams:
    """The glider transponder's settings and counts from the `.log`.

    Attributes:
        valid_window_s: `XPDR_VALID` × 0.5 ms, s.
        inhibit_s: `XPDR_INHIBIT` × 100 ms (lockout after a reply), s.
        interrogate_khz, reply_khz: `XPDR_INT` / `XPDR_REP` frequencies, kHz, None if not logged.
        pings: `XPDR_PINGS` fields as logged (the first is the number of pings), () if absent.
    """

    valid_window_s: float
    inhibit_s: float
    interrogate_khz: float | None
    reply_khz: float | None
    pings: tuple[float, ...]


#: Bounds of the flight-model constants, in the records' units: a value outside is a damaged or
#: mistyped file (sg561: HD_A 0.00384, HD_B 0.0101, HD_C 9.85e-6, MASS 53.4 kg, RHO 1028).
FLIGHT_MODEL_BOUNDS = {
    "hd_a": (1e-6, 1.0),
    "hd_b": (1e-6, 1.0),
    "hd_c": (0.0, 1.0),
    "hd_s": (-0.99, 0.99),
    "mass_kg": (1.0, 1000.0),
    "rho_kg_m3": (950.0, 1100.0),
    "length_m": (0.1, 10.0),
}


@dataclass(frozen=True, slots=True)
class FlightModelParams:
    """Hydrodynamic flight-model constants (Eriksen et al. 2001), from the `.log` or `.nc`.

    Attributes:
        hd_a: Lift coefficient, 1/deg of attack angle (`HD_A`).
        hd_b: Drag coefficient, Pa^(−hd_s) so that hd_b·q^hd_s is dimensionless (`HD_B`).
        hd_c: Induced-drag coefficient, 1/deg² (`HD_C`).
        mass_kg: Vehicle mass, kg (`MASS` is logged in g).
        rho_kg_m3: Reference density, kg/m³ (`RHO` is logged in g/cc): the density the
            dynamic pressure q = ρ U²/2 is referred to.
        hd_s: How drag scales with dynamic pressure (`HD_S`; −1/4 for the Seaglider hull).
        length_m: Hull length l; l² is the reference area (1.8 m, Eriksen et al. 2001).
    """

    hd_a: float
    hd_b: float
    hd_c: float
    mass_kg: float
    rho_kg_m3: float
    hd_s: float = -0.25
    length_m: float = 1.8


def _checked_flight_model(
    values: Mapping[str, float], fail: Callable[[str, str], LblError]
) -> FlightModelParams:
    """FlightModelParams from values already in the records' units; fail(key, reason) builds
    the error for a non-finite or out-of-range value."""
    for key, value in values.items():
        low, high = FLIGHT_MODEL_BOUNDS[key]
        if not (math.isfinite(value) and low <= value <= high):
            raise fail(key, f"{value:.6g} outside [{low:g}, {high:g}]")
    return FlightModelParams(**values)


@dataclass(frozen=True, eq=False)
class LogRecord:
    """One `.log` file.

    Attributes:
        path: File read.
        header: Leading `key: value` lines (version, glider, dive, start), as strings.
        params: `$NAME,value` lines; one field → int/float/str, several → tuple. A name logged
            more than once (`$STATE`, `$GC`) keeps its last value here; see `all_values`.
        entries: Every `$NAME,value` line in order as (line number, name, value).
        gps: GPS fixes by name ("GPS1", "GPS2", "GPS") for those present.
    """

    path: str
    header: Mapping[str, str]
    params: Mapping[str, LogValue]
    entries: tuple[tuple[int, str, LogValue], ...]
    gps: Mapping[str, GpsFix]

    def all_values(self, name: str) -> tuple[LogValue, ...]:
        """Every value logged under `name`, in file order."""
        return tuple(value for _, entry_name, value in self.entries if entry_name == name)

    def line_of(self, name: str) -> int:
        """Line of the last `$name` entry, or 0 when absent."""
        return next((n for n, entry, _ in reversed(self.entries) if entry == name), 0)

    def number(self, name: str) -> float:
        """A single finite numeric parameter as float; InputError naming file and line if it
        is absent, not a single number, or not finite."""
        value = self.params.get(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            reason = "missing" if value is None else f"not a single number: {_excerpt(value)}"
            raise InputError(self.path, self.line_of(name), name, reason)
        if not math.isfinite(value):
            raise InputError(self.path, self.line_of(name), name, f"not finite: {value}")
        return float(value)

    def identifier(self, name: str) -> int:
        """A non-negative integer parameter ($ID, $DIVE) below one million."""
        value = self.number(name)
        if not (value.is_integer() and 0 <= value < 1_000_000):
            raise InputError(self.path, self.line_of(name), name, f"not an id: {value:.6g}")
        return int(value)

    @property
    def glider_id(self) -> int:
        """Glider serial number (`$ID`)."""
        return self.identifier("ID")

    @property
    def dive_number(self) -> int:
        """Dive number (`$DIVE`)."""
        return self.identifier("DIVE")

    @property
    def transponder(self) -> TransponderParams:
        """Transponder parameters (XPDR_*)."""
        pings = self.params.get("XPDR_PINGS", ())
        pings_fields = pings if isinstance(pings, tuple) else (pings,)
        if not all(isinstance(f, int | float) and math.isfinite(f) for f in pings_fields):
            reason = f"not all numbers: {_excerpt(pings)}"
            raise InputError(self.path, self.line_of("XPDR_PINGS"), "XPDR_PINGS", reason)
        optional = {
            key: self.number(key) if key in self.params else None
            for key in ("XPDR_INT", "XPDR_REP")
        }
        return TransponderParams(
            valid_window_s=self.number("XPDR_VALID") * 0.5e-3,
            inhibit_s=self.number("XPDR_INHIBIT") * 0.1,
            interrogate_khz=optional["XPDR_INT"],
            reply_khz=optional["XPDR_REP"],
            pings=tuple(float(f) for f in pings_fields),
        )

    @property
    def flight_model(self) -> FlightModelParams:
        """Flight-model constants (HD_A, HD_B, HD_C, MASS, RHO and HD_S if logged), checked to
        be finite and within FLIGHT_MODEL_BOUNDS."""
        log_names = {"hd_a": "HD_A", "hd_b": "HD_B", "hd_c": "HD_C", "hd_s": "HD_S"}
        values = {
            "hd_a": self.number("HD_A"),
            "hd_b": self.number("HD_B"),
            "hd_c": self.number("HD_C"),
            "mass_kg": self.number("MASS") / 1000.0,
            "rho_kg_m3": self.number("RHO") * 1000.0,
        }
        if "HD_S" in self.params:
            values["hd_s"] = self.number("HD_S")
        log_names |= {"mass_kg": "MASS", "rho_kg_m3": "RHO"}

        def fail(key: str, reason: str) -> InputError:
            name = log_names[key]
            return InputError(self.path, self.line_of(name), name, reason)

        return _checked_flight_model(values, fail)

    @property
    def magnetic_variation_deg(self) -> float:
        """Variation at the dive start, deg, positive east (from GPS2, else GPS1, else GPS)."""
        found = _log_variation(self)
        if found is None:
            raise InputError(self.path, 0, "GPS", "no GPS fix with a magnetic variation")
        return found[0]


def _parse_scalar(token: str) -> int | float | str:
    token = token.strip()
    if _INT_RE.match(token):
        return int(token)
    try:
        return float(token)
    except ValueError:
        return token


def _signed_ddmm_to_deg(value: float) -> float:
    """Signed DDMM.mmm / DDDMM.mmm (sign on the whole value) to decimal degrees."""
    magnitude = abs(value)
    degrees = math.floor(magnitude / 100.0)
    return math.copysign(degrees + (magnitude - 100.0 * degrees) / 60.0, value)


#: Bounds of the numeric `$GPS` fields (DDMM.mmm, DDDMM.mmm, s, HDOP, s, deg).
_GPS_BOUNDS = {
    "lat": (-9000.0, 9000.0),
    "lon": (-18000.0, 18000.0),
    "first_fix_s": (0.0, 86_400.0),
    "hdop": (0.0, 99.99),
    "final_fix_s": (0.0, 86_400.0),
    "magvar": (-180.0, 180.0),
}


def _parse_gps(path: str, line_no: int, name: str, fields: list[str]) -> GpsFix:
    if len(fields) < len(_GPS_FIELDS):
        raise InputError(
            path, line_no, name, f"{len(fields)} fields, expected at least {len(_GPS_FIELDS)}"
        )
    values: dict[str, float] = {}
    for field_name, token in zip(_GPS_FIELDS[2:], fields[2:], strict=False):
        column = f"{name}.{field_name}"
        try:
            value = float(token)
        except ValueError as err:
            raise InputError(path, line_no, column, f"not a number: {_excerpt(token)}") from err
        low, high = _GPS_BOUNDS[field_name]
        if not (math.isfinite(value) and low <= value <= high):
            raise InputError(path, line_no, column, f"{value:.6g} outside [{low:g}, {high:g}]")
        values[field_name] = value
    date_time = fields[0].strip() + fields[1].strip()
    if not re.fullmatch(r"\d{12}", date_time):
        raise InputError(
            path, line_no, f"{name}.date", f"bad ddmmyy,hhmmss: {_excerpt(fields[:2])}"
        )
    try:
        time_utc = datetime.strptime(date_time, "%d%m%y%H%M%S").replace(tzinfo=UTC)
    except ValueError as err:
        raise InputError(path, line_no, f"{name}.date", f"bad ddmmyy,hhmmss: {err}") from err
    lat_deg = _signed_ddmm_to_deg(values["lat"])
    lon_deg = _signed_ddmm_to_deg(values["lon"])
    if abs(lat_deg) > 90.0 or abs(lon_deg) > 180.0:
        raise InputError(path, line_no, name, f"position out of range: {lat_deg}, {lon_deg}")
    return GpsFix(
        name=name,
        time_utc=time_utc,
        lat_deg=lat_deg,
        lon_deg=lon_deg,
        first_fix_s=values["first_fix_s"],
        hdop=values["hdop"],
        final_fix_s=values["final_fix_s"],
        magvar_deg=values["magvar"],
    )


def _parse_log_lines(path: str, lines: list[str]) -> LogRecord:
    header: dict[str, str] = {}
    params: dict[str, LogValue] = {}
    entries: list[tuple[int, str, LogValue]] = []
    gps: dict[str, GpsFix] = {}
    in_data = False
    for line_no, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if not in_data and not line.startswith("$"):
            key, sep, text = line.partition(":")
            if not sep:
                raise InputError(
                    path, line_no, "header", f"expected 'key: value': {_excerpt(line)}"
                )
            if key.strip() == "data":
                in_data = True
            else:
                header[key.strip()] = text.strip()
            continue
        in_data = True
        name, sep, rest = line[1:].partition(",")
        if not line.startswith("$") or not sep or not _NAME_RE.match(name):
            raise InputError(path, line_no, "line", f"expected '$NAME,value': {_excerpt(line)}")
        fields = rest.split(",")
        if name in _GPS_NAMES:
            gps[name] = _parse_gps(path, line_no, name, fields)
        parsed = tuple(_parse_scalar(f) for f in fields)
        value: LogValue = parsed[0] if len(parsed) == 1 else parsed
        params[name] = value
        entries.append((line_no, name, value))
    return LogRecord(path, header, params, tuple(entries), gps)


def read_log(path: str | Path) -> LogRecord:
    """Read a Seaglider `.log` file. Raises InputError naming file, line and field."""
    return _parse_log_lines(str(path), _text_lines(str(path)))


# --------------------------------------------------------------------------- dive record


@dataclass(frozen=True, eq=False)
class CtdProfile:
    """CTD samples of one dive (netCDF only), rows with a non-finite value dropped.

    Attributes:
        time_s: Seconds since the dive start. depth_m: Depth, m.
        temperature_c: In-situ temperature, °C. salinity_psu: Salinity, PSU.
        sound_speed_mps: Sound speed, m/s. rows_dropped: Non-finite rows removed.
    """

    time_s: np.ndarray
    depth_m: np.ndarray
    temperature_c: np.ndarray
    salinity_psu: np.ndarray
    sound_speed_mps: np.ndarray
    rows_dropped: int


@dataclass(frozen=True, eq=False)
class DiveRecord:
    """One dive's attitude history and metadata, from `.eng` + `.log` or the basestation `.nc`.

    Rows where any of time, depth, heading, pitch or roll is not finite are dropped and counted.

    Attributes:
        source: File(s) read. glider_id, dive_number: From the files.
        start_utc: Dive start on the glider's clock; `time_s` counts from it.
        time_s: Sample times, s since the start, strictly increasing.
        depth_m: Depth, m, positive down.
        heading_magnetic_deg: Compass heading, deg. heading_true_deg: Magnetic + variation, deg.
        pitch_deg, roll_deg: Attitude, deg.
        magnetic_variation_deg: Variation used, deg, positive east.
        gps_start, gps_end: Last fix before the dive (GPS2) and first after it (GPS), or None.
        rows_dropped: Samples removed for non-finite values.
        depth_avg_current_ne_mps: (north, east) depth-averaged current, m/s (netCDF only).
        ctd: CTD profile (netCDF only).
        gps_fixes: Every surface fix of the files (GPS1, GPS2, GPS present), in that order.
        magnetic_variation_source: Where the variation came from (a file's field, or
            "configured").
        flight_model: The flight-model constants, or None when the files do not carry them.
    """

    source: str
    glider_id: int
    dive_number: int
    start_utc: datetime
    time_s: np.ndarray
    depth_m: np.ndarray
    heading_magnetic_deg: np.ndarray
    heading_true_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    magnetic_variation_deg: float
    gps_start: GpsFix | None
    gps_end: GpsFix | None
    rows_dropped: int
    depth_avg_current_ne_mps: tuple[float, float] | None = None
    ctd: CtdProfile | None = None
    gps_fixes: tuple[GpsFix, ...] = ()
    magnetic_variation_source: str = ""
    flight_model: FlightModelParams | None = None

    @property
    def start_s(self) -> float:
        """Dive start on the glider's clock, s since the Unix epoch."""
        return (self.start_utc - _EPOCH).total_seconds()


def _variation(
    source: str, from_files: tuple[float, str] | None, configured_deg: float | None
) -> tuple[float, str]:
    """(variation deg, where from): the files' value, else the configured one."""
    if from_files is not None:
        return from_files
    if configured_deg is None:
        raise InputError(source, 0, "magnetic variation", "not in the files and not configured")
    if not (math.isfinite(configured_deg) and abs(configured_deg) <= 180.0):
        raise InputError(source, 0, "magnetic variation", f"configured {configured_deg!r}")
    return float(configured_deg), "configured"


def _dive_record(
    source: str,
    *,
    glider_id: int,
    dive_number: int,
    start_utc: datetime,
    columns: dict[str, np.ndarray],
    variation: tuple[float, str],
    gps: Mapping[str, GpsFix],
    flight_model: FlightModelParams | None,
    depth_avg_current_ne_mps: tuple[float, float] | None = None,
    ctd: CtdProfile | None = None,
) -> DiveRecord:
    """Build a DiveRecord from raw columns of equal length (elaps_t s, depth cm, head/pitch/roll
    deg, already range-checked)."""
    stacked = np.vstack([columns[name] for name in _CORE_ENG_COLUMNS])
    finite = np.all(np.isfinite(stacked), axis=0)
    time_s = columns["elaps_t"][finite]
    if time_s.size < 2 or np.any(np.diff(time_s) <= 0.0):
        raise InputError(source, 0, "elaps_t", "need ≥ 2 finite samples, strictly increasing")
    heading_magnetic = columns["head"][finite]
    variation_deg, variation_source = variation
    return DiveRecord(
        source=source,
        glider_id=glider_id,
        dive_number=dive_number,
        start_utc=start_utc,
        time_s=_readonly(time_s),
        depth_m=_readonly(columns["depth"][finite] / 100.0),
        heading_magnetic_deg=_readonly(heading_magnetic),
        heading_true_deg=_readonly(true_heading_deg(heading_magnetic, variation_deg)),
        pitch_deg=_readonly(columns["pitchAng"][finite]),
        roll_deg=_readonly(columns["rollAng"][finite]),
        magnetic_variation_deg=variation_deg,
        gps_start=gps.get("GPS2"),
        gps_end=gps.get("GPS"),
        rows_dropped=int(np.count_nonzero(~finite)),
        depth_avg_current_ne_mps=depth_avg_current_ne_mps,
        ctd=ctd,
        gps_fixes=tuple(gps[name] for name in _GPS_NAMES if name in gps),
        magnetic_variation_source=variation_source,
        flight_model=flight_model,
    )


def _log_variation(log: LogRecord) -> tuple[float, str] | None:
    """The `.log`'s variation (GPS2, else GPS1, else GPS) and the field it came from."""
    for name in ("GPS2", "GPS1", "GPS"):
        if name in log.gps and math.isfinite(log.gps[name].magvar_deg):
            return log.gps[name].magvar_deg, f"{log.path} ${name}"
    return None


def load_dive(
    eng_path: str | Path,
    log_path: str | Path | None = None,
    *,
    magnetic_variation_deg: float | None = None,
) -> DiveRecord:
    """A DiveRecord from a `.eng` and its `.log` (default: the `.log` beside the `.eng`).

    The magnetic variation is the `.log`'s (`$GPS2`, else `$GPS1`, else `$GPS`), else
    `magnetic_variation_deg` (deg, positive east); the record says which was used."""
    eng = read_eng(eng_path)
    log_file = Path(eng_path).with_suffix(".log") if log_path is None else Path(log_path)
    log = read_log(log_file)
    if (log.glider_id, log.dive_number) != (eng.glider_id, eng.dive_number):
        raise InputError(
            str(log_file),
            log.line_of("DIVE"),
            "ID/DIVE",
            f"log is glider {log.glider_id} dive {log.dive_number}, "
            f"eng is glider {eng.glider_id} dive {eng.dive_number}",
        )
    has_flight_model = all(name in log.params for name in ("HD_A", "HD_B", "HD_C", "MASS", "RHO"))
    return _dive_record(
        f"{eng.path} + {log.path}",
        glider_id=eng.glider_id,
        dive_number=eng.dive_number,
        start_utc=eng.start_utc,
        columns={name: eng.column(name) for name in _CORE_ENG_COLUMNS},
        variation=_variation(log.path, _log_variation(log), magnetic_variation_deg),
        gps=log.gps,
        flight_model=log.flight_model if has_flight_model else None,
    )


# --------------------------------------------------------------------------- .nc

#: What h5py raises on a damaged file (HDF5 errors come as OSError, KeyError, RuntimeError or
#: ValueError; damaged types, shapes and references as the others).
_H5_ERRORS = (
    OSError,
    KeyError,
    RuntimeError,
    ValueError,
    TypeError,
    IndexError,
    AttributeError,
    OverflowError,
    MemoryError,
)


def _h5_reason(err: BaseException) -> str:
    """What h5py said, on one line and short (its messages hold the HDF5 error stack)."""
    text = " ".join(str(err).split())
    return (
        f"unreadable ({type(err).__name__}: {text[:60]})"
        if text
        else f"unreadable ({type(err).__name__})"
    )


class _NcFile:
    """Checked access to the variables of an open basestation netCDF-4 file: every failure is a
    ReadError naming the variable."""

    def __init__(self, source: str, handle) -> None:
        self.source = source
        self.handle = handle

    def fail(self, place: str, reason: str) -> ReadError:
        return ReadError(self.source, reason, place=place)

    def has(self, name: str) -> bool:
        try:
            return name in self.handle
        except _H5_ERRORS as err:
            raise self.fail(f"variable {name!r}", _h5_reason(err)) from err

    def numbers(self, name: str, units: str | None = None, *, scalar: bool = False) -> np.ndarray:
        """A numeric variable as floats (1-D, or one value when scalar), units checked."""
        place = f"variable {name!r}"
        if not self.has(name):
            raise self.fail(place, "missing")
        try:
            variable = self.handle[name]
            shape, kind, size = variable.shape, variable.dtype.kind, variable.size
            if kind not in "fiu":
                raise self.fail(place, f"not numeric (dtype {variable.dtype})")
            expected = (size == 1) if scalar else (len(shape) == 1 and size >= 1)
            if not expected or size > MAX_NC_VALUES:
                raise self.fail(place, f"shape {shape}")
            if units is not None:
                found = variable.attrs.get("units", b"")
                found = found.decode("ascii", "replace") if isinstance(found, bytes) else found
                if found != units:
                    raise self.fail(place, f"units {_excerpt(found)}, expected {units!r}")
            values = np.asarray(variable[()], dtype=float).reshape(-1)
        except _H5_ERRORS as err:
            raise self.fail(place, _h5_reason(err)) from err
        if values.size != size:
            raise self.fail(place, f"{values.size} values read, {size} declared")
        return values

    def scalar(self, name: str, bounds: tuple[float, float]) -> float:
        """A finite scalar within bounds."""
        value = float(self.numbers(name, scalar=True)[0])
        if not (math.isfinite(value) and bounds[0] <= value <= bounds[1]):
            raise self.fail(
                f"variable {name!r}", f"{value:.6g} outside [{bounds[0]:g}, {bounds[1]:g}]"
            )
        return value

    def columns(self, names: Mapping[str, tuple[str, str | None]]) -> dict[str, np.ndarray]:
        """Several 1-D variables of one common length, by key: key → (variable, units)."""
        columns = {key: self.numbers(name, units) for key, (name, units) in names.items()}
        (first_key, first), *others = columns.items()
        for key, values in others:
            if values.size != first.size:
                reason = f"{values.size} values, {names[first_key][0]!r} has {first.size}"
                raise self.fail(f"variable {names[key][0]!r}", reason)
        return columns

    def start_s(self) -> float:
        """The global attribute start_time, s since the epoch on the glider's clock."""
        try:
            raw = self.handle.attrs.get("start_time")
            values = None if raw is None else np.asarray(raw).reshape(-1)
            value = float(values[0]) if values is not None and values.size == 1 else math.nan
        except _H5_ERRORS as err:
            raise self.fail("attribute 'start_time'", _h5_reason(err)) from err
        low, high = _START_BOUNDS_S
        if not (math.isfinite(value) and low <= value <= high):
            raise self.fail("attribute 'start_time'", "missing or not a time from 1990 to 2100")
        return value


#: The `.nc` variables of the attitude history: key → (variable, units).
_NC_ENG = {
    "elaps_t": ("eng_elaps_t", "seconds"),
    "depth": ("eng_depth", "cm"),
    "head": ("eng_head", "degrees"),
    "pitchAng": ("eng_pitchAng", "degrees"),
    "rollAng": ("eng_rollAng", "degrees"),
}
_NC_GPS = {
    "time": ("log_gps_time", "seconds since 1970-1-1 00:00:00"),
    "lat": ("log_gps_lat", "degrees_north"),
    "lon": ("log_gps_lon", "degrees_east"),
    "hdop": ("log_gps_hdop", None),
}
_NC_GPS_OPTIONAL = {
    "first_fix_s": "log_gps_first_fix_time",
    "final_fix_s": "log_gps_final_fix_time",
    "magvar": "log_gps_magvar",
}
_NC_CTD = {
    "time_s": ("ctd_time", "seconds since 1970-1-1 00:00:00"),
    "depth_m": ("ctd_depth", "meters"),
    "temperature_c": ("temperature", "degrees_Celsius"),
    "salinity_psu": ("salinity", None),
    "sound_speed_mps": ("sound_velocity", "m/s"),
}


def _nc_gps(nc: _NcFile) -> dict[str, GpsFix]:
    """The surface fixes from the `log_gps_*` variables (GPS1, GPS2, GPS; a NaN time or
    position means that fix is absent)."""
    if not nc.has("log_gps_time"):
        return {}
    keys = dict(_NC_GPS)
    keys |= {key: (name, None) for key, name in _NC_GPS_OPTIONAL.items() if nc.has(name)}
    gps = nc.columns(keys)
    if gps["time"].size != len(_GPS_NAMES):
        raise nc.fail("variable 'log_gps_time'", f"{gps['time'].size} fixes, expected 3")
    bounds = {"time": _START_BOUNDS_S, "lat": (-90.0, 90.0), "lon": (-180.0, 180.0)}
    bounds |= {key: _GPS_BOUNDS[key] for key in ("hdop", *_NC_GPS_OPTIONAL)}
    fixes = {}
    for index, name in enumerate(_GPS_NAMES):
        if not all(math.isfinite(gps[key][index]) for key in ("time", "lat", "lon")):
            continue  # the basestation writes NaN for a fix the glider did not get
        for key, values in gps.items():
            (low, high), value = bounds[key], float(values[index])
            optional_nan = key in _NC_GPS_OPTIONAL and math.isnan(value)
            if not (optional_nan or low <= value <= high):
                reason = f"{name}: {value:.6g} outside [{low:g}, {high:g}]"
                raise nc.fail(f"variable {keys[key][0]!r}", reason)
        optional = {k: float(gps[k][index]) if k in gps else math.nan for k in _NC_GPS_OPTIONAL}
        fixes[name] = GpsFix(
            name=name,
            time_utc=_EPOCH + timedelta(seconds=float(gps["time"][index])),
            lat_deg=float(gps["lat"][index]),
            lon_deg=float(gps["lon"][index]),
            first_fix_s=optional["first_fix_s"],
            hdop=float(gps["hdop"][index]),
            final_fix_s=optional["final_fix_s"],
            magvar_deg=optional["magvar"],
        )
    return fixes


def _nc_ctd(nc: _NcFile, start_epoch_s: float) -> CtdProfile | None:
    """The CTD profile, or None when the file has no `ctd_time`."""
    if not nc.has("ctd_time"):
        return None
    ctd_columns = nc.columns(_NC_CTD)
    ctd_columns["time_s"] = ctd_columns["time_s"] - start_epoch_s
    finite = np.all(np.isfinite(np.vstack(list(ctd_columns.values()))), axis=0)
    return CtdProfile(
        **{key: _readonly(column[finite]) for key, column in ctd_columns.items()},
        rows_dropped=int(np.count_nonzero(~finite)),
    )


def _nc_flight_model(nc: _NcFile) -> FlightModelParams | None:
    """The flight-model constants (log_HD_A/B/C, log_MASS g, log_RHO g/cc, sg_cal_hd_s,
    sg_cal_glider_length), or None when the file has no `log_HD_A`."""
    if not nc.has("log_HD_A"):
        return None
    names = {"hd_a": "log_HD_A", "hd_b": "log_HD_B", "hd_c": "log_HD_C", "mass_kg": "log_MASS"}
    names |= {"rho_kg_m3": "log_RHO", "hd_s": "sg_cal_hd_s", "length_m": "sg_cal_glider_length"}
    scale = {"mass_kg": 1e-3, "rho_kg_m3": 1e3}
    values = {
        key: float(nc.numbers(name, scalar=True)[0]) * scale.get(key, 1.0)
        for key, name in names.items()
        if nc.has(name) or key not in ("hd_s", "length_m")
    }
    return _checked_flight_model(values, lambda key, why: nc.fail(f"variable {names[key]!r}", why))


def _nc_identifier(nc: _NcFile, name: str) -> int:
    value = nc.scalar(name, (0.0, 999_999.0))
    if not value.is_integer():
        raise nc.fail(f"variable {name!r}", f"not an id: {value:.6g}")
    return int(value)


def read_nc(path: str | Path, *, magnetic_variation_deg: float | None = None) -> DiveRecord:
    """A DiveRecord from a basestation per-dive netCDF-4 (HDF5) file, with its current and CTD.

    Reads eng_elaps_t (s), eng_depth (checked to be cm), eng_head (magnetic), eng_pitchAng,
    eng_rollAng, log_ID, log_DIVE, the global attribute start_time; if present the
    `log_gps_*` fixes, magnetic_variation (else `magnetic_variation_deg`, deg positive east),
    depth_avg_curr_north/east, ctd_time/ctd_depth/temperature/salinity/sound_velocity and the
    flight-model constants. Raises ReadError naming the variable on a damaged file.
    """
    import h5py  # noqa: PLC0415 (h5py takes ~0.1 s to import; only .nc input needs it)

    source = str(path)
    data = _read_bounded(source, MAX_NC_BYTES)
    if data[:8] != b"\x89HDF\r\n\x1a\n":
        raise ReadError(source, "not a netCDF-4 (HDF5) file", place="file")
    try:
        handle = h5py.File(source, "r")
    except _H5_ERRORS as err:
        raise ReadError(source, f"damaged HDF5: {_h5_reason(err)}", place="file") from err
    with handle:
        nc = _NcFile(source, handle)
        start_epoch_s = nc.start_s()
        columns = nc.columns(_NC_ENG)
        for key, values in columns.items():
            index = _first_out_of_bounds(values, _CORE_BOUNDS[key])
            if index is not None:
                low, high = _CORE_BOUNDS[key]
                reason = f"element {index}: {values[index]:.6g} outside [{low:g}, {high:g}]"
                raise nc.fail(f"variable {_NC_ENG[key][0]!r}", reason)
        from_file = None
        if nc.has("magnetic_variation"):
            from_file = (
                nc.scalar("magnetic_variation", (-180.0, 180.0)),
                f"{source} magnetic_variation",
            )
        current = None
        if nc.has("depth_avg_curr_north"):
            current = (
                nc.scalar("depth_avg_curr_north", (-10.0, 10.0)),
                nc.scalar("depth_avg_curr_east", (-10.0, 10.0)),
            )
        return _dive_record(
            source,
            glider_id=_nc_identifier(nc, "log_ID"),
            dive_number=_nc_identifier(nc, "log_DIVE"),
            start_utc=_EPOCH + timedelta(seconds=start_epoch_s),
            columns=columns,
            variation=_variation(source, from_file, magnetic_variation_deg),
            gps=_nc_gps(nc),
            flight_model=_nc_flight_model(nc),
            depth_avg_current_ne_mps=current,
            ctd=_nc_ctd(nc, start_epoch_s),
        )
