"""
How the recorder reads what it records: each topic's kind, a message's step and its log time.

The recorder writes every message as received; what it reads from one (:class:`MessageReader`)
decides only whether the message counts against its senders' counts (a valid step of the run)
and where it goes on the log's time axis (the step's time in sim time, SPEC §3).
"""
from __future__ import annotations

import time

from rclpy.serialization import deserialize_message

from ..protocol import cdr, messages, wire
from ..protocol.wire import CLOCK_TYPE as CLOCK, F64, JOINT_STATE

DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
KNOWN_TYPES = {
    wire.JOINT_STATES: JOINT_STATE, wire.COMMANDS: F64, wire.ADVERSARIAL_INPUT: F64,
    wire.CLOCK: CLOCK, wire.REFERENCE: JOINT_STATE, wire.WEIGHTS: F64, wire.DIAGNOSTICS: F64,
    wire.TAMPERED_JOINT_STATES: JOINT_STATE, wire.CONTROLLER_COMMANDS: F64, wire.INJECTED: F64,
    wire.DETECTION: F64, '/diagnostics': DIAGNOSTIC_ARRAY,
}
# suffixes of latched node topics
BOOKKEEPING = ('/sent_counts', '/rejected', '/timing', '/safety')
FINAL_BOOKKEEPING = ('/rejected', '/safety')   # the recorder waits for each done node's final ones
EFFORT_TOPICS = (wire.COMMANDS, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT)


def is_bookkeeping(topic):
    return topic.endswith(BOOKKEEPING)


def is_control_link(topic):
    """
    Tell whether a topic is of the loop itself (``wire.CONTROL_LINKS``).

    The rest are for observers; a key of :meth:`.RecordLedger.missing` names its topic first.
    """
    return topic.split(' ', 1)[0] in wire.CONTROL_LINKS


def known_type(topic):
    if topic in KNOWN_TYPES:
        return KNOWN_TYPES[topic]
    if is_bookkeeping(topic):
        return F64
    return None


class MessageReader:
    """
    Read the recorder's messages: decode, step, validity and log time, per topic.

    ``node`` is the recorder (a :class:`.base.SuiteNode`): its scenario's period, steps, joints
    and sizes, its mode, and its clock for receive times.
    """

    def __init__(self, node, sim_time):
        self.node = node
        self.sim_time = sim_time
        self.types = {}           # topic -> type name
        self.kinds = {}           # topic -> what classify() parses (topic_kind)
        self.classes = {}         # topic -> message class (for rclpy's deserializer)
        self.state_origin_ns = None      # realtime: stamp of a robot's step 0 (robot_origin)
        self.last_clock_ns = 0

    def add(self, topic, type_name, cls):
        self.types[topic] = type_name
        self.classes[topic] = cls
        self.kinds[topic] = self.topic_kind(topic)

    def decode(self, topic, data):
        """
        Return the message (None if the bytes are not one).

        The suite's own types through :mod:`..protocol.cdr` (views, several times cheaper than
        rclpy's Python messages), the rest through rclpy.
        """
        fast = cdr.DECODERS.get(self.types[topic])
        if fast is not None:
            try:
                return fast(data)
            except cdr.CdrError:
                return None
        try:
            return deserialize_message(data, self.classes[topic])
        except Exception:
            return None

    def topic_kind(self, topic):
        """How :meth:`classify` reads a topic's messages (fixed per topic, so decided once)."""
        type_name = self.types[topic]
        if is_bookkeeping(topic) or type_name not in (CLOCK, JOINT_STATE, F64):
            return 'unstepped'
        if type_name == CLOCK:
            return 'clock' if self.node.period else 'unstepped'
        if self.node.scenario is None:   # without a scenario, only sectioned arrays have steps
            stepped = type_name == F64 and topic in KNOWN_TYPES and topic not in EFFORT_TOPICS
            return 'sectioned' if stepped else 'unstepped'
        if type_name == JOINT_STATE:
            return 'joint_state'
        if topic in EFFORT_TOPICS:
            return 'adversarial' if topic == wire.ADVERSARIAL_INPUT else 'effort'
        return 'sectioned' if topic in KNOWN_TYPES else 'unstepped'

    def classify(self, topic, msg):
        """
        Return ``(step, valid)`` of a suite message.

        Its step, None when it carries none (untagged effort, /diagnostics, bookkeeping,
        foreign topics); valid False when the suite's own parsers refuse it or its step is
        outside 0..N (a message no node would have sent).
        """
        if msg is None:
            return None, False
        kind = self.kinds[topic]
        if kind == 'unstepped':
            return None, True
        node = self.node
        try:
            if kind == 'clock':
                step = messages.parse_clock(msg, node.period)
            elif kind == 'joint_state':
                step, _, _ = messages.parse_joint_state(msg, node.joints, node.n, node.period,
                                                        self.robot_origin(topic, msg))
            elif kind == 'effort':
                step, _ = messages.parse_effort(msg, node.m)
            elif kind == 'adversarial':
                step, _ = messages.parse_effort(msg, node.p)
            else:
                step = messages.section_step(
                    messages.parse_sectioned(msg, ('step',), finite=False))
        except messages.Rejected:
            return None, False
        if step is not None and node.scenario is not None and not 0 <= step <= node.steps:
            return step, False
        return step, True

    def robot_origin(self, topic, msg):
        """
        Return, in realtime, the origin of a robot's state steps.

        Realtime: a robot's states are stamped with ROS time (SPEC §6); their steps count
        from the first true or measured state the recorder sees whose stamp is no step of the
        run (0: the suite's plant, stamped k T). The reference is stamped k T.
        """
        node = self.node
        if node.lockstep or node.scenario is None or topic == wire.REFERENCE:
            return 0
        if self.state_origin_ns is None:
            stamp = messages.stamp_ns(msg.header.stamp)
            self.state_origin_ns = stamp if wire.step_of(stamp, node.period) > node.steps else 0
        return self.state_origin_ns

    def log_time(self, topic, msg, step, valid):
        """Sim time: the step's time for a valid stepped message, else the latest /clock."""
        if not self.sim_time:
            # receive time, on /clock under use_sim_time
            return (self.node.get_clock().now().nanoseconds if self.node.on_sim_time
                    else time.time_ns())
        if self.types[topic] == CLOCK and valid and step is not None:
            stamp = wire.stamp_of(step, self.node.period)
            self.last_clock_ns = max(self.last_clock_ns, stamp)
            return stamp
        if valid and step is not None:
            return wire.stamp_of(step, self.node.period)
        if valid and self.types[topic] == DIAGNOSTIC_ARRAY:
            return messages.stamp_ns(msg.header.stamp)
        return self.last_clock_ns
