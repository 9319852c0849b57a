# The harness's part of a ranging node in step with the simulation (the launcher fills it;
# lbl_nodes.harness.stepped_ranging). Every key with its unit and default.

# participant name in the step protocol ('' = ranging_<node_id>)
# (text)
participant: ""

# participant writing its GPS port ('' = gps_emulator_<node_id>)
# (text)
gps_peer: ""

# participant writing its deck box port ('' = deck_box_emulator_<node_id>)
# (text)
deck_box_peer: ""

# join once this many subscribers of /lbl/ranges are matched
# (in [1, 1000])
ready_subscribers: 1
