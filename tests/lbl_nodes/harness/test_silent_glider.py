"""The simulated day rehearses the real one (issue 10 items 5, 6): the glider is silent under
water, writes its dive's files at the surfacing, the live estimator tracks from ranges alone,
and the day's post-dive track comes from the bag and the glider's files.

One 25-minute day on a 40 m dive profile (one whole dive, its surfacing and the files written
2 minutes after it), checked from its bag with the independent decoder (mcap_ros2.reader).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import yaml

from lbl_estimator.config import load_config
from lbl_estimator.glider_dives import read_glider_files
from lbl_estimator.offline_cli import main as estimate_main
from lbl_estimator.pipeline import estimate
from lbl_estimator.readers.csv_logs import PING_COLUMNS
from lbl_nodes.bagfiles.glider_files import (
    FLIGHT_FILES,
    GliderFiles,
    estimate_day,
    surface_fixes,
)
from lbl_nodes.bagfiles.laptops import laptop_bags
from lbl_nodes.bagfiles.read import read_day
from lbl_nodes.bagfiles.smooth import main as smooth_main
from lbl_nodes.harness.day import NODE_IDS
from lbl_nodes.harness.in_process import run_field_day
from lbl_nodes.nodes.simulated.glider import FILES_AFTER_SURFACING_S
from lbl_nodes.replay import replay_bag
from lbl_nodes.report.html import build_report, observed, smoother_errors
from lbl_nodes.report.html import main as report_main
from sim.glider import GliderParams
from sim.scenario import FieldDay
from tests.lbl_nodes.harness.recorded import decoded, pose_errors_m, stamp, truth_at

pytestmark = pytest.mark.graph

DIVE = GliderParams(dive_depth_m=40.0, surface_s=300.0)
DAY = FieldDay(1500.0, seed=2, dive_depth_m=40.0, surface_s=300.0)
DEEP_M = 20.0


@pytest.fixture(scope="module")
def day_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("silent") / "day"
    summary = run_field_day(DAY, out, report=False)
    messages = decoded(sorted(out.glob("bag/split_*/*.mcap")))
    return {"out": out, "summary": summary, "messages": messages}


def test_the_glider_is_silent_under_water(day_run: dict[str, Any]) -> None:
    messages = day_run["messages"]
    assert "/lbl/glider/attitude" not in messages
    assert len(messages["/lbl/ranges"]) > 100


def test_the_dive_files_are_written_at_the_surfacing_on_the_days_date(
    day_run: dict[str, Any],
) -> None:
    folder = day_run["out"] / "glider"
    assert sorted(p.name for p in folder.iterdir()) == ["p5610001.eng", "p5610001.log"]
    record = read_glider_files([folder])
    assert [d.dive_number for d in record.dives] == [1]
    start_s, end_s = record.span_s
    assert start_s >= DAY.start_time_s
    assert end_s == pytest.approx(DAY.start_time_s + DIVE.dive_s, abs=31.0)
    assert datetime.fromtimestamp(start_s, UTC).date() == (
        datetime.fromtimestamp(DAY.start_time_s, UTC).date()
    )
    intervals = np.diff([s.time_s for s in record.attitude])
    assert 29.0 < float(np.median(intervals)) < 31.0  # sg561's sampling
    assert max(s.depth_m for s in record.attitude) == pytest.approx(40.0, abs=1.0)
    assert len(record.fixes) == 3 and record.fixes[-1].time_s > end_s
    diagnostics = [
        {v.key: v.value for v in status.values}
        for array in day_run["messages"]["/diagnostics"]
        for status in array.status
        if status.name.startswith("glider")
    ]
    written_at = [
        stamp(array)
        for array in day_run["messages"]["/diagnostics"]
        for status in array.status
        if status.name.startswith("glider")
        and {v.key: v.value for v in status.values}["dive_files_written"] == "1"
    ]
    assert diagnostics[0]["dive_files_written"] == "0"
    assert min(written_at) >= DAY.start_time_s + DIVE.dive_s + FILES_AFTER_SURFACING_S


def test_the_files_dive_ends_where_the_glider_surfaced(day_run: dict[str, Any]) -> None:
    """The files' last sample comes up to 30 s before the surfacing: extended to depth 0 at its
    climb rate it is within 10 s of the true surfacing (where the glider stops flying)."""
    record = read_glider_files([day_run["out"] / "glider"])
    (dive,) = record.dives
    truth = sorted(day_run["messages"]["/sim/glider/truth"], key=stamp)
    under = [stamp(m) for m in truth if m.depth_m > 0.0]
    last_sample_s = record.dive_span_s(dive)[1]
    surfaced_s = record.flying_span_s(dive)[1]
    assert last_sample_s < surfaced_s == pytest.approx(max(under), abs=10.0)


def test_the_live_estimator_tracks_from_ranges_alone(day_run: dict[str, Any]) -> None:
    messages = day_run["messages"]
    truth = messages["/sim/glider/truth"]
    poses = sorted(messages["/lbl/pose"], key=stamp)
    assert len(poses) > 50
    for pose in poses:
        assert np.isfinite(pose.pose.pose.position.z)
    deep = truth_at(truth, np.array([stamp(p) for p in poses]), "depth_m") > DEEP_M
    errors = np.hypot(*pose_errors_m(poses, truth)[deep].T)
    assert len(errors) > 50
    rmse = float(np.sqrt(np.mean(np.square(errors))))
    assert rmse < 10.0, rmse


def test_the_post_dive_track_comes_from_the_bag_and_the_files(day_run: dict[str, Any]) -> None:
    rmse = day_run["summary"]["rmse_m"]
    assert rmse["smoother_below_20m"] is not None
    assert rmse["smoother_below_20m"] < 3.0, rmse


# -- the commands a field team runs on the day's bag and the glider's files (issue 10 item 1) --


def test_smooth_without_the_files_says_to_give_them(
    day_run: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "smoothed"
    assert smooth_main([str(day_run["out"] / "bag"), "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert "no glider attitude" in error and "--glider" in error and "\n" not in error
    assert not out.exists()


def test_smooth_and_report_from_the_bag_and_the_files(
    day_run: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag, files = str(day_run["out"] / "bag"), str(day_run["out"] / "glider")
    assert smooth_main([bag, "--out", str(tmp_path / "smoothed"), "--glider", files]) == 0
    summary = json.loads((tmp_path / "smoothed" / "summary.json").read_text(encoding="utf-8"))
    assert summary["ranges_used"] > 100
    assert summary["truth"]["rmse_smoother_m"] is not None
    assert report_main([bag, "--out", str(tmp_path / "report"), "--glider", files]) == 0
    page = (tmp_path / "report" / "report.html").read_text(encoding="utf-8")
    assert "Planar track" in page
    capsys.readouterr()


def test_estimate_takes_the_glider_files_as_attitude(
    day_run: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ranges = tmp_path / "ranges.csv"
    rows = [",".join(PING_COLUMNS)]
    for ping in read_day(day_run["out"] / "bag").estimator_pings():
        rtt = "" if ping.rtt_s is None else repr(ping.rtt_s)
        rows.append(
            f"{ping.time_s!r},{ping.beacon_id},{ping.beacon_north_m!r},{ping.beacon_east_m!r},"
            f"{ping.beacon_depth_m!r},{rtt}"
        )
    ranges.write_text("\n".join(rows) + "\n", encoding="utf-8")
    files = str(day_run["out"] / "glider")
    out = tmp_path / "estimate"
    status = estimate_main(["--ranges", str(ranges), "--attitude", files, "--out", str(out)])
    assert status == 0, capsys.readouterr().err
    smoothed = np.loadtxt(out / "smoothed.csv", delimiter=",", skiprows=1)[:, 1:3]
    # the files' dives give the surface rule too: the glider does not fly between them
    record = read_glider_files([files])
    spans = tuple(record.flying_span_s(dive) for dive in record.dives)
    pings = read_day(day_run["out"] / "bag").estimator_pings()
    expected = estimate(pings, record.attitude, load_config(), dive_spans_s=spans)
    np.testing.assert_allclose(smoothed, expected.smoothed.x[:, :2], rtol=0, atol=1e-3)
    flying_on = estimate(pings, record.attitude, load_config()).smoothed.x[-1, :2]
    assert np.hypot(*(smoothed[-1] - flying_on)) > 1.0  # at the day's end, at the surface


def _bad_copy(source: Path, folder: Path, damage: str) -> Path:
    """The dive's files copied into ``folder`` and damaged as ``damage`` says."""
    folder.mkdir()
    if damage == "nc without the variables":
        with h5py.File(folder / "p5610001.nc", "w") as nc:
            nc.create_dataset("temperature", data=np.zeros(3))
        return folder
    for path in source.iterdir():
        shutil.copy(path, folder / path.name)
    eng = folder / "p5610001.eng"
    lines = eng.read_text(encoding="ascii").splitlines()
    if damage == "truncated":
        text = "\n".join(lines[: len(lines) // 2]) + "\n" + lines[len(lines) // 2][:7]
        eng.write_text(text, encoding="ascii")
    elif damage == "column missing":
        eng.write_text(
            "\n".join(
                line.replace(",depth,", ",") if line.startswith("%columns") else line
                for line in lines
            )
            + "\n",
            encoding="ascii",
        )
    return folder


@pytest.mark.parametrize(
    "case",
    [
        ("truncated", [], "p5610001.eng"),
        ("column missing", [], "p5610001.eng"),
        ("none", ["--glider-clock-offset", "86400"], "no overlap"),
        ("nc without the variables", [], "p5610001.nc"),
    ],
    ids=["truncated", "column-missing", "times-not-overlapping", "nc-without-variables"],
)
def test_bad_glider_files_one_line_exit_2_nothing_written(
    day_run: dict[str, Any],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    case: tuple[str, list[str], str],
) -> None:
    damage, extra, says = case
    files = _bad_copy(day_run["out"] / "glider", tmp_path / "files", damage)
    bag = str(day_run["out"] / "bag")
    for command, out in ((smooth_main, tmp_path / "smoothed"), (report_main, tmp_path / "page")):
        status = command([bag, "--out", str(out), "--glider", str(files), *extra])
        error = capsys.readouterr().err.strip()
        assert status == 2, error
        assert says in error and "\n" not in error and "Traceback" not in error
        assert not out.exists()


def test_three_laptop_bags_and_the_files_give_the_days_post_dive_track(
    day_run: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """As after a real day: each laptop's bag holds its node's ranges and diagnostics only;
    given together with the glider's files to lbl smooth and lbl report they give the day's
    own post-dive track, the glider's GPS fixes used and held out for the surfacing check,
    and a page that headlines that check and the covariance (no truth in the laptops' bags)."""
    laptops = laptop_bags(day_run["out"] / "bag", tmp_path, NODE_IDS)
    for node_id, laptop in zip(NODE_IDS, laptops, strict=True):
        recorded = read_day(laptop)
        assert {p.ping.beacon_id for p in recorded.pings} == {node_id}
        assert recorded.truth is None and not recorded.attitude and recorded.pose is None
    files = str(day_run["out"] / "glider")
    fixes = read_glider_files([files]).fixes
    assert [fix.name for fix in fixes] == ["GPS1", "GPS2", "GPS"]  # one dive, two surfacings
    # the laptops recorded no configuration: the day's own is given, as make demo does
    config = ["--config", str(day_run["out"] / "config" / "estimator_config.yaml")]
    out = tmp_path / "smoothed"
    assert smooth_main([*map(str, laptops), "--out", str(out), "--glider", files, *config]) == 0
    assert "surfacing check median" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    # GPS1 and GPS2 come before the filter has a compass heading to start with: they do nothing
    assert summary["position_fixes"] == {
        "given": 3,
        "used": 1,
        "rejected": {},
        "not_applied": {"before_start": 2},
    }
    check = summary["surfacing_check"]
    assert (check["surfacings"], check["checked"]) == (2, 1)
    (row,) = check["checks"]
    assert row["time_s"] == fixes[-1].time_s and row["distance_m"] == check["median_distance_m"]
    assert row["distance_m"] < 4.0 * np.hypot(row["sigma_m"], row["fix_sigma_m"]), row
    page = tmp_path / "page"
    assert report_main([*map(str, laptops), "--out", str(page), "--glider", files, *config]) == 0
    capsys.readouterr()
    assert f"<tr><td>Surfacing check</td><td>median {row['distance_m']:.1f} m" in (
        page / "report.html"
    ).read_text(encoding="utf-8")
    report = build_report(laptops, config[1], GliderFiles((files,)))
    assert f"; surfacing check median {row['distance_m']:.1f} m over 1 surfacing " in (
        report.headline
    )
    assert "; smoother 1-sigma " in report.headline and "RMS" not in report.headline
    batch_config = tmp_path / "batch.yaml"
    day_config = yaml.safe_load(Path(config[1]).read_text(encoding="utf-8"))
    day_config.setdefault("smoother", {})["method"] = "batch"
    batch_config.write_text(yaml.safe_dump(day_config), encoding="utf-8")
    batch = build_report(laptops, batch_config, GliderFiles((files,)))
    # the fix the filter applied (GPS; GPS1 and GPS2 come before its start), the one surfacing
    assert dict(batch.table)["Smoother"].endswith("; GPS fixes taken: 1, surfacings: 1")
    laptop_track = np.loadtxt(out / "smoothed.csv", delimiter=",", skiprows=1)
    day_out = tmp_path / "day"
    day_bag = str(day_run["out"] / "bag")
    assert smooth_main([day_bag, "--out", str(day_out), "--glider", files, *config]) == 0
    day_track = np.loadtxt(day_out / "smoothed.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(laptop_track[:, :3], day_track[:, :3], atol=1e-9)


def test_glider_fixes_far_from_the_array_are_left_out_with_a_warning(
    day_run: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    """A real dive flown in a simulated day brings its own place's fixes (sg561: Lofoten)."""
    glider = GliderFiles((str(day_run["out"] / "glider"),))
    day, record = glider.attach(read_day(day_run["out"] / "bag"))
    assert len(surface_fixes(record, day)) == len(record.fixes) == 3
    assert day.origin_deg is not None
    elsewhere = dataclasses.replace(day, origin_deg=(day.origin_deg[0] + 1.0, day.origin_deg[1]))
    assert surface_fixes(record, elsewhere) == ()
    assert "3 of the glider's 3 GPS fixes lie more than 50 km from the array" in caplog.text


def test_replay_publishes_the_glider_files_as_attitude(
    day_run: dict[str, Any], tmp_path: Path
) -> None:
    files = GliderFiles((str(day_run["out"] / "glider"),))
    samples = len(read_glider_files(files.paths).attitude)
    result = replay_bag(day_run["out"] / "bag", tmp_path / "replayed", rate=0.0, glider=files)
    assert result.published["/lbl/glider/attitude"] == samples
    replayed = read_day(tmp_path / "replayed")
    assert len(replayed.attitude) == samples
    assert replayed.pose is not None and len(replayed.pose.time_s) > 50


def test_the_report_headlines_errors_where_ranges_exist_and_the_surface_apart(
    day_run: dict[str, Any],
) -> None:
    """The day ends 4 minutes after the glider surfaced: its track there is not observed."""
    glider = GliderFiles((str(day_run["out"] / "glider"),))
    report = build_report(day_run["out"] / "bag", glider=glider)
    day, record = glider.attach(read_day(day_run["out"] / "bag"))
    config = load_config(day_run["out"] / "config" / "estimator_config.yaml")  # the bag's own
    result = estimate_day(day, config, record)
    errors = smoother_errors(day, result)
    assert errors is not None and errors.observed is not None and errors.unobserved is not None
    assert f"{errors.observed:.1f} m RMS where ranges exist" in report.headline
    assert "apart where there are none" in report.headline
    assert errors.observed < errors.unobserved
    seen = observed(day, result.smoothed.time_s)
    assert seen.any() and not seen.all()
    assert any("glider deeper than 20 m" in name for name, _ in report.table)


def test_flight_parameters_per_dive_as_csv_and_in_the_report(
    day_run: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The simulated glider flies at 0.3 m/s through the water horizontally (its profile) and
    descends at 0.068 m/s: the track's speed through the water is about sqrt(0.3² + 0.068²)."""
    bag, files = str(day_run["out"] / "bag"), str(day_run["out"] / "glider")
    out = tmp_path / "smoothed"
    assert smooth_main([bag, "--out", str(out), "--glider", files]) == 0
    capsys.readouterr()
    assert all((out / name).exists() for name in FLIGHT_FILES)
    with (out / "flight_by_dive.csv").open(encoding="utf-8") as handle:
        (dive,) = list(csv.DictReader(handle))
    assert dive["dive"] == "1" and int(dive["samples"]) > 10
    expected = float(np.hypot(DIVE.speed_mps, DIVE.descent_rate_mps))
    assert float(dive["track_speed_mps"]) == pytest.approx(expected, abs=0.05)
    glide_deg = float(np.degrees(np.arctan2(DIVE.descent_rate_mps, DIVE.speed_mps)))
    assert float(dive["track_glide_angle_deg"]) == pytest.approx(glide_deg, abs=3.0)
    with (out / "turn_rate_by_roll.csv").open(encoding="utf-8") as handle:
        phases = {row["phase"] for row in csv.DictReader(handle)}
    assert phases == {"descent", "climb"}
    report = build_report(bag, glider=GliderFiles((files,)))
    assert any("Fig. 12f" in caption for caption, _ in report.figures)
    assert any(name.startswith("Dive 1: speed through the water") for name, _ in report.table)
