"""The glider's depth and course from the ranges alone, for live tracking while the glider is
silent under water (issue 10 item 6: no attitude on the graph).

Room: estimation core (no ROS). With every surface transducer at one depth z0 (the array as
deployed: each node's transducer on a line of the same length), the squared slant ranges of
one cycle, s_i² = (N − N_i)² + (E − E_i)² + (z − z0)², differ only in their horizontal terms:
subtracting them leaves linear equations in (N, E), whatever the depth; then
(z − z0)² is the mean of s_i² − r_i², r_i the horizontal distances to that position. The array
cannot tell a glider above its transducers from one as far below: the glider is taken below
them (shallower it hardly answers; report Sec. 2.1, and the simulated channel's surface loss).

Each cycle's depth is noisy (the vertical geometry of a surface array is weak: at 80 m below
transducers 580 m away, σ_z ≈ 7 σ_range), so the depth used is the least-squares line through
the cycle depths of the last ``window_s`` (a glider's descent and climb are straight lines in
depth), with cycle depths more than 3 robust standard deviations off the line left out, at the
query time; its spread is that of the residuals (at least ``min_std_m``). The course over ground
is the direction of the same fit of the cycles' horizontal positions (None until the glider has
moved ``min_course_m`` in the window).

Units: s, m, rad.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

__all__ = ["CycleDepth", "RangeDepth", "cycle_position"]

#: Transducer depths within this of each other count as one depth, m.
_SAME_DEPTH_M = 0.5
#: Scale of the median absolute deviation to a standard deviation (Gaussian).
_MAD_TO_STD = 1.4826
#: Machine epsilon: np.polyfit's default rcond is the number of points times it.
_EPS = float(np.finfo(float).eps)


class CycleDepth(NamedTuple):
    """One cycle's position from its slant ranges: time (s), north, east, depth (m)."""

    time_s: float
    north_m: float
    east_m: float
    depth_m: float


def _line_fit(t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``np.polyfit(t, values, 1)`` (row 0 the slopes, row 1 the intercepts of the columns of
    ``values``) by its own steps (the Vandermonde matrix [t, 1] scaled to unit columns, lstsq,
    unscaled), without its argument checks: the same numbers at half the cost (the live
    estimator fits at every range)."""
    lhs = np.ones((t.size, 2))
    lhs[:, 0] = t
    scale = np.sqrt((lhs * lhs).sum(axis=0))
    lhs /= scale
    coefficients = np.linalg.lstsq(lhs, values, t.size * _EPS)[0]
    return (coefficients.T / scale).T


def _median(values: np.ndarray) -> float:
    """``np.median`` of a 1-D array of finite numbers (the mean of the two middle ones for an
    even count), from a sort: the same number at a tenth of the cost for a window's cycles."""
    ordered = np.sort(values)
    half = ordered.size // 2
    return ordered[half] if ordered.size % 2 else (ordered[half - 1] + ordered[half]) / 2.0


def cycle_position(
    nodes_ne_m: np.ndarray, transducer_depth_m: float, slant_m: np.ndarray
) -> tuple[float, float, float] | None:
    """(north, east, depth) m of the glider from >= 3 slant ranges (m) of nodes at (north, east)
    m, all transducers at one depth (m); the glider below them. None when the nodes are
    collinear or the ranges inconsistent (shorter than the horizontal distances)."""
    nodes = np.asarray(nodes_ne_m, dtype=float)
    slant = np.asarray(slant_m, dtype=float)
    if nodes.shape[0] < 3:
        return None
    # s_i² − s_0² = |p − n_i|² − |p − n_0|² = −2 p·(n_i − n_0) + |n_i|² − |n_0|²
    A = -2.0 * (nodes[1:] - nodes[0])
    b = slant[1:] ** 2 - slant[0] ** 2 - (nodes[1:] ** 2).sum(axis=1) + (nodes[0] ** 2).sum()
    if np.linalg.matrix_rank(A) < 2:
        return None
    position, *_ = np.linalg.lstsq(A, b, rcond=None)
    horizontal2 = ((nodes - position) ** 2).sum(axis=1)
    vertical2 = float(np.mean(slant**2 - horizontal2))
    if not (math.isfinite(vertical2) and vertical2 >= 0.0):
        return None
    return float(position[0]), float(position[1]), transducer_depth_m + math.sqrt(vertical2)


class RangeDepth:
    """Depth and course of the glider from the slant ranges of the surface nodes (module
    docstring).

    Args:
        cycle_s: A cycle's ranges are the newest of each node within this of each other, s.
        window_s: The fit spans the cycles of the last this many seconds, s.
        min_std_m: Smallest depth spread reported, m.
        min_course_m: The glider must have moved this far in the window for a course, m.
    """

    def __init__(
        self,
        cycle_s: float,
        window_s: float = 180.0,
        min_std_m: float = 2.0,
        min_course_m: float = 10.0,
    ) -> None:
        self.cycle_s = cycle_s
        self.window_s = window_s
        self.min_std_m = min_std_m
        self.min_course_m = min_course_m
        self._latest: dict[int, tuple[float, float, float, float, float]] = {}
        self.cycles: deque[CycleDepth] = deque()
        #: The last depth_at: (time_s, its answer), until the cycles change.
        self._last_depth: tuple[float, tuple[float, float] | None] | None = None

    def add(
        self,
        time_s: float,
        node_id: int,
        node_ne_m: tuple[float, float],
        transducer_depth_m: float,
        slant_m: float,
    ) -> CycleDepth | None:
        """One accepted slant range (s, node id, its transducer at north/east m and depth m,
        slant m); the cycle's position when it completes one (>= 3 nodes within cycle_s)."""
        self._latest[node_id] = (time_s, *node_ne_m, transducer_depth_m, slant_m)
        recent = [v for v in self._latest.values() if time_s - v[0] < self.cycle_s]
        depths = [v[3] for v in recent]
        if len(recent) < 3 or max(depths) - min(depths) > _SAME_DEPTH_M:
            return None
        rows = np.array(recent)
        solved = cycle_position(rows[:, 1:3], float(np.mean(depths)), rows[:, 4])
        if solved is None:
            return None
        cycle = CycleDepth(float(rows[:, 0].mean()), *solved)
        self.cycles.append(cycle)
        self._last_depth = None
        self._latest = {k: v for k, v in self._latest.items() if k == node_id}
        while self.cycles and time_s - self.cycles[0].time_s > self.window_s:
            self.cycles.popleft()
        return cycle

    def _fit(self, values: np.ndarray, time_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Least-squares lines of ``values`` (cycles x k) against the cycles' times, outliers of
        the first column out: (values at time_s, residual std of each column)."""
        t = np.array([c.time_s for c in self.cycles]) - time_s
        if t.size < 3 or t.max() - t.min() <= 0.0:
            return None
        keep = np.ones(t.size, dtype=bool)
        for _ in range(2):
            coefficients = _line_fit(t[keep], values[keep])
            residuals = values - (t[:, np.newaxis] * coefficients[0] + coefficients[1])
            spread = _MAD_TO_STD * _median(np.abs(residuals[keep, 0]))
            fitted, keep = keep, np.abs(residuals[:, 0]) <= max(3.0 * spread, 1e-9)
            if keep.sum() < 3:
                return None
            if np.array_equal(keep, fitted):
                break  # a second pass would fit the same cycles again, to the same numbers
        std = np.sqrt((residuals[keep] ** 2).sum(axis=0) / keep.sum())  # np.mean's own steps
        return coefficients, std

    def depth_at(self, time_s: float) -> tuple[float, float] | None:
        """(depth m, its std m) at ``time_s`` from the fit, or None (fewer than 3 cycles in the
        window before it). Asked again at the same time with the same cycles (the live
        estimator asks for a range and then for the pose it gave), the answer is remembered."""
        if self._last_depth is not None and self._last_depth[0] == time_s:
            return self._last_depth[1]
        fitted = self._fit(np.array([[c.depth_m] for c in self.cycles]), time_s)
        depth = None
        if fitted is not None:
            coefficients, std = fitted
            depth = float(coefficients[1, 0]), max(float(std[0]), self.min_std_m)
        self._last_depth = (time_s, depth)
        return depth

    def course_rad(self, time_s: float) -> float | None:
        """Course over ground (rad from north, clockwise) of the window's cycles, or None."""
        values = np.array([[c.depth_m, c.north_m, c.east_m] for c in self.cycles])
        fitted = self._fit(values, time_s)
        if fitted is None:
            return None
        slope = fitted[0][0]
        span_s = self.cycles[-1].time_s - self.cycles[0].time_s
        if math.hypot(slope[1], slope[2]) * span_s < self.min_course_m:
            return None
        return math.atan2(float(slope[2]), float(slope[1]))
