# Attitude and depth of the glider from its own sensors (e.g. a Seaglider log record).
# Angles in radians (REP 103 units). Signs follow the marine convention of heading_rad:
# body axes forward-right-down, so heading is clockwise from north, pitch positive nose up
# and roll positive starboard side down (the Seaglider's own signs).

# stamp: time of the record. frame_id: "base_link".
std_msgs/Header header

# Depth of the glider below the sea surface [m, positive down].
float32 depth_m
# True heading (not magnetic), from north, clockwise [rad].
float32 heading_rad
# Pitch, positive nose up [rad]; NaN when not logged.
float32 pitch_rad
# Roll, positive starboard side down [rad]; NaN when not logged.
float32 roll_rad
# Rate of change of heading, positive clockwise seen from above [rad/s]; NaN when not known.
float32 turn_rate_rps
