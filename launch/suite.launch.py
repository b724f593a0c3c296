"""
Launch the node suite (SPEC §2) with launch_ros.

The node suite (SPEC §2) with launch_ros: plant, controller, recorder and, optionally, the
attacker as a man in the middle (the controller's two links remapped onto it).

    ros2 launch rl_attack_control suite.launch.py
    ros2 launch rl_attack_control suite.launch.py \
        scenario_file:=config/scenarios/actuator_bias.yaml attacker:=true output:=runs/bias.mcap

``rl-attack-control run`` does the same without launch (and computes the metrics); this file
is for integrating the suite into a larger launch description.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = 'rl_attack_control'


def generate_launch_description():
    scenario_file = LaunchConfiguration('scenario_file')
    attacker = LaunchConfiguration('attacker')
    mode = LaunchConfiguration('mode')
    output = LaunchConfiguration('output')
    with_attacker = PythonExpression(["'", attacker, "'.lower() in ('1', 'true', 'yes')"])
    common = {'scenario_file': scenario_file, 'mode': mode}
    # each writer waits for its consumer and the recorder before the first message, as
    # `rl-attack-control run` does (config/params/*.yaml explain each count); a worst_case
    # attack also needs the attacker on ~/diagnostics: give the controller its params file
    plant_wait = {'wait_for_subscribers': ['joint_states=2', '/clock=1', '/diagnostics=1']}
    controller_wait = {'wait_for_subscribers': ['effort_controller/commands=2', '~/diagnostics=1',
                                                '~/weights=1', '~/reference=1', '/diagnostics=1']}
    attacker_wait = {'wait_for_subscribers': ['~/joint_states=2', 'effort_controller/commands=2',
                                              'plant/adversarial_input=2', '~/injected=1']}
    controller_remaps_attacked = [('joint_states', '/attacker/joint_states'),
                                  ('effort_controller/commands', '/controller/commands')]
    return LaunchDescription([
        DeclareLaunchArgument('scenario_file',
                              default_value='config/scenarios/paper_manipulator.yaml',
                              description='scenario YAML (relative: CWD, then the share dir)'),
        DeclareLaunchArgument('attacker', default_value='false',
                              description='start the attacker between controller and plant '
                                          '(needed for a scenario with attacks: the plant warns '
                                          'when it runs one without)'),
        DeclareLaunchArgument('mode', default_value='',
                              description="lockstep | realtime ('': the scenario's timing.mode)"),
        DeclareLaunchArgument('output', default_value='runs/launch.mcap',
                              description='MCAP file the recorder writes'),
        Node(package=PACKAGE, executable='recorder', name='recorder', output='screen',
             parameters=[common, {'output': output, 'expect_nodes': ['/plant', '/controller']}],
             condition=IfCondition(PythonExpression(['not ', with_attacker]))),
        Node(package=PACKAGE, executable='recorder', name='recorder', output='screen',
             parameters=[common, {'output': output,
                                  'expect_nodes': ['/plant', '/controller', '/attacker']}],
             condition=IfCondition(with_attacker)),
        Node(package=PACKAGE, executable='controller', name='controller', output='screen',
             parameters=[common, controller_wait],
             condition=IfCondition(PythonExpression(['not ', with_attacker]))),
        Node(package=PACKAGE, executable='controller', name='controller', output='screen',
             parameters=[common, controller_wait], remappings=controller_remaps_attacked,
             condition=IfCondition(with_attacker)),
        Node(package=PACKAGE, executable='attacker', name='attacker', output='screen',
             parameters=[common, attacker_wait], condition=IfCondition(with_attacker)),
        Node(package=PACKAGE, executable='plant', name='plant', output='screen',
             parameters=[common, plant_wait, {'expect_adversarial_input': with_attacker}]),
    ])
