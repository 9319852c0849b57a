"""Range biases as first-order Gauss-Markov states: their transition, and their σ and τ
estimated from a record whose round trips carry a known correlated error."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lbl_estimator import ekf, pipeline
from lbl_estimator.config import config_from_mapping
from lbl_estimator.pipeline import estimate
from lbl_estimator.readers.csv_logs import Truth
from lbl_estimator.types import StateIndex
from sim.section5 import Section5Config, Section5Run, simulate

BIAS_STD_M = 1.0
BIAS_TIME_S = 300.0


def test_bias_step_keeps_the_stationary_variance() -> None:
    for h in (0.01, 4.0, 200.0, 1e5):
        a, q = ekf.bias_step(0.5, 200.0, h)
        assert a == pytest.approx(math.exp(-h / 200.0))
        assert a * a * 0.25 + q == pytest.approx(0.25)


#: The 2-hour Section 5 record with 0.3 m white range noise.
TWO_HOURS = Section5Config(duration_s=7200.0, range_variance_m2=0.09)


def _biased_run(seed: int, config: Section5Config = TWO_HOURS) -> tuple[Section5Run, list, float]:
    """A Section 5 record (by default 2 hours, 0.3 m white range noise) whose round trips all
    carry one Gauss-Markov range error of BIAS_STD_M and BIAS_TIME_S: the run as simulated,
    the biased pings, and the error's realised RMS, m."""
    run = simulate(config, seed=seed)
    rng = np.random.default_rng(seed + 100)
    bias, last_s, pings, biases = 0.0, None, [], []
    for ping in run.pings:
        if last_s is not None:
            a = math.exp(-(ping.time_s - last_s) / BIAS_TIME_S)
            bias = a * bias + BIAS_STD_M * math.sqrt(1.0 - a * a) * rng.standard_normal()
        else:
            bias = BIAS_STD_M * rng.standard_normal()
        last_s = ping.time_s
        biases.append(bias)
        rtt = None if ping.rtt_s is None else ping.rtt_s + 2.0 * bias / config.sound_speed_mps
        pings.append(dataclasses.replace(ping, rtt_s=rtt))
    return run, pings, float(np.sqrt(np.mean(np.square(biases))))


#: 20 min started 1.5 km south, outside the beacon triangle, where one bias on every range
#: moves a fix by more than a metre per metre.
OUTSIDE_THE_TRIANGLE = Section5Config(
    duration_s=1200.0, range_variance_m2=0.09, start_north_m=-1500.0
)
#: The noise the biased records are simulated with, given to the estimator as known.
KNOWN_NOISE = {
    "range_variance_m2": 0.09,
    "range_bias_std_m": BIAS_STD_M,
    "range_bias_time_s": BIAS_TIME_S,
}


def _truth_of(run: Section5Run) -> Truth:
    """The simulated glider's north/east track of ``run``."""
    states = run.truth
    return Truth(run.truth_time_s, states[:, StateIndex.NORTH], states[:, StateIndex.EAST])


@pytest.mark.slow  # an EM over a 2 h record: 30 s
def test_the_estimated_bias_matches_the_simulated_one() -> None:
    """EM recovers the bias's spread to 25 % of what the record realised (0.77 m for the
    1 m process over 2 h: about 24 correlation times) and its correlation time within a
    factor 4 (EM approaches τ slowly from above: 1,100 s after 8 passes, 750 s after 20), and
    the white range noise to 35 %."""
    run, pings, realised_m = _biased_run(seed=3)
    config = config_from_mapping(
        {
            "range_model": "slant",
            "range_bias": "common",
            "choose_motion_model": False,
            "noise": {"estimate": True, "estimate_iterations": 8},
        }
    )
    noise = estimate(pings, run.attitude, config).config.noise
    assert noise.range_bias_std_m == pytest.approx(realised_m, rel=0.25)
    assert BIAS_TIME_S / 4.0 < noise.range_bias_time_s < BIAS_TIME_S * 4.0
    assert math.sqrt(noise.range_variance_m2) == pytest.approx(0.3, rel=0.35)


def test_a_good_track_is_not_worse_than_fixes_moved_by_the_common_bias() -> None:
    """Outside the beacon triangle one bias on every range moves a fix by ~1.2 m per m, which
    the fix's covariance from the 0.3 m white noise alone does not hold: the track (0.47 m
    RMSE against the fixes' 0.83 m, seed 3) was called worse than the fixes (57 % of them
    beyond the 99 % quantile, median excess 12.3); with the bias in the fix's covariance 1 %
    and 0.98. The same track moved 2 m east is worse, and said so."""
    run, pings, _ = _biased_run(seed=3, config=OUTSIDE_THE_TRIANGLE)
    truth = _truth_of(run)
    estimator = {"range_model": "slant", "range_bias": "common", "noise": KNOWN_NOISE}
    result = estimate(pings, run.attitude, config_from_mapping(estimator), truth)
    errors = result.summary["truth"]
    assert errors["rmse_smoother_m"] < 0.7 * errors["rmse_fixes_m"]
    explained = result.summary["smoother_vs_fixes"]
    assert explained["fixes"] > 80
    assert explained["share_beyond_99"] < 0.05
    assert explained["track_worse_than_fixes"] is False
    x = result.smoothed.x.copy()
    x[:, StateIndex.EAST] += 2.0
    moved = result.smoothed._replace(x=x)
    assert pipeline._fixes_explained(result.fixes, moved, BIAS_STD_M)["track_worse_than_fixes"]


def test_in_plane_ranges_carry_the_common_bias_as_slant_ranges_do() -> None:
    """``range_model: in_plane`` with ``range_bias: common`` estimates the bias: on the planar
    Section 5 record (δz = 0, so an in-plane range is its slant range) its smoothed track and
    bias follow the slant model's to 2 cm (seed 3: 5 mm, both 0.47 m RMSE), and the bias
    improves the track (0.71 m without it). The in-plane update used to leave the bias state
    out, a track identical to range_bias none's."""
    run, pings, realised_m = _biased_run(seed=3, config=OUTSIDE_THE_TRIANGLE)
    truth = _truth_of(run)

    def run_with(model: str, bias: str) -> pipeline.EstimateResult:
        estimator = {"range_model": model, "range_bias": bias, "noise": KNOWN_NOISE}
        return estimate(pings, run.attitude, config_from_mapping(estimator), truth)

    in_plane, slant = run_with("in_plane", "common"), run_with("slant", "common")
    np.testing.assert_array_equal(in_plane.smoothed.time_s, slant.smoothed.time_s)
    np.testing.assert_allclose(in_plane.smoothed.x[:, :2], slant.smoothed.x[:, :2], atol=0.02)
    bias = in_plane.smoothed.x[:, 6]
    np.testing.assert_allclose(bias, slant.smoothed.x[:, 6], atol=0.02)
    assert math.sqrt(np.mean(bias**2)) > 0.5 * realised_m
    unbiased = run_with("in_plane", "none").summary["truth"]["rmse_smoother_m"]
    assert in_plane.summary["truth"]["rmse_smoother_m"] < 0.8 * unbiased
