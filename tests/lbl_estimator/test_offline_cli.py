"""``lbl estimate`` end to end on the Section 5 scenario's CSV files."""

import csv
import json
import sys
from pathlib import Path

import pytest
import yaml

from lbl_estimator.config import config_to_mapping, load_config
from lbl_estimator.offline_cli import main
from lbl_estimator.outputs import FIX_COLUMNS
from lbl_estimator.pipeline import TRACK_COLUMNS
from lbl_nodes import cli
from sim.section5 import simulate, write_csv


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_csv(simulate(seed=4), tmp_path_factory.mktemp("section5"))


def arguments(inputs: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return [
        "--ranges", str(inputs["ranges"]), "--attitude", str(inputs["attitude"]),
        "--out", str(out), *extra,
    ]  # fmt: skip


def read_rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as stream:
        return list(csv.reader(stream))


@pytest.fixture(scope="module")
def result_dir(inputs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("estimate") / "result"
    assert main(arguments(inputs, out, "--truth", str(inputs["truth"]), "--plot")) == 0
    return out


@pytest.mark.slow
def test_writes_the_documented_files(result_dir: Path) -> None:
    for name in ("filter.csv", "smoothed.csv"):
        rows = read_rows(result_dir / name)
        assert tuple(rows[0]) == TRACK_COLUMNS
        assert len(rows) > 500  # one row per measurement epoch (ranges and headings)
        assert all(len(row) == len(TRACK_COLUMNS) for row in rows)
    fixes = read_rows(result_dir / "fixes.csv")
    assert tuple(fixes[0]) == FIX_COLUMNS
    assert len(fixes) - 1 == 100
    assert {row[-1] for row in fixes[1:]} == {"3"}


@pytest.mark.slow
def test_summary_counts_are_consistent_and_errors_small(result_dir: Path) -> None:
    summary = json.loads((result_dir / "summary.json").read_text())
    assert summary["pings_total"] == 300
    assert summary["ranges_used"] + sum(summary["ranges_rejected"].values()) == 300
    assert summary["no_response"] == summary["ranges_rejected"]["no_response"] == 0
    assert summary["fixes"] == 100
    # the configuration used: the defaults, the difference filter's bound widened to the
    # record's own range rates (gates.difference_from_data)
    used, defaults = summary["config"], config_to_mapping(load_config())
    widened = used["gates"].pop("difference_max_speed_mps")
    assert widened >= defaults["gates"].pop("difference_max_speed_mps")
    assert used == defaults
    assert summary["noise_estimation"] == {"estimated": False}
    truth = summary["truth"]
    assert truth["rmse_fixes_m"] < 6.0
    assert truth["rmse_filter_m"] < 3.0
    assert truth["rmse_smoother_m"] < 2.0
    assert summary["runtime_s"] > 0.0


@pytest.mark.slow
def test_plot_writes_the_figures(result_dir: Path) -> None:
    for name in ("track.png", "covariance_trace.png", "velocities.png", "error.png"):
        data = (result_dir / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 10_000


def test_dispatcher_runs_estimate_and_prints_the_summary(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "result"
    assert cli.main(["estimate", *arguments(inputs, out, "--truth", str(inputs["truth"]))]) == 0
    printed = capsys.readouterr().out
    assert "ranges used" in printed and "RMSE vs truth" in printed
    assert not (out / "track.png").exists()


@pytest.mark.slow
def test_overrides_reach_the_ranges(inputs: dict[str, Path], tmp_path: Path) -> None:
    def fixes(out: Path, *extra: str) -> list[list[str]]:
        assert main(arguments(inputs, out, *extra)) == 0
        return read_rows(out / "fixes.csv")[1:]

    base = fixes(tmp_path / "base")
    tat = fixes(tmp_path / "tat", "--tat", "0.05")
    speed = fixes(tmp_path / "speed", "--sound-speed", "1400")
    summary = json.loads((tmp_path / "speed" / "summary.json").read_text())
    assert summary["config"]["sound_speed"]["constant_mps"] == 1400.0
    assert json.loads((tmp_path / "tat" / "summary.json").read_text())["config"]["tat_s"] == 0.05
    assert tat[0][1:3] != base[0][1:3] and speed[0][1:3] != base[0][1:3]


def test_config_file_is_used(inputs: dict[str, Path], tmp_path: Path) -> None:
    config = tmp_path / "c.yaml"
    config.write_text("gates:\n  innovation_gate_probability: 1.0\n")
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--config", str(config))) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ranges_rejected"]["innovation_gate"] == 0  # gate disabled
    assert summary["config"]["gates"]["innovation_gate_probability"] == 1.0


def corrupt(source: Path, target: Path, line: int, column: int, value: str) -> Path:
    rows = read_rows(source)
    rows[line - 1][column] = value
    with target.open("w", newline="") as stream:
        csv.writer(stream).writerows(rows)
    return target


@pytest.mark.parametrize(
    ("case", "where"),
    [
        (("ranges", (5, 5, "1.3x")), (5, "rtt_s")),
        (("ranges", (1, 3, "east")), (1, "east")),
        (("ranges", (7, 0, "-100")), (7, "time_s")),
        (("attitude", (9, 2, "")), (9, "heading_deg")),
        (("attitude", (1, 1, "depth")), (1, "depth")),
        (("attitude", None), (1, "")),
    ],
    ids=["bad-number", "wrong-header", "time-decreases", "empty-value", "unknown-column", "empty"],
)
def test_malformed_input_exits_2_naming_line_and_column(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    case: tuple[str, tuple[int, int, str] | None],
    where: tuple[int, str],
) -> None:
    which, edit = case  # file to spoil, and (line, field index, new text) or None: empty file
    bad = dict(inputs)
    bad[which] = tmp_path / f"bad_{which}.csv"
    if edit is None:
        bad[which].write_text("")
    else:
        corrupt(inputs[which], bad[which], *edit)
    out = tmp_path / "out" / "result"
    assert main(arguments(bad, out)) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1
    line, column = where
    assert f"{bad[which]}, line {line}, column {column!r}" in message
    assert "Traceback" not in message
    assert not out.exists()
    assert not out.parent.exists() or not any(out.parent.iterdir())


def earlier_result(inputs: dict[str, Path], out: Path) -> dict[str, bytes]:
    """``out`` written by an earlier lbl estimate; returns its files' contents."""
    assert main(arguments(inputs, out, "--tat", "0.021")) == 0
    return {p.name: p.read_bytes() for p in out.iterdir()}


@pytest.mark.slow
def test_existing_dir_is_refused_without_force_and_replaced_with_it(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "result"
    before = earlier_result(inputs, out)
    assert main(arguments(inputs, out)) == 2
    assert "--force" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main(arguments(inputs, out, "--force")) == 0
    assert (out / "summary.json").read_bytes() != before["summary.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]  # no staging leftovers


def test_force_never_replaces_a_folder_lbl_estimate_did_not_write(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "result"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    assert main(arguments(inputs, out, "--force")) == 2  # was: replaced
    assert "not written by lbl estimate" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_failure_after_reading_leaves_an_existing_dir_untouched(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    two_beacons = tmp_path / "two.csv"
    rows = [row for row in read_rows(inputs["ranges"]) if row[1] != "3"]
    with two_beacons.open("w", newline="") as stream:
        csv.writer(stream).writerows(rows)
    out = tmp_path / "result"
    before = earlier_result(inputs, out)
    bad = {**inputs, "ranges": two_beacons}
    assert main(arguments(bad, out, "--force")) == 2
    assert "no static fix" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_plot_without_matplotlib_is_a_clear_error(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import now fails
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--plot")) == 2
    assert "lbl-glider[plot]" in capsys.readouterr().err
    assert not out.exists()


def test_print_config_prints_the_documented_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--print-config"]) == 0
    text = capsys.readouterr().out
    assert "# Turn-around time" in text
    assert yaml.safe_load(text)["tat_s"] == 0.020


def test_missing_arguments_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(["--ranges", "r.csv"])
    assert caught.value.code == 2
    assert "--attitude, --out" in capsys.readouterr().err


def test_bad_config_exits_2(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.yaml"
    config.write_text("noise:\n  heading_variance: 1\n")
    assert main(arguments(inputs, tmp_path / "result", "--config", str(config))) == 2
    assert "noise.heading_variance" in capsys.readouterr().err
    assert not (tmp_path / "result").exists()


@pytest.mark.slow
def test_failure_while_writing_leaves_nothing_half_written(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def disk_full(result: object, folder: Path) -> None:
        assert (folder / "filter.csv").exists()  # the CSV files were already written
        raise OSError(28, "No space left on device")

    out = tmp_path / "result"
    before = earlier_result(inputs, out)
    monkeypatch.setattr("lbl_estimator.plots.write_plots", disk_full)
    assert main(arguments(inputs, out, "--plot", "--force")) == 2
    assert "No space left" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


# --- hostile input and output paths (issue 12) --------------------------------------------------


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The last stderr line, which must be the command's one error line (no traceback)."""
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.splitlines()[-1]
    assert last.startswith("lbl estimate: error: ") and len(last) <= 230
    return last


@pytest.mark.parametrize("speed", ["1e-300", "1e308", "10"])
def test_absurd_sound_speed_is_one_error_line(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], speed: str
) -> None:
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--sound-speed", speed)) == 2  # ZeroDivision/Overflow
    assert "speed" in one_error_line(capsys)
    assert not out.exists()


def test_truth_of_1e308_is_refused_where_read(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth = corrupt(inputs["truth"], tmp_path / "truth.csv", 3, 1, "1e308")
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--truth", str(truth))) == 2  # was a JSON ValueError
    assert "line 3, column 'north_m'" in one_error_line(capsys)
    assert not out.exists()


def test_binary_config_is_one_error_line(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.yaml"
    config.write_bytes(bytes(range(256)))
    assert main(arguments(inputs, tmp_path / "result", "--config", str(config))) == 2
    assert "not UTF-8" in one_error_line(capsys)


def beacons_moved(inputs: dict[str, Path], target: Path, position) -> Path:
    """The ranges with every beacon at ``position(beacon_id)`` (north, east)."""
    rows = read_rows(inputs["ranges"])
    for row in rows[1:]:
        row[2], row[3] = (str(value) for value in position(int(row[1])))
    with target.open("w", newline="") as stream:
        csv.writer(stream).writerows(rows)
    return target


@pytest.mark.parametrize(
    "position",
    [lambda beacon: (500.0, 0.0), lambda beacon: (500.0 * beacon, 0.0)],
    ids=["co-located", "collinear"],
)
def test_degenerate_geometry_is_one_warning_with_a_count_then_the_error(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], position
) -> None:
    ranges = beacons_moved(inputs, tmp_path / "ranges.csv", position)
    status = main([*arguments(inputs, tmp_path / "result"), "--ranges", str(ranges)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) <= 6, lines  # was 300 lines of warnings
    if status == 2:
        assert lines[-1].startswith("lbl estimate: error: ")
    assert any("times, the first shown)" in line for line in lines)


def test_out_that_is_an_input_is_refused_even_with_force(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ranges = tmp_path / "R.csv"
    ranges.write_bytes(inputs["ranges"].read_bytes())
    status = main([*arguments(inputs, ranges, "--force"), "--ranges", str(ranges)])
    assert status == 2  # was: the ranges file deleted
    assert "is the input" in one_error_line(capsys)
    assert ranges.read_bytes() == inputs["ranges"].read_bytes()


def test_out_that_contains_an_input_is_refused_even_with_force(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "day1"
    data.mkdir()
    copies = {name: data / path.name for name, path in inputs.items()}
    for name, path in inputs.items():
        copies[name].write_bytes(path.read_bytes())
    assert main(arguments(copies, data, "--force")) == 2  # was: the day's files deleted
    assert "contains the input" in one_error_line(capsys)
    assert sorted(p.name for p in data.iterdir()) == sorted(p.name for p in copies.values())


def test_out_dot_is_refused_and_leaves_nothing_behind(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    assert main(arguments(inputs, Path("."), "--force")) == 2
    assert "not written by lbl estimate" in one_error_line(capsys)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]  # no staging folder left


def test_a_regular_file_at_out_is_never_replaced(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "result"
    out.write_text("someone's notes")
    assert main(arguments(inputs, out, "--force")) == 2  # was: silently replaced by a folder
    assert "is a file" in one_error_line(capsys)
    assert out.read_text() == "someone's notes"


@pytest.mark.slow
def test_force_replaces_only_a_folder_lbl_estimate_wrote(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "result"
    assert main(arguments(inputs, out)) == 0
    assert main(arguments(inputs, out, "--force")) == 0  # its own earlier output: replaced
    (out / "my_notes.txt").write_text("added by hand")
    assert main(arguments(inputs, out, "--force")) == 2
    assert "my_notes.txt" in one_error_line(capsys)
    assert (out / "my_notes.txt").read_text() == "added by hand"


@pytest.mark.parametrize(
    ("files", "where"),
    [
        (("sound_speed:\n  constant_mps: 1e-300\n", None), "c.yaml, line 2, key "),
        (("health:\n  nis_window: 1" + "0" * 30 + "\n", None), "c.yaml, line 2, key "),
        (
            (
                "sound_speed:\n  ctd_path: cast.csv\n",
                "depth_m,temperature_c,salinity_psu\n0,12,29\n10,-9999,30\n",
            ),
            "cast.csv, line 3, column 'temperature_c'",
        ),
    ],
    ids=["tiny-sound-speed", "huge-integer", "ctd-fill-value"],
)
def test_bad_config_values_exit_2_naming_file_and_line(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    files: tuple[str, str | None],
    where: str,
) -> None:
    config_text, ctd_text = files  # the configuration, and the CTD table it names (or None)
    (tmp_path / "c.yaml").write_text(config_text)
    if ctd_text is not None:
        (tmp_path / "cast.csv").write_text(ctd_text)
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--config", str(tmp_path / "c.yaml"))) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and len(message) <= 200 + len(str(tmp_path))
    assert where in message
    assert not out.exists()


@pytest.fixture(scope="module")
def batch_dir(inputs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``lbl estimate`` with the batch smoother, its two numbers away from their defaults."""
    folder = tmp_path_factory.mktemp("batch")
    config = folder / "batch.yaml"
    config.write_text(
        "smoother:\n  method: batch\n  robust_threshold_sigma: 4.0\n  max_evaluations: 500\n"
    )
    out = folder / "result"
    arguments_ = arguments(inputs, out, "--truth", str(inputs["truth"]), "--config", str(config))
    assert main(arguments_) == 0
    return out


@pytest.mark.slow
def test_batch_smoother_writes_its_track_where_the_smoothed_track_goes(
    batch_dir: Path, result_dir: Path
) -> None:
    batch, rts = read_rows(batch_dir / "smoothed.csv"), read_rows(result_dir / "smoothed.csv")
    assert tuple(batch[0]) == TRACK_COLUMNS
    # the RTS track's epochs and observed flags, the batch's own values
    assert [(row[0], row[-1]) for row in batch] == [(row[0], row[-1]) for row in rts]
    assert sum(b[1:3] != r[1:3] for b, r in zip(batch[1:], rts[1:], strict=True)) > 0.9 * len(rts)
    assert (batch_dir / "filter.csv").read_bytes() == (result_dir / "filter.csv").read_bytes()
    summary = json.loads((batch_dir / "summary.json").read_text())
    rts_truth = json.loads((result_dir / "summary.json").read_text())["truth"]
    truth = summary["truth"]
    # measured (seed 4): batch 0.99 m, RTS 1.01 m, static fixes 3.76 m
    assert truth["rmse_smoother_m"] < 1.5
    assert truth["rmse_smoother_m"] < 1.05 * rts_truth["rmse_smoother_m"]
    assert truth["rmse_smoother_m"] < 0.5 * truth["rmse_fixes_m"]
    assert 1.0 <= truth["smoother"]["nees_mean"] <= 3.0  # 2 dof; measured 2.0
    assert summary["smoother_vs_fixes"]["track_worse_than_fixes"] is False


@pytest.mark.slow
def test_summary_names_the_batch_smoother_and_its_values(batch_dir: Path) -> None:
    summary = json.loads((batch_dir / "summary.json").read_text())
    assert summary["config"]["smoother"] == {
        "method": "batch",
        "robust_threshold_sigma": 4.0,
        "max_evaluations": 500,
    }
    smoother = summary["smoother"]
    assert smoother["method"] == "batch" and "batch_failed" not in smoother
    assert smoother["robust_threshold_sigma"] == 4.0 and smoother["max_evaluations"] == 500
    assert 1 <= smoother["evaluations"] <= 500 and smoother["converged"] is True
    # the filter's noise: W of (N, E, ψ, Va, Vx, Vy), its zeros floored, then ω's density
    noise = summary["config"]["noise"]
    expected_psd = [max(q, 1e-9) for q in (*noise["process_noise_psd"], noise["turn_rate_psd"])]
    assert smoother["psd"] == expected_psd
    assert smoother["heading_variance_rad2"] == noise["heading_variance_rad2"]
    assert smoother["range_bias_std_m"] == 0.0  # range_bias none: no bias state
    assert smoother["ranges"] >= summary["ranges_used"]
    assert 0 <= smoother["ranges_down_weighted"] <= 0.05 * smoother["ranges"]


@pytest.mark.slow
def test_the_batch_settings_leave_the_rts_run_unchanged(
    inputs: dict[str, Path], result_dir: Path, tmp_path: Path
) -> None:
    """smoother.method rts (the default) ignores the batch's numbers: the same files."""
    config = tmp_path / "c.yaml"
    config.write_text("smoother:\n  method: rts\n  robust_threshold_sigma: 5.0\n")
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--config", str(config))) == 0
    for name in ("filter.csv", "smoothed.csv", "fixes.csv"):
        assert (out / name).read_bytes() == (result_dir / name).read_bytes(), name
    assert json.loads((out / "summary.json").read_text())["smoother"] == {"method": "rts"}


@pytest.mark.slow
def test_batch_smoother_on_slant_ranges_with_the_common_range_bias(
    inputs: dict[str, Path], tmp_path: Path
) -> None:
    """range_model slant: the batch takes each round trip as an in-plane range, and the
    filter's range_bias common as its own bias state (same σ and τ)."""
    rmse = {}
    for method in ("rts", "batch"):
        config = tmp_path / f"{method}.yaml"
        config.write_text(
            f"range_model: slant\nrange_bias: common\nsmoother:\n  method: {method}\n"
        )
        out = tmp_path / method
        assert (
            main(arguments(inputs, out, "--truth", str(inputs["truth"]), "--config", str(config)))
            == 0
        )
        summary = json.loads((out / "summary.json").read_text())
        rmse[method] = summary["truth"]["rmse_smoother_m"]
    smoother, noise = summary["smoother"], summary["config"]["noise"]
    assert smoother["method"] == "batch"
    assert smoother["range_bias_std_m"] == noise["range_bias_std_m"] > 0.0
    assert smoother["range_bias_time_s"] == noise["range_bias_time_s"]
    assert smoother["round_trips_without_in_plane_range"] == 0
    assert smoother["ranges"] >= summary["ranges_used"]
    # measured (seed 4): batch 1.02 m, RTS 1.05 m, static fixes 3.24 m
    assert rmse["batch"] < 1.5 and rmse["batch"] < 1.05 * rmse["rts"]
    assert 1.0 <= summary["truth"]["smoother"]["nees_mean"] <= 3.0


@pytest.mark.parametrize(
    ("config_text", "where"),
    [
        ("smoother:\n  method: bach\n", "line 2, key 'smoother.method': must be one of rts"),
        ("smoother:\n  robust_threshold_sigma: 0\n", "'smoother.robust_threshold_sigma'"),
        ("smoother:\n  max_evaluations: 0\n", "'smoother.max_evaluations'"),
        (
            "range_model: slant\nvehicle:\n  depth: state\nsmoother:\n  method: batch\n",
            "'smoother.method': batch needs vehicle.depth attitude",
        ),
        (
            "range_bias: per_beacon\nsmoother:\n  method: batch\n",
            "'smoother.method': batch carries range_bias none or common only",
        ),
    ],
    ids=["unknown-method", "zero-threshold", "zero-evaluations", "slant", "per-beacon"],
)
def test_bad_smoother_values_are_one_line_and_exit_2(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    config_text: str,
    where: str,
) -> None:
    (tmp_path / "c.yaml").write_text(config_text)
    out = tmp_path / "result"
    assert main(arguments(inputs, out, "--config", str(tmp_path / "c.yaml"))) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1
    assert where in message and "c.yaml" in message
    assert not out.exists()
