"""
The ``rl-attack-control replay`` verb: republish a log.

``rl-attack-control replay RUN.mcap [--rate R] [--topics T ...] [--loop]``: republish a log
(the playback itself: :mod:`rl_attack_control.nodes.player`).
"""
from __future__ import annotations

import signal
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..nodes.player import (ACK_TIMEOUT, check_rate, load_recording, Player, recording_warnings,
                            wait_for_subscribers)
from ..protocol.serialization import get_message_class


def cmd_replay(args) -> int:
    rate = check_rate(getattr(args, 'rate', 1.0))
    recording = load_recording(args.mcap, getattr(args, 'topics', None))
    for line in recording_warnings(recording):
        print(f'rl-attack-control replay: warning: {line}', file=sys.stderr)
    loop = bool(getattr(args, 'loop', False))
    wait_count = int(getattr(args, 'wait_for_subscribers', 0) or 0)

    stop = threading.Event()
    caught = {}

    def handler(signum, _frame):
        caught['sig'] = signum
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    player = None
    try:
        node = rclpy.create_node('replay', context=context)
        pubs = {topic: node.create_publisher(get_message_class(recording.types[topic]), topic,
                                             recording.qos(topic))
                for topic in recording.topics}
        player = Player(recording.records, lambda topic, data: pubs[topic].publish(data), rate,
                        loop)
        print(f'replaying {len(recording.records)} messages on {len(pubs)} topics from '
              f"{args.mcap} at {rate:g}x{' (looping)' if loop else ''}", file=sys.stderr)
        if wait_count > 0:
            wait_for_subscribers(pubs, wait_count, stop)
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
    if 'sig' in caught:
        print(f"replay stopped by {signal.Signals(caught['sig']).name} after {sent} messages",
              file=sys.stderr)
    else:
        print(f'replayed {sent} messages', file=sys.stderr)
    return 0
