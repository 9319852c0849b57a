"""Room: the ROS 2 nodes, thin adapters between messages and the code below them.

Field nodes (what runs on a surface-node laptop): :mod:`.ranging`, :mod:`.estimator`,
:mod:`.recorder`; they import nothing of the simulation. Simulated devices and the simulated
glider, which take part in the step protocol of :mod:`lbl_nodes.harness`: :mod:`.simulated`.
"""
