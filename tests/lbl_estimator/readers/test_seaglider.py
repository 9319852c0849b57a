"""Seaglider file readers against the real sg561 (.eng/.log) and sg236 (.nc) dives."""

import os
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np
import pytest

from lbl_estimator.errors import InputError, LblError, ReadError
from lbl_estimator.readers.seaglider import (
    MAX_LINE_CHARS,
    MAX_TEXT_BYTES,
    load_dive,
    read_eng,
    read_log,
    read_nc,
    true_heading_deg,
)

ROWS = {2: 54, 3: 54, 4: 151, 5: 155}


def _log_line(path: Path, name: str) -> list[str]:
    """The fields of the `$name,...` line, read straight from the file text."""
    for line in path.read_text().splitlines():
        if line.startswith(f"${name},"):
            return line.split(",")[1:]
    raise AssertionError(f"no ${name} in {path}")


@pytest.mark.parametrize("dive", sorted(ROWS))
def test_eng_parses_real_dives(seaglider_dir: Path, dive: int) -> None:
    eng = read_eng(seaglider_dir / f"p561000{dive}.eng")
    assert eng.data.shape == (ROWS[dive], 18)
    assert (eng.glider_id, eng.dive_number) == (561, dive)
    assert eng.columns[:4] == ("elaps_t_0000", "elaps_t", "depth", "head")
    assert 0.0 <= eng.depth_m.min() < 1.0
    assert 90.0 < eng.depth_m.max() < 1000.0
    assert np.all(np.diff(eng.time_s) > 0.0)
    assert eng.gc_phase is not None and set(np.unique(eng.gc_phase)) <= {1.0, 2.0, 3.0, 4.0, 6.0}
    # elaps_t_0000 is seconds since midnight of the start day: consistent with %start.
    start = eng.start_utc
    midnight_s = start.hour * 3600 + start.minute * 60 + start.second
    np.testing.assert_allclose(eng.column("elaps_t_0000") - eng.time_s, midnight_s, atol=1e-3)


def test_eng_first_row_and_units(seaglider_dir: Path) -> None:
    eng = read_eng(seaglider_dir / "p5610002.eng")
    # First data row: 62255.629 42.629 115.000 203.800 -56.800 -12.300 ...
    assert eng.time_s[0] == pytest.approx(42.629)
    assert eng.depth_m[0] == pytest.approx(1.15)  # 115 cm
    assert eng.heading_magnetic_deg[0] == pytest.approx(203.8)
    assert eng.pitch_deg[0] == pytest.approx(-56.8)
    assert eng.roll_deg[0] == pytest.approx(-12.3)
    assert eng.depth_m.max() == pytest.approx(99.12)  # 9912 cm at apogee
    assert eng.header["basestation_version"] == "2.8"


def test_eng_nan_tokens_are_kept_as_nan(seaglider_dir: Path) -> None:
    eng = read_eng(seaglider_dir / "p5610004.eng")
    assert np.count_nonzero(np.isnan(eng.column("aa4330.O2"))) > 0
    assert np.all(np.isfinite(eng.depth_m)) and np.all(np.isfinite(eng.heading_magnetic_deg))


def test_start_time_is_month_day_and_matches_log(seaglider_dir: Path) -> None:
    eng = read_eng(seaglider_dir / "p5610002.eng")
    log = read_log(seaglider_dir / "p5610002.log")
    assert eng.start_utc == datetime(2016, 5, 4, 17, 16, 53, tzinfo=UTC)
    assert log.header["start"].split() == ["5", "4", "116", "17", "16", "53"]
    # The dive starts between the last fix before it and the first after it.
    assert log.gps["GPS2"].time_utc < eng.start_utc < log.gps["GPS"].time_utc
    assert (eng.start_utc - log.gps["GPS2"].time_utc).total_seconds() == 23.0


@pytest.mark.parametrize("dive", sorted(ROWS))
def test_gps_fixes_match_file_text(seaglider_dir: Path, dive: int) -> None:
    path = seaglider_dir / f"p561000{dive}.log"
    log = read_log(path)
    assert sorted(log.gps) == ["GPS", "GPS1", "GPS2"]
    for name, fix in log.gps.items():
        date, clock, lat, lon, first, hdop, final, magvar = _log_line(path, name)[:8]
        assert fix.time_utc == datetime.strptime(date + clock, "%d%m%y%H%M%S").replace(tzinfo=UTC)
        assert fix.lat_deg == pytest.approx(int(lat[:2]) + float(lat[2:]) / 60.0)
        assert fix.lon_deg == pytest.approx(int(lon[:-6]) + float(lon[-6:]) / 60.0)
        assert 70.0 < fix.lat_deg < 70.5 and 8.0 < fix.lon_deg < 9.0  # off Lofoten
        assert (fix.first_fix_s, fix.hdop, fix.final_fix_s, fix.magvar_deg) == (
            float(first),
            float(hdop),
            float(final),
            float(magvar),
        )


def test_log_parameters(seaglider_dir: Path) -> None:
    log = read_log(seaglider_dir / "p5610003.log")
    assert (log.glider_id, log.dive_number) == (561, 3)
    xpdr = log.transponder
    assert xpdr.valid_window_s == pytest.approx(2 * 0.5e-3)
    assert xpdr.inhibit_s == pytest.approx(9.0)
    assert xpdr.interrogate_khz is None and xpdr.reply_khz is None
    assert xpdr.pings == (1.0,)
    model = log.flight_model
    assert (model.hd_a, model.hd_b, model.hd_c) == (0.0038360001, 0.010078, 9.8500004e-06)
    assert model.mass_kg == pytest.approx(53.425)
    assert model.rho_kg_m3 == pytest.approx(1028.0)
    assert log.params["TGT_NAME"] == "HEADING"
    assert log.params["SPEED_LIMITS"] == (0.173, 0.260)
    states = log.all_values("STATE")
    assert states[0] == (13, "end surface", "CONTROL_FINISHED_OK")
    assert len(states) >= 8


def test_dive_true_heading_is_magnetic_plus_variation(seaglider_dir: Path) -> None:
    dive = load_dive(seaglider_dir / "p5610002.eng")
    assert dive.magnetic_variation_deg == pytest.approx(1.1)
    assert dive.heading_true_deg[0] == pytest.approx(203.8 + 1.1)
    assert dive.rows_dropped == 0 and dive.time_s.size == 54
    assert dive.gps_start is not None and dive.gps_start.name == "GPS2"
    assert dive.gps_end is not None and dive.gps_end.name == "GPS"
    assert dive.depth_avg_current_ne_mps is None and dive.ctd is None
    np.testing.assert_allclose(true_heading_deg(np.array([359.5, 0.5]), 1.1), [0.6, 1.6])


def test_load_dive_rejects_log_of_another_dive(seaglider_dir: Path) -> None:
    with pytest.raises(InputError, match="dive 3"):
        load_dive(seaglider_dir / "p5610002.eng", seaglider_dir / "p5610003.log")


def test_nc_agrees_with_its_eng_variables(seaglider_dir: Path, tmp_path: Path) -> None:
    path = seaglider_dir / "p2360003.nc"
    dive = read_nc(path)
    with h5py.File(path, "r") as nc:
        np.testing.assert_array_equal(dive.time_s, nc["eng_elaps_t"][()])
        np.testing.assert_allclose(dive.depth_m, nc["eng_depth"][()] / 100.0)
        np.testing.assert_array_equal(dive.pitch_deg, nc["eng_pitchAng"][()])
        np.testing.assert_array_equal(dive.roll_deg, nc["eng_rollAng"][()])
        variation = float(nc["magnetic_variation"][()])
        expected = np.mod(nc["eng_head"][()] + variation, 360.0)
        np.testing.assert_allclose(dive.heading_true_deg, expected)
        start_epoch = nc["time"][0] - nc["eng_elaps_t"][0]
        gps_lat, gps_lon = nc["log_gps_lat"][()], nc["log_gps_lon"][()]
        gps_time = nc["log_gps_time"][()]
        gps_strings = [nc[f"log_{name}"][()].tobytes().decode() for name in ("GPS1", "GPS2", "GPS")]
        assert dive.depth_avg_current_ne_mps == (
            float(nc["depth_avg_curr_north"][()]),
            float(nc["depth_avg_curr_east"][()]),
        )
    assert (dive.glider_id, dive.dive_number) == (236, 3)
    assert variation == 15.5 and dive.magnetic_variation_deg == 15.5
    assert dive.start_utc.timestamp() == pytest.approx(start_epoch)
    assert 150.0 < dive.depth_m.max() < 200.0
    # A heading that wraps: magnetic 358.5 + 15.5 → 14.0.
    assert np.any(dive.heading_magnetic_deg + variation >= 360.0)
    assert np.all((dive.heading_true_deg >= 0.0) & (dive.heading_true_deg < 360.0))
    # Our decoding of the logged $GPS strings (western longitudes negative in DDDMM) agrees
    # with the basestation's log_gps_* values, which read_nc uses.
    log = tmp_path / "gps.log"
    log.write_text("\n".join(gps_strings) + "\n")
    logged = read_log(log).gps
    fixes = [logged["GPS2"], logged["GPS"]]
    for fix, from_nc in zip(fixes, [dive.gps_start, dive.gps_end], strict=True):
        assert from_nc is not None
        assert (fix.name, fix.time_utc, fix.hdop, fix.magvar_deg) == (
            from_nc.name,
            from_nc.time_utc,
            from_nc.hdop,
            from_nc.magvar_deg,
        )
        assert (fix.lat_deg, fix.lon_deg) == pytest.approx(
            (from_nc.lat_deg, from_nc.lon_deg), abs=1e-9
        )
    assert all(fix is not None for fix in fixes)
    for fix, lat, lon, epoch in zip(fixes, gps_lat[1:], gps_lon[1:], gps_time[1:], strict=True):
        assert fix is not None
        assert fix.lat_deg == pytest.approx(lat, abs=1e-6)
        assert fix.lon_deg == pytest.approx(lon, abs=1e-6)
        assert lon < 0.0
        assert fix.time_utc.timestamp() == pytest.approx(epoch, abs=1.0)
    assert dive.ctd is not None and dive.ctd.rows_dropped == 2
    assert np.all(np.isfinite(dive.ctd.sound_speed_mps))
    assert 1470.0 < dive.ctd.sound_speed_mps.min() < dive.ctd.sound_speed_mps.max() < 1510.0


def _corrupt(source: Path, target: Path, old: str, new: str) -> Path:
    text = source.read_text()
    assert old in text
    target.write_text(text.replace(old, new, 1))
    return target


def test_eng_bad_number_names_line_and_column(seaglider_dir: Path, tmp_path: Path) -> None:
    bad = _corrupt(seaglider_dir / "p5610002.eng", tmp_path / "bad.eng", "203.800", "2o3.800")
    with pytest.raises(InputError) as info:
        read_eng(bad)
    assert (info.value.line, info.value.column) == (10, "head")
    assert str(bad) in str(info.value)


def test_eng_short_row_is_rejected(seaglider_dir: Path, tmp_path: Path) -> None:
    bad = _corrupt(seaglider_dir / "p5610002.eng", tmp_path / "bad.eng", " 32.476 \n", "\n")
    with pytest.raises(InputError, match="17 values for 18 columns") as info:
        read_eng(bad)
    assert info.value.line == 10


def test_log_bad_gps_field_names_it(seaglider_dir: Path, tmp_path: Path) -> None:
    bad = _corrupt(seaglider_dir / "p5610002.log", tmp_path / "bad.log", "7018.438", "70x8.438")
    with pytest.raises(InputError) as info:
        read_log(bad)
    assert info.value.column == "GPS2.lat"
    assert bad.read_text().splitlines()[info.value.line - 1].startswith("$GPS2,")


def test_log_line_without_dollar_is_rejected(seaglider_dir: Path, tmp_path: Path) -> None:
    bad = _corrupt(seaglider_dir / "p5610002.log", tmp_path / "bad.log", "$RHO,", "RHO,")
    with pytest.raises(InputError, match="NAME,value"):
        read_log(bad)


def test_flight_model_constants_from_log_and_nc(seaglider_dir: Path) -> None:
    dive = load_dive(seaglider_dir / "p5610003.eng")
    assert dive.flight_model == read_log(seaglider_dir / "p5610003.log").flight_model
    nc = read_nc(seaglider_dir / "p2360003.nc").flight_model
    assert nc is not None
    assert (nc.hd_a, nc.hd_b, nc.hd_c, nc.hd_s, nc.length_m) == (
        0.003,
        0.0099999998,
        1.6e-05,
        -0.25,
        1.8,
    )
    assert (nc.mass_kg, nc.rho_kg_m3) == pytest.approx((72.293, 1027.5))


def test_magnetic_variation_says_where_it_came_from(seaglider_dir: Path, tmp_path: Path) -> None:
    dive = load_dive(seaglider_dir / "p5610002.eng", magnetic_variation_deg=20.0)
    assert dive.magnetic_variation_deg == 1.1  # the file's value wins
    assert dive.magnetic_variation_source.endswith("p5610002.log $GPS2")
    assert read_nc(seaglider_dir / "p2360003.nc").magnetic_variation_source.endswith(
        "p2360003.nc magnetic_variation"
    )
    # A .log without GPS fixes: the configured variation, or an error naming what is missing.
    text = (seaglider_dir / "p5610002.log").read_text()
    no_gps = "\n".join(line for line in text.splitlines() if not line.startswith("$GPS"))
    (tmp_path / "p5610002.log").write_text(no_gps)
    (tmp_path / "p5610002.eng").write_bytes((seaglider_dir / "p5610002.eng").read_bytes())
    with pytest.raises(InputError, match=r"magnetic variation.*not in the files"):
        load_dive(tmp_path / "p5610002.eng")
    configured = load_dive(tmp_path / "p5610002.eng", magnetic_variation_deg=-3.5)
    assert configured.magnetic_variation_source == "configured"
    assert configured.heading_true_deg[0] == pytest.approx(203.8 - 3.5)
    assert configured.gps_fixes == ()


def test_all_three_fixes_are_kept_in_order(seaglider_dir: Path) -> None:
    for dive in (load_dive(seaglider_dir / "p5610004.eng"), read_nc(seaglider_dir / "p2360003.nc")):
        assert [fix.name for fix in dive.gps_fixes] == ["GPS1", "GPS2", "GPS"]
        times = [fix.time_s for fix in dive.gps_fixes]
        assert times == sorted(times)
        assert times[1] < dive.start_s + dive.time_s[0] < times[2]


# -- hostile input: every failure is the project's own error, one line, naming the place -------


def _one_line(err: LblError) -> str:
    message = str(err)
    assert "\n" not in message and len(message) <= 200, message
    return message


@pytest.mark.parametrize(
    ("old", "new", "column"),
    [
        ("$ID,561", "$ID,inf", "ID"),
        ("$ID,561", "$ID,nan", "ID"),
        ("$ID,561", "$ID,", "ID"),
        ("$ID,561", "$ID,5.5", "ID"),
        ("$HD_A,0.0038360001", "$HD_A,inf", "HD_A"),
        ("$HD_B,0.010078", "$HD_B,-1", "HD_B"),
        ("$MASS,53425", "$MASS,nan", "MASS"),
        ("$RHO,1.028", "$RHO,1e308", "RHO"),
        ("$XPDR_PINGS,0", "$XPDR_PINGS,0,x", "XPDR_PINGS"),
    ],
)
def test_log_numbers_are_checked_where_used(
    seaglider_dir: Path, tmp_path: Path, old: str, new: str, column: str
) -> None:
    log = read_log(_corrupt(seaglider_dir / "p5610002.log", tmp_path / "bad.log", old, new))
    with pytest.raises(InputError) as info:
        _ = (log.glider_id, log.flight_model, log.transponder)
    assert info.value.column == column
    assert log.path and info.value.line == log.line_of(column)
    _one_line(info.value)


@pytest.mark.parametrize(
    ("old", "new", "column"),
    [
        ("7018.438", "inf", "GPS2.lat"),
        ("7018.438", "nan", "GPS2.lat"),
        ("833.398", "-1e308", "GPS2.lon"),
        (",1.3,23,1.1", ",nan,23,1.1", "GPS2.hdop"),
        (",1.3,23,1.1", ",1.3,23,inf", "GPS2.magvar"),
        (",1.3,23,1.1", ",1.3,23,", "GPS2.magvar"),
        ("$GPS2,040516,", "$GPS2,04051,", "GPS2.date"),
        ("$GPS2,040516,", "$GPS2,320516,", "GPS2.date"),
    ],
)
def test_log_gps_fields_are_range_checked(
    seaglider_dir: Path, tmp_path: Path, old: str, new: str, column: str
) -> None:
    bad = _corrupt(seaglider_dir / "p5610002.log", tmp_path / "bad.log", old, new)
    with pytest.raises(InputError) as info:
        read_log(bad)
    assert info.value.column == column
    _one_line(info.value)


@pytest.mark.parametrize(
    ("old", "new", "column"),
    [
        ("115.000 203.800", "1e308 203.800", "depth"),
        ("115.000 203.800", "115.000 -1e9", "head"),
        ("%glider: 561", "%glider: inf", "glider"),
        ("%dive: 2", "%dive: " + "9" * 5000, "dive"),
        ("%start: 05 04 116 17 16 53", "%start: 05 04 116 17 16 nan", "start"),
        ("%start: 05 04 116 17 16 53", "%start: 13 04 116 17 16 53", "start"),
        ("elaps_t_0000,elaps_t,", "elaps_t,elaps_t,", "columns"),
    ],
)
def test_eng_values_are_checked(
    seaglider_dir: Path, tmp_path: Path, old: str, new: str, column: str
) -> None:
    bad = _corrupt(seaglider_dir / "p5610002.eng", tmp_path / "bad.eng", old, new)
    with pytest.raises(InputError) as info:
        read_eng(bad)
    assert info.value.column == column
    _one_line(info.value)


def test_files_are_bounded_and_never_block(seaglider_dir: Path, tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.eng"
    os.mkfifo(fifo)  # no writer: opening it for reading would block
    with pytest.raises(ReadError, match="not a regular file"):
        read_eng(fifo)
    huge = tmp_path / "huge.log"
    with open(huge, "wb") as handle:
        handle.truncate(MAX_TEXT_BYTES + 1)  # sparse: no disk used
    with pytest.raises(ReadError, match="bytes, more than"):
        read_log(huge)
    with pytest.raises(ReadError, match="No such file"):
        read_nc(tmp_path / "missing.nc")
    text = (seaglider_dir / "p5610002.log").read_text()
    long_line = tmp_path / "long.log"
    long_line.write_text(text.replace("$RHO,1.028", "$RHO," + "1" * MAX_LINE_CHARS))
    with pytest.raises(InputError, match="characters, over") as info:
        read_log(long_line)
    assert long_line.read_text().splitlines()[info.value.line - 1].startswith("$RHO,")


def _damaged_nc(seaglider_dir: Path, tmp_path: Path, damage) -> Path:
    path = tmp_path / "damaged.nc"
    path.write_bytes((seaglider_dir / "p2360003.nc").read_bytes())
    with h5py.File(path, "r+") as nc:
        damage(nc)
    return path


def _replace(name: str, values) -> object:
    def damage(nc: h5py.File) -> None:
        attrs = dict(nc[name].attrs)
        del nc[name]
        nc[name] = values
        for key in ("units",):
            if key in attrs:
                nc[name].attrs[key] = attrs[key]

    return damage


@pytest.mark.parametrize(
    ("damage", "place", "reason"),
    [
        (_replace("eng_depth", np.zeros(10)), "eng_depth", "10 values, 'eng_elaps_t' has 677"),
        (_replace("eng_head", np.array([b"north"] * 677)), "eng_head", "not numeric"),
        (_replace("eng_pitchAng", np.full(677, 1e308)), "eng_pitchAng", "outside"),
        (_replace("magnetic_variation", np.inf), "magnetic_variation", "inf outside"),
        (_replace("log_HD_A", np.nan), "log_HD_A", "nan outside"),
        (_replace("log_gps_lat", np.array([46.9, 91.0, 46.9])), "log_gps_lat", "GPS2: 91"),
        (_replace("log_ID", 2.5), "log_ID", "not an id"),
        (_replace("eng_rollAng", np.zeros((677, 2))), "eng_rollAng", "shape"),
        (lambda nc: nc.attrs.__delitem__("start_time"), "start_time", "missing"),
        (lambda nc: nc.__delitem__("eng_elaps_t"), "eng_elaps_t", "missing"),
    ],
    ids=[
        "unequal",
        "text",
        "extreme",
        "magvar-inf",
        "hd-nan",
        "gps-lat",
        "id",
        "2-d",
        "start",
        "gone",
    ],
)
def test_nc_variables_are_checked(
    seaglider_dir: Path, tmp_path: Path, damage, place: str, reason: str
) -> None:
    with pytest.raises(ReadError) as info:
        read_nc(_damaged_nc(seaglider_dir, tmp_path, damage))
    assert place in info.value.place and reason in info.value.reason
    _one_line(info.value)


def test_nc_without_variation_takes_the_configured_one(seaglider_dir: Path, tmp_path: Path) -> None:
    path = _damaged_nc(seaglider_dir, tmp_path, lambda nc: nc.__delitem__("magnetic_variation"))
    with pytest.raises(InputError, match="not in the files and not configured"):
        read_nc(path)
    dive = read_nc(path, magnetic_variation_deg=15.0)
    assert (dive.magnetic_variation_deg, dive.magnetic_variation_source) == (15.0, "configured")


@pytest.mark.parametrize("keep", [0, 8, 4096, 100_000, 600_000, 999_000])
def test_truncated_nc_is_a_project_error(seaglider_dir: Path, tmp_path: Path, keep: int) -> None:
    path = tmp_path / "truncated.nc"
    path.write_bytes((seaglider_dir / "p2360003.nc").read_bytes()[:keep])
    with pytest.raises(ReadError) as info:
        read_nc(path)
    _one_line(info.value)
