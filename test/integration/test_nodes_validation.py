"""
Issue 5: the nodes validate every message they receive and never crash on a bad one.

A separate publisher (this test process) sends the controller and the plant a NaN, a wrong
length, a wrong joint name, an empty message and old / duplicate / future steps; the nodes count
each rejection by reason on ``~/rejected``, keep running, and still compute exactly what the
core computes from the good messages.
"""
import math

import numpy as np
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import PlantSimulator
from rl_attack_control.protocol import messages
from rl_attack_control.protocol.qos import CONTROL_QOS, LATCHED_QOS
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import node_command, SCENARIOS, spin_until

SCENARIO = SCENARIOS / 'paper_manipulator.yaml'
OVERRIDES = ['timing.duration=1.0']


TEST_NODE_NAME = 'validation_test'


def scenario_args(*extra):
    return ['-p', f'scenario_file:={SCENARIO}',
            '-p', f'overrides:=[{", ".join(OVERRIDES)}]',
            '-p', 'status_period:=0.1', *extra]


class Latest:
    def __init__(self):
        self.value = None

    def __call__(self, msg):
        self.value = messages.parse_counters(msg)[1]


def counts_reach(latest, want):
    return latest.value is not None and all(latest.value.get(k, 0) >= v for k, v in want.items())


def js(names, position, velocity, step, period=0.1):
    msg = JointState()
    msg.header.stamp = messages.step_stamp(step, period)
    msg.name, msg.position, msg.velocity = names, position, velocity
    return msg


def test_controller_rejects_bad_states_and_keeps_running(ros):
    node, executor, procs = ros
    commands = []
    rejected = Latest()
    node.create_subscription(Float64MultiArray, '/effort_controller/commands',
                             lambda m: commands.append(messages.parse_effort(m, 1)), CONTROL_QOS)
    node.create_subscription(Float64MultiArray, '/controller/rejected', rejected, LATCHED_QOS)
    pub = node.create_publisher(JointState, '/joint_states', CONTROL_QOS)
    procs.start('controller', node_command('controller', *scenario_args()))
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, 30), \
        procs.log('controller')

    x0, x1 = [4.0, 2.0], [3.9, 1.5]
    pub.publish(js(['joint1'], [math.nan], [2.0], 0))                  # non_finite
    pub.publish(js(['joint1'], [4.0, 1.0], [2.0], 0))                  # wrong_size (position)
    pub.publish(js(['joint1'], [4.0], [], 0))                          # wrong_size (velocity)
    pub.publish(js(['bogus'], [4.0], [2.0], 0))                        # joint_names
    pub.publish(JointState())                                          # empty
    pub.publish(js(['joint1'], x0[:1], x0[1:], 0))                     # good: step 0
    pub.publish(js(['joint1'], x0[:1], x0[1:], 0))                     # duplicate
    pub.publish(js(['joint1'], x1[:1], x1[1:], 5))                     # future
    pub.publish(js(['joint1'], [math.inf], [1.5], 1))                  # non_finite
    pub.publish(js(['joint1'], x1[:1], x1[1:], 1))                     # good: step 1
    want = {'non_finite': 2, 'wrong_size': 2, 'joint_names': 1, 'empty': 1, 'duplicate': 1,
            'future': 1}
    assert spin_until(executor, lambda: len(commands) >= 2 and counts_reach(rejected, want), 20), \
        (commands, rejected.value, procs.log('controller'))
    assert procs.alive('controller'), procs.log('controller')
    assert [step for step, _ in commands] == [0, 1]
    assert rejected.value['stale'] == 0
    # the good messages gave exactly what the core computes from them
    controller = build(load_scenario(SCENARIO, OVERRIDES)).controller
    for (step, effort), x in zip(commands, (x0, x1)):
        assert effort.tolist() == controller.step(step, np.array(x)).effort.tolist()
    log = procs.log('controller')
    assert 'field position' in log and 'field name' in log      # warnings name the field


def test_plant_rejects_bad_inputs_and_keeps_stepping(ros):
    node, executor, procs = ros
    states = {}
    rejected = Latest()

    def on_state(msg):
        step, x, _ = messages.parse_joint_state(msg, ['joint1'], 2, 0.1)
        states[step] = x

    node.create_subscription(JointState, '/joint_states', on_state, CONTROL_QOS)
    node.create_subscription(Float64MultiArray, '/plant/rejected', rejected, LATCHED_QOS)
    cmd = node.create_publisher(Float64MultiArray, '/effort_controller/commands', CONTROL_QOS)
    adv = node.create_publisher(Float64MultiArray, '/plant/adversarial_input', CONTROL_QOS)
    procs.start('plant', node_command('plant',
                                      *scenario_args('-p', 'expect_adversarial_input:=true')))
    assert spin_until(executor, lambda: 0 in states and cmd.get_subscription_count() >= 1
                      and adv.get_subscription_count() >= 1, 30), procs.log('plant')

    def f64(values, step=None, dims=None):
        msg = messages.effort_array(values, step)
        if dims is not None:
            msg.layout.dim = dims
        return msg

    cmd.publish(f64([math.nan], 0))            # non_finite
    cmd.publish(f64([1.0, 2.0], 0))            # wrong_size
    cmd.publish(Float64MultiArray())           # empty
    cmd.publish(f64([1.0], 3))                 # future
    adv.publish(f64([0.0, 0.0], 0))            # wrong_size
    adv.publish(f64([math.inf], 0))            # non_finite
    cmd.publish(f64([0.5], 0))                 # good
    cmd.publish(f64([0.7], 0))                 # duplicate
    assert spin_until(executor, lambda: counts_reach(rejected, {'duplicate': 1}), 10), \
        rejected.value
    assert 1 not in states                     # still waiting for the adversarial input
    adv.publish(f64([0.0], 0))                 # good: the plant advances to step 1
    assert spin_until(executor, lambda: 1 in states, 10), procs.log('plant')
    cmd.publish(f64([0.1]))                    # untagged: the command of the waiting step (1)
    adv.publish(f64([0.2], 1))
    assert spin_until(executor, lambda: 2 in states, 10), procs.log('plant')
    cmd.publish(f64([0.3], 0))                 # stale
    want = {'non_finite': 2, 'wrong_size': 2, 'empty': 1, 'future': 1, 'duplicate': 1, 'stale': 1}
    assert spin_until(executor, lambda: counts_reach(rejected, want), 10), rejected.value
    assert procs.alive('plant'), procs.log('plant')
    assert 3 not in states

    comp = build(load_scenario(SCENARIO, OVERRIDES))
    sim = PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps)
    assert states[0].tolist() == sim.state.tolist()
    assert states[1].tolist() == sim.advance(np.array([0.5]), np.array([0.0])).tolist()
    assert states[2].tolist() == sim.advance(np.array([0.1]), np.array([0.2])).tolist()
