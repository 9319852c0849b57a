"""Room: simulated nodes (ROS 2) that stand in for devices and the glider in simulation.

:mod:`.gps_emulator` and :mod:`.deck_box_emulator` speak the devices' bytes on ptys,
:mod:`.glider` flies the glider and answers through the acoustic channel; each takes part in
the step protocol (:mod:`lbl_nodes.harness.protocol`). :mod:`.buoy` is the drifting buoy both
emulators of one surface node describe.
"""
