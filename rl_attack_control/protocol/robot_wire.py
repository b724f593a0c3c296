"""
The wire facing a ros2_control robot (SPEC §6).

:func:`forward_joint_state_cdr`: a JointState forwarded with only the driven joints changed (the
attacker faces a robot whose joint_state_broadcaster sends every joint, in its own order). The
message goes on as received (header: stamp and frame_id; every name, in its order; the
effort field) with the position, and velocity when the state has it, of the driven ``joints``
replaced by the tampered state. For the suite's own plant (its joints only, in order, stamped
k T) the bytes are those :func:`.messages.joint_state_cdr` makes for the same values.
"""
from __future__ import annotations

import numpy as np

from . import cdr, wire

NS = 10 ** 9
#: the trailing section of a realtime controller's diagnostics: [sec, nanosec] of the stamp of
#: its step 0 (the first state it took), so that a log of a robot, stamped with ROS time, is put
#: on the controller's steps (:func:`origin_of_sections`)
TIME_ORIGIN = 'time_origin'


def time_origin_section(origin_ns):
    """``(TIME_ORIGIN, [sec, nanosec])``: integers, exact in float64."""
    return TIME_ORIGIN, list(divmod(int(origin_ns or 0), NS))


def origin_of_sections(sections) -> int | None:
    """Return the origin (ns) a diagnostics message carries, or None."""
    value = sections.get(TIME_ORIGIN)
    if value is None or value.size != 2 or not all(float(v).is_integer() for v in value):
        return None
    sec, nsec = (int(v) for v in value)
    return sec * NS + nsec if sec >= 0 and 0 <= nsec < NS else None


def forward_joint_state_cdr(msg, joints, x) -> bytes:
    """
    Return the CDR of the JointState ``msg`` with the driven joints set to ``x``.

    CDR of the JointState ``msg`` (a message or a :mod:`.cdr` view, already accepted by
    :func:`.messages.parse_joint_state` for ``joints``) with the driven joints set to ``x``.
    """
    names = list(msg.name)
    position, velocity = wire.state_to_joints(x, joints)
    if names == list(joints):
        out_position = position
        out_velocity = velocity if velocity.size else np.asarray(msg.velocity, dtype=float)
    else:
        index = [names.index(j) for j in joints]
        out_position = np.array(msg.position, dtype=float)
        out_position[index] = position
        out_velocity = np.array(msg.velocity, dtype=float)
        if velocity.size:
            out_velocity[index] = velocity
    stamp = msg.header.stamp
    return cdr.encode_joint_state((int(stamp.sec), int(stamp.nanosec)), names, out_position,
                                  out_velocity, np.asarray(msg.effort, dtype=float),
                                  str(msg.header.frame_id))
