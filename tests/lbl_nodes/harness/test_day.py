"""One definition of a simulated day: ``lbl field-day``, ``lbl launch sim`` and ``--faults`` run
the same day and build the same node configurations from it.

The functions compared are the ones the three runs call: the command lines' ``day_of``,
:func:`lbl_nodes.harness.in_process.graph_configs` (``lbl field-day``) and
:func:`lbl_nodes.harness.launch.process_specs` (``lbl launch sim``, with the faults applied for
``--faults``). The graph and fault tests check that the real runs wrote those configurations.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml

from lbl_estimator.errors import ConfigError
from lbl_nodes.cli import field_day as field_day_cli
from lbl_nodes.cli import launch as launch_cli
from lbl_nodes.harness.day import IN_PROCESS, multi_process_settings, node_configs
from lbl_nodes.harness.faults import parse_faults
from lbl_nodes.harness.in_process import graph_configs
from lbl_nodes.harness.launch import process_specs
from lbl_nodes.params import config_to_mapping
from sim.scenario import PORT_SUSAN_CAST, PORT_SUSAN_TIDE, FieldDay, load_field_day

DAY = FieldDay(1800.0, seed=7)
#: Emulator name -> the pty it printed (the same stand-ins for every path).
PTYS = {
    f"{kind}_{i}": f"/dev/pts/{kind}{i}"
    for kind in ("gps_emulator", "deck_box_emulator")
    for i in (1, 2, 3)
}
#: The keys that RunSettings sets: how a run reports, records and delivers, not the day.
RUN_SETTING_KEYS = {
    "truth_interval_s",
    "diagnostics_period_s",
    "release_period_s",
    "split_minutes",
    "flush_seconds",
    "drain_quiet_s",
    "trace",
}
FAULTS = parse_faults(
    [
        {"at_min": 4.0, "fault": "gps_silent", "node": 3, "duration_s": 20},
        {"at_min": 4.5, "fault": "unplug_deck_box", "node": 2, "duration_s": 30},
        {"at_min": 6.5, "fault": "kill_recorder", "duration_s": 0},
    ]
)


def _mappings(configs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {name: config_to_mapping(config) for name, config in configs.items()}


def _launched(specs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {name: config_to_mapping(spec.config) for name, spec in specs.items()}


def test_the_three_command_lines_run_the_same_day(tmp_path: Path) -> None:
    field_day = field_day_cli._parser().parse_args(["--hours", "0.5", "--seed", "7", "--out", "x"])
    faults = field_day_cli._parser().parse_args(
        ["--hours", "0.5", "--seed", "7", "--out", "x", "--faults", "f.yaml"]
    )
    launch = launch_cli._parser().parse_args(["sim", "--minutes", "30", "--seed", "7"])
    assert field_day_cli.day_of(field_day) == field_day_cli.day_of(faults) == DAY
    assert launch_cli.day_of(launch) == DAY
    # --dives N is N dive cycles of the profile with --faults too (it was N x 60 min there).
    dives = field_day_cli._parser().parse_args(["--dives", "2", "--out", "x", "--faults", "f"])
    assert field_day_cli.day_of(dives).duration_s == 2 * DAY.dive_cycle_s() != 7200.0
    saved = tmp_path / "field_day.yaml"
    saved.write_text(yaml.safe_dump(DAY.to_mapping()), encoding="utf-8")
    from_file = launch_cli._parser().parse_args(["sim", "--day", str(saved)])
    assert launch_cli.day_of(from_file) == DAY


def test_in_process_and_multi_process_runs_build_the_same_configurations(tmp_path: Path) -> None:
    """With the same run settings, field-day's graph and launch sim's processes get equal
    configurations; launch sim's ranging nodes wait for two subscribers (the estimator and the
    recorder, each in its own process) before they join."""
    in_process = _mappings(graph_configs(node_configs(DAY, IN_PROCESS, tmp_path), PTYS))
    specs = process_specs(node_configs(DAY, IN_PROCESS, tmp_path), tmp_path, (), PTYS)
    launched = _launched(specs)
    assert (
        set(in_process)
        == set(launched)
        == {
            "recorder",
            "estimator",
            "glider",
            *PTYS,
            "ranging_1",
            "ranging_2",
            "ranging_3",
        }
    )
    assert in_process == launched
    stepped = {name: spec.stepped for name, spec in specs.items() if spec.stepped is not None}
    assert set(stepped) == {"ranging_1", "ranging_2", "ranging_3"}
    assert {config.ready_subscribers for config in stepped.values()} == {2}


def test_the_runs_differ_only_in_their_run_settings(tmp_path: Path) -> None:
    """Field-day's and launch sim's own settings change how often the nodes report and record,
    never the day: geometry, transponder depth, glider, seed, cast and tide are the same."""
    in_process = _mappings(graph_configs(node_configs(DAY, IN_PROCESS, tmp_path), PTYS))
    settings = multi_process_settings(DAY)
    launched = _launched(process_specs(node_configs(DAY, settings, tmp_path), tmp_path, (), PTYS))
    for name, mapping in in_process.items():
        differing = {k for k, v in mapping.items() if launched[name][k] != v}
        assert differing <= RUN_SETTING_KEYS, name
    anchors = {(m["anchor_north_m"], m["anchor_east_m"]) for n, m in launched.items() if "emu" in n}
    assert len(anchors) == 3
    spacing = {
        round(((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5, 6)
        for a in anchors
        for b in anchors
        if a != b
    }
    assert spacing == {DAY.node_spacing_m}
    depths = {
        m["transponder_depth_m"] for n, m in launched.items() if "ranging" in n or "deck" in n
    }
    assert depths == {20.0}
    estimator_file = Path(launched["estimator"]["estimator_config"])
    assert estimator_file == tmp_path / "config" / "estimator_config.yaml"
    assert node_configs(DAY, settings, tmp_path).estimator_mapping["sound_speed"][
        "depth_m"
    ] == list(PORT_SUSAN_CAST.depth_m)


def test_faults_change_only_what_the_fault_run_needs(tmp_path: Path) -> None:
    configs = node_configs(DAY, multi_process_settings(DAY), tmp_path)
    plain = _launched(process_specs(configs, tmp_path, (), PTYS))
    faulted = _launched(process_specs(configs, tmp_path, FAULTS, PTYS))
    changed = {
        name: {k for k, v in mapping.items() if plain[name][k] != v}
        for name, mapping in faulted.items()
    }
    assert {name: keys for name, keys in changed.items() if keys} == {
        "deck_box_emulator_1": {"pty_link"},
        "deck_box_emulator_2": {"pty_link", "faults"},
        "deck_box_emulator_3": {"pty_link"},
        "gps_emulator_3": {"faults"},
        "estimator": {"state_file"},
        "recorder": {"continue_splits", "split_minutes"},
    }


def test_a_day_round_trips_through_its_file(tmp_path: Path) -> None:
    day = dataclasses.replace(DAY, glider_files=("dive.eng",), glider_offset_s=12.0)
    path = tmp_path / "day.yaml"
    path.write_text(yaml.safe_dump(day.to_mapping()), encoding="utf-8")
    loaded = load_field_day(path)
    assert loaded == day
    assert loaded.tide == PORT_SUSAN_TIDE and loaded.cast == PORT_SUSAN_CAST


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"node_spacing": 1.0}, "day.node_spacing"),
        ({"seed": 1.5}, "day.seed"),
        ({"duration_s": "long"}, "day.duration_s"),
        ({"tide": {"amplitude_mps": 0.1, "direction_rad": 0.0, "colour": 1}}, "day.tide.colour"),
        ({"cast": {"depth_m": [0.0], "temperature_c": [10.0]}}, "day.cast"),
        ({"cast": {"depth_m": [0.0], "temperature_c": [10.0], "salinity_psu": ["x"]}}, "day.cast"),
    ],
)
def test_a_bad_day_file_names_the_key(change: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError) as caught:
        FieldDay.from_mapping({**DAY.to_mapping(), **change})
    assert str(caught.value.key).startswith(key)
