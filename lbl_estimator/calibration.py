"""Calibration of the ranging and the compass (report Appendix A, Figs. 14-17).

* calibrate_rtt: round-trip times recorded at known distances. Ordinary least squares of
  t_RTT on the distance d (report eq. 1: t_RTT = TAT + (2/c) d + ε) gives the turn-around time
  (intercept) and the sound speed (c = 2 / slope). The residual variance is pooled over the
  distance clusters as the report does, σ²_RTT = Σ nᵢσᵢ² / Σ nᵢ, with σᵢ² the sample variance
  (1/(nᵢ − 1), MATLAB's ``var``) of cluster i.
  Uncertainty: the clusters have different spreads (report Fig. 14: 0.94 to 1.90 ms), so the
  classical OLS standard errors, which assume one common variance, would be wrong (too small
  when the far cluster is the noisiest). The covariance of (intercept, slope) is the sandwich
  (XᵀX)⁻¹ (Σᵢ σᵢ² Σ_{k∈i} x_k x_kᵀ) (XᵀX)⁻¹ with each cluster's own variance; intervals use
  Student's t with Σ nᵢ − N degrees of freedom. The sound-speed interval maps the slope's
  interval through c = 2 / slope (exact for a monotone map); its standard deviation is the
  first-order 2 σ_slope / slope².
  Outliers: the report pooled the data "within a specified range centred around the sample
  mean" (Fig. 16b: 4547 of 5063 samples). ``outlier_band_s`` does that per cluster, once.
* calibrate_compass: a stationary glider's headings. Circular mean ψ̄ = atan2(Σ sin ψ, Σ cos ψ);
  variance = (1/n) Σ wrap(ψₖ − ψ̄)², the report's eq. (29) with the deviations wrapped into
  (−π, π] so that headings around 0/360° work. (This is not the circular variance 1 − R̄.)
* rtt_config_fragment / compass_config_fragment / fragment_yaml: the estimator configuration a
  calibration implies, in the format of ``default_config.yaml`` (``lbl estimate --config``).
* read_rtt_calibration / read_heading_csv: the CSV inputs (errors name file, line, column).

Units: s, m, m/s, rad (degrees only in files).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import yaml
from scipy import stats

from lbl_estimator.errors import EstimationError, InputError
from lbl_estimator.readers.csv_logs import cell_number, csv_rows

__all__ = [
    "HEADING_COLUMNS",
    "RTT_CALIBRATION_COLUMNS",
    "CompassCalibration",
    "HeadingRecord",
    "RttCalibration",
    "RttCluster",
    "RttSamples",
    "calibrate_compass",
    "calibrate_rtt",
    "compass_config_fragment",
    "fragment_yaml",
    "pooled_variance",
    "read_heading_csv",
    "read_rtt_calibration",
    "rtt_config_fragment",
    "wrap_angle_rad",
]

#: Header of a calibration CSV: known distance, m, and a recorded round-trip time, s.
RTT_CALIBRATION_COLUMNS = ("distance_m", "rtt_s")
#: Header of a heading CSV: time, s, and compass heading, degrees.
HEADING_COLUMNS = ("time_s", "heading_deg")


class RttSamples(NamedTuple):
    """Calibration samples: arrays (n,) of known distance (m) and round-trip time (s)."""

    distance_m: npt.NDArray[np.float64]
    rtt_s: npt.NDArray[np.float64]


class HeadingRecord(NamedTuple):
    """Compass samples: arrays (n,) of time (s) and heading (rad); rows dropped as non-finite."""

    time_s: npt.NDArray[np.float64]
    heading_rad: npt.NDArray[np.float64]
    rows_dropped: int


class RttCluster(NamedTuple):
    """The samples at one known distance (after the outlier band).

    Attributes:
        distance_m: The distance, m.
        size: Samples kept (nᵢ).
        removed: Samples outside the outlier band.
        mean_rtt_s: Their mean round-trip time, s.
        variance_s2: Their sample variance σᵢ² (1/(nᵢ − 1)), s².
    """

    distance_m: float
    size: int
    removed: int
    mean_rtt_s: float
    variance_s2: float


@dataclass(frozen=True)
class RttCalibration:
    """Result of calibrate_rtt (see the module docstring for the method).

    Attributes:
        tat_s, tat_std_s, tat_ci_s: Turn-around time, its standard deviation and interval, s.
        sound_speed_mps, sound_speed_std_mps, sound_speed_ci_mps: Sound speed, m/s (the upper
            bound is inf if the slope's interval reaches zero).
        slope_s_per_m, slope_std_s_per_m: Regression slope 2/c and its standard deviation.
        confidence: Level of the intervals, e.g. 0.95.
        rtt_variance_s2: Pooled σ²_RTT = Σ nᵢσᵢ² / Σ nᵢ, s².
        clusters: One entry per distinct distance, by increasing distance.
    """

    tat_s: float
    tat_std_s: float
    tat_ci_s: tuple[float, float]
    sound_speed_mps: float
    sound_speed_std_mps: float
    sound_speed_ci_mps: tuple[float, float]
    slope_s_per_m: float
    slope_std_s_per_m: float
    confidence: float
    rtt_variance_s2: float
    clusters: tuple[RttCluster, ...]

    @property
    def samples_used(self) -> int:
        """Samples in the fit."""
        return sum(cluster.size for cluster in self.clusters)

    @property
    def samples_removed(self) -> int:
        """Samples outside the outlier band."""
        return sum(cluster.removed for cluster in self.clusters)


@dataclass(frozen=True)
class CompassCalibration:
    """Result of calibrate_compass.

    Attributes:
        mean_rad: Circular mean heading in [0, 2π), rad.
        variance_rad2: (1/n) Σ wrap(ψₖ − ψ̄)², rad² (report eq. 29, wrapped deviations).
        count: Samples used.
        mean_resultant_length: R̄ = |mean of e^{iψ}| in [0, 1] (1: no spread), a diagnostic.
    """

    mean_rad: float
    variance_rad2: float
    count: int
    mean_resultant_length: float

    @property
    def std_rad(self) -> float:
        """Standard deviation of the heading, rad."""
        return math.sqrt(self.variance_rad2)


def wrap_angle_rad(angle_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Angles wrapped into (−π, π], rad."""
    angle = np.asarray(angle_rad, dtype=float)
    return np.asarray(np.pi - np.mod(np.pi - angle, 2.0 * np.pi), dtype=float)


def pooled_variance(counts: npt.ArrayLike, variances: npt.ArrayLike) -> float:
    """σ² = Σ nᵢσᵢ² / Σ nᵢ over clusters (report Appendix A), in the unit of ``variances``."""
    n = np.asarray(counts, dtype=float)
    var = np.asarray(variances, dtype=float)
    if n.shape != var.shape or n.ndim != 1 or n.size == 0:
        raise EstimationError(
            f"counts and variances must be equal 1-D arrays: {n.shape}, {var.shape}"
        )
    if np.any(n <= 0.0) or np.any(var < 0.0) or not np.all(np.isfinite(var)):
        raise EstimationError("counts must be positive and variances finite and >= 0")
    return float(np.sum(n * var) / np.sum(n))


def _clusters(
    distance: npt.NDArray[np.float64], rtt: npt.NDArray[np.float64], band_s: float | None
) -> tuple[list[RttCluster], npt.NDArray[np.bool_], npt.NDArray[np.intp]]:
    """Group by distinct distance; returns the clusters, the kept mask and each sample's cluster."""
    distances, index = np.unique(distance, return_inverse=True)
    keep = np.ones(len(rtt), dtype=bool)
    if band_s is not None:
        for i in range(len(distances)):
            members = index == i
            keep[members] = np.abs(rtt[members] - rtt[members].mean()) <= band_s
    clusters = []
    for i, cluster_distance in enumerate(distances):
        kept = rtt[(index == i) & keep]
        if kept.size < 2:
            raise EstimationError(
                f"distance {cluster_distance} m has {kept.size} sample(s) after the outlier "
                "band; each distance needs at least 2 for its variance"
            )
        clusters.append(
            RttCluster(
                distance_m=float(cluster_distance),
                size=int(kept.size),
                removed=int(np.count_nonzero((index == i) & ~keep)),
                mean_rtt_s=float(kept.mean()),
                variance_s2=float(kept.var(ddof=1)),
            )
        )
    return clusters, keep, index


def calibrate_rtt(
    distance_m: npt.ArrayLike,
    rtt_s: npt.ArrayLike,
    *,
    confidence: float = 0.95,
    outlier_band_s: float | None = None,
) -> RttCalibration:
    """Turn-around time, sound speed and σ²_RTT from RTTs at known distances (Appendix A).

    Args:
        distance_m: (n,) known transponder-pinger distance of each sample, m; samples at the
            same distance form a cluster (at least 2 distances, 2 samples each).
        rtt_s: (n,) round-trip times, s.
        confidence: Level of the intervals, in (0, 1).
        outlier_band_s: Keep only samples within this distance of their cluster's mean, s
            (None: keep all).

    Raises:
        EstimationError: bad shapes or values, fewer than 2 distances, a cluster with < 2
            samples, a non-positive slope (no physical sound speed).
    """
    distance = np.asarray(distance_m, dtype=float).reshape(-1)
    rtt = np.asarray(rtt_s, dtype=float).reshape(-1)
    if distance.shape != rtt.shape:
        raise EstimationError(f"{distance.size} distances but {rtt.size} round-trip times")
    if not (np.all(np.isfinite(distance)) and np.all(np.isfinite(rtt))):
        raise EstimationError("distances and round-trip times must be finite")
    if not 0.0 < confidence < 1.0:
        raise EstimationError(f"confidence must be in (0, 1), got {confidence}")
    if outlier_band_s is not None and not outlier_band_s > 0.0:
        raise EstimationError(f"outlier band must be positive, got {outlier_band_s}")
    if np.unique(distance).size < 2:
        raise EstimationError("the regression needs samples at 2 or more distinct distances")
    clusters, keep, index = _clusters(distance, rtt, outlier_band_s)
    X = np.column_stack((np.ones(np.count_nonzero(keep)), distance[keep]))
    bread = np.linalg.inv(X.T @ X)
    intercept, slope = bread @ (X.T @ rtt[keep])
    sample_variance = np.array([cluster.variance_s2 for cluster in clusters])[index[keep]]
    covariance = bread @ (X.T @ (X * sample_variance[:, None])) @ bread
    tat_std, slope_std = np.sqrt(np.diag(covariance))
    if not slope > 0.0:
        raise EstimationError(f"round-trip time does not grow with distance (slope {slope} s/m)")
    quantile = float(stats.t.ppf(0.5 + confidence / 2.0, X.shape[0] - len(clusters)))
    slope_low, slope_high = slope - quantile * slope_std, slope + quantile * slope_std
    return RttCalibration(
        tat_s=float(intercept),
        tat_std_s=float(tat_std),
        tat_ci_s=(float(intercept - quantile * tat_std), float(intercept + quantile * tat_std)),
        sound_speed_mps=float(2.0 / slope),
        sound_speed_std_mps=float(2.0 * slope_std / slope**2),
        sound_speed_ci_mps=(
            float(2.0 / slope_high),
            float(2.0 / slope_low) if slope_low > 0.0 else math.inf,
        ),
        slope_s_per_m=float(slope),
        slope_std_s_per_m=float(slope_std),
        confidence=confidence,
        rtt_variance_s2=pooled_variance(
            [cluster.size for cluster in clusters], [cluster.variance_s2 for cluster in clusters]
        ),
        clusters=tuple(clusters),
    )


def calibrate_compass(heading_rad: npt.ArrayLike) -> CompassCalibration:
    """Mean and variance of a stationary glider's heading, rad (report eqs. 28-29, wrapped).

    Raises:
        EstimationError: fewer than 2 samples, non-finite values, or headings spread evenly
            round the circle (no mean direction).
    """
    heading = np.asarray(heading_rad, dtype=float).reshape(-1)
    if heading.size < 2:
        raise EstimationError(f"compass calibration needs at least 2 headings, got {heading.size}")
    if not np.all(np.isfinite(heading)):
        raise EstimationError("headings must be finite")
    sine, cosine = float(np.mean(np.sin(heading))), float(np.mean(np.cos(heading)))
    resultant = math.hypot(sine, cosine)
    if resultant < 1e-9:
        raise EstimationError("headings are spread evenly round the circle: no mean direction")
    mean = math.atan2(sine, cosine) % (2.0 * math.pi)
    return CompassCalibration(
        mean_rad=mean,
        variance_rad2=float(np.mean(wrap_angle_rad(heading - mean) ** 2)),
        count=int(heading.size),
        mean_resultant_length=min(resultant, 1.0),
    )


def rtt_config_fragment(
    calibration: RttCalibration, sound_speed_mps: float | None = None
) -> dict[str, Any]:
    """The estimator keys an RTT calibration sets: tat_s, sound speed, σ²_RTT.

    Args:
        calibration: From calibrate_rtt.
        sound_speed_mps: Speed for the operating site, m/s (the report calibrated 1441.5 m/s in
            Lake Washington but ran at 1480 m/s in Port Susan); None: the calibrated speed.

    Raises:
        EstimationError: the pooled variance is zero (the estimator needs a positive one), or
            the sound speed is not a positive number.
    """
    if not calibration.rtt_variance_s2 > 0.0:
        raise EstimationError("pooled round-trip-time variance is zero")
    speed = calibration.sound_speed_mps if sound_speed_mps is None else sound_speed_mps
    if not (math.isfinite(speed) and speed > 0.0):
        raise EstimationError(f"sound speed must be a positive number, got {speed}")
    return {
        "tat_s": calibration.tat_s,
        "sound_speed": {"constant_mps": float(speed)},
        "noise": {"rtt_variance_s2": calibration.rtt_variance_s2, "range_variance_m2": None},
    }


def compass_config_fragment(calibration: CompassCalibration) -> dict[str, Any]:
    """The estimator key a compass calibration sets: noise.heading_variance_rad2.

    Raises:
        EstimationError: the variance is zero (the estimator needs a positive one).
    """
    if not calibration.variance_rad2 > 0.0:
        raise EstimationError("heading variance is zero")
    return {"noise": {"heading_variance_rad2": calibration.variance_rad2}}


def fragment_yaml(fragment: dict[str, Any], comments: list[str]) -> str:
    """A configuration fragment as YAML, after ``comments`` (one '# ' line each)."""
    header = "".join(f"# {line}\n" for line in comments)
    return header + yaml.safe_dump(fragment, sort_keys=False, default_flow_style=False)


def read_rtt_calibration(path: str | Path) -> RttSamples:
    """Read a calibration CSV ``distance_m,rtt_s`` (distance >= 0, rtt > 0)."""
    path = Path(path)
    distances, rtts = [], []
    for row in csv_rows(path, RTT_CALIBRATION_COLUMNS, ()):
        distance, rtt = (cell_number(path, row, column) for column in RTT_CALIBRATION_COLUMNS)
        if distance < 0.0:
            raise InputError(str(path), row.line, "distance_m", f"negative distance: {distance}")
        if rtt <= 0.0:
            raise InputError(str(path), row.line, "rtt_s", f"round-trip time must be > 0: {rtt}")
        distances.append(distance)
        rtts.append(rtt)
    return RttSamples(np.asarray(distances, dtype=float), np.asarray(rtts, dtype=float))


def read_heading_csv(path: str | Path) -> HeadingRecord:
    """Read a heading CSV ``time_s,heading_deg`` (degrees) into radians."""
    path = Path(path)
    rows = [
        tuple(cell_number(path, row, column) for column in HEADING_COLUMNS)
        for row in csv_rows(path, HEADING_COLUMNS, ())
    ]
    table = np.asarray(rows, dtype=float)
    return HeadingRecord(table[:, 0], np.radians(table[:, 1]), 0)
