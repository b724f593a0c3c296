"""
``replay`` node: republish a run's MCAP log onto its ROS topics with the recorded timing.

The raw CDR bytes of each message are published as recorded (rclpy publishes serialized bytes
unchanged), on a publisher of the recorded type whose QoS follows the recorded
``offered_qos_profiles`` (reliability and durability; depth 100). Message ``i`` goes out
``(log_time_i - log_time_0) / rate`` seconds after the start.

Parameters: ``input`` (the MCAP file, required), ``rate`` (playback speed factor, default 1),
``topics`` (only these; default all), ``loop`` (start again at the end), and the common
``wait_for_subscribers`` / ``discovery_timeout`` (keys: the recorded topic names). The node exits
0 at the end of the log (never, with ``loop``). What it replays, and how, is the ``replay``
verb's (:mod:`.player`: :func:`~.player.load_recording`, which skips
a topic that is not CDR of one installed type with a warning, and
:class:`~.player.Player`, whose ``--loop`` pass starts one typical spacing after the last
message).
"""
from __future__ import annotations

import time

from mcap.exceptions import McapError

from .base import SuiteNode
from .parameters import ConfigError
from .player import load_recording, Player, recording_warnings
from .process import console_main, run_node
from ..protocol.serialization import get_message_class


class ReplayNode(SuiteNode):
    node_name = 'replay'
    needs_scenario = False

    def __init__(self):
        super().__init__(self.node_name)
        self.input = self.declare('input')
        self.rate = self.declare('rate')
        wanted = self.declare('topics')
        self.loop = self.declare('loop')
        if not self.input:
            raise ConfigError("parameter 'input' (the MCAP file) is required")
        try:
            recording = load_recording(self.input, wanted or None)
        except (OSError, McapError, ValueError) as exc:
            raise ConfigError(f'cannot replay {self.input}: {exc}') from None
        for line in recording_warnings(recording):
            self.get_logger().warning(line)
        self.recording = recording
        self.pubs = {topic: self.data_publisher(get_message_class(recording.types[topic]),
                                                topic, recording.qos(topic))
                     for topic in recording.topics}
        self.player = Player(recording.records,
                             lambda topic, data: self.send(self.pubs[topic], data),
                             self.rate, self.loop)
        self.start_when_matched(self.begin)

    def begin(self):
        self.get_logger().info(f'replaying {len(self.recording.records)} messages from '
                               f'{self.input} at {self.rate}x')
        self.player.start(time.monotonic())
        self.create_timer(0.001, self.tick)

    def tick(self):
        if self.done:
            return
        if not self.player.publish_due(time.monotonic()):
            self.get_logger().info(f'done: {self.player.sent} messages')
            self.finish()


def main(args=None):
    return run_node(ReplayNode, args)


if __name__ == '__main__':
    console_main(ReplayNode)
