"""Noise levels from the record itself: expectation-maximisation over the filter and the RTS
smoother, so a new vehicle needs no hand tuning.

Room: the estimation core (no ROS). Shumway & Stoffer (1982), *An approach to time series
smoothing and forecasting using the EM algorithm*, J. Time Series Anal. 3(4): each pass runs the
filter and the Rauch-Tung-Striebel smoother with the current noise levels; the M-step sets each
level to the expectation, under the smoothed distribution, of the squared residual it explains:

* a random-walk state i (ψ, Va, Vx, Vy, ω, the vertical speed): its increment
  over an interval, e = x_{k+1,i} − Φ_{k+1,i}·x_k, has E[e²] = (m_{k+1,i} − Φ_i m_k)² + P_{k+1,ii}
  + Φ_i P_k Φ_iᵀ − 2 Φ_i C_{k,k+1}[:, i] with the lag-one covariance C_{k,k+1} = G_k P_{k+1};
  the density is Σ E[e²] / Σ Δt (the positions stay noise-free, as in the report's model);
* the range biases (first-order Gauss-Markov, every bias state pooled): their stationary σ and
  correlation time τ from the same smoothed moments (:func:`_bias_levels`);
* the range variance (one for all ranges) and the compass variance: the mean over their epochs
  of E[r²] = (ν − H (m − x⁻))² + H P Hᵀ, ν the filter's innovation at the prior x⁻ and m, P the
  smoothed state.

Passes stop when no level changes by more than ``tolerance`` (relative) or after
``iterations``. The log-likelihood of each pass (the filter's innovations) is kept so that
motion models can be compared (:func:`innovation_log_likelihood`).

Units: m²/s, rad²/s, m²/s³, rad²/s³ for densities; m², rad² for variances.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from lbl_estimator.config import NoiseConfig
from lbl_estimator.ekf import (
    CURRENT_EAST,
    CURRENT_NORTH,
    HEADING,
    SPEED,
    FilterHistory,
    StateLayout,
)
from lbl_estimator.smoother import SmoothedTrack, rts_smooth

__all__ = [
    "NoiseEstimate",
    "em_noise_update",
    "estimate_noise",
    "innovation_log_likelihood",
]

#: Smallest density a random walk is given, per second of its unit² (a zero density makes the
#: smoother's prior covariance singular).
_MIN_PSD = 1.0e-12
#: Smallest measurement variance (m² or rad²).
_MIN_VARIANCE = 1.0e-8
#: Correlation times the range biases' estimate chooses from, s (ratio 1.1, 1 s to 10⁵ s).
_BIAS_TIMES_S = np.geomspace(1.0, 1.0e5, 121)


class NoiseEstimate(NamedTuple):
    """Result of :func:`estimate_noise`.

    Attributes:
        noise: The estimated noise levels (the rest of the configuration's noise unchanged).
        passes: Filter-and-smoother passes run.
        log_likelihood: Innovation log-likelihood of each pass, in order.
        converged: Whether the last pass changed no level by more than the tolerance.
    """

    noise: NoiseConfig
    passes: int
    log_likelihood: tuple[float, ...]
    converged: bool


def _linked(history: FilterHistory) -> np.ndarray:
    """Indices k whose transition k → k+1 lies within one track segment and takes time."""
    k = np.arange(len(history.time_s) - 1)
    return k[(history.kind[1:] != "init") & (np.diff(history.time_s) > 0.0)]


def _increment_moments(
    history: FilterHistory, smoothed: SmoothedTrack, rows: list[int], links: np.ndarray
) -> np.ndarray:
    """Σ over ``links`` of E[e²] for each state row in ``rows`` (see the module docstring)."""
    phi = history.transition[links + 1][:, rows, :]  # (m, r, d): Φ rows of the transition
    m_now, m_next = smoothed.x[links], smoothed.x[links + 1]
    P_now, P_next = smoothed.P[links], smoothed.P[links + 1]
    cross = smoothed.gains[links] @ P_next  # Cov(x_k, x_{k+1}), (m, d, d)
    mean = m_next[:, rows] - np.einsum("mrd,md->mr", phi, m_now)
    if HEADING in rows:
        column = rows.index(HEADING)
        mean[:, column] = np.remainder(mean[:, column] + math.pi, 2.0 * math.pi) - math.pi
    var_next = P_next[:, rows, rows]
    var_propagated = np.einsum("mrd,mde,mre->mr", phi, P_now, phi)
    covariance = np.einsum("mrd,mdr->mr", phi, cross[:, :, rows])
    return np.sum(mean**2 + var_next + var_propagated - 2.0 * covariance, axis=0)


def _bias_levels(
    history: FilterHistory, smoothed: SmoothedTrack, rows: list[int], links: np.ndarray
) -> tuple[float, float]:
    """The range biases' stationary σ (m) and correlation time τ (s) that maximise the expected
    log-likelihood of their smoothed transitions (module docstring), every bias state pooled.

    Over a link of h seconds a bias moves as b' = a b + e, a = exp(−h/τ), e ~ N(0, σ²(1 − a²)).
    With the smoothed moments S00 = E[b²], S11 = E[b'²], S01 = E[b b'] the expected
    −2 log-likelihood is Σ ln(σ²(1 − a²)) + (S11 − 2a S01 + a² S00) / (σ²(1 − a²)); σ² has a
    closed form for each τ, and τ is the best of a logarithmic grid (:data:`_BIAS_TIMES_S`).
    """
    m_now, m_next = smoothed.x[links][:, rows], smoothed.x[links + 1][:, rows]
    var_now = smoothed.P[links][:, rows, rows]
    var_next = smoothed.P[links + 1][:, rows, rows]
    cross = (smoothed.gains[links] @ smoothed.P[links + 1])[:, rows, rows]
    s00, s11, s01 = m_now**2 + var_now, m_next**2 + var_next, m_now * m_next + cross
    h = np.diff(history.time_s)[links][:, None, None]
    a = np.exp(-h / _BIAS_TIMES_S)  # (links, 1, times)
    spread = -np.expm1(-2.0 * h / _BIAS_TIMES_S)
    e2 = s11[:, :, None] - 2.0 * a * s01[:, :, None] + a**2 * s00[:, :, None]
    count = e2.shape[0] * e2.shape[1]
    variance = np.sum(e2 / spread, axis=(0, 1)) / count
    cost = np.sum(np.log(spread), axis=(0, 1)) + count * np.log(variance)
    best = int(np.argmin(cost))
    return float(math.sqrt(max(variance[best], _MIN_VARIANCE))), float(_BIAS_TIMES_S[best])


def _measurement_moment(history: FilterHistory, smoothed: SmoothedTrack, kind: str) -> float | None:
    """Mean over the epochs of ``kind`` of E[r²] at the smoothed state, or None without any."""
    epochs = np.nonzero((history.kind == kind) & np.isfinite(history.innovation))[0]
    if epochs.size == 0:
        return None
    h = history.h_row[epochs]
    shift = smoothed.x[epochs] - history.x_prior[epochs]
    shift[:, HEADING] = np.remainder(shift[:, HEADING] + math.pi, 2.0 * math.pi) - math.pi
    residual = history.innovation[epochs] - np.einsum("nd,nd->n", h, shift)
    spread = np.einsum("nd,nde,ne->n", h, smoothed.P[epochs], h)
    return float(np.mean(residual**2 + spread))


def em_noise_update(
    history: FilterHistory, smoothed: SmoothedTrack, layout: StateLayout, noise: NoiseConfig
) -> NoiseConfig:
    """One M-step: the noise levels the smoothed record supports (module docstring); a level
    with nothing to estimate it from (no interval, no measurement) is kept."""
    links = _linked(history)
    changes: dict[str, object] = {}
    if links.size:
        total_s = float(np.sum(np.diff(history.time_s)[links]))
        rows = [HEADING, SPEED, CURRENT_NORTH, CURRENT_EAST]
        names: list[str] = ["heading", "speed", "current_north", "current_east"]
        if layout.core == 7:
            rows.append(6)
            names.append("turn_rate")
        if layout.depth_index is not None:
            rows.append(layout.depth_index + 1)
            names.append("vertical_speed")
        psd = dict(
            zip(
                names,
                np.maximum(_increment_moments(history, smoothed, rows, links) / total_s, _MIN_PSD),
                strict=True,
            )
        )
        process = list(noise.process_noise_psd)
        for index, name in zip(rows[:4], names[:4], strict=True):
            process[index] = float(psd[name])
        changes["process_noise_psd"] = tuple(process)
        if "turn_rate" in psd:
            changes["turn_rate_psd"] = float(psd["turn_rate"])
        if layout.biases:
            std_m, time_s = _bias_levels(history, smoothed, list(layout.bias_indices), links)
            changes["range_bias_std_m"], changes["range_bias_time_s"] = std_m, time_s
        if "vertical_speed" in psd:
            changes["vertical_speed_psd"] = float(psd["vertical_speed"])
    range_variance = _measurement_moment(history, smoothed, "range")
    if range_variance is not None:
        changes["range_variance_m2"] = max(range_variance, _MIN_VARIANCE)
        changes["rtt_variance_s2"] = None
    heading_variance = _measurement_moment(history, smoothed, "heading")
    if heading_variance is not None:
        changes["heading_variance_rad2"] = max(heading_variance, _MIN_VARIANCE)
    return dataclasses.replace(noise, **changes)  # type: ignore[arg-type]


def innovation_log_likelihood(history: FilterHistory) -> float:
    """Σ over the scalar updates of −½ (ln 2πS + ν²/S), S = H P⁻ Hᵀ + R: the filter's
    log-likelihood of the measurements it took."""
    epochs = np.nonzero(np.isfinite(history.innovation))[0]
    h = history.h_row[epochs]
    s = np.einsum("nd,nde,ne->n", h, history.P_prior[epochs], h) + history.variance[epochs]
    nu = history.innovation[epochs]
    return float(-0.5 * np.sum(np.log(2.0 * math.pi * s) + nu**2 / s))


def _levels(noise: NoiseConfig) -> np.ndarray:
    return np.array(
        [
            *noise.process_noise_psd,
            noise.turn_rate_psd,
            noise.range_bias_std_m,
            noise.range_bias_time_s,
            noise.vertical_speed_psd,
            noise.range_variance_m2 or 0.0,
            noise.heading_variance_rad2,
        ]
    )


def estimate_noise(
    run: Callable[[NoiseConfig], FilterHistory],
    layout: StateLayout,
    noise: NoiseConfig,
    *,
    iterations: int,
    tolerance: float = 0.05,
) -> NoiseEstimate:
    """EM passes from ``noise``: ``run(noise)`` filters the record and returns its history.

    Raises:
        EstimationError: A pass gives an empty history (nothing started the filter).
    """
    likelihoods = []
    converged = False
    passes = 0
    for passes in range(1, iterations + 1):  # noqa: B007 (passes is reported)
        history = run(noise)
        likelihoods.append(innovation_log_likelihood(history))
        updated = em_noise_update(history, rts_smooth(history), layout, noise)
        before, after = _levels(noise), _levels(updated)
        change = np.abs(after - before) / np.maximum(np.abs(before), _MIN_PSD)
        noise = updated
        if float(np.max(change)) <= tolerance:
            converged = True
            break
    return NoiseEstimate(noise, passes, tuple(likelihoods), converged)
