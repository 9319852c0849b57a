# Simulation only: the simulated glider's true state, for scoring the estimator.
# Local frame: north/east metres from the array origin; angles per REP 103.

# stamp: simulation time of the state. frame_id: "map".
std_msgs/Header header

# True position north of the array origin [m].
float64 north_m
# True position east of the array origin [m].
float64 east_m
# True depth below the sea surface [m, positive down].
float64 depth_m
# True heading, from north, clockwise [rad].
float64 heading_rad
# Horizontal speed through the water, relative to the flow [m/s].
float64 speed_mps
# Current (water velocity over ground), north component [m/s].
float64 current_north_mps
# Current (water velocity over ground), east component [m/s].
float64 current_east_mps
