"""lbl smooth: CSV outputs and a bag of the smoothed track that an independent decoder reads."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lbl_nodes.bagfiles.configs import ESTIMATOR, config_document, load_entry
from lbl_nodes.bagfiles.smooth import SMOOTHED_BAG, main, smooth_bag
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, serialize, write_bag
from lbl_nodes.cli import main as lbl_main
from lbl_nodes.topics import TOPICS


@pytest.mark.slow
def test_smooth_writes_csv_and_a_bag_of_the_smoothed_track(tmp_path: Path, day_bag: Path) -> None:
    out = tmp_path / "smoothed"
    result = smooth_bag(day_bag, out)
    epochs = len(result.smoothed.time_s)
    with (out / "smoothed.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == epochs > 200
    summary = json.loads((out / "summary.json").read_text())
    assert summary["truth"]["rmse_smoother_m"] < summary["truth"]["rmse_filter_m"] < 5.0
    assert summary["node_rejections"]["no_response"] == summary["no_response"]

    (mcap_file,) = (out / SMOOTHED_BAG).glob("*.mcap")
    with mcap_file.open("rb") as stream:  # mcap-ros2-support's decoder, not rosbags
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(c.topic, msg) for _, c, _, msg in reader.iter_decoded_messages()]
    poses = [msg for topic, msg in decoded if topic == "/lbl/smoothed/pose"]
    paths = [msg for topic, msg in decoded if topic == "/lbl/smoothed/path"]
    assert len(poses) == epochs and len(paths) == 1 and len(paths[0].poses) == epochs
    x = result.smoothed.x
    for k in (0, epochs // 2, epochs - 1):
        pose = poses[k]
        assert pose.header.frame_id == "map"
        stamp = pose.header.stamp.sec + pose.header.stamp.nanosec * 1e-9
        assert stamp == pytest.approx(result.smoothed.time_s[k], abs=1e-6)
        position, q = pose.pose.pose.position, pose.pose.pose.orientation
        assert (position.x, position.y) == pytest.approx((x[k, 1], x[k, 0]))  # ENU: x east
        assert position.z < 0.0  # z = −depth
        yaw = 2.0 * math.atan2(q.z, q.w)
        assert math.cos(yaw - (math.pi / 2 - x[k, 2])) == pytest.approx(1.0)
        covariance = np.reshape(pose.pose.covariance, (6, 6))
        assert covariance[0, 0] == pytest.approx(result.smoothed.P[k, 1, 1])
        assert covariance[1, 1] == pytest.approx(result.smoothed.P[k, 0, 0])
        assert float(rows[k]["north_m"]) == pytest.approx(x[k, 0], rel=1e-8)


def test_cli_smooth_and_its_errors(
    tmp_path: Path, day_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert lbl_main(["smooth", str(day_bag), "--out", str(out)]) == 0
    assert "RMSE EKF" in capsys.readouterr().out
    assert main([str(day_bag), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main([str(tmp_path / "no_bag"), "--out", str(tmp_path / "x")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_three_laptops_bags_smooth_to_the_one_days_track(
    tmp_path: Path, day_bag: Path, laptop_bags: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    alone = smooth_bag(day_bag, tmp_path / "alone")
    assert main([*map(str, laptop_bags), "--out", str(tmp_path / "together")]) == 0
    assert "estimator configuration: defaults" in capsys.readouterr().out
    summary = json.loads((tmp_path / "together" / "summary.json").read_text())
    assert summary["bags"] == [str(bag) for bag in laptop_bags]
    together = np.loadtxt(tmp_path / "together" / "smoothed.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(together[:, 1:3], alone.smoothed.x[:, :2])


def _bag_with_configs(
    folder: Path, messages: list[tuple[str, int, bytes]], texts: list[str]
) -> Path:
    """A bag of ``messages`` with ``texts`` on /lbl/config (as the recorder stores them)."""
    string = lbl_typestore().types["std_msgs/msg/String"]
    configs = [(TOPICS["config"], messages[0][1], serialize(string(data=t))) for t in texts]
    together = [*configs, *messages]
    topics = {topic: TopicSpec(TOPIC_TYPES[topic]) for topic, _, _ in together}
    write_bag(folder, topics, together)
    return folder


@pytest.mark.slow
def test_the_bags_estimator_configuration_is_used_unless_config_is_given(
    tmp_path: Path, day_topic_messages: list[tuple[str, int, bytes]]
) -> None:
    (tmp_path / "day.yaml").write_text("sound_speed:\n  constant_mps: 1490.0\ntat_s: 0.0205\n")
    name, text = load_entry(f"estimator {tmp_path / 'day.yaml'}")
    bag = _bag_with_configs(tmp_path / "bag", day_topic_messages, [text])
    recorded = smooth_bag(bag, tmp_path / "recorded").summary
    assert recorded["config_source"] == "recorded in the bag"
    assert recorded["config"]["sound_speed"]["constant_mps"] == 1490.0
    assert recorded["config"]["tat_s"] == 0.0205
    (tmp_path / "given.yaml").write_text("tat_s: 0.02\n")
    given = smooth_bag(bag, tmp_path / "given", tmp_path / "given.yaml").summary
    assert given["config_source"] == str(tmp_path / "given.yaml")
    assert given["config"]["sound_speed"]["constant_mps"] != 1490.0  # the default's
    assert name == "estimator"


@pytest.mark.slow
def test_a_bag_whose_configuration_is_removed_or_damaged(
    tmp_path: Path,
    day_topic_messages: list[tuple[str, int, bytes]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """No /lbl/config: the defaults, said so; a /lbl/config that is not a configuration (its
    CRC intact: written so, or edited) or one this version cannot use: one line asking for
    --config, and --config still works (a damaged chunk: see test_read, recover first)."""
    removed = _bag_with_configs(tmp_path / "removed", day_topic_messages, [])
    assert main([str(removed), "--out", str(tmp_path / "a")]) == 0
    assert "estimator configuration: defaults (none recorded in the bag)" in capsys.readouterr().out
    (tmp_path / "given.yaml").write_text("tat_s: 0.02\n")
    unusable = {
        "garbled": "name: estimator\nconfig: [1, 2\n",
        "not-a-document": "just text",
        "unknown-key": config_document(ESTIMATOR, {"no_such_key": 1}),
    }
    for label, text in unusable.items():
        bag = _bag_with_configs(tmp_path / label, day_topic_messages, [text])
        assert main([str(bag), "--out", str(tmp_path / f"{label}-out")]) == 2, label
        err = capsys.readouterr().err
        assert err.startswith("lbl smooth: ") and err.count("\n") == 1 and "--config" in err
        assert not (tmp_path / f"{label}-out").exists()
        given = ["--config", str(tmp_path / "given.yaml")]
        assert main([str(bag), "--out", str(tmp_path / f"{label}-given"), *given]) == 0, label
        assert f"estimator configuration: {tmp_path / 'given.yaml'}" in capsys.readouterr().out


def test_degenerate_geometry_is_one_warning_with_a_count(
    tmp_path: Path,
    day_topic_messages: list[tuple[str, int, bytes]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Every node at one place: each cycle's static fix fails the same way; lbl smooth says so
    once with the count (was one line per cycle), then its one error line."""
    store = lbl_typestore()
    moved = []
    for topic, log_ns, data in day_topic_messages:
        if topic != TOPICS["ranges"]:
            moved.append((topic, log_ns, data))
            continue
        message = store.deserialize_cdr(data, TOPIC_TYPES[topic])
        message.north_m, message.east_m = 500.0, 0.0
        moved.append((topic, log_ns, bytes(store.serialize_cdr(message, TOPIC_TYPES[topic]))))
    bag = tmp_path / "co-located"
    write_bag(bag, {t: TopicSpec(TOPIC_TYPES[t]) for t, _, _ in moved}, moved)
    status = main([str(bag), "--out", str(tmp_path / "out")])
    lines = capsys.readouterr().err.splitlines()
    assert "Traceback" not in "\n".join(lines)
    assert len(lines) <= 6, lines
    assert any("times, the first shown)" in line for line in lines), lines
    if status == 2:
        assert lines[-1].startswith("lbl smooth: ")


@pytest.mark.slow
def test_smooth_with_the_batch_smoother(
    tmp_path: Path, day_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``smoother.method: batch``: smoothed.csv and the smoothed bag hold the batch's track (not
    the RTS's; same epochs), filter.csv is the default run's, summary.json's smoother names the
    batch, and the printout calls the track's RMSE the batch's (seed 3: 0.79 m, RTS 0.77 m)."""
    default = smooth_bag(day_bag, tmp_path / "rts")
    (tmp_path / "batch.yaml").write_text("smoother:\n  method: batch\n")
    out = tmp_path / "batch"
    assert main([str(day_bag), "--out", str(out), "--config", str(tmp_path / "batch.yaml")]) == 0
    printed = capsys.readouterr().out
    assert ", batch " in printed and "RTS" not in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["smoother"]["method"] == "batch" and summary["smoother"]["converged"]
    assert summary["smoother"]["ranges"] == summary["ranges_used"]
    assert (out / "filter.csv").read_bytes() == (tmp_path / "rts" / "filter.csv").read_bytes()
    batch = np.loadtxt(out / "smoothed.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(batch[:, 0], default.smoothed.time_s)
    moved = np.hypot(*(batch[:, 1:3] - default.smoothed.x[:, :2]).T)
    assert np.mean(moved > 1e-3) > 0.9
    assert summary["truth"]["rmse_smoother_m"] < 1.1 * default.summary["truth"]["rmse_smoother_m"]
    (mcap_file,) = (out / SMOOTHED_BAG).glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        poses = [m for _, c, _, m in reader.iter_decoded_messages() if c.topic.endswith("pose")]
    east_north = [(p.pose.pose.position.x, p.pose.pose.position.y) for p in poses]
    np.testing.assert_allclose(east_north, batch[:, [2, 1]], rtol=1e-8)
