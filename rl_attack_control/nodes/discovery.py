"""
Discovery of a node's peers.

Waiting for subscribers and for the node that answers a link, watching for peers that left or
restarted, and the acknowledgements at the end.
"""
from __future__ import annotations

import time

from rclpy.duration import Duration

from .parameters import ConfigError
from .peers import UNKNOWN_NODE_NAME
from .process import EXIT_DISCOVERY


class Discovers:
    """The discovery side of :class:`.base.SuiteNode` (a mixin over rclpy's Node)."""

    def report_unpublished(self, topics, waiting=''):
        """
        Warn, in lockstep, of waited-for topics that no node publishes any more.

        Lockstep: warn (every 30 s, and WARN on /diagnostics) for each of ``topics`` that no
        node publishes any more while ``waiting`` (e.g. "step 12") waits for it: a peer that
        died leaves a lockstep node waiting, which must not be silent. A topic reported before
        that has a publisher again, or is no longer waited for, is logged and reported OK.
        """
        missing = set()
        for topic in topics:
            if self.count_publishers(topic):
                continue
            missing.add(topic)
            text = f'nothing publishes {topic} any more (its node left?): {waiting} waits for it'
            if self.warn_throttled(('unpublished', topic), text, every=30.0):
                # a status of its own: its OK must not clear a safety WARN or ERROR
                self.report_status('WARN', text, topic='peers')
        for topic in sorted(self._unpublished - missing):
            text = f'{topic}: published again, or no longer waited for'
            self.get_logger().info(text)
            self.report_status('OK', text, topic='peers')
        self._unpublished = missing

    def report_joiners(self, topics, step, armed=True):
        """
        Report, in lockstep, writers that appeared while the loop stood still (restarts).

        Lockstep: a writer of one of ``topics`` that appeared while the loop stood still at
        ``step`` (the step the caller waits on, the same as at the last call) is a node
        restarted mid-run: it starts from step 0 and waits for a state that was sent before it
        existed, the loop stalls for good. Said as an ERROR (every 30 s): the run cannot
        recover; the writers are learnt while the loop moves, or while the caller is not
        ``armed`` (no step past 0 waits).
        """
        progressed = self._writer_watch.progressed(step)
        for topic in topics:
            infos = [i for i in self.get_publishers_info_by_topic(topic)
                     if i.node_name != UNKNOWN_NODE_NAME]
            gids = {bytes(i.endpoint_gid) for i in infos}
            new = self._writer_watch.new_writers(topic, gids, learn=progressed or not armed)
            if not new:
                continue
            names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                            if bytes(i.endpoint_gid) in new})
            text = (f"a new publisher of {topic} ({', '.join(names)}) appeared while step "
                    f'{step} waits: a node restarted mid-run cannot join a lockstep run (it '
                    f'starts from step 0); restart the run')
            if self.warn_throttled(('joined', topic), text, every=30.0):
                self.report_status('ERROR', text, topic='peers')

    def link_ready(self, pub, loop_topic=None):
        """
        Tell whether a reply link is usable; True once, True for good.

        Usable: its writer has matched every reader the graph knows of (and at least one), and
        one of those readers belongs to a node that publishes ``loop_topic`` (the node that
        will answer, closing the lockstep loop).
        """
        key = (pub.topic_name, loop_topic)
        if key in self._links_ok:
            return True
        readers = self.get_subscriptions_info_by_topic(pub.topic_name)
        if pub.get_subscription_count() < max(1, len(readers)):
            return False
        if loop_topic is not None:
            # an endpoint whose node is not known yet (rmw names it _NODE_NAME_UNKNOWN_) proves
            # nothing: a recorder's reader and the controller's writer both unknown would match
            writers = {(i.node_name, i.node_namespace)
                       for i in self.get_publishers_info_by_topic(loop_topic)
                       if i.node_name != UNKNOWN_NODE_NAME}
            if not any((i.node_name, i.node_namespace) in writers for i in readers):
                return False
        self._links_ok.add(key)
        return True

    def links_ready(self, links):
        if not (self.lockstep and self.wait_for_peers):
            return True
        return all(self.link_ready(pub, loop) for pub, loop in links)

    def when_links_ready(self, links, fn):
        """Run ``fn`` now if :meth:`links_ready`, else as soon as they are (in call order)."""
        if not self._deferred and self.links_ready(links):
            fn()
            return
        self._deferred.append((links, fn))
        if self._deferred_timer is None:
            self.get_logger().info('a reply link is not matched yet: holding the step until it is')
            self._deferred_timer = self.create_timer(0.01, self._run_deferred)

    def _run_deferred(self):
        while self._deferred and self.links_ready(self._deferred[0][0]):
            _, fn = self._deferred.pop(0)
            fn()
        if not self._deferred and self._deferred_timer is not None:
            self._deferred_timer.cancel()
            self.destroy_timer(self._deferred_timer)
            self._deferred_timer = None

    def start_when_matched(self, callback, links=()):
        """
        Call ``callback`` once every ``wait_for_subscribers`` publisher has its subscribers.

        In lockstep with ``wait_for_peers``, also once the ``links`` are :meth:`link_ready`.
        """
        targets = {}
        by_resolved = {pub.topic_name: pub for pub in self._pubs.values()}
        extra = {'~/rejected': self._rejected_pub}
        for name, count in self.wait_for.items():
            pub = self._pubs.get(name) or by_resolved.get(name) or extra.get(name)
            if pub is None:
                try:
                    pub = by_resolved.get(self.resolve_topic_name(name))
                except Exception:
                    pub = None
            if pub is None:
                raise ConfigError(f'wait_for_subscribers: {name!r} is not a topic this node '
                                  f'publishes (it publishes {sorted(by_resolved)})')
            targets[pub.topic_name] = (pub, count)
        started = time.monotonic()
        state = {'last_log': started}

        def check():
            if self._ready or self.done:
                return
            missing = {t: (pub.get_subscription_count(), c) for t, (pub, c) in targets.items()
                       if pub.get_subscription_count() < c}
            if not missing and not self.links_ready(links):
                missing = {pub.topic_name: (pub.get_subscription_count(),
                                            f'a reader publishing {loop}')
                           for pub, loop in links if not self.link_ready(pub, loop)}
            if not missing:
                self._ready = True
                timer.cancel()
                self.destroy_timer(timer)
                self.get_logger().info(
                    f'discovery complete after {time.monotonic() - started:.2f} s')
                callback()
                return
            now = time.monotonic()
            desc = ', '.join(f'{t} {have}/{want}' for t, (have, want) in missing.items())
            if self.discovery_timeout > 0 and now - started > self.discovery_timeout:
                self.get_logger().error(f'discovery timeout after {self.discovery_timeout} s; '
                                        f'subscribers matched: {desc}')
                self.finish(EXIT_DISCOVERY)
            elif now - state['last_log'] >= 5.0:
                state['last_log'] = now
                self.get_logger().info(f'waiting for subscribers: {desc}')

        timer = self.create_timer(0.02, check)

    def wait_for_acknowledgements(self, limit):
        """
        Keep the writers until every reliable reader has acknowledged everything they sent.

        At most ``limit`` s in all; warns naming each topic still unacknowledged. Returns True
        when all were acknowledged.

        A writer that leaves earlier may take its unacknowledged samples with it: a reader that
        is behind (a recorder starved of CPU or stopped, a link matched on the writer's side
        only) then never gets them. What the reader's DDS layer has acknowledged stays there for
        it after the writer left, taken or not (docs/nodes.md, "Stopping").
        """
        deadline = time.monotonic() + limit
        late = []
        for pub in [*self._pubs.values(), *self._final_pubs]:
            t0 = time.monotonic()
            left = max(0.0, deadline - t0)
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                late.append(pub.topic_name)
            elif time.monotonic() - t0 > 1.0:
                self.get_logger().debug(f'{pub.topic_name}: acknowledged after '
                                        f'{time.monotonic() - t0:.2f} s')
        if late:
            self.get_logger().warning(f'not every subscriber acknowledged within {limit} s: '
                                      + ', '.join(late))
        return not late
