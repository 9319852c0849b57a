"""lbl bag recover / check: salvage cut and corrupt MCAP files; name what is wrong with a bag."""

import shutil
import sqlite3
import struct
from pathlib import Path

import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.recover import check_bag, main, recover_bag, scan_mcap
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, serialize, write_bag
from lbl_nodes.topics import TOPICS

Messages = list[tuple[str, int, bytes]]


def _mcap(bag: Path) -> Path:
    (file,) = bag.glob("*.mcap")
    return file


def _message_ends(data: bytes, messages: Messages) -> list[int]:
    """File offset just past each message's bytes (uncompressed chunks keep them in order)."""
    ends, position = [], 0
    for _, _, payload in messages:
        position = data.index(payload, position) + len(payload)
        ends.append(position)
    return ends


def _original(bag: Path) -> Messages:
    with Reader(bag) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


def test_a_whole_bag_scans_completely_and_checks_out(day_bag: Path) -> None:
    scan = scan_mcap(_mcap(day_bag))
    assert scan.complete and scan.problem is None and len(scan.messages) == 900
    result = check_bag(day_bag)
    assert result.counts == {TOPICS["ranges"]: 300, TOPICS["attitude"]: 300, TOPICS["truth"]: 300}


@pytest.mark.parametrize("fraction", [0.0004, 0.1, 0.37, 0.5, 0.8, 0.9999])
def test_recover_salvages_every_message_before_the_cut(
    tmp_path: Path, day_bag: Path, fraction: float
) -> None:
    data = _mcap(day_bag).read_bytes()
    original = _original(day_bag)
    in_file_order = [(t, d) for _, t, d in original]  # one chunk, written in time order
    cut = int(len(data) * fraction)
    expected = sum(end <= cut for end in _message_ends(data, original))
    broken = tmp_path / "cut.mcap"
    broken.write_bytes(data[:cut])
    if expected == 0:
        with pytest.raises(BagError, match="no readable message"):
            recover_bag(broken, tmp_path / "recovered")
        return
    report = recover_bag(broken, tmp_path / "recovered")
    ((_, salvaged, problem),) = report.files
    assert salvaged == expected and "truncated" in problem
    assert [(t, d) for _, t, d in _original(tmp_path / "recovered")] == in_file_order[:expected]
    check_bag(tmp_path / "recovered")


def test_a_killed_recorder_split_is_recovered_whole(
    tmp_path: Path, day_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    killed = tmp_path / "record" / "split_0000"
    shutil.copytree(day_bag, killed)
    (killed / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"metadata\.yaml is missing"):
        check_bag(tmp_path / "record")
    out = tmp_path / "recovered"
    assert main(["recover", str(tmp_path / "record"), "--out", str(out)]) == 0
    assert "900 messages salvaged" in capsys.readouterr().out
    assert len(read_day(out).pings) == 300


def test_zstd_chunks_cut_in_the_middle_are_salvaged(
    tmp_path: Path, day_topic_messages: Messages
) -> None:
    bag = tmp_path / "zstd"
    hour = 3600 * 10**9  # three copies: a chunk of ~300 kB, more than one 128 KiB zstd block
    messages = [(topic, t + k * hour, d) for k in range(3) for topic, t, d in day_topic_messages]
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {
            topic: writer.add_connection(topic, msgtype, typestore=lbl_typestore())
            for topic, msgtype in TOPIC_TYPES.items()
            if topic in {m[0] for m in messages}
        }
        for topic, log_ns, data in messages:
            writer.write(connections[topic], log_ns, data)
    data = _mcap(bag).read_bytes()
    header_length = struct.unpack_from("<Q", data, 9)[0]  # magic, then the header record
    chunk_at = 8 + 9 + header_length
    opcode, chunk_length = struct.unpack_from("<BQ", data, chunk_at)
    assert opcode == 0x06
    (tmp_path / "cut.mcap").write_bytes(data[: chunk_at + 9 + chunk_length * 3 // 4])
    scan = scan_mcap(tmp_path / "cut.mcap")
    assert "chunk record" in scan.problem
    assert 0 < len(scan.messages) < len(messages)
    assert [d for _, _, d in scan.messages] == [d for _, _, d in messages][: len(scan.messages)]


def test_check_names_a_truncated_file(tmp_path: Path, day_bag: Path) -> None:
    data = _mcap(day_bag).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=r"cut\.mcap: truncated.*lbl bag recover"):
        check_bag(tmp_path / "cut.mcap")


def test_check_and_recover_stop_at_a_corrupt_record(tmp_path: Path, day_bag: Path) -> None:
    data = bytearray(_mcap(day_bag).read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4096] = b"\xff" * 4096
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    with pytest.raises(BagError, match="corrupt"):
        check_bag(tmp_path / "bad.mcap")
    original = _original(day_bag)
    expected = sum(end <= middle for end in _message_ends(bytes(data), original[:100]))
    report = recover_bag(tmp_path / "bad.mcap", tmp_path / "recovered")
    ((_, salvaged, problem),) = report.files
    assert "corrupt" in problem and expected <= salvaged < len(original)
    recovered = _original(tmp_path / "recovered")
    assert [d for _, _, d in recovered] == [d for _, _, d in original[:salvaged]]


def test_check_names_foreign_files(tmp_path: Path) -> None:
    (tmp_path / "notes.mcap").write_text("glider notes\n")
    with pytest.raises(BagError, match="not an MCAP file"):
        check_bag(tmp_path / "notes.mcap")
    sqlite3.connect(tmp_path / "old.db3").execute("create table t (x)").connection.commit()
    with pytest.raises(BagError, match="SQLite"):
        check_bag(tmp_path / "old.db3")
    (tmp_path / "ros1.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    with pytest.raises(BagError, match="ROS 1"):
        check_bag(tmp_path / "ros1.bag")


def test_check_names_a_graph_topic_of_the_wrong_type(tmp_path: Path) -> None:
    message = lbl_typestore().types["std_msgs/msg/String"](data="not a range")
    spec = {TOPICS["ranges"]: TopicSpec("std_msgs/msg/String")}
    write_bag(tmp_path / "wrong", spec, [(TOPICS["ranges"], 5, serialize(message))])
    with pytest.raises(BagError, match="has type std_msgs/msg/String, expected lbl_msgs"):
        check_bag(tmp_path / "wrong")


def test_check_cli(tmp_path: Path, day_bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(day_bag)]) == 0
    assert "OK, 900 messages" in capsys.readouterr().out
    (tmp_path / "x.mcap").write_bytes(b"junk")
    assert main(["check", str(tmp_path / "x.mcap")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
