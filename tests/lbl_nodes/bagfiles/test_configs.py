"""/lbl/config: the day's configurations stored in its bags, and which one a command uses."""

from pathlib import Path

import pytest

from lbl_estimator.config import load_config
from lbl_estimator.errors import LblError
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.configs import (
    ESTIMATOR,
    config_document,
    estimator_config,
    load_entry,
    parse_document,
)


def test_the_estimator_configuration_is_stored_resolved_with_its_cast_inline(
    tmp_path: Path,
) -> None:
    (tmp_path / "cast.csv").write_text(
        "# a cast\ndepth_m,temperature_c,salinity_psu\n0,12.5,28.0\n20,10.1,29.5\n100,9.0,30.1\n"
    )
    (tmp_path / "estimator.yaml").write_text("sound_speed:\n  ctd_path: cast.csv\ntat_s: 0.021\n")
    name, text = load_entry(f"estimator {tmp_path / 'estimator.yaml'}")
    (tmp_path / "cast.csv").unlink()  # the bag does not need the file any more
    stored, mapping = parse_document(text)
    assert (stored, mapping["tat_s"], mapping["sound_speed"]["ctd_path"]) == (name, 0.021, None)
    assert mapping["sound_speed"]["depth_m"] == [0.0, 20.0, 100.0]
    assert set(mapping) == set(load_config().__dataclass_fields__)  # every key, defaults too
    config, source = estimator_config({ESTIMATOR: (text,)}, None)
    assert source == "recorded in the bag" and config.tat_s == 0.021
    assert config.sound_speed.salinity_psu == (28.0, 29.5, 30.1)


def test_other_configurations_are_kept_as_given(tmp_path: Path) -> None:
    (tmp_path / "node1.yaml").write_text("node_id: 1  # the first buoy\nslot_index: 0\n")
    _, text = load_entry(f"ranging_1 {tmp_path / 'node1.yaml'}")
    assert parse_document(text) == ("ranging_1", {"node_id": 1, "slot_index": 0})


@pytest.mark.parametrize(
    ("entry", "content", "match"),
    [
        ("estimator", None, "not a 'NAME PATH' entry"),
        ("ranging_1 {path}", "[1, 2]", "not a YAML mapping"),
        ("ranging_1 {path}", "a: &x [1]\nb: *x\n", "aliases"),
        ("ranging_1 {path}/missing.yaml", None, "cannot read"),
        ("estimator {path}", "tat_s: fast\n", "tat_s"),
    ],
)
def test_a_bad_entry_stops_the_recorder_with_one_line(
    tmp_path: Path, entry: str, content: str | None, match: str
) -> None:
    path = tmp_path / "config.yaml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(LblError, match=match):
        load_entry(entry.format(path=path if "missing" not in entry else tmp_path))


def test_which_estimator_configuration_a_day_uses(tmp_path: Path) -> None:
    fast = config_document(ESTIMATOR, {"sound_speed": {"constant_mps": 1500.0}})
    slow = config_document(ESTIMATOR, {"sound_speed": {"constant_mps": 1450.0}})
    assert estimator_config({}, None)[1].startswith("defaults")
    assert estimator_config({ESTIMATOR: (fast,)}, None)[0].sound_speed.constant_mps == 1500.0
    with pytest.raises(BagError, match=r"2 different estimator configurations.*--config"):
        estimator_config({ESTIMATOR: (fast, slow)}, None)
    (tmp_path / "c.yaml").write_text("tat_s: 0.03\n")
    config, source = estimator_config({ESTIMATOR: (fast, slow)}, tmp_path / "c.yaml")
    assert (config.tat_s, source) == (0.03, str(tmp_path / "c.yaml"))  # --config wins
    with pytest.raises(BagError, match=r"in the bag: .*'no_such_key'.*--config"):
        estimator_config({ESTIMATOR: (config_document(ESTIMATOR, {"no_such_key": 1}),)}, None)
    with pytest.raises(BagError, match=r"not a \{name, config\} document"):
        parse_document("just text")
