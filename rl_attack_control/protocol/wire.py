"""
What crosses the wire, ROS-free (SPEC §2): topic names, and how numbers map onto messages.

The nodes and ``simulate --out`` both use these, so a simulated log and a ROS log carry the
same topics with the same contents.

Topics (absolute names; the attacker enters by remapping the controller only, so the plant side
keeps ros2_control's names and always carries the true state and the command the plant got):

==============================  ======================  ==========================================
topic                           type                    meaning
==============================  ======================  ==========================================
/joint_states                   sensor_msgs/JointState  true plant state, stamp = k T
/effort_controller/commands     Float64MultiArray       effort the plant receives (one per joint)
/plant/adversarial_input        Float64MultiArray       v of eq. (1), p values
/clock                          rosgraph_msgs/Clock     simulated time (lockstep)
/controller/reference           sensor_msgs/JointState  x_d(k T)
/controller/weights             Float64MultiArray       sections: step, critic, actor, adversary
/controller/diagnostics         Float64MultiArray       sections: see DIAGNOSTICS_SECTIONS, then
                                                        CONVERGENCE_SECTIONS
/attacker/joint_states          sensor_msgs/JointState  tampered state the controller reads
/controller/commands            Float64MultiArray       the controller's own effort, pre-tamper
/attacker/injected              Float64MultiArray       sections: see INJECTED_SECTIONS
/controller/detection           Float64MultiArray       sections: core.detection's (SPEC §8)
==============================  ======================  ==========================================

Sectioned Float64MultiArray: ``layout.dim`` lists the sections in order, each with
``label`` = section name, ``size`` = its length, ``stride`` = its length; ``data`` is their
concatenation. The first section is always ``step`` (the step index k, exact in a float64).
"""
from __future__ import annotations

import numpy as np

JOINT_STATES = '/joint_states'
COMMANDS = '/effort_controller/commands'
ADVERSARIAL_INPUT = '/plant/adversarial_input'
CLOCK = '/clock'
REFERENCE = '/controller/reference'
WEIGHTS = '/controller/weights'
DIAGNOSTICS = '/controller/diagnostics'
TAMPERED_JOINT_STATES = '/attacker/joint_states'
CONTROLLER_COMMANDS = '/controller/commands'
INJECTED = '/attacker/injected'
DETECTION = '/controller/detection'
#: every topic of the suite (what ``report --remap`` may name)
TOPICS = (JOINT_STATES, COMMANDS, ADVERSARIAL_INPUT, CLOCK, REFERENCE, WEIGHTS, DIAGNOSTICS,
          TAMPERED_JOINT_STATES, CONTROLLER_COMMANDS, INJECTED, DETECTION)
#: the loop's own links, states and commands (the rest is for observers): a realtime recorder
#: must never lose these, and the error and cost metrics are computed from them
CONTROL_LINKS = (JOINT_STATES, COMMANDS, ADVERSARIAL_INPUT, TAMPERED_JOINT_STATES,
                 CONTROLLER_COMMANDS)

DIAGNOSTICS_SECTIONS = ('step', 'residual', 'u_hat', 'v_hat', 'feedforward', 'probing', 'error',
                        'state_error', 'effort', 'guard_events', 'saturated')
#: trailing sections of /controller/diagnostics: the live convergence diagnostics
#: (core.live_convergence); a reader that expects DIAGNOSTICS_SECTIONS only reads them as extras
CONVERGENCE_SECTIONS = ('excitation', 'excitation_min', 'outside_basis_domain',
                        'outside_basis_domain_s', 'critic_min_eigenvalue')
INJECTED_SECTIONS = ('step', 'sensor_true', 'sensor_out', 'actuator_true', 'actuator_out',
                     'beta_out', 'dropped')


def pack_sections(sections):
    """``[(label, values), ...]`` -> (labels, sizes, data) for a sectioned Float64MultiArray."""
    labels, sizes, parts = [], [], []
    for label, values in sections:
        arr = np.atleast_1d(np.asarray(values, dtype=float)).reshape(-1)
        labels.append(label)
        sizes.append(arr.size)
        parts.append(arr)
    return labels, sizes, (np.concatenate(parts) if parts else np.zeros(0))


def unpack_sections(labels, sizes, data):
    """Inverse of :func:`pack_sections`; raises ValueError if sizes and data disagree."""
    data = np.asarray(data, dtype=float)
    if sum(sizes) != data.size:
        raise ValueError(f'sections add up to {sum(sizes)} values, data has {data.size}')
    out, start = {}, 0
    for label, size in zip(labels, sizes):
        out[label] = data[start:start + size]
        start += size
    return out


def state_to_joints(x, joints):
    """Plant state -> (position, velocity): x = [q; qd] when n = 2 * joints, else position = x."""
    x = np.asarray(x, dtype=float)
    count = len(joints)
    if x.size == 2 * count:
        return x[:count], x[count:]
    return x, np.zeros(0)


def joints_to_state(position, velocity, joints):
    """Inverse of :func:`state_to_joints`."""
    position = np.asarray(position, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    return np.concatenate([position, velocity]) if velocity.size else position


def step_of(stamp_ns: int, period: float) -> int:
    """SPEC §2: the step index is round(stamp / T), never a float rebuilt from sec + nanosec."""
    return int(round(stamp_ns / (period * 1e9)))


def stamp_of(step: int, period: float) -> int:
    """Nanoseconds of step k's stamp (k T)."""
    return int(round(step * period * 1e9))


# ROS message type of every data topic of the loop
JOINT_STATE = 'sensor_msgs/msg/JointState'
F64 = 'std_msgs/msg/Float64MultiArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'

TOPIC_TYPES = {
    CLOCK: CLOCK_TYPE, JOINT_STATES: JOINT_STATE, TAMPERED_JOINT_STATES: JOINT_STATE,
    DIAGNOSTICS: F64, WEIGHTS: F64, REFERENCE: JOINT_STATE,
    CONTROLLER_COMMANDS: F64, COMMANDS: F64, ADVERSARIAL_INPUT: F64,
    INJECTED: F64, DETECTION: F64,
}
