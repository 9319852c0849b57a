# Simulation only: a surface node's acoustic interrogation put on the simulated channel.
# Local frame: north/east metres from the array origin.

# stamp: transmit time of the ping. frame_id: "map".
std_msgs/Header header

# Surface node that sent the ping.
uint8 node_id
# Counter of pings sent by this node.
uint32 ping_sequence
# Node transducer position at transmit, north of the array origin [m].
float64 north_m
# Node transducer position at transmit, east of the array origin [m].
float64 east_m
# Depth of the node's transducer below the sea surface [m, positive down].
float32 transponder_depth_m
# How long the node listens for a reply after transmit [s].
float32 listen_window_s
