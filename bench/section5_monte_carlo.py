"""Monte Carlo of the report's Section 5 scenario: LS, EKF, EKF+RTS, turn-rate EKF+RTS, batch MAP.

Prints, over ``--seeds`` noise realisations (default 20) of ``sim.section5``:

* planar RMSE of each method, pooled over runs (sqrt of the mean squared error), after the
  convergence window (t ≥ ``--window`` s, default 180 s) and over the whole run;
* final |Va − 0.3|, |Vx − 0.1|, |Vy + 0.2| (mean over runs);
* the Cramér–Rao bounds, as sqrt(mean over the same epochs of the trace of the planar bound):
  "CRB true model" — deterministic constant turn, 7 unknown constants (the truth's own model);
  "PCRB report model" — the report's random-walk model with its W, as its filter assumes it;
  filtered bounds for the filters, smoothed bounds for the smoothers; and RMSE / bound;
* filter consistency: the NEES averaged over runs at each epoch, its mean over the window and
  the fraction of epochs inside the 95 % band chi2.ppf([0.025, 0.975], M·d) / M;
* wall times, and the batch smoother's time on an 8 h record (14,400 epochs).

Run: ``.venv/bin/python bench/section5_monte_carlo.py [--seeds 20]``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lbl_estimator.batch import (
    BatchConfig,
    batch_map_smooth,
    build_record,
    initial_from_fixes,
    initial_from_track,
    wrap_angle,
)
from lbl_estimator.bounds import (
    chi2_band,
    constant_turn_crb,
    nees,
    random_walk_crb,
    rmse_bound,
)
from lbl_estimator.config import EstimatorConfig
from lbl_estimator.constants import (
    SECTION5_CURRENT_EAST_MPS,
    SECTION5_CURRENT_NORTH_MPS,
    SECTION5_SPEED_MPS,
)
from lbl_estimator.smoother import rts_smooth
from lbl_estimator.static_fix import fix_from_ranges, group_into_cycles
from lbl_estimator.supervisor import TrackSupervisor
from lbl_estimator.types import AttitudeSample, RangeMeasurement
from sim.section5 import Section5Config, filter_config, simulate, truth_state

TRUE_VELOCITIES = np.array(  # Va, Vx, Vy of Section 5, m/s
    [SECTION5_SPEED_MPS, SECTION5_CURRENT_NORTH_MPS, SECTION5_CURRENT_EAST_MPS]
)

REPORT_EKF = filter_config()
# The turn-rate EKF with the batch smoother's (small) random walks: the model closest to the truth.
BATCH = BatchConfig(prior_std=REPORT_EKF.initial_state.std)
TURN_RATE_EKF = filter_config(
    {
        "motion_model": "turn_rate_state",
        "noise": {"process_noise_psd": BATCH.psd[:6], "turn_rate_psd": BATCH.psd[6]},
    }
)
TURN_RATE_EKF_REPORT_W = filter_config({"motion_model": "turn_rate_state"})


class Estimate(NamedTuple):
    """One method's output on one run: times (n,), states (n, d), covariances (n, d, d) or None."""

    time_s: np.ndarray
    x: np.ndarray
    P: np.ndarray | None


@dataclass
class MethodStats:
    """Accumulated figures of one method over the runs."""

    bound: str  # "filtered" or "smoothed": which bound it is compared with
    squared_window: list[tuple[float, int]]  # (sum of squared planar errors, epochs) per run
    squared_all: list[tuple[float, int]]
    velocity_errors: list[np.ndarray]
    nees_position: dict[float, list[float]]
    nees_full: dict[float, list[float]]
    seconds: float = 0.0
    dim: int = 2


def _new_stats(bound: str) -> MethodStats:
    return MethodStats(bound, [], [], [], {}, {})


def run_filter(
    config: EstimatorConfig,
    ranges: Sequence[RangeMeasurement],
    attitude: Sequence[AttitudeSample],
) -> TrackSupervisor:
    """Feed ranges and compass readings to the filter in time order (compass first on ties)."""
    events = sorted(
        [(m.time_s, 1, m) for m in ranges] + [(a.time_s, 0, a) for a in attitude],
        key=lambda event: (event[0], event[1]),
    )
    filt = TrackSupervisor(config)
    for _, _, item in events:
        if isinstance(item, RangeMeasurement):
            filt.add_range(item)
        else:
            filt.add_heading(item.time_s, item.heading_rad)
    return filt


def state_errors(config: Section5Config, estimate: Estimate) -> np.ndarray:
    """Estimate minus truth (heading wrapped); the 7th column, if any, against the true ω."""
    truth = truth_state(config, estimate.time_s)
    dim = estimate.x.shape[1]
    if dim == 7:
        truth = np.column_stack([truth, np.full(len(truth), config.turn_rate_rps)])
    errors = estimate.x - truth[:, :dim]
    if dim > 2:
        errors[:, 2] = wrap_angle(errors[:, 2])
    return errors


def accumulate(
    stats: MethodStats, config: Section5Config, estimate: Estimate, window_s: float
) -> None:
    """Add one run's squared errors, final velocity errors and NEES per epoch to ``stats``."""
    errors = state_errors(config, estimate)
    squared = np.sum(errors[:, :2] ** 2, axis=1)
    in_window = estimate.time_s >= window_s
    stats.squared_window.append((float(np.sum(squared[in_window])), int(np.sum(in_window))))
    stats.squared_all.append((float(np.sum(squared)), len(squared)))
    stats.dim = estimate.x.shape[1]
    if estimate.x.shape[1] > 2:
        stats.velocity_errors.append(np.abs(errors[-1, 3:6]))
    if estimate.P is not None:
        position = nees(errors[:, :2], estimate.P[:, :2, :2])
        full = nees(errors, estimate.P)
        for t, p, f in zip(np.round(estimate.time_s, 3), position, full, strict=True):
            stats.nees_position.setdefault(float(t), []).append(float(p))
            stats.nees_full.setdefault(float(t), []).append(float(f))


def pooled_rmse(sums_and_counts: list[tuple[float, int]]) -> float:
    """sqrt(Σ squared errors / Σ epochs) over the runs."""
    return math.sqrt(sum(s for s, _ in sums_and_counts) / sum(n for _, n in sums_and_counts))


def nees_summary(per_epoch: dict[float, list[float]], dof: int, window_s: float) -> str:
    """Mean over window epochs of the run-averaged NEES, and the share inside the 95 % band."""
    if not per_epoch:
        return "—"
    averages, inside = [], 0
    for t, values in per_epoch.items():
        if t < window_s:
            continue
        average = float(np.mean(values))
        low, high = chi2_band(dof, len(values))
        averages.append(average)
        inside += low <= average <= high
    low, high = chi2_band(dof, max(len(v) for v in per_epoch.values()))
    return (
        f"{np.mean(averages):6.2f} (d={dof}, band {low:.2f}-{high:.2f}, "
        f"{100.0 * inside / len(averages):3.0f}% of epochs in band)"
    )


def run_methods(
    config: Section5Config, seed: int, stats: dict[str, MethodStats], window_s: float
) -> None:
    """All methods on one seeded run."""
    run = simulate(config, seed)

    start = time.perf_counter()
    cycles = [c for c in group_into_cycles(run.ranges) if len({m.beacon_id for m in c}) >= 3]
    fixes = [fix_from_ranges(c) for c in cycles]
    fix_time = np.array([f.time_s for f in fixes])
    fix_ne = np.array([(f.north_m, f.east_m) for f in fixes])
    stats["LS fixes"].seconds += time.perf_counter() - start
    accumulate(stats["LS fixes"], config, Estimate(fix_time, fix_ne, None), window_s)

    smoothed_report = None
    for name, filter_settings in (
        ("EKF (report)", REPORT_EKF),
        ("EKF+ω (report W)", TURN_RATE_EKF_REPORT_W),
        ("EKF+ω (small W)", TURN_RATE_EKF),
    ):
        start = time.perf_counter()
        history = run_filter(filter_settings, run.ranges, run.attitude).history()
        stats[name].seconds += time.perf_counter() - start
        accumulate(
            stats[name], config, Estimate(history.time_s, history.x_post, history.P_post), window_s
        )
        start = time.perf_counter()
        smoothed = rts_smooth(history)
        stats[f"{name} + RTS"].seconds += time.perf_counter() - start
        accumulate(
            stats[f"{name} + RTS"], config, Estimate(smoothed.time_s, smoothed.x, smoothed.P),
            window_s,
        )  # fmt: skip
        if filter_settings is REPORT_EKF:
            smoothed_report = smoothed

    assert smoothed_report is not None
    record = build_record(run.ranges, run.attitude, BATCH)
    for name, guess in (
        ("batch MAP (from RTS)", initial_from_track(record, smoothed_report.time_s,
                                                    smoothed_report.x)),
        ("batch MAP (from fixes)", initial_from_fixes(record, fix_time, fix_ne)),
    ):  # fmt: skip
        start = time.perf_counter()
        result = batch_map_smooth(record, guess, BATCH)
        stats[name].seconds += time.perf_counter() - start
        accumulate(stats[name], config, Estimate(result.time_s, result.x, result.P), window_s)


def scenario_bounds(config: Section5Config) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(epoch times, filtered, smoothed) bound covariances of the scenario, by bound name."""
    run = simulate(config, 0)  # the measurement schedule does not depend on the noise
    record = build_record(run.ranges, run.attitude, BATCH)
    truth = np.column_stack(
        [truth_state(config, record.time_s), np.full(len(record.time_s), config.turn_rate_rps)]
    )
    prior = np.diag(np.square(REPORT_EKF.initial_state.std))
    true_model = constant_turn_crb(record, truth, prior)
    report = random_walk_crb(
        record, truth, REPORT_EKF.noise.process_noise_psd, prior[:6, :6], turn_rate_state=False
    )
    batch_model = random_walk_crb(record, truth, BATCH.psd, prior, turn_rate_state=True)
    return {
        "CRB true model (constant turn, 7 constants)": (
            record.time_s, true_model.filtered, true_model.smoothed
        ),
        "PCRB report model (6 states, report W, ω unknown)": (
            record.time_s, report.filtered, report.smoothed
        ),
        "PCRB batch/EKF+ω model (7 states, small W)": (
            record.time_s, batch_model.filtered, batch_model.smoothed
        ),
    }  # fmt: skip


def eight_hour_timing(seed: int) -> str:
    """Batch smoother on an 8 h record started from static fixes: epochs and wall times."""
    config = Section5Config(duration_s=8 * 3600.0)
    run = simulate(config, seed)
    start = time.perf_counter()
    record = build_record(run.ranges, run.attitude, BATCH)
    fixes = [
        fix_from_ranges(c)
        for c in group_into_cycles(run.ranges)
        if len({m.beacon_id for m in c}) >= 3
    ]
    guess = initial_from_fixes(
        record,
        np.array([f.time_s for f in fixes]),
        np.array([(f.north_m, f.east_m) for f in fixes]),
    )
    result = batch_map_smooth(record, guess, BATCH)
    total = time.perf_counter() - start
    errors = result.x[:, :2] - truth_state(config, result.time_s)[:, :2]
    rmse = math.sqrt(float(np.mean(np.sum(errors**2, axis=1))))
    return (
        f"8 h record: {len(record.time_s)} epochs, {result.nfev} evaluations, solve "
        f"{result.solve_time_s:.2f} s, total with covariance and fixes {total:.2f} s, "
        f"RMSE {rmse:.2f} m, cost/measurements {result.cost / result.n_measurements:.3f}"
    )


def main(argv: list[str] | None = None) -> int:
    """Run the Monte Carlo and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="number of runs (default 20)")
    parser.add_argument("--window", type=float, default=180.0, help="convergence window, s")
    parser.add_argument("--no-8h", action="store_true", help="skip the 8 h timing run")
    args = parser.parse_args(argv)
    config = Section5Config()
    wall = time.perf_counter()

    names = {
        "LS fixes": "filtered",
        "EKF (report)": "filtered",
        "EKF (report) + RTS": "smoothed",
        "EKF+ω (report W)": "filtered",
        "EKF+ω (report W) + RTS": "smoothed",
        "EKF+ω (small W)": "filtered",
        "EKF+ω (small W) + RTS": "smoothed",
        "batch MAP (from RTS)": "smoothed",
        "batch MAP (from fixes)": "smoothed",
    }
    stats = {name: _new_stats(bound) for name, bound in names.items()}
    for seed in range(args.seeds):
        run_methods(config, seed, stats, args.window)
    bounds = scenario_bounds(config)

    print(f"Section 5 Monte Carlo: {args.seeds} seeds, window t >= {args.window:.0f} s")
    print("\nCramér–Rao bounds, sqrt(mean trace of planar 2x2 bound), m:")
    scalar: dict[str, dict[str, tuple[float, float]]] = {}
    for name, (t, filtered, smoothed) in bounds.items():
        window = t >= args.window
        scalar[name] = {
            "filtered": (rmse_bound(filtered, window), rmse_bound(filtered)),
            "smoothed": (rmse_bound(smoothed, window), rmse_bound(smoothed)),
        }
        print(
            f"  {name:52s} filtered {scalar[name]['filtered'][0]:.3f} "
            f"(whole run {scalar[name]['filtered'][1]:.3f}), smoothed "
            f"{scalar[name]['smoothed'][0]:.3f} (whole run {scalar[name]['smoothed'][1]:.3f})"
        )
    true_name, report_name, _ = bounds
    print(
        "\nRMSE (pooled over runs) after the window and over the whole run; ratios against the "
        "filtered bound for filters and the smoothed bound for smoothers (LS: filtered)."
    )
    header = (
        f"{'method':24s} {'RMSE win':>8s} {'whole':>7s} {'/CRBtrue':>8s} {'/PCRBrep':>8s} "
        f"{'|dVa|':>7s} {'|dVx|':>7s} {'|dVy|':>7s} {'time/run':>9s}"
    )
    print(header)
    for name, s in stats.items():
        rmse_window, rmse_all = pooled_rmse(s.squared_window), pooled_rmse(s.squared_all)
        velocity = np.mean(s.velocity_errors, axis=0) if s.velocity_errors else np.full(3, np.nan)
        print(
            f"{name:24s} {rmse_window:8.3f} {rmse_all:7.3f} "
            f"{rmse_window / scalar[true_name][s.bound][0]:8.2f} "
            f"{rmse_window / scalar[report_name][s.bound][0]:8.2f} "
            f"{velocity[0]:7.4f} {velocity[1]:7.4f} {velocity[2]:7.4f} "
            f"{1000.0 * s.seconds / args.seeds:7.0f}ms"
        )
    print("\nAverage NEES over runs (mean over the window epochs), 95 % band for M runs:")
    for name, s in stats.items():
        if not s.nees_position:
            continue
        print(f"  {name:24s} position {nees_summary(s.nees_position, 2, args.window)}")
        print(f"  {'':24s} full     {nees_summary(s.nees_full, s.dim, args.window)}")
    if not args.no_8h:
        print("\n" + eight_hour_timing(seed=1))
    print(f"\nwall time {time.perf_counter() - wall:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
