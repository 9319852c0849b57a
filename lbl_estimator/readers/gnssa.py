"""Reader of GNSS-acoustic (GNSS-A) survey files in the GARPOS format (Watanabe et al. 2020,
Front. Earth Sci., doi:10.3389/feart.2020.597532): a survey vessel ranging seafloor
transponders one at a time, with its GNSS antenna position and attitude at transmit and at
receive. Room: ``lbl_estimator/readers`` (real outside files; no simulation import).

Three files per campaign:

* ``*-obs.csv``: one row per ping (a ``#`` comment line, then a header whose first column is an
  unnamed row index). Used columns: ``MT`` transponder, ``TT`` travel time (s), ``flag``,
  ``ST``/``RT`` transmit/receive time (s of day), ``ant_e0,ant_n0,ant_u0`` /
  ``ant_e1,ant_n1,ant_u1`` antenna position (m, local east/north/up about the site origin) and
  ``head0,pitch0,roll0`` / ``head1,pitch1,roll1`` (degrees) at transmit / receive.
* ``*-initcfg.ini``: the site (``[Site-parameter]``: origin, ``Stations``), each transponder's
  a priori position ``<MT>_dPos`` (E, N, U m; the sigmas after them are not read) and the
  antenna-to-transducer offset ``ATDoffset`` (forward, rightward, downward m, ship frame).
* ``*-svp.csv``: sound-velocity profile, header ``depth,speed`` (m, m/s).

Conventions of the source, as its solver applies them (GARPOS ``coordinate_trans.corr_attitude``
and ``traveltime.calc_traveltime``, checked against the shared SAGA data in this project's
``bench/gnssa_saga.py``):

* ``TT`` is the *net* two-way acoustic travel time: the transponder's response time is already
  subtracted (Japan Coast Guard, GNSS-A data in GARPOS format, doi:10.57553/2024001). It is
  modelled as the one-way time from the transducer at ``ST`` to the transponder plus the
  one-way time from the transponder to the transducer at ``RT``. ``RT − ST − TT`` is the
  response time (about 1.0615 s on the SAGA transponders).
* Depth in the profile is −U of the same local frame (the solver uses ``−up`` as depth).
* The transducer is the antenna plus ``R(heading, pitch, roll) · (forward, rightward,
  downward)``, R = Rz(heading) · Ry(pitch) · Rx(roll) into north/east/down: heading from north,
  clockwise; pitch positive bow up; roll positive starboard down (:func:`transducer_offset_enu`).
* ``flag`` True marks a shot the source does not use.

Every malformed value raises :class:`~lbl_estimator.errors.InputError` naming the file, the
1-based line and the column (for the ``.ini`` file: the key). Units: s, m, m/s; angles in
radians in the records (degrees in the files).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from lbl_estimator.errors import InputError
from lbl_estimator.readers.csv_logs import CsvRow, cell_number, csv_rows
from lbl_estimator.readers.text_input import read_bytes
from lbl_estimator.sound_speed import PLAUSIBLE_SPEED_MPS

__all__ = [
    "OBS_COLUMNS",
    "SVP_COLUMNS",
    "GnssaShot",
    "GnssaSite",
    "SoundVelocityTable",
    "read_gnssa_shots",
    "read_gnssa_site",
    "read_sound_velocity_table",
    "transducer_offset_enu",
    "transducer_positions_enu",
]

#: Columns of ``*-obs.csv`` this reader uses (others, e.g. ``ResiTT``, are ignored).
OBS_COLUMNS = (
    "MT",
    "TT",
    "flag",
    "ST",
    "ant_e0",
    "ant_n0",
    "ant_u0",
    "head0",
    "pitch0",
    "roll0",
    "RT",
    "ant_e1",
    "ant_n1",
    "ant_u1",
    "head1",
    "pitch1",
    "roll1",
)

#: Largest ``initcfg.ini`` read, bytes (a real one is about 2 kB).
MAX_INI_BYTES = 2**20

#: Columns of ``*-svp.csv``.
SVP_COLUMNS = ("depth", "speed")

_FLAG_VALUES = {"true": True, "false": False}


@dataclass(frozen=True, slots=True)
class GnssaShot:
    """One ping of the vessel and the reply of one transponder.

    Attributes:
        line: 1-based line of the shot in its file.
        transponder: Transponder name (``MT``), e.g. ``"M11"``.
        travel_time_s: Net two-way acoustic travel time ``TT``, s (response time removed).
        transmit_time_s, receive_time_s: ``ST`` and ``RT``, s of day.
        antenna_transmit_enu_m, antenna_receive_enu_m: Antenna east, north, up at ``ST`` and
            ``RT``, m.
        attitude_transmit_rad, attitude_receive_rad: Heading, pitch, roll at ``ST`` and
            ``RT``, rad.
        rejected: The source's ``flag`` (True: the source does not use this shot).
    """

    line: int
    transponder: str
    travel_time_s: float
    transmit_time_s: float
    receive_time_s: float
    antenna_transmit_enu_m: tuple[float, float, float]
    antenna_receive_enu_m: tuple[float, float, float]
    attitude_transmit_rad: tuple[float, float, float]
    attitude_receive_rad: tuple[float, float, float]
    rejected: bool

    @property
    def response_time_s(self) -> float:
        """RT − ST − TT: the transponder's response time (and fixed delays), s."""
        return self.receive_time_s - self.transmit_time_s - self.travel_time_s


@dataclass(frozen=True)
class GnssaSite:
    """A campaign's site file.

    Attributes:
        name, campaign, date: ``Site_name``, ``Campaign`` and ``Date(UTC)`` as written.
        latitude_deg, longitude_deg, height_m: Origin of the local east/north/up frame.
        transponders: Transponder name -> a priori (east, north, up) position, m, in the order
            of ``Stations``.
        antenna_to_transducer_frd_m: ``ATDoffset``: forward, rightward, downward, m.
    """

    name: str
    campaign: str
    date: str
    latitude_deg: float
    longitude_deg: float
    height_m: float
    transponders: Mapping[str, tuple[float, float, float]]
    antenna_to_transducer_frd_m: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class SoundVelocityTable:
    """A sound-velocity profile as measured: depth (m, positive down, strictly increasing) and
    sound speed (m/s), read-only arrays of equal length."""

    depth_m: npt.NDArray[np.float64]
    speed_mps: npt.NDArray[np.float64]


def _angle_rad(path: Path, row: CsvRow, column: str, limit_deg: float | None) -> float:
    value = cell_number(path, row, column)
    if limit_deg is not None and abs(value) > limit_deg:
        reason = f"angle {value} degrees outside [-{limit_deg}, {limit_deg}]"
        raise InputError(str(path), row.line, column, reason)
    return math.radians(value)


def _attitude(path: Path, row: CsvRow, suffix: str) -> tuple[float, float, float]:
    """Heading (any finite value, wrapped later), pitch within ±90°, roll within ±180°."""
    return (
        _angle_rad(path, row, f"head{suffix}", None),
        _angle_rad(path, row, f"pitch{suffix}", 90.0),
        _angle_rad(path, row, f"roll{suffix}", 180.0),
    )


def _enu(path: Path, row: CsvRow, suffix: str) -> tuple[float, float, float]:
    east, north, up = (cell_number(path, row, f"ant_{axis}{suffix}") for axis in "enu")
    return east, north, up


def _shot(path: Path, row: CsvRow) -> GnssaShot:
    name = str(path)
    transponder = row.cells["MT"]
    if not transponder:
        raise InputError(name, row.line, "MT", "empty transponder name")
    travel_time = cell_number(path, row, "TT")
    if travel_time <= 0.0:
        raise InputError(name, row.line, "TT", f"travel time must be positive: {travel_time}")
    flag = _FLAG_VALUES.get(row.cells["flag"].lower())
    if flag is None:
        raise InputError(name, row.line, "flag", f"not True or False: {row.cells['flag']!r}")
    transmit = cell_number(path, row, "ST")
    receive = cell_number(path, row, "RT")
    if receive < transmit + travel_time:
        reason = f"receive time {receive} s is before transmit time {transmit} s + TT"
        raise InputError(name, row.line, "RT", reason)
    return GnssaShot(
        line=row.line,
        transponder=transponder,
        travel_time_s=travel_time,
        transmit_time_s=transmit,
        receive_time_s=receive,
        antenna_transmit_enu_m=_enu(path, row, "0"),
        antenna_receive_enu_m=_enu(path, row, "1"),
        attitude_transmit_rad=_attitude(path, row, "0"),
        attitude_receive_rad=_attitude(path, row, "1"),
        rejected=flag,
    )


def read_gnssa_shots(path: str | Path) -> tuple[GnssaShot, ...]:
    """Read a GARPOS ``*-obs.csv`` file, one GnssaShot per data row, in file order.

    Raises:
        InputError: Missing column, unparsable or non-finite number, non-positive ``TT``,
            ``RT`` before ``ST + TT``, a ``flag`` that is not True/False, pitch beyond ±90°
            or roll beyond ±180°; names the file, the line and the column.
    """
    path = Path(path)
    rows = csv_rows(path, OBS_COLUMNS, ignore_unknown=True, comment_prefix="#")
    return tuple(_shot(path, row) for row in rows)


def read_sound_velocity_table(path: str | Path) -> SoundVelocityTable:
    """Read a GARPOS ``*-svp.csv`` profile (header ``depth,speed``; ``#`` lines skipped).

    Raises:
        InputError: Missing column, unparsable or non-finite number, negative or
            non-increasing depth, a speed outside ``sound_speed.PLAUSIBLE_SPEED_MPS``.
    """
    path = Path(path)
    low, high = PLAUSIBLE_SPEED_MPS
    depths: list[float] = []
    speeds: list[float] = []
    for row in csv_rows(path, SVP_COLUMNS, ignore_unknown=True, comment_prefix="#"):
        depth, speed = (cell_number(path, row, column) for column in SVP_COLUMNS)
        if depth < 0.0 or (depths and depth <= depths[-1]):
            reason = f"depth must be >= 0 and increase strictly: {depth}"
            raise InputError(str(path), row.line, "depth", reason)
        if not low <= speed <= high:
            reason = f"sound speed {speed} m/s outside [{low}, {high}]"
            raise InputError(str(path), row.line, "speed", reason)
        depths.append(depth)
        speeds.append(speed)
    depth_array, speed_array = np.array(depths), np.array(speeds)
    depth_array.setflags(write=False)
    speed_array.setflags(write=False)
    return SoundVelocityTable(depth_array, speed_array)


def _ini_entries(path: Path) -> dict[tuple[str, str], tuple[int, str]]:
    """(section, key) -> (line, value text) of an ``.ini`` file; ``#``/``;`` lines skipped."""
    name = str(path)
    text = read_bytes(path, max_bytes=MAX_INI_BYTES).decode("utf-8", errors="surrogateescape")
    entries: dict[tuple[str, str], tuple[int, str]] = {}
    section = ""
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1].strip()
            continue
        key, separator, value = line.partition("=")
        if not separator or not section:
            raise InputError(name, number, "", "expected 'key = value' inside a [section]")
        if (section, key.strip()) in entries:
            raise InputError(name, number, key.strip(), "key appears twice in its section")
        entries[(section, key.strip())] = (number, value.strip())
    return entries


class _Ini:
    """Typed access to the entries of one ``.ini`` file, errors naming file, line and key."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.entries = _ini_entries(path)

    def text(self, section: str, key: str) -> tuple[int, str]:
        found = self.entries.get((section, key))
        if found is None:
            raise InputError(str(self.path), 0, key, f"missing key in section [{section}]")
        return found

    def numbers(self, section: str, key: str, count: int) -> tuple[float, ...]:
        """The first ``count`` numbers of a value (more may follow: the sigmas)."""
        line, value = self.text(section, key)
        fields = value.split()
        if len(fields) < count:
            raise InputError(str(self.path), line, key, f"need {count} numbers, got {value!r}")
        try:
            numbers = tuple(float(field) for field in fields[:count])
        except ValueError as err:
            raise InputError(str(self.path), line, key, f"not numbers: {value!r}") from err
        if not all(map(math.isfinite, numbers)):
            raise InputError(str(self.path), line, key, f"not finite numbers: {value!r}")
        return numbers


def read_gnssa_site(path: str | Path) -> GnssaSite:
    """Read a GARPOS ``*-initcfg.ini`` file: site origin, transponder positions, ATD offset.

    Raises:
        InputError: Unreadable file, a line that is not ``key = value``, a missing key (line
            0), a value that is not the numbers it should be, no stations, a latitude beyond
            ±90° or a longitude beyond ±180°.
    """
    path = Path(path)
    ini = _Ini(path)
    site = "Site-parameter"
    (latitude,) = ini.numbers(site, "Latitude0", 1)
    (longitude,) = ini.numbers(site, "Longitude0", 1)
    (height,) = ini.numbers(site, "Height0", 1)
    for key, value, limit in (("Latitude0", latitude, 90.0), ("Longitude0", longitude, 180.0)):
        if abs(value) > limit:
            line, _ = ini.text(site, key)
            raise InputError(str(path), line, key, f"{value} degrees outside ±{limit}")
    stations_line, stations_text = ini.text(site, "Stations")
    stations = stations_text.split()
    if not stations:
        raise InputError(str(path), stations_line, "Stations", "no transponders listed")
    model = "Model-parameter"
    transponders: dict[str, tuple[float, float, float]] = {}
    for station in stations:
        east, north, up = ini.numbers(model, f"{station}_dPos", 3)
        transponders[station] = (east, north, up)
    forward, rightward, downward = ini.numbers(model, "ATDoffset", 3)
    return GnssaSite(
        name=ini.text("Obs-parameter", "Site_name")[1],
        campaign=ini.text("Obs-parameter", "Campaign")[1],
        date=ini.text("Obs-parameter", "Date(UTC)")[1],
        latitude_deg=latitude,
        longitude_deg=longitude,
        height_m=height,
        transponders=MappingProxyType(transponders),
        antenna_to_transducer_frd_m=(forward, rightward, downward),
    )


def transducer_offset_enu(
    offset_frd_m: npt.ArrayLike,
    heading_rad: npt.ArrayLike,
    pitch_rad: npt.ArrayLike,
    roll_rad: npt.ArrayLike,
) -> npt.NDArray[np.float64]:
    """The antenna-to-transducer offset in local east/north/up, m, shape (..., 3).

    The ship-frame offset (forward, rightward, downward) is rotated into north/east/down by
    R = Rz(heading) · Ry(pitch) · Rx(roll) (heading from north, clockwise; pitch bow up;
    roll starboard down), then reordered to east/north/up. Angles broadcast.
    """
    forward, rightward, downward = np.asarray(offset_frd_m, dtype=float).reshape(3)
    yaw, pitch, roll = np.broadcast_arrays(
        np.asarray(heading_rad, dtype=float),
        np.asarray(pitch_rad, dtype=float),
        np.asarray(roll_rad, dtype=float),
    )
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    north = cy * cp * forward + (cy * sp * sr - sy * cr) * rightward
    north = north + (cy * sp * cr + sy * sr) * downward
    east = sy * cp * forward + (sy * sp * sr + cy * cr) * rightward
    east = east + (sy * sp * cr - cy * sr) * downward
    down = -sp * forward + cp * sr * rightward + cp * cr * downward
    return np.stack((east, north, -down), axis=-1)


def transducer_positions_enu(
    shots: Sequence[GnssaShot], offset_frd_m: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Transducer east/north/up at transmit and at receive of each shot, m: two (n, 3) arrays
    (antenna position plus :func:`transducer_offset_enu` of that instant's attitude)."""
    positions = []
    for antenna, attitude in (
        ([s.antenna_transmit_enu_m for s in shots], [s.attitude_transmit_rad for s in shots]),
        ([s.antenna_receive_enu_m for s in shots], [s.attitude_receive_rad for s in shots]),
    ):
        angles = np.asarray(attitude, dtype=float).reshape(-1, 3)
        offset = transducer_offset_enu(offset_frd_m, angles[:, 0], angles[:, 1], angles[:, 2])
        positions.append(np.asarray(antenna, dtype=float).reshape(-1, 3) + offset)
    return positions[0], positions[1]
