"""The one conversion module: seconds, nanoseconds and stamps; the filter state as an ENU pose."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from lbl_msgs.msg import GliderAttitude

from lbl_estimator.types import StateIndex
from lbl_nodes.params import RecorderConfig
from lbl_nodes.runtime import (
    DEPTH_VARIANCE_M2,
    TEARDOWN_STALLED_EXIT,
    UNKNOWN_VARIANCE,
    attitude_sample,
    enu_pose_covariance,
    enu_yaw_quaternion,
    ns_to_s,
    run_node,
    run_plain,
    s_to_ns,
    stamp_ns,
    stamp_of,
    stamp_of_ns,
    stamp_s,
)

START_NS = 1_279_216_800 * 10**9


def test_time_conversions_are_exact_for_whole_nanoseconds() -> None:
    assert s_to_ns(ns_to_s(START_NS)) == START_NS
    assert s_to_ns(1.25) == 1_250_000_000


@pytest.mark.parametrize("time_ns", [START_NS, START_NS + 1, START_NS + 999_999_999, 0])
def test_stamps_round_trip_through_nanoseconds(time_ns: int) -> None:
    stamp = stamp_of_ns(time_ns)
    assert isinstance(stamp, Time)
    assert stamp_ns(stamp) == time_ns
    assert 0 <= stamp.nanosec < 10**9
    assert stamp_s(stamp) == pytest.approx(time_ns / 1e9, abs=1e-9)


def test_stamp_of_seconds_rounds_to_the_nanosecond() -> None:
    stamp = stamp_of(12.3456789014)
    assert (stamp.sec, stamp.nanosec) == (12, 345_678_901)


def test_yaw_quaternion_follows_rep103() -> None:
    north = enu_yaw_quaternion(0.0)  # heading north = ENU yaw +90°
    assert north == pytest.approx((0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)))
    east = enu_yaw_quaternion(math.pi / 2)  # heading east = ENU yaw 0
    assert east == pytest.approx((0.0, 0.0, 0.0, 1.0))


def test_enu_pose_swaps_north_east_and_negates_the_heading_covariance() -> None:
    x = np.zeros(6)
    x[StateIndex.NORTH], x[StateIndex.EAST], x[StateIndex.HEADING] = 10.0, -4.0, 0.3
    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 6))
    P = a @ a.T
    (px, py, pz), quaternion, covariance = enu_pose_covariance(x, P, 35.0)
    assert (px, py, pz) == (-4.0, 10.0, -35.0)
    assert quaternion == enu_yaw_quaternion(0.3)
    cov = np.array(covariance).reshape(6, 6)
    n, e, h = StateIndex.NORTH, StateIndex.EAST, StateIndex.HEADING
    assert (cov[0, 0], cov[1, 1], cov[0, 1]) == (P[e, e], P[n, n], P[e, n])
    assert (cov[0, 5], cov[1, 5], cov[5, 5]) == (-P[e, h], -P[n, h], P[h, h])
    assert (cov[2, 2], cov[3, 3], cov[4, 4]) == (
        DEPTH_VARIANCE_M2,
        UNKNOWN_VARIANCE,
        UNKNOWN_VARIANCE,
    )
    np.testing.assert_array_equal(cov, cov.T)
    (_, _, unknown_z), _, unknown = enu_pose_covariance(x, P, None)
    assert unknown_z == 0.0 and unknown[2 * 6 + 2] == UNKNOWN_VARIANCE


def _run_teardown(body: str) -> subprocess.CompletedProcess[str]:
    script = (
        "import sys, time\n"
        "from lbl_nodes.runtime import bounded_teardown\n"
        f"bounded_teardown(lambda: {body}, timeout_s=0.2)\n"
        "print('returned', flush=True)\n"
    )
    return subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False
    )


def test_a_stalled_teardown_ends_the_process_with_its_stacks() -> None:
    """A teardown that holds the GIL (time.sleep releases it; a C loop would not) still ends:
    the bound is faulthandler's thread."""
    completed = _run_teardown("time.sleep(600)")
    assert completed.returncode == TEARDOWN_STALLED_EXIT
    assert "returned" not in completed.stdout
    assert completed.stderr.startswith("Timeout (0:00:00.200000)!")
    assert "(most recent call first)" in completed.stderr and "line 3 in <lambda>" in (
        completed.stderr
    )


def test_a_teardown_in_time_returns_as_usual() -> None:
    completed = _run_teardown("None")
    assert completed.returncode == 0 and completed.stdout == "returned\n", completed.stderr
    assert completed.stderr == ""


@pytest.mark.parametrize("runner", [run_node, run_plain])
def test_an_unusable_node_configuration_is_one_line_and_exit_2_before_ros(
    runner: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "recorder.yaml"
    bad.write_text("split_minutes: soon\n", encoding="utf-8")
    never = {"called": False}

    def body(config: Any) -> Any:
        never["called"] = True
        return 0

    assert runner("lbl-recorder-node", RecorderConfig, body, ["--config", str(bad)]) == 2
    assert not never["called"]
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("lbl-recorder-node: ") and "split_minutes" in line


@pytest.mark.parametrize("unknown", [math.nan, math.inf, -math.inf])
def test_an_attitude_message_gives_none_for_each_value_it_does_not_know(unknown: float) -> None:
    msg = GliderAttitude()
    msg.header.stamp = stamp_of(1279216804.25)
    msg.depth_m, msg.heading_rad = 42.5, 1.25
    msg.roll_rad, msg.pitch_rad, msg.turn_rate_rps = 0.1, unknown, unknown
    sample = attitude_sample(msg)
    assert sample.time_s == pytest.approx(1279216804.25, abs=1e-6)
    assert (sample.depth_m, sample.heading_rad, sample.roll_rad) == (42.5, 1.25, 0.1)
    assert sample.pitch_rad is None and sample.turn_rate_rps is None
