"""Estimation core: sound speed, ranging, static fixes, hybrid EKF, RTS smoother. No ROS."""
