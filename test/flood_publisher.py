r"""
A hostile publisher for test_flood.py.

A hostile publisher for test_flood.py: a separate process that floods the control links with
every kind of invalid message until SIGINT/SIGTERM, then writes how many of each it sent.

    python flood_publisher.py --steps N --period T --joints joint1 --n 2 --m 1 --p 1 \
        --out counts.json [--interval 0.01]

Every message is one the nodes must refuse: non-finite, wrong length, unknown / missing /
repeated joint names, empty, bad stamps and step tags, steps far in the future (N + 1000), and —
once /clock shows step k >= 2 — stale (k - 2) and duplicate (k - 1) steps. Those last two are
safe to send with plausible values: seeing /clock k means the plant has advanced past k - 1, so
every node has already accepted its message of step k - 1 (the plant its command, the attacker
its state and command, the controller its state). Nothing valid is ever sent (an untagged,
finite command of the right length would be accepted: the suite checks form and time, not
origin — that takes SROS2).
"""
import argparse
import json
import math
import signal
import sys
import time

from builtin_interfaces.msg import Time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
NS = 10 ** 9
JOINT_TOPICS = ('/joint_states', '/attacker/joint_states')
EFFORT_TOPICS = ('/effort_controller/commands', '/controller/commands', '/plant/adversarial_input')


def stamp(step, period):
    ns = int(round(step * period * 1e9))
    return Time(sec=ns // NS, nanosec=ns % NS)


def joint_state(names, position, velocity, step, period, nanosec=None):
    msg = JointState()
    msg.header.stamp = stamp(step, period)
    if nanosec is not None:
        msg.header.stamp.nanosec = nanosec
    msg.name, msg.position, msg.velocity = list(names), list(position), list(velocity)
    return msg


def effort(values, label=None, dims=1, offset=0):
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    if label is not None:
        n = len(msg.data)
        msg.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n) for _ in range(dims)]
    msg.layout.data_offset = offset
    return msg


def joint_kinds(joints, n, period, far, k):
    """(kind, message) pairs for a JointState link."""
    count = len(joints)
    vel = n == 2 * count
    pos, v = [0.5] * count, ([0.1] * count if vel else [])
    out = [
        ('nan_position', joint_state(joints, [math.nan] * count, v, 3, period)),
        ('inf_velocity', joint_state(joints, pos, [math.inf] * count, 3, period) if vel else
         joint_state(joints, [math.inf] * count, v, 3, period)),
        ('wrong_size_position', joint_state(joints, pos + [1.0], v, 3, period)),
        ('wrong_size_velocity', joint_state(joints, pos, v + [1.0, 2.0], 3, period)),
        ('unknown_joint', joint_state(['intruder'] * count, pos, v, 3, period)),
        ('missing_joint', joint_state([], pos, v, 3, period)),
        ('repeated_joint', joint_state(list(joints) * 2, pos * 2, v * 2, 3, period)),
        ('empty', JointState()),
        ('bad_nanosec', joint_state(joints, pos, v, 3, period, nanosec=NS + 5)),
        ('future', joint_state(joints, pos, v, far, period)),
    ]
    if k is not None and k >= 2:
        out += [('stale', joint_state(joints, pos, v, k - 2, period)),
                ('duplicate', joint_state(joints, pos, v, k - 1, period))]
    return out


def effort_kinds(size, far, k):
    """(kind, message) pairs for a Float64MultiArray effort link of ``size`` values."""
    good = [0.25] * size
    out = [
        ('nan', effort([math.nan] * size, 'step:3')),
        ('inf', effort([-math.inf] * size)),
        ('wrong_size', effort(good + [1.0], 'step:3')),
        ('empty', Float64MultiArray()),
        ('data_offset', effort(good, 'step:3', offset=1)),
        ('bad_tag', effort(good, 'stp:3')),
        ('non_integer_tag', effort(good, 'step:three')),
        ('negative_tag', effort(good, 'step:-4')),
        ('two_dims', effort(good, 'step:3', dims=2)),
        ('future', effort(good, f'step:{far}')),
    ]
    if k is not None and k >= 2:
        out += [('stale', effort(good, f'step:{k - 2}')),
                ('duplicate', effort(good, f'step:{k - 1}'))]
    return out


def listen_on_flooded_links(listener):
    """Give ``listener`` (a node never spun) a best-effort reader on every flooded link."""
    listen = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
    for topic in JOINT_TOPICS:
        listener.create_subscription(JointState, topic, lambda _m: None, listen)
    for topic in EFFORT_TOPICS:
        listener.create_subscription(Float64MultiArray, topic, lambda _m: None, listen)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--steps', type=int, required=True)
    ap.add_argument('--period', type=float, required=True)
    ap.add_argument('--joints', nargs='+', required=True)
    ap.add_argument('--n', type=int, required=True)
    ap.add_argument('--m', type=int, required=True)
    ap.add_argument('--p', type=int, required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument('--interval', type=float, default=0.01, help='s between rounds')
    args = ap.parse_args()

    stop = {'sig': None}
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, _f: stop.__setitem__('sig', signum))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('flooder')
    clock = {'k': None}

    def on_clock(msg):
        k = int(round((msg.clock.sec * NS + msg.clock.nanosec) / (args.period * 1e9)))
        if k <= args.steps:
            clock['k'] = max(k, clock['k'] or 0)

    node.create_subscription(Clock, '/clock', on_clock, QOS)
    # listen (best effort, never read) on every flooded link, so that `run --observers 1` holds
    # step 0 until each node's link writers have matched these readers: by then each node and
    # this process have discovered each other, and the flood reaches every node from the start
    # (readers of a node that is never spun: matched on the graph, never read, no cost)
    listener = rclpy.create_node('flooder_listener')
    listen_on_flooded_links(listener)
    pubs = {t: node.create_publisher(JointState, t, QOS) for t in JOINT_TOPICS}
    pubs.update({t: node.create_publisher(Float64MultiArray, t, QOS) for t in EFFORT_TOPICS})
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    far = args.steps + 1000
    sent = {}
    rounds = 0
    try:
        while stop['sig'] is None:
            executor.spin_once(timeout_sec=0)
            k = clock['k']
            for topic in JOINT_TOPICS:
                for kind, msg in joint_kinds(args.joints, args.n, args.period, far, k):
                    pubs[topic].publish(msg)
                    sent[f'{topic}:{kind}'] = sent.get(f'{topic}:{kind}', 0) + 1
            for topic in EFFORT_TOPICS:
                size = args.p if topic == '/plant/adversarial_input' else args.m
                for kind, msg in effort_kinds(size, far, k):
                    pubs[topic].publish(msg)
                    sent[f'{topic}:{kind}'] = sent.get(f'{topic}:{kind}', 0) + 1
            rounds += 1
            deadline = time.monotonic() + args.interval
            while stop['sig'] is None and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=max(0.0, deadline - time.monotonic()))
    finally:
        with open(args.out, 'w') as f:
            json.dump({'rounds': rounds, 'last_clock': clock['k'], 'sent': sent}, f)
        listener.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
