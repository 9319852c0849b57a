"""The glider's dive files joined as the estimator takes them: time line, order, heading, turn
rate, surface fixes, and the overlap check, on the real sg561 and sg236 files."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.errors import InputError, ReadError
from lbl_estimator.glider_dives import (
    GPS_HDOP_FLOOR,
    GPS_UERE_M,
    coverage_problem,
    dive_files,
    fixes_north_east,
    read_glider_files,
    turn_rate_rps,
)
from lbl_estimator.readers.seaglider import load_dive

SG561 = [f"p561000{n}" for n in (2, 3, 4, 5)]


def _copy(seaglider_dir: Path, target: Path, stems: list[str], suffixes=(".eng", ".log")) -> Path:
    target.mkdir(exist_ok=True)
    for stem in stems:
        for suffix in suffixes:
            shutil.copy(seaglider_dir / f"{stem}{suffix}", target)
    return target


def test_dives_are_joined_in_time_order_on_utc(seaglider_dir: Path) -> None:
    shuffled = [seaglider_dir / f"{stem}.eng" for stem in (SG561[2], SG561[0], SG561[3], SG561[1])]
    record = read_glider_files(shuffled, clock_offset_s=2.5)
    assert [dive.dive_number for dive in record.dives] == [2, 3, 4, 5]
    times = np.array([sample.time_s for sample in record.attitude])
    assert np.all(np.diff(times) > 0.0)
    assert times.size == sum(dive.time_s.size for dive in record.dives) == 414
    first = load_dive(seaglider_dir / "p5610002.eng")
    # %start 2016-05-04 17:16:53 on the glider's clock + elaps_t 42.629 s − the 2.5 s lead.
    assert record.attitude[0].time_s == pytest.approx(1462382213.0 + 42.629 - 2.5)
    assert record.attitude[0].depth_m == pytest.approx(1.15)
    assert record.attitude[0].heading_rad == pytest.approx(math.radians(203.8 + 1.1))
    assert record.attitude[0].pitch_rad == pytest.approx(math.radians(-56.8))
    assert record.attitude[0].roll_rad == pytest.approx(math.radians(-12.3))
    assert record.dive_span_s(record.dives[0]) == pytest.approx(
        (first.start_s + first.time_s[0] - 2.5, first.start_s + first.time_s[-1] - 2.5)
    )
    # GPS fix times are the receiver's (UTC): the glider's clock offset does not move them.
    assert record.fixes[0].time_s == first.gps_fixes[0].time_s
    assert len(record.fixes) == 12 and all(fix.hdop > 0 for fix in record.fixes)


def test_a_folder_reads_every_dive_and_prefers_the_nc(seaglider_dir: Path, tmp_path: Path) -> None:
    folder = _copy(seaglider_dir, tmp_path / "sg561", SG561)
    (folder / "notes.txt").write_text("not a dive file")
    assert [p.name for p, _ in dive_files([folder])] == [f"{stem}.eng" for stem in SG561]
    assert len(read_glider_files([folder]).dives) == 4
    both = tmp_path / "both"
    both.mkdir()
    shutil.copy(seaglider_dir / "p2360003.nc", both)
    for suffix in (".eng", ".log"):  # the basestation leaves the .eng/.log beside its .nc
        shutil.copy(seaglider_dir / f"p5610002{suffix}", both / f"p2360003{suffix}")
    assert dive_files([both]) == [(both / "p2360003.nc", None)]
    assert read_glider_files([both]).dives[0].glider_id == 236


@pytest.mark.parametrize(
    ("paths", "message"),
    [
        (["p5610002.log"], "a .log needs its .eng"),
        (["p5610002.eng", "p5610002.eng"], "dive 2 again"),
        (["p5610002.eng", "p2360003.nc"], "glider 236, but"),
        (["README.md"], "not a Seaglider .eng, .log or .nc"),
        (["p5610009.eng"], "no such file or folder"),
    ],
)
def test_bad_sets_of_files_are_one_clear_error(
    seaglider_dir: Path, paths: list[str], message: str
) -> None:
    with pytest.raises((InputError, ReadError), match=message) as info:
        read_glider_files([seaglider_dir / p for p in paths])
    assert len(str(info.value)) <= 200 + len(str(seaglider_dir)) * 2


def test_overlapping_dives_are_refused(seaglider_dir: Path, tmp_path: Path) -> None:
    folder = _copy(seaglider_dir, tmp_path / "sg561", SG561[:2])
    eng = folder / "p5610003.eng"
    eng.write_text(
        eng.read_text().replace("%start: 05 04 116 18 14 19", "%start: 05 04 116 17 30 00")
    )
    with pytest.raises(InputError, match="starts before dive 2"):
        read_glider_files([folder])


def test_missing_log_is_named(seaglider_dir: Path, tmp_path: Path) -> None:
    folder = _copy(seaglider_dir, tmp_path / "sg561", SG561[:1], suffixes=(".eng",))
    with pytest.raises(ReadError, match=r"no p5610002\.log beside it"):
        read_glider_files([folder])


def test_coverage_problem_names_both_spans(seaglider_dir: Path) -> None:
    record = read_glider_files([seaglider_dir / "p5610002.eng"])
    start, end = record.span_s
    assert coverage_problem(record, start - 600.0, start + 1.0) is None
    assert coverage_problem(record, end - 1.0, end + 3600.0) is None
    report_day = 1_279_216_800.0  # 2010-07-15 18:00 UTC
    message = coverage_problem(record, report_day, report_day + 3600.0)
    assert message == (
        "glider files cover 2016-05-04 17:17:35 to 2016-05-04 17:44:06 UTC, pings cover "
        "2010-07-15 18:00:00 to 2010-07-15 19:00:00 UTC: no overlap"
    )
    shifted = read_glider_files([seaglider_dir / "p5610002.eng"], clock_offset_s=-7200.0)
    assert "(glider clock offset -7200 s)" in coverage_problem(shifted, start, start + 60.0)


def test_turn_rate_is_exact_for_a_steady_turn_on_an_irregular_grid() -> None:
    rng = np.random.default_rng(0)
    time_s = np.cumsum(rng.uniform(5.0, 60.0, 200))
    rate = math.radians(0.9)  # the report's turn, through several wraps of 2π
    heading = (1.0 + rate * time_s) % (2.0 * math.pi)
    np.testing.assert_allclose(turn_rate_rps(time_s, heading), rate, rtol=1e-9)


def test_turn_rate_across_gaps() -> None:
    time_s = np.array([0.0, 10.0, 20.0, 300.0, 310.0, 900.0])
    heading = np.radians([0.0, 10.0, 30.0, 90.0, 100.0, 200.0])
    rate = np.degrees(turn_rate_rps(time_s, heading, max_gap_s=120.0))
    # one-sided at the ends and beside the 280 s and 590 s gaps; none with gaps on both sides.
    np.testing.assert_allclose(rate[:5], [1.0, 1.5, 2.0, 1.0, 1.0])
    assert math.isnan(rate[5])


def test_turn_rate_noise_is_as_documented() -> None:
    rng = np.random.default_rng(1)
    sigma, interval = math.radians(0.5), 30.0
    time_s = np.arange(0.0, 30_000.0, interval)
    heading = rng.normal(2.0, sigma, time_s.size)
    noise = np.std(turn_rate_rps(time_s, heading)[1:-1])
    assert noise == pytest.approx(sigma / (math.sqrt(2.0) * interval), rel=0.05)


def test_fixes_in_the_local_frame_with_the_hdop_rule(seaglider_dir: Path) -> None:
    record = read_glider_files([seaglider_dir / "p2360003.nc"])
    assert [(fix.name, fix.hdop) for fix in record.fixes] == [
        ("GPS1", 0.8),
        ("GPS2", 0.8),
        ("GPS", 1.7),
    ]
    assert [fix.drms_m for fix in record.fixes] == [
        max(h, GPS_HDOP_FLOOR) * GPS_UERE_M for h in (0.8, 0.8, 1.7)
    ]
    origin = record.fixes[0]
    metres_per_deg = 111_195.0

    def to_north_east(lat: float, lon: float) -> tuple[float, float]:
        north = (lat - origin.lat_deg) * metres_per_deg
        return north, (lon - origin.lon_deg) * metres_per_deg * math.cos(math.radians(lat))

    local = fixes_north_east(record.fixes, to_north_east)
    assert (local[0].north_m, local[0].east_m) == (0.0, 0.0)
    assert [p.time_s for p in local] == [f.time_s for f in record.fixes]
    assert local[2].variance_m2 == pytest.approx(0.5 * (1.7 * GPS_UERE_M) ** 2)
    # GPS2 to GPS: the drift of dive 3, about 800 m west and 350 m south (the basestation's
    # GPS_east/north_displacement_m: -801.2 m, -354.4 m).
    assert local[2].east_m - local[1].east_m == pytest.approx(-801.2, abs=2.0)
    assert local[2].north_m - local[1].north_m == pytest.approx(-354.4, abs=2.0)
