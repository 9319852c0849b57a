# Configuration of `lbl estimate`, `lbl smooth` and the estimator node: every key with what it
# does, its unit, its range and its default. A user file needs only the keys it changes; unknown
# keys are an error. Print this file with `lbl estimate --print-config`.
# References are to Techy, Morgansen, Woolsey (2010), "Long-baseline ranging system for acoustic
# underwater localization of the Seaglider" (UWAATR-2010-0001).

# Turn-around time of the replying transponder (Sec. 2.3: the glider's, 20 ms); a tat_s column in
# the pings overrides it per ping. `--tat S` overrides it.
# (s; in [0, 1])
tat_s: 0.02

# Speed of sound.
sound_speed:
  # Depth-averaged speed of sound, used when no profile is given (Sec. 2.1; Appendix A: 1480 m/s in
  # Port Susan). `--sound-speed M_S` sets it and ignores any profile below.
  # (m/s; in [1300, 1800])
  constant_mps: 1480.0

  # Profile from a CTD table: CSV with the header depth_m,temperature_c,salinity_psu, depth strictly
  # increasing. A relative path is relative to the configuration file. null: none.
  # (text; or null)
  ctd_path: null

  # Or a sound-velocity table instead of a cast: CSV with the header depth_m,sound_speed_mps (or
  # depth,speed as GARPOS writes it), depth strictly increasing. A relative path is relative to the
  # configuration file. null: none.
  # (text; or null)
  svp_path: null

  # Or an inline cast instead of ctd_path: the depths (positive down, strictly increasing), with as
  # many temperatures and salinities below. Empty lists: none.
  # (a list of values; m; each in [0, 11000])
  depth_m: []

  # In-situ temperature at each depth of the inline cast.
  # (a list of values; °C; each in [-2.5, 40])
  temperature_c: []

  # Practical salinity at each depth of the inline cast.
  # (a list of values; psu; each in [0, 42])
  salinity_psu: []

  # Equation turning a cast into sound speed: mackenzie (Mackenzie 1981) or teos10 (TEOS-10 through
  # gsw).
  # (one of mackenzie | teos10)
  equation: mackenzie

  # Latitude of the cast (TEOS-10 only); the default is Puget Sound.
  # (degrees; in [-90, 90])
  latitude_deg: 47.0

  # Longitude of the cast (TEOS-10 only).
  # (degrees; in [-180, 180])
  longitude_deg: -122.4

# Measurement and process noise.
noise:
  # Round-trip-time variance (Appendix A calibration: 1.868e-6 s²); each range then gets its own
  # variance (c/2)² σ²_RTT carried onto the plane. Give exactly one of this and range_variance_m2,
  # the other null.
  # (s²; in (0, 0.01]; or null)
  rtt_variance_s2: null

  # In-plane range variance, the same for every range (Sec. 5: 10 m², an order of magnitude above
  # the calibration, a worst case).
  # (m²; in (0, 1e+06]; or null)
  range_variance_m2: 10.0

  # Compass heading variance (Sec. 5 and Appendix A: 7.6e-5 rad²).
  # (rad²; in (0, 10])
  heading_variance_rad2: 7.6e-05

  # W: the diagonal process-noise spectral density of (N, E, ψ, Va, Vx, Vy), in m²/s, m²/s, rad²/s,
  # m²/s³, m²/s³, m²/s³ (Sec. 5: 1e-5 × (0, 0, 7.6, 0.1, 0.1, 0.1)).
  # (a list of 6 values; each in [0, 100])
  process_noise_psd: [0.0, 0.0, 7.6e-05, 1e-06, 1e-06, 1e-06]

  # Spectral density of the turn-rate random walk (motion_model turn_rate_state only).
  # (rad²/s³; in [0, 1])
  turn_rate_psd: 1e-09

  # Stationary standard deviation of each slant-range bias (range_bias common or per_beacon): a
  # first-order Gauss-Markov error (a sound speed or a ray path slightly off, drifting), with
  # range_bias_time_s; a start takes the bias at 0 with this spread.
  # (m; in (0, 1000])
  range_bias_std_m: 0.3

  # Correlation time of the slant-range biases (first-order Gauss-Markov: the correlation of one
  # bias over a lag t is exp(-t / range_bias_time_s)).
  # (s; in [0.1, 1e+06])
  range_bias_time_s: 300.0

  # Spectral density of the random walk of the vertical speed (vehicle.depth state only).
  # (m²/s³; in [0, 100])
  vertical_speed_psd: 0.0001

  # Offline (lbl estimate, lbl smooth): estimate the process noise W, the range variance and the
  # compass variance from the record itself, by expectation-maximisation over the filter and the RTS
  # smoother, starting from the values above (the live node uses them as they are). summary.json
  # gives the values used.
  estimate: false

  # Most filter-and-smoother passes of that estimation (it stops earlier when no value changes by
  # more than 5 %).
  # (in [1, 1000])
  estimate_iterations: 6

# Rejection gates.
gates:
  # A reply earlier than this after the ping is rejected (lockout or inhibit time; Sec. 2.3: 400 ms
  # for a glider never within 300 m of a node).
  # (s; in [0, 60])
  lockout_s: 0.4

  # A reply later than this is rejected: each node listens for one window (Sec. 2.3: 4 s). Must
  # exceed lockout_s.
  # (s; in (0, 60])
  window_s: 4.0

  # Difference filter on each node's consecutive replies (Sec. 2.1, Fig. 2): a slant range may
  # change by at most difference_slack_m + this × the time since the node's last accepted reply. The
  # largest rate of change of a slant range (glider, current, buoy drift).
  # (m/s; in (0, 100])
  difference_max_speed_mps: 1.0

  # Offline: widen difference_max_speed_mps to twice the 90th percentile of the record's own slant-
  # range rates (consecutive replies of a node) when that is larger: a fast vehicle (a ship) is not
  # cut by a glider's bound. summary.json gives the bound used.
  difference_from_data: true

  # Range change the difference filter always allows (measurement noise).
  # (m; in [0, 10000])
  difference_slack_m: 5.0

  # After this many consecutive rejections of a node, a reply that agrees with the previous rejected
  # one becomes the new reference (a real jump is taken back).
  # (in [1, 1000])
  difference_reanchor_after: 3

  # Chi-square gate on the normalised innovation of each filter update: the probability inside it
  # (0.9973: 3 sigma); 1.0 disables the gate.
  # (in (0, 1])
  innovation_gate_probability: 0.9973

  # A node's position may move between its consecutive answered pings by at most beacon_jump_slack_m
  # + this × the time between them; a larger move is rejected as beacon_jump (a GPS glitch). The
  # largest drift speed of a surface node.
  # (m/s; in [0, 100])
  beacon_max_drift_mps: 1.0

  # Node position change always allowed (GPS noise of two fixes).
  # (m; in [0, 100000])
  beacon_jump_slack_m: 20.0

  # A compass reading farther than this from the filter's predicted heading is rejected as
  # heading_spike; null: no spike check.
  # (degrees; in (0, 180]; or null)
  heading_spike_deg: 45.0

  # A turn-rate input (the attitude file's turn_rate_dps) beyond ± this is rejected.
  # (°/s; in (0, 360])
  max_turn_rate_dps: 11.5

  # Whether the innovation gate applies to compass readings too. Off by default: with the turn rate
  # unknown the report's model lags the heading through a steady turn (NIS about 14 at 0.9 °/s), so
  # a gate would reject every reading of Section 5.
  gate_headings: false

# Motion model: report (6 states, eqs. 8-13, the turn rate u an input: the attitude file's
# turn_rate_dps, 0 when absent) or turn_rate_state (7 states, the turn rate a random-walk state).
# (one of report | turn_rate_state)
motion_model: report

# slant: each round trip as the mean of its two legs in 3-D (vehicle depth, lever arm, motion during
# the round trip, beacons above or below); in_plane: the report's in-plane range (Sec. 3.1), which
# needs the beacon above or below by less than the slant range.
# (one of slant | in_plane)
range_model: in_plane

# Slant-range errors correlated in time: none (white range noise only), common (one bias state added
# to every slant range) or per_beacon (one bias state per beacon, offline only: the beacons come
# from the record); each bias a first-order Gauss-Markov process of noise.range_bias_std_m and
# noise.range_bias_time_s. With range_model in_plane the bias is added to the slant range before its
# projection onto the plane.
# (one of none | common | per_beacon)
range_bias: none

# The tracked vehicle.
vehicle:
  # replies: the beacons interrogate and the vehicle replies (the glider day), the range's epoch is
  # when the vehicle heard the ping; interrogates: the vehicle interrogates and the beacons reply (a
  # ship ranging seafloor transponders), the epoch is the mid-point of its transmit and receive.
  # (one of replies | interrogates)
  role: replies

  # The vehicle's transducer relative to the tracked point (a ship's GNSS antenna; the glider's
  # centre), forward, rightward and downward in the vehicle's frame; rotated by the attitude
  # (heading, pitch, roll of the attitude input; pitch and roll 0 when not given) at each leg of
  # each round trip (slant range model).
  # (a list of 3 values; m; each in [-1000, 1000])
  transducer_offset_frd_m: [0.0, 0.0, 0.0]

  # attitude: the depth of the tracked point from the attitude input; state: estimated by the filter
  # from the ranges (no attitude input needed for the depth; slant range model).
  # (one of attitude | state)
  depth: attitude

  # Depth the depth state starts from, and the depth its sound speed is taken at (vehicle.depth
  # state only).
  # (m; in [-1000, 11000])
  nominal_depth_m: 50.0

# Direct position measurements (surface GPS fixes).
position_fixes:
  # Whether the filter and the smoothers use the position fixes given (each with its own stated
  # accuracy).
  use: true

  # Chi-square gate (2 degrees of freedom) on a fix's distance from the filter: the probability
  # inside it; 1.0 disables the gate.
  # (in (0, 1])
  gate_probability: 0.9999

# Offline, with noise.estimate: run both motion models (report and turn_rate_state), each with its
# noise estimated from the record, and keep the one whose innovations explain the record best
# (summary.json gives both scores); false: motion_model.
choose_motion_model: true

# The filter's initial speed, current and uncertainty.
initial_state:
  # Initial flow-relative speed (Sec. 5: Va0 = 0.2 m/s).
  # (m/s; in [0, 10])
  speed_mps: 0.2

  # Initial current, north (Sec. 5: 0).
  # (m/s; in [-10, 10])
  current_north_mps: 0.0

  # Initial current, east (Sec. 5: 0).
  # (m/s; in [-10, 10])
  current_east_mps: 0.0

  # Initial standard deviations of (N, E, ψ, Va, Vx, Vy, ω) in m, m, rad, m/s, m/s, m/s, rad/s (ω:
  # turn_rate_state only). The fix's covariance replaces N, E and the compass variance replaces ψ; a
  # kinematic fit's ground velocity is split between Va and the current in proportion to these
  # spreads (wide: any vehicle, from a glider to a ship).
  # (a list of 7 values; each in (0, 1e+06])
  std: [10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 0.02]

  # How the filter starts and restarts: kinematic_fit (position and ground velocity fitted to the
  # ranges of fit_window_s) or static_fix (the report: one cycle's static fix, with speed_mps and
  # the current above).
  # (one of kinematic_fit | static_fix)
  start: static_fix

  # The kinematic fit's window: the ranges from the first one after a compass reading until this
  # long after it (at least 6 ranges of 3 beacons).
  # (s; in (0, 3600])
  fit_window_s: 60.0

  # Initial standard deviation of the depth state about vehicle.nominal_depth_m (vehicle.depth state
  # only).
  # (m; in (0, 10000])
  depth_std_m: 30.0

  # Initial standard deviation of the vertical speed (vehicle.depth state only).
  # (m/s; in (0, 100])
  vertical_speed_std_mps: 0.2

# Period of a full ranging cycle: a static fix uses the ranges of one cycle (Sec. 2.3: three 4 s
# windows, 12 s).
# (s; in (0, 3600])
cycle_s: 12.0

# Depth and heading are interpolated from the attitude file at each reply time; across a gap longer
# than this (or this far beyond the first or last record) the ping is rejected as no_glider_depth. A
# Seaglider logs every 5-60 s, a few s longer across motor moves and apogee (sg561: 30 s, at most
# 33.3 s; sg236: 5-10 s, at most 17.9 s); its depth and heading change steadily between samples. The
# gap between two dives' files (the surface interval, minutes) stays a gap.
# (s; in (0, 86400])
attitude_max_gap_s: 90.0

# Supervision of the filter. When one of the divergence bounds is passed the filter counts a
# divergence, drops its track and starts again from the next static fix (past degraded_fraction of a
# bound it reports itself degraded).
health:
  # Divergence when the position variance var_north + var_east exceeds this (1e6: a 1 km position
  # error).
  # (m²; in (0, 1e+12])
  max_position_variance_m2: 1000000.0

  # Divergence after this many consecutive rejections of the ranges (innovation gate), of the
  # compass readings (spike), or of everything as out of order (a wrong time stamp in the filter).
  # (in [1, 1e+06])
  max_consecutive_rejections: 12

  # Accepted range updates whose mean normalised innovation squared (NIS) is watched.
  # (in [1, 100000])
  nis_window: 30

  # Divergence when that mean NIS exceeds this (its expectation is 1).
  # (in (0, 1e+06])
  nis_mean_limit: 6.0

  # When ranges come back after this long without one (the glider surfaced; Sec. 6: replies are lost
  # above 20 m), the filter starts again from a static fix instead of gating the returning ranges
  # against a prediction that drifted meanwhile; null: never.
  # (s; in (0, 1e+07]; or null)
  max_range_gap_s: 300.0

  # When an input (range or compass) comes this long after the filter's state, the filter drops the
  # state and starts again from the next static fix; null: never.
  # (s; in (0, 1e+07]; or null)
  max_gap_s: null

  # Consecutive ranging cycles whose static fix (from that cycle's own, mutually consistent ranges)
  # disagrees with the filter's position: the filter is stuck on a wrong position that a few ranges
  # still fit, and restarts from the fix; null: no check.
  # (in [1, 1e+06]; or null)
  max_fix_disagreements: 3

  # Probability inside the chi-square gates of the static-fix check: on the filter-to-fix distance
  # (2 degrees of freedom) and on the fix's own range residuals.
  # (in (0, 1))
  fix_gate_probability: 0.9999

  # Least time between two static-fix checks (0: every cycle; each check costs one least-squares
  # fix).
  # (s; in [0, 1e+07])
  fix_check_interval_s: 0.0

  # Distance between the filter and a static fix that the check always allows, beyond both
  # covariances (the fix is referred to the filter's time with the filter's own velocity, whose
  # uncertainty over the lag is allowed for too).
  # (m; in [0, 10000])
  fix_slack_m: 1.0

  # An epoch farther than this from every range and position fix of its track segment (the filter:
  # since the last one) is marked unobserved (the observed column of filter.csv and smoothed.csv): a
  # prediction across a gap, never to be drawn or scored as track.
  # (s; in (0, 1e+07])
  unobserved_after_s: 60.0

  # Past this fraction of any divergence bound above, the filter reports itself degraded.
  # (in (0, 1])
  degraded_fraction: 0.5

# The offline smoother that writes smoothed.csv (lbl estimate).
smoother:
  # rts: the Rauch-Tung-Striebel smoother over the filter's history; batch: the batch maximum-a-
  # posteriori smoother over the whole record (constant-turn model with the turn rate a state, a
  # robust range loss, range_bias common as its Gauss-Markov bias state), started from the RTS
  # track, with the noise levels the filter used (estimated ones with noise.estimate); with
  # range_model slant it takes each round trip as an in-plane range from the vehicle's mean
  # transducer position. batch needs range_bias none or common and, with range_model slant,
  # vehicle.depth attitude. On a glider's day (its dive files given) batch takes, as the filter
  # does, the surface GPS fixes the filter applied as updates (not those its gate refused or that
  # came before its start; also lbl estimate --fixes) at their stated accuracy, and each dive's
  # start and end: the speed through the water freed there (initial_state.std's Va) and held at 0
  # from each surfacing (0.02 m/s), so the track drifts with the current at the surface.
  # (one of rts | batch)
  method: rts

  # batch: whitened range residual, in standard deviations, beyond which a range's loss grows only
  # logarithmically (Cauchy's tail) instead of quadratically, so that a multipath range pulls less
  # the longer it is; null: plain least squares.
  # (in (0, 1000]; or null)
  robust_threshold_sigma: 3.0

  # batch: most cost evaluations of its Levenberg-Marquardt solver (summary.json gives the number
  # used and whether it converged).
  # (in [1, 1e+06])
  max_evaluations: 2000
