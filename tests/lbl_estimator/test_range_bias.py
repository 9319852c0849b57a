"""Range biases as first-order Gauss-Markov states: their transition, and their σ and τ
estimated from a record whose round trips carry a known correlated error."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lbl_estimator import ekf
from lbl_estimator.config import config_from_mapping
from lbl_estimator.pipeline import estimate
from sim.section5 import Section5Config, simulate

BIAS_STD_M = 1.0
BIAS_TIME_S = 300.0


def test_bias_step_keeps_the_stationary_variance() -> None:
    for h in (0.01, 4.0, 200.0, 1e5):
        a, q = ekf.bias_step(0.5, 200.0, h)
        assert a == pytest.approx(math.exp(-h / 200.0))
        assert a * a * 0.25 + q == pytest.approx(0.25)


def _biased_pings(seed: int) -> tuple[list, list, float]:
    """A 2-hour Section 5 record (0.3 m white range noise) whose round trips all carry one
    Gauss-Markov range error of BIAS_STD_M and BIAS_TIME_S; with the error's realised RMS, m."""
    config = Section5Config(duration_s=7200.0, range_variance_m2=0.09)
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
    return pings, list(run.attitude), float(np.sqrt(np.mean(np.square(biases))))


@pytest.mark.slow  # an EM over a 2 h record: 30 s
def test_the_estimated_bias_matches_the_simulated_one() -> None:
    """EM recovers the bias's spread to 25 % of what the record realised (0.77 m for the
    1 m process over 2 h: about 24 correlation times) and its correlation time within a
    factor 4 (EM approaches τ slowly from above: 1,100 s after 8 passes, 750 s after 20), and
    the white range noise to 35 %."""
    pings, attitude, realised_m = _biased_pings(seed=3)
    config = config_from_mapping(
        {
            "range_model": "slant",
            "range_bias": "common",
            "choose_motion_model": False,
            "noise": {"estimate": True, "estimate_iterations": 8},
        }
    )
    noise = estimate(pings, attitude, config).config.noise
    assert noise.range_bias_std_m == pytest.approx(realised_m, rel=0.25)
    assert BIAS_TIME_S / 4.0 < noise.range_bias_time_s < BIAS_TIME_S * 4.0
    assert math.sqrt(noise.range_variance_m2) == pytest.approx(0.3, rel=0.35)
