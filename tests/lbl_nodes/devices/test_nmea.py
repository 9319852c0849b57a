"""NMEA parser, the local tangent plane, and the reader against the GPS emulator over a pty."""

import datetime as dt
import math

import numpy as np
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from lbl_nodes.devices import nmea
from lbl_nodes.devices.framing import DeviceError
from lbl_nodes.devices.gps_emulator import GpsEmulator, drifting_buoy, nmea_sentence
from lbl_nodes.devices.nmea import (
    WGS84_A_M,
    WGS84_F,
    GpsFix,
    LocalTangentPlane,
    NmeaFault,
    NmeaIgnored,
    NmeaReader,
    NmeaRejection,
    parse_nmea_line,
)
from lbl_nodes.devices.pty import open_pty

T0 = 1279209600.0  # 2010-07-15 16:00:00 UTC, the report's field day
ORIGIN = (48.1, -122.4)  # Port Susan, WA
WAIT_S = 2.0

RMC = b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A"


def test_rmc_example():
    fix = parse_nmea_line(RMC)
    assert isinstance(fix, GpsFix)
    assert fix.gps_time == dt.datetime(1994, 3, 23, 12, 35, 19, tzinfo=dt.UTC)
    assert fix.gps_time_s == pytest.approx(
        dt.datetime(1994, 3, 23, 12, 35, 19, tzinfo=dt.UTC).timestamp()
    )
    assert fix.latitude_deg == pytest.approx(48 + 7.038 / 60)
    assert fix.longitude_deg == pytest.approx(11 + 31.0 / 60)
    assert fix.fix_valid
    assert fix.sentence_type == "RMC"


def test_gga_needs_a_date_and_gives_satellites_and_hdop():
    line = nmea_sentence("GPGGA,235959,4805.9899,N,12224.0123,W,1,08,0.9,2.0,M,-18.6,M,,")
    assert parse_nmea_line(line).reason is NmeaFault.NO_DATE
    fix = parse_nmea_line(line, date=dt.date(2010, 7, 15))
    assert fix.gps_time == dt.datetime(2010, 7, 15, 23, 59, 59, tzinfo=dt.UTC)
    assert (fix.num_satellites, fix.hdop, fix.fix_valid) == (8, 0.9, True)
    assert fix.latitude_deg == pytest.approx(48 + 5.9899 / 60)
    assert fix.longitude_deg == pytest.approx(-(122 + 24.0123 / 60))


@pytest.mark.parametrize(
    ("quality", "satellites", "hdop"),
    [("1", "9" * 30, "0.9"), ("1", "100", "0.9"), ("1", "08", "1e308"), ("12", "08", "0.9")],
    ids=["satellites-huge", "satellites-100", "hdop-1e308", "quality-12"],
)
def test_gga_numbers_out_of_their_range_are_a_bad_field(
    quality: str, satellites: str, hdop: str
) -> None:
    """Were accepted: a running node's self-check reported a fix of 10^30 satellites."""
    body = f"GPGGA,235959,4805.9899,N,12224.0123,W,{quality},{satellites},{hdop},2.0,M,-18.6,M,,"
    rejection = parse_nmea_line(nmea_sentence(body), date=dt.date(2010, 7, 15))
    assert isinstance(rejection, NmeaRejection) and rejection.reason is NmeaFault.BAD_FIELD
    assert len(str(rejection.detail)) < 80


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (RMC[:-2] + b"6B", NmeaFault.CHECKSUM),
        (RMC[:-3], NmeaFault.CHECKSUM),  # checksum missing
        (b"hello world", NmeaFault.GARBAGE),
        (b"\xff\xfe$GP", NmeaFault.NOT_ASCII),
        (nmea_sentence("GPRMC,12x519,A,4807.038,N,01131.000,E,0,0,230394,,"), NmeaFault.BAD_FIELD),
        (nmea_sentence("GPRMC,123519,A,4867.038,N,01131.000,E,0,0,230394,,"), NmeaFault.BAD_FIELD),
        (nmea_sentence("GPRMC,123519,A,,,,,,,230394,,"), NmeaFault.BAD_FIELD),  # valid, no position
    ],
    ids=["checksum", "no-checksum", "garbage", "binary", "time", "minutes>60", "no-position"],
)
def test_rejections_have_their_reason(line, expected):
    result = parse_nmea_line(line)
    assert isinstance(result, NmeaRejection)
    assert result.reason is expected


@pytest.mark.parametrize(
    "body",
    [
        "GPGSA,A,3,02,05,07,,,,,,,,,,1.5,0.9,1.3",
        "PGRMT,GPS 17x,P,P,R,R,P,,25,R",
        "GPGSV,3,1,12,02,45,120,40",
    ],
    ids=["gsa", "pgrmt", "gsv"],
)
def test_other_sentences_are_ignored_not_errors(body):
    result = parse_nmea_line(nmea_sentence(body))
    assert isinstance(result, NmeaIgnored)
    assert result.sentence == body.split(",")[0]


def test_fix_loss_sentences_parse_as_invalid_without_position():
    emulator = GpsEmulator(
        open_pty(), drifting_buoy(*ORIGIN, 30.0, 600.0, seed=1), fix_lost=lambda t: True
    )
    rmc, gga, _ = emulator.burst(T0 + 1).split(b"\r\n")[:3]
    for line in (rmc, gga):
        fix = parse_nmea_line(line, date=dt.date(2010, 7, 15))
        assert isinstance(fix, GpsFix)
        assert not fix.fix_valid
        assert fix.latitude_deg is None
    emulator.sink.close()


@pytest.mark.slow
@given(line=st.binary(max_size=100))
def test_random_bytes_never_raise(line):
    assert isinstance(parse_nmea_line(line), GpsFix | NmeaIgnored | NmeaRejection)


@pytest.mark.slow
@given(body=st.text(alphabet="GPRMCGA0123456789.,NSEWAV-", max_size=80))
def test_checksummed_near_sentences_never_raise(body):
    assert isinstance(parse_nmea_line(nmea_sentence(body)), GpsFix | NmeaIgnored | NmeaRejection)


@given(
    lat=st.floats(min_value=-80, max_value=80),
    lon=st.floats(min_value=-179.99, max_value=179.99),
)
def test_emulated_position_round_trips_to_a_fifth_of_a_metre(lat, lon):
    emulator = GpsEmulator(_NullSink(), lambda t: (lat, lon))
    fix = parse_nmea_line(emulator.burst(T0).split(b"\r\n")[0])
    assert isinstance(fix, GpsFix)
    north, east = LocalTangentPlane(lat, lon).to_north_east(fix.latitude_deg, fix.longitude_deg)
    assert math.hypot(north, east) < 0.2  # 1e-4 arc minute is 0.185 m


class _NullSink:
    def write(self, data: bytes) -> None:
        pass


def test_reader_against_emulator_over_a_pty():
    buoy = drifting_buoy(*ORIGIN, anchor_radius_m=30.0, period_s=600.0, seed=7)
    with open_pty() as pty:
        emulator = GpsEmulator(pty, buoy)
        port = serial.serial_for_url(pty.slave_path, baudrate=4800, timeout=0)
        reader = NmeaReader(port)
        seconds = [T0 - 1, T0, T0 + 1]  # T0 is a whole minute: PGRMT too
        emulator.emit(seconds[0])
        emulator.emit(seconds[1])
        pty.write(RMC[:-2] + b"00\r\n")  # a corrupted sentence
        emulator.emit(seconds[2])
        fixes = []
        while len(fixes) < 6 and (fix := reader.read_fix(WAIT_S)) is not None:
            fixes.append(fix)
        reader.close()
    assert [f.sentence_type for f in fixes] == ["RMC", "GGA"] * 3
    assert [f.gps_time_s for f in fixes] == [t for t in seconds for _ in range(2)]
    plane = LocalTangentPlane(*ORIGIN)
    for fix in fixes:
        true_n, true_e = plane.to_north_east(*buoy(fix.gps_time_s))
        n, e = plane.to_north_east(fix.latitude_deg, fix.longitude_deg)
        assert math.hypot(n - true_n, e - true_e) < 0.2
    assert reader.ignored_counts == {"GPGSA": 2, "PGRMT": 1}  # the last GSA is left unread
    assert reader.rejection_counts == {NmeaFault.CHECKSUM: 1}


def test_wall_clock_mode_emits_whole_second_bursts():
    with open_pty() as pty:
        emulator = GpsEmulator(pty, lambda t: ORIGIN).start()
        port = serial.serial_for_url(pty.slave_path, timeout=0)
        reader = NmeaReader(port)
        fix = reader.read_fix(timeout_s=3.0)
        emulator.stop()
        reader.close()
    assert fix is not None and fix.fix_valid
    assert fix.gps_time_s == math.floor(fix.gps_time_s)


def test_drifting_buoy_stays_in_its_watch_circle_and_is_reproducible():
    plane = LocalTangentPlane(*ORIGIN)
    buoy = drifting_buoy(*ORIGIN, anchor_radius_m=40.0, period_s=300.0, seed=3)
    times = T0 + np.arange(0.0, 1200.0, 7.0)
    distances = [math.hypot(*plane.to_north_east(*buoy(t))) for t in times]
    assert min(distances) > 0.69 * 40.0
    assert max(distances) <= 40.0 + 1e-6
    assert max(distances) - min(distances) > 5.0  # it does move
    again = drifting_buoy(*ORIGIN, anchor_radius_m=40.0, period_s=300.0, seed=3)
    assert again(T0 + 123.0) == buoy(T0 + 123.0)
    assert drifting_buoy(*ORIGIN, 40.0, 300.0, seed=4)(T0) != buoy(T0)


# -- local tangent plane against the exact geodetic -> ECEF -> ENU ------------------------------
_E2 = WGS84_F * (2.0 - WGS84_F)


def _ecef(lat_deg, lon_deg):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.array(
        [n * np.cos(lat) * np.cos(lon), n * np.cos(lat) * np.sin(lon), n * (1 - _E2) * np.sin(lat)]
    )


def _enu_north_east(lat0, lon0, lat, lon):
    d = _ecef(lat, lon) - _ecef(lat0, lon0)
    la, lo = np.radians(lat0), np.radians(lon0)
    east = -np.sin(lo) * d[0] + np.cos(lo) * d[1]
    north = -np.sin(la) * np.cos(lo) * d[0] - np.sin(la) * np.sin(lo) * d[1] + np.cos(la) * d[2]
    return north, east


@pytest.mark.slow
@pytest.mark.parametrize(
    ("radius_m", "position_bound_m", "distance_bound_m"), [(1000.0, 0.09, 0.07), (3000.0, 0.8, 0.6)]
)
def test_tangent_plane_error_bounds_stated_in_the_docstring(
    radius_m, position_bound_m, distance_bound_m
):
    plane = LocalTangentPlane(*ORIGIN)
    rng = np.random.default_rng(11)
    worst_position = worst_distance = 0.0
    for _ in range(2000):
        r = radius_m * np.sqrt(rng.uniform(0, 1, 2))
        a = rng.uniform(0, 2 * np.pi, 2)
        points = np.c_[r * np.cos(a), r * np.sin(a)]
        lat_lon = [plane.to_lat_lon(*p) for p in points]
        north, east = _enu_north_east(*ORIGIN, *lat_lon[0])
        worst_position = max(worst_position, math.hypot(north - points[0, 0], east - points[0, 1]))
        chord = np.linalg.norm(_ecef(*lat_lon[0]) - _ecef(*lat_lon[1]))
        worst_distance = max(worst_distance, abs(math.dist(*points) - chord))
    assert worst_position < position_bound_m
    assert worst_distance < distance_bound_m


@given(north=st.floats(-5000, 5000), east=st.floats(-5000, 5000))
def test_tangent_plane_inverse_is_exact(north, east):
    plane = LocalTangentPlane(*ORIGIN)
    n, e = plane.to_north_east(*plane.to_lat_lon(north, east))
    assert n == pytest.approx(north, abs=1e-6)
    assert e == pytest.approx(east, abs=1e-6)


@pytest.mark.parametrize(
    "body",
    [
        "PASHR", "PASHR,", "PUBX", "PUBX,00", "PSXN", "PTNL", "PTNL,,RMC", "PGRM", "PKWD",
        "PMGN", "PRDI", "PSRF", "PNOR", "PTNL,RMC,123519,A,4807.038,N,01131.000,E,0,0,230394,,",
        "PASH,RMC,123519,A", "GPXYZ,1,2", "GP", "GPRMCX,1",
    ],
)  # fmt: skip
def test_proprietary_truncated_and_unknown_sentences_are_ignored_never_raised(body):
    """With valid checksums: pynmea2's maker constructors raised IndexError on these, and
    ``$PTNL,RMC,...`` was taken for an RMC (KeyError on its missing fields)."""
    result = parse_nmea_line(nmea_sentence(body))
    assert isinstance(result, NmeaIgnored)
    assert result.sentence == body.split(",")[0]


@pytest.mark.parametrize("body", [RMC[1:-3].decode(), "GPGGA,123520,4807.038,N,01131.000,E,1,08"])
def test_truncation_at_every_field_boundary_with_checksum_recomputed(body):
    fields = body.split(",")
    for count in range(1, len(fields) + 1):
        result = parse_nmea_line(nmea_sentence(",".join(fields[:count])), date=dt.date(1994, 3, 23))
        assert isinstance(result, GpsFix | NmeaRejection), count
        if isinstance(result, NmeaRejection):
            assert result.reason is NmeaFault.BAD_FIELD


def test_reader_counts_a_line_its_parser_fails_on_and_reads_on(monkeypatch):
    """A parser defect costs one counted line, never the reader (and the node's I/O loop)."""
    real_parse = nmea.parse_nmea_line

    def parse_with_a_defect(line, *, date=None):
        if b"GPGSA" in line:
            raise IndexError("list index out of range")
        return real_parse(line, date=date)

    monkeypatch.setattr(nmea, "parse_nmea_line", parse_with_a_defect)
    with open_pty() as pty:
        port = serial.serial_for_url(pty.slave_path, timeout=0)
        reader = NmeaReader(port)
        pty.write(nmea_sentence("GPGSA,A,3,02,05,07,,,,,,,,,,1.5,0.9,1.3") + RMC + b"\r\n")
        fix = reader.read_fix(WAIT_S)
        reader.close()
    assert isinstance(fix, GpsFix) and fix.sentence_type == "RMC"
    assert reader.rejection_counts == {NmeaFault.PARSER_FAILURE: 1}


def test_reader_counts_every_repeated_ignored_line_and_parses_it_once(monkeypatch):
    """A receiver repeats its unused sentences byte for byte: each repeat is counted as
    before, without being parsed again; a line that differs is parsed."""
    parsed = []
    real_parse = nmea.parse_nmea_line

    def counting_parse(line, *, date=None):
        parsed.append(line)
        return real_parse(line, date=date)

    monkeypatch.setattr(nmea, "parse_nmea_line", counting_parse)
    gsa = nmea_sentence("GPGSA,A,3,02,05,07,,,,,,,,,,1.5,0.9,1.3")
    other_gsa = nmea_sentence("GPGSA,A,1,,,,,,,,,,,,,,,")
    with open_pty() as pty:
        port = serial.serial_for_url(pty.slave_path, timeout=0)
        reader = NmeaReader(port)
        pty.write(gsa + gsa + other_gsa + gsa + RMC + b"\r\n")
        fix = reader.read_fix(WAIT_S)
        reader.close()
    assert isinstance(fix, GpsFix) and fix.sentence_type == "RMC"
    assert reader.ignored_counts == {"GPGSA": 4}
    assert parsed == [gsa.strip(), other_gsa.strip(), RMC]


def test_a_vanished_port_reaches_the_reader_only_as_device_error():
    with open_pty() as pty:
        port = serial.serial_for_url(pty.slave_path, timeout=0)
        reader = NmeaReader(port)
        pty.write(RMC[:20])  # half a sentence, then the device is gone
        assert reader.read_fix(0.1) is None
        pty.close()
        with pytest.raises(DeviceError):
            reader.read_fix(WAIT_S)
        port.close()
