"""Simulation: glider kinematics, acoustic channel and scenarios."""
