# Simulation only: a participant's answer to one SimStep (lbl_nodes.sim_clock).

# Participant name (unique in the simulation, e.g. "deck_box_emulator_1").
string participant
# The (step, phase) handled.
uint64 step
uint8 phase
# Simulated time of this participant's next own event [ns since the Unix epoch];
# -1 when it has none (it only reacts to others).
int64 next_event_ns
# Total bytes this participant has written to its serial port(s) so far.
uint64 bytes_written
