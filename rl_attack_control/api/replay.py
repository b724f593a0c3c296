"""``rl-attack-control replay RUN.mcap [--rate R] [--topics T ...] [--loop]``: republish a log.

Every recorded message goes out as recorded: its raw CDR bytes (rclpy's ``Publisher.publish``
takes serialized bytes and sends them unchanged), on a publisher of the recorded type whose QoS
follows the channel's ``offered_qos_profiles`` (reliability and durability; depth 100, or 1 for
a latched topic). Message i goes out ``(log_time_i - log_time_0) / rate`` seconds after the
start, scheduled against one monotonic clock (no drift accumulates); with ``--loop`` the next
pass starts one typical spacing (the median gap between distinct log times) after the last
message of the previous one. ``--wait-for-subscribers N`` holds the start until every replayed
topic has N subscribers (up to 30 s), so a listener started just before misses nothing. At the
end the reliable publishers wait (up to 5 s) for their subscribers' acknowledgements.

SIGINT / SIGTERM (Ctrl-C) stop the playback between two messages; the node and the ROS
context are shut down cleanly and the command exits 0, printing how far it got.

The pieces are shared with the ``replay`` node (:mod:`rl_attack_control.nodes.replay`):
:func:`load_recording` (records, types and QoS of a log), :func:`qos_from_offered` and
:class:`Player` (what is due when; the caller supplies the clock and the send function).
"""
from __future__ import annotations

import signal
import statistics
import sys
import threading
import time
from dataclasses import dataclass

import yaml

WAIT_TIMEOUT = 30.0      # s: --wait-for-subscribers gives up (and starts anyway) after this
ACK_TIMEOUT = 5.0        # s: at the end, for reliable subscribers to acknowledge


def qos_from_offered(text):
    """A publisher QoS from rosbag2 ``offered_qos_profiles`` YAML that every subscriber the
    original publisher matched also matches: the recorded reliability and durability (the first
    profile's; reliable / volatile when absent or unreadable), keep_last 100 (1 when latched)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable, latched = True, False
    try:
        profiles = yaml.safe_load(text or "") or []
    except yaml.YAMLError:
        profiles = []
    if isinstance(profiles, dict):
        profiles = [profiles]
    if isinstance(profiles, list) and profiles and isinstance(profiles[0], dict):
        first = profiles[0]
        reliable = str(first.get("reliability", "reliable")).lower() in ("reliable", "1")
        latched = str(first.get("durability", "volatile")).lower() in ("transient_local", "1")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 100,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclass
class Recording:
    """What a replay needs from a log: ``records`` are ``(log_time_ns, topic, cdr_bytes)`` in
    log-time order; ``types`` and ``offered_qos`` (YAML text) per replayed topic."""

    path: str
    records: list
    types: dict
    offered_qos: dict

    @property
    def topics(self):
        return sorted(self.types)

    def qos(self, topic):
        return qos_from_offered(self.offered_qos.get(topic))


def load_recording(path, topics=None) -> Recording:
    """Read the messages to replay (``topics``: only these; unknown names are an error)."""
    from mcap.exceptions import McapError

    try:
        return _load_recording(path, topics)
    except McapError as exc:
        raise ValueError(f"{path}: cannot read the log: {exc}") from None


def _load_recording(path, topics):
    from ..io.mcap_log import replay_records

    wanted = list(topics) if topics else None
    types, meta, records = replay_records(path, wanted)
    if wanted:
        unknown = [t for t in wanted if t not in types]
        if unknown:
            raise ValueError(f"{path}: no topic {', '.join(unknown)} in the log (it has "
                             f"{', '.join(sorted(types))})")
    if not records:
        raise ValueError(f"{path}: no messages{' on ' + ', '.join(wanted) if wanted else ''}")
    used = {t for _, t, _ in records}
    return Recording(str(path), records, {t: types[t] for t in used},
                     {t: meta.get(t, {}).get("offered_qos_profiles") for t in used})


class Player:
    """The schedule of a replay. ``send(topic, data)`` publishes one message; the caller calls
    :meth:`start` once, then :meth:`publish_due` whenever it likes (a timer, or sleeping until
    :meth:`next_due`); it returns False once everything (every pass, unless looping) is out."""

    def __init__(self, records, send, rate=1.0, loop=False):
        rate = float(rate)
        if not rate > 0:
            raise ValueError(f"--rate must be > 0, got {rate}")
        if not records:
            raise ValueError("nothing to replay")
        self.records, self.send, self.rate, self.loop = records, send, rate, bool(loop)
        base = records[0][0]
        self.offsets = [(stamp - base) * 1e-9 / rate for stamp, _, _ in records]
        times = sorted({stamp for stamp, _, _ in records})
        gaps = [b - a for a, b in zip(times, times[1:])]
        gap = (statistics.median(gaps) * 1e-9 if gaps else 1.0) / rate   # 1 s: one instant only
        self.pass_length = self.offsets[-1] + gap
        self.index = 0
        self.passes = 0          # completed passes
        self.sent = 0
        self.t0 = None

    def start(self, now: float):
        self.t0 = now

    def next_due(self):
        """Clock time of the next message, or None when finished (or not started)."""
        if self.t0 is None or self.index >= len(self.records):
            return None
        return self.t0 + self.passes * self.pass_length + self.offsets[self.index]

    def publish_due(self, now: float) -> bool:
        """Send every message due at ``now``; False when the replay is over."""
        while True:
            due = self.next_due()
            if due is None:
                return False
            if due > now:
                return True
            _, topic, data = self.records[self.index]
            self.send(topic, data)
            self.sent += 1
            self.index += 1
            if self.index == len(self.records):
                if not self.loop:
                    self.passes += 1
                    return False
                self.index = 0
                self.passes += 1


def _wait_for_subscribers(pubs, count, stop, timeout=WAIT_TIMEOUT):
    deadline = time.monotonic() + timeout
    while not stop.is_set():
        missing = {t: p.get_subscription_count() for t, p in pubs.items()
                   if p.get_subscription_count() < count}
        if not missing:
            return True
        if time.monotonic() > deadline:
            print("rl-attack-control replay: still waiting for subscribers after "
                  f"{timeout:.0f} s ({', '.join(f'{t} {c}/{count}' for t, c in missing.items())}); "
                  "starting anyway", file=sys.stderr)
            return False
        stop.wait(0.02)
    return False


def cmd_replay(args) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from ..io.mcap_log import get_message_class

    rate = float(getattr(args, "rate", 1.0))
    if not rate > 0:
        raise ValueError(f"--rate must be > 0, got {rate}")
    recording = load_recording(args.mcap, getattr(args, "topics", None))
    loop = bool(getattr(args, "loop", False))
    wait_count = int(getattr(args, "wait_for_subscribers", 0) or 0)

    stop = threading.Event()
    caught = {}

    def handler(signum, _frame):
        caught["sig"] = signum
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    player = None
    try:
        node = rclpy.create_node("replay", context=context)
        pubs = {topic: node.create_publisher(get_message_class(recording.types[topic]), topic,
                                             recording.qos(topic))
                for topic in recording.topics}
        player = Player(recording.records, lambda topic, data: pubs[topic].publish(data), rate, loop)
        print(f"replaying {len(recording.records)} messages on {len(pubs)} topics from "
              f"{args.mcap} at {rate:g}x{' (looping)' if loop else ''}", file=sys.stderr)
        if wait_count > 0:
            _wait_for_subscribers(pubs, wait_count, stop)
        player.start(time.monotonic())
        while not stop.is_set():
            if not player.publish_due(time.monotonic()):
                break
            due = player.next_due()
            stop.wait(max(0.0, min(0.1, due - time.monotonic())))
        if not stop.is_set():
            for pub in pubs.values():
                if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                    pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT))
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        for s, h in old.items():
            signal.signal(s, h)
    sent = player.sent if player is not None else 0
    if "sig" in caught:
        print(f"replay stopped by {signal.Signals(caught['sig']).name} after {sent} messages",
              file=sys.stderr)
    else:
        print(f"replayed {sent} messages", file=sys.stderr)
    return 0
