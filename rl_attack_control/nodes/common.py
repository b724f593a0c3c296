"""What every node of the suite shares: parameters, QoS, validation counters, discovery waits,
the per-topic sent counts, and a ``main`` that shuts down cleanly on SIGINT/SIGTERM.

Parameters common to every node (all declared with a descriptor, all read-only):

``scenario``            resolved scenario as a YAML string (``yaml.safe_dump(load_scenario(...))``);
                        takes precedence over ``scenario_file``
``scenario_file``       path of a scenario YAML; a relative path is looked up in the current
                        directory, then in the package's share directory (``ros2 pkg prefix``
                        ``rl_attack_control``/share/rl_attack_control), then in the source tree.
                        Neither given: plant, controller and attacker run the shipped default,
                        config/scenarios/paper_manipulator.yaml of the share directory (SPEC §6)
``overrides``           ``key=value`` strings applied to ``scenario_file`` like ``--set``
``joints``              joint names (default: the scenario's ``plant.joints``)
``mode``                ``lockstep`` | ``realtime`` (default: the scenario's ``timing.mode``)
``wait_for_subscribers`` ``topic=count`` strings: before its first message (and, for the
                        controller and attacker, before it subscribes to the link that triggers
                        it) the node waits until each of these publishers has matched at least
                        ``count`` subscriptions. ``topic`` is the name used in code
                        (``joint_states``, ``~/diagnostics``) or the resolved name.
``discovery_timeout``   seconds to wait for that (0 = forever); exit code 3 when exceeded
``status_period``       seconds between ``~/sent_counts`` / ``~/rejected`` publications
``wait_for_peers``      lockstep (default true): a node publishes the first message of a link of
                        the loop only once the link's writer has matched every reader the ROS graph
                        shows and one of those readers is a node that publishes the loop's next
                        link (plant: a reader of joint_states publishes the command topic;
                        controller: a reader of its command topic publishes its state topic;
                        attacker likewise on each side). So nodes started by hand, in any order,
                        with a recorder or ``ros2 topic echo`` listening, never lose step 0.
                        ``run`` relies on exact ``wait_for_subscribers`` counts as well.
``executor``            ``events`` (default: ``rclpy.experimental.EventsExecutor``, which cuts the
                        cost of a lockstep step roughly in half) | ``single_threaded``
                        (``SingleThreadedExecutor``); see :func:`make_executor`
``realtime_priority``   realtime mode: run every thread of the process (the executor's, Fast
                        DDS's) under ``SCHED_FIFO`` at this priority, 1..99, as ros2_control's
                        controller_manager runs its loop (0 = normal scheduling, the default).
                        Needs CAP_SYS_NICE or an rtprio limit; refused, the node warns and runs
                        on. Ignored in lockstep, where the loop keeps both cores busy and would
                        starve everything else. See :meth:`SuiteNode.apply_realtime_priority`

Bookkeeping topics of every node (reliable, transient_local, depth 1: a late ``ros2 topic echo``
sees the latest): ``~/rejected`` — sections ``step`` then one count per reason of
:data:`rl_attack_control.messages.REASONS`; ``~/sent_counts`` — sections ``step``, ``done``
(1 on the node's last message) then one count per data topic it publishes (resolved name).

DDS: unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` (or ``FASTDDS_DEFAULT_PROFILES_FILE``) is set, each
node points Fast DDS at a profile whose only setting is a 50 ms heartbeat period for reliable
writers (default 3 s), so the final acknowledgements a node waits for before exiting arrive at
once (:data:`FASTDDS_PROFILE`, written to the temp directory).

Safety (plant, controller): ``~/safety`` (latched like ``~/rejected``) — sections ``step`` then
one count per safety event kind of the node (its module docstring lists them); and on each
safety event a ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` (the topic
rqt_robot_monitor and the diagnostic aggregator read), status name ``<node>: safety``, level
WARN for a degraded loop (stale state, command timeout), ERROR for a stop, OK on recovery.

Exit codes: 0 the run is done (or a recorder was stopped with its log complete), 1 an error
(a recorder whose expected node left without reporting done too), 2 bad parameters or
scenario, 3 discovery timeout, 4 lockstep stall (``step_timeout``), 5 stopped for safety (the
plant's state left ``state_bound`` or became non-finite), 128 + signal number when
stopped by SIGINT/SIGTERM before the run was done (after a clean shutdown).
"""
from __future__ import annotations

import gc
import math
import os
import signal
import sys
import time
import traceback
from pathlib import Path

import rclpy
import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import (InvalidParameterValueException, NameValidationException,
                              ParameterException, ParameterUninitializedException)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray

from .. import messages
from ..io import cdr
from ..core.scenario import ScenarioError, build, load_scenario
from .default_scenario import DEFAULT_SCENARIO, default_scenario_path
from .robot_time import RobotTime

PACKAGE = "rl_attack_control"

#: control links and data topics: reliable, volatile, keep_last 1000. The writer's history is the
#: window in which a reader that stalled (a recorder starved of CPU on a loaded machine, its
#: datagrams dropped) can still get the samples resent: at 1000 steps/s, keep_last 100 lost
#: blocks of 40-400 consecutive steps from the recorder in about one 1 kHz run in three; 1000
#: (one second) lost none (benchmarks/loop_rate.py)
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: subscriptions of the control links: reliable, keep_all. A reader's keep_last history is shared
#: by every writer on the topic, so a flood from elsewhere could push the real message of a step
#: out of it before the node takes it (and stall a lockstep run); with keep_all a full history
#: refuses new samples instead, and reliable writers resend theirs. Matches any reliable writer.
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: subscriptions of the control links in realtime: only the newest sample is kept, as
#: ros2_control's realtime buffer keeps only the latest command. A node that fell behind (a
#: scheduling hiccup) then acts on the freshest state or command instead of working through a
#: backlog of old ones, each answered too late to be of use (measured: with keep_all, one 20 ms
#: stall at 1 kHz made every following command miss its period).
LATEST_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
#: bookkeeping topics (~/rejected, ~/sent_counts, /plant/timing): latest value latched
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

EXIT_OK, EXIT_ERROR, EXIT_CONFIG, EXIT_DISCOVERY, EXIT_STALL = 0, 1, 2, 3, 4
SIGNAL_ACK_TIMEOUT = 2.0   # s at most that a node stopped by a signal waits for acknowledgements
EXIT_UNSAFE = 5

#: values of the ``executor`` parameter; see :func:`make_executor`
EXECUTORS = ("events", "single_threaded")
DEFAULT_EXECUTOR = "events"
#: every parameter some node of the suite declares (test_graph keeps this in step with
#: the ``self.param`` calls): a name of another node, in a params file shared by nodes, is not a
#: misspelling of one of this node's
SUITE_PARAMETERS = frozenset({
    "ack_timeout", "command_timeout", "discovery_period", "discovery_timeout", "effort_limit",
    "exclude", "executor", "expect_adversarial_input", "expect_nodes", "finish_timeout",
    "input", "joints", "loop", "metadata", "mode", "niceness", "on_stale", "output",
    "overrides", "rate", "realtime_priority", "recorder_progress_topic", "recorder_window",
    "scenario", "scenario_file", "stale_timeout", "state_bound", "status_period",
    "step_timeout", "time_source", "topics", "use_diagnostics", "wait_for_peers",
    "wait_for_subscribers"})
#: parameters rclpy or ROS tools handle themselves (quality-of-service overrides and the like)
OTHER_PARAMETER_PREFIXES = ("qos_overrides.", "use_sim_time", "start_type_description_service")
#: why changing use_sim_time at runtime is refused (the set fails; at start it is honoured)
SIM_TIME_FIXED = ("use_sim_time is read at start (SPEC §6): set it with -p use_sim_time:=true or "
                  "in the params file; changed at runtime it would move the loop's timers and "
                  "watchdogs to another clock mid-run")
#: realtime: how far (s) a state's step may run ahead of the wall-clock time since the first
#: accepted state (covers a first state held up by a stall of the machine, 30-140 ms seen here)
REALTIME_LEAD = 0.5
#: s a node's shutdown (executor, node, rclpy) may take before the process exits anyway
TEARDOWN_TIMEOUT = 10.0
#: lockstep: s a node waits for a message before it checks that something still publishes it
PEER_GRACE = 2.0
#: what the graph calls the node of an endpoint whose node information has not arrived yet
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"


class ConfigError(ValueError):
    """A parameter is wrong; the node exits with code 2."""


def resolve_scenario_path(path: str) -> Path:
    """A scenario path as given, else relative to CWD, the package share dir, the source tree
    (:func:`..api.common.find_scenario`); ConfigError naming where it looked."""
    from ..api.common import find_scenario, scenario_places
    found = find_scenario(path)
    if found.is_file():
        return found
    places = ", ".join(str(p) for p in scenario_places())
    raise ConfigError(f"scenario_file {path!r} not found (looked in: {places})")


def descriptor(description, *, read_only=True, floating=None, integer=None, constraints=""):
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=constraints)
    if floating is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(floating[0]),
                                                     to_value=float(floating[1]), step=0.0)]
    if integer is not None:
        d.integer_range = [IntegerRange(from_value=int(integer[0]), to_value=int(integer[1]), step=1)]
    return d


def parse_counts(entries, what="wait_for_subscribers"):
    out = {}
    for entry in entries or []:
        name, sep, count = str(entry).rpartition("=")
        if not sep or not name:
            raise ConfigError(f"{what}: expected 'topic=count', got {entry!r}")
        try:
            out[name.strip()] = int(count)
        except ValueError:
            raise ConfigError(f"{what}: count of {name!r} is not an integer: {count!r}") from None
    return out


class SuiteNode(RobotTime, Node):
    """Base of the suite's nodes (see the module docstring for the common parameters)."""

    needs_scenario = True
    default_executor = DEFAULT_EXECUTOR

    def __init__(self, name):
        super().__init__(name)
        self.add_on_set_parameters_callback(self._refuse_sim_time)
        self._sim_time_at_start = self.on_sim_time
        self.time_origin_ns = None              # realtime: stamp of step 0 (robot_time)
        self.done = False
        self.exit_code = EXIT_OK
        self._finishing = False
        self._ready = False
        self._pubs = {}            # code name -> publisher (data topics, counted)
        self._topic_of = {}        # publisher -> its resolved name (send runs every step)
        self._sent = {}            # resolved name -> count
        self._rejected = {r: 0 for r in messages.REASONS}
        self._rejected_dirty = True        # the first status publishes the (zero) counts
        self._warned = {}
        self._status_step = 0
        self._links_ok = set()
        self._deferred = []
        self._deferred_timer = None
        self._safety = {}          # safety event kind -> count (declare_safety)
        self._safety_dirty = False
        self._safety_pub = None
        self._diagnostics_pub = None
        self._final_pubs = []      # bookkeeping writers (latched), acknowledged at the end too
        self._last_state_at = -float("inf")     # monotonic time of the last accepted state
        self._first_state = None                # realtime: (step, monotonic time) of the first
        self._parameters_checked = False
        self._unpublished = set()               # topics reported as without a publisher
        self._writers = {}                      # topic -> writer gids while the loop moved
        self._seen_writers = {}                 # topic -> writer gids at the last check
        self._joiners_step = None               # the step report_joiners last saw waiting
        self._declare_common()
        self._load_scenario()
        self._rejected_pub = self.create_publisher(Float64MultiArray, "~/rejected", LATCHED_QOS)
        self._counts_pub = self.create_publisher(Float64MultiArray, "~/sent_counts", LATCHED_QOS)
        self._final_pubs += [self._rejected_pub, self._counts_pub]
        self._status_timer = self.create_timer(self.status_period, self._publish_status)

    # ------------------------------------------------------------------ parameters
    def param(self, name, default, description, **kw):
        """Declare a parameter; list defaults may be empty (typed by ``type_``)."""
        type_ = kw.pop("type_", None)
        desc = descriptor(description, **kw)
        if type_ is not None:
            self.declare_parameter(name, type_, desc)
            try:
                value = self.get_parameter(name).value
            except ParameterUninitializedException:
                value = None
            return list(default) if value is None else value
        if isinstance(default, float):
            # a double that also takes an integer (-p rate:=2): rclpy checks the range of a
            # double only, so it is checked here too; the descriptor keeps it for `param describe`
            desc.dynamic_typing = True
            low, high = kw.get("floating") or (-float("inf"), float("inf"))
            try:
                value = self.declare_parameter(name, default, desc).value
            except InvalidParameterValueException:
                given = self._parameter_overrides.get(name)
                value = given.value if given is not None else default
                raise ConfigError(f"{name}: must be in [{low}, {high}], got {value}") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{name}: expected a number, got {value!r}")
            value = float(value)
            if not low <= value <= high:
                raise ConfigError(f"{name}: must be in [{low}, {high}], got {value}")
            return value
        return self.declare_parameter(name, default, desc).value

    def _declare_common(self):
        self.scenario_text = self.param(
            "scenario", "", "resolved scenario as a YAML string (yaml.safe_dump of load_scenario); "
            "takes precedence over scenario_file")
        self.scenario_file = self.param(
            "scenario_file", "", "scenario YAML file; relative paths are looked up in the CWD, "
            "the package share directory, then the source tree")
        self.overrides = self.param("overrides", [], "'key=value' overrides applied to "
                                    "scenario_file, as --set", type_=Parameter.Type.STRING_ARRAY)
        self.joints_param = self.param("joints", [], "joint names, in state order "
                                       "(default: the scenario's plant.joints)",
                                       type_=Parameter.Type.STRING_ARRAY)
        self.mode_param = self.param("mode", "", "'lockstep' or 'realtime' (default: the scenario's "
                                     "timing.mode)", constraints="lockstep | realtime | empty")
        self.wait_for = parse_counts(self.param(
            "wait_for_subscribers", self.default_wait_for(),
            "'topic=count': wait until each of these publishers has matched count subscriptions "
            "before the first message", type_=Parameter.Type.STRING_ARRAY))
        self.discovery_timeout = self.param("discovery_timeout", 0.0, "seconds to wait for "
                                            "wait_for_subscribers (0 = forever)",
                                            floating=(0.0, 3600.0))
        self.status_period = self.param("status_period", 1.0, "seconds between ~/sent_counts and "
                                        "~/rejected publications", floating=(0.01, 60.0))
        self.wait_for_peers = self.param(
            "wait_for_peers", True, "lockstep: before the first message on a reply link, wait until "
            "every reader the graph knows of is matched and one of them is the node that answers")
        self.ack_timeout = self.param("ack_timeout", 5.0, "seconds to wait, at the end, for "
                                      "reliable subscribers to acknowledge", floating=(0.0, 60.0))
        self.executor_kind = self.param(
            "executor", self.default_executor, "executor that spins this node: 'events' "
            "(rclpy.experimental.EventsExecutor) or 'single_threaded' (SingleThreadedExecutor)",
            constraints=" | ".join(EXECUTORS))
        if self.executor_kind not in EXECUTORS:
            raise ConfigError(f"executor: expected one of {', '.join(EXECUTORS)}, "
                              f"got {self.executor_kind!r}")
        self.realtime_priority = self.param(
            "realtime_priority", 0, "realtime mode: SCHED_FIFO priority of every thread of this "
            "node's process (0 = normal scheduling)", integer=(0, 99))

    def spin_once(self, executor, timeout_sec):
        """One turn of :func:`run_node`'s loop (a node may wait on its own wait set)."""
        executor.spin_once(timeout_sec=timeout_sec)

    def default_wait_for(self):
        return []

    def _load_scenario(self):
        if self.scenario_text:
            try:
                raw = yaml.safe_load(self.scenario_text)
            except yaml.YAMLError as exc:
                raise ConfigError(f"parameter scenario is not valid YAML: {exc}") from None
            self.scenario = load_scenario(raw)
        elif self.scenario_file:
            self.scenario = load_scenario(resolve_scenario_path(self.scenario_file), self.overrides)
        elif self.needs_scenario:
            path = default_scenario_path()
            self.get_logger().info(f"no scenario or scenario_file given: running the shipped "
                                   f"default scenario {DEFAULT_SCENARIO} ({path})")
            self.scenario = load_scenario(path, self.overrides)
        else:
            self.scenario = None
        if self.scenario is None:
            self.comp = None
            self.mode = self.mode_param or "lockstep"
            self.joints = list(self.joints_param)
            self.period = None
        else:
            self.comp = build(self.scenario)
            self.period = self.comp.period
            self.steps = self.comp.steps
            plant = self.comp.plant
            self.n, self.m, self.p = plant.n, plant.m, plant.p
            self.mode = self.mode_param or self.scenario["timing"]["mode"]
            self.joints = list(self.joints_param) or list(self.scenario["plant"]["joints"])
            want = len(self.scenario["plant"]["joints"])
            if len(self.joints) != want or len(set(self.joints)) != want:
                raise ConfigError(f"joints: expected {want} distinct name(s), got {self.joints}")
        if self.mode not in ("lockstep", "realtime"):
            raise ConfigError(f"mode: expected 'lockstep' or 'realtime', got {self.mode!r}")
        self.lockstep = self.mode == "lockstep"

    # ------------------------------------------------------------------ publishing
    def data_publisher(self, msg_type, name, qos=CONTROL_QOS):
        pub = self.create_publisher(msg_type, name, qos)
        self._pubs[name] = pub
        self._sent.setdefault(pub.topic_name, 0)
        self._topic_of[pub] = pub.topic_name
        return pub

    def send(self, pub, msg):
        """Publish a message object or its CDR bytes (:mod:`..io.cdr`, the loop's hot path) and
        count it."""
        pub.publish(msg)
        self._sent[self._topic_of[pub]] += 1

    def loop_subscription(self, msg_type, name, callback):
        """A control-link subscription (:data:`INPUT_QOS` in lockstep, :data:`LATEST_INPUT_QOS`
        in realtime) that takes the serialized message (``raw=True``) and decodes it with
        :mod:`..io.cdr` into a view the parsers of :mod:`..messages` accept: rclpy's own
        conversion to a Python message costs several times more. Bytes that are not a CDR
        message of ``msg_type`` are counted ``malformed`` (field ``cdr.<field>``) and dropped."""
        qos = INPUT_QOS if self.lockstep else LATEST_INPUT_QOS
        decode = cdr.DECODERS[f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"]
        topic = self.resolve_topic_name(name)

        def on_data(data):
            try:
                msg = decode(data)
            except cdr.CdrError as exc:
                self.reject(topic, messages.Rejected("malformed", f"cdr.{exc.field}", exc.detail))
                return
            callback(msg)

        return self.create_subscription(msg_type, name, on_data, qos, raw=True)

    @property
    def sent_counts(self):
        return dict(self._sent)

    def _publish_status(self, done=False, final=False):
        """``~/rejected`` and ``~/safety`` when they changed, and on the last call (``done``,
        or ``final`` when stopped by a signal) even if not, so that the latched copies carry
        the step the node ended at; then ``~/sent_counts``."""
        if self._rejected_dirty or done or final:
            self._rejected_pub.publish(messages.counters(self._status_step, self._rejected))
            self._rejected_dirty = False
        if self._safety_pub is not None and (self._safety_dirty or done or final):
            self._safety_pub.publish(messages.counters(self._status_step, self._safety))
            self._safety_dirty = False
        counts = {"done": 1.0 if done else 0.0}
        counts.update(self._sent)
        self._counts_pub.publish(messages.counters(self._status_step, counts))

    # ------------------------------------------------------------------ validation
    def reject(self, topic, exc: messages.Rejected):
        """Count a refused message and warn (throttled per topic and reason, naming the field)."""
        self._rejected[exc.reason] += 1
        self._rejected_dirty = True
        key = (topic, exc.reason)
        now = time.monotonic()
        if now - self._warned.get(key, -1e9) >= 2.0:
            self._warned[key] = now
            self.get_logger().warning(
                f"rejected a message on {topic} ({exc.reason}, field {exc.field}): {exc.detail} "
                f"[{self._rejected[exc.reason]} {exc.reason} so far]")

    @property
    def rejected(self):
        return dict(self._rejected)

    def warn_throttled(self, key, text, every=2.0) -> bool:
        """Log a warning unless one with this ``key`` was logged less than ``every`` s ago."""
        now = time.monotonic()
        if now - self._warned.get(key, -1e9) < every:
            return False
        self._warned[key] = now
        self.get_logger().warning(text)
        return True

    def report_unpublished(self, topics, waiting=""):
        """Lockstep: warn (every 30 s, and WARN on /diagnostics) for each of ``topics`` that no
        node publishes any more while ``waiting`` (e.g. "step 12") waits for it: a peer that
        died leaves a lockstep node waiting, which must not be silent. A topic reported before
        that has a publisher again, or is no longer waited for, is logged and reported OK."""
        missing = set()
        for topic in topics:
            if self.count_publishers(topic):
                continue
            missing.add(topic)
            text = f"nothing publishes {topic} any more (its node left?): {waiting} waits for it"
            if self.warn_throttled(("unpublished", topic), text, every=30.0):
                # a status of its own: its OK must not clear a safety WARN or ERROR
                self.report_status("WARN", text, topic="peers")
        for topic in sorted(self._unpublished - missing):
            text = f"{topic}: published again, or no longer waited for"
            self.get_logger().info(text)
            self.report_status("OK", text, topic="peers")
        self._unpublished = missing

    def report_joiners(self, topics, step, armed=True):
        """Lockstep: a writer of one of ``topics`` that appeared while the loop stood still at
        ``step`` (the step the caller waits on, the same as at the last call) is a node
        restarted mid-run: it starts from step 0 and waits for a state that was sent before it
        existed, the loop stalls for good. Said as an ERROR (every 30 s) instead of the silence
        there was; the writers are learnt while the loop moves, or while the caller is not
        ``armed`` (no step past 0 waits)."""
        progressed = step != self._joiners_step
        self._joiners_step = step
        for topic in topics:
            infos = [i for i in self.get_publishers_info_by_topic(topic)
                     if i.node_name != UNKNOWN_NODE_NAME]
            gids = {bytes(i.endpoint_gid) for i in infos}
            previous = self._seen_writers.get(topic, gids)
            self._seen_writers[topic] = gids
            if progressed or not armed or topic not in self._writers:
                # a writer that replaced a known one between two checks (a fast respawn) is
                # not learnt; one that came while the others stayed (the loop's first) is
                self._writers[topic] = gids & previous if previous - gids else gids
                continue
            new = gids - self._writers[topic]
            if not new:
                continue
            names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                            if bytes(i.endpoint_gid) in new})
            text = (f"a new publisher of {topic} ({', '.join(names)}) appeared while step "
                    f"{step} waits: a node restarted mid-run cannot join a lockstep run (it "
                    f"starts from step 0); restart the run")
            if self.warn_throttled(("joined", topic), text, every=30.0):
                self.report_status("ERROR", text, topic="peers")

    # ------------------------------------------------------------------ safety
    def declare_safety(self, kinds):
        """Publish ``~/safety`` (one count per kind) and ``/diagnostics`` (see module docstring)."""
        from diagnostic_msgs.msg import DiagnosticArray
        self._safety = {k: 0 for k in kinds}
        self._safety_dirty = True
        self._safety_pub = self.create_publisher(Float64MultiArray, "~/safety", LATCHED_QOS)
        self._final_pubs.append(self._safety_pub)
        self._diagnostics_pub = self.data_publisher(DiagnosticArray, "/diagnostics")

    def count_safety(self, kind, n=1, *, total=None):
        """Add ``n`` to a safety count (or set it to ``total``)."""
        value = self._safety[kind] + n if total is None else total
        if value != self._safety[kind]:
            self._safety[kind] = value
            self._safety_dirty = True

    @property
    def safety(self):
        return dict(self._safety)

    def report_status(self, level, message, values=None, topic="safety"):
        """One ``DiagnosticStatus`` on ``/diagnostics``, named ``<node>: <topic>``: level 'OK' |
        'WARN' | 'ERROR'; ``values`` become its key/value pairs (after the safety counts).
        Stamped with the step time when the node has a scenario, else the wall clock."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        if self._diagnostics_pub is None:
            return
        status = DiagnosticStatus()
        status.level = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN,
                        "ERROR": DiagnosticStatus.ERROR}[level]
        status.name = f"{self.get_name()}: {topic}"
        status.message = str(message)
        status.hardware_id = self.get_fully_qualified_name()
        pairs = {"step": self._status_step, **self._safety, **(values or {})}
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in pairs.items()]
        array = DiagnosticArray()
        if self.period is not None:
            array.header.stamp = messages.step_stamp(self._status_step, self.period)
        else:
            array.header.stamp = messages.time_msg(time.time_ns())
        array.status = [status]
        self.send(self._diagnostics_pub, array)

    def gate_step(self, topic, step, expected, last):
        """Step check: lockstep wants exactly ``expected``; realtime anything newer than ``last``.

        Returns True to accept, else counts the rejection and returns False."""
        try:
            if step < 0:
                # a realtime node takes its first state as it comes: a negative one made it
                # expect steps the plant would never publish
                raise messages.Rejected("stale", "header.stamp", f"step {step} is before the "
                                        "run's first step, 0")
            if last is not None and step == last:
                raise messages.Rejected("duplicate", "header.stamp", f"step {step} was already received")
            if last is not None and step < last:
                raise messages.Rejected("stale", "header.stamp", f"step {step} is older than the last "
                                        f"accepted step {last}")
            if self.lockstep and step != expected:
                if step < expected:
                    raise messages.Rejected("stale", "header.stamp", f"step {step}, expected {expected}")
                raise messages.Rejected("future", "header.stamp", f"step {step}, expected {expected}")
            if not self.lockstep and expected is not None and step > expected:
                raise messages.Rejected("future", "header.stamp", f"step {step} is beyond {expected}")
        except messages.Rejected as exc:
            self.reject(topic, exc)
            return False
        return True

    def accept_state(self, msg):
        """The state link of the controller and the attacker: parse a JointState
        (``self.state_topic``) and gate its step — lockstep: exactly ``self.next_state``;
        realtime: anything newer than ``self.last_state`` (one past N is the state of N), and no
        further ahead of the first state than the time since it allows (``REALTIME_LEAD`` s of
        slack for a first state that arrived late; the first state itself is taken as it comes,
        its stamp step 0 unless already a step of the run: SPEC §6, :mod:`.robot_time`).
        Returns ``(step, x, effort)`` and advances ``last_state``/``next_state``, or None (the refusal counted; or the node is
        done and takes nothing more)."""
        if self.done:
            return None
        origin = self.state_origin(msg)
        try:
            step, x, effort = messages.parse_joint_state(msg, self.joints, self.n, self.period,
                                                         origin)
        except messages.Rejected as exc:
            self.reject(self.state_topic, exc)
            return None
        # realtime: no bound at N here, the clock's bound below holds forged steps back
        expected = self.next_state if self.lockstep else None
        if not self.gate_step(self.state_topic, step, expected, self.last_state):
            return None
        now = self.loop_now()
        if not self.lockstep:
            # realtime: the plant steps at most once a period, so a state cannot be further
            # from the first one than the time since allows; measured from the first, not the
            # last accepted state, which forged states could walk forward 0.5 s at a time
            if self._first_state is None:
                self._first_state = (step, now)
            first_step, first_at = self._first_state
            limit = first_step + int(math.ceil((now - first_at + REALTIME_LEAD) / self.period))
            if step > limit:
                self.reject(self.state_topic, messages.Rejected(
                    "future", "header.stamp", f"step {step} is ahead of the clock: at most "
                    f"{limit}, {now - first_at:.3f} s after the first state (step {first_step})"))
                return None
            # a robot's state that jumped past N (its clock jittered over the last period)
            # is the run's end, as the state of step N is
            step = min(step, self.steps)
        self.take_origin(origin)
        self.last_state, self.next_state = step, step + 1
        self._last_state_at = time.monotonic()
        self._status_step = step
        return step, x, effort

    # ------------------------------------------------------------------ discovery
    def link_ready(self, pub, loop_topic=None):
        """A reply link is usable: its writer has matched every reader the graph knows of (and at
        least one), and one of those readers belongs to a node that publishes ``loop_topic`` (the
        node that will answer, closing the lockstep loop). True once, True for good."""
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
            self.get_logger().info("a reply link is not matched yet: holding the step until it is")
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
        """Call ``callback`` once every ``wait_for_subscribers`` publisher has its subscribers
        (and, in lockstep with ``wait_for_peers``, the ``links`` are :meth:`link_ready`)."""
        targets = {}
        by_resolved = {pub.topic_name: pub for pub in self._pubs.values()}
        extra = {"~/rejected": self._rejected_pub}
        for name, count in self.wait_for.items():
            pub = self._pubs.get(name) or by_resolved.get(name) or extra.get(name)
            if pub is None:
                try:
                    pub = by_resolved.get(self.resolve_topic_name(name))
                except Exception:
                    pub = None
            if pub is None:
                raise ConfigError(f"wait_for_subscribers: {name!r} is not a topic this node publishes "
                                  f"(it publishes {sorted(by_resolved)})")
            targets[pub.topic_name] = (pub, count)
        started = time.monotonic()
        state = {"last_log": started}

        def check():
            if self._ready or self.done:
                return
            missing = {t: (pub.get_subscription_count(), c) for t, (pub, c) in targets.items()
                       if pub.get_subscription_count() < c}
            if not missing and not self.links_ready(links):
                missing = {pub.topic_name: (pub.get_subscription_count(), f"a reader publishing {loop}")
                           for pub, loop in links if not self.link_ready(pub, loop)}
            if not missing:
                self._ready = True
                timer.cancel()
                self.destroy_timer(timer)
                self.get_logger().info(f"discovery complete after {time.monotonic() - started:.2f} s")
                callback()
                return
            now = time.monotonic()
            desc = ", ".join(f"{t} {have}/{want}" for t, (have, want) in missing.items())
            if self.discovery_timeout > 0 and now - started > self.discovery_timeout:
                self.get_logger().error(f"discovery timeout after {self.discovery_timeout} s; "
                                        f"subscribers matched: {desc}")
                self.finish(EXIT_DISCOVERY)
            elif now - state["last_log"] >= 5.0:
                state["last_log"] = now
                self.get_logger().info(f"waiting for subscribers: {desc}")

        timer = self.create_timer(0.02, check)

    # ------------------------------------------------------------------ ending
    def finish(self, code=EXIT_OK):
        """Publish the final counters (done = 1), wait for acknowledgements, mark done."""
        if self._finishing:
            return
        self._finishing = True
        try:
            self._publish_status(done=True)
            self.wait_for_acknowledgements(self.ack_timeout)
        finally:
            self.exit_code = code
            self.done = True

    def wait_for_acknowledgements(self, limit):
        """Keep the writers until every reliable reader has acknowledged everything they sent, at
        most ``limit`` s in all; warns naming each topic still unacknowledged. Returns True when
        all were acknowledged.

        A writer that leaves earlier may take its unacknowledged samples with it: a reader that
        was behind (a recorder starved of CPU or stopped, a link matched on the writer's side
        only) then never gets them (measured with a stopped reader: 0 of 5, 300 of 300, 0 of
        3000). What the reader's DDS layer has acknowledged stays there for it after the writer
        left, taken or not (3000 of 3000 taken after the writer was gone)."""
        deadline = time.monotonic() + limit
        late = []
        for pub in [*self._pubs.values(), *self._final_pubs]:
            t0 = time.monotonic()
            left = max(0.0, deadline - t0)
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                late.append(pub.topic_name)
            elif time.monotonic() - t0 > 1.0:
                self.get_logger().debug(f"{pub.topic_name}: acknowledged after "
                                        f"{time.monotonic() - t0:.2f} s")
        if late:
            self.get_logger().warning(f"not every subscriber acknowledged within {limit} s: "
                                      + ", ".join(late))
        return not late

    def apply_realtime_priority(self):
        """``realtime_priority`` > 0 in realtime: SCHED_FIFO for every thread of the process.

        Linux schedules threads one by one, and rclpy and Fast DDS have started theirs by now,
        so each task of ``/proc/self/task`` gets the policy (threads started later inherit it).
        Measured (benchmarks/loop_rate.py, 1 kHz, plant and controller at 50): latency p99
        from about 2.5 ms to under 1 ms on this shared 2-core machine."""
        if not self.realtime_priority:
            return
        if self.lockstep:
            self.get_logger().info("realtime_priority is ignored in lockstep mode")
            return
        param = os.sched_param(self.realtime_priority)
        done, error = for_each_thread(lambda t: os.sched_setscheduler(t, os.SCHED_FIFO, param))
        if error is not None:
            # all or nothing: a half-FIFO process would starve its own other threads
            for task in done:
                try:
                    os.sched_setscheduler(task, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            self.get_logger().warning(f"cannot run under SCHED_FIFO priority "
                                      f"{self.realtime_priority} ({error}): normal scheduling")
            return
        self.get_logger().info(f"SCHED_FIFO priority {self.realtime_priority} "
                               f"({len(done)} threads)")

    def on_signal(self, signum):
        """Stopped by SIGINT/SIGTERM before the end; returns the exit code.

        The node publishes its counters (not done) and keeps its writers until every reliable
        reader has acknowledged what they sent, at most SIGNAL_ACK_TIMEOUT s (and never more than
        ``ack_timeout``): a recorder that is behind when the run is stopped would otherwise lose
        what was still on its way. Nothing is spun meanwhile: the node sends nothing new."""
        self.get_logger().info(f"stopped by signal {signal.Signals(signum).name}")
        try:
            self.publish_stop_status()
            self.wait_for_acknowledgements(min(self.ack_timeout, SIGNAL_ACK_TIMEOUT))
        except Exception as exc:     # the exit code must still say "stopped by a signal"
            self.get_logger().error(f"while publishing the final counters: {exc}")
        return 128 + signum

    def check_unknown_parameters(self):
        """A value given (params file, ``-p``) for a parameter the node does not declare is a
        ConfigError when it looks like a misspelt one (``comand_timeout``), else a warning: a
        params file shared by several nodes (``/**``) may carry another node's parameters."""
        import difflib
        if self._parameters_checked:
            return
        self._parameters_checked = True
        declared = set(self._parameters)
        for name in sorted(set(self._parameter_overrides) - declared):
            if name.startswith(OTHER_PARAMETER_PREFIXES):
                continue
            close = difflib.get_close_matches(name, declared, n=1, cutoff=0.8)
            if close and name not in SUITE_PARAMETERS:
                raise ConfigError(f"{name}: not a parameter of {self.get_name()}; did you mean "
                                  f"{close[0]!r}? (`ros2 param list` names them all)")
            self.get_logger().warning(f"ignoring parameter {name!r}: not a parameter of "
                                      f"{self.get_name()} (another node's, in a shared file?)")

    def _refuse_sim_time(self, parameters):
        """rclpy's own ``use_sim_time`` is not read-only like the suite's parameters: changed
        at runtime it switched the node's loop timers to another clock without a word."""
        from rcl_interfaces.msg import SetParametersResult
        start = getattr(self, "_sim_time_at_start", None)
        for parameter in parameters:
            if parameter.name == "use_sim_time" and start is not None \
                    and parameter.value != start:
                return SetParametersResult(successful=False, reason=SIM_TIME_FIXED)
        return SetParametersResult(successful=True)

    def close_outputs(self):
        """Close what the node writes (its files), before rclpy is shut down; no-op here."""

    def publish_stop_status(self):
        """What a node stopped by a signal publishes before it waits (its counters; a subclass
        adds its own bookkeeping)."""
        self._publish_status(final=True)


#: Fast DDS writer profile: a 50 ms heartbeat period instead of the default 3 s, so that the
#: acknowledgements a node waits for before exiting (``finish``) arrive at once. Used only when
#: the environment names no profile file of its own.
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="rl_attack_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def ensure_fastdds_profile(env=os.environ) -> str | None:
    """Point ``FASTRTPS_DEFAULT_PROFILES_FILE`` at :data:`FASTDDS_PROFILE` unless the caller set a
    profile file (or another RMW is selected). Returns the file used, or None."""
    if any(env.get(v) for v in PROFILE_VARIABLES):
        return None
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not rmw.startswith("rmw_fastrtps"):
        return None
    import tempfile
    path = Path(tempfile.gettempdir()) / f"rl_attack_control_fastdds_{os.getuid()}.xml"
    try:
        if not path.is_file() or path.read_text() != FASTDDS_PROFILE:
            tmp = path.with_name(f"{path.name}.{os.getpid()}")
            tmp.write_text(FASTDDS_PROFILE)
            os.replace(tmp, path)
    except OSError:
        return None
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    return str(path)


def for_each_thread(apply):
    """Call ``apply(tid)`` for every thread of this process (Linux schedules threads one by one:
    a policy or nice value set on one thread does not reach those already started). Threads that
    ended meanwhile are skipped. Returns (tids done, the first other error or None), stopping
    at that error."""
    try:
        tasks = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tasks = [0]
    done = []
    for task in tasks:
        try:
            apply(task)
        except ProcessLookupError:
            continue
        except (OSError, AttributeError) as exc:
            return done, exc
        done.append(task)
    return done, None


def make_executor(kind, node=None):
    """``events``: rclpy.experimental.EventsExecutor (callbacks dispatched from rmw events in C++,
    no wait set rebuilt per spin: a lockstep step costs markedly less, see benchmarks/loop_rate.py);
    ``single_threaded``: rclpy.executors.SingleThreadedExecutor. Falls back to the latter (with a
    warning) when this rclpy has no EventsExecutor."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            if node is not None:
                node.get_logger().warning("this rclpy has no rclpy.experimental.EventsExecutor; "
                                          "using the SingleThreadedExecutor")
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def run_node(factory, args=None) -> int:
    """rclpy.init, build the node, spin until it is done or a signal arrives, shut down."""
    held = {"node": None, "executor": None, "handlers": {}}
    code = EXIT_ERROR
    try:
        code = _run_node(factory, args, held)
        return code
    finally:
        _teardown(held, code)


def _run_node(factory, args, held) -> int:
    stop = {"sig": None}
    ensure_fastdds_profile()

    def handler(signum, _frame):
        stop["sig"] = signum

    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:       # rcl's RCLError: a command line it cannot parse (-p, -r, ...)
        print(f"[ERROR] [{getattr(factory, 'node_name', factory.__name__)}]: bad command line "
              f"arguments: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    held["handlers"] = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = held["node"] = factory()
    # NameValidationException: a topic parameter (recorder_progress_topic, a remap target)
    # that is no valid ROS name
    except (ConfigError, ScenarioError, ParameterException, NameValidationException,
            OSError) as exc:
        print(f"[ERROR] [{getattr(factory, 'node_name', factory.__name__)}]: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except Exception:
        print(f"[ERROR] [{getattr(factory, 'node_name', factory.__name__)}]: cannot start:\n"
              + traceback.format_exc(), file=sys.stderr)
        return EXIT_ERROR
    try:
        node.check_unknown_parameters()
    except ConfigError as exc:
        print(f"[ERROR] [{node.get_name()}]: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    executor = held["executor"] = make_executor(
        getattr(node, "executor_kind", DEFAULT_EXECUTOR), node)
    executor.add_node(node)
    node.apply_realtime_priority()
    # Everything built so far (modules, the scenario, rclpy) lives as long as the node: keep
    # it out of the cyclic collector, whose full collections would otherwise scan it all, a
    # pause of tens of milliseconds in the middle of a control loop.
    gc.collect()
    gc.freeze()
    try:
        while not node.done and stop["sig"] is None:
            node.spin_once(executor, 0.1)
    except (ConfigError, ScenarioError) as exc:
        node.get_logger().error(str(exc))
        return EXIT_CONFIG
    except Exception:
        node.get_logger().error("unhandled error:\n" + traceback.format_exc())
        return EXIT_ERROR
    if node.done:
        return node.exit_code
    return node.on_signal(stop["sig"])


def _teardown(held, code):
    """The node's outputs (the recorder's MCAP) first, then the executor, the node, rclpy. The
    EventsExecutor marks the node's entities in use: a node destroyed under it was seen
    spinning at 100 % CPU in destroy_node for minutes after SIGTERM, an orphan holding its run's
    domain. Whatever rclpy does, the process ends within TEARDOWN_TIMEOUT s of the outputs being
    closed."""
    import faulthandler
    import threading

    node = held["node"]
    name = "node"
    if node is not None:
        name = node.get_name()          # not once destruction has begun: it raises then
        try:
            node.close_outputs()        # files first, outside the time limit
        except Exception as exc:
            print(f"[ERROR] [{name}]: while closing its outputs: {exc}", file=sys.stderr)

    def give_up():
        try:
            print(f"[ERROR] [{name}]: shutting down took more than {TEARDOWN_TIMEOUT:g} s: "
                  f"exiting", file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)

    watchdog = threading.Timer(TEARDOWN_TIMEOUT, give_up)
    watchdog.daemon = True
    watchdog.start()
    # and should a hang hold the GIL (the timer thread needs it): faulthandler's own C thread
    # dumps the stacks and exits (code 1) a little later
    faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT + 2.0, exit=True)
    try:
        if held["executor"] is not None:
            try:
                held["executor"].shutdown()
            except Exception:
                pass
        if node is not None:
            try:
                node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown()
        for s, h in held["handlers"].items():
            signal.signal(s, h)
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        watchdog.cancel()
        faulthandler.cancel_dump_traceback_later()


def console_main(factory, args=None):
    """For ``if __name__ == '__main__'``: exit with the node's code."""
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    sys.exit(run_node(factory, args))
