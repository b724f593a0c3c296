"""
Replaying a log: what the ``replay`` verb and node republish, and when.

What ``rl-attack-control replay`` (:mod:`..cli.replay`) and the ``replay`` node
(:mod:`.replay`) republish, and when.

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

The pieces:
:func:`load_recording` (records, types and QoS of a log), :func:`qos_from_offered` and
:class:`Player` (what is due when; the caller supplies the clock and the send function).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import statistics
import sys
import time

from mcap.exceptions import McapError
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
import yaml

from ..io.mcap.reader import corrupted_text, replay_records
from ..protocol.serialization import get_message_class

WAIT_TIMEOUT = 30.0      # s: --wait-for-subscribers gives up (and starts anyway) after this
ACK_TIMEOUT = 5.0        # s: at the end, for reliable subscribers to acknowledge


def qos_from_offered(text):
    """
    Return a publisher QoS from rosbag2 ``offered_qos_profiles`` YAML.

    Every subscriber the original publisher matched also matches it: the recorded reliability
    and durability (the first profile's; reliable / volatile when absent or unreadable),
    keep_last 100 (1 when latched).
    """
    reliable, latched = True, False
    try:
        profiles = yaml.safe_load(text or '') or []
    except yaml.YAMLError:
        profiles = []
    if isinstance(profiles, dict):
        profiles = [profiles]
    if isinstance(profiles, list) and profiles and isinstance(profiles[0], dict):
        first = profiles[0]
        # what an offer of best_effort (2) did not promise is the only thing not to promise:
        # system_default (0) is reliable in every Jazzy rmw, and so is anything unreadable
        reliable = str(first.get('reliability', 'reliable')).lower() not in ('best_effort', '2')
        latched = str(first.get('durability', 'volatile')).lower() in ('transient_local', '1')
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 100,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


@dataclass
class Recording:
    """
    What a replay needs from a log.

    ``records`` are ``(log_time_ns, topic, cdr_bytes)`` in log-time order; ``types`` and
    ``offered_qos`` (YAML text) per replayed topic.
    """

    path: str
    records: list
    types: dict
    offered_qos: dict
    skipped: dict = None        # topic -> why it is not replayed (not CDR, type not installed)
    corrupted: dict = None      # McapRunReader.corrupted(): broken records the scan skipped
    closed: bool = True         # the file has its summary (a killed writer leaves none)

    @property
    def topics(self):
        return sorted(self.types)

    def qos(self, topic):
        return qos_from_offered(self.offered_qos.get(topic))


def load_recording(path, topics=None) -> Recording:
    """Read the messages to replay (``topics``: only these; unknown names are an error)."""
    try:
        return _load_recording(path, topics)
    except McapError as exc:
        raise ValueError(f'{path}: cannot read the log: {exc}') from None


def replayable_type(channels):
    """
    Return ``(type name, None)`` of a republishable topic, else ``(None, why not)``.

    Republishable: its channels (``[(type, encoding), ...]``) can be republished as they are
    — every one CDR of one installed message type.
    """
    encodings = sorted({encoding for _, encoding in channels})
    types = sorted({type_name for type_name, _ in channels})
    if encodings != ['cdr']:
        return None, f"message encoding {', '.join(encodings)}, not cdr"
    if len(types) != 1 or not types[0]:
        return None, ('a channel without a schema' if '' in types else
                      f"channels of several types ({', '.join(types)})")
    try:
        get_message_class(types[0])
    except LookupError:
        return None, f'type {types[0]} is not installed here'
    return types[0], None


def _load_recording(path, topics):
    wanted = list(topics) if topics else None
    channels, meta, records, corrupted, closed = replay_records(path, wanted)
    if wanted:
        unknown = [t for t in wanted if t not in channels]
        if unknown:
            raise ValueError(f"{path}: no topic {', '.join(unknown)} in the log (it has "
                             f"{', '.join(sorted(channels))})")
    types, skipped = {}, {}
    for topic in sorted(channels if wanted is None else wanted):
        type_name, why = replayable_type(channels[topic])
        if type_name is None:
            skipped[topic] = why
        else:
            types[topic] = type_name
    if wanted and skipped:
        raise ValueError(f'{path}: cannot replay ' + '; '.join(
            f'{topic}: {why}' for topic, why in skipped.items()))
    records = [r for r in records if r[1] in types]
    if not records:
        where = ' on ' + ', '.join(wanted) if wanted else ''
        also = ('; not replayable: ' + '; '.join(f'{t}: {why}' for t, why in skipped.items())
                if skipped else '')
        raise ValueError(f'{path}: no messages to replay{where}{also}')
    used = {t for _, t, _ in records}
    return Recording(str(path), records, {t: types[t] for t in used},
                     {t: meta.get(t, {}).get('offered_qos_profiles') for t in used}, skipped,
                     corrupted, closed)


def recording_warnings(recording) -> list:
    """
    Return what a replay of ``recording`` leaves out, one line each.

    The verb prints them, the node logs them.
    """
    lines = [f'not replaying {topic}: {why}' for topic, why in (recording.skipped or {}).items()]
    if recording.corrupted:
        lines.append(corrupted_text(recording.path, recording.corrupted))
    if not recording.closed:
        lines.append(f'{recording.path} has no summary (its writer did not close it: killed?): '
                     f'replaying the {len(recording.records)} messages it holds')
    return lines


class Player:
    """
    The schedule of a replay.

    ``send(topic, data)`` publishes one message; the caller calls :meth:`start` once, then
    :meth:`publish_due` whenever it likes (a timer, or sleeping until :meth:`next_due`); it returns
    False once everything (every pass, unless looping) is out.
    """

    #: messages one :meth:`publish_due` sends at most, so that a caller that cannot keep up
    #: with the rate still gets control back (to see a signal) between bursts
    BURST = 1000

    def __init__(self, records, send, rate=1.0, loop=False):
        rate = check_rate(rate)
        if not records:
            raise ValueError('nothing to replay')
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
        """
        Send the messages due at ``now``; False when the replay is over.

        At most :data:`BURST`: call again while :meth:`next_due` is past.
        """
        for _ in range(self.BURST):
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
        return True


def check_rate(rate) -> float:
    """
    Check the playback speed factor, a finite number > 0.

    At an infinite one every message of a pass is due at once, and a looping replay never
    lets go of the loop.
    """
    rate = float(rate)
    if not (rate > 0 and math.isfinite(rate)):
        raise ValueError(f'--rate must be a finite number > 0, got {rate}')
    return rate


def wait_for_subscribers(pubs, count, stop, timeout=WAIT_TIMEOUT):
    deadline = time.monotonic() + timeout
    while not stop.is_set():
        missing = {t: p.get_subscription_count() for t, p in pubs.items()
                   if p.get_subscription_count() < count}
        if not missing:
            return True
        if time.monotonic() > deadline:
            print('rl-attack-control replay: still waiting for subscribers after '
                  f'{timeout:.0f} s ('
                  f"{', '.join(f'{t} {c}/{count}' for t, c in missing.items())}); "
                  'starting anyway', file=sys.stderr)
            return False
        stop.wait(0.02)
    return False
