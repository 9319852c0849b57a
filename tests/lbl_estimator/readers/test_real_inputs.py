"""The estimator's inputs that real data needs, each with real lines of the shared GNSS-A files:
the sound-velocity table (sound_speed.svp_path), a beacon's own turn-around time (R.csv's tat_s
column) with the vehicle interrogating (vehicle.role), and bad values in them: one line naming
file, line and column, exit 2, nothing written."""

import csv
from pathlib import Path

import pytest

from lbl_estimator.config import config_from_mapping, sound_speed_model
from lbl_estimator.offline_cli import main
from lbl_estimator.preprocess import AttitudeTrack, RangePreprocessor
from lbl_estimator.readers.csv_logs import read_pings
from lbl_estimator.readers.gnssa import read_gnssa_shots, read_gnssa_site
from lbl_estimator.types import AttitudeSample, RangeMeasurement
from sim.section5 import simulate, write_csv

CAMPAIGN = "1903.kaiyo_k4"


def _head(source: Path, target: Path, lines: int, edit: tuple[int, int, str] | None = None) -> Path:
    """The first ``lines`` lines of a real file, line ``edit[0]`` (1-based) field ``edit[1]``
    replaced by ``edit[2]``."""
    rows = source.read_text().splitlines()[:lines]
    if edit is not None:
        line, field, text = edit
        cells = rows[line - 1].split(",")
        cells[field] = text
        rows[line - 1] = ",".join(cells)
    target.write_text("\n".join(rows) + "\n")
    return target


def test_sound_velocity_table_from_real_lines(gnssa_dir: Path, tmp_path: Path) -> None:
    table = _head(gnssa_dir / f"SAGA.{CAMPAIGN}-svp.csv", tmp_path / "svp.csv", 40)
    config = config_from_mapping({"sound_speed": {"svp_path": str(table)}})
    profile = sound_speed_model(config.sound_speed)
    assert profile.speed_at(10.0) == 1510.308  # line 3 of the real file
    assert profile.speed_at(15.0) == pytest.approx(0.5 * (1510.308 + 1509.928))
    # the project's own header names give the same table
    renamed = tmp_path / "svp_named.csv"
    renamed.write_text(table.read_text().replace("depth,speed", "depth_m,sound_speed_mps", 1))
    named = sound_speed_model(
        config_from_mapping({"sound_speed": {"svp_path": str(renamed)}}).sound_speed
    )
    assert named.speed_at(15.0) == profile.speed_at(15.0)


@pytest.fixture(scope="module")
def glider_inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_csv(simulate(seed=4), tmp_path_factory.mktemp("section5"))


@pytest.mark.parametrize(
    ("edit", "column"),
    [((4, 1, "99999"), "speed"), ((5, 0, "10.0"), "depth"), ((6, 1, "fast"), "speed")],
    ids=["fill-value", "depth-not-increasing", "not-a-number"],
)
def test_bad_table_value_exits_2_naming_line_and_column(
    gnssa_dir: Path,
    *,
    glider_inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    edit: tuple[int, int, str],
    column: str,
) -> None:
    table = _head(gnssa_dir / f"SAGA.{CAMPAIGN}-svp.csv", tmp_path / "svp.csv", 40, edit)
    config = tmp_path / "C.yaml"
    config.write_text("sound_speed:\n  svp_path: svp.csv\n")  # relative to the configuration
    out = tmp_path / "out"
    argv = ["--ranges", str(glider_inputs["ranges"]), "--attitude", str(glider_inputs["attitude"])]
    assert main([*argv, "--config", str(config), "--out", str(out)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1
    assert f"{table}, line {edit[0]}, column {column!r}" in message
    assert not out.exists()


def _real_shots_as_pings(gnssa_dir: Path, path: Path, count: int, bad_tat: str | None = None):
    """R.csv rows of the first ``count`` real shots: time_s = ST, the GROSS round trip RT − ST
    as rtt_s and the transponder's response time RT − ST − TT as its tat_s; and the attitude
    (transducer depth) at every ST and RT."""
    shots = read_gnssa_shots(gnssa_dir / f"SAGA.{CAMPAIGN}-obs.csv")[:count]
    site = read_gnssa_site(gnssa_dir / f"SAGA.{CAMPAIGN}-initcfg.ini")
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(
            [
                "time_s",
                "beacon_id",
                "beacon_north_m",
                "beacon_east_m",
                "beacon_depth_m",
                "rtt_s",
                "tat_s",
            ]
        )
        for index, s in enumerate(shots):
            east, north, up = site.transponders[s.transponder]
            tat = bad_tat if (bad_tat is not None and index == 2) else repr(s.response_time_s)
            rtt = s.receive_time_s - s.transmit_time_s
            writer.writerow(
                [
                    repr(s.transmit_time_s),
                    s.transponder.lstrip("M"),
                    north,
                    east,
                    -up,
                    repr(rtt),
                    tat,
                ]
            )
    samples = sorted(
        [(s.transmit_time_s, s.antenna_transmit_enu_m[2]) for s in shots]
        + [(s.receive_time_s, s.antenna_receive_enu_m[2]) for s in shots]
    )
    attitude = [AttitudeSample(t, -up, 0.0) for t, up in samples]
    return shots, attitude


def test_a_beacons_own_turn_around_time_from_real_shots(gnssa_dir: Path, tmp_path: Path) -> None:
    """The response time in its own column: the range is c·TT/2 (TT the net travel time) and,
    the vehicle interrogating, its epoch the mid-point (ST + RT)/2."""
    shots, attitude = _real_shots_as_pings(gnssa_dir, tmp_path / "R.csv", 8)
    pings = read_pings(tmp_path / "R.csv")
    assert [p.tat_s for p in pings] == pytest.approx([s.response_time_s for s in shots])
    assert pings[0].tat_s == pytest.approx(1.0615, abs=1e-4)  # RT − ST − TT of transponder M11
    config = config_from_mapping(
        {"tat_s": 0.5, "sound_speed": {"constant_mps": 1500.0}, "range_model": "slant",
         "vehicle": {"role": "interrogates"},
         "gates": {"difference_max_speed_mps": 100.0, "window_s": 10.0}}
    )  # fmt: skip
    preprocessor = RangePreprocessor(config)
    track = AttitudeTrack(attitude, config.attitude_max_gap_s)
    ranges = [preprocessor.process_with_track(p, track) for p in pings]
    assert all(isinstance(m, RangeMeasurement) for m in ranges)
    for m, s in zip(ranges, shots, strict=True):
        assert m.slant_range_m == pytest.approx(750.0 * s.travel_time_s, rel=1e-12)
        assert m.time_s == pytest.approx(0.5 * (s.transmit_time_s + s.receive_time_s), abs=1e-9)
        delays = m.round_trip.vehicle_delay_s
        assert m.time_s + delays[0] == pytest.approx(s.transmit_time_s, abs=1e-9)
        assert m.time_s + delays[1] == pytest.approx(s.receive_time_s, abs=1e-9)


@pytest.mark.parametrize(("text", "column"), [("-1.06", "tat_s"), ("9.5", "rtt_s"), ("x", "tat_s")])
def test_bad_turn_around_time_exits_2_naming_line_and_column(
    gnssa_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, column: str
) -> None:
    ranges = tmp_path / "R.csv"
    _, attitude = _real_shots_as_pings(gnssa_dir, ranges, 8, bad_tat=text)
    attitude_csv = tmp_path / "A.csv"
    attitude_csv.write_text(
        "time_s,depth_m,heading_deg\n"
        + "".join(f"{a.time_s!r},{a.depth_m!r},0\n" for a in attitude)
    )
    out = tmp_path / "out"
    assert main(["--ranges", str(ranges), "--attitude", str(attitude_csv), "--out", str(out)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1
    assert f"{ranges}, line 4, column {column!r}" in message
    assert not out.exists()
