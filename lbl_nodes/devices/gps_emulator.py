"""Room: devices (ROS-free). An emulated Garmin GPS 17x HVS: NMEA 0183 bursts once per GPS second
(no ROS here).

For each whole second t the emulator writes, CRLF-terminated with correct checksums, what the
17x sends by default: ``$GPRMC``, ``$GPGGA``, ``$GPGSA`` (``$GPGSV`` is left out: the readers
ignore it anyway) and ``$PGRMT`` once a minute. Positions have the 17x's 4 decimals of a minute
(≈ 0.19 m). The nominal rate is 4800 baud; a pty ignores it. Run it step by step with
:meth:`GpsEmulator.emit` (simulated time) or on the wall clock with :meth:`start` / :meth:`stop`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from lbl_nodes.devices.nmea import LocalTangentPlane, nmea_checksum

__all__ = [
    "GARMIN_17X_BAUDRATE",
    "ByteSink",
    "GpsEmulator",
    "PositionSource",
    "drifting_buoy",
    "nmea_sentence",
]

GARMIN_17X_BAUDRATE = 4800  #: factory default of the GPS 17x HVS

#: GPS time t (s since the Unix epoch, UTC) -> (latitude, longitude) in degrees; a function of t
#: only (the emulator keeps the last second's position for the next second's velocity)
PositionSource = Callable[[float], tuple[float, float]]

_MPS_TO_KNOTS = 3600.0 / 1852.0
_SATELLITES = ("02", "05", "07", "09", "13", "16", "20", "23", "26", "29", "30", "31")


class ByteSink(Protocol):
    """Where the bursts go: a :class:`~lbl_nodes.devices.pty.PtyPair` or a serial port."""

    def write(self, data: bytes) -> object: ...


def nmea_sentence(body: str) -> bytes:
    """``$<body>*<checksum>\\r\\n`` for a sentence body without ``$`` and checksum."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


_PGRMT = nmea_sentence("PGRMT,GPS 17x Software Version 3.00 (emulated),P,P,R,R,P,,25,R")
_GSA_NO_FIX = nmea_sentence("GPGSA,A,1" + "," * 12 + ",,,")


def _coordinate(value_deg: float, degree_digits: int, hemispheres: str) -> str:
    hemisphere = hemispheres[0] if value_deg >= 0 else hemispheres[1]
    ten_thousandths = round(abs(value_deg) * 60.0 * 10_000)  # minutes, 4 decimals, no 60.0000
    degrees, minutes = divmod(ten_thousandths, 60 * 10_000)
    return f"{str(degrees).zfill(degree_digits)}{minutes / 10_000:07.4f},{hemisphere}"


class GpsEmulator:
    """Writes one Garmin-like NMEA burst per GPS second.

    Args:
        sink: Written to with each burst's bytes.
        position_source: Antenna position at GPS time t.
        fix_lost: Returns True for seconds without a fix (RMC ``V``, GGA quality 0, GSA 1,
            empty position fields); None means always a fix.
        num_satellites, hdop: Reported in GGA/GSA while the fix is valid.
        altitude_m: Antenna height above the geoid, m.
    """

    def __init__(
        self,
        sink: ByteSink,
        position_source: PositionSource,
        *,
        fix_lost: Callable[[float], bool] | None = None,
        num_satellites: int = 8,
        hdop: float = 0.9,
        altitude_m: float = 2.0,
    ) -> None:
        if not 0 < num_satellites <= len(_SATELLITES):
            raise ValueError(f"num_satellites must be 1..{len(_SATELLITES)}, got {num_satellites}")
        self.sink = sink
        self.position_source = position_source
        self.fix_lost = fix_lost
        self.num_satellites = num_satellites
        self.hdop = hdop
        self.altitude_m = altitude_m
        used = [*_SATELLITES[:num_satellites], *[""] * (len(_SATELLITES) - num_satellites)]
        vdop = 1.4 * hdop
        pdop = math.hypot(hdop, vdop)
        # The GSA sentence of a fix and GGA's fields after the position do not change from
        # second to second: formatted once.
        self._gsa_fix = nmea_sentence(
            f"GPGSA,A,3,{','.join(used)},{pdop:.1f},{hdop:.1f},{vdop:.1f}"
        )
        self._gga_fix_tail = f"1,{num_satellites:02d},{hdop:.1f},{altitude_m:.1f},M,-18.6,M,,"
        self.bursts_written = 0
        #: (t, latitude, longitude) of the latest burst with a fix
        self._last_position: tuple[float, float, float] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def burst(self, t: float) -> bytes:
        """The bytes of the burst for whole GPS second ``t`` (s since the epoch, UTC)."""
        if t != math.floor(t):
            raise ValueError(f"GPS bursts are sent on whole seconds, got t={t}")
        utc = time.gmtime(t)
        hhmmss = time.strftime("%H%M%S", utc)
        ddmmyy = time.strftime("%d%m%y", utc)
        lost = self.fix_lost is not None and self.fix_lost(t)
        if lost:
            rmc = f"GPRMC,{hhmmss},V,,,,,,,{ddmmyy},,,N"
            gga = f"GPGGA,{hhmmss},,,,,0,00,,,M,,M,,"
            gsa = _GSA_NO_FIX
        else:
            lat, lon = self.position_source(t)
            position = f"{_coordinate(lat, 2, 'NS')},{_coordinate(lon, 3, 'EW')}"
            speed_knots, course_deg = self._velocity(t, lat, lon)
            self._last_position = (t, lat, lon)
            rmc = (
                f"GPRMC,{hhmmss},A,{position},{speed_knots:05.1f},{course_deg:05.1f},{ddmmyy},"
                "015.6,E,A"
            )
            gga = f"GPGGA,{hhmmss},{position},{self._gga_fix_tail}"
            gsa = self._gsa_fix
        pgrmt = _PGRMT if int(t) % 60 == 0 else b""
        return nmea_sentence(rmc) + nmea_sentence(gga) + gsa + pgrmt

    def _velocity(self, t: float, lat: float, lon: float) -> tuple[float, float]:
        """Speed over ground (knots) and course (deg true) from the last second's motion (its
        position kept from its burst when there was one)."""
        last = self._last_position
        if last is not None and last[0] == t - 1.0:
            last_lat, last_lon = last[1:]
        else:
            last_lat, last_lon = self.position_source(t - 1.0)
        north, east = LocalTangentPlane(last_lat, last_lon).to_north_east(lat, lon)
        course_deg = math.degrees(math.atan2(east, north)) % 360.0
        return math.hypot(north, east) * _MPS_TO_KNOTS, course_deg

    def emit(self, t: float) -> bytes:
        """Write the burst for whole second ``t`` to the sink; returns it."""
        data = self.burst(t)
        self.sink.write(data)
        self.bursts_written += 1
        return data

    # -- wall-clock mode ----------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            next_second = math.floor(time.time()) + 1
            if self._stop.wait(max(0.0, next_second - time.time())):
                return
            self.emit(next_second)

    def start(self) -> GpsEmulator:
        """Emit at every wall-clock (UTC) second from a daemon thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("GPS emulator already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gps-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the wall-clock thread (no-op if not running)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None


def drifting_buoy(
    origin_lat_deg: float,
    origin_lon_deg: float,
    anchor_radius_m: float,
    period_s: float,
    seed: int,
) -> PositionSource:
    """A buoy swinging on its anchor line around the anchor at (origin_lat, origin_lon).

    The line is held out by the current at 70-100 % of ``anchor_radius_m`` (its watch circle),
    along a bearing that swings ±(0.3-0.8) rad around a mean bearing with period ``period_s``.
    Bearing, swing amplitude and phases are drawn from ``seed``; the result is a pure function
    of t, so the same t always gives the same position.
    """
    if not (anchor_radius_m >= 0 and period_s > 0):
        raise ValueError(
            f"need anchor_radius_m >= 0 and period_s > 0, got {anchor_radius_m}, {period_s}"
        )
    rng = np.random.default_rng(seed)
    mean_bearing, swing_rad, phase, stretch_phase = rng.uniform(
        (0.0, 0.3, 0.0, 0.0), (2 * math.pi, 0.8, 2 * math.pi, 2 * math.pi)
    )
    plane = LocalTangentPlane(origin_lat_deg, origin_lon_deg)
    omega = 2.0 * math.pi / period_s

    def position(t: float) -> tuple[float, float]:
        bearing = mean_bearing + swing_rad * math.sin(omega * t + phase)
        radius = anchor_radius_m * (0.85 + 0.15 * math.sin(2.0 * omega * t + stretch_phase))
        return plane.to_lat_lon(radius * math.cos(bearing), radius * math.sin(bearing))

    return position
