# Configuration of `lbl estimate` (and of the estimator node). Every key, with its unit and
# default. A user file needs only the keys it changes; unknown keys are an error.
# Print this file with `lbl estimate --print-config`.
# References are to Techy, Morgansen, Woolsey (2010), "Long-baseline ranging system for acoustic
# underwater localization of the Seaglider".

# Turn-around time of the glider's transponder, s (Sec. 2.3: 20 ms). `--tat S` overrides it.
tat_s: 0.020

sound_speed:
  # Depth-averaged speed of sound, m/s, used when no profile is given (Sec. 2.1).
  # `--sound-speed M_S` sets it and ignores any profile below.
  constant_mps: 1480.0
  # Profile from a CTD table: CSV with the header depth_m,temperature_c,salinity_psu, depth
  # strictly increasing. A relative path is relative to the configuration file. null: none.
  ctd_path: null
  # Or an inline cast (instead of ctd_path): equally long lists of depth (m, positive down),
  # in-situ temperature (°C) and practical salinity (psu). Empty lists: none.
  depth_m: []
  temperature_c: []
  salinity_psu: []
  # Equation turning the cast into sound speed: mackenzie (Mackenzie 1981) | teos10 (gsw).
  equation: mackenzie
  # Position of the cast, degrees (TEOS-10 only). Defaults: Puget Sound.
  latitude_deg: 47.0
  longitude_deg: -122.4

noise:
  # Give exactly one of rtt_variance_s2 and range_variance_m2 (the other null).
  # Round-trip-time variance, s² (Appendix A calibration: 1.868e-6 s²); each range then gets
  # its own variance (c/2)² σ²_RTT projected onto the plane.
  rtt_variance_s2: null
  # In-plane range variance, m², the same for every range (Sec. 5: 10 m², an order of
  # magnitude above the calibration, a worst case).
  range_variance_m2: 10.0
  # Compass heading variance, rad² (Sec. 5 and Appendix A: 7.6e-5 rad²).
  heading_variance_rad2: 7.6e-5
  # W: diagonal process-noise spectral density per second for (N, E, ψ, Va, Vx, Vy), in
  # m²/s, m²/s, rad²/s, m²/s³, m²/s³, m²/s³ (Sec. 5: 1e-5 × (0, 0, 7.6, 0.1, 0.1, 0.1)).
  process_noise_psd: [0.0, 0.0, 7.6e-5, 1.0e-6, 1.0e-6, 1.0e-6]
  # Spectral density of the turn-rate random walk, rad²/s³ (motion_model turn_rate_state only).
  turn_rate_psd: 1.0e-9

gates:
  # A reply earlier than this after the ping is rejected (lockout / inhibit time), s
  # (Sec. 2.3: 400 ms for a glider never within 300 m of a node).
  lockout_s: 0.4
  # A reply later than this is rejected (each node listens one 4 s window), s (Sec. 2.3).
  window_s: 4.0
  # Difference filter, per node, on consecutive replies (Sec. 2.1, Fig. 2): a slant range may
  # change by at most slack + max_speed × time since the node's last accepted reply.
  # Largest rate of change of a slant range (glider + current + buoy drift), m/s.
  difference_max_speed_mps: 1.0
  # Range change always allowed (measurement noise), m.
  difference_slack_m: 5.0
  # After this many consecutive rejections of a node, a reply that agrees with the previous
  # rejected one becomes the new reference (a real jump is taken back), count.
  difference_reanchor_after: 3
  # Chi-square gate on the normalised innovation of each EKF update, probability in (0, 1];
  # 1.0 disables the gate. 0.9973 is the 3-sigma probability.
  innovation_gate_probability: 0.9973
  # A node's position may move between its consecutive answered pings by at most
  # slack + drift × time between them; a larger move is rejected as beacon_jump (a GPS glitch).
  # Largest drift speed of a surface node, m/s.
  beacon_max_drift_mps: 1.0
  # Position change always allowed (GPS noise of two fixes), m.
  beacon_jump_slack_m: 20.0
  # A compass reading more than this from the filter's predicted heading is rejected as
  # heading_spike, degrees in (0, 180]; null: no spike check. (The chi-square gate above applies
  # to ranges only: the report model lags the heading in a turn.)
  heading_spike_deg: 45.0
  # A turn-rate input (attitude file's turn_rate_dps) beyond ± this is rejected, °/s.
  max_turn_rate_dps: 11.5

# Motion model: report (6 states, eqs. 8-13, turn rate u an input: the attitude file's
# turn_rate_dps, 0 when absent) | turn_rate_state (7 states, turn rate a random-walk state).
motion_model: report

initial_state:
  # Initial flow-relative speed, m/s (Sec. 5: Va0 = 0.2 m/s).
  speed_mps: 0.2
  # Initial current, north and east, m/s (Sec. 5: 0 and 0).
  current_north_mps: 0.0
  current_east_mps: 0.0
  # Initial standard deviations of (N, E, ψ, Va, Vx, Vy, ω) in m, m, rad, m/s, m/s, m/s, rad/s
  # (ω used by turn_rate_state only). The position and heading come from the first static fix
  # and the compass: the fix's covariance replaces N, E and the compass variance replaces ψ.
  std: [10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02]

# Period of a full ranging cycle, s: static fixes use the ranges of one cycle (Sec. 2.3:
# three 4 s windows = 12 s).
cycle_s: 12.0

# Depth and heading are interpolated from the attitude file at each reply time; across a gap
# longer than this (or this far beyond the first / last record) the ping is rejected as
# no_glider_depth, s.
attitude_max_gap_s: 30.0

# Filter divergence: when one of these bounds is passed the filter counts a divergence, drops
# its track and re-initialises from the next static fix (past half of a bound it reports
# itself degraded).
health:
  # Position variance var_north + var_east, m² (1e6: a 1 km position error).
  max_position_variance_m2: 1.0e+6
  # Consecutive rejections of the ranges (innovation gate), of the compass readings (spike), or
  # of everything as out of order (a wrong time stamp in the filter), count.
  max_consecutive_rejections: 12
  # Accepted range updates whose mean normalised innovation squared is watched, count.
  nis_window: 30
  # Limit of that mean (its expectation is 1), dimensionless.
  nis_mean_limit: 6.0
  # When ranges come back after this long without one (the glider surfaced, Sec. 6: replies
  # are lost above 20 m), the filter starts again from a static fix rather than gating the
  # returning ranges against a prediction that drifted meanwhile, s. null: never.
  max_range_gap_s: 300.0
  # Consecutive ranging cycles whose static fix (from that cycle's own, mutually consistent
  # ranges) disagrees with the filter's position: the filter is stuck on a wrong position that
  # a few ranges still fit, and restarts from the fix, count. null: no check.
  max_fix_disagreements: 3
  # Probability inside the chi-square (2 dof) gate on the filter-to-fix distance, with both
  # covariances and the glider's motion during the cycle allowed for, in (0, 1).
  fix_gate_probability: 0.9999
