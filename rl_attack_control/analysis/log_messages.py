"""
The messages of a run log by topic and step: which topics are read, which message a step uses.

A ``run`` log is the wire: the recorder writes everything published on the run's topics, so it
may hold messages no node accepted (a flood of malformed, non-finite, stale, duplicate or future
ones, from anyone on the domain). For each topic and step k (0..N; others are ignored) the value
used is that of the earliest published message (publish time, then log order) that the suite's
own parsers (:mod:`rl_attack_control.protocol.messages`) accept: a stale or duplicate copy of step
k can only be sent after the real one was (it names a step the loop has passed), and the nodes
accept the first valid message of a step in lockstep. Only when a step has no such message is a
message refused for non-finite values alone (an effort, weights, diagnostics) used: non-finite
weights or efforts in a log make ``finite`` false. Messages the parsers refuse otherwise are
skipped and counted in ``unreadable_messages``. A state that became non-finite is never in a
log (the plant node stops before publishing it, ``simulate`` before recording it): such a log
ends early and gets ``incomplete``; where ``simulate`` itself saw the divergence its metrics also
say ``finite`` false.

Broken logs (SPEC §3: a log must stay readable after a crash): a message whose bytes are not CDR
of its topic's type is skipped and counted in ``unreadable_messages`` like a refused one; a
channel of another type (or encoding) than the suite sends on a topic is an error for the
state, reference, applied effort and weights topics (naming the topic and both types), and
its messages are skipped and counted on the others. A file whose data cannot be read where
its summary points (altered bytes) is read again by the linear scan, which skips the broken
records and chunks; what it cannot read at all is a ``PATH: cannot read the log`` error.
"""
from __future__ import annotations

import bisect

import numpy as np

from ..protocol import messages, wire
from ..protocol.serialization import deserialize, normalize_type_name
from ..protocol.wire import F64, TOPIC_TYPES as SUITE_TOPIC_TYPES


TIMING = '/plant/timing'
TOPIC_TYPES = {**SUITE_TOPIC_TYPES, TIMING: F64}
# a lockstep step needs all four; without any of them there are no metrics
REQUIRED = (wire.JOINT_STATES, wire.REFERENCE, wire.COMMANDS, wire.WEIGHTS)
STEPPED = (wire.JOINT_STATES, wire.REFERENCE, wire.COMMANDS, wire.WEIGHTS, wire.DIAGNOSTICS,
           wire.TAMPERED_JOINT_STATES, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT,
           wire.INJECTED)
SECTIONED = {wire.WEIGHTS: (messages.parse_weights, ('step', 'critic', 'actor', 'adversary')),
             wire.DIAGNOSTICS: (messages.parse_diagnostics, wire.DIAGNOSTICS_SECTIONS),
             wire.INJECTED: (messages.parse_injected, wire.INJECTED_SECTIONS)}


def _effort(msg, size):
    """
    Parse an effort message as :func:`messages.parse_effort` does, keeping non-finite values.

    :func:`messages.parse_effort` -> ``(step or None, values, accepted)``, except that
    non-finite values are returned with ``accepted`` false instead of refused (they make the
    metrics' ``finite`` false instead of making the step disappear).
    """
    try:
        return (*messages.parse_effort(msg, size), True)
    except messages.Rejected as exc:
        if exc.reason != 'non_finite':
            raise
        data = np.asarray(msg.data, dtype=float)
        finite = type(msg)()
        finite.layout = msg.layout
        finite.data = [0.0] * data.size
        step, _ = messages.parse_effort(finite, size)
        return step, data, False


def _stepped_sections(msg, parse, labels):
    """
    Parse a stepped sectioned array into ``(step, sections, accepted)``.

    A stepped sectioned array -> ``(step, sections, accepted)``: ``parse`` is the suite's
    parser (sections ``labels``); a message it refuses only for non-finite values is returned
    with ``accepted`` false (see :func:`_effort`).
    """
    try:
        sections, accepted = parse(msg), True
    except messages.Rejected as exc:
        if exc.reason != 'non_finite':
            raise
        sections, accepted = messages.parse_sectioned(msg, labels, finite=False), False
    return messages.section_step(sections), sections, accepted


def _keep_earliest(table, step, rank, value, last):
    """Keep ``value`` as ``table[step]`` if it ranks before what is there (steps 0..last)."""
    if not 0 <= step <= last:
        return
    best = table.get(step)
    if best is None or rank < best[0]:
        table[step] = (rank, value)


def _place_by_publish_time(found, floating, last):
    """
    Place untagged efforts by their publish time (realtime).

    Realtime: an untagged effort is the plant's input from when it is sent (the latest one
    wins there), so it belongs to the step of the latest true state published before it;
    one sent before the first state is ignored (the plant was not stepping yet).
    """
    published = sorted((rank[1], k) for k, (rank, _) in found[wire.JOINT_STATES].items())
    times = [t for t, _ in published]
    for topic, rank, value in floating:
        i = bisect.bisect_right(times, rank[1]) - 1
        if i >= 0:
            _keep_earliest(found[topic], published[i][1], rank, value, last)


def _type_matches(found: str, expected: str) -> bool:
    if found == expected:
        return True
    try:
        return normalize_type_name(found) == expected      # 'pkg/Type' is 'pkg/msg/Type'
    except (ValueError, LookupError):
        return False


def _readable_topics(path, reader, counts, skipped) -> list:
    """
    Return the topics to read: those carrying the type the suite sends on them, in CDR.

    The topics to read: those of the log that carry the type the suite sends on them (SPEC
    §2) in CDR. A required topic without such a channel is an error naming both types; the
    messages of another topic without one are skipped and counted.
    """
    kinds = reader.channel_types()
    wanted = []
    for topic in STEPPED + (TIMING,):
        if topic not in counts:
            continue
        expected = TOPIC_TYPES[topic]
        if any(_type_matches(t, expected) and e == 'cdr' for t, e in kinds.get(topic, ())):
            wanted.append(topic)
            continue
        found = ', '.join(sorted({(t or 'no schema') + ('' if e == 'cdr' else f' ({e} encoding)')
                                  for t, e in kinds.get(topic, ())}))
        if topic in REQUIRED:
            raise ValueError(f"{path}: {topic} should carry {expected} (cdr), the log's channel "
                             f'has {found}')
        if counts[topic]:
            skipped[topic] = skipped.get(topic, 0) + counts[topic]
    return wanted


def _read_steps(path, reader, counts, scenario, plant, period, expected, realtime, origin=0):
    """
    Read every message of the stepped topics, by topic and step.

    Every message of the stepped topics, by topic and step: (found, timing, skipped), where
    found is topic -> step -> (rank, value) and skipped counts the messages refused per topic;
    ``origin``: the stamp of step 0 of the true and measured states (:mod:`.robot_log`).
    """
    joints = list(scenario['plant']['joints'])
    n, m = plant.n, plant.m

    def parse(topic, msg):
        """-> (step or None, value, accepted by the suite's parsers)."""
        if topic in (wire.JOINT_STATES, wire.REFERENCE, wire.TAMPERED_JOINT_STATES):
            step, x, effort = messages.parse_joint_state(
                msg, joints, n, period, 0 if topic == wire.REFERENCE else origin)
            # the true state keeps its effort field: a realtime run's applied effort
            return step, ((x, effort) if topic == wire.JOINT_STATES else x), True
        if topic in (wire.COMMANDS, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT):
            return _effort(msg, plant.p if topic == wire.ADVERSARIAL_INPUT else m)
        return _stepped_sections(msg, *SECTIONED[topic])

    # topic -> step -> ((not accepted, publish time, order), value): the log is the wire,
    # so it may hold foreign, stale, duplicate or malformed copies of a step; of the
    # messages of a step the suite's parsers accept, the earliest published wins
    found = {t: {} for t in STEPPED}
    timing = None
    untagged = dict.fromkeys((wire.COMMANDS, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT), 0)
    skipped = {}
    floating = []      # realtime: untagged efforts, placed by publish time after the loop
    wanted = _readable_topics(path, reader, counts, skipped)
    for order, rec in enumerate(reader.iter_raw(wanted)):
        topic = rec.topic
        try:
            # the log is the wire: bytes that are not CDR of the topic's type (anyone may
            # publish them, the recorder writes them) are skipped like a refused message
            if not _type_matches(rec.type_name, TOPIC_TYPES[topic]):
                raise TypeError(rec.type_name)
            msg = deserialize(rec.data, TOPIC_TYPES[topic])
        except Exception:
            skipped[topic] = skipped.get(topic, 0) + 1
            continue
        try:
            if topic == TIMING:
                s = messages.parse_sectioned(msg, finite=False)
                timing = {k: float(v[0]) for k, v in s.items() if v.size == 1}
                continue
            step, value, accepted = parse(topic, msg)
        except messages.Rejected:
            skipped[topic] = skipped.get(topic, 0) + 1
            continue
        rank = (not accepted, rec.publish_time_ns, order)
        if step is None and realtime:     # untagged: the step the plant is at when sent
            floating.append((topic, rank, value))
            continue
        if step is None:                  # an untagged effort: the step its receiver awaits
            step = untagged[topic]
            if accepted:
                untagged[topic] += 1
        _keep_earliest(found[topic], step, rank, value, expected)
    if floating:
        _place_by_publish_time(found, floating, expected)
    return found, timing, skipped
