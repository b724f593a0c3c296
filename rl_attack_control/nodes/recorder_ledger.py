"""
The recorder's accounts: what it received per topic against what the nodes say they sent.

:class:`RecordLedger` keeps the counts the recorder's ``recorder`` metadata record carries
(``received:``, ``accepted:``, ``foreign:``, ``lost:``, ``sent:``, see :mod:`.recorder`), each
topic's contiguous progress for the lockstep flow control, and what is still missing before the
log is complete. It knows nothing of ROS: the recorder gives it the parsed messages.
"""
from __future__ import annotations

from .recorder_messages import FINAL_BOOKKEEPING, is_bookkeeping, is_control_link


class RecordLedger:
    """Per-topic counts of the recorder and the senders' reported counts."""

    def __init__(self):
        self.received = {}        # topic -> messages written
        # topic -> of those, the ones that count as the suite's (MessageReader.classify)
        self.accepted = {}
        self.foreign = {}         # topic -> the others (invalid, out of range, repeated steps)
        self.steps_seen = {}      # topic -> steps accepted
        self.contiguous = {}      # topic -> highest s with every step 0..s received
        self.sent = {}            # node -> {topic: count}, its latest ~/sent_counts
        self.node_done = {}       # node -> True once its ~/sent_counts said done
        self.done_step = {}       # node -> step of its final ~/sent_counts
        self.book_step = {}       # ~/rejected, ~/safety topic -> latest step received

    def add(self, topic):
        self.received.setdefault(topic, 0)
        self.steps_seen.setdefault(topic, set())

    def count(self, topic, step, valid):
        """
        Count one message written on ``topic``.

        What counts towards the senders' counts: each valid step once (a copy of a step, or a
        message no node would send, is someone else's), unstepped messages each.
        """
        self.received[topic] += 1
        if not valid or (step is not None and step in self.steps_seen[topic]):
            self.foreign[topic] = self.foreign.get(topic, 0) + 1
            return
        if step is not None:
            seen = self.steps_seen[topic]
            seen.add(step)
            top = self.contiguous.get(topic, -1)
            while top + 1 in seen:
                top += 1
            self.contiguous[topic] = top
        self.accepted[topic] = self.accepted.get(topic, 0) + 1

    def count_final(self, topic, step):
        """Note the step of a final bookkeeping message (``~/rejected``, ``~/safety``)."""
        self.book_step[topic] = max(step, self.book_step.get(topic, step))

    def report(self, node, step, counts):
        """Take a node's ``~/sent_counts`` (already parsed and checked): counts and ``done``."""
        counts = dict(counts)
        done = counts.pop('done', 0.0) >= 1.0
        self.sent[node] = {t: int(c) for t, c in counts.items()}
        if done:
            self.node_done[node] = True
            self.done_step[node] = step

    def sent_topics(self):
        """Topics some node reports having sent on."""
        return {t for counts in self.sent.values() for t, c in counts.items() if c > 0}

    def wanted(self, recorded):
        """Topic -> messages the nodes report sending on it, of the ``recorded`` topics."""
        want = {}
        for counts in self.sent.values():
            for topic, count in counts.items():
                if not is_bookkeeping(topic) and topic in recorded:
                    want[topic] = want.get(topic, 0) + count
        return want

    def missing(self, recorded, has_publishers):
        """
        Return what is missing, as key -> (have, want).

        A topic's accepted count below its senders', and a done node's final ``~/rejected``
        and ``~/safety`` (published just before its final ``~/sent_counts``, on other writers,
        so they may arrive after it) older than its done step. ``has_publishers(topic)`` tells
        whether a node has such a topic at all (the attacker has no ``~/safety``).
        """
        out = {t: (self.accepted.get(t, 0), c) for t, c in self.wanted(recorded).items()
               if self.accepted.get(t, 0) < c}
        for node, step in self.done_step.items():
            for suffix in FINAL_BOOKKEEPING:
                topic = node + suffix
                if topic not in recorded:
                    continue
                if suffix != '/rejected' and topic not in self.book_step \
                        and not has_publishers(topic):
                    continue
                have = self.book_step.get(topic, -1)
                if have < step:
                    out[f'{topic} (final, step)'] = (have, step)
        return out

    def lost(self, recorded):
        """Topic -> messages its senders sent that the recorder did not count as theirs."""
        return {t: c - self.accepted.get(t, 0) for t, c in sorted(self.wanted(recorded).items())
                if c > self.accepted.get(t, 0)}

    def record(self, recorded, complete):
        """Return the metadata record of the counts, as :mod:`.recorder` describes it."""
        lost = self.lost(recorded)
        record = {'complete': str(bool(complete)).lower(),
                  'control_links_complete': str(not any(map(is_control_link, lost))).lower()}
        for topic, count in sorted(self.received.items()):
            record[f'received:{topic}'] = str(count)
            record[f'accepted:{topic}'] = str(self.accepted.get(topic, 0))
            if self.foreign.get(topic):
                record[f'foreign:{topic}'] = str(self.foreign[topic])
        for topic, count in lost.items():
            record[f'lost:{topic}'] = str(count)
        for node, counts in sorted(self.sent.items()):
            for topic, count in sorted(counts.items()):
                record[f'sent:{node}:{topic}'] = str(count)
        return record
