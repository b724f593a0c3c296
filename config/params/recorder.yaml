# Parameters of the `recorder` node, for starting it by hand:
#   ros2 run rl_attack_control recorder --ros-args --params-file config/params/recorder.yaml
# Start it before the plant. With expect_nodes it stops by itself once those nodes are done and
# every message they sent has arrived; with an empty list it records until Ctrl-C.
recorder:
  ros__parameters:
    scenario_file: config/scenarios/paper_manipulator.yaml   # optional: metadata and time base
    overrides: ["timing.duration=20.0"]
    output: runs/recording.mcap
    topics: []                                # empty: every topic discovered
    exclude: ["/rosout", "/parameter_events"]
    expect_nodes: ["/plant", "/controller"]
    finish_timeout: 10.0
    time_source: auto                         # sim | wall | auto (sim in lockstep)
    # the SingleThreadedExecutor hands each message its DDS source timestamp (the log's
    # publish time); events is cheaper but logs the receive time
    executor: single_threaded
    # niceness: 10                            # default 10 in realtime, 0 in lockstep
