"""Room: the ROS side of the project (layer 3: devices, nodes, harness, bag tools, report, command
line). ROS 2 nodes, device drivers and emulators, and the lbl command line.
"""
