"""
``plant`` node: the plant of eq. (1), integrated by :class:`core.simulation.PlantSimulator`.

Publishes ``joint_states`` (true state, stamp k T), ``/clock`` (k T; lockstep only: realtime runs
on the wall clock, or under ``use_sim_time`` on another node's /clock), and at the end
``~/timing``; subscribes ``effort_controller/commands`` (m efforts, joint order) and
``plant/adversarial_input`` (p values of the beta(x) v channel).

Lockstep (default): the plant owns simulated time. It publishes /clock and joint_states of
step k, waits until it has step k's command (and, with ``expect_adversarial_input``, step k's
adversarial input), advances one period and publishes step k + 1. After N = duration / T
steps it publishes the final state (step N) and exits 0: every other node ends when it sees
the JointState of step N. Realtime: a wall-clock timer at 1/T advances the plant with the latest
command and adversarial input it has (held, zeros before the first).

Safety (parameters ``effort_limit``, ``command_timeout``, ``state_bound``; counts on ``~/safety``,
events on ``/diagnostics``, see :mod:`.diagnostics`):

- every effort the plant applies is clipped to ``[-effort_limit, effort_limit]`` (default: the
  scenario's ``controller.effort_limit``; 0 = no limit), as an actuator's torque limit; the
  JointState ``effort`` field reports the clipped value. Count ``saturated_steps``.
- realtime: when no valid command has arrived for ``command_timeout`` seconds (default 10 control
  periods; 0 = never) the plant applies zero effort — what ros2_control's effort controller
  writes when it stops — until the next valid command. Logged once per silence (and on
  recovery), counted as ``command_timeouts`` (silences) and ``zero_effort_steps`` (periods).
  The adversarial input is held (it is the attack's channel). Lockstep: the step waits (up to
  ``step_timeout``, exit 4).
- a state that leaves ``|x_i| <= state_bound`` (0 = no bound) or becomes non-finite stops the
  run: an ERROR log and an ERROR status on ``/diagnostics`` with the state, ``~/safety``
  ``state_bound_exceeded`` = 1 and ``~/timing``, then exit 5. The offending state is not
  published on ``joint_states`` (no node would accept it); the last published one is the
  last good state.

Recorder flow control (lockstep, ``recorder_window`` W, default 500 steps; 0 = off): the plant
does not publish step k while the recorder's latched ``recorder_progress_topic`` (default
``/recorder/progress``, see :mod:`.recorder`) says it has only the steps up to p < k - W: it
holds the step until the progress catches up (the highest progress seen counts: a forged lower
one cannot hold the loop; a progress whose ``steps`` or ``period`` section differs from this
run's is another scenario's and is ignored), so a starved or stopped recorder slows the loop
rather than losing messages (the publishers keep 1000 samples per topic for it). Without a
recorder, or once its progress publisher has left the graph (it exited), nothing waits. Holds are
counted (``recorder_holds``, ``recorder_hold_s`` in ``~/timing``); a hold longer than
``step_timeout`` is a stall (exit 4), the final step's included.

Timing (``~/timing``, sections step, steps_per_second, latency_p50_ms, latency_p99_ms,
latency_max_ms, deadline_misses, latency_samples, recorder_holds, recorder_hold_s, and
state_non_finite = 1 in a run stopped because the state of that step was non-finite): latency is
from publishing the state of step k to receiving the command of step k (wall clock, measured
here). A deadline miss is, in realtime, a period that ended without the command of its step (the
plant held an older one); in lockstep, a step whose command took longer than T to come back.
"""
from __future__ import annotations

import time

import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .base import PEER_GRACE, SuiteNode
from .process import console_main, EXIT_STALL, EXIT_UNSAFE, run_node
from ..core.safety import saturate, StateBound, Watchdog
from ..core.simulation import PlantSimulator
from ..protocol import messages
from ..protocol.qos import LATCHED_QOS

SAFETY_KINDS = ('saturated_steps', 'command_timeouts', 'zero_effort_steps', 'state_bound_exceeded')


class PlantNode(SuiteNode):
    node_name = 'plant'

    def __init__(self):
        super().__init__(self.node_name)
        self.expect_adv = self.declare('expect_adversarial_input')
        if self.scenario['attack'] and not self.expect_adv:
            # a launch file or params file that forgot the attacker runs the scenario unattacked
            # under its name: the log says actuator_bias, the numbers are the clean run's
            self.get_logger().warning(
                f"the scenario has {len(self.scenario['attack'])} attack(s) but "
                'expect_adversarial_input is false: no attacker in this run, so it is NOT under '
                'attack (start the attacker and set expect_adversarial_input:=true; launch: '
                'attacker:=true)')
        self.step_timeout = self.declare('step_timeout')
        limit = self.scenario['controller'].get('effort_limit')
        self.effort_limit = self.declare('effort_limit', float(limit or 0.0)) or None
        self.command_timeout = self.declare('command_timeout', 10.0 * self.period)
        self.state_bound = StateBound(self.declare('state_bound') or None)
        self.recorder_window = self.declare('recorder_window')
        self.progress_topic = self.declare('recorder_progress_topic')
        self.watchdog = Watchdog(self.command_timeout if not self.lockstep else None)
        self.declare_safety(SAFETY_KINDS)
        self.sim = PlantSimulator(self.comp.plant, self.comp.x0, self.period, self.comp.substeps,
                                  noise=self.comp.noise)
        self.k = 0
        self.u = np.zeros(self.m)             # held effort (realtime) / the step's (lockstep)
        self.v = np.zeros(self.p)
        self.pending_u = None
        self.pending_v = None
        self.last_u_step = None
        self.last_v_step = None
        self.last_applied = np.zeros(self.m)  # effort held over the period that just ended
        self.publish_wall = {}
        self.latencies = []
        self.deadline_misses = 0
        self.stopped_non_finite = False   # stop_unsafe: the state itself was non-finite
        self.started_wall = None
        self.waiting_since = None
        self.recorder_progress = None         # latest step of recorder_progress_topic
        self.held_since = None                # wall time the current step began to wait for it
        self.recorder_holds = 0
        self.recorder_hold_s = 0.0
        # lockstep, the plant owns time; realtime runs on the wall clock, which needs no /clock, or
        # under use_sim_time on another node's (Gazebo, a /clock publisher)
        self.owns_clock = self.lockstep
        if not self.owns_clock:
            if self.on_sim_time:
                self.get_logger().info('use_sim_time in realtime: the period runs on /clock, '
                                       'which this node does not publish')
            # a params file or launch file shared with lockstep may still wait for its readers
            self.wait_for.pop('/clock', None)
        self.clock_pub = self.data_publisher(Clock, '/clock') if self.owns_clock else None
        self.state_pub = self.data_publisher(JointState, 'joint_states')
        self.timing_pub = self.create_publisher(Float64MultiArray, '~/timing', LATCHED_QOS)
        self._final_pubs.append(self.timing_pub)
        self.loop_subscription(Float64MultiArray, 'effort_controller/commands', self.on_command)
        self.loop_subscription(Float64MultiArray, 'plant/adversarial_input', self.on_adversarial)
        self.command_topic = self.resolve_topic_name('effort_controller/commands')
        self.adv_topic = self.resolve_topic_name('plant/adversarial_input')
        links = [(self.state_pub, self.command_topic)]
        if self.expect_adv:
            links.append((self.state_pub, self.adv_topic))
        self.start_when_matched(self.start, links)
        if self.lockstep and self.step_timeout > 0:
            self.create_timer(min(1.0, self.step_timeout / 4), self.check_stall)
        if self.lockstep:
            self.create_timer(1.0, self.check_peers)
        if self.lockstep and self.recorder_window:
            self.progress_sub = self.create_subscription(
                Float64MultiArray, self.progress_topic, self.on_progress, LATCHED_QOS)
            self.create_timer(0.1, self.check_recorder)

    def default_wait_for(self):
        return ['joint_states=1']

    # ------------------------------------------------------------------ stepping
    def start(self):
        self.started_wall = time.monotonic()
        self.watchdog.arm(self.loop_now())
        limits = []
        if self.effort_limit is not None:
            limits.append(f'effort limit {self.effort_limit:g}')
        if self.watchdog.enabled:
            limits.append(f'command timeout {self.command_timeout:g} s')
        if self.state_bound.bound is not None:
            limits.append(f'state bound {self.state_bound.bound:g}')
        self.get_logger().info(f'{self.mode} run: {self.steps} steps of {self.period} s'
                               + (f" ({', '.join(limits)})" if limits else ''))
        self.publish_step()
        if not self.lockstep:
            self.loop_timer(self.period, self.on_tick)

    def recorder_behind(self):
        """
        Tell whether step k must wait for the recorder (module docstring).

        It must when the recorder has reported (only possible in lockstep with a window: the
        progress subscription exists then), it is more than recorder_window steps behind, and
        it is still there.
        """
        return (self.recorder_progress is not None
                and self.k - self.recorder_progress > self.recorder_window
                and self.progress_sub.get_publisher_count() > 0)   # matched: no graph lag

    def publish_step(self):
        if self.recorder_behind():
            if self.held_since is None:
                self.held_since = time.monotonic()
                self.recorder_holds += 1
            return
        if self.held_since is not None:
            self.recorder_hold_s += time.monotonic() - self.held_since
            self.held_since = None
        k = self.k
        self._status_step = k
        effort = self.last_applied if self.m == len(self.joints) else None
        # the sensor's reading: with plant.noise, measurement noise (core/noise.py)
        state = messages.joint_state_cdr(self.joints, self.sim.output(), k, self.period, effort)
        # the state first: it is what the loop waits for; /clock only goes to observers
        self.publish_wall[k] = time.monotonic()
        self.send(self.state_pub, state)
        if self.owns_clock:
            self.send(self.clock_pub, messages.clock_cdr(k, self.period))
        self.waiting_since = self.publish_wall[k]
        if k >= self.steps:
            self.end()

    def advance(self, u, v):
        wanted = u
        u, saturated = saturate(u, self.effort_limit)
        if saturated:
            self.count_safety('saturated_steps')
            self.warn_throttled('saturated', f'effort {np.asarray(wanted).tolist()} clipped to '
                                f'the effort limit {self.effort_limit:g} at step {self.k} '
                                f"[{self._safety['saturated_steps']} step(s) so far]")
        self.sim.advance(u, v)
        self.last_applied = np.array(u, dtype=float)
        self.k += 1
        problem = self.state_bound.violation(self.sim.state)
        if problem is not None:
            self.stop_unsafe(problem)
            return
        self.publish_step()

    def stop_unsafe(self, problem):
        """Handle the state of step k leaving the bound: report and end the run (exit 5)."""
        self._status_step = self.k
        self.stopped_non_finite = not np.all(np.isfinite(self.sim.state))
        self.count_safety('state_bound_exceeded')
        text = (f'stopping the run at step {self.k} (t = {self.k * self.period:g} s): {problem}; '
                f'the last published state is step {self.k - 1}')
        self.get_logger().error(text)
        self.report_status('ERROR', text, {'state': self.sim.state.tolist(),
                                           'effort': self.last_applied.tolist()})
        self.publish_timing()
        self.finish(EXIT_UNSAFE)

    def try_advance(self):
        if self.done or self.k >= self.steps or self.pending_u is None:
            return
        if self.expect_adv and self.pending_v is None:
            return
        elapsed = time.monotonic() - self.publish_wall[self.k]
        if elapsed > self.period:
            self.deadline_misses += 1
        u, v = self.pending_u, (self.pending_v if self.expect_adv else np.zeros(self.p))
        self.pending_u = self.pending_v = None
        self.advance(u, v)

    def on_tick(self):
        if self.done or self.k >= self.steps:
            return
        if self.last_u_step is None or self.last_u_step < self.k:
            self.deadline_misses += 1
        silent, started = self.watchdog.check(self.loop_now())
        if started:
            text = (f'no valid command on {self.command_topic} for {self.command_timeout:g} s '
                    f'(command_timeout): applying zero effort from step {self.k}')
            self.get_logger().warning(text)
            self.count_safety('command_timeouts')
            self.report_status('WARN', text)
        if silent:
            self.u = np.zeros(self.m)
            self.count_safety('zero_effort_steps')
        self.advance(self.u, self.v)

    def on_progress(self, msg):
        try:
            step, other = messages.parse_counters(msg)
        except messages.Rejected as exc:
            self.reject(self.progress_topic, exc)
            return
        steps, period = other.get('steps'), other.get('period')
        if (steps is not None and steps != self.steps) or \
                (period is not None and period != self.period):
            # a recorder of another scenario: its steps are not ours
            self.warn_throttled(f'progress {steps} {period}', f'ignoring {self.progress_topic}: '
                                f"a recorder of {steps if steps is None else f'{steps:g}'} steps "
                                f"of {period if period is None else f'{period:g}'} s, this run "
                                f'has {self.steps} of {self.period:g} s', every=10.0)
            return
        # the highest seen: the recorder's own only grows, and a stale or forged lower one
        # (another publisher on the topic) must not hold the loop
        if self.recorder_progress is None or step > self.recorder_progress:
            self.recorder_progress = step
        self.check_recorder()

    def check_recorder(self):
        """Publish a held step once the recorder caught up or left."""
        if self.held_since is not None and not self.done and not self.recorder_behind():
            self.publish_step()

    def check_peers(self):
        """
        Report, in lockstep, a step waiting for an input that nothing publishes any more.

        Lockstep: a step waiting PEER_GRACE s for an input that nothing publishes any more
        (the controller or attacker died) is reported, so that waiting is not silent.
        """
        if self.done:
            return
        topics = []
        if self.waiting_since is not None and self.held_since is None and self.k < self.steps \
                and time.monotonic() - self.waiting_since >= PEER_GRACE:
            topics = [self.command_topic] if self.pending_u is None else []
            if self.expect_adv and self.pending_v is None:
                topics.append(self.adv_topic)
        self.report_unpublished(topics, f'step {self.k}' + (
            f' (step_timeout {self.step_timeout:g} s)' if self.step_timeout
            else ' for ever (step_timeout 0)'))
        inputs = [self.command_topic] + ([self.adv_topic] if self.expect_adv else [])
        self.report_joiners(inputs, self.k, armed=0 < self.k < self.steps)

    def check_stall(self):
        if self.done or self.waiting_since is None:
            return
        if self.held_since is not None:             # the final step too can wait for it
            if time.monotonic() - self.held_since > self.step_timeout:
                self.get_logger().error(
                    f'lockstep stall: the recorder has been at step {self.recorder_progress} '
                    f'for {self.step_timeout} s; step {self.k} waits for it (recorder_window '
                    f'{self.recorder_window})')
                self.publish_timing()
                self.finish(EXIT_STALL)
            return
        if self.k >= self.steps:
            return
        if time.monotonic() - self.waiting_since > self.step_timeout:
            missing = []
            if self.pending_u is None:
                missing.append(self.command_topic)
            if self.expect_adv and self.pending_v is None:
                missing.append(self.adv_topic)
            self.get_logger().error(f"lockstep stall: no {' and '.join(missing)} "
                                    f'for step {self.k} after {self.step_timeout} s')
            self.publish_timing()
            self.finish(EXIT_STALL)

    # ------------------------------------------------------------------ inputs
    def _input(self, topic, msg, size, last_step):
        """Validate one input message; returns (step, values) or None if rejected."""
        try:
            step, values = messages.parse_effort(msg, size)
        except messages.Rejected as exc:
            self.reject(topic, exc)
            return None
        if self.started_wall is None or self.k >= self.steps:
            self.reject(topic, messages.Rejected(
                'future' if self.started_wall is None else 'stale',
                'data', 'no step is waiting for input'))
            return None
        if step is None:
            if not self.lockstep:
                return self.k, values          # untagged, realtime: the latest one wins
            step = self.k
        if self.lockstep:
            if self.k not in self.publish_wall:
                # held for the recorder: no node has seen state k, so no input can answer it
                self.reject(topic, messages.Rejected(
                    'future', 'layout.dim[0].label',
                    f'step {step}: state {self.k} is held for the recorder, not published yet'))
                return None
            pending = self.pending_u if topic == self.command_topic else self.pending_v
            if step == self.k and pending is not None:
                self.reject(topic, messages.Rejected('duplicate', 'layout.dim[0].label',
                                                     f'step {step} already has its input'))
                return None
            if not self.gate_step(topic, step, self.k, last_step):
                return None
        elif not self.gate_step(topic, step, self.k, last_step):
            return None
        return step, values

    def on_command(self, msg):
        got = self._input(self.command_topic, msg, self.m, self.last_u_step)
        if got is None:
            return
        step, values = got
        now = time.monotonic()
        sent = self.publish_wall.get(step)
        if sent is not None:
            self.latencies.append(now - sent)
        self.last_u_step = step
        if self.lockstep:
            self.pending_u = values
            self.try_advance()
        else:
            if self.watchdog.feed(self.loop_now()):
                text = f'commands resumed on {self.command_topic} at step {self.k}'
                self.get_logger().info(text)
                self.report_status('OK', text)
            self.u = values

    def on_adversarial(self, msg):
        got = self._input(self.adv_topic, msg, self.p, self.last_v_step)
        if got is None:
            return
        if not self.expect_adv:
            # no attacker in this run: lockstep applies v = 0 on every step, realtime alike
            self.reject(self.adv_topic, messages.Rejected(
                'unexpected', 'data', 'expect_adversarial_input is false (no attacker in this '
                'run): v = 0 is applied'))
            return
        step, values = got
        self.last_v_step = step
        if self.lockstep:
            self.pending_v = values
            self.try_advance()
        else:
            self.v = values

    # ------------------------------------------------------------------ end
    def timing(self):
        wall = time.monotonic() - self.started_wall if self.started_wall else 0.0
        lat = np.asarray(self.latencies, dtype=float) * 1e3
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: float('nan'))
        return {
            'steps_per_second': (self.k / wall) if wall > 0 else float('nan'),
            'latency_p50_ms': pct(50), 'latency_p99_ms': pct(99),
            'latency_max_ms': float(lat.max()) if lat.size else float('nan'),
            'deadline_misses': float(self.deadline_misses), 'latency_samples': float(lat.size),
            'recorder_holds': float(self.recorder_holds),
            'recorder_hold_s': self.recorder_hold_s + (          # with a hold still open
                time.monotonic() - self.held_since if self.held_since is not None else 0.0),
            # only in a run stopped because the state of the timing's step was non-finite: how
            # report (and run's metrics) know the run diverged, that state being never published
            **({'state_non_finite': 1.0} if self.stopped_non_finite else {}),
        }

    def publish_timing(self):
        t = self.timing()
        self.timing_pub.publish(messages.sectioned_array([('step', self.k)] + list(t.items())))
        return t

    def end(self):
        t = self.publish_timing()
        self.get_logger().info(
            f"done: {self.k} steps, {t['steps_per_second']:.1f} steps/s, latency p50 "
            f"{t['latency_p50_ms']:.2f} ms p99 {t['latency_p99_ms']:.2f} ms max "
            f"{t['latency_max_ms']:.2f} ms, {int(t['deadline_misses'])} deadline misses"
            + (f', held {self.recorder_holds} time(s) for the recorder '
               f'({self.recorder_hold_s:.2f} s)' if self.recorder_holds else ''))
        self.finish()

    def publish_stop_status(self):
        super().publish_stop_status()
        if self.started_wall is not None:
            self.publish_timing()


def main(args=None):
    return run_node(PlantNode, args)


if __name__ == '__main__':
    console_main(PlantNode)
