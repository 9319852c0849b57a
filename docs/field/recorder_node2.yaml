# Recorder on the laptop of surface node 2: `lbl node recorder --config recorder_node2.yaml`.
# Each laptop records its own bag; `lbl merge` joins them after the day (docs/field.md).
# Keys not given keep the defaults of lbl_nodes/config/recorder.yaml.

# output directory, one per laptop and run (the recorder refuses a folder that already holds
# a recording); splits go to OUT/split_NNNN/
out_dir: bags/field/node2
# start a new split every this many minutes; within a split the data reaches the disk every
# flush_seconds (default 10 s), so a crash loses at most that much
split_minutes: 5.0
# what a field laptop without radio links publishes: its ranges and the diagnostics
topics:
- /lbl/ranges lbl_msgs/msg/RangeMeasurement
- /diagnostics diagnostic_msgs/msg/DiagnosticArray
# the day's configuration files, stored on /lbl/config in every split ('NAME PATH'); the
# laptop that runs the estimator adds 'estimator <its lbl estimate YAML>'
configs:
- ranging_2 ranging_node2.yaml
