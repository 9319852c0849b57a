"""Node configuration: declared once (lbl_estimator.config's helper), the shipped YAML files are
the declarations rendered, every key survives YAML and ROS parameters, validation names keys."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml

from lbl_estimator.errors import ConfigError
from lbl_nodes import params
from lbl_nodes.runtime import declare_config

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
#: The parameters every rclpy node declares itself.
RCLPY_OWN_PARAMETERS = {"use_sim_time", "start_type_description_service"}
CLASSES = sorted(set(CONFIG_FILES.values()), key=lambda cls: cls.__name__)


def _candidates(value: Any) -> list[Any]:
    """Values other than ``value`` of its type, to try in turn."""
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, int):
        return [value + 1, value - 1]
    if isinstance(value, float):
        return [value + 0.25, value * 0.5, value - 0.25, 1.0]
    if isinstance(value, tuple):
        return [("/x lbl_msgs/msg/X",), ("a",)]
    return {"native": ["ds7000"], "profile": []}.get(value, [f"{value}x"])


def _each_key_changed(cls: type) -> Iterator[tuple[str, Any]]:
    """(key, a valid config of ``cls`` differing from the defaults in that key only)."""
    default = cls()
    for key in params.config_to_mapping(default):
        for candidate in _candidates(getattr(default, key)):
            try:
                yield key, dataclasses.replace(default, **{key: candidate})
                break
            except ConfigError:
                continue


def _changed_keys(cls: type) -> set[str]:
    return {key for key, _ in _each_key_changed(cls)}


@pytest.mark.parametrize("cls", CLASSES, ids=lambda cls: cls.__name__)
def test_every_key_survives_a_yaml_file(cls: type, tmp_path: Path) -> None:
    """A key dropped between the dataclass, its plain data and the file reader fails here."""
    keys = set(params.field_help(cls))
    assert _changed_keys(cls) >= keys - {"trajectory"}  # seaglider needs files: tested below
    for key, config in _each_key_changed(cls):
        path = tmp_path / f"{key}.yaml"
        path.write_text(yaml.safe_dump(params.config_to_mapping(config)), encoding="utf-8")
        loaded = params.load_node_config(cls, path)
        assert loaded == config, key
        assert getattr(loaded, key) != getattr(cls(), key), key


@pytest.mark.graph
def test_every_key_survives_the_ros_parameters() -> None:
    """declare_config: one parameter per key, with its description; a key dropped on the way
    from the dataclass to the parameters and back fails here."""
    rclpy.init()
    try:
        for cls in CLASSES:
            for key, config in _each_key_changed(cls):
                node = rclpy.create_node(f"params_{key}")
                try:
                    assert declare_config(node, config) == config, f"{cls.__name__}.{key}"
                    declared = set(node.get_parameters_by_prefix("")) - RCLPY_OWN_PARAMETERS
                    assert declared == set(params.field_help(cls)), cls.__name__
                    descriptor = node.describe_parameter(key)
                    assert descriptor.description == params.field_help(cls)[key]
                finally:
                    node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.parametrize(("name", "cls"), CONFIG_FILES.items(), ids=list(CONFIG_FILES))
def test_shipped_yaml_is_the_declarations_rendered(name: str, cls: type) -> None:
    path = params.CONFIG_DIR / name
    text = path.read_text(encoding="utf-8")
    opening = text.split("\n\n", 1)[0]  # the file's own comment, above the first key's
    header = "\n".join(line.removeprefix("#").removeprefix(" ") for line in opening.splitlines())
    assert text == params.render_node_yaml(cls, header)
    assert params.load_node_config(cls, path) == cls()
    assert all(params.field_help(cls).values())


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "node2.yaml"
    path.write_text("node_id: 2\nslot_index: 1\ndeck_box_url: /dev/ttyS3\n", encoding="utf-8")
    config = params.load_node_config(params.RangingNodeConfig, path)
    assert (config.node_id, config.slot_index, config.deck_box_url) == (2, 1, "/dev/ttyS3")
    assert config.slot_length_s == 4.0


def test_int_accepted_for_float_but_not_bool_for_int() -> None:
    config = params.config_from_mapping(params.RangingNodeConfig, {"holdover_s": 20})
    assert config.holdover_s == 20.0 and isinstance(config.holdover_s, float)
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
        (params.GliderNodeConfig, {"trajectory": "seaglider"}, "glider_files"),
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


def test_a_bad_file_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("- a list\n", encoding="utf-8")
    with pytest.raises(ConfigError):
        params.load_node_config(params.RecorderConfig, path)
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot open"):
        params.load_node_config(params.RecorderConfig, tmp_path / "missing.yaml")
    path.write_text("split_minutes: 5.0\nqueue_depth: -3\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        params.load_node_config(params.RecorderConfig, path)
    assert (info.value.path, info.value.line, info.value.key) == (str(path), 2, "queue_depth")


@pytest.mark.parametrize(
    ("content", "found"),
    [
        (b"node_id: 3\n\xff\xfe", "byte 11: not UTF-8"),
        (b"node_id: &n 3\ndeck_box_threshold: *n\n", "line 2: alias *n refused"),
        (b"node_id: " + b"9" * 400 + b"\n", "line 1, key 'node_id': must be in [1, 255], got an"),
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
