"""lbl merge: a time-ordered union of overlapping bags; refusals for gaps and type mismatches."""

from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.merge import main, merge_bags
from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.recover import check_bag
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES
from lbl_nodes.bagfiles.write import TopicSpec, write_bag
from lbl_nodes.topics import TOPICS

Messages = list[tuple[str, int, bytes]]


def _write(path: Path, messages: Messages) -> Path:
    topics = {topic: TopicSpec(TOPIC_TYPES[topic]) for topic, _, _ in messages}
    write_bag(path, topics, messages)
    return path


def test_merge_is_the_time_ordered_union(tmp_path: Path, day_topic_messages: Messages) -> None:
    laptop_a = [m for m in day_topic_messages if m[0] != TOPICS["truth"]]
    laptop_b = [m for m in day_topic_messages if m[0] == TOPICS["truth"]]
    a, b = _write(tmp_path / "a", laptop_a), _write(tmp_path / "b", laptop_b)
    counts = merge_bags([a, b], tmp_path / "merged")
    assert sum(counts.values()) == len(day_topic_messages)
    with Reader(tmp_path / "merged") as reader:
        merged = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    assert [t for _, t, _ in merged] == sorted(t for _, t, _ in day_topic_messages)
    assert sorted(merged) == sorted(day_topic_messages)
    day = read_day(tmp_path / "merged")
    assert (len(day.pings), len(day.truth.time_s)) == (300, 300)


def test_bags_that_do_not_overlap_are_refused(
    tmp_path: Path, day_topic_messages: Messages, capsys: pytest.CaptureFixture[str]
) -> None:
    ranges = [m for m in day_topic_messages if m[0] == TOPICS["ranges"]]
    early, late = ranges[:100], ranges[200:]
    a, b = _write(tmp_path / "a", early), _write(tmp_path / "b", late)
    with pytest.raises(BagError, match="do not overlap"):
        merge_bags([a, b], tmp_path / "merged")
    assert main([str(b), str(a), "--out", str(tmp_path / "merged")]) == 2
    assert "do not overlap" in capsys.readouterr().err
    assert not (tmp_path / "merged").exists()


def _custom(definition: str) -> TopicSpec:
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, "field_msgs/msg/Note"))
    return TopicSpec("field_msgs/msg/Note", definition, store.hash_rihs01("field_msgs/msg/Note"))


def test_a_topic_with_two_types_is_refused(tmp_path: Path) -> None:
    write_bag(
        tmp_path / "a", {"/note": _custom("int32 value")}, [("/note", 10, b"\0\1\0\0\1\0\0\0")]
    )
    write_bag(
        tmp_path / "b",
        {"/note": TopicSpec("std_msgs/msg/Int32")},
        [("/note", 10, b"\0\1\0\0\1\0\0\0")],
    )
    with pytest.raises(BagError, match=r"topic /note is field_msgs/msg/Note in .* but std_msgs"):
        merge_bags([tmp_path / "a", tmp_path / "b"], tmp_path / "merged")


def test_a_type_with_two_definitions_is_refused(tmp_path: Path) -> None:
    write_bag(
        tmp_path / "a", {"/note": _custom("int32 value")}, [("/note", 10, b"\0\1\0\0\1\0\0\0")]
    )
    write_bag(
        tmp_path / "b", {"/note": _custom("uint32 value")}, [("/note", 10, b"\0\1\0\0\1\0\0\0")]
    )
    with pytest.raises(BagError, match="another definition"):
        merge_bags([tmp_path / "a", tmp_path / "b"], tmp_path / "merged")


def test_one_bag_is_not_a_merge(tmp_path: Path, day_bag: Path) -> None:
    with pytest.raises(BagError, match="at least two"):
        merge_bags([day_bag], tmp_path / "merged")


def test_the_same_bag_twice_is_refused(
    tmp_path: Path, day_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "link").symlink_to(day_bag)
    for twice in ([day_bag, day_bag], [day_bag, tmp_path / "link"]):
        assert main([*map(str, twice), "--out", str(tmp_path / "merged")]) == 2
        assert "one bag twice" in capsys.readouterr().err
    assert not (tmp_path / "merged").exists()


def test_three_laptops_bags_merge_into_the_one_day(
    tmp_path: Path, day_bag: Path, laptop_bags: list[Path]
) -> None:
    counts = merge_bags(laptop_bags, tmp_path / "merged")
    assert sum(counts.values()) == 900
    assert _all_messages(tmp_path / "merged") == _all_messages(day_bag)
    check_bag(tmp_path / "merged")


def _all_messages(bag: Path) -> Messages:
    with Reader(bag) as reader:
        return sorted((c.topic, t, bytes(d)) for c, t, d in reader.messages())
