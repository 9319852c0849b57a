"""Reading bags: counts, splits, the estimator's pose, and clear errors for bad bags."""

import dataclasses
import math
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin

from bench.fuzz.mcap import records
from lbl_estimator.types import Rejection
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import iter_messages, open_bag, read_day
from lbl_nodes.bagfiles.smooth import enu_pose
from lbl_nodes.bagfiles.smooth import main as smooth_main
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import BagWriter, TopicSpec, header, serialize, time_ns, write_bag
from lbl_nodes.devices.nmea import LocalTangentPlane
from lbl_nodes.replay import main as replay_main
from lbl_nodes.report.html import main as report_main
from lbl_nodes.topics import TOPICS


def _topics(*names: str) -> dict[str, TopicSpec]:
    return {TOPICS[name]: TopicSpec(TOPIC_TYPES[TOPICS[name]]) for name in names}


def test_reads_every_record_of_a_simulated_day(day_bag: Path) -> None:
    day = read_day(day_bag)
    assert (len(day.pings), len(day.attitude), len(day.truth.time_s)) == (300, 300, 300)
    times = [p.ping.time_s for p in day.pings]
    assert times == sorted(times)
    assert day.start_s == pytest.approx(1_279_216_800.0)
    no_response = [p for p in day.pings if not p.valid]
    assert no_response and all(p.ping.rtt_s is None for p in no_response)
    assert all(p.ping.rtt_s is not None and p.ping.rtt_s > 0 for p in day.pings if p.valid)
    assert day.node_rejections() == {Rejection.NO_RESPONSE.value: len(no_response)}
    assert len(day.estimator_pings()) == 300
    assert {p.ping.beacon_id for p in day.pings} == {1, 2, 3}
    assert day.attitude[0].pitch_rad is None and day.attitude[0].depth_m == pytest.approx(2.0)
    assert day.pose is None and day.current is None and day.duplicates_dropped == 0


def test_a_folder_of_splits_reads_as_one_bag(
    tmp_path: Path, day_topic_messages: list[tuple[str, int, bytes]]
) -> None:
    middle = day_topic_messages[len(day_topic_messages) // 2][1]
    topics = _topics("ranges", "attitude", "truth")
    write_bag(
        tmp_path / "rec" / "split_0000", topics, [m for m in day_topic_messages if m[1] < middle]
    )
    write_bag(
        tmp_path / "rec" / "split_0001", topics, [m for m in day_topic_messages if m[1] >= middle]
    )
    day = read_day(tmp_path / "rec")
    assert (len(day.pings), len(day.attitude), len(day.truth.time_s)) == (300, 300, 300)


def test_identical_records_recorded_twice_are_counted_once(
    tmp_path: Path, day_topic_messages: list[tuple[str, int, bytes]]
) -> None:
    ranges = [m for m in day_topic_messages if m[0] == TOPICS["ranges"]][:10]
    write_bag(tmp_path / "twice", _topics("ranges"), ranges + ranges)
    day = read_day(tmp_path / "twice")
    assert len(day.pings) == 10 and day.duplicates_dropped == 10


def test_estimator_pose_back_to_north_east_heading(tmp_path: Path) -> None:
    store = lbl_typestore()
    heading = np.radians([10.0, 100.0, 200.0, 350.0])
    messages = []
    for k, psi in enumerate(heading):
        x = np.array([100.0 + k, -50.0 - k, psi, 0.3, 0.0, 0.0])
        P = np.diag([4.0, 9.0, 0.01, 1e-4, 1e-4, 1e-4])
        msg = store.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=header(1000.0 + k, "map"), pose=enu_pose(x, P, 30.0)
        )
        messages.append((TOPICS["pose"], time_ns(1000.0 + k), serialize(msg)))
    write_bag(tmp_path / "pose", _topics("pose"), messages)
    pose = read_day(tmp_path / "pose").pose
    np.testing.assert_allclose(pose.north_m, [100.0, 101.0, 102.0, 103.0])
    np.testing.assert_allclose(pose.east_m, [-50.0, -51.0, -52.0, -53.0])
    np.testing.assert_allclose(np.cos(pose.heading_rad - heading), 1.0)
    np.testing.assert_allclose(pose.var_north_m2, 4.0)
    np.testing.assert_allclose(pose.var_east_m2, 9.0)


def test_a_graph_topic_with_another_type_is_refused(tmp_path: Path) -> None:
    store = lbl_typestore()
    text = serialize(store.types["std_msgs/msg/String"](data="hello"))
    spec = {TOPICS["ranges"]: TopicSpec("std_msgs/msg/String")}
    write_bag(tmp_path / "wrong", spec, [(TOPICS["ranges"], 1, text)])
    with pytest.raises(BagError, match="expected lbl_msgs/msg/RangeMeasurement"):
        read_day(tmp_path / "wrong")


def test_a_killed_recording_points_to_recover(tmp_path: Path, day_bag: Path) -> None:
    killed = tmp_path / "killed"
    shutil.copytree(day_bag, killed)
    (killed / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="lbl bag recover"):
        read_day(killed)


@pytest.mark.parametrize("make", ["missing", "empty_folder"])
def test_no_bag_is_a_clear_error(tmp_path: Path, make: str) -> None:
    path = tmp_path / "nothing"
    if make == "empty_folder":
        path.mkdir()
    with pytest.raises(BagError, match=r"no such file|not a bag"):
        read_day(path)


def test_nan_fields_become_none(tmp_path: Path) -> None:
    store = lbl_typestore()
    msg = store.types["lbl_msgs/msg/GliderAttitude"](
        header=header(5.0, "base_link"),
        depth_m=30.0,
        heading_rad=1.0,
        pitch_rad=-0.3,
        roll_rad=math.nan,
        turn_rate_rps=math.nan,
    )
    write_bag(tmp_path / "att", _topics("attitude"), [(TOPICS["attitude"], 5, serialize(msg))])
    (sample,) = read_day(tmp_path / "att").attitude
    assert sample.roll_rad is None and sample.turn_rate_rps is None
    assert sample.pitch_rad == pytest.approx(-0.3)


def _damaged(tmp_path: Path, day_bag: Path, how: str) -> Path:
    """A copy of the day's bag damaged as the issue found bags damaged (issue 12)."""
    bag = tmp_path / how
    shutil.copytree(day_bag, bag)
    (mcap,) = bag.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    (chunk,) = [r for r in records(bytes(data)) if r.opcode == 0x06]
    if how == "zstd-chunk":  # a compressed chunk whose bytes are damaged
        data = bytearray(_zstd_copy(tmp_path, day_bag))
        (chunk,) = [r for r in records(bytes(data)) if r.opcode == 0x06]
        data[chunk.end - 100 : chunk.end - 90] = bytes(10)
    elif how == "chunk-crc":
        data[chunk.offset + 500] ^= 0x01
    elif how == "huge-length":
        struct.pack_into("<Q", data, chunk.offset + 1, 2**63 + 5)
    elif how == "only-magic":
        data = data[:8]
    elif how == "summary-byte":
        data[-60] ^= 0x10
    mcap.write_bytes(bytes(data))
    return bag


def _zstd_copy(tmp_path: Path, day_bag: Path) -> bytes:
    writer = BagWriter(tmp_path / "zstd", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with open_bag(day_bag) as files, writer:
        connections = {}
        for channel, log_ns, data in iter_messages(files):
            if channel.topic not in connections:
                connections[channel.topic] = writer.add_connection(
                    channel.topic, channel.msgtype, typestore=lbl_typestore()
                )
            writer.write(connections[channel.topic], log_ns, data)
    (mcap,) = (tmp_path / "zstd").glob("*.mcap")
    return mcap.read_bytes()


DAMAGE = ["zstd-chunk", "chunk-crc", "huge-length", "only-magic", "summary-byte"]


@pytest.mark.parametrize("how", DAMAGE)
def test_a_damaged_bag_is_refused_in_one_line_pointing_at_recover(
    tmp_path: Path, day_bag: Path, how: str
) -> None:
    with pytest.raises(BagError) as info:
        read_day(_damaged(tmp_path, day_bag, how))
    message = str(info.value)
    assert "lbl bag recover" in message and "\n" not in message and len(message) < 250


@pytest.mark.parametrize("how", ["chunk-crc", "only-magic"])
def test_smooth_report_and_replay_say_a_bag_is_damaged_in_one_line(
    tmp_path: Path, day_bag: Path, how: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = str(_damaged(tmp_path, day_bag, how))
    for main, prog in ((smooth_main, "lbl smooth"), (report_main, "lbl report"),
                       (replay_main, "lbl replay")):  # fmt: skip
        assert main([bag, "--out", str(tmp_path / prog.split()[1])]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"{prog}: ") and err.count("\n") == 1 and "lbl bag recover" in err


# -- several bags of one day --------------------------------------------------------------------
def _relabelled(
    messages: list[tuple[str, int, bytes]], change: Any
) -> list[tuple[str, int, bytes]]:
    """The messages, the ranges re-serialized after ``change(message)``."""
    store = lbl_typestore()
    return [
        (topic, log_ns, data)
        if topic != TOPICS["ranges"]
        else (topic, log_ns, serialize(change(store.deserialize_cdr(data, TOPIC_TYPES[topic]))))
        for topic, log_ns, data in messages
    ]


def test_three_laptops_bags_read_as_the_one_day(day_bag: Path, laptop_bags: list[Path]) -> None:
    together = read_day(laptop_bags)
    alone = read_day(day_bag)
    assert together.pings == alone.pings and together.attitude == alone.attitude
    assert together.message_counts == alone.message_counts


def test_one_node_recorded_identically_by_two_laptops_is_kept_once(
    tmp_path: Path, day_topic_messages: list[tuple[str, int, bytes]], laptop_bags: list[Path]
) -> None:
    a, b, c = laptop_bags
    ranges_1 = [m for m in day_topic_messages if m[0] == TOPICS["ranges"]][::3]
    write_bag(tmp_path / "with_copy", _topics("ranges"), ranges_1 + _messages_of(b))
    day = read_day([a, tmp_path / "with_copy", c])
    assert day.duplicates_dropped == len(ranges_1) and len(day.pings) == 300


def _messages_of(bag: Path) -> list[tuple[str, int, bytes]]:
    with open_bag(bag) as files:
        return [(c.topic, t, d) for c, t, d in iter_messages(files)]


@pytest.mark.slow
def test_bags_that_do_not_belong_together_are_refused(
    tmp_path: Path, day_bag: Path, laptop_bags: list[Path]
) -> None:
    a, b, c = laptop_bags
    with pytest.raises(BagError, match="one bag twice"):
        read_day([a, b, a])
    two_as_node_2 = _relabelled(
        _messages_of(c), lambda m: dataclasses.replace(m, node_id=2)
    )  # laptop 3 configured as node 2 as well
    write_bag(tmp_path / "also_2", _topics("ranges"), two_as_node_2)
    with pytest.raises(BagError, match=r"two different pings of node 2 .* two nodes with one id"):
        read_day([a, b, tmp_path / "also_2"])
    elsewhere = LocalTangentPlane(48.2, -122.6)  # laptop 3 given another array origin
    moved = _relabelled(_messages_of(c), lambda m: dataclasses.replace(
        m, **dict(zip(("latitude_deg", "longitude_deg"),
                      elsewhere.to_lat_lon(m.north_m, m.east_m), strict=True))))  # fmt: skip
    write_bag(tmp_path / "moved", _topics("ranges"), moved)
    with pytest.raises(BagError, match="different origins"):
        read_day([a, b, tmp_path / "moved"])
    for name, shift_ns in (("next_day", 86_400 * 10**9), ("no_calendar", 2**62)):
        later = [(t, log_ns + shift_ns, d) for t, log_ns, d in _messages_of(c)]
        write_bag(tmp_path / name, _topics("ranges"), later)
        with pytest.raises(BagError, match="do not overlap in time"):
            read_day([a, b, tmp_path / name])
    with pytest.raises(BagError, match="one bag twice"):
        read_day([day_bag, day_bag.parent])  # a folder holding the bag, and the bag
