"""The report's Section 5 simulation: LS every third range > EKF > EKF + RTS in planar error.

Seeds are fixed; the margins were calibrated on them (per seed EKF/LS ≤ 0.42 and
RTS/EKF ≤ 0.68 observed; means LS 4.13 m, EKF 1.64 m, EKF + RTS 0.84 m).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from lbl_estimator.smoother import rts_smooth
from lbl_estimator.static_fix import least_squares_fix
from lbl_estimator.supervisor import TrackSupervisor
from lbl_estimator.types import MotionModel
from sim.section5 import filter_config, simulate, truth_state

SEEDS = (0, 1, 2, 3, 4, 5)
#: The seeds as test parameters: seed 0 in the quick tier, the others with ``make test`` (a run
#: of the filter and smoother over Section 5 is about a second each).
SEED_PARAMS = [0, *(pytest.param(seed, marks=pytest.mark.slow) for seed in SEEDS[1:])]
SETTLE_S = 180.0  # RMSE over the run after the first 3 minutes
TRUE_VELOCITIES = (0.3, 0.1, -0.2)  # Va, Vx, Vy


def _rmse(errors: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(errors))))


@functools.cache
def _section5(seed: int, model: MotionModel) -> dict:
    run = simulate(seed=seed)
    track = TrackSupervisor(filter_config({"motion_model": model}))
    items = [(r.time_s, 0, r) for r in run.ranges] + [(a.time_s, 1, a) for a in run.attitude]
    for _, kind, item in sorted(items, key=lambda i: i[:2]):
        if kind == 0:
            track.add_range(item)
        else:
            track.add_heading(item.time_s, item.heading_rad)
    history = track.history()
    smoothed = rts_smooth(history)
    truth = truth_state(run.config, history.time_s)
    ekf_error = np.hypot(*(history.x_post[:, :2] - truth[:, :2]).T)
    rts_error = np.hypot(*(smoothed.x[:, :2] - truth[:, :2]).T)

    ls_error = []
    for k in range(0, len(run.ranges) - 2, 3):  # a static fix after every third range
        triple = run.ranges[k : k + 3]
        fix = least_squares_fix(
            np.array([(r.beacon_north_m, r.beacon_east_m) for r in triple]),
            np.array([r.range_m for r in triple]),
            np.array([r.variance_m2 for r in triple]),
            time_s=triple[-1].time_s,
        )
        if fix.time_s > SETTLE_S:
            true_ne = truth_state(run.config, fix.time_s)[:2]
            ls_error.append(np.hypot(fix.north_m - true_ne[0], fix.east_m - true_ne[1]))
    settled = (history.kind == "range") & (history.time_s > SETTLE_S)
    return {
        "time_s": history.time_s,
        "ekf_error": ekf_error,
        "ls": _rmse(np.array(ls_error)),
        "ekf": _rmse(ekf_error[settled]),
        "rts": _rmse(rts_error[settled]),
        "final_velocity_error": np.abs(history.x_post[-1, 3:6] - TRUE_VELOCITIES),
        "smoothed_velocity_error": np.abs(smoothed.x[settled, 3:6] - TRUE_VELOCITIES),
    }


MODELS = [MotionModel.REPORT, MotionModel.TURN_RATE_STATE]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@pytest.mark.parametrize("seed", SEED_PARAMS)
def test_ls_worse_than_ekf_worse_than_ekf_rts(seed, model):
    result = _section5(seed, model)
    assert result["ekf"] <= 0.65 * result["ls"]
    assert result["rts"] <= 0.8 * result["ekf"]


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_mean_rmse_ordering_over_seeds(model):
    mean = {k: np.mean([_section5(s, model)[k] for s in SEEDS]) for k in ("ls", "ekf", "rts")}
    assert mean["ekf"] <= 0.5 * mean["ls"]
    assert mean["rts"] <= 0.65 * mean["ekf"]
    assert 3.0 < mean["ls"] < 5.5  # σ_R = √10 m over this geometry


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@pytest.mark.parametrize("seed", SEED_PARAMS)
def test_velocities_converge_within_3_cm_per_s(seed, model):
    result = _section5(seed, model)
    assert (result["final_velocity_error"] < 0.03).all()
    assert (result["smoothed_velocity_error"] < 0.03).all()


@pytest.mark.parametrize("seed", SEED_PARAMS)
def test_ekf_error_decreases_after_convergence(seed):
    result = _section5(seed, MotionModel.REPORT)
    t, error = result["time_s"], result["ekf_error"]
    early, late = error[t < SETTLE_S].mean(), error[t > 600.0].mean()
    assert early >= 1.15 * late
