"""The whole simulated graph: real nodes in separate processes, real DDS on loopback, real ptys.

One run of ``lbl launch sim --day DAY`` (module fixture): 10 minutes of the Port Susan day
(:class:`sim.scenario.FieldDay`, the day ``lbl field-day`` runs), the glider 10 minutes into
its dive (40 m) at the start, so it is below the surface-loss depth throughout; then checks on
what the recorder wrote, decoded with an independent reader
(mcap_ros2.reader.read_ros2_messages), and that every node ran the configuration the day gives.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from lbl_estimator.constants import DEFAULT_SIM_START_S
from lbl_nodes.harness.channel import read_events
from lbl_nodes.harness.day import multi_process_settings, node_configs
from lbl_nodes.harness.launch import process_specs
from lbl_nodes.params import GliderNodeConfig, config_to_mapping
from lbl_nodes.runtime import Trace
from sim.scenario import FieldDay
from tests.lbl_nodes.harness.recorded import (
    MAHALANOBIS_3SIGMA,
    SLOT_S,
    assert_pings_in_their_windows,
    decoded,
    pose_mahalanobis,
    stamp,
    written_configs,
)

pytestmark = pytest.mark.graph

MINUTES = 10.0
DAY = FieldDay(MINUTES * 60.0, seed=0, glider_offset_s=600.0, glider_live_attitude=True)
START_S = DEFAULT_SIM_START_S
END_S = START_S + MINUTES * 60.0
CHANNEL = GliderNodeConfig()
#: Plain-geometry RTT vs the recorded one: 5 σ of the timing noise plus 1 ms for GPS rounding
#: of the node position, the reply's 0.1 ms quantisation and the truth's interpolation.
RTT_TOLERANCE_S = 5.0 * CHANNEL.timing_noise_s + 1e-3
CONVERGED_AFTER_S = 240.0


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("sim")
    day_file = out.parent / "day.yaml"
    day_file.write_text(yaml.safe_dump(DAY.to_mapping()), encoding="utf-8")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "lbl_nodes.cli",
            "launch",
            "sim",
            "--day",
            str(day_file),
            "--out",
            str(out),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert completed.returncode == 0, completed.stdout + completed.stderr
    splits = sorted(out.glob("bag/split_*/*.mcap"))
    messages = decoded(splits)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return {"out": out, "messages": messages, "summary": summary, "splits": splits}


def test_every_process_exits_cleanly(run: dict[str, Any]) -> None:
    """Status 0 for all, but a node that closed and then stalled in the middleware's teardown
    (runtime.bounded_teardown: Fast DDS after kills in the domain), which the launcher says
    apart in ``teardown_stalled``."""
    summary = run["summary"]
    codes = summary["exit_codes"]
    assert len(codes) == 13
    stalled = summary["teardown_stalled"]
    assert set(stalled) <= set(codes)
    assert all(code == 0 for name, code in codes.items() if name not in stalled), codes


def test_bag_is_split_into_complete_rosbag2_folders(run: dict[str, Any]) -> None:
    assert len(run["splits"]) >= 2
    for path in run["splits"]:
        assert (path.parent / "metadata.yaml").is_file()


def test_recorded_counts_per_topic(run: dict[str, Any]) -> None:
    messages = run["messages"]
    interrogations = messages["/sim/interrogations"]
    ranges = messages["/lbl/ranges"]
    # One ping per 4 s window from the first step to the last, inclusive, but for the window
    # at the very first step: a node pings once a second sentence has confirmed GPS time.
    assert len(interrogations) == int(MINUTES * 60 / SLOT_S)
    assert min(stamp(i) for i in interrogations) == START_S + SLOT_S
    # Every ping whose window ended within the run has exactly one measurement.
    closed = [i for i in interrogations if stamp(i) + SLOT_S <= END_S]
    assert sorted((r.node_id, stamp(r)) for r in ranges) == sorted(
        (i.node_id, stamp(i)) for i in closed
    )
    assert len(messages["/sim/glider/truth"]) == int(MINUTES * 60 / CHANNEL.truth_interval_s) + 1
    attitude_count = int(MINUTES * 60 / CHANNEL.attitude_interval_s) + 1
    assert len(messages["/lbl/glider/attitude"]) == attitude_count
    valid = [r for r in ranges if r.valid]
    assert len(messages["/sim/glider/replies"]) >= len(valid)
    poses = len(messages["/lbl/pose"])
    assert poses > len(valid) // 2
    assert len(messages["/lbl/odometry"]) == poses == len(messages["/lbl/current"])
    names = Counter(s.name for d in messages["/diagnostics"] for s in d.status)
    for node_id in (1, 2, 3):
        assert names[f"ranging_{node_id}: schedule"] == sum(r.node_id == node_id for r in ranges)
    assert names["estimator: track filter"] >= 1
    devices = ["recorder: recording", "glider: simulated glider"]
    devices += [f"gps_emulator_{i}: emulated GPS" for i in (1, 2, 3)]
    devices += [f"deck_box_emulator_{i}: emulated deck box" for i in (1, 2, 3)]
    assert all(names[name] >= 0.9 * MINUTES * 6 for name in devices), names  # >= 1 in 10 s


def test_pings_at_window_starts_and_never_two_nodes_in_a_window(run: dict[str, Any]) -> None:
    assert_pings_in_their_windows(run["messages"], START_S)


def test_rtts_match_the_true_geometry(run: dict[str, Any]) -> None:
    messages = run["messages"]
    truth = sorted(messages["/sim/glider/truth"], key=stamp)
    t = np.array([stamp(m) for m in truth])
    track = np.array([(m.north_m, m.east_m, m.depth_m) for m in truth])
    replies = messages["/sim/glider/replies"]
    profile = DAY.sound_speed()  # the channel's: the day's cast, harmonic mean along the path
    checked = multipath = 0
    for r in (r for r in messages["/lbl/ranges"] if r.valid):
        ping_s = stamp(r)
        (reply,) = [
            x for x in replies if x.node_id == r.node_id and abs(stamp(x) - ping_s - r.rtt_s) < 1e-3
        ]
        node = np.array([r.north_m, r.east_m, r.transponder_depth_m])
        heard_s = ping_s + r.rtt_s / 2.0
        for _ in range(5):  # the glider where it heard the ping
            glider = np.array([np.interp(heard_s, t, track[:, k]) for k in range(3)])
            speed = profile.effective_speed_mps(float(node[2]), float(glider[2]))
            heard_s = ping_s + float(np.linalg.norm(glider - node)) / speed
        geometry_s = 2.0 * float(np.linalg.norm(glider - node)) / speed + CHANNEL.tat_s
        if reply.is_multipath:
            multipath += 1
            assert r.rtt_s > geometry_s - RTT_TOLERANCE_S
        else:
            checked += 1
            assert abs(r.rtt_s - geometry_s) < RTT_TOLERANCE_S, (r, geometry_s)
    assert checked > 100
    assert multipath == sum(x.is_multipath for x in replies)


def test_estimator_within_three_sigma_of_truth_after_convergence(run: dict[str, Any]) -> None:
    messages = run["messages"]
    poses = sorted(messages["/lbl/pose"], key=stamp)
    converged = [p for p in poses if stamp(p) >= stamp(poses[0]) + CONVERGED_AFTER_S]
    distances = pose_mahalanobis(converged, messages["/sim/glider/truth"])
    assert len(distances) > 50
    assert np.mean(distances <= MAHALANOBIS_3SIGMA) >= 0.95, sorted(distances)[-10:]


def test_latency_and_cpu_are_measured(run: dict[str, Any]) -> None:
    summary = run["summary"]
    assert all(cpu is not None and cpu > 0 for cpu in summary["cpu_s"].values())
    out: Path = run["out"]
    replies = [
        event
        for event in read_events(out / "logs/deck_box_emulator_1.events.jsonl")
        if isinstance(event, Trace) and event.what == "reply"
    ]
    poses = [
        event
        for event in read_events(out / "logs/estimator.events.jsonl")
        if isinstance(event, Trace) and event.what == "pose"
    ]
    assert replies and poses
    replied = {(event.node, event.ping_ns): event.wall_ns for event in replies}
    latencies_ns = [
        event.wall_ns - replied[(event.node, event.ping_ns)]
        for event in poses
        if (event.node, event.ping_ns) in replied and event.wall_ns is not None
    ]
    assert latencies_ns and all(ns is not None and ns > 0 for ns in latencies_ns)


def test_every_node_ran_the_configuration_of_the_day(run: dict[str, Any]) -> None:
    """What the launcher wrote for each node is what the day gives (harness/day.py), the ranging
    nodes on the ptys the emulators printed; the estimator on the day's cast."""
    out: Path = run["out"]
    written, ptys = written_configs(out)
    configs = node_configs(DAY, multi_process_settings(DAY), out)
    for name, spec in process_specs(configs, out, ptys=ptys).items():
        assert written[name] == config_to_mapping(spec.config), name
        if spec.stepped is not None:
            assert written[f"stepped_{name}"] == config_to_mapping(spec.stepped), name
    assert written["estimator_config"] == configs.estimator_mapping
    assert FieldDay.from_mapping(written["field_day"]) == DAY
    assert {m.transponder_depth_m for m in run["messages"]["/lbl/ranges"]} == {20.0}
