"""Dead reckoning from heading and flow-relative speed (report Fig. 12c).

Heading and speed are held constant over each interval [t_k, t_{k+1}) (zero-order hold), so
the integration is exact for piecewise-constant heading:
p_{k+1} = p_k + (Va_k (cos ψ_k, sin ψ_k) + current) (t_{k+1} − t_k).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from lbl_estimator.errors import EstimationError

__all__ = ["dead_reckon"]


def dead_reckon(
    time_s: npt.ArrayLike,
    heading_rad: npt.ArrayLike,
    speed_mps: npt.ArrayLike | float,
    start_ne: tuple[float, float],
    current_ne: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Positions (north, east) in m at each of ``time_s``, shape (n, 2).

    Args:
        time_s: Sample times, s, non-decreasing, shape (n,).
        heading_rad: Heading from north, clockwise, rad, shape (n,).
        speed_mps: Flow-relative speed, m/s, scalar or shape (n,).
        start_ne: Position at ``time_s[0]``, m.
        current_ne: Known current (north, east), m/s.

    Raises:
        EstimationError: mismatched shapes, non-finite values or decreasing times.
    """
    t = np.asarray(time_s, dtype=float)
    psi = np.asarray(heading_rad, dtype=float)
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), t.shape)
    start = np.asarray(start_ne, dtype=float)
    current = np.asarray(current_ne, dtype=float)
    if t.ndim != 1 or psi.shape != t.shape or len(t) == 0:
        raise EstimationError("time_s and heading_rad must be 1-D arrays of the same length > 0")
    if start.shape != (2,) or current.shape != (2,):
        raise EstimationError("start_ne and current_ne must each be 2 numbers")
    if not all(np.isfinite(a).all() for a in (t, psi, speed, start, current)):
        raise EstimationError("dead reckoning inputs must be finite")
    dt = np.diff(t)
    if np.any(dt < 0.0):
        raise EstimationError("time_s must be non-decreasing")
    velocity = speed[:-1, None] * np.column_stack([np.cos(psi[:-1]), np.sin(psi[:-1])]) + current
    steps = velocity * dt[:, None]
    return start + np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
