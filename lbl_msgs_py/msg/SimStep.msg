# Simulation only: the step master's command to every simulation participant (lbl_nodes.sim_clock).
# Participants handle (step, phase) at simulated time time_ns, then answer with a SimAck.
# Not recorded, so not listed by message_definitions().

# Simulated time of this step [ns since the Unix epoch, UTC].
int64 time_ns
# Step counter, increasing by one per simulated instant; 0 is the hello round.
uint64 step
# Phase within the step (1 devices write, 2 ranging nodes act, 3 deck boxes read; 0 hello).
uint8 phase
# Serial traffic so far: participant names and the total bytes each has written to its ports,
# from their latest acks; a reader waits until it has read everything its peer wrote.
string[] writers
uint64[] bytes_written
# Participants whose acks the master waits for in this phase. One not listed (declared gone,
# or started mid-run) handles nothing and says hello; it is listed from the next phase 1 on.
string[] expected
# True on the last message: participants stop.
bool finished
