# Estimator node: RangePreprocessor + TrackFilter (the code of `lbl estimate`).
# Every key with its unit and default; a file needs only the keys it changes.

# lbl_estimator YAML (as for `lbl estimate`); '' = defaults
# (text)
estimator_config: ""

# hold input this long (node clock) to sort it by stamp, s
# (in (0, inf])
latency_s: 8.0

# attitude records kept for depth lookup, s
# (in (0, inf])
attitude_history_s: 600.0

# how often the queue is checked, s (node clock)
# (in (0, 3600])
release_period_s: 0.5

# period of /diagnostics, s (node clock)
# (in (0, 86400])
diagnostics_period_s: 1.0

# frame of the outputs: REP 103 ENU, x east, y north
# (text)
frame_id: map

# body frame of the odometry
# (text)
child_frame_id: base_link

# every this many pose updates one pose joins /lbl/track, updates
# (in [1, inf])
track_every: 10

# poses kept in /lbl/track (the newest), poses
# (in [1, inf])
track_length: 1000

# save the filter state (time, x, P) here; loaded at start ('' = no)
# (text)
state_file: ""

# write the state file every this many filter updates
# (in [1, inf])
state_every: 10

# use a saved state only this long before the first input, s
# (in (0, inf])
state_max_age_s: 300.0

# trace each range and pose on the harness's channel (simulation)
trace: false

# no attitude: glider depth assumed until the ranges give one, m
# (in [0, 11000])
ranges_only_depth_m: 50.0

# no attitude: std of the course over ground the filter starts from as heading, deg
# (in (0, 180])
ranges_only_course_std_deg: 20.0
