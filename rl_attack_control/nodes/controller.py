"""``controller`` node: the actor-critic-adversary learner, :class:`core.controller.Controller`.

Subscribes ``joint_states`` (the measured state; remapped to ``/attacker/joint_states`` when an
attacker sits in between). For each JointState of step k < N it runs ``Controller.step(k, x)``
and publishes, in this order, ``~/diagnostics`` (residual, u_hat, v_hat, ...), ``~/weights``
(the weights used at step k), ``~/reference`` (x_d(kT) as a JointState) and
``effort_controller/commands`` (remapped to ``/controller/commands`` under attack; plain data
tagged ``step:<k>``). On the JointState of step N (the plant's final state) it publishes
``~/weights`` of step N with the final weights and exits 0.

Lockstep: only the expected step is accepted (old, duplicate and future stamps are rejected and
counted); realtime: any step newer than the last one.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .. import messages
from .common import CONTROL_QOS, SuiteNode, console_main, run_node


class ControllerNode(SuiteNode):
    node_name = "controller"

    def __init__(self):
        super().__init__(self.node_name)
        self.controller = self.comp.controller
        self.next_step = 0
        self.last_step = None
        self.diag_pub = self.data_publisher(Float64MultiArray, "~/diagnostics")
        self.weights_pub = self.data_publisher(Float64MultiArray, "~/weights")
        self.reference_pub = self.data_publisher(JointState, "~/reference")
        self.command_pub = self.data_publisher(Float64MultiArray, "effort_controller/commands")
        self.state_topic = self.resolve_topic_name("joint_states")
        self.start_when_matched(self.subscribe)

    def default_wait_for(self):
        return ["effort_controller/commands=1"]

    def subscribe(self):
        self.create_subscription(JointState, "joint_states", self.on_state, CONTROL_QOS)
        self.get_logger().info(f"listening on {self.state_topic} ({self.mode})")

    def on_state(self, msg):
        if self.done:
            return
        try:
            step, x, _ = messages.parse_joint_state(msg, self.joints, self.n, self.period)
        except messages.Rejected as exc:
            self.reject(self.state_topic, exc)
            return
        expected = self.next_step if self.lockstep else self.steps
        if not self.gate_step(self.state_topic, step, expected, self.last_step):
            return
        self.last_step = step
        self.next_step = step + 1
        self._status_step = step
        if step >= self.steps:
            self.end(step)
            return
        self.when_links_ready([(self.command_pub, self.state_topic)], lambda: self.compute(step, x))

    def compute(self, step, x):
        out = self.controller.step(step, x)
        self.send(self.diag_pub, messages.diagnostics(out))
        self.send(self.weights_pub, messages.weights(step, out.critic, out.actor, out.adversary))
        self.send(self.reference_pub, messages.joint_state(self.joints, out.reference, step,
                                                           self.period))
        self.send(self.command_pub, messages.effort_array(out.effort, step))

    def end(self, step):
        c = self.controller
        self._status_step = step
        self.send(self.weights_pub, messages.weights(step, c.critic, c.actor, c.adversary))
        self.get_logger().info(f"done at step {step}; weight guard events: {c.guard.events}")
        self.finish()


def main(args=None):
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    console_main(ControllerNode)
