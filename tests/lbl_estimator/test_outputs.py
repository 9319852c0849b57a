"""Result files keep full precision: GPS epoch times survive the CSV round trip."""

import csv
import dataclasses

import numpy as np

from lbl_estimator.config import load_config
from lbl_estimator.outputs import write_result
from lbl_estimator.pipeline import estimate
from sim.section5 import simulate

GPS_EPOCH_S = 1_279_216_800.0  # 2010-07-15 18:00 UTC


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
