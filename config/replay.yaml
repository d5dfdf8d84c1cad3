# Parameters of the replay node (fdi replay / ros2 run fdi_ros replay --ros-args --params-file config/replay.yaml).
# '/**/replay' applies in every namespace (rcl applies a plain 'replay:' section only in the root namespace).
/**/replay:
  ros__parameters:
    bag: set4              # a bag directory/file, or the name of a shipped set (set1..set4, set4_nofault, ...)
    rate: 1.0              # 1.0 = real time; 10.0 = ten times faster; 0.5 = half speed
    start_offset: 0.0      # seconds of bag time to skip
    loop: false            # replay forever (the estimator resets on the backwards time jump)
    publish_clock: false   # publish /clock from bag time (for nodes with use_sim_time: true)
    qos_depth: 1000        # reliable, keep-last depth of every publisher
    wait_for_subscribers: 0          # hold the first message until this many subscribers ...
    wait_topics: [actuator/joint_states, actuator/speed_command]   # ... are matched on each of these
    wait_timeout: 30.0     # seconds; then exit with code 3
    progress_period: 1.0   # seconds between progress lines (0 = off)
    # topics: [actuator/joint_states, actuator/speed_command]   # filter (default: all topics)
