"""Planning a beacon array: geometry maps, slot-window coverage, where an added buoy helps most.

* figure of merit |Cθ| = det((HᵀV⁻¹H)⁻¹), m⁴ (report Sec. 3.1, Fig. 4a), from
  ``static_fix.figure_of_merit_grid``, with a constant in-plane range variance σ² (cos γ ≈ 1,
  report Appendix A).
* expected error of a static fix: the information matrix HᵀV⁻¹H has unit-vector rows, so its
  trace is Σ 1/σᵢ² everywhere; hence tr Cθ = |Cθ| Σ 1/σᵢ², and the 1-σ error-ellipse semi-axes
  are the square roots of the roots of λ² − tr Cθ λ + |Cθ| = 0. DRMS = sqrt(tr Cθ), m.
* slot-window coverage (report Sec. 2.3, Fig. 5b): a reply is accepted when
  lockout < t_RTT ≤ window, t_RTT = TAT + 2 R3D / c, R3D the slant range to the node with the
  glider at depth D. 4 s at 1480 m/s: R3D ≤ 2945 m ("within approximately 3 km").
  Covered: every node's reply is accepted.
* suggest_buoy: search a grid of candidate positions over the operating area for the added
  buoy that minimises the mean (or the worst) |Cθ| over the area's points; optionally only
  over the points the slot window covers, with candidates that keep them covered.
* read_beacons: the array, CSV ``beacon_id,north_m,east_m,depth_m`` (local frame, m, depth
  positive down; the frame of the pings CSV).

Grids are (n_north, n_east) arrays (``np.meshgrid(north, east, indexing="ij")``).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from lbl_estimator.constants import NODE_LOCKOUT_S, SOUND_SPEED_MPS, TAT_S, WINDOW_S
from lbl_estimator.errors import EstimationError, InputError
from lbl_estimator.ranging import slant_range_m
from lbl_estimator.readers.csv_logs import cell_integer, cell_number, csv_rows
from lbl_estimator.static_fix import figure_of_merit_grid

__all__ = [
    "BEACON_COLUMNS",
    "Area",
    "Beacon",
    "BuoySuggestion",
    "ErrorMaps",
    "Objective",
    "SlotWindow",
    "error_maps",
    "read_beacons",
    "slot_coverage",
    "suggest_buoy",
]

#: Header of a beacon CSV.
BEACON_COLUMNS = ("beacon_id", "north_m", "east_m", "depth_m")

FloatArray = npt.NDArray[np.float64]


class Beacon(NamedTuple):
    """One node: id and position north/east/depth, m (depth positive down)."""

    beacon_id: int
    north_m: float
    east_m: float
    depth_m: float


class Objective(enum.Enum):
    """What an added buoy should minimise over the operating area."""

    MEAN = "mean"  # mean |Cθ|
    WORST = "worst"  # largest |Cθ|


@dataclass(frozen=True)
class Area:
    """A rectangular operating area, m, and its grid of ``points`` × ``points`` positions."""

    north_min_m: float
    north_max_m: float
    east_min_m: float
    east_max_m: float
    points: int = 101

    def __post_init__(self) -> None:
        if not (self.north_max_m > self.north_min_m and self.east_max_m > self.east_min_m):
            raise EstimationError(f"empty operating area: {self}")
        if self.points < 2:
            raise EstimationError(f"the area's grid needs at least 2 points a side: {self.points}")

    @classmethod
    def around(cls, beacons: Sequence[Beacon], margin_m: float, points: int = 101) -> Area:
        """The beacons' bounding box widened by ``margin_m`` on every side."""
        north = [b.north_m for b in beacons]
        east = [b.east_m for b in beacons]
        return cls(
            min(north) - margin_m,
            max(north) + margin_m,
            min(east) - margin_m,
            max(east) + margin_m,
            points,
        )

    @property
    def north_m(self) -> FloatArray:
        """North axis of the grid, m."""
        return np.linspace(self.north_min_m, self.north_max_m, self.points)

    @property
    def east_m(self) -> FloatArray:
        """East axis of the grid, m."""
        return np.linspace(self.east_min_m, self.east_max_m, self.points)

    def mesh(self) -> tuple[FloatArray, FloatArray]:
        """(north, east) grids of shape (points, points)."""
        north, east = np.meshgrid(self.north_m, self.east_m, indexing="ij")
        return north, east


class SlotWindow(NamedTuple):
    """The ranging slot (report Sec. 2.3): window and lockout (s), TAT (s), sound speed (m/s)."""

    window_s: float = WINDOW_S
    lockout_s: float = NODE_LOCKOUT_S
    tat_s: float = TAT_S
    sound_speed_mps: float = SOUND_SPEED_MPS

    @property
    def max_slant_range_m(self) -> float:
        """Longest slant range whose reply arrives within the window, m."""
        return slant_range_m(self.window_s, self.sound_speed_mps, self.tat_s)

    @property
    def min_slant_range_m(self) -> float:
        """Shortest slant range whose reply arrives after the lockout, m."""
        return max(slant_range_m(self.lockout_s, self.sound_speed_mps, self.tat_s), 0.0)


@dataclass(frozen=True, eq=False)
class ErrorMaps:
    """Geometry maps on a grid (arrays of the grid's shape; inf where singular).

    Attributes:
        figure_of_merit_m4: |Cθ|, m⁴.
        drms_m: sqrt(tr Cθ), m.
        semi_major_m, semi_minor_m: 1-σ error-ellipse semi-axes, m.
    """

    figure_of_merit_m4: FloatArray
    drms_m: FloatArray
    semi_major_m: FloatArray
    semi_minor_m: FloatArray


class BuoySuggestion(NamedTuple):
    """Where to add a buoy (m), and the objective (|Cθ|, m⁴) without and with it."""

    north_m: float
    east_m: float
    depth_m: float
    objective: Objective
    before_m4: float
    after_m4: float


def _planar(beacons: Sequence[Beacon]) -> FloatArray:
    return np.array([(b.north_m, b.east_m) for b in beacons], dtype=float).reshape(-1, 2)


def error_maps(
    beacons: Sequence[Beacon],
    north_m: npt.ArrayLike,
    east_m: npt.ArrayLike,
    range_variance_m2: float,
) -> ErrorMaps:
    """|Cθ|, DRMS and error-ellipse semi-axes of a static LS fix over a grid (one σ² per range)."""
    if not (math.isfinite(range_variance_m2) and range_variance_m2 > 0.0):
        raise EstimationError(f"range variance must be positive, got {range_variance_m2}")
    determinant = figure_of_merit_grid(_planar(beacons), north_m, east_m, range_variance_m2)
    finite = np.isfinite(determinant)
    safe = np.where(finite, determinant, 0.0)
    trace = safe * len(beacons) / range_variance_m2
    spread = np.sqrt(np.maximum(trace**2 / 4.0 - safe, 0.0))
    major = np.sqrt(trace / 2.0 + spread)
    minor = np.sqrt(np.maximum(trace / 2.0 - spread, 0.0))
    return ErrorMaps(
        figure_of_merit_m4=determinant,
        drms_m=np.where(finite, np.sqrt(trace), np.inf),
        semi_major_m=np.where(finite, major, np.inf),
        semi_minor_m=np.where(finite, minor, np.inf),
    )


def slot_coverage(
    beacons: Sequence[Beacon],
    north_m: npt.ArrayLike,
    east_m: npt.ArrayLike,
    glider_depth_m: float,
    window: SlotWindow,
) -> npt.NDArray[np.bool_]:
    """True where every node's reply falls in lockout < t_RTT ≤ window (glider at this depth).

    t_RTT grows with the slant range, so this is min_slant_range_m < R3D ≤ max_slant_range_m.
    """
    north, east = np.broadcast_arrays(np.asarray(north_m, float), np.asarray(east_m, float))
    covered = np.ones(north.shape, dtype=bool)
    for beacon in beacons:
        slant = np.sqrt(
            (north - beacon.north_m) ** 2
            + (east - beacon.east_m) ** 2
            + (glider_depth_m - beacon.depth_m) ** 2
        )
        covered &= (slant > window.min_slant_range_m) & (slant <= window.max_slant_range_m)
    return covered


def _objective_value(
    beacons_ne: FloatArray,
    north: FloatArray,
    east: FloatArray,
    range_variance_m2: float,
    objective: Objective,
) -> float:
    """Mean or worst |Cθ| over the points (1-D) that are not on a beacon (inf if singular)."""
    determinant = figure_of_merit_grid(beacons_ne, north, east, range_variance_m2)
    distance_sq = (north[:, None] - beacons_ne[:, 0]) ** 2 + (east[:, None] - beacons_ne[:, 1]) ** 2
    values = determinant[np.all(distance_sq > 0.0, axis=1)]
    if values.size == 0:
        raise EstimationError("every point of the area's grid lies on a beacon")
    return float(np.mean(values) if objective is Objective.MEAN else np.max(values))


def suggest_buoy(
    beacons: Sequence[Beacon],
    area: Area,
    range_variance_m2: float,
    *,
    objective: Objective = Objective.MEAN,
    candidates: int = 25,
    coverage: tuple[float, SlotWindow] | None = None,
) -> BuoySuggestion:
    """Where an added buoy lowers the mean (or worst) |Cθ| over the operating area most.

    The candidates are a ``candidates`` × ``candidates`` grid over ``area``; the objective is
    taken over the area's own grid (points on a beacon left out). With ``coverage`` =
    (glider depth m, slot window), only the points the existing array covers count, and a
    candidate must have all of them within the window's range (the added buoy at the beacons'
    median depth). Its lockout still opens a hole of radius min_slant_range_m around it.

    Raises:
        EstimationError: no beacon, bad variance, the array covers no point, or no candidate is
            allowed and gives a non-singular geometry.
    """
    if not beacons:
        raise EstimationError("suggest_buoy needs at least one beacon")
    if candidates < 2:
        raise EstimationError(f"candidates must be at least 2 a side, got {candidates}")
    existing = _planar(beacons)
    north, east = (axis.ravel() for axis in area.mesh())
    grid = Area(area.north_min_m, area.north_max_m, area.east_min_m, area.east_max_m, candidates)
    cand_north, cand_east = (axis.ravel() for axis in grid.mesh())
    depth = float(np.median([b.depth_m for b in beacons]))
    if coverage is not None:
        glider_depth, window = coverage
        covered = slot_coverage(beacons, north, east, glider_depth, window)
        if not covered.any():
            raise EstimationError("the array covers no point of the area within the slot window")
        north, east = north[covered], east[covered]
        farthest_sq = np.max(
            (cand_north[:, None] - north) ** 2 + (cand_east[:, None] - east) ** 2, axis=1
        )
        allowed = farthest_sq + (glider_depth - depth) ** 2 <= window.max_slant_range_m**2
        cand_north, cand_east = cand_north[allowed], cand_east[allowed]
    before = _objective_value(existing, north, east, range_variance_m2, objective)
    best: tuple[float, float, float] | None = None
    for candidate in zip(cand_north, cand_east, strict=True):
        added = np.vstack((existing, candidate))
        value = _objective_value(added, north, east, range_variance_m2, objective)
        if math.isfinite(value) and (best is None or value < best[0]):
            best = (value, float(candidate[0]), float(candidate[1]))
    if best is None:
        raise EstimationError("no allowed candidate position gives a non-singular geometry")
    return BuoySuggestion(best[1], best[2], depth, objective, before, best[0])


def read_beacons(path: str | Path) -> tuple[Beacon, ...]:
    """Read a beacon CSV ``beacon_id,north_m,east_m,depth_m``; ids unique, at least 2 rows."""
    path = Path(path)
    beacons: list[Beacon] = []
    for row in csv_rows(path, BEACON_COLUMNS, ()):
        beacon = Beacon(
            cell_integer(path, row, "beacon_id"),
            *(cell_number(path, row, column) for column in BEACON_COLUMNS[1:]),
        )
        if any(b.beacon_id == beacon.beacon_id for b in beacons):
            raise InputError(str(path), row.line, "beacon_id", f"id {beacon.beacon_id} repeats")
        if any((b.north_m, b.east_m) == (beacon.north_m, beacon.east_m) for b in beacons):
            raise InputError(str(path), row.line, "north_m", "same position as another beacon")
        beacons.append(beacon)
    if len(beacons) < 2:
        raise InputError(str(path), 2, "", f"need at least 2 beacons, got {len(beacons)}")
    return tuple(beacons)
