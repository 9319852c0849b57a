# Recorder node: rosbag2 MCAP folders, one per split.
# Every key with its unit and default; a file needs only the keys it changes.

# output directory; splits go to OUT/split_NNNN/
out_dir: bags/record
# start a new split every this many minutes of record time
split_minutes: 5.0
# 'TOPIC TYPE' entries to record
topics:
- /lbl/ranges lbl_msgs/msg/RangeMeasurement
- /lbl/glider/attitude lbl_msgs/msg/GliderAttitude
- /lbl/pose geometry_msgs/msg/PoseWithCovarianceStamped
- /lbl/odometry nav_msgs/msg/Odometry
- /lbl/current geometry_msgs/msg/TwistWithCovarianceStamped
- /diagnostics diagnostic_msgs/msg/DiagnosticArray
- /lbl/track nav_msgs/msg/Path
- /lbl/nodes geometry_msgs/msg/PoseArray
- /sim/glider/truth lbl_msgs/msg/GliderTruth
- /sim/interrogations lbl_msgs/msg/Interrogation
- /sim/glider/replies lbl_msgs/msg/TransponderReply
# 'NAME PATH' entries: files stored on /lbl/config in every split ('estimator': the lbl estimate YAML)
configs: []
# subscription queue depth (reliable), messages
queue_depth: 1000
# at shutdown, close once nothing arrived for this long, s
drain_quiet_s: 0.5
# at shutdown, close after this long at most, s
drain_max_s: 5.0
# restart after a crash: number on from out_dir's splits
continue_splits: false
# write the open split's data to disk every this many seconds of record time, s
flush_seconds: 10.0
# period of /diagnostics, s (node clock)
diagnostics_period_s: 1.0
# /diagnostics WARN below this much free disk at out_dir, MB (field only)
min_free_disk_mb: 1000.0
