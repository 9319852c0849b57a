"""Rauch-Tung-Striebel fixed-interval smoother over the EKF's history (report Sec. 4.3).

The report states the smoother in continuous time (eqs. 25-27, the hybrid form of Crassidis &
Junkins, ch. 6): a reverse-time integration with gain K = W P_f⁻¹. Because the filter
discretises eqs. 17-18 exactly (Φ and Qd over each interval between epochs), the discrete RTS
recursion below over the stored priors, posteriors and transitions is the discrete equivalent
of that continuous form at the measurement epochs:

    G_k = P⁺_k Φ_{k+1}ᵀ (P⁻_{k+1})⁻¹
    x^s_k = x⁺_k + G_k (x^s_{k+1} − x⁻_{k+1})
    P^s_k = P⁺_k + G_k (P^s_{k+1} − P⁻_{k+1}) G_kᵀ

Heading differences are wrapped to (−π, π] and smoothed headings wrapped. An "init" row
(a re-initialisation) starts an independent segment.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from lbl_estimator.ekf import FilterHistory
from lbl_estimator.errors import EstimationError

__all__ = ["SmoothedTrack", "rts_smooth"]

_HEADING = 2


class SmoothedTrack(NamedTuple):
    """Smoothed estimates at the filter's epochs: time_s (n,) s, x (n, d), P (n, d, d); and the
    smoother gains G_k (n − 1, d, d), so that Cov(x_k, x_{k+1}) = G_k P^s_{k+1} (the lag-one
    covariance the noise estimation needs; rows before an "init" are not linked)."""

    time_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    gains: np.ndarray


def rts_smooth(history: FilterHistory) -> SmoothedTrack:
    """Smooth a FilterHistory backwards in time; returns the smoothed states and covariances."""
    n = len(history.time_s)
    if n == 0:
        raise EstimationError("cannot smooth an empty filter history")
    x_post, P_post = history.x_post, history.P_post
    x_prior, P_prior = history.x_prior, history.P_prior
    # All gains at once: G_kᵀ = (P⁻_{k+1})⁻¹ Φ_{k+1} P⁺_k (covariances are symmetric).
    try:
        gains = np.linalg.solve(P_prior[1:], history.transition[1:] @ P_post[:-1])
    except np.linalg.LinAlgError as err:
        raise EstimationError(f"singular prior covariance in the filter history: {err}") from err
    gains = gains.transpose(0, 2, 1)
    starts_segment = (history.kind[1:] == "init").tolist()
    # What a backward step needs of the forward pass alone, for all steps at once: with
    # b_k = x⁺_k − G_k x⁻_{k+1} and C_k = P⁺_k − G_k P⁻_{k+1} G_kᵀ, the step is
    # x^s_k = b_k + G_k x^s_{k+1} (with the heading difference wrapped) and
    # P^s_k = C_k + G_k P^s_{k+1} G_kᵀ.
    offsets = x_post[:-1] - np.einsum("kij,kj->ki", gains, x_prior[1:])
    constants = P_post[:-1] - gains @ P_prior[1:] @ gains.transpose(0, 2, 1)
    prior_heading = x_prior[:, _HEADING].tolist()

    x_s = np.empty_like(x_post)
    P_s = np.empty_like(P_post)
    x_s[-1], P_s[-1] = x_post[-1], P_post[-1]
    x_next, P_next = x_post[-1], P_post[-1]
    two_pi = 2.0 * math.pi
    for k in range(n - 2, -1, -1):
        if starts_segment[k]:
            x_next, P_next = x_post[k], P_post[k]
        else:
            gain = gains[k]
            heading_diff = float(x_next[_HEADING]) - prior_heading[k + 1]
            turns = heading_diff - math.remainder(heading_diff, two_pi)  # 0 unless across ±π
            x_next = offsets[k] + gain @ x_next
            if turns != 0.0:
                x_next -= turns * gain[:, _HEADING]
            x_next[_HEADING] = math.remainder(x_next[_HEADING], two_pi)
            P_next = constants[k] + gain @ P_next @ gain.T
        x_s[k], P_s[k] = x_next, P_next
    return SmoothedTrack(history.time_s.copy(), x_s, P_s, gains)
