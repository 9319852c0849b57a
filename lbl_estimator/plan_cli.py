"""``lbl plan``: geometry of a beacon array before deployment (report Secs. 2.3, 3.1, Fig. 4a).

    lbl plan --beacons B.csv [--depth D] [--config C.yaml] [--range-std M]
             [--margin M | --area N_MIN N_MAX E_MIN E_MAX] [--points N] [--candidates N]
             [--objective mean|worst] [--out DIR] [--force]

B.csv: ``beacon_id,north_m,east_m,depth_m`` in a local frame (m, depth positive down), the
frame of the pings CSV. The slot window, lockout, TAT, sound speed (the constant, or a
profile's harmonic mean) and the range noise come from the estimator configuration (``--config``,
default the packaged one; noise.range_variance_m2, or (c/2)² rtt_variance_s2); ``--range-std``
overrides the noise. D: glider depth for the window coverage, m (default 0).

Prints a summary: the window's slant-range band, the share of the area where every node's reply
fits the window, |Cθ| and the static-fix error (DRMS, 1-σ ellipse) over the area and at the
centroid, and the added buoy position that minimises the mean (or worst) |Cθ| over the area.
With ``--out DIR``: also ``DIR/plan_summary.txt`` and ``DIR/plan.png`` (contour maps of |Cθ| and
DRMS with the coverage outline and the suggested buoy; matplotlib, the ``plot`` extra), written
all or nothing (``outputs.write_output_folder``): an existing DIR is replaced only with
``--force`` and only if ``lbl plan`` wrote it, and DIR may not be or hold an input. Errors: one
line on stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lbl_estimator.config import load_config, nominal_sound_speed_mps, sound_speed_model
from lbl_estimator.errors import LblError, exit_status
from lbl_estimator.outputs import check_output_folder, write_output_folder
from lbl_estimator.planning import (
    BEACON_COLUMNS,
    Area,
    Beacon,
    BuoySuggestion,
    ErrorMaps,
    Objective,
    SlotWindow,
    error_maps,
    read_beacons,
    slot_coverage,
    suggest_buoy,
)
from lbl_estimator.plots import require_matplotlib
from lbl_estimator.ranging import slant_variance_m2

__all__ = ["main"]

_PROG = "lbl plan"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Figure of merit, static-fix error and slot-window coverage of a beacon "
        "array, and where an added buoy helps most (Techy, Morgansen, Woolsey 2010).",
    )
    parser.add_argument(
        "--beacons", type=Path, required=True, metavar="B.csv", help=",".join(BEACON_COLUMNS)
    )
    parser.add_argument("--depth", type=float, default=0.0, metavar="D", help="glider depth, m")
    parser.add_argument("--config", type=Path, metavar="C.yaml", help="estimator configuration")
    parser.add_argument("--range-std", type=float, metavar="M", help="in-plane range σ, m")
    extent = parser.add_mutually_exclusive_group()
    extent.add_argument(
        "--margin", type=float, metavar="M",
        help="area = beacons' bounding box widened by M, m (default: half its larger side)",
    )  # fmt: skip
    extent.add_argument(
        "--area", type=float, nargs=4, metavar=("N_MIN", "N_MAX", "E_MIN", "E_MAX"),
        help="operating area, m",
    )  # fmt: skip
    parser.add_argument("--points", type=int, default=101, help="grid points a side (101)")
    parser.add_argument(
        "--candidates", type=int, default=25, help="candidate buoy positions a side (25)"
    )
    parser.add_argument(
        "--objective",
        choices=[member.value for member in Objective],
        default=Objective.MEAN.value,
        help="|Cθ| statistic over the area the added buoy minimises (mean)",
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="write plan_summary.txt, plan.png")
    parser.add_argument("--force", action="store_true", help="replace lbl plan's earlier DIR")
    return parser


def _area(args: argparse.Namespace, beacons: Sequence[Beacon]) -> Area:
    if args.area is not None:
        north_min, north_max, east_min, east_max = args.area
        return Area(north_min, north_max, east_min, east_max, args.points)
    if args.margin is None:
        sides = (
            max(b.north_m for b in beacons) - min(b.north_m for b in beacons),
            max(b.east_m for b in beacons) - min(b.east_m for b in beacons),
        )
        return Area.around(beacons, max(max(sides) / 2.0, 100.0), args.points)
    return Area.around(beacons, args.margin, args.points)


def _window_and_variance(args: argparse.Namespace) -> tuple[SlotWindow, float, str | None]:
    """The slot window, the range variance (m²) and the CTD file the configuration names."""
    config = load_config(args.config)
    ctd_path = config.sound_speed.ctd_path
    speed = nominal_sound_speed_mps(sound_speed_model(config.sound_speed))
    window = SlotWindow(config.gates.window_s, config.gates.lockout_s, config.tat_s, speed)
    if args.range_std is not None:
        if not (math.isfinite(args.range_std) and args.range_std > 0.0):
            raise LblError(f"--range-std must be a positive number, got {args.range_std}")
        return window, args.range_std**2, ctd_path
    if config.noise.range_variance_m2 is not None:
        return window, config.noise.range_variance_m2, ctd_path
    assert config.noise.rtt_variance_s2 is not None  # the configuration gives exactly one
    return window, slant_variance_m2(config.noise.rtt_variance_s2, speed), ctd_path


def _stats(values: np.ndarray, unit: str, digits: str) -> str:
    return (
        f"min {np.min(values):{digits}}, median {np.median(values):{digits}}, "
        f"max {np.max(values):{digits}} {unit}"
    )


@dataclass(frozen=True, eq=False)
class _Plan:
    """Everything a plan reports (grids of the area's shape)."""

    beacons: tuple[Beacon, ...]
    area: Area
    depth_m: float
    window: SlotWindow
    range_variance_m2: float
    maps: ErrorMaps
    covered: np.ndarray
    suggestion: BuoySuggestion
    covered_with_buoy: np.ndarray


def _summary_lines(plan: _Plan) -> list[str]:
    beacons, area, window, suggestion = plan.beacons, plan.area, plan.window, plan.suggestion
    centroid = (np.mean([b.north_m for b in beacons]), np.mean([b.east_m for b in beacons]))
    at_centroid = error_maps(beacons, *centroid, plan.range_variance_m2)
    objective = "mean" if suggestion.objective is Objective.MEAN else "worst"
    return [
        f"beacons {len(beacons)} (ids {', '.join(str(b.beacon_id) for b in beacons)}); area "
        f"north [{area.north_min_m:g}, {area.north_max_m:g}] m, east [{area.east_min_m:g}, "
        f"{area.east_max_m:g}] m, {area.points}×{area.points} points",
        f"range σ {math.sqrt(plan.range_variance_m2):.3f} m (σ² {plan.range_variance_m2:g} m²)",
        f"slot window {window.window_s:g} s, lockout {window.lockout_s:g} s, TAT "
        f"{window.tat_s * 1e3:g} ms, c {window.sound_speed_mps:.1f} m/s: replies accepted for "
        f"slant ranges {window.min_slant_range_m:.0f} to {window.max_slant_range_m:.0f} m",
        f"coverage at glider depth {plan.depth_m:g} m: {plan.covered.mean():.1%} of the area has "
        "every node within the window",
        f"|Cθ| over the area: {_stats(plan.maps.figure_of_merit_m4, 'm⁴', '.3g')}",
        f"DRMS sqrt(tr Cθ) over the area: {_stats(plan.maps.drms_m, 'm', '.2f')}",
        f"1-σ ellipse semi-major axis over the area: {_stats(plan.maps.semi_major_m, 'm', '.2f')}",
        f"at the centroid ({centroid[0]:.1f}, {centroid[1]:.1f}) m: |Cθ| "
        f"{float(at_centroid.figure_of_merit_m4):.3g} m⁴, DRMS {float(at_centroid.drms_m):.2f} "
        f"m, ellipse {float(at_centroid.semi_major_m):.2f} × "
        f"{float(at_centroid.semi_minor_m):.2f} m",
        f"added buoy: north {suggestion.north_m:.1f} m, east {suggestion.east_m:.1f} m, depth "
        f"{suggestion.depth_m:g} m; {objective} |Cθ| over the covered area "
        f"{suggestion.before_m4:.3g} → {suggestion.after_m4:.3g} m⁴; coverage with it "
        f"{plan.covered_with_buoy.mean():.1%}",
    ]


def _contour(axes: Any, area: Area, values: np.ndarray, label: str) -> None:
    finite = values[np.isfinite(values)]
    levels = np.geomspace(finite.min(), np.percentile(finite, 99), 12)
    shown = np.clip(np.where(np.isfinite(values), values, levels[-1]), levels[0], levels[-1])
    filled = axes.contourf(area.east_m, area.north_m, np.log10(shown), np.log10(levels))
    axes.figure.colorbar(filled, ax=axes, label=f"log10 {label}")


def _map_figure(plan: _Plan) -> Any:
    figure_class, canvas_class = require_matplotlib()
    figure = figure_class(figsize=(12.0, 5.5), layout="constrained")
    canvas_class(figure)
    panels = figure.subplots(1, 2)
    area, suggestion, covered = plan.area, plan.suggestion, plan.covered
    titles = ("|Cθ| (m⁴), cf. report Fig. 4a", "DRMS sqrt(tr Cθ) (m)")
    values = (plan.maps.figure_of_merit_m4, plan.maps.drms_m)
    for axes, value, title in zip(panels, values, titles, strict=True):
        _contour(axes, area, value, title.split(" (")[0])
        if covered.any() and not covered.all():
            axes.contour(area.east_m, area.north_m, covered.astype(float), [0.5], colors="white")
        axes.plot([b.east_m for b in plan.beacons], [b.north_m for b in plan.beacons], "k^",
                  label="nodes")  # fmt: skip
        for beacon in plan.beacons:
            axes.annotate(str(beacon.beacon_id), (beacon.east_m, beacon.north_m), xytext=(4, 4),
                          textcoords="offset points")  # fmt: skip
        axes.plot(suggestion.east_m, suggestion.north_m, "r*", markersize=14, label="add a buoy")
        axes.set(xlabel="east (m)", ylabel="north (m)", title=title)
        axes.set_aspect("equal")
        axes.legend(loc="lower right", fontsize=8)
    figure.suptitle("White line: edge of the slot-window coverage (every node within the window)")
    return figure


def _run(args: argparse.Namespace) -> None:
    inputs = [args.beacons, args.config]
    if args.out is not None:
        require_matplotlib()
        check_output_folder(args.out, inputs, command=_PROG, force=args.force)
    beacons = read_beacons(args.beacons)
    window, variance, ctd_path = _window_and_variance(args)
    inputs.append(ctd_path)
    area = _area(args, beacons)
    north, east = area.mesh()
    suggestion = suggest_buoy(
        beacons,
        area,
        variance,
        objective=Objective(args.objective),
        candidates=args.candidates,
        coverage=(args.depth, window),
    )
    added = Beacon(
        max(b.beacon_id for b in beacons) + 1,
        suggestion.north_m,
        suggestion.east_m,
        suggestion.depth_m,
    )
    plan = _Plan(
        beacons=beacons,
        area=area,
        depth_m=args.depth,
        window=window,
        range_variance_m2=variance,
        maps=error_maps(beacons, north, east, variance),
        covered=slot_coverage(beacons, north, east, args.depth, window),
        suggestion=suggestion,
        covered_with_buoy=slot_coverage((*beacons, added), north, east, args.depth, window),
    )
    lines = _summary_lines(plan)
    print("\n".join(lines))
    if args.out is not None:

        def write(folder: Path) -> None:
            (folder / "plan_summary.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
            _map_figure(plan).savefig(folder / "plan.png", dpi=120)

        out = write_output_folder(args.out, inputs, command=_PROG, force=args.force, write=write)
        for name in ("plan_summary.txt", "plan.png"):
            print(f"wrote {out / name}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lbl plan``; returns the exit status (0 ok, 2 on any error)."""
    args = _parser().parse_args(argv)
    return exit_status(_PROG, lambda: _run(args))


if __name__ == "__main__":
    sys.exit(main())
