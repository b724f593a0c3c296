# Parameters of the `attacker` node, for starting it by hand with an attack scenario:
#   ros2 run rl_attack_control attacker --ros-args --params-file config/params/attacker.yaml
# (then start the controller remapped as in controller.yaml, and the plant with
#  -p expect_adversarial_input:=true). The attack list comes from the scenario; with no
# attack the attacker forwards every link unchanged.
attacker:
  ros__parameters:
    scenario_file: config/scenarios/paper_manipulator.yaml
    overrides: ["timing.duration=20.0",
                "attack.0={type: bias, link: actuator, start: 5.0, amplitude: 2.0}"]
    mode: lockstep
    # use_diagnostics: false                  # default: true iff the scenario has worst_case
    # each tampered link: its consumer and the recorder (add /attacker to the recorder's
    # expect_nodes). Without a recorder: ["~/joint_states=1", "effort_controller/commands=1"]
    wait_for_subscribers: ["~/joint_states=2", "effort_controller/commands=2",
                           "plant/adversarial_input=2", "~/injected=1"]
    discovery_timeout: 0.0
    status_period: 1.0
    # realtime mode: SCHED_FIFO priority of every thread (0 = normal scheduling); needs
    # CAP_SYS_NICE or an rtprio limit (ros2_control's controller_manager uses 50)
    realtime_priority: 0
