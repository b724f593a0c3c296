"""
A stand-in for a ros2_control robot, for the integration tests of SPEC §6 (test_robot.py).

It behaves as a robot under ros2_control with a ``joint_state_broadcaster`` and a
``JointGroupEffortController`` named ``effort_controller`` does, and shares no code with the
suite (plain rclpy messages, its own integration):

- publishes ``joint_states`` every ``--period`` s of its clock: every joint of the robot in its
  own order (``--joints``), stamped with the node's ROS time (the wall clock since the epoch, or
  ``/clock`` with ``--sim-time``), effort = the effort applied to the driven joints, NaN for the
  others (no effort interface);
- subscribes ``effort_controller/commands`` (Float64MultiArray): ``data`` = one effort per
  ``--effort-joints`` entry, layout ignored; a message of another length is ignored (logged),
  as the controller does; the last command is held until the next one;
- integrates the paper's manipulator J qdd + B qd + Mgl sin q = tau (J 1, B 2, Mgl 10,
  x0 = [4, 2]) on each driven joint over the time elapsed on its clock since the last update
  (RK4 in 1 ms substeps); the other joints stand still.

``--clock-only``: publish ``/clock`` instead, starting at ``--clock-start`` s and advancing with
the wall clock every 10 ms (the /clock publisher of a simulator).

Every command received is logged on stdout as ``command <data>`` (the tests read the last one),
and the state published as ``state <stamp> <q> <qd>`` once a second.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time

import rclpy
import rclpy.executors
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
import rclpy.signals
import rclpy.time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

INERTIA, DAMPING, MGL = 1.0, 2.0, 10.0
X0 = (4.0, 2.0)
SUBSTEP = 0.001
#: what ros2_control's broadcaster and forward controllers use (rclcpp::SystemDefaultsQoS)
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def derivative(q, qd, tau):
    return qd, (tau - DAMPING * qd - MGL * math.sin(q)) / INERTIA


def integrate(q, qd, tau, dt):
    steps = max(1, int(math.ceil(dt / SUBSTEP)))
    h = dt / steps
    for _ in range(steps):
        k1 = derivative(q, qd, tau)
        k2 = derivative(q + h / 2 * k1[0], qd + h / 2 * k1[1], tau)
        k3 = derivative(q + h / 2 * k2[0], qd + h / 2 * k2[1], tau)
        k4 = derivative(q + h * k3[0], qd + h * k3[1], tau)
        q += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        qd += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return q, qd


class Robot:
    def __init__(self, node, joints, effort_joints, period):
        self.node = node
        self.joints = joints
        self.effort_joints = effort_joints
        self.state = {j: (list(X0) if j in effort_joints else [0.1 * (i + 1), 0.0])
                      for i, j in enumerate(joints)}
        self.effort = [0.0] * len(effort_joints)
        self.last = None
        self.printed = -1.0
        self.pub = node.create_publisher(JointState, 'joint_states', QOS)
        node.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                 self.on_command, QOS)
        node.create_timer(period, self.update)

    def on_command(self, msg):
        data = list(msg.data)
        print('command', data, flush=True)
        if len(data) != len(self.effort_joints) or not all(math.isfinite(v) for v in data):
            self.node.get_logger().error(f'command of size {len(data)} for '
                                         f'{len(self.effort_joints)} joints: ignored')
            return
        self.effort = data

    def update(self):
        now = self.node.get_clock().now()
        t = now.nanoseconds * 1e-9
        if self.last is not None and t > self.last:
            for j, tau in zip(self.effort_joints, self.effort):
                self.state[j] = list(integrate(*self.state[j], tau, t - self.last))
        self.last = t
        msg = JointState()
        msg.header.stamp = now.to_msg()
        msg.name = list(self.joints)
        msg.position = [self.state[j][0] for j in self.joints]
        msg.velocity = [self.state[j][1] for j in self.joints]
        msg.effort = [self.effort[self.effort_joints.index(j)] if j in self.effort_joints
                      else math.nan for j in self.joints]
        self.pub.publish(msg)
        if t - self.printed >= 1.0:
            self.printed = t
            j = self.effort_joints[0]
            print('state', t, *self.state[j], flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--joints', default='wrist,joint1,elbow')
    parser.add_argument('--effort-joints', default='joint1')
    parser.add_argument('--period', type=float, default=0.1)
    parser.add_argument('--ns', default='/')
    parser.add_argument('--sim-time', action='store_true')
    parser.add_argument('--clock-only', action='store_true')
    parser.add_argument('--clock-start', type=float, default=5000.0)
    args = parser.parse_args(argv)
    stop = {'sig': None}
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, _: stop.__setitem__('sig', signum))
    overrides = [Parameter('use_sim_time', value=True)] if args.sim_time else []
    node = rclpy.create_node('clock' if args.clock_only else 'robot', namespace=args.ns,
                             parameter_overrides=overrides)
    if args.clock_only:
        pub = node.create_publisher(Clock, '/clock', 10)
        start = time.monotonic()

        def tick():
            ns = int((args.clock_start + time.monotonic() - start) * 1e9)
            pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=ns).to_msg()))
        node.create_timer(0.01, tick)
    else:
        Robot(node, args.joints.split(','), args.effort_joints.split(','), args.period)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    while stop['sig'] is None:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
