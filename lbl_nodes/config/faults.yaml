# Fault-injection schedule for `lbl launch sim --faults FAULTS.yaml` (lbl_nodes.harness.faults).
# One entry per fault, on the simulated clock:
#   at_min      simulated minutes after the start
#   fault       unplug_deck_box | gps_fix_lost | gps_silent | gps_time_jump |
#               kill_ranging_node | kill_recorder | restart_estimator
#   node        surface node 1..3 (node faults only)
#   duration_s  how long it lasts, simulated s (the outage, or the time until the restart)
#   jump_s      gps_time_jump only: offset of the GPS time, whole s (+ or -)
- {at_min: 1.0, fault: gps_silent, node: 3, duration_s: 20}
- {at_min: 1.5, fault: unplug_deck_box, node: 2, duration_s: 30}
- {at_min: 2.5, fault: kill_ranging_node, node: 1, duration_s: 15}
- {at_min: 3.0, fault: gps_time_jump, node: 3, duration_s: 20, jump_s: -3600}
- {at_min: 3.5, fault: kill_recorder, duration_s: 0}
- {at_min: 4.0, fault: restart_estimator, duration_s: 0}
- {at_min: 4.5, fault: gps_fix_lost, node: 2, duration_s: 30}
