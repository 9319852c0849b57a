"""The field example configs of docs/field/ load, and the recorder refuses a used out_dir."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import rclpy

from lbl_estimator.errors import ConfigError
from lbl_nodes.bagfiles.configs import load_entry, parse_document
from lbl_nodes.nodes.recorder import RecorderNode
from lbl_nodes.params import RangingNodeConfig, RecorderConfig, load_node_config

FIELD = Path(__file__).parents[2] / "docs" / "field"


def test_field_ranging_config_is_node_2_on_by_id_ports() -> None:
    config = load_node_config(RangingNodeConfig, FIELD / "ranging_node2.yaml")
    assert (config.node_id, config.slot_index) == (2, 1)
    # The field node's configuration has nothing of the simulation (SteppedRangingConfig).
    assert not [f.name for f in dataclasses.fields(config) if f.name.startswith("sim")]
    assert config.deck_box_url.startswith("/dev/serial/by-id/")
    assert config.gps_url.startswith("/dev/serial/by-id/")
    assert (config.gps_baud, config.clock_tolerance_s) == (4800, 0.5)


def test_field_recorder_config_records_ranges_and_diagnostics(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    config = load_node_config(RecorderConfig, FIELD / "recorder_node2.yaml")
    assert [entry.split()[0] for entry in config.topics] == ["/lbl/ranges", "/diagnostics"]
    monkeypatch.chdir(FIELD)  # the recorder runs beside its YAML files, as docs/field.md says
    ((name, text),) = [load_entry(entry) for entry in config.configs]
    assert name == "ranging_2" and parse_document(text)[1]["node_id"] == 2


def test_recorder_refuses_an_out_dir_that_holds_a_recording(tmp_path: Path) -> None:
    (tmp_path / "split_0000").mkdir()
    rclpy.init()
    try:
        with pytest.raises(ConfigError, match="already holds a recording"):
            RecorderNode(RecorderConfig(out_dir=str(tmp_path)))
    finally:
        rclpy.try_shutdown()
