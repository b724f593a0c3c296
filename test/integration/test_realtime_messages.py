"""
Issue 14: fewer messages a step in realtime.

The realtime plant publishes no /clock (wall time needs none) and does not wait for /clock readers
that a params or launch file shared with lockstep still asks for; the lockstep plant publishes
/clock every step, as before.

A plant process on its own, a test node reading its joint_states and /clock.
"""
from rl_attack_control.protocol import messages
from rl_attack_control.protocol.qos import CONTROL_QOS, LATCHED_QOS
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import node_command, SCENARIOS, spin_until

TEST_NODE_NAME = 'realtime_messages_test'


def start_plant(ros, mode):
    """
    Start a plant of paper_manipulator in ``mode``.

    A plant of paper_manipulator (0.3 s at T = 0.1 s) in ``mode``, with the wait of
    config/params/plant.yaml and the launch file for /clock readers; -> (states, clocks)
    received by the test node.
    """
    node, _, procs = ros
    ns = f'/clock_{mode}'
    states, clocks = [], []
    node.create_subscription(JointState, f'{ns}/joint_states', states.append, CONTROL_QOS)
    node.create_subscription(Clock, f'{ns}/clock', clocks.append, CONTROL_QOS)
    procs.start('plant', node_command(
        'plant', '-p', f'scenario_file:={SCENARIOS / "paper_manipulator.yaml"}',
        '-p', 'overrides:=[timing.duration=0.3]', '-p', f'mode:={mode}',
        '-p', 'wait_for_subscribers:=[joint_states=1,/clock=1]', '-p', 'discovery_timeout:=30.0',
        '-p', 'wait_for_peers:=false',             # lockstep: no controller to answer here
        '-r', f'joint_states:={ns}/joint_states', '-r', f'/clock:={ns}/clock'))
    return states, clocks


def test_the_realtime_plant_publishes_no_clock(ros):
    node, executor, procs = ros
    counts = []
    node.create_subscription(Float64MultiArray, '/plant/sent_counts',
                             lambda m: counts.append(messages.parse_counters(m)[1]), LATCHED_QOS)
    states, clocks = start_plant(ros, 'realtime')
    assert spin_until(executor, lambda: not procs.alive('plant'), 60), procs.log('plant')
    assert procs.wait('plant', 1) == 0, procs.log('plant')
    assert spin_until(executor, lambda: len(states) == 4, 5), procs.log('plant')   # 3 + final
    # its final counts (it waited for them to be acknowledged) say it sent no /clock
    assert spin_until(executor, lambda: counts and counts[-1]['done'] == 1.0, 10), counts
    assert clocks == [] and not counts[-1].get('/clock_realtime/clock'), (counts[-1], clocks)


def test_the_lockstep_plant_publishes_clock_with_each_state(ros):
    """Without a controller the lockstep plant stops at step 0: its state and its /clock."""
    _, executor, procs = ros
    states, clocks = start_plant(ros, 'lockstep')
    assert spin_until(executor, lambda: states and clocks, 60), procs.log('plant')
    assert len(states) == len(clocks) == 1
