"""Position fixes (surface GPS fixes) as measurements, and the held-out surfacing check, on the
Section 5 scenario with fixes made from its truth."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from lbl_estimator.config import config_from_mapping
from lbl_estimator.ekf import FilterState
from lbl_estimator.errors import InputError
from lbl_estimator.offline_cli import main
from lbl_estimator.pipeline import estimate, surfacing_check, surfacings
from lbl_estimator.readers.csv_logs import read_position_fixes
from lbl_estimator.supervisor import SURFACE_SPEED_STD_MPS, TrackSupervisor
from lbl_estimator.types import PositionFix
from sim.section5 import simulate, write_csv

SIGMA_M = 3.0


@pytest.fixture(scope="module")
def run():
    return simulate(seed=5)


def _fixes(run, times_s: list[float], seed: int = 1) -> list[PositionFix]:
    """Fixes at the truth at ``times_s`` with SIGMA_M of seeded noise per axis."""
    rng = np.random.default_rng(seed)
    north = np.interp(times_s, run.truth_time_s, run.truth[:, 0])
    east = np.interp(times_s, run.truth_time_s, run.truth[:, 1])
    noise = rng.normal(0.0, SIGMA_M, (len(times_s), 2))
    return [
        PositionFix(t, float(n + dn), float(e + de), SIGMA_M**2)
        for t, n, e, (dn, de) in zip(times_s, north, east, noise, strict=True)
    ]


FAST = {"noise": {"estimate": False}}


@pytest.mark.slow
def test_fixes_are_used_and_can_be_switched_off(run) -> None:
    times = [float(t) for t in run.truth_time_s[50::150]]
    fixes = _fixes(run, times)
    used = estimate(run.pings, run.attitude, config_from_mapping(FAST), position_fixes=fixes)
    off = estimate(
        run.pings,
        run.attitude,
        config_from_mapping({**FAST, "position_fixes": {"use": False}}),
        position_fixes=fixes,
    )
    assert used.summary["position_fixes"] == {
        "given": len(fixes),
        "used": len(fixes),
        "rejected": {},
    }
    assert off.summary["position_fixes"]["used"] == 0
    assert "position" in set(used.history.kind)
    assert "position" not in set(off.history.kind)


def test_fixes_before_the_filter_started_are_counted_as_what_they_did_not_as_used(run) -> None:
    """A fix before any compass heading does nothing, the next (a heading known, no state yet)
    starts the filter; neither is an update, so neither counts as used."""
    first, starter, *later = _fixes(run, [-1.0, 2.0, *map(float, run.truth_time_s[[100, 200]])])
    result = estimate(
        run.pings, run.attitude, config_from_mapping(FAST), position_fixes=[first, starter, *later]
    )
    assert result.summary["starts"][0]["method"] == "position_fix"
    assert result.summary["starts"][0]["time_s"] == starter.time_s
    assert result.summary["position_fixes"] == {
        "given": 4,
        "used": 2,
        "rejected": {},
        "not_applied": {"started_the_filter": 1, "before_start": 1},
    }
    assert np.count_nonzero(result.history.kind == "position") == 2


def test_a_fix_far_off_is_gated_not_used(run) -> None:
    time_s = float(run.truth_time_s[200])
    good = _fixes(run, [time_s])[0]
    bad = PositionFix(time_s, good.north_m + 500.0, good.east_m, SIGMA_M**2)
    result = estimate(run.pings, run.attitude, config_from_mapping(FAST), position_fixes=[bad])
    assert result.summary["position_fixes"]["used"] == 0
    assert sum(result.summary["position_fixes"]["rejected"].values()) == 1


def test_the_batch_takes_the_fixes_the_filter_took_not_the_gated_one(run) -> None:
    times = [float(t) for t in run.truth_time_s[[100, 200]]]
    good, near = _fixes(run, times)
    bad = PositionFix(near.time_s, near.north_m + 500.0, near.east_m, SIGMA_M**2)
    batch = config_from_mapping({**FAST, "smoother": {"method": "batch"}})
    result = estimate(run.pings, run.attitude, batch, position_fixes=[good, bad])
    assert result.summary["position_fixes"]["used"] == 1
    assert result.summary["smoother"]["method"] == "batch"
    assert (
        result.summary["smoother"]["position_fixes"],
        result.summary["smoother"]["surfacings"],
    ) == (1, 0)
    track = [
        np.interp(near.time_s, result.smoothed.time_s, result.smoothed.x[:, i]) for i in (0, 1)
    ]
    assert math.hypot(track[0] - near.north_m, track[1] - near.east_m) < 3.0 * SIGMA_M  # not pulled


def test_surfacing_check_holds_the_fix_out(run) -> None:
    """The check's track never saw the fix: its distance is the track's own error plus the
    fix's noise, not the near-zero of a track pulled onto the fix."""
    config = config_from_mapping(FAST)
    times = [float(t) for t in run.truth_time_s[[100, 250]]]
    fixes = _fixes(run, times)
    checks = surfacing_check(run.pings, run.attitude, fixes, config, fixes[1:])
    (check,) = checks
    assert check.time_s == times[1]
    truth_n = float(np.interp(times[1], run.truth_time_s, run.truth[:, 0]))
    truth_e = float(np.interp(times[1], run.truth_time_s, run.truth[:, 1]))
    track_error = math.hypot(check.north_m - truth_n, check.east_m - truth_e)
    assert track_error < 3.0  # the Section 5 track is good to ~1 m
    expected = math.hypot(fixes[1].north_m - check.north_m, fixes[1].east_m - check.east_m)
    assert check.distance_m == pytest.approx(expected)
    assert check.distance_m > 0.5  # the fix's own noise (3 m per axis) is there, not pulled in
    assert check.observed
    assert 0.0 < check.normalised_distance < 4.0


def test_the_surfacing_check_of_the_batch_scores_the_batch_track(run) -> None:
    """smoother.method batch: the held-out track is the batch's without the fix, i.e. the
    batch of a run given the other fixes only (to 1 cm; the solves start from different RTS
    tracks), not the RTS's (8 cm apart at a fix 2 min into the record), and not the full
    run's, which takes the fix as a measurement and is pulled towards it."""
    batch = config_from_mapping({**FAST, "smoother": {"method": "batch"}})
    times = [float(t) for t in run.truth_time_s[[30, 100]]]
    fixes = _fixes(run, times)
    (check,) = surfacing_check(run.pings, run.attitude, fixes, batch, fixes[:1])
    (rts,) = surfacing_check(run.pings, run.attitude, fixes, config_from_mapping(FAST), fixes[:1])
    without = estimate(run.pings, run.attitude, batch, position_fixes=fixes[1:])
    full = estimate(run.pings, run.attitude, batch, position_fixes=fixes)
    assert without.summary["smoother"]["method"] == "batch"
    assert (
        without.summary["smoother"]["position_fixes"],
        full.summary["smoother"]["position_fixes"],
    ) == (1, 2)

    def at_fix(result) -> np.ndarray:
        return np.array(
            [np.interp(times[0], result.smoothed.time_s, result.smoothed.x[:, i]) for i in (0, 1)]
        )

    held_out = np.array([check.north_m, check.east_m])
    assert np.hypot(*(held_out - at_fix(without))) < 0.01
    assert math.hypot(check.north_m - rts.north_m, check.east_m - rts.east_m) > 0.03
    fix = np.array([fixes[0].north_m, fixes[0].east_m])
    assert np.hypot(*(at_fix(full) - fix)) < check.distance_m - 0.05
    assert check.observed


def test_a_fix_where_no_track_exists_is_checked_as_nan(run) -> None:
    """A fix before the first ping (the filter has not started) has no track to compare: every
    figure NaN, not observed, and the fix itself kept."""
    early = PositionFix(float(run.pings[0].time_s) - 600.0, 10.0, -20.0, SIGMA_M**2)
    (check,) = surfacing_check(run.pings, run.attitude, [early], config_from_mapping(FAST), [early])
    assert (check.time_s, check.fix_north_m, check.fix_east_m) == (early.time_s, 10.0, -20.0)
    assert check.fix_sigma_m == SIGMA_M
    figures = (check.north_m, check.east_m, check.distance_m, check.sigma_m)
    assert all(math.isnan(v) for v in (*figures, check.normalised_distance))
    assert not check.observed


def test_surfacings_split_at_gaps() -> None:
    fixes = [PositionFix(t, 0.0, 0.0, 1.0) for t in (0.0, 60.0, 120.0, 5000.0, 5100.0, 9e3)]
    groups = surfacings(fixes, gap_s=600.0)
    assert [len(g) for g in groups] == [3, 2, 1]
    assert [g[0].time_s for g in groups] == [0.0, 5000.0, 9e3]


def _write_fixes(path: Path, rows: list[tuple]) -> Path:
    lines = ["time_s,north_m,east_m,sigma_m", *(",".join(str(v) for v in row) for row in rows)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.slow
def test_lbl_estimate_writes_the_surfacing_check(run, tmp_path: Path) -> None:
    inputs = write_csv(run, tmp_path / "in")
    times = [float(t) for t in run.truth_time_s[[60, 250]]]
    fixes = _fixes(run, times)
    path = _write_fixes(
        tmp_path / "F.csv", [(f.time_s, f.north_m, f.east_m, SIGMA_M) for f in fixes]
    )
    assert read_position_fixes(path) == tuple(fixes)
    config = tmp_path / "C.yaml"
    config.write_text("noise:\n  estimate: false\n")
    out = tmp_path / "out"
    argv = ["--ranges", str(inputs["ranges"]), "--attitude", str(inputs["attitude"])]
    argv += ["--fixes", str(path), "--config", str(config), "--out", str(out)]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    check = summary["surfacing_check"]
    assert (check["surfacings"], check["checked"]) == (2, 1)
    assert check["checks"][0]["time_s"] == times[1]
    assert 0.0 < check["median_distance_m"] < 15.0
    assert summary["position_fixes"]["used"] == 2


@pytest.mark.parametrize(
    ("row", "column"),
    [((10.0, 1.0, 2.0, 0.0), "sigma_m"), ((10.0, "x", 2.0, 1.0), "north_m")],
    ids=["zero-sigma", "bad-number"],
)
def test_bad_fix_file_exits_2_naming_line_and_column(
    run,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    row: tuple,
    column: str,
) -> None:
    inputs = write_csv(run, tmp_path / "in")
    path = _write_fixes(tmp_path / "F.csv", [(5.0, 1.0, 2.0, 3.0), row])
    with pytest.raises(InputError):
        read_position_fixes(path)
    out = tmp_path / "out"
    argv = ["--ranges", str(inputs["ranges"]), "--attitude", str(inputs["attitude"])]
    assert main([*argv, "--fixes", str(path), "--out", str(out)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1
    assert f"{path}, line 3, column {column!r}" in message
    assert not out.exists()


def test_at_the_surface_the_glider_drifts_with_the_current_and_flies_again_from_rest() -> None:
    """Between its dives the glider does not fly: once its files say it surfaced, the track
    moves with the current only; when it leaves the surface its speed is unknown again."""
    config = config_from_mapping(FAST)
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.05, -0.02])  # heading north at 0.3 m/s, current
    P = np.diag([1.0, 1.0, 1e-3, 1e-4, 1e-4, 1e-4])
    track = TrackSupervisor(config, initial=FilterState(0.0, x, P))
    assert track.add_surfacing(10.0, surfaced=True) is None
    assert track.state is not None and abs(track.state.x[3]) < 3.0 * SURFACE_SPEED_STD_MPS
    (north, east), speed = track.state.x[:2], track.state.x[3]
    assert track.add_epoch(110.0) is None  # 100 s later: the current's 5 m north, 2 m west
    assert track.state.x[0] - north == pytest.approx(100.0 * (0.05 + speed), abs=0.1)  # not 30 m
    assert track.state.x[1] - east == pytest.approx(-2.0, abs=0.1)
    variance = track.state.P[3, 3]
    assert track.add_surfacing(200.0, surfaced=False) is None
    grown = track.state.P[3, 3] - variance
    assert grown == pytest.approx(config.initial_state.std[3] ** 2, rel=0.05)
    assert list(track.history().kind[-3:]) == ["surfaced", "epoch", "dived"]
