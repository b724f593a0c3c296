"""
``attacker`` node: a man in the middle on the control links, :class:`core.attacks.AttackChain`.

It enters by remapping the controller only (``joint_states:=/attacker/joint_states``,
``effort_controller/commands:=/controller/commands``); the plant keeps ros2_control's names.

subscribes  ``joint_states`` (true state), ``controller/commands`` (the controller's effort),
            ``controller/diagnostics`` (its v_hat, for ``worst_case``; only with
            ``use_diagnostics``)
publishes   ``~/joint_states`` (tampered state), ``effort_controller/commands`` (tampered
            effort), ``plant/adversarial_input`` (v of eq. 1), ``~/injected`` (what it did)

On the state of step k: sensor chain -> ``~/joint_states`` (the message as received, stamp,
other joints and effort field included, with the driven joints tampered with; a DoS drop
re-sends the previous value). On the command of step k (and, with ``use_diagnostics``, the
diagnostics of step k, whose v_hat is the attacks' context): actuator chain ->
``effort_controller/commands``, beta chain on zeros(p) -> ``plant/adversarial_input``, then
``~/injected``. These are the calls
:func:`core.simulation.run_step` makes, in its order, on the same seeded objects, so a lockstep
run reproduces ``simulate``. The final state (step N) is forwarded untouched and the node exits;
in realtime it goes on forwarding until the controller's last command (an untagged zero, its
step count may start a state after this node's), forwards that and exits, commanding zero
itself when none comes within ``max(2 s, 10 T)`` or when stopped by a signal. Realtime, an
untagged command (the controller's zero while stale) goes through the chains at once.
"""
from __future__ import annotations

import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .base import CommandingNode, PEER_GRACE
from .process import console_main, run_node
from ..core.attacks import first_step_at
from ..protocol import messages
from ..protocol.robot_wire import forward_joint_state_cdr


#: realtime: steps by which the v_hat used may trail the command before the attacker warns
V_HAT_LAG = 5


class AttackerNode(CommandingNode):
    node_name = 'attacker'

    def __init__(self):
        super().__init__(self.node_name)
        self.chains = self.comp.attacks
        worst = any(a['type'] == 'worst_case' for a in self.scenario['attack'])
        self.use_diagnostics = self.declare('use_diagnostics', worst)
        if worst and not self.use_diagnostics:
            self.get_logger().warning(
                'worst_case attack without use_diagnostics: it injects nothing')
        duration = self.scenario['timing']['duration']
        for i, attack in enumerate(self.scenario['attack']):
            # core.scenario rejects impossible windows (stop <= start, replay windows); a window
            # that opens after the run ends is legal (a shortened run) but worth a word
            if first_step_at(attack['start'], self.period) >= self.steps:
                self.get_logger().warning(
                    f"attack.{i} ({attack['type']} on {attack['link']}) never acts: it starts at "
                    f"{attack['start']:g} s, the run ends at {duration:g} s")
        self.next_state = 0
        self.last_state = None
        self.next_command = 0
        self.last_command = None
        self.ended_at = None      # realtime: when the state of step N was forwarded
        # realtime: how long after its step N this node waits for the controller's last command
        self.end_grace = max(2.0, 10 * self.period)
        self._moved_at = time.monotonic()     # last step forwarded (check_peers)
        self.sensor = {}          # step -> (true, out)
        self.commands = {}        # step -> effort
        self.v_hat = {}           # step -> v_hat
        self.state_pub = self.data_publisher(JointState, '~/joint_states')
        self.command_pub = self.data_publisher(Float64MultiArray, 'effort_controller/commands')
        self.adv_pub = self.data_publisher(Float64MultiArray, 'plant/adversarial_input')
        self.injected_pub = self.data_publisher(Float64MultiArray, '~/injected')
        self.state_topic = self.resolve_topic_name('joint_states')
        self.command_topic = self.resolve_topic_name('controller/commands')
        self.diag_topic = self.resolve_topic_name('controller/diagnostics')
        self.loop_subscription(Float64MultiArray, 'controller/commands', self.on_command)
        if self.use_diagnostics:
            self.loop_subscription(
                Float64MultiArray, 'controller/diagnostics', self.on_diagnostics)
        self.start_when_matched(self.subscribe)

    def default_wait_for(self):
        return ['~/joint_states=1', 'effort_controller/commands=1']

    def subscribe(self):
        self.loop_subscription(JointState, 'joint_states', self.on_state)
        if self.lockstep:
            self._moved_at = time.monotonic()
            self.create_timer(1.0, self.check_peers)
        links = sorted({a['link'] for a in self.scenario['attack']})
        self.get_logger().info(f"{len(self.scenario['attack'])} attack(s) on "
                               f"{', '.join(links) or 'nothing'} "
                               f'({self.mode})')

    def check_peers(self):
        """
        Report, in lockstep, a waited-for link that nothing publishes any more.

        Lockstep: report the link this step waits for when nothing publishes it any more
        (the plant or the controller died): the man in the middle would wait silently too.
        """
        if self.done:
            return
        stalled = time.monotonic() - max(self._moved_at, self._last_state_at) >= PEER_GRACE
        waiting_command = self.last_state is not None and self.next_command <= self.last_state
        topic = self.command_topic if waiting_command else self.state_topic
        step = self.next_command if waiting_command else self.next_state
        self.report_unpublished([topic] if stalled else [], f'step {step}')
        self.report_joiners([self.command_topic], step, armed=waiting_command and step > 0)

    # ------------------------------------------------------------------ sensor link
    def on_state(self, msg):
        if self.ended_at is not None:
            self.forward_past_end(msg)
            return
        accepted = self.accept_state(msg)
        if accepted is None:
            return
        step, x, effort = accepted
        if step >= self.steps:
            self.send(self.state_pub, forward_joint_state_cdr(msg, self.joints, x))
            if self.lockstep:
                self.end(step)
                return
            # realtime: the controller counts its steps from the first state it took, which
            # may be a later one than this node's (its first forwarded state lost to a late
            # match): states go on untouched until its last word, its zero command
            self.ended_at = time.monotonic()
            self.get_logger().info(f"step {step} forwarded: waiting for the controller's last "
                                   f'command (at most {self.end_grace:g} s)')
            self.create_timer(0.1, self.check_end)
            return
        out = self.chains['sensor'].apply(step, x)
        self.sensor[step] = (x, out)
        # the message as received (a robot's other joints, stamp, effort), the driven joints
        # tampered with
        tampered = forward_joint_state_cdr(msg, self.joints, out)
        self.when_links_ready([(self.state_pub, self.command_topic)],
                              lambda: self.send(self.state_pub, tampered))

    def forward_past_end(self, msg):
        """Realtime, past this node's step N: the state as received."""
        try:
            _, x, _ = messages.parse_joint_state(msg, self.joints, self.n, self.period)
        except messages.Rejected as exc:
            self.reject(self.state_topic, exc)
            return
        self.send(self.state_pub, forward_joint_state_cdr(msg, self.joints, x))

    def check_end(self):
        if not self.done and time.monotonic() - self.ended_at > self.end_grace:
            self.end(self.last_state, f'no last command within {self.end_grace:g} s')

    def end(self, step, why='the run is done'):
        self.get_logger().info(f'done at step {step}; DoS drops: '
                               + ', '.join(f'{link} {c.dropped}'
                                           for link, c in self.chains.items()))
        self.command_zero(why)
        self.finish()

    # ------------------------------------------------------------------ actuator and beta links
    def on_command(self, msg):
        if self.done:
            return
        try:
            step, effort = messages.parse_effort(msg, self.m)
        except messages.Rejected as exc:
            self.reject(self.command_topic, exc)
            return
        if not self.lockstep and self.last_state is None:
            # realtime, before any state: a command of step 10**6 accepted now would make every
            # real one stale for the rest of the run
            self.reject(self.command_topic, messages.Rejected(
                'future', 'layout.dim[0].label', 'no state has been forwarded yet'))
            return
        if step is None and not self.lockstep:
            # realtime, untagged: the controller's zero (stale state, shutdown) or another
            # controller's command; it acts now, on the latest state's step, whatever was sent
            self.process_untagged(self.last_state, effort)
            if self.ended_at is not None:       # the controller's last word after its step N
                self.get_logger().info(f"done at step {self.last_state}; the controller's last "
                                       'command forwarded')
                self.finish()
            return
        if step is None:                      # an untagged command belongs to the latest state
            step = self.last_state if self.last_state is not None else 0
        expected = self.next_command if self.lockstep else self.last_state
        if step in self.commands:
            self.reject(self.command_topic, messages.Rejected(
                'duplicate', 'layout.dim[0].label', f'step {step} already has a command'))
            return
        if not self.gate_step(self.command_topic, step, expected, self.last_command):
            return
        self.commands[step] = effort
        self.process(step)

    def on_diagnostics(self, msg):
        if self.done:
            return
        try:
            sections = messages.parse_diagnostics(msg)
            step = messages.section_step(sections)
            v_hat = sections['v_hat']
            if v_hat.size != self.p:
                raise messages.Rejected('wrong_size', 'data[v_hat]',
                                        f'expected {self.p} value(s), got {v_hat.size}')
        except messages.Rejected as exc:
            self.reject(self.diag_topic, exc)
            return
        if step in self.v_hat or step == self.last_command:
            self.reject(self.diag_topic, messages.Rejected('duplicate', 'data[step]',
                                                           f'step {step} already has diagnostics'))
            return
        if step < 0 or (self.last_command is not None and step < self.last_command):
            self.reject(self.diag_topic, messages.Rejected(
                'stale', 'data[step]', f"step {step} is older than the last command's, "
                f'{self.last_command}' if step >= 0 else f'step {step} is before step 0'))
            return
        if self.last_state is None or step > self.last_state:
            # the controller answers states this node forwarded: diagnostics of a later step are
            # forged (one far ahead would stay the realtime worst_case's v_hat for good; in
            # lockstep a flood of them would grow the buffer without bound)
            self.reject(self.diag_topic, messages.Rejected(
                'future', 'data[step]', f'step {step} is beyond the last state forwarded, '
                f'{self.last_state}'))
            return
        self.v_hat[step] = v_hat
        if not self.lockstep:
            # realtime: the latest v_hat is the context; keep only that one
            for old in [s for s in self.v_hat if s < step]:
                del self.v_hat[old]
        self.process(step)

    def process_untagged(self, step, u):
        """
        Pass an untagged command through the chains and forward it untagged, in realtime.

        Realtime: an untagged command through the actuator and beta chains at ``step``,
        forwarded untagged (it counts no step: the tagged ones of ``step`` still go through).
        """
        latest = self.v_hat[max(self.v_hat)] if self.use_diagnostics and self.v_hat else None
        context = {'v_hat': latest}
        effort = self.chains['actuator'].apply(step, u, context)
        v = self.chains['beta'].apply(step, np.zeros(self.p), context)
        self.send(self.command_pub, messages.effort_cdr(effort))
        self.send(self.adv_pub, messages.effort_cdr(v))

    def process(self, step):
        if step not in self.commands:
            return
        if self.use_diagnostics and self.lockstep and step not in self.v_hat:
            return
        if self.lockstep and step != self.next_command:
            return
        u = self.commands.pop(step)
        if self.use_diagnostics:
            latest = self.v_hat.pop(step, None) if self.lockstep else \
                (self.v_hat[max(self.v_hat)] if self.v_hat else None)
            if not self.lockstep and self.v_hat and step - max(self.v_hat) > V_HAT_LAG:
                # the controller sends its diagnostics every step only for a worst_case
                # scenario of its own (its state_publish_rate otherwise): say it, not just weaken
                self.warn_throttled('v_hat_lag', f'the latest v_hat is of step {max(self.v_hat)}, '
                                    f'{step - max(self.v_hat)} steps before the command of step '
                                    f"{step}: the controller's diagnostics come decimated", 5.0)
        else:
            latest = None
        context = {'v_hat': latest}
        effort = self.chains['actuator'].apply(step, u, context)
        v = self.chains['beta'].apply(step, np.zeros(self.p), context)
        self.last_command, self.next_command = step, step + 1
        self._moved_at = time.monotonic()
        x, measured = self.sensor.pop(step, (np.full(self.n, np.nan), np.full(self.n, np.nan)))
        for old in [s for s in self.sensor if s < step]:
            del self.sensor[old]
        injected = messages.sectioned_cdr(
            messages.injected_from_chains(step, self.chains, x, measured, u, effort, v))

        def publish():
            self.send(self.command_pub, messages.effort_cdr(effort, step))
            self.send(self.adv_pub, messages.effort_cdr(v, step))
            self.send(self.injected_pub, injected)

        self.when_links_ready([(self.command_pub, self.state_topic),
                               (self.adv_pub, self.state_topic)],
                              publish)


def main(args=None):
    return run_node(AttackerNode, args)


if __name__ == '__main__':
    console_main(AttackerNode)
