"""``replay`` node: republish a run's MCAP log onto its ROS topics with the recorded timing.

The raw CDR bytes of each message are published as recorded (rclpy publishes serialized bytes
unchanged), on a publisher of the recorded type whose QoS follows the recorded
``offered_qos_profiles`` (reliability and durability; depth 100). Message ``i`` goes out
``(log_time_i - log_time_0) / rate`` seconds after the start.

Parameters: ``input`` (the MCAP file, required), ``rate`` (playback speed factor, default 1),
``topics`` (only these; default all), ``loop`` (start again at the end), and the common
``wait_for_subscribers`` / ``discovery_timeout`` (keys: the recorded topic names). The node exits
0 at the end of the log (never, with ``loop``).
"""
from __future__ import annotations

import time

import yaml
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .common import ConfigError, SuiteNode, console_main, run_node


def qos_from_offered(text):
    """A subscriber-compatible publisher QoS from rosbag2 ``offered_qos_profiles`` YAML."""
    reliable, latched = True, False
    try:
        profiles = yaml.safe_load(text or "") or []
    except yaml.YAMLError:
        profiles = []
    if isinstance(profiles, list) and profiles:
        first = profiles[0] if isinstance(profiles[0], dict) else {}
        reliable = str(first.get("reliability", "reliable")) in ("reliable", "1")
        latched = str(first.get("durability", "volatile")) in ("transient_local", "1")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 100,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class ReplayNode(SuiteNode):
    node_name = "replay"
    needs_scenario = False

    def __init__(self):
        super().__init__(self.node_name)
        from mcap.exceptions import McapError

        from ..io.mcap_log import get_message_class, replay_records
        self.input = self.param("input", "", "MCAP file to replay")
        self.rate = self.param("rate", 1.0, "playback speed factor", floating=(1e-3, 1e6))
        wanted = self.param("topics", [], "topics to replay (empty: all)",
                            type_=Parameter.Type.STRING_ARRAY)
        self.loop = self.param("loop", False, "start again at the end of the log")
        if not self.input:
            raise ConfigError("parameter 'input' (the MCAP file) is required")
        try:
            types, meta, records = replay_records(self.input, wanted or None)
        except (OSError, McapError) as exc:
            raise ConfigError(f"cannot read {self.input}: {exc}") from None
        if not records:
            raise ConfigError(f"{self.input}: no messages{' on ' + ', '.join(wanted) if wanted else ''}")
        self.records = records
        self.pubs = {}
        for topic in sorted({t for _, t, _ in records}):
            qos = qos_from_offered(meta.get(topic, {}).get("offered_qos_profiles"))
            self.pubs[topic] = self.data_publisher(get_message_class(types[topic]), topic, qos)
        self.index = 0
        self.t0 = None
        self.start_when_matched(self.begin)

    def begin(self):
        self.get_logger().info(f"replaying {len(self.records)} messages from {self.input} "
                               f"at {self.rate}x")
        self.t0 = time.monotonic()
        self.create_timer(0.001, self.tick)

    def tick(self):
        if self.done or self.t0 is None:
            return
        base = self.records[0][0]
        elapsed = (time.monotonic() - self.t0) * self.rate
        while self.index < len(self.records):
            stamp, topic, data = self.records[self.index]
            if (stamp - base) * 1e-9 > elapsed:
                return
            self.send(self.pubs[topic], data)
            self.index += 1
        if self.loop:
            self.index, self.t0 = 0, time.monotonic()
        else:
            self.get_logger().info(f"done: {self.index} messages")
            self.finish()


def main(args=None):
    return run_node(ReplayNode, args)


if __name__ == "__main__":
    console_main(ReplayNode)
