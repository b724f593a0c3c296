"""
``recorder`` node: every topic of the run, as raw CDR, into one MCAP file (SPEC §3).

The node: its discovery, wait set, flow control and completion. What it reads from a message
is :mod:`.recorder_messages`; its counts, and what is missing, :mod:`.recorder_ledger`.

Raw subscriptions (``raw=True``: the bytes as received, never re-serialized) written with
:class:`rl_attack_control.io.mcap.writer.McapRunWriter`; channel metadata carries the QoS profiles
the publishers offered (as rosbag2 does).

Parameters (besides the common ones; a scenario is optional here, it only goes into the MCAP
metadata and sets the time base):

``output``          MCAP path (default ``runs/recording_<UTC time>.mcap``); opened at start: a
                    path that cannot be written is an error naming it (exit 2), before any
                    message could be lost
``topics``          topics to record; empty = every topic discovered (minus ``exclude``),
                    re-scanned every ``discovery_period`` s, and the suite's own topics
                    (protocol.wire, the nodes' bookkeeping) subscribed from the start
``exclude``         topics never recorded (default /rosout, /parameter_events)
``expect_nodes``    nodes (e.g. /plant) whose ``~/sent_counts`` the recorder waits for: once each
                    has reported ``done`` and every data topic they report has been received as
                    many times as they sent it, the file is closed and the node exits 0; after
                    ``finish_timeout`` s with messages still missing it closes anyway and exits 1,
                    as it does ``finish_timeout`` s after an expected node it had seen left the
                    graph without reporting done (one not seen yet is waited for).
                    Empty: record until SIGINT/SIGTERM (exit 0 with a complete file); a signal
                    before the expected nodes were done is exit 128 + signal (file incomplete)
``time_source``     ``sim``: log time = the step time a message carries (JointState stamp, the
                    ``step`` section or ``step:<k>`` tag, /clock), else the latest /clock;
                    ``wall``: receive time; ``auto`` (default): sim in lockstep with a scenario
``metadata``        YAML mapping ``name: {key: value}`` of extra MCAP metadata records

Lockstep flow control: with a scenario in lockstep the recorder publishes ``~/progress`` (latched
Float64MultiArray, sections ``step``, ``steps``, ``period``): the step up to which it has every
stepped topic the nodes report sending (``~/sent_counts``: a stray message on another topic
cannot pin it), each topic's progress being the highest s with every step 0..s received — a gap
(a sample lost in transport, not yet repaired) holds it back where the latest step would jump
over it — with the scenario's step count N
and period T so that a plant of another scenario ignores it; at least every ``PROGRESS_STRIDE``
steps and every ``PROGRESS_PERIOD`` s while it moves. Before the first counts it publishes
nothing (and nothing waits for it). The plant does not run more than its ``recorder_window``
steps ahead of it, so a recorder that falls behind (starved of
CPU, stopped) slows the loop down instead of losing messages: the publishers keep the last 1000
samples of each topic for it, the window is well inside that.

Spinning: the SingleThreadedExecutor (the default) builds its wait set in Python from every
entity of the node on each wait, which cost this recorder more CPU than taking and writing
the messages. The recorder waits on a wait set of its own holding only its subscriptions
(rebuilt when one is added) and takes each ready topic's backlog with its MessageInfo; every
``SERVICE_PERIOD`` s it hands one non-blocking turn to the executor for its timers, parameter
services and anything else. A turn dispatches one ready entity (timers first, then the
subscriptions that were ready, whose callbacks drain their topics), so a timer or service waits
at most about (ready topics + 1) turns, about 0.1 s. ``executor: events`` spins the
EventsExecutor instead (no MessageInfo there: the log's publish time is then the receive
time).

Realtime: the control links (``protocol.wire.CONTROL_LINKS``, states and commands) come first.
Of the ready topics of a wait, those are taken before the observer topics (``/clock``, the
controller's reference, weights and diagnostics, the attacker's record, ``/diagnostics``), and
``run --realtime-priority P`` runs the recorder under SCHED_FIFO below the loop
(``realtime_priority``, see :mod:`.base`), so that the other processes of a loaded machine
cannot starve it. When every expected node is done and only observer topics miss messages, the
recorder does not wait ``finish_timeout`` s for them once the nodes have left the graph (what
they sent and no reader acknowledged went with them): it closes the log (``complete`` false,
``control_links_complete`` true), warns naming the observer topics and their losses and exits 0,
so that ``run`` computes the metrics (they need the states and commands whole, see
:mod:`..analysis.runlog`). A control link with a loss is exit 1, as in lockstep, where every
loss is.

Counts received per topic are logged at the end and written as the ``recorder`` metadata record
(with the senders' counts and ``complete``): ``received:<topic>`` every message written,
``accepted:<topic>`` those that count against the senders' ``sent:<node>:<topic>`` — with a
scenario, a message that carries a step counts once per step 0..N and only if the suite's parsers
accept it, so a flood of malformed, stale, duplicate or future messages from elsewhere on the
domain (still written: the log is the wire) neither fakes completeness nor hides a loss —
``foreign:<topic>`` the rest, ``lost:<topic>`` what the senders sent that the recorder did
not count (sent - accepted, where positive) and ``control_links_complete`` whether the control
links lost nothing. In sim time a foreign message is logged at the latest /clock.
"""
from __future__ import annotations

import datetime as _dt
import os
import time

from rclpy.exceptions import NameValidationException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_node_name import validate_node_name
from std_msgs.msg import Float64MultiArray
import yaml

from .base import SuiteNode
from .parameter_spec import NICENESS
from .parameters import ConfigError
from .process import console_main, EXIT_ERROR, EXIT_OK, for_each_thread, run_node
from .recorder_ledger import RecordLedger
from .recorder_messages import (FINAL_BOOKKEEPING, is_bookkeeping, is_control_link, known_type,
                                KNOWN_TYPES, MessageReader)
from .. import __version__
from ..io.mcap.qos_yaml import qos_profiles_yaml
from ..protocol import messages
from ..protocol.qos import LATCHED_QOS
from ..protocol.wire import F64

DRAIN_LIMIT = 1000     # messages taken per topic in one go (bounds a callback under a flood)
RECORDER_DEPTH = 10000  # keep-last depth of the recorder's data subscriptions (qos_for)
SIGNAL_DRAIN = 2.0     # s: on SIGINT/SIGTERM, take arriving messages for at most this long...
SIGNAL_QUIET = 0.3     # s: ...and stop once none came for this long (6 heartbeat periods:
#                        a sample the transport dropped comes back by repair)
SERVICE_PERIOD = 0.01  # s between the executor's turns (timers, parameter services)
PROGRESS_STRIDE = 50   # steps between ~/progress publications, at the most
PROGRESS_PERIOD = 0.02  # s: ~/progress also goes out this often while it moves
OBSERVER_GRACE = 1.0   # s: only observer topics missing, every expected node gone this long: close


class RecorderNode(SuiteNode):
    node_name = 'recorder'
    needs_scenario = False
    # single_threaded: the recorder's own wait set takes each message with its MessageInfo, so
    # the log carries the DDS source timestamp (when the sender published), not the time the
    # recorder got round to it; the SingleThreadedExecutor serves timers and services (spin_once)
    default_executor = 'single_threaded'

    def __init__(self):
        super().__init__(self.node_name)
        # imported here: colcon installs no PyPI requirements, and mcap may be missing
        try:
            from ..io.mcap.writer import McapRunWriter
            from ..protocol.serialization import get_message_class
        except ModuleNotFoundError as exc:
            if not (exc.name or '').startswith('mcap'):
                raise
            # colcon does not install PyPI requirements and rosdep has no key for mcap
            raise ConfigError(f'the Python package {exc.name!r} is not installed: '
                              'pip install mcap (see README, ROS install)') from None
        self._get_class = get_message_class
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
        self.output = self.declare('output', f'runs/recording_{stamp}.mcap')
        self.topics_param = self.declare('topics')
        self.exclude = set(self.declare('exclude'))
        self.expect_nodes = [n if n.startswith('/') else '/' + n
                             for n in self.declare('expect_nodes')]
        self.finish_timeout = self.declare('finish_timeout')
        self.discovery_period = self.declare('discovery_period')
        time_source = self.declare('time_source')
        extra = self.declare('metadata')
        if time_source not in ('sim', 'wall', 'auto'):
            raise ConfigError(f'time_source: expected sim, wall or auto, got {time_source!r}')
        if time_source == 'auto':
            time_source = 'sim' if (self.period is not None and self.lockstep) else 'wall'
        if time_source == 'sim' and self.period is None:
            raise ConfigError('time_source sim needs a scenario (its control period)')
        self.sim_time = time_source == 'sim'
        self.reader = MessageReader(self, self.sim_time)
        metadata = {}
        if extra:
            try:
                loaded = yaml.safe_load(extra) or {}
            except yaml.YAMLError as exc:
                raise ConfigError(f'metadata is not valid YAML: {exc}') from None
            if not isinstance(loaded, dict) or not all(isinstance(v, dict)
                                                       for v in loaded.values()):
                raise ConfigError('metadata: expected a mapping of name -> {key: value}')
            metadata = {str(k): {str(a): str(b) for a, b in v.items()} for k, v in loaded.items()}
        if self.scenario is not None:
            metadata.setdefault('scenario', {})
            metadata['scenario'].update({'name': self.scenario['name'],
                                         'yaml': yaml.safe_dump(self.scenario, sort_keys=False)})
        info = metadata.setdefault('rl_attack_control', {})
        info.update({'recorder': self.get_fully_qualified_name(), 'version': __version__,
                     'mode': self.mode, 'time_source': time_source})
        # lockstep: nice 0. The flow control ties the loop to the recorder anyway (measured
        # through run: no throughput difference), and a recorder that lags when the run is
        # stopped holds every node until it has acknowledged what they sent (common.on_signal)
        self.niceness = self.declare('niceness', 0 if self.lockstep else NICENESS)
        if not str(self.output).strip():
            raise ConfigError('output: an MCAP path is required')
        # every parameter is checked before the file is opened (truncated): a misspelt one, or
        # a name that is none, must not cost an existing log
        self.check_unknown_parameters()
        self.check_names()
        # an output that cannot be written fails here (exit 2, naming the path), not at the end
        self.writer = McapRunWriter(self.output, metadata=metadata)
        self.ledger = RecordLedger()
        self.subs = {}
        self._wait_set = None     # (wait set, [subscription handles], {handle pointer: topic})
        self._next_service = 0.0
        self._progress_topics = None   # stepped topics the nodes report sending (cached)
        self.progress = None      # step published on ~/progress
        self._progress_at = 0.0
        self.all_done_at = None
        self._seen_nodes = set()          # expected nodes seen in the graph (check_gone)
        self._gone_since = {}
        self._all_gone_at = None          # every expected node out of the graph since (nodes_gone)
        self._graph_checked = -1e9
        own = self.get_fully_qualified_name().rstrip('/')
        self.exclude |= {f'{own}/sent_counts', f'{own}/rejected', f'{own}/progress'}
        self.progress_pub = None
        if self.scenario is not None and self.lockstep:
            self.progress_pub = self.create_publisher(Float64MultiArray, '~/progress', LATCHED_QOS)
            self.create_timer(PROGRESS_PERIOD, self.report_progress)
        for topic in self.topics_param:
            self.add(topic, known_type(topic))
        if not self.topics_param:
            # every topic: the suite's own are subscribed at once (their types are known), so
            # that nothing of a run is missed while the graph is still being discovered
            for topic in list(KNOWN_TYPES) + ['/plant/timing'] + [
                    f'/{n}/{t}' for n in ('plant', 'controller', 'attacker')
                    for t in ('sent_counts', 'rejected', 'safety')]:
                self.add(topic, known_type(topic))
            self.create_timer(self.discovery_period, self.discover)
            self.discover()
        else:
            missing = [t for t in self.topics_param if t not in self.subs]
            if missing:
                self.create_timer(self.discovery_period, self.discover)
        for node in self.expect_nodes:
            topic = node.rstrip('/') + '/sent_counts'
            if topic not in self.subs:
                self.add(topic, F64)
        self.create_timer(0.1, self.check_complete)
        if self.niceness:
            # every thread: DDS's and the MCAP writer's exist already, os.nice would miss them
            _, error = for_each_thread(lambda t: os.setpriority(
                os.PRIO_PROCESS, t, os.getpriority(os.PRIO_PROCESS, t) + self.niceness))
            if error is not None:
                self.get_logger().warning(f"cannot lower the recorder's priority: {error}")
        self.get_logger().info(
            f"recording to {self.output} ({'sim' if self.sim_time else 'wall'} time"
            + (f', nice +{self.niceness})' if self.niceness else ')'))

    # ------------------------------------------------------------------ subscriptions
    def qos_for(self, topic):
        if is_bookkeeping(topic):
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        infos = self.get_publishers_info_by_topic(topic)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        # a reader's keep-last history is shared by every writer on the topic: deep enough that
        # a flood from elsewhere on the domain does not push the suite's messages out of it
        # before they are taken (test_flood lost 325 of 1001 states once with 1000)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORDER_DEPTH,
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
            self.get_logger().warning(f'not recording {topic}: {exc}', throttle_duration_sec=10.0)
            return
        self.reader.add(topic, type_name, cls)
        self.ledger.add(topic)

        if self.executor_kind == 'events':
            # rclpy 7.1's EventsExecutor fails (SystemError) on callbacks that take a MessageInfo
            def callback(data, topic=topic):
                self.on_message(topic, data, None)
                self.report_progress()
        else:
            # the executor's turn (spin_once) may find a message first
            def callback(data, info, topic=topic):
                self.on_message(topic, data, info)
                self.drain(topic)
                self.report_progress()

        self.subs[topic] = self.create_subscription(cls, topic, callback, self.qos_for(topic),
                                                    raw=True)
        self._wait_set = None
        self._progress_topics = None

    def spin_once(self, executor, timeout_sec):
        """
        Take every ready topic's backlog from the recorder's own wait set.

        Wait on the recorder's own wait set of its subscriptions and take every ready topic's
        backlog; every SERVICE_PERIOD s a non-blocking turn of the executor instead (module
        docstring).
        """
        if self.executor_kind == 'events':
            executor.spin_once(timeout_sec=timeout_sec)
            return
        now = time.monotonic()
        if now >= self._next_service:
            self._next_service = now + SERVICE_PERIOD
            executor.spin_once(timeout_sec=0)
            return
        if not self.subs:                 # rcl refuses an empty wait set
            executor.spin_once(timeout_sec=timeout_sec)
            return
        if self._wait_set is None:
            handles = [sub.handle for sub in self.subs.values()]
            self._wait_set = (_rclpy.WaitSet(len(handles), 0, 0, 0, 0, 0, self.context.handle),
                              handles, {sub.handle.pointer: t for t, sub in self.subs.items()})
        wait_set, handles, topics = self._wait_set
        # rcl_wait leaves only the ready entities in the set: they are added again every time
        wait_set.clear_entities()
        for handle in handles:
            wait_set.add_subscription(handle)
        wait_set.wait(int(min(timeout_sec, self._next_service - now) * 1e9))
        ready = [topics[p] for p in wait_set.get_ready_entities('subscription')]
        if not self.lockstep:
            # the control links first: short of CPU, the observer topics are to fall behind
            ready.sort(key=lambda t: not is_control_link(t))
        for topic in ready:
            self.drain(topic)
        self.report_progress()

    def drain(self, topic):
        """Take what is waiting on ``topic`` now, each with its MessageInfo; returns how many."""
        sub = self.subs.get(topic)
        if sub is None:
            return 0
        for taken in range(DRAIN_LIMIT):
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, True)
            if got is None:
                return taken
            self.on_message(topic, got[0], got[1])
        return DRAIN_LIMIT

    def report_progress(self):
        """
        Publish ``~/progress`` (module docstring) when due.

        When it moved by PROGRESS_STRIDE steps, or at all in the last PROGRESS_PERIOD s.
        """
        if self.progress_pub is None:
            return
        if self._progress_topics is None:
            self._progress_topics = [t for t in self.ledger.sent_topics()
                                     if self.reader.kinds.get(t, 'unstepped') != 'unstepped']
        if not self._progress_topics:
            return
        step = min(self.ledger.contiguous.get(t, -1) for t in self._progress_topics)
        if step < 0 or (self.progress is not None and step <= self.progress):
            return
        now = time.monotonic()
        if self.progress is not None and step - self.progress < PROGRESS_STRIDE \
                and now - self._progress_at < PROGRESS_PERIOD:
            return
        self.progress, self._progress_at = step, now
        self.progress_pub.publish(messages.sectioned_array(
            [('step', step), ('steps', self.steps), ('period', self.period)]))

    def discover(self):
        wanted = set(self.topics_param)
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.exclude or not types:
                continue
            if wanted and topic not in wanted:
                continue
            self.add(topic, types[0])

    # ------------------------------------------------------------------ messages
    def check_names(self):
        """
        Check that ``topics``, ``exclude`` and ``expect_nodes`` hold valid ROS names.

        A topic that is none was never recorded, without a word; a node name that is none
        failed after the output had been truncated.
        """
        for key, names in (('topics', self.topics_param), ('exclude', sorted(self.exclude))):
            for name in names:
                try:
                    self.resolve_topic_name(name)
                # rcl's RCLError (a RuntimeError) for a name it cannot expand
                except (NameValidationException, RuntimeError) as exc:
                    raise ConfigError(f'{key}: {name!r} is not a topic name: {exc}') from None
        for name in self.expect_nodes:
            namespace, _, base = name.rpartition('/')
            try:
                validate_namespace(namespace or '/')
                validate_node_name(base)
            except NameValidationException as exc:
                raise ConfigError(f'expect_nodes: {name!r} is not a node name: {exc}') from None

    def on_message(self, topic, data, info):
        if self.writer.closed:
            return
        if not self.writer.has_topic(topic):
            infos = self.get_publishers_info_by_topic(topic)
            offered = qos_profiles_yaml([i.qos_profile for i in infos]) if infos else None
            self.writer.add_topic(topic, self.reader.types[topic], offered)
        # publish time: the writer's source timestamp; the receive time when the executor gives
        # no MessageInfo (events)
        publish_ns = int(info.get('source_timestamp') or 0) if isinstance(info, dict) \
            else time.time_ns()
        msg = self.reader.decode(topic, data)
        step, valid = self.reader.classify(topic, msg)
        log_ns = self.reader.log_time(topic, msg, step, valid)
        self.writer.write(topic, data, log_ns, publish_ns or log_ns)
        self.ledger.count(topic, step, valid)
        if topic.endswith('/sent_counts') and msg is not None:
            self.on_counts(topic, msg)
        elif topic.endswith(FINAL_BOOKKEEPING) and msg is not None:
            try:
                step, _ = messages.parse_counters(msg)
            except messages.Rejected:
                return
            self.ledger.count_final(topic, step)

    def on_counts(self, topic, msg):
        node = topic[: -len('/sent_counts')]
        try:
            step, counts = messages.parse_counters(msg)
        except messages.Rejected as exc:
            self.reject(topic, exc)
            return
        bad = [t for t, c in counts.items() if c < 0 or not float(c).is_integer()]
        if bad:
            self.reject(topic, messages.Rejected('malformed', f'data[{bad[0]}]', 'a count must '
                                                 f'be a whole number >= 0, got {counts[bad[0]]}'))
            return
        self._seen_nodes.add(node)        # it was there, even if it left between graph checks
        self.ledger.report(node, step, counts)
        self._progress_topics = None          # about once a second per node: cheap to redo

    # ------------------------------------------------------------------ completion
    def missing(self):
        """Return what the log still lacks: key -> (have, want), see RecordLedger.missing."""
        return self.ledger.missing(self.subs, self.count_publishers)

    def check_gone(self, now):
        """
        Close the log incomplete when an expected node left without reporting done.

        An expected node that was in the graph and left without reporting done (killed, or
        stopped before its final counts reached us) cannot finish the log: after
        ``finish_timeout`` s gone, close it incomplete (exit 1) instead of waiting for ever. A
        node not seen yet is waited for: it may simply be started later.
        """
        if now < self._graph_checked + 1.0:
            return
        self._graph_checked = now
        present = {ns.rstrip('/') + '/' + name for name, ns in
                   self.get_node_names_and_namespaces()}
        for node in self.expect_nodes:
            if self.ledger.node_done.get(node):
                continue
            if node in present or node not in self._seen_nodes:
                if node in present:
                    self._seen_nodes.add(node)
                self._gone_since.pop(node, None)
                continue
            since = self._gone_since.setdefault(node, now)
            if now - since > self.finish_timeout:
                self.get_logger().error(
                    f'{node} left the graph {now - since:.1f} s ago without reporting done '
                    f'(finish_timeout {self.finish_timeout:g} s): closing the log incomplete')
                self.close(False)
                self.finish(EXIT_ERROR)
                return

    def check_complete(self):
        if self.done or not self.expect_nodes:
            return
        if not all(self.ledger.node_done.get(n) for n in self.expect_nodes):
            self.check_gone(time.monotonic())
            return
        now = time.monotonic()
        if self.all_done_at is None:
            self.all_done_at = now
        missing = self.missing()
        if not missing:
            self.close(True)
            self.finish(EXIT_OK)
        elif not self.lockstep and not any(is_control_link(t) for t in missing) \
                and (self.nodes_gone(now) or now - self.all_done_at > self.finish_timeout):
            self.get_logger().warning(
                'the control links are complete; observer topics lost messages (received/'
                'sent): ' + ', '.join(f'{t} {have}/{want}' for t, (have, want) in missing.items()))
            self.close(False)
            self.finish(EXIT_OK)
        elif now - self.all_done_at > self.finish_timeout:
            self.get_logger().error('messages missing after every node was done: ' + ', '.join(
                f'{t} {have}/{want}' for t, (have, want) in missing.items()))
            self.close(False)
            self.finish(EXIT_ERROR)

    def nodes_gone(self, now):
        """
        Tell whether every expected node has been out of the graph for OBSERVER_GRACE s.

        What it sent and no reader acknowledged has gone with its writers: nothing more can
        come.
        """
        present = {ns.rstrip('/') + '/' + name for name, ns in
                   self.get_node_names_and_namespaces()}
        if any(node in present for node in self.expect_nodes):
            self._all_gone_at = None
            return False
        if self._all_gone_at is None:
            self._all_gone_at = now
        return now - self._all_gone_at >= OBSERVER_GRACE

    def close(self, complete):
        if self.writer.closed:
            return
        try:
            self.writer.add_metadata('recorder', self.ledger.record(self.subs, complete))
        except ValueError:
            pass
        self.writer.close()
        received = self.ledger.received
        self.get_logger().info(f'wrote {self.output}: {sum(received.values())} messages; '
                               + ', '.join(f'{t} {c}' for t, c in sorted(received.items()) if c))
        foreign = {t: c for t, c in sorted(self.ledger.foreign.items()) if c}
        if foreign:
            self.get_logger().warning(
                'messages no suite node would send (invalid, out of range or repeated steps), '
                'written but not counted: ' + ', '.join(f'{t} {c}' for t, c in foreign.items()))

    def on_signal(self, signum):
        # what DDS has delivered, or is still handing over from its receive threads, is part of
        # the run: take it until nothing more comes for SIGNAL_QUIET s (at most SIGNAL_DRAIN s;
        # the recorder can be some way behind when the run is stopped)
        deadline = quiet_until = time.monotonic()
        deadline += SIGNAL_DRAIN
        quiet_until += SIGNAL_QUIET
        while time.monotonic() < min(deadline, quiet_until):
            if sum(self.drain(topic) for topic in list(self.subs)):
                quiet_until = time.monotonic() + SIGNAL_QUIET
            else:
                time.sleep(0.01)
        complete = not self.expect_nodes or not self.missing() and all(
            self.ledger.node_done.get(n) for n in self.expect_nodes)
        self.close(complete)
        # recording until a signal is the normal end without expect_nodes; with them, a signal
        # before they were done stopped the recording short, as 128 + signal says for any node
        return EXIT_OK if complete else 128 + signum

    def close_outputs(self):
        # run_node calls it before destroying the node; a no-op once the run closed the log
        self.close(False)


def main(args=None):
    return run_node(RecorderNode, args)


if __name__ == '__main__':
    console_main(RecorderNode)
