"""The flight model (lbl_estimator/flight_model.py) against the Seaglider basestation's own
results in the shared sg236 dive 3 `.nc` (target: speed within 1 cm/s and glide angle within
0.5° RMS of `speed` and `glide_angle`).

The `.nc` holds the basestation's inputs and outputs on the CTD time grid: `buoyancy` (g, its
final estimate: CT-derived in-situ density × volume corrected for compression and thermal
expansion, minus mass, plus the flooded-fairing term) and pitch (`eng_pitchAng`, interpolated
here to `ctd_time`) go into its hydrodynamic model ("hdm": `speed`, `horz_speed`,
`glide_angle`), the measured vertical speed into its glide-slope model ("gsm": `speed_gsm`,
`glide_angle_gsm`). Compared here, on the samples the basestation calls flying:

1. the buoyancy model, steady, on every such sample and on those where the basestation's
   unsteady-flight lag changes nothing;
2. the same with that lag (``lagged_flight``) over the basestation's own flying samples;
3. the vertical-speed model fed the basestation's vertical speed, and fed −d(ctd_depth)/dt;
4. what a user with only depth and pitch gets (the vertical-speed model) against `speed`;
5. buoyancy computed here from `eng_vbdCC`, `density_insitu`, `ctd_pressure`, `temperature`
   and the compressibility and thermal expansion in the file, with the hull volume at zero VBD
   fitted (the file does not carry it), against the file's `buoyancy`, and the speed from it.

Run: ``.venv/bin/python bench/flight_model_check.py [--nc PATH]``
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NamedTuple

import numpy as np

from lbl_estimator.flight_model import (
    UNSTEADY_LAG_S,
    SteadyFlight,
    lagged_flight,
    steady_flight_from_buoyancy,
    steady_flight_from_vertical_speed,
)
from lbl_estimator.readers.seaglider import read_nc

DEFAULT_NC = Path(__file__).resolve().parents[2] / "shared" / "data" / "seaglider" / "p2360003.nc"


class Figures(NamedTuple):
    """RMS differences from the basestation (speed cm/s, horizontal speed cm/s, angle deg) and
    the number of samples compared."""

    speed_cm_s: float
    horizontal_cm_s: float
    angle_deg: float
    samples: int


def _figures(flight: SteadyFlight, speed, horizontal, angle, where) -> Figures:
    use = where & flight.flying
    speed_error = (flight.speed_mps - speed)[use] * 100.0
    horizontal_error = (flight.horizontal_speed_mps - horizontal)[use] * 100.0
    angle_error = np.degrees(flight.glide_angle_rad)[use] - angle[use]

    def rms(values):
        return float(np.sqrt(np.mean(values**2)))

    return Figures(rms(speed_error), rms(horizontal_error), rms(angle_error), int(use.sum()))


class Comparison(NamedTuple):
    """Every figure the bench prints."""

    hdm_steady: Figures
    hdm_steady_where_lag_idle: Figures
    hdm_lagged: Figures
    hdm_lagged_away_from_stalls: Figures
    largest_lagged_errors: tuple[tuple[float, float, float], ...]  # (elapsed s, cm/s, deg)
    gsm_given_its_w: Figures
    gsm_own_w: Figures
    gsm_unsolved: int
    depth_only_vs_hdm: Figures
    depth_only_median_cm_s: float
    observed_w_cm_s: float
    hdm_w_cm_s: float
    fitted_volume_cc: float
    buoyancy_rms_g: float
    hdm_own_buoyancy: Figures


def compare(path: str | Path = DEFAULT_NC) -> Comparison:
    """All the figures for one basestation `.nc`."""
    import h5py  # noqa: PLC0415 (only the reference outputs are read directly)

    dive = read_nc(path)
    params = dive.flight_model
    if params is None:
        raise SystemExit(f"{path}: no flight-model constants in the file")
    with h5py.File(path, "r") as nc:
        var = {name: np.asarray(nc[name][()], dtype=float) for name in (
            "ctd_time", "time", "eng_pitchAng", "eng_vbdCC", "buoyancy", "speed", "horz_speed",
            "glide_angle", "speed_gsm", "horz_speed_gsm", "glide_angle_gsm", "vert_speed",
            "vert_speed_gsm", "ctd_depth", "ctd_pressure", "temperature", "density_insitu",
        )}  # fmt: skip
        calib = {name: float(nc[f"sg_cal_{name}"][()]) for name in (
            "abs_compress", "therm_expan", "temp_ref", "mass",
        )}  # fmt: skip
    time_s = var["ctd_time"]
    pitch = np.radians(np.interp(time_s, var["time"], var["eng_pitchAng"]))
    speed, horizontal = var["speed"] / 100.0, var["horz_speed"] / 100.0
    flying = speed > 0.0  # the basestation writes 0 where it calls the glider stalled

    steady = steady_flight_from_buoyancy(var["buoyancy"] / 1000.0, pitch, params)
    only_flying = SteadyFlight(
        np.where(flying, steady.speed_mps, np.nan),
        np.where(flying, steady.glide_angle_rad, np.nan),
        steady.attack_angle_rad,
    )
    lagged = lagged_flight(time_s, only_flying, UNSTEADY_LAG_S)
    stalled_times = time_s[~flying]
    gaps = np.abs(time_s[:, None] - stalled_times[None, :])
    near_stall = (gaps <= UNSTEADY_LAG_S).any(axis=1) if stalled_times.size else ~flying
    lag_idle = np.abs(lagged.speed_mps - steady.speed_mps) < 0.001
    hdm = (speed, horizontal, var["glide_angle"])
    lagged_error = np.where(flying & lagged.flying, np.abs(lagged.speed_mps - speed), 0.0)
    worst = np.argsort(lagged_error)[::-1][:5]
    largest = tuple(
        (
            float(time_s[i] - dive.start_s),
            float(lagged_error[i] * 100.0),
            float(np.degrees(lagged.glide_angle_rad[i]) - var["glide_angle"][i]),
        )
        for i in worst
    )

    gsm = (var["speed_gsm"] / 100.0, var["horz_speed_gsm"] / 100.0, var["glide_angle_gsm"])
    # Where the glide-slope iteration does not converge the basestation sets angle = pitch.
    solved = (gsm[0] > 0.0) & (np.abs(var["glide_angle_gsm"] - np.degrees(pitch)) > 1e-6)
    own_w = -np.gradient(var["ctd_depth"], time_s)
    gsm_given = steady_flight_from_vertical_speed(var["vert_speed_gsm"] / 100.0, pitch, params)
    gsm_own = steady_flight_from_vertical_speed(own_w, pitch, params)
    descent = flying & (pitch < 0.0)

    # Buoyancy from the hull: B = ρ V − m, V = (V0 + vbd) exp(−κ p + ε (T − T_ref)); V0 fitted.
    vbd_cc = np.interp(time_s, var["time"], var["eng_vbdCC"])
    factor = np.exp(
        -calib["abs_compress"] * var["ctd_pressure"]
        + calib["therm_expan"] * (var["temperature"] - calib["temp_ref"])
    )
    rho = var["density_insitu"]
    usable = np.isfinite(rho * factor * var["buoyancy"]) & flying
    # B/1000 + m = ρ f (V0 + vbd)·1e-6  →  V0 by least squares, cc.
    target = (var["buoyancy"] / 1000.0 + calib["mass"]) / (rho * factor * 1e-6) - vbd_cc
    volume_cc = float(np.mean(target[usable]))
    own_buoyancy_kg = rho * factor * (volume_cc + vbd_cc) * 1e-6 - calib["mass"]
    buoyancy_rms_g = float(
        np.sqrt(np.mean(((own_buoyancy_kg * 1000 - var["buoyancy"])[usable]) ** 2))
    )
    own = steady_flight_from_buoyancy(own_buoyancy_kg, pitch, params)

    return Comparison(
        hdm_steady=_figures(steady, *hdm, flying),
        hdm_steady_where_lag_idle=_figures(steady, *hdm, flying & lag_idle),
        hdm_lagged=_figures(lagged, *hdm, flying),
        hdm_lagged_away_from_stalls=_figures(lagged, *hdm, flying & ~near_stall),
        largest_lagged_errors=largest,
        gsm_given_its_w=_figures(gsm_given, *gsm, solved),
        gsm_own_w=_figures(gsm_own, *gsm, solved),
        gsm_unsolved=int(np.count_nonzero((gsm[0] > 0.0) & ~solved)),
        depth_only_vs_hdm=_figures(gsm_own, *hdm, flying),
        depth_only_median_cm_s=float(
            np.median((gsm_own.speed_mps - speed)[flying & gsm_own.flying]) * 100
        ),
        observed_w_cm_s=float(np.median(own_w[descent]) * 100),
        hdm_w_cm_s=float(np.median(var["vert_speed"][descent])),
        fitted_volume_cc=volume_cc,
        buoyancy_rms_g=buoyancy_rms_g,
        hdm_own_buoyancy=_figures(own, *hdm, flying),
    )


def _line(label: str, figures: Figures) -> str:
    return (
        f"  {label:<58} speed {figures.speed_cm_s:6.3f} cm/s  horizontal "
        f"{figures.horizontal_cm_s:6.3f} cm/s  angle {figures.angle_deg:6.3f} deg  "
        f"({figures.samples} samples)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nc", type=Path, default=DEFAULT_NC, help="a basestation per-dive .nc")
    args = parser.parse_args()
    result = compare(args.nc)
    print(f"flight model against the basestation, {args.nc.name} (RMS differences):")
    print("buoyancy + pitch → basestation speed, horz_speed, glide_angle (hdm):")
    print(_line("steady, every sample the basestation flies", result.hdm_steady))
    print(_line("steady, where its unsteady lag changes nothing", result.hdm_steady_where_lag_idle))
    print(_line(f"with the basestation's {UNSTEADY_LAG_S:.0f} s lag", result.hdm_lagged))
    print(
        _line(
            f"with the lag, over {UNSTEADY_LAG_S:.0f} s from a stalled stretch",
            result.hdm_lagged_away_from_stalls,
        )
    )
    worst = ", ".join(
        f"{t:.0f} s: {s:.1f} cm/s {a:+.1f}°" for t, s, a in result.largest_lagged_errors
    )
    print(f"    largest with the lag (elapsed time: speed, angle): {worst}")
    print("vertical speed + pitch → speed_gsm, horz_speed_gsm, glide_angle_gsm (gsm):")
    print(_line("fed the basestation's vertical speed", result.gsm_given_its_w))
    print(_line("fed -d(ctd_depth)/dt", result.gsm_own_w))
    print(
        f"    ({result.gsm_unsolved} apogee samples left out: the basestation sets angle = pitch)"
    )
    print("depth and pitch only (vertical-speed model) against the hdm speed:")
    print(_line("vertical-speed model vs speed, horz_speed, glide_angle", result.depth_only_vs_hdm))
    print(
        f"    median speed difference {result.depth_only_median_cm_s:+.1f} cm/s: on the descent "
        f"the glider sank at {result.observed_w_cm_s:.1f} cm/s, the hdm says "
        f"{result.hdm_w_cm_s:.1f} cm/s"
    )
    print("buoyancy computed here from vbdCC, in-situ density, pressure, temperature:")
    print(
        f"    hull volume at zero VBD fitted: {result.fitted_volume_cc:.0f} cc; against the file's "
        f"buoyancy: {result.buoyancy_rms_g:.1f} g RMS"
    )
    print(_line("steady, with that buoyancy", result.hdm_own_buoyancy))


if __name__ == "__main__":
    main()
