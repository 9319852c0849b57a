"""The report's numbers, each with the section it comes from, and the simulated channel's
defaults; every other module imports them.

Techy, Morgansen, Woolsey (2010), *Long-Baseline Ranging System for Acoustic Underwater
Localization of the Seaglider Underwater Glider*, UWAATR-2010-0001 ("the report"). These are
defaults and the Section 5 scenario, not laws: configuration overrides them.

Units: s, m, m/s, s², m², rad, rad², rad/s.
"""

from __future__ import annotations

import math

__all__ = [
    "CYCLE_S",
    "DEFAULT_SIM_START_S",
    "DROPOUT_PROBABILITY",
    "GLIDER_LOCKOUT_S",
    "HEADING_VARIANCE_RAD2",
    "INITIAL_SPEED_MPS",
    "MULTIPATH_MEAN_DELAY_S",
    "MULTIPATH_PROBABILITY",
    "NODE_LOCKOUT_S",
    "PROCESS_NOISE_PSD",
    "RANGE_VARIANCE_M2",
    "RTT_VARIANCE_S2",
    "SECTION5_CURRENT_EAST_MPS",
    "SECTION5_CURRENT_NORTH_MPS",
    "SECTION5_DURATION_S",
    "SECTION5_MEASUREMENT_INTERVAL_S",
    "SECTION5_NODE_DISTANCE_M",
    "SECTION5_SPEED_MPS",
    "SECTION5_TURN_RATE_RPS",
    "SOUND_SPEED_MPS",
    "SURFACE_LOSS_DEPTH_M",
    "SURFACE_LOSS_PROBABILITY",
    "TAT_S",
    "TRANSPONDER_DEPTH_M",
    "WINDOWS_PER_CYCLE",
    "WINDOW_S",
]

# --- the ranging system (Sec. 2) ---------------------------------------------------------------

#: Turn-around time of the glider's transponder, s (Sec. 2.3: "The turn-around time on the
#: glider is 20 ms").
TAT_S = 0.020
#: Speed of sound, m/s (Appendix A: 1480 m/s, "more typical for seawater in Port Susan" than
#: the 1440 m/s of the Lake Washington calibration).
SOUND_SPEED_MPS = 1480.0
#: Each node's time window: it pings at the window's start and listens at most this long, s
#: (Sec. 2.3, Fig. 5b: 4 s).
WINDOW_S = 4.0
#: Windows in one ranging cycle, one per node (Sec. 2.3: three nodes, round robin).
WINDOWS_PER_CYCLE = 3
#: Period of a full ranging cycle, s (Sec. 2.3: "12 seconds period for an entire ranging cycle").
CYCLE_S = WINDOWS_PER_CYCLE * WINDOW_S
#: Ping lockout (inhibit) time of a node, s (Sec. 2.3: 400 ms when the glider is never within
#: 300 m of a node).
NODE_LOCKOUT_S = 0.400
#: Lockout time of the glider's pinger after an interrogation it answered, s (Sec. 2.3: 3.5 s
#: with the 4 s window).
GLIDER_LOCKOUT_S = 3.5
#: Depth of the nodes' transponders, m (Sec. 6: lowered below the freshwater lens, to 20 m).
TRANSPONDER_DEPTH_M = 20.0
#: Above this depth the glider's replies are mostly lost, m (Sec. 2.1: data restricted to
#: depths below 20 m; Sec. 6, Fig. 10).
SURFACE_LOSS_DEPTH_M = 20.0
#: 2010-07-15 18:00:00 UTC, the day of the report's field data (Sec. 2.1, Fig. 2), s since the
#: epoch: a simulated day starts then unless told otherwise.
DEFAULT_SIM_START_S = 1_279_216_800.0

# --- the simulated channel (this project's choice: the report gives no figures) ---------------

#: Chance that the detected reply is a reflected arrival instead of the direct one.
MULTIPATH_PROBABILITY = 0.03
#: Mean extra delay of a reflected arrival (exponential), s.
MULTIPATH_MEAN_DELAY_S = 0.1
#: Chance of losing a reply while the glider is shallower than SURFACE_LOSS_DEPTH_M.
SURFACE_LOSS_PROBABILITY = 0.9
#: Chance of losing a reply at any depth.
DROPOUT_PROBABILITY = 0.0

# --- calibration (Appendix A) -------------------------------------------------------------------

#: Round-trip-time variance, s² (Appendix A: σ²_RTT = 1.868 ms²).
RTT_VARIANCE_S2 = 1.868e-6
#: Compass heading variance, rad² (Appendix A: σ²_ψ = 7.6 · 10⁻⁵; Sec. 5 uses it in V).
HEADING_VARIANCE_RAD2 = 7.6e-5

# --- the filter of Section 5 --------------------------------------------------------------------

#: In-plane range variance of the filter, m² (Sec. 5, V: 10 m², an order of magnitude above the
#: calibration, a worst case).
RANGE_VARIANCE_M2 = 10.0
#: W, the process-noise spectral density of (N, E, ψ, Va, Vx, Vy), per second (Sec. 5:
#: 10⁻⁵ · diag(0, 0, 7.6, 0.1, 0.1, 0.1); m²/s, m²/s, rad²/s, m²/s³, m²/s³, m²/s³).
PROCESS_NOISE_PSD = (0.0, 0.0, 7.6e-5, 1.0e-6, 1.0e-6, 1.0e-6)
#: Initial flow-relative speed of the filter, m/s (Sec. 5: Va0 = 0.2 m/s; Vx0 = Vy0 = 0).
INITIAL_SPEED_MPS = 0.2

# --- the scenario of Section 5 ------------------------------------------------------------------

#: Length of the simulation, s (Sec. 5: 20 minutes).
SECTION5_DURATION_S = 1200.0
#: True flow-relative speed Va, m/s (Sec. 5).
SECTION5_SPEED_MPS = 0.3
#: True current Vx (north) and Vy (east), m/s (Sec. 5).
SECTION5_CURRENT_NORTH_MPS = 0.1
SECTION5_CURRENT_EAST_MPS = -0.2
#: True, constant turn rate, rad/s (Sec. 5: u = 0.9 °/s, unknown to the filter).
SECTION5_TURN_RATE_RPS = math.radians(0.9)
#: A range (round robin over the nodes) and a compass reading every this long, s (Sec. 5: 4 s).
SECTION5_MEASUREMENT_INTERVAL_S = 4.0
#: Distance of each node from the start, in a triangle, m (Sec. 5: "approximately 1 km").
SECTION5_NODE_DISTANCE_M = 1000.0
