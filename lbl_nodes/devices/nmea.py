"""GPS input: NMEA 0183 sentences from a Garmin GPS 17x (or any receiver) on a serial port.

``parse_nmea_line`` turns one line into a :class:`GpsFix` (from ``$--RMC`` or ``$--GGA``),
an :class:`NmeaIgnored` (any other well-formed sentence: GSA, GSV, PGRMT, ...) or an
:class:`NmeaRejection` (bad checksum, garbage, impossible field). It never raises.
:class:`NmeaReader` frames lines from a port and keeps the counts; a line the parser fails on
(a defect, never expected) is a counted rejection too, so a GPS cannot stop its reader.

The sentence syntax, the checksum and the address are checked here; pynmea2 gives only the
RMC and GGA field layouts and its time-of-day conversion. Its parser is not used: it hands
other sentences to per-maker constructors that index fields unchecked (``$PASHR*..`` raised
``IndexError``) and trusts the ``sentence_type`` they set (``$PTNL,RMC,...`` came back as an
"RMC" without RMC fields). The fields are converted and range-checked here because pynmea2
returns unconvertible fields unchanged instead of failing.

Times are UTC as NMEA reports them (GPS time minus the leap seconds), to the resolution the
receiver sends (whole seconds on the 17x).

Also :class:`LocalTangentPlane`: latitude/longitude to local north/east metres.
"""

from __future__ import annotations

import datetime as dt
import enum
import functools
import logging
import math
import operator
import re
import string
import time
from collections import Counter
from dataclasses import dataclass

import pynmea2

from lbl_nodes.devices.framing import (
    DEFAULT_MAX_LINE_BYTES,
    PortLineReader,
    SerialPortLike,
    count_rejection,
)

__all__ = [
    "WGS84_A_M",
    "WGS84_F",
    "GpsFix",
    "LocalTangentPlane",
    "NmeaFault",
    "NmeaIgnored",
    "NmeaReader",
    "NmeaRejection",
    "nmea_checksum",
    "parse_nmea_line",
]

_log = logging.getLogger(__name__)

WGS84_A_M = 6378137.0  #: WGS-84 semi-major axis, m
WGS84_F = 1.0 / 298.257223563  #: WGS-84 flattening
_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One position/time report.

    Attributes:
        gps_time: Time of the fix, timezone-aware UTC.
        latitude_deg, longitude_deg: WGS-84 position, degrees (north, east positive); None
            when the receiver sent no position (no fix).
        fix_valid: RMC status ``A`` / GGA quality > 0.
        num_satellites: Satellites used (GGA only), else None.
        hdop: Horizontal dilution of precision (GGA only), else None.
        sentence_type: ``"RMC"`` or ``"GGA"``.
    """

    gps_time: dt.datetime
    latitude_deg: float | None
    longitude_deg: float | None
    fix_valid: bool
    num_satellites: int | None
    hdop: float | None
    sentence_type: str

    @property
    def gps_time_s(self) -> float:
        """``gps_time`` as seconds since the Unix epoch (UTC), s."""
        return self.gps_time.timestamp()


class NmeaFault(enum.Enum):
    """Why a line is not usable. Values are stable strings for logs."""

    NOT_ASCII = "not_ascii"
    CHECKSUM = "checksum"
    GARBAGE = "garbage"  # not a sentence at all
    BAD_FIELD = "bad_field"  # a sentence we use, with a missing or impossible field
    NO_DATE = "no_date"  # GGA before any RMC supplied the date
    OVERLONG = "overlong_line"
    PARSER_FAILURE = "parser_failure"  # the parser raised (a defect): counted, logged, skipped


@dataclass(frozen=True, slots=True)
class NmeaRejection:
    """A line that is an error: reason, bytes, short detail."""

    reason: NmeaFault
    raw: bytes
    detail: str = ""


@dataclass(frozen=True, slots=True)
class NmeaIgnored:
    """A well-formed sentence we do not use (not an error), e.g. ``GPGSA``, ``PGRMT``."""

    sentence: str
    raw: bytes


#: Hemisphere letter -> whether its coordinates are negative.
_NEGATIVE_HEMISPHERE = {"N": False, "E": False, "S": True, "W": True}


def _degrees(value: str, hemisphere: str, degree_digits: int, limit: float) -> float | None:
    """``(d)ddmm.mmmm`` + hemisphere letter -> signed degrees; None if malformed."""
    negative = _NEGATIVE_HEMISPHERE.get(hemisphere)
    if negative is None or len(value) < degree_digits + 2 or not value[:degree_digits].isdigit():
        return None
    try:
        minutes = float(value[degree_digits:])
    except ValueError:
        return None
    degrees = int(value[:degree_digits]) + minutes / 60.0
    if not (math.isfinite(minutes) and 0.0 <= minutes < 60.0 and degrees <= limit):
        return None
    return -degrees if negative else degrees


#: ``$``, the body (address, then comma-separated fields) and ``*`` with the checksum.
_SENTENCE = re.compile(r"\$(?P<body>(?P<address>[A-Z0-9]{1,16})(?:,[^$*]*)?)(?:\*(?P<sum>.*))?")
#: A checksum as it must be written (two hexadecimal digits, either case) -> its value.
_CHECKSUM_VALUES = {
    high + low: int(high + low, 16) for high in string.hexdigits for low in string.hexdigits
}
#: The sentences used: a two-letter talker (GP, GN, ...) and RMC or GGA.
#: Largest GGA fix quality (NMEA 0183: 0 invalid ... 8 simulation), satellites in use (a
#: two-digit field) and horizontal dilution of precision (99.99: receivers' "no fix" value).
_MAX_QUALITY = 9
_MAX_SATELLITES = 99
_MAX_HDOP = 99.99
#: Longest number field read, characters (a GGA field is at most a few).
_MAX_NUMBER_CHARS = 12
#: Distinct ignored lines a reader remembers (a receiver repeats a handful; one sending ever
#: new ones, e.g. GSV with changing satellites, fills it and the rest are parsed each time).
_IGNORED_LINES_KEPT = 32
_USED_ADDRESS = re.compile(r"[A-Z]{2}(?P<type>RMC|GGA)")
#: Field layouts (name -> index), pynmea2's.
_LAYOUTS = {"RMC": pynmea2.RMC.name_to_idx, "GGA": pynmea2.GGA.name_to_idx}


def nmea_checksum(body: str) -> int:
    """A sentence's checksum: the XOR of the (ASCII) characters between ``$`` and ``*``."""
    return functools.reduce(operator.xor, body.encode("ascii"), 0)


def _field_picker(sentence_type: str, *names: str) -> operator.itemgetter[str]:
    """Picks the named fields' text, in order, from a sentence's fields padded to its layout."""
    layout = _LAYOUTS[sentence_type]
    return operator.itemgetter(*(layout[name] for name in names))


#: The fields read, by sentence.
_TIME_AND_POSITION = {
    sentence_type: _field_picker(sentence_type, "timestamp", "lat", "lat_dir", "lon", "lon_dir")
    for sentence_type in _LAYOUTS
}
_RMC_STATUS_AND_DATE = _field_picker("RMC", "status", "datestamp")
_GGA_QUALITY = _field_picker("GGA", "gps_qual", "num_sats", "horizontal_dil")


@functools.lru_cache(maxsize=8)
def _time_of_day(hhmmss: str) -> dt.time | None:
    """``hhmmss[.ss]`` -> time of day (pynmea2's conversion), or None if it is not one. Cached
    (a receiver's RMC and GGA of one second carry the same time)."""
    try:
        return pynmea2.nmea_utils.timestamp(hhmmss).replace(tzinfo=None)
    except (ValueError, TypeError, IndexError, ArithmeticError):  # e.g. "1.2e9" as seconds
        return None


@functools.lru_cache(maxsize=8)
def _utc_date(ddmmyy: str) -> dt.date | None:
    """An RMC date ``ddmmyy``, or None if it is not one. Cached (it changes once a day, and
    strptime, which pynmea2's ``datestamp`` runs on every access, costs more than the rest of
    the sentence)."""
    try:
        return dt.datetime.strptime(ddmmyy, "%d%m%y").date()
    except ValueError:
        return None


@functools.lru_cache(maxsize=8)
def _position(
    lat: str, lat_dir: str, lon: str, lon_dir: str, fix_valid: bool
) -> tuple[float | None, float | None] | str:
    """(latitude, longitude) in degrees (None, None without a fix), or what is wrong. Cached
    (a receiver's RMC and GGA of one second carry the same position)."""
    if not lat and not lon and not fix_valid:
        return None, None
    latitude = _degrees(lat, lat_dir, 2, 90.0)
    longitude = _degrees(lon, lon_dir, 3, 180.0)
    if latitude is None or longitude is None:
        return f"position {lat!r} {lat_dir!r} {lon!r} {lon_dir!r}"
    return latitude, longitude


def _optional_number(
    text: str, kind: type[int] | type[float], high: float
) -> int | float | str | None:
    """The number in a field (None when empty), or why it is not one in [0, ``high``]."""
    if text == "":
        return None
    if len(text) > _MAX_NUMBER_CHARS:
        return f"{len(text)} characters"
    try:
        value = kind(text)
    except ValueError:
        return f"{text[:12]!r} is not {kind.__name__}"
    return value if math.isfinite(value) and 0 <= value <= high else f"{text!r} out of range"


@functools.lru_cache(maxsize=8)
def _gga_quality(
    gps_qual: str, num_sats: str, horizontal_dil: str
) -> tuple[bool, int | None, float | None] | str:
    """A GGA's (fix valid, satellites, HDOP) from its quality fields, or what is wrong. Cached
    (a receiver sends the same ones second after second)."""
    quality = _optional_number(gps_qual, int, _MAX_QUALITY)
    if not isinstance(quality, int):
        return f"quality {gps_qual!r}"
    satellites = _optional_number(num_sats, int, _MAX_SATELLITES)
    dilution = _optional_number(horizontal_dil, float, _MAX_HDOP)
    if isinstance(satellites, str) or isinstance(dilution, str):
        return f"satellites {num_sats!r} / hdop {horizontal_dil!r}"
    num_satellites = None if satellites is None else int(satellites)
    hdop = None if dilution is None else float(dilution)
    return quality > 0, num_satellites, hdop


def parse_nmea_line(
    line: bytes, *, date: dt.date | None = None
) -> GpsFix | NmeaIgnored | NmeaRejection:
    """Parse one NMEA line (terminator optional); never raises.

    Args:
        line: Raw bytes of one sentence; the checksum is required.
        date: UTC date for GGA, which carries only the time of day (the reader passes the
            date of the latest RMC).
    """
    raw = line.strip()
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        return NmeaRejection(NmeaFault.NOT_ASCII, raw, "bytes outside ASCII")
    sentence = _SENTENCE.fullmatch(text)
    if sentence is None:
        return NmeaRejection(NmeaFault.GARBAGE, raw, "not an NMEA sentence")
    body, checksum = sentence["body"], sentence["sum"]
    if checksum is None:
        return NmeaRejection(NmeaFault.CHECKSUM, raw, "checksum missing")
    if _CHECKSUM_VALUES.get(checksum) != nmea_checksum(body):
        return NmeaRejection(NmeaFault.CHECKSUM, raw, f"checksum {checksum[:4]!r} does not match")
    address = sentence["address"]
    sentence_type = _used_sentence_type(address)
    if sentence_type is None:
        return NmeaIgnored(address, raw)
    return _fix_from(sentence_type, body.split(",")[1:], raw, date)


@functools.lru_cache(maxsize=32)
def _used_sentence_type(address: str) -> str | None:
    """``"RMC"`` or ``"GGA"`` for a sentence used (``GPRMC``, ``GNGGA``...), else None. Cached
    (a receiver sends a handful of addresses)."""
    used = _USED_ADDRESS.fullmatch(address)
    return None if used is None else used["type"]


def _fix_from(  # noqa: PLR0911 (one return per rejected field)
    sentence_type: str, data: list[str], raw: bytes, date: dt.date | None
) -> GpsFix | NmeaRejection:
    def bad(detail: str) -> NmeaRejection:
        return NmeaRejection(NmeaFault.BAD_FIELD, raw, f"{sentence_type}: {detail}")

    # A field the sentence is too short for reads as empty.
    fields = data + [""] * (len(_LAYOUTS[sentence_type]) - len(data))
    hhmmss, lat, lat_dir, lon, lon_dir = _TIME_AND_POSITION[sentence_type](fields)
    time_of_day = _time_of_day(hhmmss)
    if time_of_day is None:
        return bad(f"time {hhmmss!r}")
    num_satellites: int | None = None
    hdop: float | None = None
    if sentence_type == "RMC":
        status, ddmmyy = _RMC_STATUS_AND_DATE(fields)
        if status not in ("A", "V"):
            return bad(f"status {status!r}")
        fix_valid = status == "A"
        date = _utc_date(ddmmyy)
        if date is None:
            return bad(f"date {ddmmyy!r}")
    else:
        if date is None:
            return NmeaRejection(NmeaFault.NO_DATE, raw, "GGA before any RMC")
        quality = _gga_quality(*_GGA_QUALITY(fields))
        if isinstance(quality, str):
            return bad(quality)
        fix_valid, num_satellites, hdop = quality
    position = _position(lat, lat_dir, lon, lon_dir, fix_valid)
    if isinstance(position, str):
        return bad(position)
    gps_time = dt.datetime.combine(date, time_of_day, tzinfo=dt.UTC)
    return GpsFix(
        gps_time=gps_time,
        latitude_deg=position[0],
        longitude_deg=position[1],
        fix_valid=fix_valid,
        num_satellites=num_satellites,
        hdop=hdop,
        sentence_type=sentence_type,
    )


class NmeaReader:
    """Read fixes from a port, counting rejected and ignored lines.

    Attributes:
        rejection_counts: Errors by :class:`NmeaFault`.
        ignored_counts: Well-formed sentences not used, by sentence name (``GPGSA``...).
        fixes_read: RMC/GGA fixes returned.
    """

    device_name = "GPS"

    def __init__(self, port: SerialPortLike, *, max_line_bytes: int = DEFAULT_MAX_LINE_BYTES):
        self._reader = PortLineReader(port, self.device_name, max_line_bytes)
        self.port = port
        self.rejection_counts: Counter[NmeaFault] = Counter()
        self.ignored_counts: Counter[str] = Counter()
        self.fixes_read = 0
        self._date: dt.date | None = None
        #: Lines ignored so far -> their sentence name: a receiver repeats them byte for byte
        #: (a 17x's GSA every second), and the parse of a line is a function of its bytes.
        self._ignored_lines: dict[bytes, str] = {}

    def read_fix(self, timeout_s: float) -> GpsFix | None:
        """The next RMC or GGA fix within ``timeout_s``, else None."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            overlong_before = self._reader.overlong_lines
            line = self._reader.read_line(deadline)
            for _ in range(self._reader.overlong_lines - overlong_before):
                self._reject(NmeaRejection(NmeaFault.OVERLONG, b"", "line too long"))
            if line is None:
                return None
            if (ignored := self._ignored_lines.get(line)) is not None:
                self.ignored_counts[ignored] += 1
                continue
            try:
                result = parse_nmea_line(line, date=self._date)
            except Exception as err:  # a parser defect: one lost line, never a stopped reader
                failure = NmeaRejection(NmeaFault.PARSER_FAILURE, line, repr(err)[:80])
                self._reject(failure, err)
                continue
            if isinstance(result, NmeaRejection):
                self._reject(result)
            elif isinstance(result, NmeaIgnored):
                self.ignored_counts[result.sentence] += 1
                if len(self._ignored_lines) < _IGNORED_LINES_KEPT:
                    self._ignored_lines[line] = result.sentence
            else:
                if result.sentence_type == "RMC":
                    self._date = result.gps_time.date()
                self.fixes_read += 1
                return result

    def _reject(self, rejection: NmeaRejection, error: Exception | None = None) -> None:
        """Count a rejection and log it (:func:`~lbl_nodes.devices.framing.count_rejection`)."""
        count_rejection(_log, self.device_name, self.rejection_counts, rejection, error)

    def close(self) -> None:
        """Close the port."""
        self.port.close()


class LocalTangentPlane:
    """Flat-earth north/east coordinates around an origin, with WGS-84 radii of curvature.

    ``north = Δφ·M(φ0)`` and ``east = Δλ·N(φ)·cos φ``, with M the meridional radius at the
    origin latitude φ0 and N the prime-vertical radius at the point's own latitude φ (so the
    meridians converge as they should); the inverse is exact. The error grows with the square
    of the distance. Measured at 48.1° N against the true tangent plane (geodetic → ECEF → ENU)
    and the true straight-line distance (tests/lbl_nodes/devices/test_nmea.py): within 1 km of
    the origin, positions within 0.09 m and distances between two points within 0.07 m;
    within 3 km, 0.8 m and 0.6 m. Fine for GPS-grade buoy positions a few km apart.
    """

    def __init__(self, origin_lat_deg: float, origin_lon_deg: float) -> None:
        if not (math.isfinite(origin_lat_deg) and abs(origin_lat_deg) < 89.0):
            raise ValueError(f"origin latitude must be within ±89°, got {origin_lat_deg}")
        if not (math.isfinite(origin_lon_deg) and abs(origin_lon_deg) <= 180.0):
            raise ValueError(f"origin longitude must be within ±180°, got {origin_lon_deg}")
        self.origin_lat_deg = origin_lat_deg
        self.origin_lon_deg = origin_lon_deg
        sin_lat = math.sin(math.radians(origin_lat_deg))
        self.meridian_radius_m = WGS84_A_M * (1.0 - _E2) / (1.0 - _E2 * sin_lat * sin_lat) ** 1.5

    @staticmethod
    def _east_m_per_rad(lat_deg: float) -> float:
        sin_lat = math.sin(math.radians(lat_deg))
        prime_vertical_radius_m = WGS84_A_M / math.sqrt(1.0 - _E2 * sin_lat * sin_lat)
        return prime_vertical_radius_m * math.cos(math.radians(lat_deg))

    def to_north_east(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) in m of a WGS-84 latitude/longitude in degrees."""
        d_lon = (lon_deg - self.origin_lon_deg + 180.0) % 360.0 - 180.0  # across the antimeridian
        north = math.radians(lat_deg - self.origin_lat_deg) * self.meridian_radius_m
        east = math.radians(d_lon) * self._east_m_per_rad(lat_deg)
        return north, east

    def to_lat_lon(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(latitude, longitude) in degrees of a local (north, east) in m."""
        lat = self.origin_lat_deg + math.degrees(north_m / self.meridian_radius_m)
        lon = self.origin_lon_deg + math.degrees(east_m / self._east_m_per_rad(lat))
        return lat, (lon + 180.0) % 360.0 - 180.0
