"""
Lockstep peer tracking without rclpy: the writers of each topic, learnt while the loop moves.

A writer that appears while the loop stands still at one step is a node restarted mid-run: it
starts from step 0 and waits for a state sent before it existed, so the loop stalls for good.
:class:`WriterWatch` is fed the writer gids the ROS graph shows; :meth:`.discovery.Discovers.
report_joiners` says what it finds.
"""
from __future__ import annotations

#: what the graph calls the node of an endpoint whose node information has not arrived yet
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'


class WriterWatch:
    """The known writers of each topic, and the new ones that joined while the loop waited."""

    def __init__(self):
        self._writers = {}      # topic -> writer gids while the loop moved
        self._seen = {}         # topic -> writer gids at the last check
        self._step = None       # the step the last check saw waiting

    def progressed(self, step) -> bool:
        """Whether the loop moved since the last check (``step`` is the step now waited on)."""
        progressed = step != self._step
        self._step = step
        return progressed

    def new_writers(self, topic, gids, learn) -> set:
        """
        Return the writers of ``topic`` (``gids``) not known before.

        With ``learn`` (the loop moved, or no step past 0 waits) they become the known ones
        instead and none is new.
        """
        previous = self._seen.get(topic, gids)
        self._seen[topic] = gids
        if learn or topic not in self._writers:
            # a writer that replaced a known one between two checks (a fast respawn) is
            # not learnt; one that came while the others stayed (the loop's first) is
            self._writers[topic] = gids & previous if previous - gids else gids
            return set()
        return gids - self._writers[topic]
