"""
Issue 5: the nodes' safety behaviour, each node alone with this test as its peers.

- plant: effort saturation (``effort_limit``), zero effort after ``command_timeout`` without a
  command (realtime), the run stopped with exit 5 when the state leaves ``state_bound``;
- controller: stale state (realtime) -> zero effort or hold, reported; the weight guard and the
  effort limit reported when they act;
- every node (and the recorder): a wrong configuration is an error at start, exit 2, naming
  the key, parameter or path, before anything runs.
"""
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
from rclpy.duration import Duration
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import PlantSimulator
from rl_attack_control.protocol import messages
from rl_attack_control.protocol.qos import CONTROL_QOS, LATCHED_QOS
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import node_command, Processes, rclpy_test_node, SCENARIOS, spin_until

SCENARIO = SCENARIOS / 'paper_manipulator.yaml'
JOINTS = ['joint1']


class Peer:
    """This test's side of one node (in namespace ``ns``): publishers, and what it received."""

    def __init__(self, node, executor, ns, name):
        self.node, self.executor, self.ns, self.name = node, executor, ns, name
        self.got = {}
        self.safety = None
        self.rejected = []        # (step, counts) of each ~/rejected received
        self.statuses = []
        node.create_subscription(Float64MultiArray, f'{ns}/{name}/safety',
                                 lambda m: setattr(self, 'safety', messages.parse_counters(m)[1]),
                                 LATCHED_QOS)
        node.create_subscription(Float64MultiArray, f'{ns}/{name}/rejected',
                                 lambda m: self.rejected.append(messages.parse_counters(m)),
                                 LATCHED_QOS)

    def listen(self, msg_type, topic):
        self.got[topic] = []
        self.node.create_subscription(msg_type, topic, lambda m: self.got[topic].append(m),
                                      CONTROL_QOS)

    def spin_until(self, predicate, timeout=10.0):
        return spin_until(self.executor, predicate, timeout)


@pytest.fixture
def ros(tmp_path):
    """Conftest's test node, plus the /diagnostics statuses it has received."""
    with rclpy_test_node('safety_test', tmp_path) as (node, executor, procs):
        statuses = []
        node.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: statuses.extend(m.status), CONTROL_QOS)
        yield node, executor, procs, statuses


def args(ns, *extra, overrides=('timing.duration=2.0',)):
    return ['-r', f'__ns:={ns}', '-p', f'scenario_file:={SCENARIO}',
            '-p', f'overrides:=[{", ".join(overrides)}]', '-p', 'status_period:=0.05',
            '-p', 'wait_for_peers:=false', *extra]


def effort(value, step=None):
    return messages.effort_array([value], step)


def states_of(msgs):
    return {s: (x, e) for s, x, e in (messages.parse_joint_state(m, JOINTS, 2, 0.1) for m in msgs)}


# ---------------------------------------------------------------------------- plant

def start_plant(ros, ns, *params, overrides=('timing.duration=2.0',)):
    """
    Start a plant in namespace ``ns`` with a peer and a command publisher.

    A plant in namespace ``ns``, a peer listening to its states and a publisher of its
    commands; returns (peer, command publisher, states received) once the plant publishes and
    the command link is matched.
    """
    node, executor, procs, _ = ros
    peer = Peer(node, executor, ns, 'plant')
    peer.listen(JointState, f'{ns}/joint_states')
    cmd = node.create_publisher(Float64MultiArray, f'{ns}/effort_controller/commands', CONTROL_QOS)
    procs.start('plant', node_command('plant', *args(ns, *params, overrides=overrides)))
    got = peer.got[f'{ns}/joint_states']
    assert peer.spin_until(lambda: got and cmd.get_subscription_count() >= 1, 30), \
        procs.log('plant')
    return peer, cmd, got


def test_plant_saturates_the_effort_it_applies(ros):
    procs = ros[2]
    peer, cmd, got = start_plant(ros, '/sat', '-p', 'effort_limit:=1.5')
    for k, u in enumerate([5.0, -0.5, -9.0]):
        cmd.publish(effort(u, k))
        assert peer.spin_until(lambda: len(got) >= k + 2), procs.log('plant')
    comp = build(load_scenario(SCENARIO, ['timing.duration=2.0']))
    sim = PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps)
    states = states_of(got)
    for k, applied in enumerate([1.5, -0.5, -1.5]):
        x, held = states[k + 1]
        assert x.tolist() == sim.advance(np.array([applied]), np.zeros(1)).tolist()
        assert held.tolist() == [applied]           # JointState.effort: what was applied
    assert peer.spin_until(lambda: peer.safety and peer.safety['saturated_steps'] == 2, 5), \
        peer.safety
    assert 'clipped to the effort limit 1.5' in procs.log('plant')


@pytest.mark.parametrize('respawn', ['slow', 'fast'])
def test_lockstep_plant_says_a_controller_restarted_mid_run_cannot_join(ros, respawn):
    """
    Check that a lockstep plant says a controller restarted mid-run cannot join.

    A controller restarted mid-run waits for state 0, the plant for command k: the run
    stalled for good and nothing said so. A new writer of the command link while a step past 0
    waits is an ERROR naming it, also when it replaced the old one between two of the plant's
    checks (a launch file's respawn).
    """
    node, executor, procs, statuses = ros
    topic = f'/joined_{respawn}/effort_controller/commands'
    peer, cmd, got = start_plant(ros, f'/joined_{respawn}')
    for k in range(3):
        cmd.publish(effort(0.1, k))
        assert peer.spin_until(lambda: len(got) >= k + 2), procs.log('plant')
    if respawn == 'slow':
        # which of the plant's checks (one a second, not observable from here) sees the loop
        # move with cmd only picks the code path (learnt, or replaced between two checks): the
        # outcome below does not depend on it
        peer.spin_until(lambda: False, 1.5)

    def reported():
        return any(s.level == DiagnosticStatus.ERROR and 'appeared while step 3 waits'
                   in s.message for s in statuses)
    # a writer replaced before any check of the plant's had seen it is the plant's first known
    # writer, as a controller that started late would be: replaced once more, it is reported
    for _ in range(5):
        node.destroy_publisher(cmd)
        cmd = node.create_publisher(Float64MultiArray, topic, CONTROL_QOS)
        if peer.spin_until(reported, 5):
            break
    assert reported(), procs.log('plant')
    assert 'cannot join a lockstep run' in procs.log('plant')
    assert peer.spin_until(lambda: cmd.get_subscription_count() == 1), procs.log('plant')
    assert procs.alive('plant')


def test_plant_holds_a_step_while_the_recorder_is_behind_and_not_once_it_left(ros):
    """
    Check that the plant holds a step while the recorder is behind, not once it left.

    Lockstep flow control (nodes/plant.py): with recorder_window 3 and a recorder (here this
    test) whose ~/progress says step p, the plant publishes states up to p + 3 and holds the
    next; a higher progress releases it, a lower one (stale, forged) does not hold it back, one
    of another scenario (its steps or period differ) is ignored, and once the progress publisher
    has left the graph the plant goes on without it.
    """
    node = ros[0]
    topic = '/flow/recorder/progress'
    steps = 20                                  # timing.duration 2.0 at T = 0.1
    progress = node.create_publisher(Float64MultiArray, topic, LATCHED_QOS)

    def report(step, **other):
        sections = [('step', step), ('steps', steps), ('period', 0.1)]
        progress.publish(messages.sectioned_array(
            [(k, other.get(k, v)) for k, v in sections]))

    report(0)
    peer, cmd, got = start_plant(ros, '/flow', '-p', 'recorder_window:=3',
                                 '-p', f'recorder_progress_topic:={topic}')

    def answer_until_held(last_expected):
        for k in range(len(got) - 1, last_expected):
            cmd.publish(effort(0.1, k))
            assert peer.spin_until(lambda: len(got) >= k + 2), ros[2].log('plant')
        cmd.publish(effort(0.1, last_expected))
        assert not peer.spin_until(lambda: len(got) > last_expected + 1, 1.0)   # held
        assert sorted(states_of(got)) == list(range(last_expected + 1))

    assert peer.spin_until(lambda: progress.get_subscription_count() >= 1, 10)
    # the latched progress is in the plant's reader, ahead of any command
    assert progress.wait_for_all_acked(Duration(seconds=10))
    answer_until_held(3)                        # states 0..3 = progress 0 + window 3
    # an input for the held step, tagged or not, answers a state nobody has: refused, held on
    for values in (effort(0.1, 4), effort(0.1)):
        cmd.publish(values)
    assert peer.spin_until(lambda: 'state 4 is held for the recorder' in ros[2].log('plant'),
                           10), ros[2].log('plant')
    assert ros[2].alive('plant'), ros[2].log('plant')
    # another scenario's recorder: ignored, as the plant says, and state 4 stays held
    for other, text in (({'steps': steps + 1}, 'a recorder of 21 steps of 0.1 s'),
                        ({'period': 0.01}, 'a recorder of 20 steps of 0.01 s, this run has 20 '
                                           'of 0.1 s')):
        report(2, **other)
        assert peer.spin_until(lambda: f'ignoring /flow/recorder/progress: {text}'
                               in ros[2].log('plant'), 10), ros[2].log('plant')
        assert not peer.spin_until(lambda: len(got) > 4, 0.5)
    report(2)
    assert peer.spin_until(lambda: len(got) >= 5, 5), ros[2].log('plant')   # state 4 released
    report(1)                                   # lower: the highest (2) still counts
    assert progress.wait_for_all_acked(Duration(seconds=10))
    answer_until_held(5)                        # so state 5 goes out, 6 is held
    node.destroy_publisher(progress)            # the recorder exits: nothing to wait for
    assert peer.spin_until(lambda: len(got) >= 7, 10), ros[2].log('plant')
    assert sorted(states_of(got)) == list(range(7))


@pytest.mark.parametrize('resumed', [True, False], ids=['reader_resumes', 'reader_stays_stopped'])
def test_a_stopped_node_keeps_its_writers_until_its_readers_have_acknowledged(ros, tmp_path,
                                                                              resumed):
    """
    Check that a stopped node keeps its writers until its readers acknowledged.

    nodes/common.py, SuiteNode.on_signal: a plant SIGINTed while a recorder is stopped
    (SIGSTOP) with five of its states still to receive does not exit until the recorder has
    acknowledged them; resumed, it gets them all. (A writer that leaves first may take them
    with it: a stopped reader got 0 of 5, 300 of 300 and 0 of 3000 samples from a plain rclpy
    writer that left without waiting.) A reader that never answers holds the plant
    SIGNAL_ACK_TIMEOUT s, then it exits naming the topic.
    """
    import os
    import signal

    from rl_attack_control.io.mcap.reader import McapRunReader
    from rl_attack_control.nodes.base import SIGNAL_ACK_TIMEOUT
    node, executor, procs, _ = ros
    ns = '/ack1' if resumed else '/ack2'
    out = tmp_path / 'r.mcap'
    progress = []
    node.create_subscription(Float64MultiArray, f'{ns}/recorder/progress',
                             lambda m: progress.append(messages.parse_counters(m)[0]), LATCHED_QOS)
    # with the scenario and the plant's counts, the recorder says on ~/progress what it has
    # (its own namespace: the plant does not wait for it)
    recorder = procs.start('recorder', node_command(
        'recorder', '-r', f'__ns:={ns}',
        '-p', f'topics:=[{ns}/joint_states, {ns}/plant/sent_counts]',
        '-p', f'scenario_file:={SCENARIO}', '-p', 'overrides:=[timing.duration=10.0]',
        '-p', f'output:={out}'))
    # the recorder subscribes once it sees the plant's publisher: the plant waits for it
    peer, cmd, got = start_plant(ros, ns, '-p', 'wait_for_subscribers:=[joint_states=2]',
                                 overrides=('timing.duration=10.0',))
    for k in range(5):
        cmd.publish(effort(0.1, k))
        assert peer.spin_until(lambda: len(got) >= k + 2), procs.log('plant')
    assert peer.spin_until(lambda: progress and progress[-1] >= 5, 20), \
        (progress, procs.log('recorder'))       # states 0..5 are the recorder's
    os.kill(recorder.pid, signal.SIGSTOP)
    try:
        for k in range(5, 10):
            cmd.publish(effort(0.1, k))
            assert peer.spin_until(lambda: len(got) >= k + 2), procs.log('plant')
        procs.procs['plant'][0].send_signal(signal.SIGINT)
        # the plant took the signal; it now waits for the stopped reader (SIGNAL_ACK_TIMEOUT s)
        assert peer.spin_until(lambda: 'stopped by signal SIGINT' in procs.log('plant'), 10), \
            procs.log('plant')
        assert procs.alive('plant'), procs.log('plant')
        if resumed:
            os.kill(recorder.pid, signal.SIGCONT)
        assert procs.wait('plant', 10) == 130, procs.log('plant')
    finally:
        os.kill(recorder.pid, signal.SIGCONT)
    warning = f'not every subscriber acknowledged within {SIGNAL_ACK_TIMEOUT} s: {ns}/joint_states'
    assert (warning in procs.log('plant')) is not resumed, procs.log('plant')
    recorder.send_signal(signal.SIGTERM)
    assert procs.wait('recorder', 20) == 0, procs.log('recorder')
    with McapRunReader(out) as reader:
        logged = reader.message_counts().get(f'{ns}/joint_states')
    # a writer gone, some of what it had not got acknowledged may still come through (above)
    assert (logged == 11) if resumed else (6 <= logged <= 11), (logged, procs.log('recorder'))


def test_recorder_progress_counts_only_the_topics_the_nodes_report_sending(ros, tmp_path):
    """
    Check that the recorder's progress counts only the topics the nodes send.

    The recorder's ~/progress (nodes/recorder.py) is the latest step it has of every topic the
    nodes' ~/sent_counts list: nothing before the first counts, and a stray valid message on a
    topic no node sends (here /attacker/injected at step 2, in a run without attacker) does not
    pin it there, which would hold the plant for ever; a gap holds it back until it is filled.
    It carries the scenario's steps and period.
    """
    from rl_attack_control.protocol import wire
    node, executor, procs, _ = ros
    got = []
    node.create_subscription(Float64MultiArray, '/prog/recorder/progress',
                             lambda m: got.append(messages.parse_counters(m)), LATCHED_QOS)
    states = node.create_publisher(JointState, wire.JOINT_STATES, CONTROL_QOS)
    stray = node.create_publisher(Float64MultiArray, wire.INJECTED, CONTROL_QOS)
    counts = node.create_publisher(Float64MultiArray, '/plant/sent_counts', LATCHED_QOS)
    procs.start('recorder', node_command(
        'recorder', '-r', '__ns:=/prog', '-p', f'scenario_file:={SCENARIO}',
        '-p', 'overrides:=[timing.duration=2.0]', '-p', f'output:={tmp_path / "r.mcap"}'))
    assert spin_until(executor, lambda: states.get_subscription_count() >= 1 and
                      stray.get_subscription_count() >= 1, 30), procs.log('recorder')

    def state(k):
        states.publish(messages.joint_state_cdr(JOINTS, np.array([0.1, 0.0]), k, 0.1))

    def delivered():
        """Return once the recorder has acknowledged (holds) what this test sent."""
        for pub in (states, stray, counts):
            assert pub.wait_for_all_acked(Duration(seconds=10)), pub.topic_name

    for k in range(5):
        state(k)
    stray.publish(messages.sectioned_cdr([('step', 2), ('x', [0.0])]))
    delivered()
    assert not spin_until(executor, lambda: got, 1.0)          # no counts yet: no progress
    counts.publish(messages.counters(4, {'done': 0.0, wire.JOINT_STATES: 5.0}))
    assert spin_until(executor, lambda: got and got[-1][0] == 4, 10), (got, procs.log('recorder'))
    for k in range(6, 10):                      # step 5 lost in transport: a gap
        state(k)
    delivered()
    assert not spin_until(executor, lambda: got[-1][0] > 4, 1.0), got
    state(5)                                    # repaired
    assert spin_until(executor, lambda: got[-1][0] == 9, 10), got
    assert got[-1][1] == {'steps': 20.0, 'period': 0.1}


def test_recorder_writes_what_had_arrived_before_it_was_stopped(ros, tmp_path):
    """
    Check that a stopped recorder writes what had arrived before.

    SIGTERM to a recorder that is behind (here: SIGSTOPped while 299 more states arrive) still
    logs every message DDS had delivered to it: it takes them before closing the file, so a run
    stopped while the recorder runs at nice +10 loses no record.
    """
    import os
    import signal

    from rl_attack_control.protocol import wire
    from rl_attack_control.io.mcap.reader import McapRunReader
    node, executor, procs, _ = ros
    out = tmp_path / 'r.mcap'
    states = node.create_publisher(JointState, wire.JOINT_STATES, CONTROL_QOS)
    counts = node.create_publisher(Float64MultiArray, '/plant/sent_counts', LATCHED_QOS)
    progress = []
    node.create_subscription(Float64MultiArray, '/term/recorder/progress',
                             lambda m: progress.append(messages.parse_counters(m)[0]), LATCHED_QOS)
    recorder = procs.start('recorder', node_command(
        'recorder', '-r', '__ns:=/term', '-p', f'scenario_file:={SCENARIO}',
        '-p', 'overrides:=[timing.duration=100.0]', '-p', f'output:={out}'))
    assert spin_until(executor, lambda: states.get_subscription_count() >= 1, 30), \
        procs.log('recorder')
    # step 0 first, until the recorder reports it: the link is matched on its side too
    counts.publish(messages.counters(0, {'done': 0.0, wire.JOINT_STATES: 1.0}))
    states.publish(messages.joint_state_cdr(JOINTS, np.array([0.1, 0.0]), 0, 0.1))
    assert spin_until(executor, lambda: progress and progress[-1] == 0, 20), procs.log('recorder')
    os.kill(recorder.pid, signal.SIGSTOP)
    try:
        # publishing is synchronous (rmw_fastrtps' default mode): each state is handed to
        # the transport before publish returns; what did not fit, reliability repairs later
        for k in range(1, 300):
            states.publish(messages.joint_state_cdr(JOINTS, np.array([0.1, 0.0]), k, 0.1))
        os.kill(recorder.pid, signal.SIGTERM)
    finally:
        os.kill(recorder.pid, signal.SIGCONT)
    assert procs.wait('recorder', 20) == 0, procs.log('recorder')
    with McapRunReader(out) as reader:
        assert reader.message_counts().get(wire.JOINT_STATES) == 300, procs.log('recorder')


def test_the_recorder_survives_bookkeeping_it_cannot_read(ros, tmp_path):
    """
    Check that the recorder survives bookkeeping it cannot read.

    A latched Bool on a topic named like the suite's bookkeeping (a robot's own /safety) and
    NaN or fractional counts on ~/sent_counts each ended the recorder with a traceback, the rest
    of the run unrecorded. Now: refused and counted (the counts), or recorded and not read as
    bookkeeping (another type), and recording goes on.
    """
    from std_msgs.msg import Bool

    from rl_attack_control.protocol import wire
    from rl_attack_control.io.mcap.reader import McapRunReader
    node, executor, procs, _ = ros
    out = tmp_path / 'r.mcap'
    peer = Peer(node, executor, '/book', 'recorder')
    states = node.create_publisher(JointState, wire.JOINT_STATES, CONTROL_QOS)
    counts = node.create_publisher(Float64MultiArray, '/plant/sent_counts', LATCHED_QOS)
    foreign = {topic: node.create_publisher(Bool, topic, LATCHED_QOS)
               for topic in ('/safety', '/robot/rejected', '/robot/sent_counts')}
    recorder = procs.start('recorder', node_command(
        'recorder', '-r', '__ns:=/book', '-p', f'scenario_file:={SCENARIO}',
        '-p', 'overrides:=[timing.duration=100.0]', '-p', f'output:={out}',
        '-p', 'status_period:=0.05'))
    assert spin_until(executor, lambda: states.get_subscription_count() >= 1 and all(
        p.get_subscription_count() >= 1 for p in foreign.values()), 30), procs.log('recorder')
    for k in range(3):
        states.publish(messages.joint_state_cdr(JOINTS, np.array([0.1, 0.0]), k, 0.1))
    for pub in foreign.values():
        pub.publish(Bool(data=True))
    counts.publish(messages.counters(2, {'done': 0.0, wire.JOINT_STATES: float('nan')}))

    def refused(reason):
        return peer.rejected[-1][1].get(reason, 0) if peer.rejected else 0
    # counted before the next one replaces it in the latched writer (depth 1)
    assert peer.spin_until(lambda: refused('non_finite') >= 1, 20), \
        (peer.rejected[-1:], procs.log('recorder'))
    counts.publish(messages.counters(2, {'done': 0.0, wire.JOINT_STATES: 2.5}))
    for k in range(3, 6):
        states.publish(messages.joint_state_cdr(JOINTS, np.array([0.1, 0.0]), k, 0.1))
    assert peer.spin_until(lambda: refused('malformed') >= 1 and 'on /plant/sent_counts '
                           '(malformed' in procs.log('recorder'), 20), \
        (peer.rejected[-1:], procs.log('recorder'))
    assert procs.alive('recorder'), procs.log('recorder')
    recorder.send_signal(__import__('signal').SIGTERM)
    assert procs.wait('recorder', 20) == 0, procs.log('recorder')
    assert 'Traceback' not in procs.log('recorder')
    with McapRunReader(out) as reader:
        got = reader.message_counts()
    assert got.get(wire.JOINT_STATES) == 6 and all(got.get(t) == 1 for t in foreign), got


@pytest.mark.parametrize('stopped', ['plant', 'recorder'])
def test_a_recorder_whose_expected_node_stopped_short_ends_incomplete(ros, tmp_path, stopped):
    """
    Check that a recorder whose expected node stopped short ends incomplete.

    nodes/recorder.py: an expected node that leaves the graph without reporting done (here
    SIGTERMed at step 3 of 20) no longer keeps the recorder waiting for ever: finish_timeout s
    later it closes the log incomplete and exits 1, naming the node. A recorder itself stopped
    by a signal before its expected nodes were done exits 128 + signal (it was 0).
    """
    import os
    import signal

    from rl_attack_control.io.mcap.reader import McapRunReader
    node, executor, procs, _ = ros
    ns = f'/gone_{stopped}'
    out = tmp_path / 'r.mcap'
    recorder = procs.start('recorder', node_command(
        'recorder', '-r', f'__ns:={ns}', '-p', f'topics:=[{ns}/joint_states]',
        '-p', f'expect_nodes:=[{ns}/plant]', '-p', 'finish_timeout:=1.0', '-p', f'output:={out}'))
    peer, cmd, got = start_plant(ros, ns, '-p', 'wait_for_subscribers:=[joint_states=2]')
    for k in range(3):
        cmd.publish(effort(0.1, k))
        assert peer.spin_until(lambda: len(got) >= k + 2), procs.log('plant')
    if stopped == 'plant':
        procs.procs['plant'][0].send_signal(signal.SIGTERM)
        assert procs.wait('plant', 10) == 143, procs.log('plant')
        # its latched counters say where it stopped (they said step 0: nothing had changed)
        assert peer.spin_until(lambda: peer.rejected and peer.rejected[-1][0] == 3, 5), \
            peer.rejected
        assert procs.wait('recorder', 30) == 1, procs.log('recorder')
        assert (f'{ns}/plant left the graph' in procs.log('recorder')
                and 'closing the log incomplete' in procs.log('recorder')), procs.log('recorder')
    else:
        os.kill(recorder.pid, signal.SIGINT)
        assert procs.wait('recorder', 20) == 130, procs.log('recorder')
    with McapRunReader(out) as reader:
        assert reader.metadata()['recorder']['complete'] == 'false'
        assert reader.message_counts()[f'{ns}/joint_states'] == 4


def test_plant_without_an_attacker_drops_adversarial_input(ros):
    """
    Check that a plant without an attacker drops adversarial input.

    nodes/plant.py: with expect_adversarial_input false (no attacker in the run) a valid
    message on plant/adversarial_input is dropped as `unexpected` and v = 0 is applied, in
    realtime as in lockstep (realtime applied it).
    """
    node, _, procs, _ = ros
    ns = '/no_attacker'
    adversary = node.create_publisher(Float64MultiArray, f'{ns}/plant/adversarial_input',
                                      CONTROL_QOS)
    peer, cmd, got = start_plant(ros, ns, '-p', 'mode:=realtime',
                                 overrides=('timing.duration=30.0',))
    assert peer.spin_until(lambda: adversary.get_subscription_count() >= 1), procs.log('plant')
    adversary.publish(effort(50.0))
    assert peer.spin_until(lambda: peer.rejected and peer.rejected[-1][1]['unexpected'] == 1,
                           5), procs.log('plant')
    assert 'expect_adversarial_input is false' in procs.log('plant')


def test_a_lockstep_plant_whose_controller_left_says_so(ros):
    """
    Check that a lockstep plant whose controller left says so.

    nodes/plant.py, check_peers: a lockstep step waiting PEER_GRACE s for a command that
    nothing publishes any more (its controller died) is reported, with step_timeout 0 too
    (the wait was silent); once a publisher is back the step goes on.
    """
    node, _, procs, statuses = ros
    ns = '/left'
    peer, cmd, got = start_plant(ros, ns)
    cmd.publish(effort(0.1, 0))
    assert peer.spin_until(lambda: len(got) >= 2), procs.log('plant')
    node.destroy_publisher(cmd)
    text = (f'nothing publishes {ns}/effort_controller/commands any more (its node left?): '
            'step 1 for ever (step_timeout 0) waits for it')
    assert peer.spin_until(lambda: text in procs.log('plant'), 10), procs.log('plant')
    assert peer.spin_until(lambda: any(
        s.level == DiagnosticStatus.WARN and 'nothing publishes' in s.message
        for s in statuses if 'plant' in s.name), 5), statuses
    back = node.create_publisher(Float64MultiArray, f'{ns}/effort_controller/commands',
                                 CONTROL_QOS)
    assert peer.spin_until(lambda: back.get_subscription_count() >= 1), procs.log('plant')
    back.publish(effort(0.1, 1))
    assert peer.spin_until(lambda: len(got) >= 3), procs.log('plant')
    assert peer.spin_until(lambda: any(          # and the WARN is cleared
        s.level == DiagnosticStatus.OK and 'published again' in s.message
        for s in statuses if 'plant' in s.name), 5), statuses


def attacker_peer(ros, ns):
    """
    Act as an attacker's plant and controller in ``ns``.

    This test as an attacker's plant and controller in ``ns``: a peer listening to what it
    forwards (states, commands) and the publisher of its true states.
    """
    node, executor, _, _ = ros
    peer = Peer(node, executor, ns, 'attacker')
    peer.listen(JointState, f'{ns}/attacker/joint_states')
    peer.listen(Float64MultiArray, f'{ns}/effort_controller/commands')
    return peer, node.create_publisher(JointState, f'{ns}/joint_states', CONTROL_QOS)


def test_a_lockstep_attacker_waiting_for_a_controller_that_is_not_there_says_so(ros):
    """
    Check that a lockstep attacker waiting for a missing controller says so.

    nodes/attacker.py, check_peers: the man in the middle forwards state 0 and then waits
    for the controller's command; with nothing publishing it, it says so after PEER_GRACE s
    (with an attacker in between, the plant still sees a publisher of its commands).
    """
    node, executor, procs, _ = ros
    ns = '/mitm'
    peer, states = attacker_peer(ros, ns)
    procs.start('attacker', node_command('attacker', *args(
        ns, overrides=('timing.duration=2.0',
                       '"attack.0={type: bias, link: actuator, start: 0.5, amplitude: 1.0}"'))))
    assert peer.spin_until(lambda: states.get_subscription_count() >= 1, 30), procs.log('attacker')
    states.publish(messages.joint_state(JOINTS, [4.0, 2.0], 0, 0.1))
    forwarded = peer.got[f'{ns}/attacker/joint_states']
    assert peer.spin_until(lambda: forwarded), procs.log('attacker')
    text = f'nothing publishes {ns}/controller/commands any more (its node left?): step 0'
    assert peer.spin_until(lambda: text in procs.log('attacker'), 10), procs.log('attacker')


def test_plant_stops_the_run_when_the_state_leaves_its_bound(ros):
    _, _, procs, statuses = ros
    peer, cmd, got = start_plant(ros, '/bound', '-p', 'state_bound:=6.0')
    cmd.publish(effort(1.0e4, 0))                  # q leaves |q| <= 6 within the period
    assert procs.wait('plant', 20) == 5            # EXIT_UNSAFE
    assert peer.spin_until(lambda: peer.safety and peer.safety['state_bound_exceeded'] == 1,
                           10), peer.safety
    assert sorted(states_of(got)) == [0]           # the offending state was not published
    log = procs.log('plant')
    assert 'stopping the run at step 1' in log and 'left the bound |x_i| <= 6' in log
    errors = lambda: [s for s in statuses  # noqa: E731
                      if s.level == DiagnosticStatus.ERROR and 'plant' in s.name]
    assert peer.spin_until(errors, 10), statuses
    errors = errors()
    assert 'left the bound' in errors[-1].message
    assert any(kv.key == 'state' for kv in errors[-1].values)


def test_plant_applies_zero_effort_after_the_command_timeout(ros):
    _, _, procs, statuses = ros
    peer, cmd, got = start_plant(ros, '/rt', '-p', 'mode:=realtime', '-p', 'command_timeout:=0.3',
                                 overrides=('timing.duration=3.0',))
    # effort of the last period
    held = lambda: states_of(got)[max(states_of(got))][1].tolist()  # noqa: E731
    cmd.publish(effort(2.0))                        # one command: applied, then held
    assert peer.spin_until(lambda: held() == [2.0], 10), procs.log('plant')
    assert peer.spin_until(lambda: peer.safety and peer.safety['command_timeouts'] == 1
                           and peer.safety['zero_effort_steps'] >= 2, 10), peer.safety
    assert peer.spin_until(lambda: held() == [0.0], 10), procs.log('plant')
    cmd.publish(effort(1.0))                        # back
    assert peer.spin_until(lambda: held() == [1.0], 10), procs.log('plant')
    levels = lambda: [s.level for s in statuses if 'plant' in s.name]  # noqa: E731
    assert peer.spin_until(lambda: len(levels()) >= 2, 10), statuses
    assert levels()[:2] == [DiagnosticStatus.WARN, DiagnosticStatus.OK]
    # the run goes on to its end (the last command times out too): each silence is logged
    # once, not once a period
    assert procs.wait('plant', 30) == 0, procs.log('plant')
    log = procs.log('plant')
    silences = log.count('(command_timeout): applying zero effort')
    assert peer.spin_until(lambda: peer.safety['command_timeouts'] == silences, 10), \
        (peer.safety, log)
    assert 1 <= silences < peer.safety['zero_effort_steps'], (peer.safety, log)
    assert 'commands resumed' in log


# ---------------------------------------------------------------------------- controller

@pytest.mark.parametrize('on_stale', ['zero', 'hold'])
def test_controller_reports_a_stale_state(ros, on_stale):
    node, executor, procs, statuses = ros
    ns = f'/stale_{on_stale}'
    peer = Peer(node, executor, ns, 'controller')
    peer.listen(Float64MultiArray, f'{ns}/effort_controller/commands')
    pub = node.create_publisher(JointState, f'{ns}/joint_states', CONTROL_QOS)
    procs.start('controller', node_command('controller', *args(
        ns, '-p', 'mode:=realtime', '-p', 'stale_timeout:=0.25', '-p', f'on_stale:={on_stale}',
        overrides=('timing.duration=5.0',))))
    got = peer.got[f'{ns}/effort_controller/commands']
    assert peer.spin_until(lambda: pub.get_subscription_count() >= 1, 30), procs.log('controller')
    for k in range(3):
        msg = messages.joint_state(JOINTS, [4.0 - 0.1 * k, 2.0], k, 0.1)
        pub.publish(msg)
        assert peer.spin_until(lambda: len(got) >= k + 1), procs.log('controller')
    assert peer.spin_until(lambda: peer.safety and peer.safety['stale_events'] == 1
                           and peer.safety['stale_periods'] >= 3, 5), peer.safety
    commands = [messages.parse_effort(m, 1) for m in got]
    assert [s for s, _ in commands[:3]] == [0, 1, 2]
    if on_stale == 'zero':
        assert len(commands) > 3
        assert all(step is None and u.tolist() == [0.0] for step, u in commands[3:])
    else:
        assert len(commands) == 3
    count = len(got)
    # a plant that went on while silent: a few steps ahead (as far as the time since allows)
    pub.publish(messages.joint_state(JOINTS, [3.5, 1.0], 6, 0.1))
    assert peer.spin_until(
        lambda: any(messages.parse_effort(m, 1)[0] == 6 for m in got[count:]), 5)
    assert peer.spin_until(lambda: 'resuming' in procs.log('controller'), 10), \
        procs.log('controller')
    assert 'stale state: nothing new on' in procs.log('controller')
    levels = lambda: [s.level for s in statuses if s.name == 'controller: safety']  # noqa: E731
    assert peer.spin_until(lambda: len(levels()) >= 2, 10), statuses
    assert levels()[:2] == [DiagnosticStatus.WARN, DiagnosticStatus.OK]


def test_realtime_controller_refuses_a_state_ahead_of_the_clock(ros):
    """
    Check that the realtime controller refuses a state ahead of the clock.

    nodes/common.py, accept_state: in realtime one forged state stamped at step N (it would
    end the run) or far ahead (the real states after it would all be stale) is dropped as
    `future`, and forged states cannot walk the bound forward: it counts from the first state
    (0.5 s of slack, REALTIME_LEAD); the controller goes on with the real states. The loop's
    clock is this test's /clock (use_sim_time), so the bound is exact, whatever the machine's
    speed: the ROS clock stands at 0 until this test moves it.
    """
    from rosgraph_msgs.msg import Clock
    node, executor, procs, _ = ros
    ns = '/ahead'
    peer = Peer(node, executor, ns, 'controller')
    peer.listen(Float64MultiArray, f'{ns}/effort_controller/commands')
    pub = node.create_publisher(JointState, f'{ns}/joint_states', CONTROL_QOS)
    clock = node.create_publisher(Clock, '/clock', CONTROL_QOS)

    def future():
        return peer.rejected[-1][1]['future'] if peer.rejected else None
    procs.start('controller', node_command('controller', *args(
        ns, '-p', 'mode:=realtime', '-p', 'stale_timeout:=0.0', '-p', 'use_sim_time:=true',
        overrides=('timing.duration=100.0',))))                  # N = 1000 steps of 0.1 s
    got = peer.got[f'{ns}/effort_controller/commands']
    # matched, and its first (zero) counts are in: from here a refusal changes them
    assert peer.spin_until(lambda: pub.get_subscription_count() >= 1
                           and clock.get_subscription_count() >= 1 and future() == 0, 30), \
        procs.log('controller')

    def state(k):
        pub.publish(messages.joint_state(JOINTS, [4.0, 2.0], k, 0.1))

    def taken():
        return [messages.parse_effort(m, 1)[0] for m in got]

    def answered(k):
        """Send state ``k``; return whether it was taken (else it was refused as future)."""
        seen = (len(got), future())
        state(k)
        assert peer.spin_until(lambda: (len(got), future()) != seen, 10), procs.log('controller')
        return len(got) > seen[0]

    assert answered(0), procs.log('controller')
    for forged in (1000, 400):      # one at a time: keep-last-1 in realtime
        assert not answered(forged), taken()
    assert answered(1) and taken() == [0, 1]
    # forged states walking forward, each 0.5 s beyond the last accepted one: the bound counts
    # from the first state (step 0 at clock 0), so with the clock at 0 none gets past step 5
    # (from the last accepted state, all 20 would, to step 101)
    for _ in range(20):
        answered(max(taken()) + 5)
    assert max(taken()) <= math.ceil(0.5 / 0.1), taken()
    # the clock moves on 1 s: so does the bound, to step 15, and a real state of step 10 is
    # taken once the controller has the new time (until then it is refused, and sent again)
    for _ in range(20):
        clock.publish(messages.clock(10, 0.1))
        if answered(10):
            break
    assert max(taken()) == 10, taken()
    assert procs.alive('controller')
    log = procs.log('controller')
    assert 'step 1000 is ahead of the clock' in log and 'done at step' not in log, log


def test_realtime_controller_refuses_a_negative_first_state(ros):
    """
    Check that the realtime controller refuses a negative first state.

    The first state is taken as it comes (a restarted node follows the plant), but one
    stamped before 0 made the controller answer step -50 and refuse every real state as
    future: it is stale.
    """
    node, executor, procs, _ = ros
    ns = '/negative'
    peer = Peer(node, executor, ns, 'controller')
    peer.listen(Float64MultiArray, f'{ns}/effort_controller/commands')
    pub = node.create_publisher(JointState, f'{ns}/joint_states', CONTROL_QOS)
    procs.start('controller', node_command('controller', *args(
        ns, '-p', 'mode:=realtime', '-p', 'stale_timeout:=0.0')))
    got = peer.got[f'{ns}/effort_controller/commands']
    assert peer.spin_until(lambda: pub.get_subscription_count() >= 1, 30), procs.log('controller')
    forged = messages.joint_state(JOINTS, [4.0, 2.0], 0, 0.1)
    forged.header.stamp.sec = -5
    pub.publish(forged)
    assert peer.spin_until(lambda: peer.rejected and peer.rejected[-1][1]['stale'] == 1, 10), \
        procs.log('controller')
    pub.publish(messages.joint_state(JOINTS, [4.0, 2.0], 0, 0.1))
    assert peer.spin_until(lambda: len(got) == 1), procs.log('controller')
    assert messages.parse_effort(got[0], 1)[0] == 0


def test_realtime_attacker_refuses_commands_and_diagnostics_of_steps_it_has_not_forwarded(ros):
    """
    Check that the realtime attacker refuses messages of steps it has not forwarded.

    One command stamped step 10**6 before the first state made every real command stale for
    the run; diagnostics far ahead stayed worst_case's v_hat for good (realtime) or piled up
    (lockstep). Both are `future` now, and the real ones go through.
    """
    node, executor, procs, _ = ros
    ns = '/prestate'
    peer, states = attacker_peer(ros, ns)
    commands = node.create_publisher(Float64MultiArray, f'{ns}/controller/commands', CONTROL_QOS)
    diagnostics = node.create_publisher(Float64MultiArray, f'{ns}/controller/diagnostics',
                                        CONTROL_QOS)
    worst_case = SCENARIOS / 'worst_case.yaml'            # T = 0.1 s, v = v_hat on beta
    procs.start('attacker', node_command(
        'attacker', '-r', f'__ns:={ns}', '-p', f'scenario_file:={worst_case}',
        '-p', 'overrides:=[timing.duration=100.0, attack.0.start=0.0]', '-p', 'mode:=realtime',
        '-p', 'status_period:=0.05', '-p', 'wait_for_peers:=false'))
    assert peer.spin_until(lambda: all(
        p.get_subscription_count() >= 1 for p in (states, commands, diagnostics)), 30), \
        procs.log('attacker')

    def future():
        return peer.rejected[-1][1]['future'] if peer.rejected else 0
    commands.publish(effort(0.3, 10 ** 6))
    assert peer.spin_until(lambda: future() == 1, 10), procs.log('attacker')
    states.publish(messages.joint_state(JOINTS, [4.0, 2.0], 0, 0.1))
    assert peer.spin_until(lambda: peer.got[f'{ns}/attacker/joint_states'], 10), \
        procs.log('attacker')
    reference = build(load_scenario(worst_case, ['timing.duration=100.0'])).controller
    far = messages.diagnostics(reference.step(0, np.array([4.0, 2.0])))
    far.data = [1e6] + list(far.data)[1:]              # the step section: step 10**6
    diagnostics.publish(far)
    assert peer.spin_until(lambda: future() == 2, 10), procs.log('attacker')
    commands.publish(effort(0.3, 0))
    sent = peer.got[f'{ns}/effort_controller/commands']
    assert peer.spin_until(lambda: sent, 10), procs.log('attacker')
    assert messages.parse_effort(sent[0], 1)[0] == 0


def test_controller_reports_the_weight_guard_and_the_effort_limit(ros):
    """
    Check that the controller reports the weight guard and the effort limit.

    manipulator_game starts from weights of norm sqrt(3): with max_weight_norm 1.5 the guard
    scales them back in the very first update.
    """
    node, executor, procs, statuses = ros
    ns = '/guard'
    scenario = SCENARIOS / 'manipulator_game.yaml'
    overrides = ['timing.duration=1.0', 'controller.max_weight_norm=1.5',
                 'controller.effort_limit=0.5']
    peer = Peer(node, executor, ns, 'controller')
    peer.listen(Float64MultiArray, f'{ns}/effort_controller/commands')
    peer.listen(Float64MultiArray, f'{ns}/controller/diagnostics')
    pub = node.create_publisher(JointState, f'{ns}/joint_states', CONTROL_QOS)
    procs.start('controller', node_command(
        'controller', '-r', f'__ns:={ns}', '-p', f'scenario_file:={scenario}',
        '-p', f'overrides:=[{", ".join(overrides)}]', '-p', 'status_period:=0.05',
        '-p', 'wait_for_peers:=false'))
    got = peer.got[f'{ns}/effort_controller/commands']
    assert peer.spin_until(lambda: pub.get_subscription_count() >= 1, 30), procs.log('controller')
    xs = [[1.0, 0.0], [0.99, -0.1], [0.98, -0.2]]
    for k, x in enumerate(xs):
        pub.publish(messages.joint_state(JOINTS, x, k, 0.01))
        assert peer.spin_until(lambda: len(got) >= k + 1), procs.log('controller')
    reference = build(load_scenario(scenario, overrides)).controller
    assert peer.spin_until(lambda: len(peer.got[f'{ns}/controller/diagnostics']) >= 3)
    diags = [messages.parse_diagnostics(m) for m in peer.got[f'{ns}/controller/diagnostics']]
    for k, (x, d, m) in enumerate(zip(xs, diags, got)):
        out = reference.step(k, np.array(x))
        assert messages.parse_effort(m, 1)[1].tolist() == out.effort.tolist() == [0.5]
        assert d['saturated'][0] == 1.0 and d['guard_events'][0] == out.guard_events
    # acted at step 0
    assert diags[0]['guard_events'][0] == 0 and diags[1]['guard_events'][0] >= 1
    assert peer.spin_until(lambda: peer.safety
                           and peer.safety['guard_events'] == reference.guard.events
                           and peer.safety['saturated_steps'] == 3, 5), peer.safety
    assert peer.spin_until(lambda: any(
        s.level == DiagnosticStatus.WARN and 'weight guard acted in the update of step 0'
        in s.message for s in statuses), 10), statuses
    assert 'clipped to the effort limit 0.5' in procs.log('controller')


# ---------------------------------------------------------------------------- configuration

ATTACKS = {'attack_type': '{type: laser, link: sensor}', 'attack_link': '{type: bias, link: wire}',
           'attack_window': '{type: bias, link: sensor, start: 3.0, stop: 2.0}'}
CONFIG_ERRORS = {   # label: (node, parameters, text the error must contain)
    'attack_type': ('attacker', {}, 'attack.0.type'),
    'attack_link': ('attacker', {}, 'attack.0.link'),
    'attack_window': ('attacker', {}, 'attack.0.stop'),
    'gamma_controller': ('controller', {'overrides': ['controller.gamma=2.0']},
                         'controller.gamma'),
    'gamma_plant': ('plant', {'overrides': ['controller.gamma=2.0']},
                    'attenuation bound gamma* = 3'),
    'plant_bound': ('plant', {'state_bound': -1.0}, 'state_bound'),
    'controller_on_stale': ('controller', {'on_stale': 'maybe'}, 'on_stale'),
    'recorder_unwritable': ('recorder', {'output': '/proc/rl_attack_control/run.mcap'},
                            '/proc/rl_attack_control/run.mcap'),
    'recorder_directory': ('recorder', {'output': '/tmp'}, '/tmp'),
    'plant_typo': ('plant', {'comand_timeout': 2.0},
                   "comand_timeout: not a parameter of plant; did you mean 'command_timeout'?"),
}


@pytest.fixture(scope='module')
def config_runs(tmp_path_factory):
    """Every misconfigured node started at once; -> label: (exit code, log)."""
    import yaml
    tmp = tmp_path_factory.mktemp('config')
    procs = Processes(tmp)
    try:
        for label, (name, params, _) in CONFIG_ERRORS.items():
            values = ({'scenario_file': str(SCENARIO), **params} if name != 'recorder'
                      else dict(params))
            if label in ATTACKS:
                values['overrides'] = [f'attack.0={ATTACKS[label]}']
            path = tmp / f'{label}.yaml'
            path.write_text(yaml.safe_dump({f'/{label}/{name}': {'ros__parameters': values}}))
            procs.start(label, node_command(name, '-r', f'__ns:=/{label}',
                                            '--params-file', str(path)))
        out = {}
        for label in CONFIG_ERRORS:
            code = procs.wait(label, 60)
            out[label] = (code, procs.log(label))
        return out
    finally:
        procs.stop_all()


@pytest.mark.parametrize('label', sorted(CONFIG_ERRORS))
def test_misconfigured_node_exits_2_naming_the_key(config_runs, label):
    code, log = config_runs[label]
    assert code == 2, log
    assert CONFIG_ERRORS[label][2] in log, log
    assert 'discovery complete' not in log and 'recording to' not in log   # nothing ran
    assert 'Traceback' not in log


def test_use_sim_time_set_at_runtime_is_refused(ros):
    """
    Check that use_sim_time set at runtime is refused.

    SetParameters use_sim_time=true answered successful and froze a running plant: the
    clock is chosen at start (SPEC §6), a change at runtime is refused.
    """
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    node, executor, procs, _ = ros
    peer, cmd, got = start_plant(ros, '/simtime')
    client = node.create_client(SetParameters, '/simtime/plant/set_parameters')
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(SetParameters.Request(parameters=[ParameterMsg(
        name='use_sim_time', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                  bool_value=True))]))
    assert spin_until(executor, future.done, 10)
    result = future.result().results[0]
    assert not result.successful and 'read at start' in result.reason
    n = len(got)
    cmd.publish(effort(0.0, 0))                  # the plant still steps
    assert peer.spin_until(lambda: len(got) > n, 10), procs.log('plant')


def test_a_plant_of_an_attacked_scenario_without_its_attacker_says_it_is_not_attacked(ros):
    """
    Check that a plant of an attacked scenario without attacker says so.

    A launch without attacker:=true ran actuator_bias unattacked, the log named the
    scenario, the numbers were the clean run's, and nothing said so.
    """
    _, _, procs, _ = ros
    procs.start('plant', node_command(
        'plant', '-r', '__ns:=/unattacked', '-p',
        f'scenario_file:={SCENARIOS / "actuator_bias.yaml"}', '-p', 'wait_for_peers:=false'))
    assert spin_until(ros[1], lambda: 'NOT under attack' in procs.log('plant'), 20), \
        procs.log('plant')
    assert 'the scenario has 1 attack(s) but expect_adversarial_input is false' in \
        procs.log('plant')


def test_a_command_line_rcl_cannot_parse_exits_2(tmp_path):
    procs = Processes(tmp_path)
    try:
        procs.start('plant', node_command('plant', '-p', 'overrides:=[a={b: c}]'))
        assert procs.wait('plant', 30) == 2
        assert 'bad command line arguments' in procs.log('plant')
    finally:
        procs.stop_all()


def test_non_finite_inputs_never_reach_the_safety_helpers():
    """The nodes' parsers refuse non-finite values before the plant's saturation sees them."""
    with pytest.raises(messages.Rejected, match='non_finite'):
        messages.parse_effort(effort(math.nan, 0), 1)
