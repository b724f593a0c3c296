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
    expect_nodes: ["/plant", "/controller"]        # with an attacker: add "/attacker"
    finish_timeout: 10.0
    time_source: auto                         # sim | wall | auto (sim in lockstep)
    # single_threaded: the recorder waits on its own wait set of its subscriptions and takes
    # each message with its DDS source timestamp (the log's publish time); the executor
    # (SingleThreadedExecutor) serves timers and parameter services. events: the EventsExecutor,
    # which logs the receive time
    executor: single_threaded
    # added to the nice value, so the control loop gets the CPU first; default 10 in realtime,
    # 0 in lockstep (a recorder behind when the nodes exit loses what it had not taken)
    # niceness: 10
