"""Reading bags: counts, splits, the estimator's pose, and clear errors for bad bags."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.types import Rejection
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.smooth import enu_pose
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, header, serialize, time_ns, write_bag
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
