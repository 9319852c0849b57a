# Glider transponder node (simulation): trajectory, attitude log, acoustic channel.
# Every key with its unit and default; a file needs only the keys it changes.

# profile (sim.glider dive profile) | seaglider (its files)
# (text)
trajectory: profile

# Seaglider dives to fly (trajectory: seaglider): .eng (.log beside it), .nc, folders
# (a list of values)
glider_files: []

# trajectory time at the simulation start, s
# (in [0, inf])
trajectory_offset_s: 600.0

# length of trajectory simulated after the offset, s
# (in (0, inf])
duration_s: 7200.0

# glider position north of the origin at trajectory t=0, m
# (in [-inf, inf])
start_north_m: 0.0

# glider position east of the origin at trajectory t=0, m
# (in [-inf, inf])
start_east_m: 0.0

# heading at trajectory t=0, deg from north, clockwise
# (in [-360, 360])
initial_heading_deg: 30.0

# constant turn rate (profile), deg/s, positive clockwise
# (in [-90, 90])
turn_rate_dps: 0.1

# flow-relative horizontal speed (profile), m/s
# (in [0, 10])
speed_mps: 0.3

# dive depth (profile), m
# (in (0, 11000])
dive_depth_m: 100.0

# time at the surface between dives (profile), s
# (in [0, inf])
surface_s: 600.0

# current, north component, m/s
# (in [-10, 10])
current_north_mps: 0.05

# current, east component, m/s
# (in [-10, 10])
current_east_mps: -0.1

# publish GliderAttitude live (no real glider can under water; tests of that path)
live_attitude: false

# interval of live GliderAttitude records, s
# (in (0, inf])
attitude_interval_s: 5.0

# write each dive's .eng + .log here at its surfacing ('' = none)
# (text)
files_dir: ""

# Seaglider serial number in the files (%glider, $ID)
# (in [1, 999])
glider_id: 561

# the glider's clock ahead of UTC in its files, s
# (in [-inf, inf])
glider_clock_offset_s: 0.0

# magnetic variation written in the files, deg east (Puget Sound: about 16)
# (in (-90, 90))
magnetic_variation_deg: 16.0

# array origin latitude, WGS-84 degrees north
# (in (-89, 89))
origin_latitude_deg: 48.15

# array origin longitude, WGS-84 degrees east
# (in [-180, 180])
origin_longitude_deg: -122.42

# interval of GliderTruth on /sim/glider/truth, s
# (in (0, inf])
truth_interval_s: 1.0

# std of the compass noise, rad (√7.6e-5)
# (in [0, 3.15])
compass_noise_rad: 0.0087

# transponder turn-around time, s (report: 20 ms)
# (in [0, 10])
tat_s: 0.02

# speed of sound, m/s (report App. A)
# (in (0, 10000])
sound_speed_mps: 1480.0

# std of the RTT noise, s (√1.868e-6, App. A)
# (in [0, 1])
timing_noise_s: 0.0013668

# chance a detected reply is a reflected arrival
# (in [0, 1])
multipath_probability: 0.03

# mean extra delay of a reflected arrival, s
# (in [0, 10])
multipath_mean_delay_s: 0.1

# glider shallower than this loses replies, m
# (in [0, 11000])
surface_loss_depth_m: 20.0

# chance of losing a reply while shallower
# (in [0, 1])
surface_loss_probability: 0.9

# chance of losing a reply at any depth
# (in [0, 1])
dropout_probability: 0.0

# node ignores detections earlier than this, s
# (in [0, 60])
node_lockout_s: 0.4

# glider ignores pings within this of the last, s
# (in [0, 60])
glider_lockout_s: 3.5

# replies later than this after the ping are lost, s
# (in (0, 60])
window_s: 4.0

# seed of the channel noise and the compass noise
# (in [0, 9.22337e+18])
seed: 0

# period of /diagnostics, s (simulated time)
# (in (0, 86400])
diagnostics_period_s: 10.0

# simulated time at the start, s (UTC)
# (in [0, inf])
sim_start_time_s: 1279216800.0

# participant name
# (text)
sim_participant: glider
