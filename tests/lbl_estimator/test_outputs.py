"""Result files keep full precision (GPS epoch times survive the CSV round trip) and valid JSON;
the output-folder rule every writing command follows."""

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.config import load_config
from lbl_estimator.errors import OutputPathError
from lbl_estimator.outputs import (
    OUTPUT_MARKER,
    check_output_folder,
    write_output_folder,
    write_result,
)
from lbl_estimator.pipeline import estimate
from sim.section5 import simulate

GPS_EPOCH_S = 1_279_216_800.0  # 2010-07-15 18:00 UTC


@pytest.mark.slow
def test_epoch_times_and_positions_read_back_exactly(tmp_path) -> None:
    run = simulate(seed=2)
    pings = [dataclasses.replace(p, time_s=p.time_s + GPS_EPOCH_S) for p in run.pings]
    attitude = [dataclasses.replace(a, time_s=a.time_s + GPS_EPOCH_S) for a in run.attitude]
    result = estimate(pings, attitude, load_config())
    out = write_result(result, tmp_path / "day")
    with (out / "smoothed.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    times = np.array([float(row["time_s"]) for row in rows])
    north = np.array([float(row["north_m"]) for row in rows])
    np.testing.assert_array_equal(times, result.smoothed.time_s)
    np.testing.assert_array_equal(north, result.smoothed.x[:, 0])
    assert np.any(times % 1.0 > 1e-3)  # sub-second times, not rounded to whole seconds


@pytest.mark.slow
def test_non_finite_summary_numbers_are_written_as_null(tmp_path) -> None:
    result = estimate(simulate(seed=2).pings, simulate(seed=2).attitude, load_config())
    summary = {**result.summary, "odd": [math.inf, {"x": math.nan}], "fine": 1.5}
    out = write_result(dataclasses.replace(result, summary=summary), tmp_path / "day")
    written = json.loads((out / "summary.json").read_text())  # was: ValueError, nothing written
    assert written["odd"] == [None, {"x": None}] and written["fine"] == 1.5


def _write_files(*names: str):
    def write(folder: Path) -> None:
        for name in names:
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_text(name)

    return write


def test_the_output_rule_for_folder_inputs_and_links(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "split_0000.mcap").write_bytes(b"\x89MCAP")
    link = tmp_path / "link"
    link.symlink_to(bag)
    for out, found in ((bag / "recovered", "lies inside the input"), (link, "is the input")):
        with pytest.raises(OutputPathError, match=found):
            check_output_folder(out, [bag], command="lbl bag recover", force=True)
    assert (bag / "split_0000.mcap").read_bytes() == b"\x89MCAP"


def test_force_replaces_the_same_commands_folder_only(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write = _write_files("a.csv", "plots/b.png")
    assert write_output_folder(out, [], command="lbl x", force=False, write=write) == out
    assert json.loads((out / OUTPUT_MARKER).read_text()) == {
        "command": "lbl x",
        "entries": ["a.csv", "plots", "plots/b.png"],
    }
    write_output_folder(out, [], command="lbl x", force=True, write=_write_files("c.csv"))
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "c.csv"]
    with pytest.raises(OutputPathError, match="written by 'lbl x'"):
        write_output_folder(out, [], command="lbl y", force=True, write=write)
    with pytest.raises(OutputPathError, match="exists; use --force"):
        write_output_folder(out, [], command="lbl x", force=False, write=write)
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "c.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging left


def test_an_empty_existing_folder_is_taken_without_force(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    write_output_folder(out, [], command="lbl x", force=False, write=_write_files("a.csv"))
    assert (out / "a.csv").read_text() == "a.csv"
