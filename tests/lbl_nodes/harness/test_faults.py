"""Faults: the schedule file, reconnect backoff, the ranging rules, and one fault-injected run.

The run is ``lbl launch sim --day DAY --faults FAULTS``, 9.5 minutes of the Port Susan day (the
glider 10 minutes into its dive at the start, as in test_graph) with every fault kind once,
after the estimator has converged (minutes 4 to 7.5), in separate processes on loopback DDS;
it is checked from the emulators' logs and the salvaged bag
(:func:`lbl_nodes.harness.faults.analyse_run`) and the table is printed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from lbl_estimator.constants import DEFAULT_SIM_START_S
from lbl_estimator.errors import ConfigError
from lbl_nodes.devices.ranging_schedule import (
    GpsTime,
    NodePosition,
    ScheduleConfig,
    SendPing,
    Tick,
    initial_state,
    step,
)
from lbl_nodes.devices.reconnect import Backoff, attempt_due, failed, lost
from lbl_nodes.harness.day import multi_process_settings, node_configs
from lbl_nodes.harness.faults import (
    analyse_run,
    device_fault_entries,
    format_table,
    load_faults,
    parse_faults,
)
from lbl_nodes.harness.launch import process_specs
from lbl_nodes.nodes.simulated.faults import FaultKind, active_fault, parse_device_faults
from lbl_nodes.params import CONFIG_DIR, config_to_mapping
from sim.scenario import FieldDay
from tests.lbl_nodes.harness.recorded import (
    MAHALANOBIS_3SIGMA,
    decoded,
    pose_mahalanobis,
    stamp,
    written_configs,
)

MINUTES = 9.5
DAY = FieldDay(MINUTES * 60.0, seed=0, glider_offset_s=600.0, glider_live_attitude=True)
FAULTS = [
    {"at_min": 4.0, "fault": "gps_silent", "node": 3, "duration_s": 20},
    {"at_min": 4.5, "fault": "unplug_deck_box", "node": 2, "duration_s": 30},
    {"at_min": 5.5, "fault": "kill_ranging_node", "node": 1, "duration_s": 15},
    {"at_min": 6.0, "fault": "gps_time_jump", "node": 3, "duration_s": 20, "jump_s": -3600},
    {"at_min": 6.5, "fault": "kill_recorder", "duration_s": 0},
    {"at_min": 7.0, "fault": "gps_fix_lost", "node": 2, "duration_s": 30},
    {"at_min": 7.5, "fault": "restart_estimator", "duration_s": 0},
]
RECOVERED_AFTER_S = DEFAULT_SIM_START_S + 8.0 * 60  # 30 s after the estimator's restart
SPLIT_S = 60.0  # the fault run records one-minute splits
POSITION = NodePosition(48.15, -122.42, 0.0, 0.0)


# -- the schedule file -----------------------------------------------------------------------------
def test_faults_file_defaults_and_order() -> None:
    faults = parse_faults(
        [
            {"at_min": 2, "fault": "kill_recorder"},
            {"at_min": 1, "fault": "unplug_deck_box", "node": 2, "duration_s": 30},
        ]
    )
    assert [f.kind for f in faults] == [FaultKind.UNPLUG_DECK_BOX, FaultKind.KILL_RECORDER]
    assert faults[0].at_s == 60.0 and faults[0].duration_s == 30.0 and faults[0].node == 2
    assert faults[1].duration_s == 0.0 and faults[1].node == 0 and faults[1].process == "recorder"


@pytest.mark.parametrize(
    ("entry", "where"),
    [
        ({"at_min": 1, "fault": "meteor"}, "faults[0].fault"),
        ({"at_min": 1, "fault": "unplug_deck_box", "node": 4}, "faults[0].node"),
        ({"at_min": 1, "fault": "kill_ranging_node"}, "faults[0].node"),
        ({"at_min": 1, "fault": "kill_recorder", "colour": 1}, "faults[0].colour"),
        ({"at_min": "soon", "fault": "kill_recorder"}, "faults[0].at_min"),
        ({"at_min": 1, "fault": "gps_time_jump", "node": 1, "jump_s": 0}, "faults[0].jump_s"),
    ],
)
def test_faults_file_errors_name_the_entry(entry: dict[str, Any], where: str) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_faults([entry])
    assert caught.value.args[0].startswith(where) or where in str(caught.value)


def test_example_faults_file_loads_every_kind() -> None:
    faults = load_faults(CONFIG_DIR / "faults.yaml")
    assert {f.kind for f in faults} == set(FaultKind)


def test_device_fault_entries_round_trip_and_activity() -> None:
    faults = parse_faults(
        [{"at_min": 1, "fault": "gps_time_jump", "node": 3, "duration_s": 20, "jump_s": -3600}]
    )
    entries = device_fault_entries(faults, 3, [FaultKind.GPS_TIME_JUMP], 1000.0)
    assert device_fault_entries(faults, 2, [FaultKind.GPS_TIME_JUMP], 1000.0) == ()
    (parsed,) = parse_device_faults(entries)
    assert (parsed.start_s, parsed.end_s, parsed.jump_s) == (1060.0, 1080.0, -3600.0)
    assert active_fault([parsed], FaultKind.GPS_TIME_JUMP, 1060.0) == parsed
    assert active_fault([parsed], FaultKind.GPS_TIME_JUMP, 1080.0) is None
    assert active_fault([parsed], FaultKind.GPS_SILENT, 1070.0) is None


# -- reconnect backoff -----------------------------------------------------------------------------
def test_backoff_doubles_up_to_its_cap() -> None:
    policy = Backoff(first_s=1.0, factor=2.0, max_s=5.0)
    outage = lost(policy, 100.0)
    assert not attempt_due(outage, 100.5) and attempt_due(outage, 101.0)
    tries = []
    for _ in range(5):
        now = outage.next_try_s
        tries.append(now)
        outage = failed(policy, outage, now)
    assert np.diff(tries).tolist() == [2.0, 4.0, 5.0, 5.0]
    assert outage.since_s == 100.0 and outage.failures == 5


def test_backoff_refuses_nonsense() -> None:
    with pytest.raises(ConfigError):
        Backoff(first_s=0.0)
    with pytest.raises(ConfigError):
        Backoff(first_s=10.0, max_s=5.0)


# -- the ranging rules under faults ----------------------------------------------------------------
CONFIG = ScheduleConfig(node_id=2, slot_index=1)  # windows at 4, 16, 28, ... s of each cycle


def _feed(state: Any, local_s: float, gps_s: float) -> tuple[Any, list[SendPing]]:
    state, actions = step(CONFIG, state, GpsTime(local_s, gps_s, POSITION))
    return state, [a for a in actions if isinstance(a, SendPing)]


def test_a_restarted_node_never_pings_a_window_it_did_not_see_start() -> None:
    """The first fresh sentence after a restart is 1 s into the window: no ping until the next."""
    state = initial_state()
    pings = []
    for second in range(5, 30):  # started during the window that began at 4 s
        state, sent = _feed(state, float(second), float(second))
        pings += [p.ping_time_s for p in sent]
    assert pings == [16.0, 28.0]


@pytest.mark.parametrize("jump_s", [3600.0, -3600.0, 8.0, -8.0])
def test_a_gps_time_jump_never_pings_a_wrong_window_or_twice(jump_s: float) -> None:
    """Sentences off by jump_s for 20 s: pings stay at true window starts (by the clock held)."""
    state = initial_state()
    pings = []
    for second in range(0, 120):
        jumped = 40 <= second < 60
        state, sent = _feed(state, float(second), second + (jump_s if jumped else 0.0))
        state, actions = step(CONFIG, state, Tick(second + 0.5))
        sent += [a for a in actions if isinstance(a, SendPing)]
        pings += [(second, p.ping_time_s, p.gps_time_degraded) for p in sent]
    assert state.counts.gps_time_jumps == 20
    for local_s, ping_s, _ in pings:  # true windows only: no ping outside one
        assert (local_s - 4) % 12 == 0 and ping_s == local_s
    # Each window at most once; the one starting on the first jumped sentence (40 s) may be
    # skipped (the sentence is not trusted and holdover starts only after gps_timeout_s).
    assert len({p[1] for p in pings}) == len(pings) >= 9
    assert {p[1] for p in pings} >= {4.0, 16.0, 28.0, 52.0, 64.0, 76.0, 88.0, 100.0, 112.0}
    assert all(degraded for local_s, _, degraded in pings if 40 <= local_s < 60)


# -- the fault-injected run ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("faults")
    faults_file = out.parent / "faults.yaml"
    faults_file.write_text(yaml.safe_dump(FAULTS), encoding="utf-8")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    day_file = out.parent / "day.yaml"
    day_file.write_text(yaml.safe_dump(DAY.to_mapping()), encoding="utf-8")
    command = [sys.executable, "-m", "lbl_nodes.cli", "launch", "sim", "--day", str(day_file)]
    command += ["--out", str(out), "--faults", str(faults_file)]
    completed = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=240, check=False
    )
    assert completed.returncode == 0, completed.stdout[-5000:] + completed.stderr[-5000:]
    report = analyse_run(out, DEFAULT_SIM_START_S, SPLIT_S)
    print("\n" + format_table(report))
    return {"out": out, "report": report}


@pytest.mark.graph
def test_every_fault_injected_and_survived(run: dict[str, Any]) -> None:
    outcomes = run["report"].outcomes
    assert {o.fault.kind for o in outcomes} == set(FaultKind)
    assert all(o.injected and o.survived for o in outcomes), format_table(run["report"])
    summary = json.loads((run["out"] / "summary.json").read_text())
    killed = [name for name in summary["exit_codes"] if ".killed" in name]
    assert sorted(killed) == ["estimator.killed1", "ranging_1.killed1", "recorder.killed1"]


@pytest.mark.graph
def test_every_ping_is_in_the_bag_or_lost_with_the_killed_recorder(run: dict[str, Any]) -> None:
    report = run["report"]
    assert report.unaccounted == ()
    lost = {o.fault.kind: o.pings_lost for o in report.outcomes if o.pings_lost}
    assert set(lost) <= {FaultKind.KILL_RECORDER, FaultKind.KILL_RANGING_NODE}
    assert report.pings_recorded + sum(lost.values()) == report.pings_sent
    assert report.pings_sent > 0.9 * MINUTES * 60 / 4.0  # nearly every window pinged
    unplugged = [o for o in report.outcomes if o.fault.kind is FaultKind.UNPLUG_DECK_BOX]
    assert unplugged and all(o.pings_lost == 0 for o in unplugged)


@pytest.mark.graph
def test_no_ping_outside_its_window_or_twice(run: dict[str, Any]) -> None:
    start_ns = round(DEFAULT_SIM_START_S * 1e9)
    violations = [(n, (t - start_ns) * 1e-9) for n, t in run["report"].window_violations]
    assert violations == []
    assert run["report"].double_pings == ()


@pytest.mark.graph
def test_deck_box_outage_flagged_and_estimator_recovered(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    intact = [
        p for p in sorted(out.glob("bag/split_*/*.mcap")) if (p.parent / "metadata.yaml").exists()
    ]
    messages = decoded(intact + sorted(out.glob("recovered/*/*.mcap")))  # killed: recovered/
    lost = [r for r in messages["/lbl/ranges"] if r.rejection_reason == "deck_box_lost"]
    assert lost and all(r.node_id == 2 and not r.valid for r in lost)
    recovered = [p for p in messages["/lbl/pose"] if stamp(p) > RECOVERED_AFTER_S]
    distances = pose_mahalanobis(recovered, messages["/sim/glider/truth"])
    assert len(distances) > 10
    assert np.mean(distances <= MAHALANOBIS_3SIGMA) >= 0.95, sorted(distances)[-5:]
    assert (out / "estimator_state.json").is_file()
    log = (out / "logs/estimator.log").read_text()
    assert "continuing from the state saved" in log


@pytest.mark.graph
def test_the_fault_run_ran_the_day_with_the_fault_changes_only(run: dict[str, Any]) -> None:
    out: Path = run["out"]
    written, ptys = written_configs(out)
    configs = node_configs(DAY, multi_process_settings(DAY), out)
    faulted = process_specs(configs, out, parse_faults(FAULTS), ptys)
    plain = process_specs(configs, out, (), ptys)
    changed = {}
    for name, spec in faulted.items():
        assert written[name] == config_to_mapping(spec.config), name
        before = config_to_mapping(plain[name].config)
        keys = {k for k, v in config_to_mapping(spec.config).items() if before[k] != v}
        if keys:
            changed[name] = keys
    devices = {f"deck_box_emulator_{i}": {"pty_link"} for i in (1, 3)}
    devices |= {"deck_box_emulator_2": {"pty_link", "faults"}}
    devices |= {"gps_emulator_2": {"faults"}, "gps_emulator_3": {"faults"}}
    assert changed == {
        **devices,
        "estimator": {"state_file"},
        "recorder": {"continue_splits", "split_minutes"},
    }
