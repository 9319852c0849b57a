"""The CSV readers accept the documented formats and name the line and column of bad input."""

import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.errors import InputError
from lbl_estimator.readers.csv_logs import read_attitude, read_pings, read_truth
from lbl_estimator.types import Ping
from sim.section5 import simulate, write_csv

PING_HEADER = "time_s,beacon_id,beacon_north_m,beacon_east_m,beacon_depth_m,rtt_s"


def write(tmp_path: Path, text: str, name: str = "input.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_the_simulated_files(tmp_path: Path) -> None:
    run = simulate(seed=2)
    paths = write_csv(run, tmp_path)
    pings = read_pings(paths["ranges"])
    attitude = read_attitude(paths["attitude"])
    truth = read_truth(paths["truth"])
    assert len(pings) == len(run.pings) == 300
    for read, written in zip(pings, run.pings, strict=True):
        assert read.beacon_id == written.beacon_id
        assert read.rtt_s == pytest.approx(written.rtt_s, abs=1e-7)
        assert read.beacon_north_m == pytest.approx(written.beacon_north_m)
    assert len(attitude) == 300
    wrapped = np.angle(np.exp(1j * np.array([a.heading_rad for a in attitude])))
    np.testing.assert_allclose(wrapped, [a.heading_rad for a in run.attitude], atol=1e-6)
    assert attitude[0].turn_rate_rps is None
    np.testing.assert_allclose(truth.north_m, run.truth[:, 0], atol=1e-4)
    assert truth.speed_mps is None


def test_empty_rtt_is_no_response_and_optional_columns_convert(tmp_path: Path) -> None:
    pings = read_pings(write(tmp_path, f"{PING_HEADER}\n0,1,10,20,5,\n\n4,2,10,20,5,1.5\n"))
    assert pings == (Ping(0.0, 1, 10.0, 20.0, 5.0, None), Ping(4.0, 2, 10.0, 20.0, 5.0, 1.5))
    attitude = read_attitude(
        write(tmp_path, "time_s,depth_m,heading_deg,turn_rate_dps,roll_deg\n0,20,90,0.9,10\n")
    )
    assert attitude[0].heading_rad == pytest.approx(math.pi / 2)
    assert attitude[0].turn_rate_rps == pytest.approx(math.radians(0.9))
    assert attitude[0].roll_rad == pytest.approx(math.radians(10))
    assert attitude[0].pitch_rad is None


def test_truth_with_speed_and_current(tmp_path: Path) -> None:
    text = (
        "time_s,north_m,east_m,speed_mps,current_north_mps,current_east_mps\n0,1,2,0.3,0.1,-0.2\n"
    )
    truth = read_truth(write(tmp_path, text))
    assert truth.speed_mps is not None and truth.speed_mps[0] == 0.3
    assert truth.current_east_mps is not None and truth.current_east_mps[0] == -0.2


@pytest.mark.parametrize(
    ("reader", "text", "line", "column"),
    [
        (read_pings, f"{PING_HEADER}\n0,1,0,0,5,1.2\n4,2,0,x,5,1.3\n", 3, "beacon_east_m"),
        (read_pings, f"{PING_HEADER}\n0,1.5,0,0,5,1.2\n", 2, "beacon_id"),
        (read_pings, f"{PING_HEADER}\n0,1,0,0,nan,1.2\n", 2, "beacon_depth_m"),
        (read_pings, f"{PING_HEADER}\n0,1,0,0,5,-1\n", 2, "rtt_s"),
        (read_pings, f"{PING_HEADER}\n0,1,0,0,5\n", 2, "rtt_s"),
        (read_pings, f"{PING_HEADER}\n4,1,0,0,5,1\n0,1,0,0,5,1\n", 3, "time_s"),
        (read_pings, "time_s,beacon_id,beacon_north_m,beacon_east_m,rtt_s\n0,1,0,0,1\n", 1,
         "beacon_depth_m"),
        (read_pings, f"{PING_HEADER},comment\n0,1,0,0,5,1,a\n", 1, "comment"),
        (read_pings, "", 1, ""),
        (read_pings, f"{PING_HEADER}\n", 2, ""),
        (read_attitude, "time_s,depth_m,heading_deg\n0,20,10\n0,20,11\n", 3, "time_s"),
        (read_attitude, "time_s,depth_m,heading_deg\n0,20,10\n4,20,\n", 3, "heading_deg"),
        (read_attitude, "time_s,depth_m\n0,20\n", 1, "heading_deg"),
        (read_truth, "time_s,north_m,east_m,speed_mps\n0,1,2,0.3\n1,1,2,\n", 3, "speed_mps"),
    ],
    ids=[
        "bad-number", "non-integer-id", "nan", "negative-rtt", "missing-field", "time-decreases",
        "missing-column", "unknown-column", "empty-file", "header-only", "time-repeats",
        "empty-required", "attitude-missing-column", "truth-partial-optional",
    ],
)  # fmt: skip
def test_malformed_input_names_line_and_column(
    tmp_path: Path, reader, text: str, line: int, column: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(InputError) as caught:
        reader(path)
    assert (caught.value.path, caught.value.line, caught.value.column) == (str(path), line, column)
    assert str(path) in str(caught.value)


def test_missing_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot open"):
        read_pings(tmp_path / "absent.csv")
