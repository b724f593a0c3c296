# Parameters of the `plant` node, for starting it by hand:
#   ros2 run rl_attack_control plant --ros-args --params-file config/params/plant.yaml
# A relative scenario_file is looked up in the current directory, then in the package's share
# directory (share/rl_attack_control), then in the source tree, so this works from the
# repository root and from anywhere once the package is installed.
plant:
  ros__parameters:
    scenario_file: config/scenarios/paper_manipulator.yaml
    overrides: ["timing.duration=20.0"]       # --set style key=value strings
    mode: lockstep                            # lockstep | realtime
    # joints: [joint1]                        # default: the scenario's plant.joints
    # lockstep: wait for each step's plant/adversarial_input too (true when an attacker runs)
    expect_adversarial_input: false
    # start stepping once each topic has this many matched subscriptions: the controller (or the
    # attacker) and the recorder, which must not miss step 0 (as `rl-attack-control run` does).
    # Without a recorder: ["joint_states=1"]
    wait_for_subscribers: ["joint_states=2", "/clock=1", "/diagnostics=1"]
    discovery_timeout: 0.0                    # s, 0 = wait forever
    step_timeout: 0.0                         # s, lockstep stall detection, 0 = wait forever
    status_period: 1.0                        # s between ~/sent_counts and ~/rejected
    # lockstep: hold a step while the recorder (its latched progress topic) is more than this many
    # steps behind, so that a starved recorder slows the loop instead of losing messages;
    # 0 = never wait. Nothing waits without a recorder, or once it has left.
    recorder_window: 500
    recorder_progress_topic: /recorder/progress
    # safety (see `ros2 param describe /plant <name>`):
    # effort_limit: 0.0                       # clip applied efforts to +-limit; 0 = none
                                              # (default: the scenario's controller.effort_limit)
    command_timeout: 1.0                      # realtime: zero effort after this many s without a
                                              # valid command (default 10 periods); 0 = never
    state_bound: 0.0                          # stop (exit 5) when |x_i| > bound or non-finite;
                                              # 0 = only non-finite
    # realtime mode: SCHED_FIFO priority of every thread (0 = normal scheduling); needs
    # CAP_SYS_NICE or an rtprio limit (ros2_control's controller_manager uses 50)
    realtime_priority: 0
