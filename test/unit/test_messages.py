"""
rl_attack_control.protocol.messages: core numbers <-> ROS messages.

Exact, with named rejections.
"""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.protocol import messages, wire
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import SCENARIOS


def roundtrip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_joint_state_is_exact_through_cdr_and_time_is_an_integer_step():
    x = np.array([0.1 + 0.2, -1e-300])            # values that a float text round trip would spoil
    for step, period in [(0, 0.1), (7, 0.1), (123456, 0.01), (3, 1 / 3)]:
        msg = roundtrip(messages.joint_state(['j'], x, step, period, effort=[math.pi]))
        assert messages.stamp_ns(msg.header.stamp) == wire.stamp_of(step, period)
        got_step, got_x, effort = messages.parse_joint_state(msg, ['j'], 2, period)
        assert got_step == step and got_x.tolist() == x.tolist() and effort.tolist() == [math.pi]


def test_joint_state_matches_joints_by_name():
    msg = JointState(name=['b', 'a'], position=[2.0, 1.0], velocity=[20.0, 10.0])
    _, x, _ = messages.parse_joint_state(msg, ['a', 'b'], 4, 0.1)
    assert x.tolist() == [1.0, 2.0, 10.0, 20.0]


@pytest.mark.parametrize('msg, reason, field', [
    (JointState(), 'empty', 'name'),
    (JointState(name=['a', 'c'], position=[1.0, 2.0], velocity=[0.0, 0.0]), 'joint_names', 'name'),
    (JointState(name=['a'], position=[1.0], velocity=[0.0]), 'joint_names', 'name'),
    (JointState(name=['a', 'a'], position=[1.0, 2.0], velocity=[0.0, 0.0]), 'joint_names', 'name'),
    (JointState(name=['a', 'b'], position=[1.0], velocity=[0.0, 0.0]), 'wrong_size', 'position'),
    (JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[]), 'wrong_size', 'velocity'),
    (JointState(name=['a', 'b'], position=[1.0, math.nan], velocity=[0.0, 0.0]),
     'non_finite', 'position'),
    (JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[math.inf, 0.0]),
     'non_finite', 'velocity'),
])
def test_joint_state_rejections_name_reason_and_field(msg, reason, field):
    with pytest.raises(messages.Rejected) as info:
        messages.parse_joint_state(msg, ['a', 'b'], 4, 0.1)
    assert (info.value.reason, info.value.field) == (reason, field)


def test_nan_effort_is_ignored_as_ros2_control_reports_it():
    msg = JointState(name=['a'], position=[1.0], velocity=[0.5], effort=[math.nan])
    assert messages.parse_joint_state(msg, ['a'], 2, 0.1)[1].tolist() == [1.0, 0.5]


def test_effort_array_is_plain_data_with_an_optional_step_tag():
    plain = messages.effort_array([1.5, -2.0])
    assert list(plain.data) == [1.5, -2.0] and not plain.layout.dim
    assert messages.parse_effort(plain, 2) == (None, pytest.approx([1.5, -2.0]))
    tagged = roundtrip(messages.effort_array([0.1 + 0.2], 42))
    step, values = messages.parse_effort(tagged, 1)
    assert step == 42 and values.tolist() == [0.1 + 0.2]
    for msg, reason in [(Float64MultiArray(), 'empty'),
                        (messages.effort_array([1.0, 2.0]), 'wrong_size'),
                        (messages.effort_array([math.nan]), 'non_finite')]:
        with pytest.raises(messages.Rejected) as info:
            messages.parse_effort(msg, 1)
        assert info.value.reason == reason
    bad = messages.effort_array([1.0], 3)
    bad.layout.dim[0].label = 'step:x'
    with pytest.raises(messages.Rejected, match='malformed'):
        messages.parse_effort(bad, 1)


def test_sectioned_diagnostics_weights_injected():
    comp = build(load_scenario(SCENARIOS / 'worst_case.yaml', ['timing.duration=1.0']))
    out = comp.controller.step(0, comp.x0)
    diag = messages.parse_diagnostics(roundtrip(messages.diagnostics(out)))
    assert list(diag) == list(wire.DIAGNOSTICS_SECTIONS)
    assert messages.section_step(diag) == 0
    assert diag['v_hat'].tolist() == out.v_hat.tolist() and diag['residual'][0] == out.residual
    w = messages.parse_weights(
        roundtrip(messages.weights(0, out.critic, out.actor, out.adversary)))
    assert w['critic'].tolist() == out.critic.tolist()
    msg = messages.sectioned_array([('step', 1), ('a', [1.0, 2.0])])
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [('step', 1, 1), ('a', 2, 2)]
    inj = messages.sectioned_array(
        messages.injected_from_chains(0, comp.attacks, comp.x0, comp.x0, [1.0], [1.0], [0.0]))
    assert list(messages.parse_injected(inj)) == list(wire.INJECTED_SECTIONS)
    msg.layout.dim[1].size = 3
    with pytest.raises(messages.Rejected, match='wrong_size'):
        messages.parse_sectioned(msg)


def test_counters():
    step, counts = messages.parse_counters(messages.counters(5, {'done': 1, '/joint_states': 7}))
    assert step == 5 and counts == {'done': 1.0, '/joint_states': 7.0}
