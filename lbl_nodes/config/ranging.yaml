# Ranging node (one per surface node): `lbl node ranging --config FILE`.
# Every key with its unit and default; a file needs only the keys it changes.

# surface node identifier (1..255), written into every measurement
# (in [1, 255])
node_id: 1

# this node's window in the ranging cycle, 0-based
# (in [0, 254])
slot_index: 0

# window length, s (report Sec. 2.3: 4 s)
# (in (0, 60])
slot_length_s: 4.0

# windows per ranging cycle, one per node (report: 3)
# (in [1, 255])
slot_count: 3

# no GPS sentence for this long = GPS time lost, s
# (in (0, 3600])
gps_timeout_s: 1.5

# after GPS loss, keep the schedule on the system clock, s
# (in [0, 86400])
holdover_s: 30.0

# latest a ping may follow its window start, s (< 1)
# (in (0, 1))
ping_tolerance_s: 0.5

# deck box serial port (pyserial URL or device path)
# (text)
deck_box_url: "/dev/ttyUSB0"

# deck box baud rate, bit/s
# (in [1, 4e+06])
deck_box_baud: 9600

# deck box reply format: native | ds7000
# (text)
deck_box_dialect: native

# send the configuration commands at start
configure_deck_box: true

# global receive threshold (ats21), box units
# (in [0, 65535])
deck_box_threshold: 100

# interrogation frequency (glider XPDR_INT), kHz
# (in (0, 100])
interrogate_khz: 11.0

# reply frequency (glider XPDR_REP), kHz
# (in (0, 100])
reply_khz: 12.0

# replies earlier than this after the ping dropped, s
# (in [0, 60])
deck_box_lockout_s: 0.4

# pause between the bare CR and the ping command, s
# (in [0, 10])
pre_ping_pause_s: 0.3

# GPS serial port (pyserial URL or device path)
# (text)
gps_url: "/dev/ttyUSB1"

# GPS baud rate, bit/s (Garmin 17x default 4800)
# (in [1, 4e+06])
gps_baud: 4800

# depth of the node's transducer, m, positive down
# (in [0, 11000])
transponder_depth_m: 2.0

# array origin latitude, WGS-84 degrees north
# (in (-89, 89))
origin_latitude_deg: 48.15

# array origin longitude, WGS-84 degrees east
# (in [-180, 180])
origin_longitude_deg: -122.42

# period of /diagnostics, s (simulation: after a measurement, at most this often)
# (in (0, 86400])
diagnostics_period_s: 1.0

# start-up self-check (field): listen to the GPS at most, s
# (in [3, 3600])
selfcheck_gps_s: 5.0

# start-up self-check: largest |laptop clock - GPS time|, s
# (in (0, 86400])
clock_tolerance_s: 0.5
