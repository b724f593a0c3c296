"""
Time of a node facing a ros2_control robot (SPEC §6): the step origin, ``use_sim_time``.

Realtime: step k = round((stamp - stamp0) / T), stamp0 the stamp of the first state the node
takes (a robot's joint_state_broadcaster stamps with ROS time, wall clock since the epoch, or
/clock beside Gazebo); a first stamp that is already a step of the run (at most N T: the
suite's plant node) gives stamp0 = 0. Lockstep keeps k = round(stamp / T), the plant node owning
time there.

``use_sim_time: true``: the control loop's timers (the plant's realtime period, the
controller's staleness check), its watchdogs and the realtime lead bound run on the node's ROS
clock, which then follows ``/clock``. The node's own housekeeping timers (discovery, status,
peer checks) run on the steady clock either way: under sim time they must run before anything
publishes ``/clock`` (in lockstep the plant only starts it once the others are up).
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ..protocol import messages, wire

#: the housekeeping timers' clock (see the module docstring)
STEADY = Clock(clock_type=ClockType.STEADY_TIME)


class RobotTime(Node):
    """Mixin of :class:`.common.SuiteNode`: the step origin and the loop's clock."""

    def create_timer(self, timer_period_sec, callback, callback_group=None, clock=None,
                     **kw):
        """
        Create a housekeeping timer on the steady clock unless a ``clock`` is given.

        :meth:`loop_timer` gives the node's ROS clock.
        """
        return super().create_timer(timer_period_sec, callback, callback_group,
                                    clock=STEADY if clock is None else clock, **kw)

    def loop_timer(self, period, callback):
        """
        Create a timer of the control loop.

        It runs on the ROS clock (``/clock`` under ``use_sim_time``).
        """
        return super().create_timer(period, callback, clock=self.get_clock())

    @property
    def on_sim_time(self) -> bool:
        """``use_sim_time`` as the node started (changing it later is refused)."""
        fixed = getattr(self, '_sim_time_at_start', None)
        if fixed is not None:
            return fixed
        return bool(self.get_parameter('use_sim_time').value)

    def loop_now(self) -> float:
        """Seconds on the loop's clock: the ROS clock under ``use_sim_time``, else monotonic."""
        if self.on_sim_time:
            return self.get_clock().now().nanoseconds * 1e-9
        return time.monotonic()

    def state_origin(self, msg) -> int:
        """
        Return the stamp (ns) of step 0 for a state ``msg``.

        0 in lockstep; in realtime the stamp of the first state taken (a ROS-time stamp: no
        step of the run), or this message's own when none was taken yet (it becomes the origin
        once accepted: :meth:`take_origin`).
        """
        if self.lockstep:
            return 0
        if self.time_origin_ns is not None:
            return self.time_origin_ns
        stamp = messages.stamp_ns(msg.header.stamp)
        # a first stamp that is itself a step of the run (the suite's plant, stamped k T) counts
        # as it is: nodes that took different first states (one lost to a late match) then
        # agree on every step, and a node restarted mid-run follows the plant
        if stamp <= 0 or wire.step_of(stamp, self.period) <= self.steps:
            return 0
        return stamp

    def take_origin(self, origin_ns: int):
        """Realtime: the first accepted state fixes step 0 (logged once)."""
        if self.lockstep or self.time_origin_ns is not None:
            return
        self.time_origin_ns = origin_ns
        if not origin_ns:
            self.get_logger().info('time origin: the states are stamped with the steps of '
                                   'the run (k T)')
            return
        sec, nsec = divmod(origin_ns, messages.NS)
        clock = 'sim' if self.on_sim_time else 'ROS'
        self.get_logger().info(f'time origin: step 0 is the first state taken, stamped '
                               f'{sec}.{nsec:09d} s ({clock} time)')
