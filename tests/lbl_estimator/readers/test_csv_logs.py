"""The CSV readers accept the documented formats and name the line and column of bad input."""

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.errors import MAX_MESSAGE_CHARS, InputError, ReadError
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


def test_missing_file_is_a_read_error(tmp_path: Path) -> None:
    with pytest.raises(ReadError, match="cannot open"):
        read_pings(tmp_path / "absent.csv")


def test_dev_zero_as_a_log_is_refused_at_the_size_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("lbl_estimator.readers.csv_logs.MAX_CSV_BYTES", 10**6)
    with pytest.raises(ReadError, match="more than 1000000 bytes") as caught:
        read_attitude("/dev/zero")  # was MemoryError: a line without end, read whole
    assert caught.value.source == "/dev/zero"


@pytest.mark.timeout(30)
def test_fifo_without_a_writer_is_an_error_not_a_hang(silent_fifo: Callable[[str], Path]) -> None:
    fifo = silent_fifo("ranges.csv")
    with pytest.raises(ReadError, match=r"no data for 0\.2 s"):
        read_pings(fifo)  # was: waits forever


@pytest.mark.parametrize(
    ("reader", "row", "column"),
    [
        (read_truth, "0,1e308,2", "north_m"),
        (read_truth, "0,1,-2e7", "east_m"),
        (read_pings, "0,1,1000,0,5,7200", "rtt_s"),
        (read_pings, "0,1,1000,0,-5e3,1.3", "beacon_depth_m"),
        (read_pings, "0,99999999999,1000,0,5,1.3", "beacon_id"),
        (read_pings, "1e300,1,1000,0,5,1.3", "time_s"),
        (read_attitude, "0,20,1e9", "heading_deg"),
    ],
    ids=["truth-1e308", "truth-far", "rtt-hour", "depth-above", "id", "time", "heading"],
)
def test_numbers_beyond_their_column_range_are_refused_where_read(
    tmp_path: Path, reader, row: str, column: str
) -> None:
    header = {read_truth: "time_s,north_m,east_m", read_pings: PING_HEADER}.get(
        reader, "time_s,depth_m,heading_deg"
    )
    path = write(tmp_path, f"{header}\n{row}\n")
    with pytest.raises(InputError, match="outside the plausible range") as caught:
        reader(path)
    assert (caught.value.line, caught.value.column) == (2, column)


def test_an_enormous_cell_is_quoted_shortened(tmp_path: Path) -> None:
    path = write(tmp_path, f"{PING_HEADER}\n0,1,1000,0,5,{'7' * 5000}x\n")
    with pytest.raises(InputError, match="not a number") as caught:
        read_pings(path)
    assert len(str(caught.value)) <= MAX_MESSAGE_CHARS
