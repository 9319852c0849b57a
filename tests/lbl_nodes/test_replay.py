"""lbl replay on real DDS (loopback): a simulated day through the live estimator into a new bag."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lbl_estimator.config import load_config
from lbl_estimator.errors import OutputPathError
from lbl_estimator.pipeline import estimate
from lbl_estimator.types import StateIndex
from lbl_nodes.bagfiles.configs import load_entry
from lbl_nodes.bagfiles.read import iter_messages, open_bag, open_bags, read_day
from lbl_nodes.bagfiles.simulated import SimulatedDay, write_simulated_day
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, serialize, write_bag
from lbl_nodes.diagnostics import node_of
from lbl_nodes.params import EstimatorNodeConfig
from lbl_nodes.replay import ReplayError, ReplayResult, main, replay_bag
from lbl_nodes.topics import TOPICS
from tests.lbl_nodes.day_bag import day_bag_fixture

INPUTS = (TOPICS["ranges"], TOPICS["attitude"], TOPICS["truth"])


def raw_messages(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    """(log time ns, CDR bytes) of one topic of a bag, in log-time order."""
    with open_bag(bag) as readers:
        return [(log_ns, bytes(data)) for _, log_ns, data in iter_messages(readers, [topic])]


def decoded(bag: Path) -> dict[str, list[Any]]:
    """Every message of a bag, decoded with mcap-ros2-support (not rosbags), by topic."""
    by_topic: dict[str, list[Any]] = {}
    for mcap_file in sorted(bag.glob("*/*.mcap")):
        with mcap_file.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, message in reader.iter_decoded_messages(log_time_order=True):
                by_topic.setdefault(channel.topic, []).append(message)
    return by_topic


def pose_values(stamp: Any, pose: Any) -> tuple[float, ...]:
    """Stamp, position and orientation of a decoded pose (mcap-ros2 objects have no ==)."""
    p, q = pose.position, pose.orientation
    return (stamp.sec, stamp.nanosec, p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def changed_filter_yaml(path: Path) -> Path:
    """``path``, written with an estimator configuration that changes the filter's track (a
    heading variance of 1e-3 rad²)."""
    path.write_text(yaml.safe_dump({"noise": {"heading_variance_rad2": 1e-3}}))
    return path


def assert_filter_equal(out: Path, offline: Any) -> None:
    """The recorded poses and currents are the offline filter's, epoch for epoch."""
    day = read_day(out)
    assert day.pose is not None and day.current is not None
    x = offline.filter.x
    assert len(day.pose.time_s) == len(offline.filter.time_s)
    # Stamps go through integer nanoseconds: equal up to that rounding.
    np.testing.assert_allclose(day.pose.time_s, offline.filter.time_s, rtol=0, atol=1e-6)
    np.testing.assert_allclose(day.pose.north_m, x[:, StateIndex.NORTH], rtol=0, atol=1e-5)
    np.testing.assert_allclose(day.pose.east_m, x[:, StateIndex.EAST], rtol=0, atol=1e-5)
    heading_error = np.angle(np.exp(1j * (day.pose.heading_rad - x[:, StateIndex.HEADING])))
    np.testing.assert_allclose(heading_error, 0.0, rtol=0, atol=1e-5)
    north_current = x[:, StateIndex.CURRENT_NORTH]
    np.testing.assert_allclose(day.current.north_mps, north_current, rtol=0, atol=1e-5)


day_bag = day_bag_fixture(SimulatedDay(duration_s=1200.0, seed=4), "replay")


@pytest.fixture(scope="module")
def fast_replay(day_bag: Path) -> tuple[Path, ReplayResult]:
    out = day_bag.parent / "out"
    return out, replay_bag(day_bag, out, rate=0.0)


@pytest.mark.graph
def test_every_input_replayed_byte_for_byte(
    day_bag: Path, fast_replay: tuple[Path, ReplayResult]
) -> None:
    out, result = fast_replay
    (bag,) = open_bags([day_bag])
    expected = dict(bag.counts)
    assert result.published == expected
    assert {topic: result.recorded[topic] for topic in INPUTS} == expected
    for topic in INPUTS:
        assert raw_messages(out, topic) == raw_messages(day_bag, topic), topic


@pytest.mark.graph
def test_fast_replay_gives_the_offline_filter(
    day_bag: Path, fast_replay: tuple[Path, ReplayResult]
) -> None:
    out, _ = fast_replay
    day = read_day(day_bag)
    offline = estimate(day.estimator_pings(), day.attitude, load_config())
    assert_filter_equal(out, offline)
    estimator_statuses = [
        status
        for array in decoded(out)[TOPICS["diagnostics"]]
        for status in array.status
        if node_of(status.name) == "estimator"
    ]
    values = {kv.key: kv.value for kv in estimator_statuses[-1].values}
    assert int(values["ranges_used"]) == offline.summary["ranges_used"]
    assert values["queued"] == "0"


@pytest.mark.graph
def test_track_and_nodes_decode_with_mcap_ros2(fast_replay: tuple[Path, ReplayResult]) -> None:
    out, result = fast_replay
    messages = decoded(out)
    poses, tracks = messages[TOPICS["pose"]], messages[TOPICS["track"]]
    config = EstimatorNodeConfig()
    assert len(tracks) == result.recorded[TOPICS["track"]] > 1
    assert len(tracks) == len(poses) // config.track_every + (len(poses) % config.track_every > 0)
    last_track, last_pose = tracks[-1], poses[-1]
    assert last_track.header.frame_id == last_pose.header.frame_id == "map"
    assert len(last_track.poses) == len(tracks)  # fewer than track_length here
    newest = last_track.poses[-1]
    assert pose_values(newest.header.stamp, newest.pose) == pose_values(
        last_pose.header.stamp, last_pose.pose.pose
    )
    first, joined = last_track.poses[0], poses[config.track_every - 1]
    assert pose_values(first.header.stamp, first.pose) == pose_values(
        joined.header.stamp, joined.pose.pose
    )
    ranges = messages[TOPICS["ranges"]]
    latest = {r.node_id: r for r in ranges}  # positions of each node's last ping
    nodes = messages[TOPICS["nodes"]][-1]
    assert len(nodes.poses) == len(latest) == 3
    for pose, node_id in zip(nodes.poses, sorted(latest), strict=True):
        ping = latest[node_id]
        position = (pose.position.x, pose.position.y, pose.position.z)
        assert position == pytest.approx((ping.east_m, ping.north_m, -ping.transponder_depth_m))


@pytest.mark.graph
def test_paced_replay_keeps_the_rate(tmp_path: Path) -> None:
    bag, out = tmp_path / "day", tmp_path / "out"
    write_simulated_day(bag, SimulatedDay(duration_s=300.0, seed=5))
    rate = 200.0
    result = replay_bag(bag, out, rate=rate)
    assert result.span_s > 250.0
    assert result.wall_s >= result.span_s / rate
    assert result.published == {t: result.recorded[t] for t in result.published}
    assert raw_messages(out, TOPICS["ranges"]) == raw_messages(bag, TOPICS["ranges"])


@pytest.mark.graph
def test_cli_replays_with_new_estimator_settings(
    day_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    estimator_yaml = changed_filter_yaml(tmp_path / "filter.yaml")
    node_yaml = tmp_path / "estimator.yaml"
    node_yaml.write_text(yaml.safe_dump({"estimator_config": str(estimator_yaml)}))
    out = tmp_path / "out"
    assert main([str(day_bag), "--out", str(out), "--rate", "0", "--config", str(node_yaml)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    day = read_day(day_bag)
    changed = estimate(day.estimator_pings(), day.attitude, load_config(estimator_yaml))
    default = estimate(day.estimator_pings(), day.attitude, load_config())
    assert not np.allclose(changed.filter.x[-1], default.filter.x[-1], rtol=0, atol=1e-3)
    assert_filter_equal(out, changed)


@pytest.mark.graph
def test_replay_uses_the_estimator_configuration_recorded_in_the_bag(
    day_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without --config the bag's own estimator configuration (as lbl smooth); --config wins."""
    recorded_yaml = changed_filter_yaml(tmp_path / "day.yaml")
    _, text = load_entry(f"estimator {recorded_yaml}")
    with open_bag(day_bag) as files:
        messages = [(c.topic, t, bytes(d)) for c, t, d in iter_messages(files)]
    string = lbl_typestore().types["std_msgs/msg/String"]
    together = [(TOPICS["config"], messages[0][1], serialize(string(data=text))), *messages]
    bag = tmp_path / "bag"
    write_bag(bag, {topic: TopicSpec(TOPIC_TYPES[topic]) for topic, _, _ in together}, together)
    day = read_day(bag)
    for config, says, used in (
        ([], "recorded in the bag", load_config(recorded_yaml)),
        (["--config", str(tmp_path / "node.yaml")], "defaults", load_config()),
    ):
        (tmp_path / "node.yaml").write_text("latency_s: 8.0\n")
        out = tmp_path / f"out{len(config)}"
        assert main([str(bag), "--out", str(out), "--rate", "0", *config]) == 0
        assert f"estimator configuration: {says}" in capsys.readouterr().out
        assert_filter_equal(out, estimate(day.estimator_pings(), day.attitude, used))


def test_cli_refuses_bad_arguments(
    day_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "no such file" in capsys.readouterr().err
    for rate in ("-1", "nan"):
        with pytest.raises(SystemExit) as info:
            main([str(day_bag), "--out", str(tmp_path / "o"), "--rate", rate])
        assert info.value.code == 2
    (tmp_path / "notes.txt").write_text("mine")  # OUT holds what lbl replay did not write
    assert main([str(day_bag), "--out", str(tmp_path), "--force"]) == 2
    assert "not written by lbl replay" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(json.dumps({"latency_s": 0}))
    assert main([str(day_bag), "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    assert "latency_s" in capsys.readouterr().err
    with pytest.raises(OutputPathError, match="not written by lbl replay"):
        replay_bag(day_bag, tmp_path)
    with pytest.raises(ReplayError, match="rate"):
        replay_bag(day_bag, tmp_path / "o", rate=math.inf)


@pytest.mark.graph
def test_two_laptops_bags_replay_as_the_one_day(
    tmp_path: Path, day_bag: Path, fast_replay: tuple[Path, ReplayResult]
) -> None:
    """The day split over two bags (node 1 with the attitude and truth; nodes 2 and 3), and the
    ranges of node 2 recorded by both laptops: the replay is the one day's, each message once."""
    ranges_type = TOPIC_TYPES[TOPICS["ranges"]]
    with open_bag(day_bag) as files:
        messages = [(c.topic, t, d) for c, t, d in iter_messages(files)]
    node = {
        d: lbl_typestore().deserialize_cdr(d, ranges_type).node_id
        for topic, _, d in messages
        if topic == TOPICS["ranges"]
    }
    first = [m for m in messages if node.get(m[2], 1) in (1, 2)]
    second = [m for m in messages if node.get(m[2], 1) in (2, 3) and m[0] == TOPICS["ranges"]]
    for name, own in (("laptop1", first), ("laptop2", second)):
        write_bag(tmp_path / name, {t: TopicSpec(TOPIC_TYPES[t]) for t, _, _ in own}, own)
    result = replay_bag([tmp_path / "laptop1", tmp_path / "laptop2"], tmp_path / "out", rate=0.0)
    assert result.published == fast_replay[1].published
    assert raw_messages(tmp_path / "out", TOPICS["ranges"]) == raw_messages(
        day_bag, TOPICS["ranges"]
    )
