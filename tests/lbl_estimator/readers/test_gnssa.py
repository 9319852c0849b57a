"""GNSS-A (GARPOS format) reader: the real SAGA files, the attitude rotation, and bad values in
real lines (each named by file, line and column)."""

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from lbl_estimator.errors import InputError
from lbl_estimator.readers.gnssa import (
    read_gnssa_shots,
    read_gnssa_site,
    read_sound_velocity_table,
    transducer_offset_enu,
    transducer_positions_enu,
)
from lbl_estimator.sound_speed import SoundSpeedProfile

CAMPAIGNS = {"1903.kaiyo_k4": 3614, "1905.meiyo_m5": 3079}  # N_shot of each initcfg.ini
KINDS = ("transmit", "receive")


def _files(directory: Path, campaign: str) -> dict[str, Path]:
    names = ("obs.csv", "initcfg.ini", "svp.csv")
    return {name: directory / f"SAGA.{campaign}-{name}" for name in names}


# -- the real files --


@pytest.mark.parametrize("campaign", sorted(CAMPAIGNS))
def test_real_campaign_reads_completely(gnssa_dir: Path, campaign: str) -> None:
    files = _files(gnssa_dir, campaign)
    shots = read_gnssa_shots(files["obs.csv"])
    assert len(shots) == CAMPAIGNS[campaign]
    assert {s.transponder for s in shots} == {"M11", "M12", "M13", "M14"}
    assert not any(s.rejected for s in shots)
    assert shots[0].line == 3  # a comment line and the header come first
    # The response time RT - ST - TT is the same on every shot of a transponder (to 1e-8 s)
    # and about 1.0615 s on all four: TT is the net travel time.
    for name in ("M11", "M12", "M13", "M14"):
        response = np.array([s.response_time_s for s in shots if s.transponder == name])
        assert np.ptp(response) < 1e-8
        assert response[0] == pytest.approx(1.0615, abs=1e-4)
    site = read_gnssa_site(files["initcfg.ini"])
    assert site.name == "SAGA" and site.campaign == campaign
    assert list(site.transponders) == ["M11", "M12", "M13", "M14"]
    assert site.transponders["M11"] == (-47.005, 408.645, -1345.044)
    assert site.latitude_deg == 34.96166667
    table = read_sound_velocity_table(files["svp.csv"])
    assert table.depth_m[0] == 0.0 and table.depth_m[-1] == 1405.634
    assert len(table.depth_m) == len(table.speed_mps) == 34


def test_first_real_shot_and_offset(gnssa_dir: Path) -> None:
    files = _files(gnssa_dir, "1903.kaiyo_k4")
    shot = read_gnssa_shots(files["obs.csv"])[0]
    assert shot.transponder == "M11"
    assert shot.travel_time_s == 2.289306
    assert (shot.transmit_time_s, shot.receive_time_s) == (30072.395125, 30075.74594)
    assert shot.antenna_transmit_enu_m == (-27.85291, 1473.14423, 14.73469)
    assert shot.antenna_receive_enu_m == (-26.70998, 1462.01803, 14.32703)
    assert shot.attitude_transmit_rad == pytest.approx(
        tuple(math.radians(a) for a in (176.47, 0.59, -1.39))
    )
    offset = read_gnssa_site(files["initcfg.ini"]).antenna_to_transducer_frd_m
    assert offset == (1.5547, -1.269, 23.7295)


@pytest.mark.slow
@pytest.mark.parametrize("campaign", sorted(CAMPAIGNS))
def test_real_travel_times_fit_the_transducer_geometry(gnssa_dir: Path, campaign: str) -> None:
    """Straight rays at the harmonic-mean speed from the transducer at ST to the transponder
    and back to the transducer at RT explain TT to a spread of 0.3 ms (0.2 m); a heading
    rotated the other way, or no lever arm, does not (>= 1.4 ms)."""
    files = _files(gnssa_dir, campaign)
    shots = read_gnssa_shots(files["obs.csv"])[::4]  # every 4th shot: the spread is the same
    site = read_gnssa_site(files["initcfg.ini"])
    table = read_sound_velocity_table(files["svp.csv"])
    profile = SoundSpeedProfile(table.depth_m, table.speed_mps)
    beacons = np.array([site.transponders[s.transponder] for s in shots])
    observed = np.array([s.travel_time_s for s in shots])

    def spread_ms(transmit: np.ndarray, receive: np.ndarray) -> float:
        modelled = np.zeros(len(shots))
        for position in (transmit, receive):
            for i, (vehicle, beacon) in enumerate(zip(position, beacons, strict=True)):
                speed = profile.effective_speed_mps(-vehicle[2], -beacon[2])
                modelled[i] += np.linalg.norm(vehicle - beacon) / speed
        return float(np.std(observed - modelled) * 1e3)

    offset = site.antenna_to_transducer_frd_m
    assert spread_ms(*transducer_positions_enu(shots, offset)) < 0.3
    antenna = [np.array([getattr(s, f"antenna_{k}_enu_m") for s in shots]) for k in KINDS]
    assert spread_ms(*antenna) > 1.4
    mirrored = []
    for position, kind in zip(antenna, KINDS, strict=True):
        heading, pitch, roll = np.array([getattr(s, f"attitude_{kind}_rad") for s in shots]).T
        mirrored.append(position + transducer_offset_enu(offset, -heading, pitch, roll))
    assert spread_ms(*mirrored) > 1.4


# -- the rotation --


def _rotation(heading: float, pitch: float, roll: float) -> np.ndarray:
    """Rz(heading) Ry(pitch) Rx(roll), ship frame -> north/east/down, from elementary turns."""
    ch, sh, cp, sp, cr, sr = (f(a) for a in (heading, pitch, roll) for f in (math.cos, math.sin))
    rz = np.array([[ch, -sh, 0.0], [sh, ch, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


@pytest.mark.parametrize(
    ("attitude_deg", "expected_enu"),
    [
        ((0.0, 0.0, 0.0), (2.0, 1.0, -3.0)),  # forward = north, rightward = east, down
        ((90.0, 0.0, 0.0), (1.0, -2.0, -3.0)),  # heading east: forward = east, right = south
        ((180.0, 0.0, 0.0), (-2.0, -1.0, -3.0)),
    ],
)
def test_offset_heading_from_north_clockwise(attitude_deg, expected_enu) -> None:
    angles = [math.radians(a) for a in attitude_deg]
    enu = transducer_offset_enu((1.0, 2.0, 3.0), *angles)
    assert enu == pytest.approx(expected_enu, abs=1e-12)


def test_offset_pitch_bow_up_and_roll_starboard_down() -> None:
    down = (0.0, 0.0, 10.0)  # a transducer 10 m below the antenna, heading north
    bow_up = transducer_offset_enu(down, 0.0, math.radians(5.0), 0.0)
    assert bow_up[1] == pytest.approx(10.0 * math.sin(math.radians(5.0)))  # swings forward
    starboard_down = transducer_offset_enu(down, 0.0, 0.0, math.radians(5.0))
    assert starboard_down[0] == pytest.approx(-10.0 * math.sin(math.radians(5.0)))  # to port


def test_offset_matches_the_composed_rotation() -> None:
    rng = np.random.default_rng(0)
    offset = np.array([1.5547, -1.269, 23.7295])
    angles = rng.uniform(-math.pi, math.pi, size=(50, 3)) * (1.0, 0.2, 0.2)
    enu = transducer_offset_enu(offset, angles[:, 0], angles[:, 1], angles[:, 2])
    for row, (heading, pitch, roll) in zip(enu, angles, strict=True):
        north, east, down = _rotation(heading, pitch, roll) @ offset
        assert row == pytest.approx((east, north, -down), abs=1e-12)


# -- bad values in real lines --


def _real_lines(path: Path, count: int) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()[:count]


def _edit_cell(line: str, header: str, column: str, value: str) -> str:
    cells = line.split(",")
    cells[header.split(",").index(column)] = value
    return ",".join(cells)


@pytest.mark.parametrize(
    ("column", "value", "reason"),
    [
        ("TT", "2.28x", "not a number"),
        ("TT", "-2.289306", "must be positive"),
        ("TT", "nan", "not a finite number"),
        ("flag", "maybe", "not True or False"),
        ("RT", "30072.0", "before transmit time"),
        ("pitch1", "95.0", "outside"),
        ("ant_n0", "", "not a number"),
    ],
)
def test_bad_obs_value_names_file_line_column(
    gnssa_dir: Path, tmp_path: Path, column: str, value: str, reason: str
) -> None:
    lines = _real_lines(gnssa_dir / "SAGA.1903.kaiyo_k4-obs.csv", 5)
    lines[3] = _edit_cell(lines[3], lines[1], column, value)  # the second shot, line 4
    path = tmp_path / "obs.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(InputError) as caught:
        read_gnssa_shots(path)
    assert (caught.value.path, caught.value.line, caught.value.column) == (str(path), 4, column)
    assert reason in caught.value.reason


def test_obs_missing_column_is_named(gnssa_dir: Path, tmp_path: Path) -> None:
    lines = _real_lines(gnssa_dir / "SAGA.1903.kaiyo_k4-obs.csv", 4)
    lines[1] = lines[1].replace(",RT,", ",RX,")
    path = tmp_path / "obs.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(InputError) as caught:
        read_gnssa_shots(path)
    assert (caught.value.line, caught.value.column) == (2, "RT")


class Edit(NamedTuple):
    """A real line changed: its 1-based line, the column (or key), the new text, the error."""

    line: int
    column: str
    text: str
    reason: str


@pytest.mark.parametrize(
    "edit",
    [
        Edit(4, "speed", "9999.0", "outside"),  # a fill value
        Edit(4, "speed", "", "not a number"),
        Edit(5, "depth", "15.0", "increase strictly"),  # 15 m after 20 m
    ],
    ids=["fill-value", "empty", "depth-order"],
)
def test_bad_svp_value_names_file_line_column(gnssa_dir: Path, tmp_path: Path, edit: Edit) -> None:
    lines = _real_lines(gnssa_dir / "SAGA.1905.meiyo_m5-svp.csv", 8)
    lines[edit.line - 1] = _edit_cell(lines[edit.line - 1], lines[0], edit.column, edit.text)
    path = tmp_path / "svp.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(InputError) as caught:
        read_sound_velocity_table(path)
    assert (caught.value.line, caught.value.column) == (edit.line, edit.column)
    assert edit.reason in caught.value.reason


@pytest.mark.parametrize(
    "edit",
    [
        Edit(25, "M12_dPos", " M12_dPos    =    486.6430     4x.1280  -1354.3120", "not numbers"),
        Edit(30, "ATDoffset", " ATDoffset   =      1.5547", "need 3 numbers"),
        Edit(15, "Latitude0", " Latitude0   =  134.96166667", "outside"),
        Edit(30, "ATDoffset", "", "missing key"),
    ],
    ids=["bad-number", "too-few", "latitude", "missing"],
)
def test_bad_site_value_names_file_line_key(gnssa_dir: Path, tmp_path: Path, edit: Edit) -> None:
    lines = (gnssa_dir / "SAGA.1903.kaiyo_k4-initcfg.ini").read_text(encoding="utf-8").splitlines()
    assert lines[edit.line - 1].strip().startswith(edit.column)  # the real line being changed
    lines[edit.line - 1] = edit.text
    path = tmp_path / "initcfg.ini"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(InputError) as caught:
        read_gnssa_site(path)
    expected_line = 0 if edit.reason == "missing key" else edit.line
    assert (caught.value.path, caught.value.line, caught.value.column) == (
        str(path),
        expected_line,
        edit.column,
    )
    assert edit.reason in caught.value.reason


def test_site_line_outside_a_section_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "initcfg.ini"
    path.write_text("Site_name = SAGA\n", encoding="utf-8")
    with pytest.raises(InputError) as caught:
        read_gnssa_site(path)
    assert caught.value.line == 1
