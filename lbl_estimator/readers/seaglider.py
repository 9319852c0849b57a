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
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import h5py
import numpy as np

from lbl_estimator.errors import InputError

__all__ = [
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

LogValue = int | float | str | tuple[int | float | str, ...]

_INT_RE = re.compile(r"^[+-]?\d+$")
_GPS_FIELDS = ("date", "time", "lat", "lon", "first_fix_s", "hdop", "final_fix_s", "magvar")
_GPS_NAMES = ("GPS1", "GPS2", "GPS")
_CORE_ENG_COLUMNS = ("elaps_t", "depth", "head", "pitchAng", "rollAng")


def true_heading_deg(magnetic_deg: np.ndarray, variation_east_deg: float) -> np.ndarray:
    """True heading in [0, 360) deg from magnetic heading and variation (deg, positive east)."""
    return np.mod(np.asarray(magnetic_deg, dtype=float) + variation_east_deg, 360.0)


def _readonly(values: np.ndarray) -> np.ndarray:
    values = np.array(values, dtype=float)
    values.setflags(write=False)
    return values


# --------------------------------------------------------------------------- .eng


@dataclass(frozen=True, eq=False)
class EngRecord:
    """One `.eng` file: header, column names and the data table (one row per sample).

    Attributes:
        path: File read.
        header: `%key: value` header lines, values as strings (without `%columns`/`%data`).
        columns: Column names in file order.
        data: Table, shape (rows, columns), floats; NaN where the file says NaN.
        start_utc: Dive start from `%start`, UTC.
    """

    path: str
    header: Mapping[str, str]
    columns: tuple[str, ...]
    data: np.ndarray
    start_utc: datetime

    def column(self, name: str) -> np.ndarray:
        """The named column as a read-only float array; KeyError naming the file if absent."""
        try:
            index = self.columns.index(name)
        except ValueError:
            raise KeyError(f"{self.path}: no column {name!r} (have {self.columns})") from None
        return self.data[:, index]

    @property
    def glider_id(self) -> int:
        """Glider serial number from `%glider`."""
        return int(self.header["glider"])

    @property
    def dive_number(self) -> int:
        """Dive number from `%dive`."""
        return int(self.header["dive"])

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
    if len(fields) != 6:
        raise InputError(path, line_no, "start", f"expected 6 fields MM DD YYY hh mm ss: {text!r}")
    try:
        month, day, year_since_1900, hour, minute, second = (int(f) for f in fields)
        return datetime(1900 + year_since_1900, month, day, hour, minute, second, tzinfo=UTC)
    except (ValueError, OverflowError) as err:  # OverflowError: a number beyond a C int
        raise InputError(path, line_no, "start", f"bad date {text!r}: {err}") from err


def _parse_eng_row(path: str, line_no: int, columns: tuple[str, ...], line: str) -> list[float]:
    tokens = line.split()
    if len(tokens) != len(columns):
        raise InputError(path, line_no, "row", f"{len(tokens)} values for {len(columns)} columns")
    row = []
    for column, token in zip(columns, tokens, strict=True):
        try:
            row.append(float(token))  # float() accepts the NaN tokens the glider writes
        except ValueError as err:
            raise InputError(path, line_no, column, f"not a number: {token!r}") from err
    return row


def read_eng(path: str | Path) -> EngRecord:
    """Read a Seaglider `.eng` file. Raises InputError naming file, line and column."""
    name = str(path)
    with open(path, encoding="ascii", errors="replace") as handle:
        lines = [(n, raw.strip()) for n, raw in enumerate(handle, start=1) if raw.strip()]
    header: dict[str, str] = {}
    data_at = next((i for i, (_, line) in enumerate(lines) if line.startswith("%data")), None)
    if data_at is None:
        raise InputError(name, len(lines), "data", "no %data line")
    for line_no, line in lines[:data_at]:
        key, sep, value = line[1:].partition(":")
        if not line.startswith("%") or not sep:
            raise InputError(name, line_no, "header", f"expected '%key: value': {line!r}")
        header[key.strip()] = value.strip()
    if "start" not in header or "columns" not in header:
        raise InputError(name, 0, "header", "missing %start or %columns line")
    start_line = next(n for n, line in lines if line.startswith("%start"))
    start_utc = _parse_eng_start(name, start_line, header["start"])
    columns = tuple(c.strip() for c in header.pop("columns").split(","))
    missing = [c for c in _CORE_ENG_COLUMNS if c not in columns]
    if missing:
        raise InputError(name, 0, "columns", f"missing columns {missing}")
    for key in ("glider", "dive"):
        if not _INT_RE.match(header.get(key, "")):
            raise InputError(name, 0, key, f"missing or non-integer %{key}")
    rows = [_parse_eng_row(name, n, columns, line) for n, line in lines[data_at + 1 :]]
    data = _readonly(np.array(rows, dtype=float).reshape(len(rows), len(columns)))
    return EngRecord(name, header, columns, data, start_utc)


# --------------------------------------------------------------------------- .log


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One GPS fix from the `.log` (`$GPS1` first before the dive, `$GPS2` last before it,
    `$GPS` first after surfacing).

    Attributes:
        name: "GPS1", "GPS2" or "GPS".
        time_utc: Fix time, UTC.
        lat_deg, lon_deg: Decimal degrees, north / east positive.
        first_fix_s, final_fix_s: Time to first fix and to the fix used, s.
        hdop: Horizontal dilution of precision.
        magvar_deg: Magnetic variation, deg, positive east.
    """

    name: str
    time_utc: datetime
    lat_deg: float
    lon_deg: float
    first_fix_s: float
    hdop: float
    final_fix_s: float
    magvar_deg: float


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


@dataclass(frozen=True, slots=True)
class FlightModelParams:
    """Hydrodynamic flight-model parameters from the `.log`.

    Attributes:
        hd_a: Lift coefficient, 1/deg. hd_b: drag coefficient. hd_c: induced-drag coefficient.
        mass_kg: Vehicle mass (`MASS` is logged in g), kg.
        rho_kg_m3: Expected density at the deepest point (`RHO` is logged in g/cc), kg/m³.
    """

    hd_a: float
    hd_b: float
    hd_c: float
    mass_kg: float
    rho_kg_m3: float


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

    def number(self, name: str) -> float:
        """A single numeric parameter as float; InputError naming the file if absent."""
        value = self.params.get(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(self.path, 0, name, f"missing or not a single number: {value!r}")
        return float(value)

    @property
    def glider_id(self) -> int:
        """Glider serial number (`$ID`)."""
        return int(self.number("ID"))

    @property
    def dive_number(self) -> int:
        """Dive number (`$DIVE`)."""
        return int(self.number("DIVE"))

    @property
    def transponder(self) -> TransponderParams:
        """Transponder parameters (XPDR_*)."""
        pings = self.params.get("XPDR_PINGS", ())
        pings_fields = pings if isinstance(pings, tuple) else (pings,)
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
        """Flight-model parameters (HD_A, HD_B, HD_C, MASS, RHO)."""
        return FlightModelParams(
            hd_a=self.number("HD_A"),
            hd_b=self.number("HD_B"),
            hd_c=self.number("HD_C"),
            mass_kg=self.number("MASS") / 1000.0,
            rho_kg_m3=self.number("RHO") * 1000.0,
        )

    @property
    def magnetic_variation_deg(self) -> float:
        """Variation at the dive start, deg, positive east (from GPS2, else GPS1, else GPS)."""
        for name in ("GPS2", "GPS1", "GPS"):
            if name in self.gps:
                return self.gps[name].magvar_deg
        raise InputError(self.path, 0, "GPS", "no GPS fix, so no magnetic variation")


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


def _parse_gps(path: str, line_no: int, name: str, fields: list[str]) -> GpsFix:
    if len(fields) < len(_GPS_FIELDS):
        raise InputError(
            path, line_no, name, f"{len(fields)} fields, expected at least {len(_GPS_FIELDS)}"
        )
    values: dict[str, float] = {}
    for field_name, token in zip(_GPS_FIELDS[2:], fields[2:], strict=False):
        try:
            values[field_name] = float(token)
        except ValueError as err:
            raise InputError(
                path, line_no, f"{name}.{field_name}", f"not a number: {token!r}"
            ) from err
    try:
        time_utc = datetime.strptime(fields[0] + fields[1], "%d%m%y%H%M%S").replace(tzinfo=UTC)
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
                raise InputError(path, line_no, "header", f"expected 'key: value': {line!r}")
            if key.strip() == "data":
                in_data = True
            else:
                header[key.strip()] = text.strip()
            continue
        in_data = True
        name, sep, rest = line[1:].partition(",")
        if not line.startswith("$") or not sep or not name:
            raise InputError(path, line_no, "line", f"expected '$NAME,value': {line!r}")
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
    with open(path, encoding="ascii", errors="replace") as handle:
        return _parse_log_lines(str(path), handle.readlines())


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
    """One dive's attitude history, from `.eng` + `.log` or from the basestation `.nc`.

    Rows where any of time, depth, heading, pitch or roll is not finite are dropped and counted.

    Attributes:
        source: File(s) read. glider_id, dive_number: From the files.
        start_utc: Dive start, UTC; `time_s` counts from it.
        time_s: Sample times, s since the start, strictly increasing.
        depth_m: Depth, m, positive down.
        heading_magnetic_deg: Compass heading, deg. heading_true_deg: Magnetic + variation, deg.
        pitch_deg, roll_deg: Attitude, deg.
        magnetic_variation_deg: Variation used, deg, positive east.
        gps_start, gps_end: Last fix before the dive (GPS2) and first after it (GPS), or None.
        rows_dropped: Samples removed for non-finite values.
        depth_avg_current_ne_mps: (north, east) depth-averaged current, m/s (netCDF only).
        ctd: CTD profile (netCDF only).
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


def _dive_record(
    source: str,
    *,
    glider_id: int,
    dive_number: int,
    start_utc: datetime,
    columns: dict[str, np.ndarray],
    variation_deg: float,
    gps: Mapping[str, GpsFix],
    depth_avg_current_ne_mps: tuple[float, float] | None = None,
    ctd: CtdProfile | None = None,
) -> DiveRecord:
    """Build a DiveRecord from raw columns (elaps_t s, depth cm, head/pitch/roll deg)."""
    stacked = np.vstack([columns[name] for name in _CORE_ENG_COLUMNS])
    finite = np.all(np.isfinite(stacked), axis=0)
    time_s = columns["elaps_t"][finite]
    if time_s.size < 2 or np.any(np.diff(time_s) <= 0.0):
        raise InputError(source, 0, "elaps_t", "need ≥ 2 finite samples, strictly increasing")
    heading_magnetic = columns["head"][finite]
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
    )


def load_dive(eng_path: str | Path, log_path: str | Path | None = None) -> DiveRecord:
    """A DiveRecord from a `.eng` and its `.log` (default: the `.log` beside the `.eng`)."""
    eng = read_eng(eng_path)
    log_file = Path(eng_path).with_suffix(".log") if log_path is None else Path(log_path)
    if not log_file.is_file():
        raise InputError(str(log_file), 0, "file", "no .log: needed for the magnetic variation")
    log = read_log(log_file)
    if (log.glider_id, log.dive_number) != (eng.glider_id, eng.dive_number):
        raise InputError(
            str(log_file),
            0,
            "ID/DIVE",
            f"log is glider {log.glider_id} dive {log.dive_number}, "
            f"eng is glider {eng.glider_id} dive {eng.dive_number}",
        )
    columns = {name: eng.column(name) for name in _CORE_ENG_COLUMNS}
    return _dive_record(
        f"{eng.path} + {log.path}",
        glider_id=eng.glider_id,
        dive_number=eng.dive_number,
        start_utc=eng.start_utc,
        columns=columns,
        variation_deg=log.magnetic_variation_deg,
        gps=log.gps,
    )


# --------------------------------------------------------------------------- .nc


def _nc_scalar(source: str, nc: h5py.File, name: str) -> float:
    if name not in nc:
        raise InputError(source, 0, name, "variable missing")
    return float(np.asarray(nc[name][()]).reshape(-1)[0])


def _nc_array(source: str, nc: h5py.File, name: str, units: str | None = None) -> np.ndarray:
    if name not in nc:
        raise InputError(source, 0, name, "variable missing")
    variable = nc[name]
    if units is not None:
        found = variable.attrs.get("units", b"")
        found = found.decode() if isinstance(found, bytes) else str(found)
        if found != units:
            raise InputError(source, 0, name, f"units {found!r}, expected {units!r}")
    return np.asarray(variable[()], dtype=float)


def _nc_string(nc: h5py.File, name: str) -> str | None:
    return nc[name][()].tobytes().decode("ascii").strip("\x00 ") if name in nc else None


def read_nc(path: str | Path) -> DiveRecord:
    """A DiveRecord from a basestation per-dive netCDF-4 (HDF5) file, with its current and CTD.

    Reads eng_elaps_t (s), eng_depth (checked to be cm), eng_head (magnetic), eng_pitchAng,
    eng_rollAng, magnetic_variation, the logged `$GPS1/$GPS2/$GPS` strings,
    depth_avg_curr_north/east and ctd_time/ctd_depth/temperature/salinity/sound_velocity.
    """
    source = str(path)
    with open(path, "rb") as handle:
        if handle.read(8) != b"\x89HDF\r\n\x1a\n":
            raise InputError(source, 0, "file", "not a netCDF-4 (HDF5) file")
    with h5py.File(path, "r") as nc:
        start_epoch_s = float(np.asarray(nc.attrs["start_time"]).reshape(-1)[0])
        columns = {
            "elaps_t": _nc_array(source, nc, "eng_elaps_t", "seconds"),
            "depth": _nc_array(source, nc, "eng_depth", "cm"),
            "head": _nc_array(source, nc, "eng_head", "degrees"),
            "pitchAng": _nc_array(source, nc, "eng_pitchAng", "degrees"),
            "rollAng": _nc_array(source, nc, "eng_rollAng", "degrees"),
        }
        gps_lines = [_nc_string(nc, f"log_{name}") for name in _GPS_NAMES]
        gps = _parse_log_lines(source, [line for line in gps_lines if line is not None]).gps
        ctd_columns = {
            "time_s": _nc_array(source, nc, "ctd_time", "seconds since 1970-1-1 00:00:00")
            - start_epoch_s,
            "depth_m": _nc_array(source, nc, "ctd_depth", "meters"),
            "temperature_c": _nc_array(source, nc, "temperature", "degrees_Celsius"),
            "salinity_psu": _nc_array(source, nc, "salinity"),
            "sound_speed_mps": _nc_array(source, nc, "sound_velocity", "m/s"),
        }
        finite = np.all(np.isfinite(np.vstack(list(ctd_columns.values()))), axis=0)
        ctd = CtdProfile(
            **{key: _readonly(column[finite]) for key, column in ctd_columns.items()},
            rows_dropped=int(np.count_nonzero(~finite)),
        )
        current = (
            _nc_scalar(source, nc, "depth_avg_curr_north"),
            _nc_scalar(source, nc, "depth_avg_curr_east"),
        )
        return _dive_record(
            source,
            glider_id=int(_nc_scalar(source, nc, "log_ID")),
            dive_number=int(_nc_scalar(source, nc, "log_DIVE")),
            start_utc=datetime(1970, 1, 1, tzinfo=UTC) + timedelta(seconds=start_epoch_s),
            columns=columns,
            variation_deg=_nc_scalar(source, nc, "magnetic_variation"),
            gps=gps,
            depth_avg_current_ne_mps=current,
            ctd=ctd,
        )
