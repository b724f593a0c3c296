"""
Launch the controller against a running ros2_control robot.

The controller (and optionally the attacker and the recorder) against a running ros2_control
robot (SPEC §6, docs/robot.md): no plant node; the robot's joint_state_broadcaster and its
JointGroupEffortController are the two ends of the loop.

    ros2 launch rl_attack_control robot.launch.py joints:=joint1
    ros2 launch rl_attack_control robot.launch.py joints:=joint1 attacker:=true \
        scenario_file:=config/scenarios/actuator_bias.yaml recorder:=true output:=runs/arm.mcap
    ros2 launch rl_attack_control robot.launch.py use_sim_time:=true      # beside Gazebo

Arguments: ``joints`` (comma-separated names the suite drives, in the effort controller's
order; empty: the scenario's ``plant.joints``), ``state_topic`` and ``command_topic`` (the
robot's, default ``/joint_states`` and ``/effort_controller/commands``), ``mode`` (default
``realtime``: the robot keeps time), ``scenario_file``, ``attacker``, ``recorder``, ``output``,
``use_sim_time``.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'rl_attack_control'
TRUE = ('1', 'true', 'yes')


def nodes(context):
    def arg(name):
        return LaunchConfiguration(name).perform(context)

    attacker = arg('attacker').lower() in TRUE
    recorder = arg('recorder').lower() in TRUE
    joints = [j.strip() for j in arg('joints').split(',') if j.strip()]
    common = {'scenario_file': arg('scenario_file'), 'mode': arg('mode'),
              'use_sim_time': arg('use_sim_time').lower() in TRUE}
    if joints:
        common['joints'] = joints
    robot = [('joint_states', arg('state_topic')),
             ('effort_controller/commands', arg('command_topic'))]
    extra = 1 if recorder else 0          # the recorder reads every topic too
    observers = ['~/diagnostics=1', '~/weights=1', '~/reference=1'] if recorder else []
    controller_wait = {'wait_for_subscribers': [f'effort_controller/commands={1 + extra}',
                                                *observers]}
    started = []
    if attacker:
        # the man in the middle: the robot's links on its outer side, the controller's inner
        started.append(Node(
            package=PACKAGE, executable='attacker', name='attacker', output='screen',
            parameters=[common, {'wait_for_subscribers': [
                f'~/joint_states={1 + extra}', f'effort_controller/commands={1 + extra}']}],
            remappings=robot))
        started.append(Node(
            package=PACKAGE, executable='controller', name='controller', output='screen',
            parameters=[common, controller_wait],
            remappings=[('joint_states', '/attacker/joint_states'),
                        ('effort_controller/commands', '/controller/commands')]))
    else:
        started.append(Node(
            package=PACKAGE, executable='controller', name='controller', output='screen',
            parameters=[common, controller_wait], remappings=robot))
    if recorder:
        expect = ['/controller'] + (['/attacker'] if attacker else [])
        started.append(Node(
            package=PACKAGE, executable='recorder', name='recorder', output='screen',
            parameters=[common, {'output': arg('output'), 'expect_nodes': expect}]))
    return started


ARGUMENTS = [
    DeclareLaunchArgument('scenario_file', default_value='config/scenarios/paper_manipulator.yaml',
                          description='scenario YAML (relative: CWD, then the share dir)'),
    DeclareLaunchArgument('joints', default_value='',
                          description='joints the suite drives, comma-separated, in the effort '
                                      "controller's order ('': the scenario's plant.joints)"),
    DeclareLaunchArgument('state_topic', default_value='/joint_states',
                          description="the robot's joint_state_broadcaster topic"),
    DeclareLaunchArgument('command_topic', default_value='/effort_controller/commands',
                          description="the robot's JointGroupEffortController command topic"),
    DeclareLaunchArgument('mode', default_value='realtime',
                          description='realtime (the robot keeps time) | lockstep'),
    DeclareLaunchArgument('attacker', default_value='false',
                          description='the attacker between the controller and the robot'),
    DeclareLaunchArgument('recorder', default_value='false',
                          description='record the run (MCAP) for `rl-attack-control report`'),
    DeclareLaunchArgument('output', default_value='runs/robot.mcap',
                          description='MCAP file the recorder writes'),
    DeclareLaunchArgument('use_sim_time', default_value='false',
                          description='every node on /clock (beside Gazebo)'),
]


def generate_launch_description():
    return LaunchDescription([*ARGUMENTS, OpaqueFunction(function=nodes)])
