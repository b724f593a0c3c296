# Parameters of the `controller` node, for starting it by hand:
#   ros2 run rl_attack_control controller --ros-args --params-file config/params/controller.yaml
# Behind an attacker, remap its two links:
#   ... --ros-args --params-file config/params/controller.yaml \
#       -r joint_states:=/attacker/joint_states -r effort_controller/commands:=/controller/commands
controller:
  ros__parameters:
    scenario_file: config/scenarios/paper_manipulator.yaml
    overrides: ["timing.duration=20.0"]
    mode: lockstep
    # subscribe to joint_states once each topic has this many matched subscriptions: the plant
    # (or the attacker) and the recorder on the command, the recorder on the rest, so that it
    # misses no step (as `rl-attack-control run` does; a worst_case attacker also reads
    # ~/diagnostics: 2). Without a recorder: ["effort_controller/commands=1"]
    wait_for_subscribers: ["effort_controller/commands=2", "~/diagnostics=1", "~/weights=1",
                           "~/reference=1", "/diagnostics=1"]
    discovery_timeout: 0.0
    status_period: 1.0
    # safety (see `ros2 param describe /controller <name>`):
    # effort_limit: 0.0                       # clip the command to +-limit; 0 = none
                                              # (default: the scenario's controller.effort_limit)
    stale_timeout: 0.5                        # realtime: state older than this is stale (default
                                              # 5 periods); 0 = never
    on_stale: zero                            # zero: publish zero effort while stale; hold: publish
                                              # nothing (the plant holds, then its timeout zeroes)
    # realtime mode: SCHED_FIFO priority of every thread (0 = normal scheduling); needs
    # CAP_SYS_NICE or an rtprio limit (ros2_control's controller_manager uses 50)
    realtime_priority: 0
