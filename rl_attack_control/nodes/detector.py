"""
The ``detector`` node: the scenario's detectors as an observer of the controller's links.

The scenario's detectors (SPEC §8, :class:`core.detection.Monitor`) as an observer on the
controller's side of the links.

Remapped like the controller (``joint_states:=/attacker/joint_states``,
``effort_controller/commands:=/controller/commands`` when an attacker sits in between), it
subscribes to the states the controller receives and the commands it sends (tagged
``step:<k>``; an untagged command, a stale realtime controller's zero effort, carries no step
and is ignored) and publishes ``~/detection`` after each state (sections of
:func:`core.detection.detection_sections`; ``response`` is 0: an observer does not respond), with
an ERROR ``detector: detection`` status on ``/diagnostics`` when an alarm starts
(:mod:`.detection`), counted as ``alarm_onsets`` on ``~/safety``. The watermark of each step is
the controller's, regenerated from the scenario's seed.

Lockstep: step k is observed once state k and the command of step k - 1 are in (the two
topics' messages may arrive in either order), so it computes exactly what the controller's own
monitor computes, and ``simulate``. Realtime: a step whose command never came is skipped (the
next residual needs it). It exits 0 on the state of step N, as the controller does.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .base import SuiteNode
from .detection import DetectionReporter
from .parameters import ConfigError
from .process import console_main, run_node
from ..core.detection import Monitor
from ..protocol import messages

SAFETY_KINDS = ('alarm_onsets',)        # steps that start an alarm


class DetectorNode(SuiteNode):
    node_name = 'detector'

    def __init__(self):
        super().__init__(self.node_name)
        spec = self.scenario.get('detection')
        if spec is None:
            raise ConfigError('the scenario has no detection block (SPEC §8): nothing to detect')
        c = self.scenario['controller']
        self.monitor = Monitor(spec, self.comp.plant, self.period, self.comp.substeps,
                               c.get('effort_limit') or None, self.scenario['seed'])
        self.declare_safety(SAFETY_KINDS)      # ~/safety, and /diagnostics
        self.reporter = DetectionReporter(self, self.monitor)
        self.states = {}          # step -> state received, not yet observed
        self.commands = {}        # step -> command sent, not yet taken
        self.k = 0                # the step being processed
        self.observed = False     # whether step k's state was observed
        self.next_state = 0
        self.last_state = None
        self.state_topic = self.resolve_topic_name('joint_states')
        self.command_topic = self.resolve_topic_name('effort_controller/commands')
        # subscribed once ~/detection has its wait_for_subscribers: a run waiting for this
        # observer on its links starts only when what it says can be heard
        self.start_when_matched(self.subscribe)

    def subscribe(self):
        self.loop_subscription(JointState, 'joint_states', self.on_state)
        self.loop_subscription(Float64MultiArray, 'effort_controller/commands', self.on_command)
        self.get_logger().info(f'observing {self.state_topic} and {self.command_topic} '
                               f'({self.mode}; detectors {", ".join(self.monitor.names)})')

    def on_state(self, msg):
        accepted = self.accept_state(msg)
        if accepted is None:
            return
        step, x, _ = accepted
        self.states[step] = x
        self.process()

    def on_command(self, msg):
        if self.done:
            return
        try:
            step, values = messages.parse_effort(msg, self.m)
        except messages.Rejected as exc:
            self.reject(self.command_topic, exc)
            return
        if step is None or step < self.k or step >= self.steps:
            return
        self.commands[step] = values
        self.process()

    def process(self):
        monitor = self.monitor
        while not self.done:
            k = self.k
            if k >= self.steps:
                if k in self.states:
                    self.get_logger().info(f'done at step {k}')
                    self.finish()
                return
            if not self.observed:
                if k not in self.states:
                    later = [s for s in self.states if s > k]
                    if self.lockstep or not later:
                        return
                    self.k, self.observed = min(later), False      # realtime: skipped steps
                    continue
                self._status_step = k
                monitor.observe(k, self.states.pop(k))
                if self.reporter.publish():
                    self.count_safety('alarm_onsets')
                self.observed = True
            if k in self.commands:
                w = monitor.watermark.at(k) if monitor.watermark is not None else None
                monitor.commanded(k, self.commands.pop(k), w)
            elif self.lockstep or not any(s > k for s in self.states):
                return
            self.k, self.observed = k + 1, False
            for old in [s for s in self.commands if s < self.k]:
                del self.commands[old]


def main(args=None):
    return run_node(DetectorNode, args)


if __name__ == '__main__':
    console_main(DetectorNode)
