# Step master of the simulated graph (the launcher fills participants).
# Every key with its unit and default; a file needs only the keys it changes.

# names of every participant to wait for
# (a list of values)
participants: []

# simulated time of the first step, s (UTC)
# (in [0, inf])
start_time_s: 1279216800.0

# simulated duration, s
# (in (0, inf])
duration_s: 600.0

# wall time to wait for all acks of one phase, s
# (in (0, inf])
ack_timeout_s: 10.0

# wall time to wait for every participant to join, s
# (in (0, inf])
hello_timeout_s: 30.0
