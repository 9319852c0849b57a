"""lbl bag check / recover: what a bag's format lets us verify; salvage of damaged bags.

The recovery guarantee (issue 12) is checked against an independent reader, the ``mcap``
package's StreamReader with CRC validation, on a split the real recorder node wrote
(``bench.fuzz.mcap.seed_bags``): closed, and as a SIGKILL leaves it. ``bench/bag_recovery.py``
runs the same at every offset.
"""

import random
import shutil
import sqlite3
import struct
from pathlib import Path

import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

from bench.bag_recovery import intact_before_damage, recovery_outcome, reference_messages
from bench.fuzz.mcap import records, seed_bags
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.recover import check_bag, main, recover_bag
from lbl_nodes.bagfiles.scan import scan_bytes, scan_mcap
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, serialize, write_bag
from lbl_nodes.topics import TOPICS

Messages = list[tuple[str, int, bytes]]


def _mcap(bag: Path) -> Path:
    (file,) = bag.glob("*.mcap")
    return file


def _messages(bag: Path) -> Messages:
    with Reader(bag) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


def _plain_rosbags_bag(path: Path, messages: Messages, compressed: bool = False) -> Path:
    """A bag as rosbags 0.11 writes it on its own: no CRC anywhere."""
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {
            topic: writer.add_connection(topic, TOPIC_TYPES[topic], typestore=lbl_typestore())
            for topic in dict.fromkeys(topic for topic, _, _ in messages)
        }
        for topic, log_ns, data in messages:
            writer.write(connections[topic], log_ns, data)
    return path


def _salvaged(data: bytes) -> Messages:
    scan = scan_bytes(data, "damaged.mcap")
    return [(scan.channels[c].topic, t, d) for c, t, d in scan.messages]


def test_a_project_bag_is_verified_byte_for_byte(
    day_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    result = check_bag(day_bag)
    assert result.counts == {TOPICS["ranges"]: 300, TOPICS["attitude"]: 300, TOPICS["truth"]: 300}
    assert result.unverified == ()
    assert main(["check", str(day_bag)]) == 0
    out = capsys.readouterr().out
    assert "OK, 900 messages over " in out and "every byte CRC-checked" in out


def test_a_bag_without_crcs_says_what_could_not_be_verified(
    tmp_path: Path, day_topic_messages: Messages, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _plain_rosbags_bag(tmp_path / "plain", day_topic_messages)
    assert check_bag(bag).unverified == (
        "chunk CRCs not written",
        "data-section CRC not written",
        "summary CRC not written",
    )
    assert main(["check", str(bag)]) == 0
    assert "not verifiable: chunk CRCs not written" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("split", ["recorder", "recorder-killed"])
def test_recover_salvages_what_the_independent_reader_reads_intact(split: str) -> None:
    """Cut at and a byte damaged at every record boundary and at 500 seeded offsets: recover
    keeps every message the independent reader reads intact before the damage, passes on no
    damaged one, and check notices every damaged byte (every CRC is written)."""
    data = seed_bags()[split]
    original = reference_messages(data)
    assert len(original) > 10 and len({r.offset for r in records(data) if r.opcode == 6}) > 3
    rng = random.Random(12)
    boundaries = {r.offset for r in records(data)} | {r.end for r in records(data)}
    offsets = sorted(boundaries | {rng.randrange(len(data)) for _ in range(500)})
    salvaged_total, reference_total = 0, 0
    for offset in offsets:
        flipped = bytearray(data)
        flipped[offset % len(data)] ^= rng.randrange(1, 256)
        for damaged in (data[:offset], bytes(flipped)):
            if len(damaged) < 8:
                continue
            reference = intact_before_damage(damaged, original)
            salvaged = _salvaged(damaged)
            assert all(message in salvaged for message in original[:reference]), offset
            assert all(message in original for message in salvaged), offset
            salvaged_total += len(salvaged)
            reference_total += reference
        assert scan_bytes(bytes(flipped), "flipped.mcap").problems, offset
    assert salvaged_total > reference_total  # it also reads on after the damage


@pytest.mark.slow
def test_recovered_bags_pass_check(tmp_path: Path) -> None:
    """recover + check on 40 damaged copies of the recorded split (seeded)."""
    data = seed_bags()["recorder"]
    original = reference_messages(data)
    rng = random.Random(7)
    for _ in range(20):
        offset = rng.randrange(8, len(data))
        flipped = bytearray(data)
        flipped[offset] ^= rng.randrange(1, 256)
        for damaged in (data[:offset], bytes(flipped)):
            outcome = recovery_outcome(damaged, original, tmp_path)
            assert outcome.findings == (), offset
            assert outcome.salvaged >= outcome.reference


@pytest.mark.slow
def test_damage_to_the_summary_loses_no_message(tmp_path: Path, day_bag: Path) -> None:
    data = _mcap(day_bag).read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    for offset in range(summary_start, len(data) - 8, 97):
        damaged = bytearray(data)
        damaged[offset] ^= 0x40
        (tmp_path / "bad.mcap").write_bytes(bytes(damaged))
        with pytest.raises(BagError, match=r"(summary|footer).*lbl bag recover"):
            check_bag(tmp_path / "bad.mcap")
        assert len(_salvaged(bytes(damaged))) == 900


def test_a_damaged_schema_name_is_never_passed_on(
    tmp_path: Path, day_topic_messages: Messages
) -> None:
    bag = _plain_rosbags_bag(tmp_path / "plain", day_topic_messages)
    data = bytearray(_mcap(bag).read_bytes())
    at = data.index(b"lbl_msgs/msg/RangeMeasurement")  # the copy inside the chunk
    data[at + 28] = ord("T")
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    with pytest.raises(BagError, match="schemas disagree with the data"):
        check_bag(tmp_path / "bad.mcap")
    recover_bag(tmp_path / "bad.mcap", tmp_path / "recovered")  # the summary's copy is known
    assert len(read_day(tmp_path / "recovered").pings) == 300
    check_bag(tmp_path / "recovered")
    del data[data.rindex(b"lbl_msgs/msg/RangeMeasurement") :]  # no summary to turn to
    (tmp_path / "cut.mcap").write_bytes(bytes(data))
    report = recover_bag(tmp_path / "cut.mcap", tmp_path / "without_ranges")
    assert TOPICS["ranges"] not in report.counts and report.counts[TOPICS["attitude"]] == 300
    check_bag(tmp_path / "without_ranges")


def test_a_zero_filled_tail_message_is_left_out(
    tmp_path: Path, day_topic_messages: Messages
) -> None:
    """A crash can leave a file's last blocks allocated but zero: the message running into
    the zeros may be damaged and is not taken, those before it are."""
    bag = _plain_rosbags_bag(tmp_path / "plain", day_topic_messages)
    data = bytearray(_mcap(bag).read_bytes())
    last = day_topic_messages[-1][2]
    start = data.index(last) + len(last) - 40  # zeros from inside the last message on
    data[start:] = bytes(len(data) - start)
    report = recover_bag(_write(tmp_path / "zeros.mcap", data), tmp_path / "recovered")
    ((_, salvaged, left_out, _, problem),) = report.files
    assert (salvaged, left_out) == (899, 1) and "zero bytes" in problem
    assert [m[2] for m in _messages(tmp_path / "recovered")] == [
        m[2] for m in day_topic_messages[:-1]
    ]
    check_bag(tmp_path / "recovered")


def _write(path: Path, data: bytes | bytearray) -> Path:
    path.write_bytes(bytes(data))
    return path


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


def test_a_wrong_metadata_yaml_is_named_and_recover_rewrites_it(
    tmp_path: Path, day_bag: Path
) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(day_bag, bag)
    metadata = bag / "metadata.yaml"
    metadata.write_text(metadata.read_text().replace("message_count: 900", "message_count: 901"))
    with pytest.raises(BagError, match=r"metadata\.yaml does not match .*message count"):
        check_bag(bag)
    with pytest.raises(BagError, match="lbl bag recover"):
        read_day(bag)
    recover_bag(bag, tmp_path / "recovered")
    assert sum(check_bag(tmp_path / "recovered").counts.values()) == 900


def test_zstd_chunks_cut_in_the_middle_are_salvaged(
    tmp_path: Path, day_topic_messages: Messages
) -> None:
    hour = 3600 * 10**9  # three copies: a chunk of ~300 kB, more than one 128 KiB zstd block
    messages = [(topic, t + k * hour, d) for k in range(3) for topic, t, d in day_topic_messages]
    bag = _plain_rosbags_bag(tmp_path / "zstd", messages, compressed=True)
    data = _mcap(bag).read_bytes()
    (chunk,) = [r for r in records(data) if r.opcode == 0x06]
    cut = data[: chunk.offset + 9 + chunk.length * 3 // 4]
    scan = scan_bytes(cut, "cut.mcap")
    assert "chunk record" in scan.first_problem()
    assert 0 < len(scan.messages) < len(messages)
    assert [d for _, _, d in scan.messages] == [d for _, _, d in messages][: len(scan.messages)]


def test_check_names_a_truncated_file(tmp_path: Path, day_bag: Path) -> None:
    data = _mcap(day_bag).read_bytes()
    with pytest.raises(BagError, match=r"cut\.mcap: truncated.*lbl bag recover"):
        check_bag(_write(tmp_path / "cut.mcap", data[: len(data) // 2]))
    with pytest.raises(BagError, match="only the MCAP magic"):
        check_bag(_write(tmp_path / "magic.mcap", data[:8]))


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
    assert scan_mcap(_mcap(day_bag)).complete
