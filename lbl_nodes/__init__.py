"""ROS 2 nodes, device drivers and emulators, and the lbl command line."""
