"""``recorder`` node: every topic of the run, as raw CDR, into one MCAP file (SPEC §3).

Raw subscriptions (``raw=True``: the bytes as received, never re-serialized) written with
:class:`rl_attack_control.io.mcap_log.McapRunWriter`; channel metadata carries the QoS profiles
the publishers offered (as rosbag2 does).

Parameters (besides the common ones; a scenario is optional here, it only goes into the MCAP
metadata and sets the time base):

``output``          MCAP path (default ``runs/recording_<UTC time>.mcap``)
``topics``          topics to record; empty = every topic discovered (minus ``exclude``),
                    re-scanned every ``discovery_period`` s, and the suite's own topics
                    (core.wire, the nodes' bookkeeping) subscribed from the start
``exclude``         topics never recorded (default /rosout, /parameter_events)
``expect_nodes``    nodes (e.g. /plant) whose ``~/sent_counts`` the recorder waits for: once each
                    has reported ``done`` and every data topic they report has been received as
                    many times as they sent it, the file is closed and the node exits 0; after
                    ``finish_timeout`` s with messages still missing it closes anyway and exits 1.
                    Empty: record until SIGINT/SIGTERM (exit 0 with a complete file)
``time_source``     ``sim``: log time = the step time a message carries (JointState stamp, the
                    ``step`` section or ``step:<k>`` tag, /clock), else the latest /clock;
                    ``wall``: receive time; ``auto`` (default): sim in lockstep with a scenario
``metadata``        YAML mapping ``name: {key: value}`` of extra MCAP metadata records

Counts received per topic are logged at the end and written as the ``recorder`` metadata record
(with the senders' counts and ``complete``).
"""
from __future__ import annotations

import datetime as _dt
import time

import yaml
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import __version__, messages
from ..core import wire
from .common import (EXIT_ERROR, EXIT_OK, ConfigError, SuiteNode, console_main, run_node)

F64 = "std_msgs/msg/Float64MultiArray"
JOINT_STATE = "sensor_msgs/msg/JointState"
CLOCK = "rosgraph_msgs/msg/Clock"
KNOWN_TYPES = {
    wire.JOINT_STATES: JOINT_STATE, wire.COMMANDS: F64, wire.ADVERSARIAL_INPUT: F64,
    wire.CLOCK: CLOCK, wire.REFERENCE: JOINT_STATE, wire.WEIGHTS: F64, wire.DIAGNOSTICS: F64,
    wire.TAMPERED_JOINT_STATES: JOINT_STATE, wire.CONTROLLER_COMMANDS: F64, wire.INJECTED: F64,
}
BOOKKEEPING = ("/sent_counts", "/rejected", "/timing")   # suffixes of latched node topics


def is_bookkeeping(topic):
    return topic.endswith(BOOKKEEPING)


def known_type(topic):
    if topic in KNOWN_TYPES:
        return KNOWN_TYPES[topic]
    if is_bookkeeping(topic):
        return F64
    return None


class RecorderNode(SuiteNode):
    node_name = "recorder"
    needs_scenario = False

    def __init__(self):
        super().__init__(self.node_name)
        from ..io.mcap_log import McapRunWriter, get_message_class
        self._get_class = get_message_class
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        self.output = self.param("output", f"runs/recording_{stamp}.mcap", "MCAP file to write")
        self.topics_param = self.param("topics", [], "topics to record (empty: all discovered)",
                                       type_=Parameter.Type.STRING_ARRAY)
        self.exclude = set(self.param("exclude", ["/rosout", "/parameter_events"],
                                      "topics never recorded", type_=Parameter.Type.STRING_ARRAY))
        self.expect_nodes = [n if n.startswith("/") else "/" + n for n in self.param(
            "expect_nodes", [], "nodes whose ~/sent_counts end the recording",
            type_=Parameter.Type.STRING_ARRAY)]
        self.finish_timeout = self.param("finish_timeout", 10.0, "seconds to wait for missing "
                                         "messages once every expected node is done",
                                         floating=(0.0, 3600.0))
        self.discovery_period = self.param("discovery_period", 0.5, "seconds between topic scans "
                                           "when recording all topics", floating=(0.01, 60.0))
        time_source = self.param("time_source", "auto", "log time: sim | wall | auto",
                                 constraints="sim | wall | auto")
        extra = self.param("metadata", "", "YAML mapping of extra MCAP metadata records")
        if time_source not in ("sim", "wall", "auto"):
            raise ConfigError(f"time_source: expected sim, wall or auto, got {time_source!r}")
        if time_source == "auto":
            time_source = "sim" if (self.period is not None and self.lockstep) else "wall"
        if time_source == "sim" and self.period is None:
            raise ConfigError("time_source sim needs a scenario (its control period)")
        self.sim_time = time_source == "sim"
        metadata = {}
        if extra:
            try:
                loaded = yaml.safe_load(extra) or {}
            except yaml.YAMLError as exc:
                raise ConfigError(f"metadata is not valid YAML: {exc}") from None
            if not isinstance(loaded, dict) or not all(isinstance(v, dict) for v in loaded.values()):
                raise ConfigError("metadata: expected a mapping of name -> {key: value}")
            metadata = {str(k): {str(a): str(b) for a, b in v.items()} for k, v in loaded.items()}
        if self.scenario is not None:
            metadata.setdefault("scenario", {})
            metadata["scenario"].update({"name": self.scenario["name"],
                                         "yaml": yaml.safe_dump(self.scenario, sort_keys=False)})
        info = metadata.setdefault("rl_attack_control", {})
        info.update({"recorder": self.get_fully_qualified_name(), "version": __version__,
                     "mode": self.mode, "time_source": time_source})
        self.writer = McapRunWriter(self.output, metadata=metadata)
        self.received = {}
        self.types = {}
        self.subs = {}
        self.last_clock_ns = 0
        self.sent = {}            # node -> {topic: count}
        self.node_done = {}
        self.all_done_at = None
        own = self.get_fully_qualified_name().rstrip("/")
        self.exclude |= {f"{own}/sent_counts", f"{own}/rejected"}
        for topic in self.topics_param:
            self.add(topic, known_type(topic))
        if not self.topics_param:
            # every topic: the suite's own are subscribed at once (their types are known), so
            # that nothing of a run is missed while the graph is still being discovered
            for topic in list(KNOWN_TYPES) + ["/plant/timing"] + [
                    f"/{n}/{t}" for n in ("plant", "controller", "attacker")
                    for t in ("sent_counts", "rejected")]:
                self.add(topic, known_type(topic))
            self.create_timer(self.discovery_period, self.discover)
            self.discover()
        else:
            missing = [t for t in self.topics_param if t not in self.subs]
            if missing:
                self.create_timer(self.discovery_period, self.discover)
        for node in self.expect_nodes:
            topic = node.rstrip("/") + "/sent_counts"
            if topic not in self.subs:
                self.add(topic, F64)
        self.create_timer(0.1, self.check_complete)
        self.get_logger().info(f"recording to {self.output} ({'sim' if self.sim_time else 'wall'} time)")

    # ------------------------------------------------------------------ subscriptions
    def qos_for(self, topic):
        if is_bookkeeping(topic):
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        infos = self.get_publishers_info_by_topic(topic)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE if reliable
                          else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)

    def add(self, topic, type_name):
        if topic in self.subs or topic in self.exclude:
            return
        if type_name is None:
            return                       # type not known yet: discover() retries
        try:
            cls = self._get_class(type_name)
        except LookupError as exc:
            self.get_logger().warning(f"not recording {topic}: {exc}", throttle_duration_sec=10.0)
            return
        self.types[topic] = type_name
        self.received.setdefault(topic, 0)

        def callback(data, info, topic=topic):
            self.on_message(topic, data, info)

        self.subs[topic] = self.create_subscription(cls, topic, callback, self.qos_for(topic), raw=True)
        self._classes = getattr(self, "_classes", {})
        self._classes[topic] = cls

    def discover(self):
        wanted = set(self.topics_param)
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.exclude or not types:
                continue
            if wanted and topic not in wanted:
                continue
            self.add(topic, types[0])

    # ------------------------------------------------------------------ messages
    def log_time(self, topic, data):
        if not self.sim_time:
            return time.time_ns()
        type_name = self.types[topic]
        try:
            from rclpy.serialization import deserialize_message
            msg = deserialize_message(data, self._classes[topic])
            if type_name == CLOCK:
                self.last_clock_ns = max(self.last_clock_ns, messages.stamp_ns(msg.clock))
                return messages.stamp_ns(msg.clock)
            if type_name == JOINT_STATE:
                return messages.stamp_ns(msg.header.stamp)
            if type_name == F64 and msg.layout.dim and not is_bookkeeping(topic):
                label = msg.layout.dim[0].label
                if label == "step" and msg.layout.dim[0].size == 1 and len(msg.data):
                    return wire.stamp_of(int(msg.data[0]), self.period)
                if label.startswith(messages.STEP_TAG):
                    return wire.stamp_of(int(label[len(messages.STEP_TAG):]), self.period)
        except Exception:
            pass
        return self.last_clock_ns

    def on_message(self, topic, data, info):
        if self.writer.closed:
            return
        if topic not in self.writer.topics:
            from ..io.mcap_log import qos_profiles_yaml
            infos = self.get_publishers_info_by_topic(topic)
            offered = qos_profiles_yaml([i.qos_profile for i in infos]) if infos else None
            self.writer.add_topic(topic, self.types[topic], offered)
        publish_ns = int(info.get("source_timestamp") or 0) if isinstance(info, dict) else 0
        log_ns = self.log_time(topic, data)
        self.writer.write(topic, data, log_ns, publish_ns or log_ns)
        self.received[topic] += 1
        if topic.endswith("/sent_counts"):
            self.on_counts(topic, data)

    def on_counts(self, topic, data):
        from rclpy.serialization import deserialize_message
        node = topic[: -len("/sent_counts")]
        try:
            _, counts = messages.parse_counters(deserialize_message(data, self._classes[topic]))
        except messages.Rejected as exc:
            self.reject(topic, exc)
            return
        done = counts.pop("done", 0.0) >= 1.0
        self.sent[node] = {t: int(c) for t, c in counts.items()}
        if done:
            self.node_done[node] = True

    # ------------------------------------------------------------------ completion
    def missing(self):
        want = {}
        for counts in self.sent.values():
            for topic, count in counts.items():
                if is_bookkeeping(topic) or topic not in self.subs:
                    continue
                want[topic] = want.get(topic, 0) + count
        return {t: (self.received.get(t, 0), c) for t, c in want.items()
                if self.received.get(t, 0) < c}

    def check_complete(self):
        if self.done or not self.expect_nodes:
            return
        if not all(self.node_done.get(n) for n in self.expect_nodes):
            return
        now = time.monotonic()
        if self.all_done_at is None:
            self.all_done_at = now
        missing = self.missing()
        if not missing:
            self.close(True)
            self.finish(EXIT_OK)
        elif now - self.all_done_at > self.finish_timeout:
            self.get_logger().error("messages missing after every node was done: " + ", ".join(
                f"{t} {have}/{want}" for t, (have, want) in missing.items()))
            self.close(False)
            self.finish(EXIT_ERROR)

    def close(self, complete):
        if self.writer.closed:
            return
        record = {"complete": str(bool(complete)).lower()}
        for topic, count in sorted(self.received.items()):
            record[f"received:{topic}"] = str(count)
        for node, counts in sorted(self.sent.items()):
            for topic, count in sorted(counts.items()):
                record[f"sent:{node}:{topic}"] = str(count)
        try:
            self.writer.add_metadata("recorder", record)
        except ValueError:
            pass
        self.writer.close()
        total = sum(self.received.values())
        self.get_logger().info(f"wrote {self.output}: {total} messages; " + ", ".join(
            f"{t} {c}" for t, c in sorted(self.received.items()) if c))

    def on_signal(self, signum):
        self.close(not self.expect_nodes or not self.missing() and
                   all(self.node_done.get(n) for n in self.expect_nodes))
        return EXIT_OK

    def destroy_node(self):
        try:
            self.close(False)
        finally:
            return super().destroy_node()


def main(args=None):
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    console_main(RecorderNode)
