"""Node configuration: the shipped YAML files agree with the dataclasses; validation names keys."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from lbl_estimator.errors import ConfigError
from lbl_nodes import params

CONFIG_FILES = {
    "ranging.yaml": params.RangingNodeConfig,
    "gps_emulator.yaml": params.GpsEmulatorConfig,
    "deck_box_emulator.yaml": params.DeckBoxEmulatorConfig,
    "glider.yaml": params.GliderNodeConfig,
    "estimator.yaml": params.EstimatorNodeConfig,
    "recorder.yaml": params.RecorderConfig,
    "sim_clock.yaml": params.SimClockConfig,
    "stepped_ranging.yaml": params.SteppedRangingConfig,
}


@pytest.mark.parametrize(("name", "cls"), CONFIG_FILES.items(), ids=list(CONFIG_FILES))
def test_shipped_yaml_lists_every_key_with_its_default(name: str, cls: type) -> None:
    path = params.CONFIG_DIR / name
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert set(data) == {f.name for f in dataclasses.fields(cls)}
    assert params.load_node_config(cls, path) == cls()
    text = path.read_text(encoding="utf-8")
    for key, help_text in params.field_help(cls).items():
        assert help_text, key
        assert f"# {help_text}\n{key}:" in text


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "node2.yaml"
    path.write_text("node_id: 2\nslot_index: 1\ndeck_box_url: /dev/ttyS3\n", encoding="utf-8")
    config = params.load_node_config(params.RangingNodeConfig, path)
    assert (config.node_id, config.slot_index, config.deck_box_url) == (2, 1, "/dev/ttyS3")
    assert config.slot_length_s == 4.0


def test_int_accepted_for_float_but_not_bool_for_int() -> None:
    config = params.config_from_mapping(params.RangingNodeConfig, {"holdover_s": 20})
    assert config.holdover_s == 20.0
    with pytest.raises(ConfigError) as info:
        params.config_from_mapping(params.RangingNodeConfig, {"node_id": True})
    assert info.value.key == "node_id"


@pytest.mark.parametrize(
    ("cls", "values", "key"),
    [
        (params.RangingNodeConfig, {"nodeid": 1}, "nodeid"),
        (params.RangingNodeConfig, {"node_id": 0}, "node_id"),
        (params.RangingNodeConfig, {"slot_index": 3}, "slot_index"),
        (params.RangingNodeConfig, {"holdover_s": 1.0}, "holdover_s"),
        (params.RangingNodeConfig, {"deck_box_dialect": "ds9000"}, "deck_box_dialect"),
        (params.RangingNodeConfig, {"deck_box_lockout_s": 4.0}, "deck_box_lockout_s"),
        (params.RangingNodeConfig, {"slot_length_s": float("nan")}, "slot_length_s"),
        (params.RangingNodeConfig, {"gps_url": ""}, "gps_url"),
        (params.DeckBoxEmulatorConfig, {"listen_window_s": 0}, "listen_window_s"),
        (params.GpsEmulatorConfig, {"swing_period_s": -1}, "swing_period_s"),
        (params.GliderNodeConfig, {"trajectory": "seaglider"}, "eng_path"),
        (params.GliderNodeConfig, {"attitude_interval_s": 0}, "attitude_interval_s"),
        (params.EstimatorNodeConfig, {"latency_s": 0}, "latency_s"),
        (params.RecorderConfig, {"topics": ["/a"]}, "topics"),
        (params.RecorderConfig, {"topics": "/a b/msg/C"}, "topics"),
        (params.RecorderConfig, {"drain_quiet_s": 9.0}, "drain_quiet_s"),
        (params.SimClockConfig, {"participants": ["a", "a"]}, "participants"),
        (params.SteppedRangingConfig, {"ready_subscribers": 0}, "ready_subscribers"),
    ],
)
def test_invalid_values_name_the_key(cls: type, values: dict, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        params.config_from_mapping(cls, values)
    assert info.value.key == key


def test_unreadable_file_is_a_project_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("- a list\n", encoding="utf-8")
    with pytest.raises(ConfigError):
        params.load_node_config(params.RecorderConfig, path)
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot open"):
        params.load_node_config(params.RecorderConfig, tmp_path / "missing.yaml")


@pytest.mark.parametrize(
    ("content", "found"),
    [
        (b"node_id: 3\n\xff\xfe", "byte 11: not UTF-8"),
        (b"node_id: &n 3\ndeck_box_threshold: *n\n", "line 2: alias *n refused"),
        (b"node_id: " + b"9" * 400 + b"\n", "line 1: integer '9999"),
    ],
    ids=["binary", "alias", "huge-integer"],
)
def test_hostile_node_yaml_is_a_config_error_naming_file_and_line(
    tmp_path: Path, content: bytes, found: str
) -> None:
    path = tmp_path / "node.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as caught:
        params.load_node_config(params.RangingNodeConfig, path)
    assert str(caught.value).startswith(f"{path}, ") and found in str(caught.value)
