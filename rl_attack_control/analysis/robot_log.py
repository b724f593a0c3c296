"""
A realtime log of a ros2_control robot (SPEC §6).

A realtime log of a ros2_control robot (SPEC §6): its states are stamped with ROS time,
the controller's steps count from the first state it took.

:func:`realtime_origin_ns` finds that origin in the log (the controller's diagnostics carry
it, :data:`..protocol.robot_wire.TIME_ORIGIN`; a log without it: the first true state, when its
stamp is no step of the run). :func:`hold_state_gaps` fills a step the robot's clock jumped over
(its state rounded to the next step) with the state before it, as the controller held it, and
the steps before the first logged state with that one.
"""
from __future__ import annotations

from ..protocol import messages, wire
from ..protocol.robot_wire import origin_of_sections
from ..protocol.serialization import deserialize

F64 = 'std_msgs/msg/Float64MultiArray'
JOINT_STATE = 'sensor_msgs/msg/JointState'


def _first(reader, topic, type_name, value_of):
    """``value_of(msg)`` of the first message on ``topic`` for which it is not None."""
    for rec in reader.iter_raw([topic]):
        try:
            value = value_of(deserialize(rec.data, type_name))
        except Exception:          # the log is the wire: anything may be on a topic
            continue
        if value is not None:
            return value
    return None


def realtime_origin_ns(reader, period: float, steps: int) -> int:
    """Return the stamp (ns) of step 0 of a realtime log (0: the suite's plant, stamped k T)."""
    origin = _first(reader, wire.DIAGNOSTICS, F64, lambda msg: origin_of_sections(
        messages.parse_sectioned(msg, finite=False)))
    if origin is not None:
        return origin
    first = _first(reader, wire.JOINT_STATES, JOINT_STATE,
                   lambda msg: messages.stamp_ns(msg.header.stamp))
    if first is None or wire.step_of(first, period) <= steps:
        return 0
    return first


def hold_state_gaps(states: dict, steps: int):
    """
    Fill the states of steps 0..max, each missing step holding the one before.

    States of steps 0..max (at most ``steps``) with each missing step holding the one before,
    and the steps before the first logged one that first state (a recorder that matched the
    robot's writer after the controller's first state; the robot keeps no history for it), the
    effort field dropped: nothing was measured then; -> (states, steps filled).
    """
    logged = [k for k in states if 0 <= k <= steps]
    if not logged:
        return states, 0
    first, last = min(logged), min(max(states), steps)
    filled, held = dict(states), 0
    for k in range(0, last + 1):
        if k not in states:
            filled[k] = (filled[k - 1][0] if k > first else states[first][0], None)
            held += 1
    return filled, held
