# GPS emulator node (simulation): a Garmin 17x on a pty, one burst per simulated second.
# Every key with its unit and default; a file needs only the keys it changes.

# surface node identifier
# (in [1, 255])
node_id: 1

# array origin latitude, WGS-84 degrees north
# (in (-89, 89))
origin_latitude_deg: 48.15

# array origin longitude, WGS-84 degrees east
# (in [-180, 180])
origin_longitude_deg: -122.42

# anchor position north of the array origin, m
# (in [-inf, inf])
anchor_north_m: 1000.0

# anchor position east of the array origin, m
# (in [-inf, inf])
anchor_east_m: 0.0

# watch circle radius of the buoy on its anchor line, m
# (in [0, 10000])
anchor_radius_m: 10.0

# period of the buoy's swing about the anchor, s
# (in (0, inf])
swing_period_s: 600.0

# seed of the swing's bearing, amplitude and phases
# (in [0, 9.22337e+18])
buoy_seed: 1

# participant name ('' = <node kind>_<node_id>)
# (text)
sim_participant: ""

# injected faults 'KIND START END JUMP', s (lbl_nodes.nodes.simulated.faults)
# (a list of values)
faults: []

# period of /diagnostics, s (simulated time)
# (in (0, 86400])
diagnostics_period_s: 10.0
