"""
What every node of the suite shares.

Parameters, QoS, validation counters, discovery waits, the per-topic sent counts, and a
``main`` that shuts down cleanly on SIGINT/SIGTERM.

Parameters common to every node (all declared with a descriptor, all read-only):

``scenario``            resolved scenario as a YAML string
                        (``yaml.safe_dump(load_scenario(...))``);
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
``executor``            ``events`` (default: ``rclpy.experimental.EventsExecutor``, the cheaper
                        per step: docs/performance.md) | ``single_threaded``
                        (``SingleThreadedExecutor``); see :func:`make_executor`
``realtime_priority``   realtime mode: run every thread of the process (the executor's, Fast
                        DDS's) under ``SCHED_FIFO`` at this priority, 1..99, as ros2_control's
                        controller_manager runs its loop (0 = normal scheduling, the default).
                        Needs CAP_SYS_NICE or an rtprio limit; refused, the node warns and runs
                        on. Ignored in lockstep, where the loop keeps both cores busy and would
                        starve everything else. See :meth:`SuiteNode.apply_realtime_priority`

Bookkeeping topics of every node (reliable, transient_local, depth 1: a late ``ros2 topic echo``
sees the latest): ``~/rejected`` — sections ``step`` then one count per reason of
:data:`rl_attack_control.protocol.messages.REASONS`; ``~/sent_counts`` — sections ``step``,
``done`` (1 on the node's last message) then one count per data topic it publishes (resolved name).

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

import os
import signal
import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
import yaml

from .default_scenario import DEFAULT_SCENARIO, default_scenario_path
from .diagnostics import ReportsSafety
from .discovery import Discovers
from .parameters import ConfigError, DeclaresParameters, DEFAULT_EXECUTOR, resolve_scenario_path
from .peers import WriterWatch
from .process import EXIT_OK, for_each_thread
from .robot_time import RobotTime
from .step_gate import check_step, ClockLimit
from ..core.scenario import build, load_scenario
from ..protocol import cdr, messages
from ..protocol.qos import CONTROL_QOS, INPUT_QOS, LATCHED_QOS, LATEST_INPUT_QOS


SIGNAL_ACK_TIMEOUT = 2.0   # s at most that a node stopped by a signal waits for acknowledgements

#: lockstep: s a node waits for a message before it checks that something still publishes it
PEER_GRACE = 2.0


class SuiteNode(RobotTime, DeclaresParameters, Discovers, ReportsSafety, Node):
    """Base of the suite's nodes (see the module docstring for the common parameters)."""

    needs_scenario = True
    default_executor = DEFAULT_EXECUTOR

    def __init__(self, name):
        super().__init__(name)
        self.spec_node = name               # whose parameter spec (its code name, not a remap)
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
        self._rejected = dict.fromkeys(messages.REASONS, 0)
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
        self._last_state_at = -float('inf')     # monotonic time of the last accepted state
        self._clock_limit = ClockLimit()        # realtime: steps ahead of the clock refused
        self._parameters_checked = False
        self._unpublished = set()               # topics reported as without a publisher
        self._writer_watch = WriterWatch()      # report_joiners: writers while the loop moved
        self._declare_common()
        self._load_scenario()
        self._rejected_pub = self.create_publisher(Float64MultiArray, '~/rejected', LATCHED_QOS)
        self._counts_pub = self.create_publisher(Float64MultiArray, '~/sent_counts', LATCHED_QOS)
        self._final_pubs += [self._rejected_pub, self._counts_pub]
        self._status_timer = self.create_timer(self.status_period, self._publish_status)

    # ------------------------------------------------------------------ parameters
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
                raise ConfigError(f'parameter scenario is not valid YAML: {exc}') from None
            self.scenario = load_scenario(raw)
        elif self.scenario_file:
            self.scenario = load_scenario(resolve_scenario_path(self.scenario_file),
                                          self.overrides)
        elif self.needs_scenario:
            path = default_scenario_path()
            self.get_logger().info(f'no scenario or scenario_file given: running the shipped '
                                   f'default scenario {DEFAULT_SCENARIO} ({path})')
            self.scenario = load_scenario(path, self.overrides)
        else:
            self.scenario = None
        if self.scenario is None:
            self.comp = None
            self.mode = self.mode_param or 'lockstep'
            self.joints = list(self.joints_param)
            self.period = None
        else:
            self.comp = build(self.scenario)
            self.period = self.comp.period
            self.steps = self.comp.steps
            plant = self.comp.plant
            self.n, self.m, self.p = plant.n, plant.m, plant.p
            self.mode = self.mode_param or self.scenario['timing']['mode']
            self.joints = list(self.joints_param) or list(self.scenario['plant']['joints'])
            want = len(self.scenario['plant']['joints'])
            if len(self.joints) != want or len(set(self.joints)) != want:
                raise ConfigError(f'joints: expected {want} distinct name(s), got {self.joints}')
        if self.mode not in ('lockstep', 'realtime'):
            raise ConfigError(f"mode: expected 'lockstep' or 'realtime', got {self.mode!r}")
        self.lockstep = self.mode == 'lockstep'

    # ------------------------------------------------------------------ publishing
    def data_publisher(self, msg_type, name, qos=CONTROL_QOS):
        pub = self.create_publisher(msg_type, name, qos)
        self._pubs[name] = pub
        self._sent.setdefault(pub.topic_name, 0)
        self._topic_of[pub] = pub.topic_name
        return pub

    def send(self, pub, msg):
        """
        Publish a message object or its CDR bytes and count it.

        CDR bytes: :mod:`..protocol.cdr`, the loop's hot path.
        """
        pub.publish(msg)
        self._sent[self._topic_of[pub]] += 1

    def loop_subscription(self, msg_type, name, callback):
        """
        Create a control-link subscription that decodes the serialized message with CDR.

        A control-link subscription (:data:`INPUT_QOS` in lockstep, :data:`LATEST_INPUT_QOS`
        in realtime) that takes the serialized message (``raw=True``) and decodes it with
        :mod:`..protocol.cdr` into a view the parsers of :mod:`..protocol.messages` accept:
        rclpy's own conversion to a Python message is the slower path. Bytes that are
        not a CDR message of ``msg_type`` are counted ``malformed`` (field ``cdr.<field>``)
        and dropped.
        """
        qos = INPUT_QOS if self.lockstep else LATEST_INPUT_QOS
        decode = cdr.DECODERS[f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"]
        topic = self.resolve_topic_name(name)

        def on_data(data):
            try:
                msg = decode(data)
            except cdr.CdrError as exc:
                self.reject(topic, messages.Rejected('malformed', f'cdr.{exc.field}', exc.detail))
                return
            callback(msg)

        return self.create_subscription(msg_type, name, on_data, qos, raw=True)

    @property
    def sent_counts(self):
        return dict(self._sent)

    def _publish_status(self, done=False, final=False):
        """
        Publish ``~/rejected``, ``~/safety`` and then ``~/sent_counts``.

        ``~/rejected`` and ``~/safety`` when they changed, and on the last call (``done``,
        or ``final`` when stopped by a signal) even if not, so that the latched copies carry
        the step the node ended at; then ``~/sent_counts``.
        """
        if self._rejected_dirty or done or final:
            self._rejected_pub.publish(messages.counters(self._status_step, self._rejected))
            self._rejected_dirty = False
        if self._safety_pub is not None and (self._safety_dirty or done or final):
            self._safety_pub.publish(messages.counters(self._status_step, self._safety))
            self._safety_dirty = False
        counts = {'done': 1.0 if done else 0.0}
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
                f'rejected a message on {topic} ({exc.reason}, field {exc.field}): {exc.detail} '
                f'[{self._rejected[exc.reason]} {exc.reason} so far]')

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

    # ------------------------------------------------------------------ safety
    def gate_step(self, topic, step, expected, last):
        """
        Step check: lockstep wants exactly ``expected``; realtime anything newer than ``last``.

        Returns True to accept, else counts the rejection and returns False.
        """
        try:
            check_step(step, expected, last, self.lockstep)
        except messages.Rejected as exc:
            self.reject(topic, exc)
            return False
        return True

    def accept_state(self, msg):
        """
        Accept a state on the state link of the controller and the attacker.

        The state link of the controller and the attacker: parse a JointState
        (``self.state_topic``) and gate its step — lockstep: exactly ``self.next_state``;
        realtime: anything newer than ``self.last_state`` (one past N is the state of N), and no
        further ahead of the first state than the time since it allows (``REALTIME_LEAD`` s of
        slack for a first state that arrived late; the first state itself is taken as it comes,
        its stamp step 0 unless already a step of the run: SPEC §6, :mod:`.robot_time`).
        Returns ``(step, x, effort)`` and advances ``last_state``/``next_state``, or None (the
        refusal counted; or the node is done and takes nothing more).
        """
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
        if not self.lockstep:
            try:
                self._clock_limit.check(step, self.loop_now(), self.period)
            except messages.Rejected as exc:
                self.reject(self.state_topic, exc)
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

    def apply_realtime_priority(self):
        """
        ``realtime_priority`` > 0 in realtime: SCHED_FIFO for every thread of the process.

        Linux schedules threads one by one, and rclpy and Fast DDS have started theirs by now,
        so each task of ``/proc/self/task`` gets the policy (threads started later inherit it).
        What it gains: docs/performance.md, "Current figures".
        """
        if not self.realtime_priority:
            return
        if self.lockstep:
            self.get_logger().info('realtime_priority is ignored in lockstep mode')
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
            self.get_logger().warning(f'cannot run under SCHED_FIFO priority '
                                      f'{self.realtime_priority} ({error}): normal scheduling')
            return
        self.get_logger().info(f'SCHED_FIFO priority {self.realtime_priority} '
                               f'({len(done)} threads)')

    def on_signal(self, signum):
        """
        Stop on SIGINT/SIGTERM before the end and return the exit code.

        The node publishes its counters (not done) and keeps its writers until every reliable
        reader has acknowledged what they sent, at most SIGNAL_ACK_TIMEOUT s (and never more than
        ``ack_timeout``): a recorder that is behind when the run is stopped would otherwise lose
        what was still on its way. Nothing is spun meanwhile: the node sends nothing new.
        """
        self.get_logger().info(f'stopped by signal {signal.Signals(signum).name}')
        try:
            self.publish_stop_status()
            self.wait_for_acknowledgements(min(self.ack_timeout, SIGNAL_ACK_TIMEOUT))
        except Exception as exc:     # the exit code must still say "stopped by a signal"
            self.get_logger().error(f'while publishing the final counters: {exc}')
        return 128 + signum

    def close_outputs(self):
        """Close what the node writes (its files), before rclpy is shut down; no-op here."""

    def publish_stop_status(self):
        """
        Publish what a node stopped by a signal publishes before it waits.

        That is its counters; a subclass adds its own bookkeeping.
        """
        self._publish_status(final=True)


class CommandingNode(SuiteNode):
    """A node that commands effort on ``command_pub`` (controller, attacker)."""

    def command_zero(self, why):
        """
        Command zero effort once, untagged (realtime only).

        Realtime: as ros2_control's effort controllers write when deactivated: a robot's
        JointGroupEffortController would otherwise hold the last effort after this node is gone
        (an attacker sends its own: the controller's zero may reach it after it has left).
        Lockstep: nothing (the plant has ended or waits).
        """
        if self.lockstep:
            return
        self.send(self.command_pub, messages.effort_cdr(np.zeros(self.m)))
        self.get_logger().info(f'{why}: commanded zero effort on {self.command_pub.topic_name}')

    def publish_stop_status(self):
        try:
            self.command_zero('stopped')
        finally:
            super().publish_stop_status()
