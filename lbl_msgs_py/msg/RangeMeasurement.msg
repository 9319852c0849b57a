# One interrogation of one surface node's transponder: the node's GPS fix at the ping and
# the acoustic round-trip time, accepted or rejected by the node.
# Angles follow REP 103; the local frame is north/east metres from the array origin.

# stamp: GPS time of the ping (transmit time). frame_id: "map".
std_msgs/Header header

# Surface node that sent the ping (1, 2, 3, ...).
uint8 node_id
# Counter of pings sent by this node, increasing by one per interrogation.
uint32 ping_sequence

# Node position at the ping, WGS84 latitude [degrees, north positive].
float64 latitude_deg
# Node position at the ping, WGS84 longitude [degrees, east positive].
float64 longitude_deg
# Node position at the ping, local frame north of the array origin [m].
float64 north_m
# Node position at the ping, local frame east of the array origin [m].
float64 east_m
# Depth of the node's transducer below the sea surface [m, positive down].
float32 transponder_depth_m

# Acoustic round-trip time from transmit to reply detection [s]; NaN when no response.
float64 rtt_s
# True when the measurement passed the node's checks and may be used by the estimator.
bool valid
# Empty when valid; otherwise a stable, machine-readable reason string.
string rejection_reason
# The deck box's reply line exactly as received (no line terminator); empty when none.
string raw_line
# True when GPS time was lost and the ping schedule was held on the system clock.
bool gps_time_degraded
