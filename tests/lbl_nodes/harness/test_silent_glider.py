"""The simulated day rehearses the real one (issue 10 items 5, 6): the glider is silent under
water, writes its dive's files at the surfacing, the live estimator tracks from ranges alone,
and the day's post-dive track comes from the bag and the glider's files.

One 25-minute day on a 40 m dive profile (one whole dive, its surfacing and the files written
2 minutes after it), checked from its bag with the independent decoder (mcap_ros2.reader).
"""

from __future__ import annotations

from collections import defaultdict
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages

from lbl_estimator.glider_dives import read_glider_files
from lbl_nodes.harness.in_process import run_field_day
from lbl_nodes.nodes.simulated.glider import FILES_AFTER_SURFACING_S
from sim.glider import GliderParams
from sim.scenario import FieldDay

pytestmark = pytest.mark.graph

DIVE = GliderParams(dive_depth_m=40.0, surface_s=300.0)
DAY = FieldDay(1500.0, seed=2, dive_depth_m=40.0, surface_s=300.0)
DEEP_M = 20.0


def _stamp(message: Any) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


@pytest.fixture(scope="module")
def day_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("silent") / "day"
    summary = run_field_day(DAY, out, report=False)
    messages: dict[str, list[Any]] = defaultdict(list)
    for path in sorted(out.glob("bag/split_*/*.mcap")):
        for record in read_ros2_messages(str(path)):
            messages[record.channel.topic].append(record.ros_msg)
    return {"out": out, "summary": summary, "messages": messages}


def test_the_glider_is_silent_under_water(day_run: dict[str, Any]) -> None:
    messages = day_run["messages"]
    assert "/lbl/glider/attitude" not in messages
    assert len(messages["/lbl/ranges"]) > 100


def test_the_dive_files_are_written_at_the_surfacing_on_the_days_date(
    day_run: dict[str, Any],
) -> None:
    folder = day_run["out"] / "glider"
    assert sorted(p.name for p in folder.iterdir()) == ["p5610001.eng", "p5610001.log"]
    record = read_glider_files([folder])
    assert [d.dive_number for d in record.dives] == [1]
    start_s, end_s = record.span_s
    assert start_s >= DAY.start_time_s
    assert end_s == pytest.approx(DAY.start_time_s + DIVE.dive_s, abs=31.0)
    assert datetime.fromtimestamp(start_s, UTC).date() == (
        datetime.fromtimestamp(DAY.start_time_s, UTC).date()
    )
    intervals = np.diff([s.time_s for s in record.attitude])
    assert 29.0 < float(np.median(intervals)) < 31.0  # sg561's sampling
    assert max(s.depth_m for s in record.attitude) == pytest.approx(40.0, abs=1.0)
    assert len(record.fixes) == 3 and record.fixes[-1].time_s > end_s
    diagnostics = [
        {v.key: v.value for v in status.values}
        for array in day_run["messages"]["/diagnostics"]
        for status in array.status
        if status.name.startswith("glider")
    ]
    written_at = [
        _stamp(array)
        for array in day_run["messages"]["/diagnostics"]
        for status in array.status
        if status.name.startswith("glider")
        and {v.key: v.value for v in status.values}["dive_files_written"] == "1"
    ]
    assert diagnostics[0]["dive_files_written"] == "0"
    assert min(written_at) >= DAY.start_time_s + DIVE.dive_s + FILES_AFTER_SURFACING_S


def test_the_live_estimator_tracks_from_ranges_alone(day_run: dict[str, Any]) -> None:
    messages = day_run["messages"]
    truth = sorted(messages["/sim/glider/truth"], key=_stamp)
    t = np.array([_stamp(m) for m in truth])
    poses = sorted(messages["/lbl/pose"], key=_stamp)
    assert len(poses) > 50
    errors = []
    for pose in poses:
        when = _stamp(pose)
        if np.interp(when, t, [m.depth_m for m in truth]) > DEEP_M:
            north = np.interp(when, t, [m.north_m for m in truth])
            east = np.interp(when, t, [m.east_m for m in truth])
            position = pose.pose.pose.position
            errors.append(np.hypot(position.y - north, position.x - east))
            assert np.isfinite(position.z)
    assert len(errors) > 50
    rmse = float(np.sqrt(np.mean(np.square(errors))))
    assert rmse < 10.0, rmse


def test_the_post_dive_track_comes_from_the_bag_and_the_files(day_run: dict[str, Any]) -> None:
    rmse = day_run["summary"]["rmse_m"]
    assert rmse["smoother_below_20m"] is not None
    assert rmse["smoother_below_20m"] < 3.0, rmse
