"""
SPEC §6 on the wire: a robot's JointState and what the attacker forwards of it.

SPEC §6 on the wire: a robot's JointState (every joint, its own order, ROS-time stamps) and
what the attacker forwards of it.
"""
import numpy as np
import pytest
from rl_attack_control.analysis.robot_log import hold_state_gaps
from rl_attack_control.protocol import cdr, messages
from rl_attack_control.protocol.robot_wire import (forward_joint_state_cdr, origin_of_sections,
                                                   time_origin_section)
from sensor_msgs.msg import JointState

JOINTS = ['joint_a', 'joint_b']
EPOCH_NS = 1_766_000_000_123_456_789        # a ROS-time stamp: wall clock since the epoch


def robot_state(stamp_ns=EPOCH_NS, names=('wrist', 'joint_b', 'elbow', 'joint_a')):
    msg = JointState()
    msg.header.stamp = messages.time_msg(stamp_ns)
    msg.header.frame_id = 'base_link'
    msg.name = list(names)
    msg.position = [10.0 + i for i in range(len(names))]
    msg.velocity = [20.0 + i for i in range(len(names))]
    msg.effort = [float('nan')] * len(names)
    return msg


def test_a_robot_state_selects_the_joints_by_name_and_ignores_the_others():
    step, x, effort = messages.parse_joint_state(robot_state(), JOINTS, 4, 0.01, EPOCH_NS)
    assert step == 0
    assert x.tolist() == [13.0, 11.0, 23.0, 21.0]        # [q_a, q_b, qd_a, qd_b]
    assert effort.size == 2


def test_steps_count_from_the_origin_stamp():
    later = EPOCH_NS + 37 * 10_000_000 + 2_000_000       # 37 periods and 2 ms of jitter
    step, _, _ = messages.parse_joint_state(robot_state(later), JOINTS, 4, 0.01, EPOCH_NS)
    assert step == 37
    # without an origin, the epoch stamp is 1.7e11 steps: what realtime refused before
    assert messages.parse_joint_state(robot_state(later), JOINTS, 4, 0.01)[0] > 10 ** 11


@pytest.mark.parametrize('names', [('wrist', 'joint_b'), ('joint_a', 'joint_b', 'joint_a')])
def test_a_missing_or_repeated_joint_is_refused(names):
    with pytest.raises(messages.Rejected) as info:
        messages.parse_joint_state(robot_state(names=names), JOINTS, 4, 0.01, EPOCH_NS)
    assert info.value.reason == 'joint_names'


def test_forwarding_changes_only_the_driven_joints():
    msg = robot_state()
    out = cdr.decode_joint_state(forward_joint_state_cdr(msg, JOINTS, np.array([1., 2., 3., 4.])))
    assert out.name == list(msg.name)
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == \
        (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert out.header.frame_id == 'base_link'
    assert list(out.position) == [10.0, 2.0, 12.0, 1.0]
    assert list(out.velocity) == [20.0, 4.0, 22.0, 3.0]
    assert np.isnan(out.effort).all() and len(out.effort) == 4


def test_forwarding_the_plants_own_state_is_the_bytes_the_plant_sends():
    """Lockstep equality (SPEC §2): forwarding a plant-node state gives joint_state_cdr's bytes."""
    x = np.array([0.5, -0.25, 1e-17, 3.0])
    for step in (0, 7, 123456):
        sent = messages.joint_state_cdr(JOINTS, x, step, 0.001, [0.1, 0.2])
        view = cdr.decode_joint_state(sent)
        out = np.array([1.5, 2.5, -3.5, 4.5])
        assert forward_joint_state_cdr(view, JOINTS, out) == \
            messages.joint_state_cdr(JOINTS, out, step, 0.001, [0.1, 0.2])


def test_the_time_origin_section_carries_a_ros_time_stamp_exactly():
    label, values = time_origin_section(EPOCH_NS)
    sections = messages.parse_sectioned(messages.sectioned_array([('step', 3), (label, values)]))
    assert origin_of_sections(sections) == EPOCH_NS
    assert origin_of_sections({'step': np.array([3.0])}) is None


def test_a_step_the_robots_clock_jumped_holds_the_state_before_it():
    states = {0: (np.array([0.0]), np.array([1.0])), 1: (np.array([1.0]), None),
              3: (np.array([3.0]), np.array([2.0])), 9: (np.array([9.0]), None)}
    filled, held = hold_state_gaps(states, 5)
    assert held == 3 and sorted(filled) == [0, 1, 2, 3, 4, 5, 9]
    assert filled[2][0].tolist() == [1.0] and filled[2][1] is None     # nothing measured then
    assert filled[5][0].tolist() == [3.0]


def test_steps_before_the_first_logged_robot_state_hold_that_state():
    states = {2: (np.array([2.0]), np.array([1.0])), 3: (np.array([3.0]), None)}
    filled, held = hold_state_gaps(states, 5)
    assert held == 2 and sorted(filled) == [0, 1, 2, 3]
    assert filled[0][0].tolist() == [2.0] and filled[0][1] is None
