# Simulation only: the glider transponder's reply to one interrogation, as heard by the node.

# stamp: time the reply arrives back at the node's transducer. frame_id: "map".
std_msgs/Header header

# Surface node the reply answers.
uint8 node_id
# ping_sequence of the interrogation this reply answers.
uint32 ping_sequence
# Acoustic round-trip time from the interrogation's transmit to this arrival [s].
float64 rtt_s
# Truth flag for tests: true when this arrival took a reflected (multipath) route.
bool is_multipath
