"""
``controller`` node: the actor-critic-adversary learner, :class:`core.controller.Controller`.

Subscribes ``joint_states`` (the measured state; remapped to ``/attacker/joint_states`` when an
attacker sits in between). For each JointState of step k < N it runs ``Controller.step(k, x)``
and publishes, in this order, ``effort_controller/commands`` (remapped to
``/controller/commands`` under attack; plain data tagged ``step:<k>``), ``~/diagnostics``
(residual, u_hat, v_hat, ...), ``~/weights`` (the weights used at step k) and ``~/reference``
(x_d(kT) as a JointState), then with a scenario ``detection`` block ``~/detection``
(:mod:`.detection`; the detectors and the response run inside the step): the command first,
since the loop waits for it (the diagnostics before it when a ``worst_case`` attack reads them,
as its attacker needs both). Messages go out as
CDR bytes built by :mod:`..protocol.cdr` and states come in raw (``SuiteNode.loop_subscription``).
On the JointState of step N (the plant's final state) it publishes ``~/weights`` of step N
with the final weights and exits 0.

Observer topics in realtime (``state_publish_rate``, Hz, default 50; 0 = every step): as
ros2_control's controllers publish their state topics at a ``state_publish_rate`` rather than at
the loop's rate, ``~/weights``, ``~/reference`` and ``~/diagnostics`` go out on step 0 and then
on the first step at least 1 / (rate T) steps after the last one published (every step when the
period is longer than 1 / rate); the command goes out every step, and the final weights (step
N) always. With a ``worst_case`` attack in the scenario ``~/diagnostics`` goes out every step
whatever the rate: its attacker reads the controller's v_hat from them (SPEC §2), and a v_hat
up to 1 / rate s old would weaken the attack without a word. Lockstep: every topic every step
(the parameter is ignored), so a lockstep log stays equal to ``simulate``'s.

Lockstep: only the expected step is accepted (old, duplicate and future stamps are rejected and
counted); realtime: any step newer than the last one, counted from the first state taken (a
robot's ROS-time stamps, SPEC §6, :mod:`.robot_time`); the diagnostics then end with a section
``time_origin`` = [sec, nanosec] of that state's stamp. In realtime the controller's last
command, at step N or stopped by SIGINT/SIGTERM, is a zero effort (untagged), as ros2_control's
effort controllers write when deactivated: a robot's JointGroupEffortController holds the last
one.

Convergence (:mod:`..core.live_convergence`): ``~/diagnostics`` ends with the sections
``excitation``, ``excitation_min``, ``outside_basis_domain``, ``outside_basis_domain_s`` and
``critic_min_eigenvalue``; the node warns once (log and WARN ``controller: convergence`` on
``/diagnostics``) when the critic stops being definite and when the error leaves the basis' domain.

Safety (counts on ``~/safety``, events on ``/diagnostics``, see :mod:`.diagnostics`):

- ``effort_limit`` (default: the scenario's ``controller.effort_limit``; 0 = none): the command
  is clipped (core ``Controller.effort_limit``; diagnostics ``saturated`` = 1 on that step).
  Count ``saturated_steps``, warning throttled.
- weight guard (SPEC §1.3, core ``WeightGuard``): diagnostics ``guard_events`` of step k counts
  the guard's interventions in the updates of steps < k (the update of step k shows at k + 1 and
  in the final weights message's log line); ``~/safety`` ``guard_events`` is the total after the
  latest update, and each step whose update tripped the guard is logged (throttled) and reported
  WARN on ``/diagnostics``.
- a non-finite effort (a policy overflowing on a huge state) is replaced by zero, counted as
  ``non_finite_efforts`` and reported ERROR (the diagnostics' ``effort`` says what was sent).
- realtime, stale state: when no new valid state has arrived for ``stale_timeout`` seconds
  since the last one
  (default 5 control periods; 0 = never), the controller reports it (WARN on ``/diagnostics``,
  warning logged once and then every 5 s, ``stale_events`` = silences, ``stale_periods`` =
  control periods spent stale), freezes learning (no step runs without a state), and with
  ``on_stale: zero`` (default) publishes a zero effort (untagged) every period — what
  ros2_control's effort controllers write when they stop; with ``on_stale: hold`` it publishes
  nothing, so the plant holds the last command until its own ``command_timeout`` zeroes it.
  The next fresh state resumes the loop (logged, OK on ``/diagnostics``). Lockstep: the loop
  waits for the plant, nothing is stale.
"""
from __future__ import annotations

import math
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .base import CommandingNode, PEER_GRACE
from .detection import DetectionReporter
from .parameters import ConfigError
from .process import console_main, run_node
from ..core.live_convergence import ConvergenceMonitor
from ..core.safety import Watchdog
from ..protocol import messages
from ..protocol.robot_wire import time_origin_section

SAFETY_KINDS = ('saturated_steps', 'guard_events', 'stale_events', 'stale_periods',
                'non_finite_efforts')
STALE_ACTIONS = ('zero', 'hold')


def observer_stride(rate, period, lockstep):
    """
    Return the steps between two publications of the observer topics.

    Steps between two publications of the observer topics: every step in lockstep or at
    rate 0, else the whole number of periods that keeps them at or above ``rate``.
    """
    if lockstep or rate <= 0.0:
        return 1
    return max(1, int(math.floor(1.0 / (rate * period) + 1e-9)))


class ControllerNode(CommandingNode):
    node_name = 'controller'

    def __init__(self):
        super().__init__(self.node_name)
        self.controller = self.comp.controller
        limit = self.scenario['controller'].get('effort_limit')
        effort_limit = self.declare('effort_limit', float(limit or 0.0))
        self.controller.effort_limit = effort_limit or None
        self.stale_timeout = self.declare('stale_timeout', 5.0 * self.period)
        self.on_stale = self.declare('on_stale')
        if self.on_stale not in STALE_ACTIONS:
            raise ConfigError(f"on_stale: expected one of {', '.join(STALE_ACTIONS)}, "
                              f'got {self.on_stale!r}')
        self.watchdog = Watchdog(None if self.lockstep else self.stale_timeout)
        self.guard_seen = self.controller.guard.events
        self.declare_safety(SAFETY_KINDS)
        self.next_state = 0
        self.last_state = None
        self.convergence = ConvergenceMonitor.for_run(self.scenario, self.comp)
        self.diagnostics_first = any(a['type'] == 'worst_case' for a in self.scenario['attack'])
        self.state_publish_rate = self.declare('state_publish_rate')
        self.observer_stride = observer_stride(self.state_publish_rate, self.period,
                                               self.lockstep)
        self.next_observed = 0    # the first step whose observer topics go out
        self.diag_pub = self.data_publisher(Float64MultiArray, '~/diagnostics')
        self.weights_pub = self.data_publisher(Float64MultiArray, '~/weights')
        self.reference_pub = self.data_publisher(JointState, '~/reference')
        self.command_pub = self.data_publisher(Float64MultiArray, 'effort_controller/commands')
        # SPEC §8: the scenario's detectors run in the controller's own step (core.detection)
        monitor = getattr(self.controller, 'monitor', None)
        self.detection = DetectionReporter(self, monitor) if monitor is not None else None
        self.state_topic = self.resolve_topic_name('joint_states')
        self.start_when_matched(self.subscribe)

    def default_wait_for(self):
        return ['effort_controller/commands=1']

    def subscribe(self):
        self.loop_subscription(JointState, 'joint_states', self.on_state)
        self.get_logger().info(f'listening on {self.state_topic} ({self.mode})')
        if self.observer_stride > 1:
            every = ('; ~/diagnostics every step (a worst_case attack reads its v_hat)'
                     if self.diagnostics_first else '')
            self.get_logger().info(
                f'~/weights, ~/reference and ~/diagnostics every {self.observer_stride} steps '
                f'(state_publish_rate {self.state_publish_rate:g} Hz){every}')
        if self.watchdog.enabled:
            # armed by the first state: before it, the plant has not started, nothing is stale
            self.loop_timer(self.period, self.check_stale)
        if self.lockstep:
            self._waiting_since = time.monotonic()
            self.create_timer(1.0, self.check_peers)

    def check_peers(self):
        """
        Report a state that nothing publishes any more (lockstep).

        Lockstep: report a state that nothing publishes any more (the plant or attacker died:
        the controller would wait for it for ever, silently).
        """
        if self.done:
            return
        waiting = time.monotonic() - max(self._waiting_since, self._last_state_at) >= PEER_GRACE
        self.report_unpublished([self.state_topic] if waiting else [], f'step {self.next_state}')

    def check_stale(self):
        if self.done:
            return
        now = self.loop_now()
        silent, started = self.watchdog.check(now)
        if not silent:
            return
        self.count_safety('stale_periods')
        if started:
            self.count_safety('stale_events')
            self.report_status('WARN', f'no new state on {self.state_topic} for '
                               f'{self.stale_timeout:g} s (stale_timeout): learning frozen, '
                               + ('commanding zero effort' if self.on_stale == 'zero' else
                                  'no command (the plant holds the last one)'))
        age = now - self.watchdog.last
        key = 'stale'
        if started or now - self._warned.get(key, -1e9) >= 5.0:
            self._warned[key] = now
            self.get_logger().warning(
                f'stale state: nothing new on {self.state_topic} for {age:.2f} s (last step '
                f'{self.last_state}); ' + ('publishing zero effort' if self.on_stale == 'zero'
                                           else 'holding (publishing nothing)'))
        if self.on_stale == 'zero':
            self.send(self.command_pub, messages.effort_cdr(np.zeros(self.m)))

    def on_state(self, msg):
        accepted = self.accept_state(msg)
        if accepted is None:
            return
        step, x, _ = accepted
        if self.watchdog.feed(self.loop_now()):
            text = f'fresh state on {self.state_topic} again at step {step}: resuming'
            self.get_logger().info(text)
            self.report_status('OK', text)
        if step >= self.steps:
            self.end(step)
            return
        self.when_links_ready([(self.command_pub, self.state_topic)],
                              lambda: self.compute(step, x))

    def compute(self, step, x):
        out = self.controller.step(step, x)
        effort = self.check_safety(step, out)

        # the command first: the plant waits for it; the rest only goes to observers, and is
        # encoded after it (but a worst_case attacker needs step k's diagnostics with step k's
        # command: in realtime it acts on the command as it comes, so there they go first)
        def send_diagnostics(live):
            sections = messages.diagnostics_sections(out, effort, live)
            if not self.lockstep:
                sections.append(time_origin_section(self.time_origin_ns))
            self.send(self.diag_pub, messages.sectioned_cdr(sections))

        observed = step >= self.next_observed
        if observed:
            self.next_observed = step + self.observer_stride
        live = None
        if self.diagnostics_first:
            live = self.watch_convergence(out, x)
            send_diagnostics(live)
        self.send(self.command_pub, messages.effort_cdr(effort, step))
        if live is None:
            # every step, observed or not: the excitation window counts them all
            live = self.watch_convergence(out, x)
        if not observed:
            return
        if not self.diagnostics_first:
            send_diagnostics(live)
        self.send(self.weights_pub, messages.sectioned_cdr(
            messages.weights_sections(step, out.critic, out.actor, out.adversary)))
        self.send(self.reference_pub, messages.joint_state_cdr(self.joints, out.reference, step,
                                                               self.period))
        if self.detection is not None:
            self.detection.publish()

    def watch_convergence(self, out, x):
        """
        Return the live convergence sections of this step, reporting their warnings.

        The live convergence sections of this step; their warnings, once a run each, logged
        and WARN on /diagnostics (core.live_convergence).
        """
        live, warnings = self.convergence.update(out, x)
        for text in warnings:
            self.get_logger().warning(text)
            self.report_status('WARN', text, topic='convergence')
        return live

    def check_safety(self, step, out):
        """Count and report what the guards did at this step; returns the effort to command."""
        effort = out.effort
        if not np.all(np.isfinite(effort)):
            # a huge state can overflow the policy: command zero, as a controller that fails is
            # deactivated in ros2_control (and its effort interface written to zero)
            self.count_safety('non_finite_efforts')
            text = (f'the effort of step {step} is non-finite ({np.asarray(effort).tolist()}): '
                    f'commanding zero instead')
            if self.warn_throttled('non_finite', text):
                self.report_status('ERROR', text)
            effort = np.zeros(self.m)
        if out.saturated:
            self.count_safety('saturated_steps')
            self.warn_throttled('saturated', f'effort clipped to the effort limit '
                                f'{self.controller.effort_limit:g} at step {step} '
                                f"[{self._safety['saturated_steps']} step(s) so far]")
        events = self.controller.guard.events
        if events != self.guard_seen:
            self.count_safety('guard_events', total=events)
            text = (f'weight guard acted in the update of step {step}: {events - self.guard_seen} '
                    f'intervention(s) (max_weight_norm '
                    f'{self.controller.guard.max_norm:g}; {events} so far)')
            self.guard_seen = events
            if self.warn_throttled('guard', text):
                self.report_status('WARN', text)
        return effort

    def end(self, step):
        c = self.controller
        self._status_step = step
        self.send(self.weights_pub, messages.sectioned_cdr(
            messages.weights_sections(step, c.critic, c.actor, c.adversary,
                                      guard_events=c.guard.events)))
        self.get_logger().info(f'done at step {step}; weight guard events: {c.guard.events}')
        self.command_zero('the run is done')
        self.finish()


def main(args=None):
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    console_main(ControllerNode)
