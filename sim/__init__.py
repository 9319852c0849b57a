"""Room: simulation (layer 2, ROS-free; imports lbl_estimator). Simulation: glider kinematics,
acoustic channel and scenarios.
"""
