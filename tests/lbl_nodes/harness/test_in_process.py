"""``lbl field-day``: the whole node graph in one process, checked from its bag.

A 20-minute day on a short dive profile (the glider below 20 m throughout) runs twice with one
seed and once more with another; the bags are read with the independent decoder
(mcap_ros2.reader) and with raw mcap records (byte-for-byte comparison of the measurements and
poses).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages

from lbl_estimator.constants import DEFAULT_SIM_START_S
from lbl_estimator.errors import ConfigError
from lbl_nodes.bagfiles.smooth import smooth_bag
from lbl_nodes.diagnostics import node_of, values_of
from lbl_nodes.harness.day import IN_PROCESS
from lbl_nodes.harness.in_process import _logging_to, run_field_day
from sim.scenario import FieldDay
from tests.lbl_nodes.harness.recorded import (
    SLOT_S,
    assert_pings_in_their_windows,
    decoded,
    pose_errors_m,
    stamp,
)

pytestmark = pytest.mark.graph

DURATION_S = 1200.0
#: 60 m dives (882 s down at 0.068 m/s, 60 s apogee, 882 s up), started 300 s into the dive:
#: the glider is below 20 m from the first step to the last.
SHORT_DIVES = {"dive_depth_m": 60.0, "glider_offset_s": 300.0}
#: This module tests the path of live attitude (the glider's attitude on the graph).
LIVE_ATTITUDE = {"glider_live_attitude": True}
CONVERGED_AFTER_S = 120.0


def _day(seed: int, duration_s: float = DURATION_S) -> FieldDay:
    return FieldDay(duration_s, seed, **SHORT_DIVES, **LIVE_ATTITUDE)  # type: ignore[arg-type]


def _decoded(out: Path) -> dict[str, list[Any]]:
    return decoded(sorted(out.glob("bag/split_*/*.mcap")))


def _raw(out: Path, topics: set[str]) -> list[tuple[str, int, bytes]]:
    """(topic, log time ns, CDR bytes) of ``topics``, sorted (arrival order may differ)."""
    found = []
    for path in sorted(out.glob("bag/split_*/*.mcap")):
        with path.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(topics=list(topics)):
                found.append((channel.topic, message.log_time, bytes(message.data)))
    return sorted(found)


def _device_statuses(out: Path) -> list[tuple[Any, ...]]:
    """(stamp, name, level, message, values) of the emulators', the glider's and the recorder's
    statuses, sorted; without what names the run's resources (pty paths, the output folder, and
    the recorder's bytes written, which include messages holding them)."""
    found = []
    for path in sorted(out.glob("bag/split_*/*.mcap")):
        for record in read_ros2_messages(str(path), topics=["/diagnostics"]):
            stamp = record.ros_msg.header.stamp
            for status in record.ros_msg.status:
                if status.name.startswith(("ranging_", "estimator")):
                    continue
                recorder = status.name.startswith("recorder")
                names = {"pty", "out_dir", "bytes_written"} if recorder else {"pty"}
                values = sorted((k, v) for k, v in values_of(status).items() if k not in names)
                found.append(
                    (stamp.sec, stamp.nanosec, status.name, status.level, status.message, values)
                )
    return sorted(found)


@pytest.fixture(scope="module")
def day_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("field_day") / "day"
    summary = run_field_day(_day(seed=3), out)
    return {"out": out, "summary": summary, "messages": _decoded(out)}


def test_outputs_summary_and_report(day_run: dict[str, Any]) -> None:
    out: Path = day_run["out"]
    assert (out / "report" / "report.html").stat().st_size > 10_000
    written = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert written == json.loads(json.dumps(day_run["summary"]))
    summary = day_run["summary"]
    assert summary["pings_sent"] == len(day_run["messages"]["/sim/interrogations"])
    assert summary["valid"] + sum(summary["rejected_by_node"].values()) == summary["pings_measured"]
    assert summary["speedup_graph"] > 0.0  # measured, not judged here: bench/field_day_speed.py
    assert all((out / "config" / f"{name}.yaml").is_file() for name in ("glider", "ranging_1"))
    components = summary["component_wall_s"]
    assert {"ranging", "gps_emulator", "deck_box_emulator", "glider"} <= set(components)
    assert 0.0 < sum(components.values()) <= summary["graph_wall_s"]
    assert summary["graph_cpu_s"] > 0.0
    assert (out / "logs" / "summary.log").is_file()


def test_log_records_go_to_the_log_file_not_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with _logging_to(tmp_path / "logs" / "summary.log"):
        logging.getLogger("lbl_estimator.ekf").warning("first innovation_gate rejection: x")
    assert "innovation_gate" not in capsys.readouterr().err
    text = (tmp_path / "logs" / "summary.log").read_text(encoding="utf-8")
    assert "WARNING lbl_estimator.ekf: first innovation_gate rejection" in text


def test_recorded_counts_per_topic(day_run: dict[str, Any]) -> None:
    messages = day_run["messages"]
    end_s = DEFAULT_SIM_START_S + DURATION_S
    interrogations = messages["/sim/interrogations"]
    # Every window but the one at the first step (GPS time is confirmed by the second sentence).
    assert len(interrogations) == int(DURATION_S / SLOT_S)
    closed = [i for i in interrogations if stamp(i) + SLOT_S <= end_s]
    assert sorted((r.node_id, stamp(r)) for r in messages["/lbl/ranges"]) == sorted(
        (i.node_id, stamp(i)) for i in closed
    )
    records = int(DURATION_S / IN_PROCESS.truth_interval_s) + 1
    assert len(messages["/sim/glider/truth"]) == records
    assert len(messages["/lbl/glider/attitude"]) == int(DURATION_S / 5.0) + 1
    valid = [r for r in messages["/lbl/ranges"] if r.valid]
    assert len(valid) > 0.7 * len(messages["/lbl/ranges"])  # deep all day: few losses
    assert len(messages["/sim/glider/replies"]) >= len(valid)
    poses = len(messages["/lbl/pose"])
    assert poses > len(valid) // 2
    assert len(messages["/lbl/odometry"]) == poses == len(messages["/lbl/current"])
    assert all(m.transponder_depth_m == 20.0 for m in messages["/lbl/ranges"])
    names = Counter(s.name for d in messages["/diagnostics"] for s in d.status)
    kinds = {re.sub(r"_\d+$", "", node_of(name)) for name in names}
    assert kinds == {
        "ranging",
        "estimator",
        "recorder",
        "deck_box_emulator",
        "gps_emulator",
        "glider",
    }
    # one status a minute, from the start
    minutes = int(DURATION_S / IN_PROCESS.device_diagnostics_period_s)
    assert names["glider: simulated glider"] == names["gps_emulator_2: emulated GPS"] == minutes + 1
    # A ranging node's after a measurement, one a minute at most (a measurement every 12 s).
    assert minutes - 1 <= names["ranging_2: schedule"] <= minutes
    recorder = next(s for d in messages["/diagnostics"] for s in d.status if "recorder" in s.name)
    assert "free_disk_mb" not in values_of(recorder)  # a machine's figure: not in simulation


def test_pings_in_their_windows(day_run: dict[str, Any]) -> None:
    assert_pings_in_their_windows(day_run["messages"], DEFAULT_SIM_START_S)


def test_poses_finite_and_within_metres_of_the_truth(day_run: dict[str, Any]) -> None:
    messages = day_run["messages"]
    truth = messages["/sim/glider/truth"]
    poses = sorted(messages["/lbl/pose"], key=stamp)
    for pose in poses:
        position = pose.pose.pose.position
        values = [position.x, position.y, position.z, *pose.pose.covariance]
        assert all(math.isfinite(v) for v in values), pose
    converged = [p for p in poses if stamp(p) >= stamp(poses[0]) + CONVERGED_AFTER_S]
    assert len(converged) > 100
    east_error, north_error = pose_errors_m(converged, truth).T
    rmse = math.sqrt(float(np.mean(east_error**2 + north_error**2)))
    assert rmse < 5.0
    smoother = day_run["summary"]["rmse_m"]["smoother"]
    assert smoother is not None and smoother < 5.0


def test_same_seed_same_measurements_and_estimates(day_run: dict[str, Any], tmp_path: Path) -> None:
    topics = {"/lbl/ranges", "/lbl/pose"}
    run_field_day(_day(seed=3), tmp_path / "again", report=False)
    first, second = _raw(day_run["out"], topics), _raw(tmp_path / "again", topics)
    assert len(first) > 500
    assert first == second
    assert _device_statuses(day_run["out"]) == _device_statuses(tmp_path / "again")


def test_another_seed_gives_other_measurements(day_run: dict[str, Any], tmp_path: Path) -> None:
    duration_s = 300.0
    run_field_day(_day(seed=4, duration_s=duration_s), tmp_path / "other", report=False)
    end_ns = round((DEFAULT_SIM_START_S + duration_s) * 1e9)
    first = [r for r in _raw(day_run["out"], {"/lbl/ranges"}) if r[1] < end_ns]
    other = [r for r in _raw(tmp_path / "other", {"/lbl/ranges"}) if r[1] < end_ns]
    assert len(first) == len(other) > 50
    assert first != other


def test_a_delivery_interval_the_estimator_latency_cannot_absorb_is_refused() -> None:
    with pytest.raises(ConfigError, match="delivery_interval_s"):
        dataclasses.replace(IN_PROCESS, delivery_interval_s=7.5)
    assert dataclasses.replace(IN_PROCESS, delivery_interval_s=6.5).delivery_interval_s == 6.5


def test_the_bag_carries_the_days_estimator_configuration(
    day_run: dict[str, Any], tmp_path: Path
) -> None:
    """``lbl smooth`` on the day's bag, without ``--config``, computes what the day printed:
    the recorder stored the day's estimator configuration (its sound-speed cast) in the bag."""
    result = smooth_bag(day_run["out"] / "bag", tmp_path / "smoothed")
    assert result.summary["config_source"] == "recorded in the bag"
    assert result.summary["truth"]["rmse_smoother_m"] == day_run["summary"]["rmse_m"]["smoother"]
