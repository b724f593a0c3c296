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
    # subscribe to joint_states once the command link has a matched subscriber (the plant)
    wait_for_subscribers: ["effort_controller/commands=1"]
    discovery_timeout: 0.0
    status_period: 1.0
