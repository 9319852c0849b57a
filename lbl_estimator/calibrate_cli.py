"""``lbl calibrate``: turn-around time, sound speed and noise variances from calibration runs.

    lbl calibrate rtt CALIB.csv [--sound-speed M_S] [--band-ms MS] [--confidence P]
                      [--slant-range M] [--depth-difference M] [--out DIR [--plot]] [--force]
    lbl calibrate compass LOG [--out DIR [--plot]] [--force]

CALIB.csv: ``distance_m,rtt_s``, round-trip times recorded at known distances (report
Appendix A, Fig. 14). LOG: a Seaglider ``.eng`` file (its magnetic ``head`` column) or a CSV
``time_s,heading_deg``, recorded with the glider stationary (Fig. 17).

Each prints a summary and the estimator configuration the calibration implies (YAML, the
format of ``lbl estimate --config``). With ``--out DIR`` it writes ``DIR/rtt_calibration.yaml``
or ``DIR/compass_calibration.yaml`` instead (and the figure ``.png`` beside it with ``--plot``;
matplotlib is the ``plot`` extra). DIR is the calibration's own folder, written all or nothing
(``outputs.write_output_folder``): an existing DIR is replaced only with ``--force`` and only if
the same calibration wrote it, and DIR may not be or hold the input. The two fragments set
different keys: write them to two folders and merge them by hand into one configuration. Any
error prints one line to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lbl_estimator.calibration import (
    HEADING_COLUMNS,
    RTT_CALIBRATION_COLUMNS,
    CompassCalibration,
    HeadingRecord,
    RttCalibration,
    RttSamples,
    calibrate_compass,
    calibrate_rtt,
    compass_config_fragment,
    fragment_yaml,
    read_heading_csv,
    read_rtt_calibration,
    rtt_config_fragment,
    wrap_angle_rad,
)
from lbl_estimator.errors import LblError, exit_status
from lbl_estimator.outputs import check_output_folder, write_output_folder
from lbl_estimator.plots import require_matplotlib
from lbl_estimator.ranging import InPlaneVariance, in_plane_range, slant_variance_m2

__all__ = ["main", "read_heading_log"]

_PROG = "lbl calibrate"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Calibrate the LBL ranging and the compass (Techy, Morgansen, Woolsey 2010, "
        "Appendix A); print or write the estimator configuration they imply.",
    )
    commands = parser.add_subparsers(dest="kind", required=True)
    rtt = commands.add_parser(
        "rtt", help="TAT, sound speed and RTT variance from RTTs at known distances"
    )
    rtt.add_argument("csv", type=Path, metavar="CALIB.csv", help=",".join(RTT_CALIBRATION_COLUMNS))
    rtt.add_argument(
        "--sound-speed",
        type=float,
        metavar="M_S",
        help="sound speed at the operating site, m/s, for the range variances and the "
        "configuration (default: the calibrated speed)",
    )
    rtt.add_argument(
        "--band-ms",
        type=float,
        metavar="MS",
        help="keep only RTTs within MS ms of their distance's mean (report Fig. 16b)",
    )
    rtt.add_argument("--confidence", type=float, default=0.95, help="interval level (0.95)")
    rtt.add_argument(
        "--slant-range", type=float, default=1000.0, metavar="M",
        help="slant range for the in-plane variance shown, m (1000)",
    )  # fmt: skip
    rtt.add_argument(
        "--depth-difference", type=float, default=0.0, metavar="M",
        help="glider minus node depth for the in-plane variance shown, m (0)",
    )  # fmt: skip
    compass = commands.add_parser("compass", help="heading mean and variance, glider stationary")
    compass.add_argument(
        "log", type=Path, metavar="LOG", help="Seaglider .eng, or CSV " + ",".join(HEADING_COLUMNS)
    )
    for sub in (rtt, compass):
        sub.add_argument("--out", type=Path, metavar="DIR", help="write the YAML (and PNG) here")
        sub.add_argument("--plot", action="store_true", help="also write a PNG figure (--out)")
        sub.add_argument(
            "--force", action="store_true", help="replace this calibration's earlier DIR"
        )
    return parser


def read_heading_log(path: str | Path) -> HeadingRecord:
    """Headings from a Seaglider ``.eng`` (magnetic, non-finite rows dropped) or a CSV."""
    path = Path(path)
    if path.suffix.lower() != ".eng":
        return read_heading_csv(path)
    from lbl_estimator.readers.seaglider import read_eng  # noqa: PLC0415 (only for .eng input)

    eng = read_eng(path)
    time_s, heading_deg = eng.time_s, eng.heading_magnetic_deg
    finite = np.isfinite(time_s) & np.isfinite(heading_deg)
    return HeadingRecord(
        np.asarray(time_s[finite], dtype=float),
        np.radians(heading_deg[finite]),
        int(np.count_nonzero(~finite)),
    )


def _interval(bounds: tuple[float, float], scale: float, digits: int) -> str:
    return f"[{bounds[0] * scale:.{digits}f}, {bounds[1] * scale:.{digits}f}]"


def _rtt_summary(
    calibration: RttCalibration, speed_mps: float, slant_m: float, depth_difference_m: float
) -> list[str]:
    level = f"{calibration.confidence:.0%} CI"
    slant_var = slant_variance_m2(calibration.rtt_variance_s2, speed_mps)
    lines = [
        f"samples {calibration.samples_used} used, {calibration.samples_removed} outside the "
        f"band; {len(calibration.clusters)} distances",
        *(
            f"  {c.distance_m:9.2f} m: n {c.size:5d}, mean {c.mean_rtt_s * 1e3:9.4f} ms, "
            f"std {math.sqrt(c.variance_s2) * 1e3:.4f} ms"
            for c in calibration.clusters
        ),
        f"TAT {calibration.tat_s * 1e3:.4f} ms ± {calibration.tat_std_s * 1e3:.4f} ms "
        f"({level} {_interval(calibration.tat_ci_s, 1e3, 4)} ms)",
        f"sound speed {calibration.sound_speed_mps:.2f} m/s ± "
        f"{calibration.sound_speed_std_mps:.2f} m/s "
        f"({level} {_interval(calibration.sound_speed_ci_mps, 1.0, 2)} m/s)",
        f"pooled σ²_RTT {calibration.rtt_variance_s2 * 1e6:.4f} ms² "
        f"(σ {math.sqrt(calibration.rtt_variance_s2) * 1e3:.4f} ms)",
        f"σ²_R3D = (c/2)² σ²_RTT = {slant_var:.4f} m² at c = {speed_mps:.2f} m/s",
    ]
    if slant_m > abs(depth_difference_m):
        for model in InPlaneVariance:
            _, variance = in_plane_range(slant_m, depth_difference_m, 0.0, slant_var, model)
            lines.append(
                f"σ²_R = {variance:.4f} m² ({model.value}) at R3D {slant_m:g} m, "
                f"δz {depth_difference_m:g} m"
            )
    else:
        lines.append(f"no in-plane range: R3D {slant_m:g} m ≤ |δz| {abs(depth_difference_m):g} m")
    return lines


def _compass_summary(calibration: CompassCalibration, record: HeadingRecord) -> list[str]:
    return [
        f"samples {calibration.count} ({record.rows_dropped} non-finite rows dropped), "
        f"mean resultant length {calibration.mean_resultant_length:.6f}",
        f"circular mean heading {math.degrees(calibration.mean_rad):.3f} deg",
        f"variance of the wrapped deviations {calibration.variance_rad2:.4e} rad² "
        f"(σ {math.degrees(calibration.std_rad):.4f} deg)",
    ]


def _new_figure(rows: int) -> tuple[Any, Any]:
    figure_class, canvas_class = require_matplotlib()
    figure = figure_class(figsize=(7.0, 3.6 * rows), layout="constrained")
    canvas_class(figure)
    return figure, figure.subplots(rows, 1, squeeze=False)[:, 0]


def _rtt_figure(samples: RttSamples, calibration: RttCalibration) -> Any:
    figure, (fit_axes, error_axes) = _new_figure(2)
    fit_axes.plot(samples.distance_m, samples.rtt_s * 1e3, ".", markersize=2, alpha=0.4)
    line_d = np.array([0.0, float(samples.distance_m.max()) * 1.05])
    fit_axes.plot(line_d, (calibration.tat_s + calibration.slope_s_per_m * line_d) * 1e3, "k-")
    for cluster in calibration.clusters:
        fit_axes.annotate(
            f"{cluster.size} samples; Std: {math.sqrt(cluster.variance_s2) * 1e3:.4f} ms",
            (cluster.distance_m, cluster.mean_rtt_s * 1e3),
            textcoords="offset points", xytext=(-8, 10), ha="right", fontsize=8,
        )  # fmt: skip
    fit_axes.set(
        xlabel="distance (m)",
        ylabel="round-trip time (ms)",
        title=f"Estimated TAT: {calibration.tat_s * 1e3:.4f} ms; estimated speed of sound: "
        f"{calibration.sound_speed_mps:.1f} m/s (cf. report Fig. 14)",
    )
    fit_axes.title.set_fontsize(9)
    fit_axes.grid(True, alpha=0.3)
    residual = samples.rtt_s - (calibration.tat_s + calibration.slope_s_per_m * samples.distance_m)
    error_axes.hist(residual * 1e3, bins=80, density=True)
    error_axes.set(
        xlabel="RTT minus the regression line (ms)",
        ylabel="sample relative likelihood",
        title=f"Range error, {len(residual)} samples (cf. Fig. 16)",
    )
    error_axes.grid(True, alpha=0.3)
    return figure


def _compass_figure(record: HeadingRecord, calibration: CompassCalibration) -> Any:
    figure, (time_axes, hist_axes) = _new_figure(2)
    deviation_deg = np.degrees(wrap_angle_rad(record.heading_rad - calibration.mean_rad))
    time_axes.plot(record.time_s, deviation_deg, ".", markersize=3)
    time_axes.set(
        xlabel="time (s)",
        ylabel="heading − mean (deg)",
        title=f"Heading about the circular mean {math.degrees(calibration.mean_rad):.2f} deg",
    )
    time_axes.grid(True, alpha=0.3)
    hist_axes.hist(deviation_deg, bins=50, density=True)
    std_deg = math.degrees(calibration.std_rad)
    x = np.linspace(deviation_deg.min(), deviation_deg.max(), 200)
    if std_deg > 0.0:
        hist_axes.plot(x, np.exp(-0.5 * (x / std_deg) ** 2) / (std_deg * math.sqrt(2 * math.pi)))
    hist_axes.set(
        xlabel="heading error (deg)",
        ylabel="sample relative likelihood",
        title=f"σ²_ψ = {calibration.variance_rad2:.3e} rad², {calibration.count} samples "
        "(cf. report Fig. 17)",
    )
    hist_axes.grid(True, alpha=0.3)
    return figure


def _command(args: argparse.Namespace) -> str:
    return f"{_PROG} {args.kind}"


def _input(args: argparse.Namespace) -> Path:
    return args.csv if args.kind == "rtt" else args.log


def _write(args: argparse.Namespace, name: str, text: str, figure: Any | None) -> None:
    def write(folder: Path) -> None:
        (folder / f"{name}.yaml").write_text(text, encoding="utf-8")
        if figure is not None:
            figure.savefig(folder / f"{name}.png", dpi=120)

    out = write_output_folder(
        args.out, [_input(args)], command=_command(args), force=args.force, write=write
    )
    for suffix in (".yaml", ".png") if figure is not None else (".yaml",):
        print(f"wrote {out / name}{suffix}")


def _run(args: argparse.Namespace) -> None:
    if args.plot:
        if args.out is None:
            raise LblError("--plot needs --out DIR")
        require_matplotlib()
    if args.out is not None:
        check_output_folder(args.out, [_input(args)], command=_command(args), force=args.force)
    if args.kind == "rtt":
        samples = read_rtt_calibration(args.csv)
        band = None if args.band_ms is None else args.band_ms * 1e-3
        calibration = calibrate_rtt(*samples, confidence=args.confidence, outlier_band_s=band)
        speed = calibration.sound_speed_mps if args.sound_speed is None else args.sound_speed
        lines = _rtt_summary(calibration, speed, args.slant_range, args.depth_difference)
        fragment = rtt_config_fragment(calibration, args.sound_speed)
        comments = [
            f"lbl calibrate rtt {args.csv}: {calibration.samples_used} samples at "
            f"{len(calibration.clusters)} distances.",
            f"Calibrated sound speed {calibration.sound_speed_mps:.2f} m/s; constant_mps below "
            "is the operating site's (--sound-speed), ignored if a profile is configured.",
        ]
        figure = _rtt_figure(samples, calibration) if args.plot else None
        name = "rtt_calibration"
    else:
        record = read_heading_log(args.log)
        compass = calibrate_compass(record.heading_rad)
        lines = _compass_summary(compass, record)
        fragment = compass_config_fragment(compass)
        comments = [f"lbl calibrate compass {args.log}: {compass.count} headings."]
        figure = _compass_figure(record, compass) if args.plot else None
        name = "compass_calibration"
    print("\n".join(lines))
    text = fragment_yaml(fragment, comments)
    if args.out is None:
        print(f"\n{text}", end="")
    else:
        _write(args, name, text, figure)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lbl calibrate``; returns the exit status (0 ok, 2 on any error)."""
    args = _parser().parse_args(argv)
    return exit_status(_PROG, lambda: _run(args))


if __name__ == "__main__":
    sys.exit(main())
