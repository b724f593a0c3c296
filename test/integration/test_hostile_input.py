"""
Issue 5: every kind of invalid message is refused by the nodes.

Issue 5: every kind of invalid message, on every input of the plant, the controller and the
attacker: each is refused, counted under its reason on the node's ~/rejected, answered with
nothing, and the node keeps running — and still computes what the core computes from the valid
messages that follow.

The three nodes are started once for the module (lockstep, each in a namespace of its own, this
test node playing their peers) and advanced to step 2 with valid messages, so that step 0 is
stale and step 1 a duplicate on every link; then each test sends one kind and watches the count,
and the node's own count of what it sent (its ~/sent_counts) shows it answered nothing. The tests
that go on to valid steps start three nodes of their own (``fresh_suite``), so that no test
depends on which ran before it.
"""
import contextlib
import math

import numpy as np
import pytest
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import PlantSimulator
from rl_attack_control.protocol import messages
from rl_attack_control.protocol.qos import CONTROL_QOS, LATCHED_QOS
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from suite_helpers import node_command, rclpy_test_node, SCENARIOS, spin_until

SCENARIO = SCENARIOS / 'worst_case.yaml'          # an attack that reads the controller's v_hat
OVERRIDES = ['timing.duration=1.0', 'attack.0.start=0.0']
NAMESPACES = {'plant': '/p', 'controller': '/c', 'attacker': '/a'}
JOINTS = ['joint1']
X = {0: [4.0, 2.0], 1: [3.9, 1.5], 2: [3.8, 1.1]}


def node_args(name, prefix='', *extra):
    return node_command(name, '-r', f'__ns:={prefix}{NAMESPACES[name]}',
                        '-p', f'scenario_file:={SCENARIO}',
                        '-p', f'overrides:=[{", ".join(OVERRIDES)}]', '-p', 'status_period:=0.05',
                        '-p', 'wait_for_peers:=false', *extra)


def js(step, names=JOINTS, position=None, velocity=None, nanosec=None):
    x = X.get(step, X[2])
    msg = JointState()
    msg.header.stamp = messages.step_stamp(step, 0.1)
    if nanosec is not None:
        msg.header.stamp.nanosec = nanosec
    msg.name = list(names)
    msg.position = list(x[:1] if position is None else position)
    msg.velocity = list(x[1:] if velocity is None else velocity)
    return msg


def f64(values, label=None, dims=1, offset=0):
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    if label is not None:
        msg.layout.dim = [MultiArrayDimension(label=label, size=len(msg.data),
                                              stride=len(msg.data))
                          for _ in range(dims)]
    msg.layout.data_offset = offset
    return msg


JOINT_STATE_KINDS = [      # (kind, message, reason)
    ('nan_position', lambda: js(2, position=[math.nan]), 'non_finite'),
    ('inf_velocity', lambda: js(2, velocity=[math.inf]), 'non_finite'),
    ('wrong_size_position', lambda: js(2, position=[1.0, 2.0]), 'wrong_size'),
    ('missing_velocity', lambda: js(2, velocity=[]), 'wrong_size'),
    ('wrong_size_effort', lambda: (lambda m: (setattr(m, 'effort', [1.0, 2.0]), m)[1])(js(2)),
     'wrong_size'),
    ('unknown_joint', lambda: js(2, names=['intruder']), 'joint_names'),
    ('missing_joint_name', lambda: js(2, names=[]), 'joint_names'),
    ('repeated_joint', lambda: js(2, names=JOINTS * 2, position=[1.0, 1.0], velocity=[0.0, 0.0]),
     'joint_names'),
    ('empty', lambda: JointState(), 'empty'),
    ('bad_nanosec', lambda: js(2, nanosec=10 ** 9), 'malformed'),
    ('stale', lambda: js(0), 'stale'),
    ('duplicate', lambda: js(1), 'duplicate'),
    ('future', lambda: js(9), 'future'),
]
EFFORT_KINDS = [
    ('nan', lambda: f64([math.nan], 'step:2'), 'non_finite'),
    ('inf', lambda: f64([-math.inf]), 'non_finite'),
    ('wrong_size', lambda: f64([1.0, 2.0], 'step:2'), 'wrong_size'),
    ('empty', lambda: Float64MultiArray(), 'empty'),
    ('data_offset', lambda: f64([1.0], 'step:2', offset=1), 'malformed'),
    ('bad_tag', lambda: f64([1.0], 'stp:2'), 'malformed'),
    ('non_integer_tag', lambda: f64([1.0], 'step:two'), 'malformed'),
    ('negative_tag', lambda: f64([1.0], 'step:-1'), 'malformed'),
    ('two_dims', lambda: f64([1.0], 'step:2', dims=2), 'malformed'),
    ('stale', lambda: f64([1.0], 'step:0'), 'stale'),
    ('duplicate', lambda: f64([1.0], 'step:1'), 'duplicate'),
    ('future', lambda: f64([1.0], 'step:9'), 'future'),
]


def diagnostics_kinds(good):
    """Bad /controller/diagnostics for the attacker, from a valid message of step 2."""
    def edit(fn):
        def make():
            msg = good(2)
            fn(msg)
            return msg
        return make

    def nan_v_hat(msg):
        labels = [d.label for d in msg.layout.dim]
        offset = sum(d.size for d in msg.layout.dim[:labels.index('v_hat')])
        data = list(msg.data)
        data[offset] = math.nan
        msg.data = data

    def wrong_v_hat(msg):
        labels = [d.label for d in msg.layout.dim]
        i = labels.index('v_hat')
        offset = sum(d.size for d in msg.layout.dim[:i])
        data = list(msg.data)
        data.insert(offset, 0.0)
        msg.data = data
        msg.layout.dim[i].size += 1
        msg.layout.dim[i].stride += 1

    return [
        ('empty', lambda: Float64MultiArray(), 'empty'),
        ('no_sections', edit(lambda m: setattr(m.layout, 'dim', [])), 'malformed'),
        ('wrong_sections', edit(lambda m: setattr(m.layout.dim[1], 'label', 'resid')),
         'malformed'),
        ('sizes_disagree', edit(lambda m: setattr(m, 'data', list(m.data)[:-1])), 'wrong_size'),
        ('nan_v_hat', edit(nan_v_hat), 'non_finite'),
        ('v_hat_wrong_size', edit(wrong_v_hat), 'wrong_size'),
        ('duplicate', lambda: good(1), 'duplicate'),
        ('stale', lambda: good(0), 'stale'),
        ('future', lambda: good(2), 'future'),          # beyond the last state forwarded (1)
    ]


class Suite:
    """The three nodes and this test's side of their links."""

    def __init__(self, node, executor, procs, prefix=''):
        self.node, self.executor, self.procs, self.prefix = node, executor, procs, prefix
        self.comp = build(load_scenario(SCENARIO, OVERRIDES))
        self.rejected = dict.fromkeys(NAMESPACES)
        self.sent = {name: [] for name in NAMESPACES}       # each ~/sent_counts, in order
        self.outputs = {}
        for name, ns in NAMESPACES.items():
            node.create_subscription(Float64MultiArray, f'{prefix}{ns}/{name}/rejected',
                                     lambda m, name=name: self.rejected.__setitem__(
                                         name, messages.parse_counters(m)[1]), LATCHED_QOS)
            node.create_subscription(Float64MultiArray, f'{prefix}{ns}/{name}/sent_counts',
                                     lambda m, name=name: self.sent[name].append(
                                         messages.parse_counters(m)[1]), LATCHED_QOS)
        self.listen(JointState, '/p/joint_states', 'plant')
        self.listen(Float64MultiArray, '/c/effort_controller/commands', 'controller')
        for topic in ('/a/attacker/joint_states', '/a/effort_controller/commands',
                      '/a/plant/adversarial_input', '/a/attacker/injected'):
            self.listen(JointState if topic.endswith('joint_states') else Float64MultiArray,
                        topic, 'attacker')
        self.pubs = {
            ('plant', 'command'): node.create_publisher(
                Float64MultiArray, prefix + '/p/effort_controller/commands', CONTROL_QOS),
            ('plant', 'adversarial'): node.create_publisher(
                Float64MultiArray, prefix + '/p/plant/adversarial_input', CONTROL_QOS),
            ('controller', 'state'): node.create_publisher(
                JointState, prefix + '/c/joint_states', CONTROL_QOS),
            ('attacker', 'state'): node.create_publisher(
                JointState, prefix + '/a/joint_states', CONTROL_QOS),
            ('attacker', 'command'): node.create_publisher(
                Float64MultiArray, prefix + '/a/controller/commands', CONTROL_QOS),
            ('attacker', 'diagnostics'): node.create_publisher(
                Float64MultiArray, prefix + '/a/controller/diagnostics', CONTROL_QOS),
        }
        # the controller the test compares with, and the diagnostics it feeds the attacker
        self.reference = build(load_scenario(SCENARIO, OVERRIDES)).controller
        self.diag_source = build(load_scenario(SCENARIO, OVERRIDES)).controller
        self.diag_steps = {}

    def listen(self, msg_type, topic, owner):
        self.outputs[topic] = []
        self.node.create_subscription(msg_type, self.prefix + topic,
                                      lambda m: self.outputs[topic].append(m), CONTROL_QOS)

    def diagnostics(self, step):
        if step not in self.diag_steps:
            self.diag_steps[step] = self.diag_source.step(step, np.array(X[step]))
        return messages.diagnostics(self.diag_steps[step])

    def spin_until(self, predicate, timeout=10.0):
        return spin_until(self.executor, predicate, timeout)

    def count(self, name, reason):
        value = self.rejected[name]
        return -1 if value is None else value[reason]

    def output_counts(self):
        return {t: len(v) for t, v in self.outputs.items()}

    def sent_now(self, name):
        """
        Return what ``name`` has sent per topic by now.

        What ``name`` has sent per topic by now: its second ~/sent_counts from here on (the
        first may have been on its way already), without its ``done`` flag.
        """
        seen = len(self.sent[name])
        assert self.spin_until(lambda: len(self.sent[name]) >= seen + 2), self.logs()
        return {k: v for k, v in self.sent[name][-1].items() if k != 'done'}


@contextlib.contextmanager
def started_suite(tmp_path, prefix=''):
    """Return the three nodes advanced to step 2, and this test's side of their links."""
    with rclpy_test_node('hostile_input_test' + prefix.replace('/', '_'), tmp_path) as (
            node, executor, procs):
        s = Suite(node, executor, procs, prefix)
        procs.start('plant', node_args('plant', prefix, '-p', 'expect_adversarial_input:=true'))
        procs.start('controller', node_args('controller', prefix))
        procs.start('attacker', node_args('attacker', prefix))
        logs = lambda: '\n'.join(f'--- {n}\n{procs.log(n)}' for n in NAMESPACES)  # noqa: E731
        s.logs = logs
        pubs_matched = lambda: all(  # noqa: E731
            p.get_subscription_count() >= 1 for p in s.pubs.values())
        assert s.spin_until(
            lambda: pubs_matched() and len(s.outputs['/p/joint_states']) >= 1, 60), logs()
        # advance every node to step 2 with valid messages
        for k in (0, 1):
            s.pubs[('plant', 'command')].publish(f64([0.5 * (k + 1)], f'step:{k}'))
            s.pubs[('plant', 'adversarial')].publish(f64([0.1 * k], f'step:{k}'))
            s.pubs[('controller', 'state')].publish(js(k))
            s.pubs[('attacker', 'state')].publish(js(k))
            assert s.spin_until(lambda: len(s.outputs['/a/attacker/joint_states']) > k), logs()
            s.pubs[('attacker', 'command')].publish(f64([0.3], f'step:{k}'))
            s.pubs[('attacker', 'diagnostics')].publish(s.diagnostics(k))
            assert s.spin_until(lambda: len(s.outputs['/p/joint_states']) > k + 1
                                and len(s.outputs['/c/effort_controller/commands']) > k
                                and len(s.outputs['/a/attacker/injected']) > k), logs()
        assert s.spin_until(lambda: all(v is not None for v in s.rejected.values()), 10), logs()
        assert all(sum(v.values()) == 0 for v in s.rejected.values()), s.rejected
        # from here on (refused messages only) what each node has sent stays as it is now
        s.baseline = {name: s.sent_now(name) for name in NAMESPACES}
        yield s


@pytest.fixture(scope='module')
def suite(tmp_path_factory):
    with started_suite(tmp_path_factory.mktemp('hostile')) as s:
        yield s


@pytest.fixture
def fresh_suite(tmp_path):
    """Nodes of this test's own (their own namespaces), for a test that sends valid steps."""
    with started_suite(tmp_path, '/fresh') as s:
        yield s


CASES = ([('plant', 'command', *k) for k in EFFORT_KINDS]
         + [('plant', 'adversarial', *k) for k in EFFORT_KINDS]
         + [('controller', 'state', *k) for k in JOINT_STATE_KINDS]
         + [('attacker', 'state', *k) for k in JOINT_STATE_KINDS]
         + [('attacker', 'command', *k) for k in EFFORT_KINDS]
         + [('attacker', 'diagnostics', kind, None, reason)
            for kind, _, reason in diagnostics_kinds(lambda step: None)])


@pytest.mark.parametrize('name, link, kind, make, reason', CASES,
                         ids=[f'{c[0]}-{c[1]}-{c[2]}' for c in CASES])
def test_invalid_message_is_refused_and_counted(suite, name, link, kind, make, reason):
    if make is None:
        make = {k: m for k, m, _ in diagnostics_kinds(suite.diagnostics)}[kind]
    before = suite.count(name, reason)
    suite.pubs[(name, link)].publish(make())
    assert suite.spin_until(lambda: suite.count(name, reason) >= before + 1, 10), \
        (suite.rejected[name], suite.logs())
    # the node's own count of what it sent, published after it counted the refusal
    assert suite.sent_now(name) == suite.baseline[name], 'a refused message was answered'
    assert suite.procs.alive(name), suite.logs()


def refuse_every_kind(s):
    """Send every invalid kind of CASES to its node and wait until each has counted them all."""
    expected = {name: sum(s.rejected[name].values()) for name in NAMESPACES}
    for name, link, kind, make, _reason in CASES:
        if make is None:
            make = {k: m for k, m, _ in diagnostics_kinds(s.diagnostics)}[kind]
        s.pubs[(name, link)].publish(make())
        expected[name] += 1
    assert s.spin_until(lambda: all(sum(s.rejected[n].values()) >= c
                                    for n, c in expected.items())), (s.rejected, s.logs())
    return expected


def test_nodes_still_compute_the_core_numbers_afterwards(fresh_suite):
    """
    Check that the nodes still compute the core numbers after refused messages.

    Step 2 with valid messages, after every refused one: the plant integrates exactly the
    command it got, the controller's command is the core's for the states it accepted.
    """
    s = fresh_suite
    refuse_every_kind(s)
    s.pubs[('plant', 'command')].publish(f64([0.7], 'step:2'))
    s.pubs[('plant', 'adversarial')].publish(f64([0.2], 'step:2'))
    s.pubs[('controller', 'state')].publish(js(2))
    assert s.spin_until(lambda: len(s.outputs['/p/joint_states']) >= 4
                        and len(s.outputs['/c/effort_controller/commands']) >= 3), s.logs()
    states = [messages.parse_joint_state(m, JOINTS, 2, 0.1) for m in s.outputs['/p/joint_states']]
    assert [st[0] for st in states] == [0, 1, 2, 3]
    sim = PlantSimulator(s.comp.plant, s.comp.x0, s.comp.period, s.comp.substeps)
    for k, (u, v) in enumerate([(0.5, 0.0), (1.0, 0.1), (0.7, 0.2)]):
        assert states[k + 1][1].tolist() == sim.advance(np.array([u]), np.array([v])).tolist()
    commands = [messages.parse_effort(m, 1) for m in s.outputs['/c/effort_controller/commands']]
    assert [c[0] for c in commands] == [0, 1, 2]
    for step, effort in commands:
        assert effort.tolist() == s.reference.step(step, np.array(X[step])).effort.tolist()
    for name in NAMESPACES:
        assert s.procs.alive(name), s.logs()
    total = {name: sum(s.rejected[name].values()) for name in NAMESPACES}
    assert total['plant'] == 2 * len(EFFORT_KINDS)
    assert total['controller'] == len(JOINT_STATE_KINDS)
    assert total['attacker'] \
        == len(JOINT_STATE_KINDS) + len(EFFORT_KINDS) + len(diagnostics_kinds(None))


def test_raw_garbage_bytes_are_counted_malformed_and_the_next_step_is_exact(fresh_suite):
    """
    Check that raw garbage bytes are counted malformed and the next step is exact.

    Serialized bytes that are no CDR message (``Publisher.publish(bytes)``) on the plant's
    command and adversarial links and the controller's state link: each counted ``malformed``
    (SuiteNode.loop_subscription's CdrError), nothing answered, the nodes alive; then the step
    they waited for, sent valid, is what the core computes (the plant from its last state, the
    controller's commands those of a clean controller fed the same states).
    """
    s = fresh_suite
    plant_step, x_last, _ = messages.parse_joint_state(s.outputs['/p/joint_states'][-1],
                                                       JOINTS, 2, 0.1)
    state_step = len(s.outputs['/c/effort_controller/commands'])
    head = b'\x00\x01\x00\x00\xff\xff\xff\xff'         # layout.dim / header.stamp run past the end
    # link -> bytes; the last one is the awaited message cut short by 4 bytes (DDS pads a payload
    # with zeros to a multiple of 4, so a cut of 1..3 bytes can arrive as a valid message)
    garbage = {
        ('plant', 'command'): [head, b'\x01\x00' + bytes(10),
                               messages.effort_cdr([0.4], plant_step)[:-4]],
        ('plant', 'adversarial'): [head, messages.effort_cdr([0.1], plant_step)[:-4]],
        ('controller', 'state'): [head,
                                  messages.joint_state_cdr(JOINTS, X[2], state_step, 0.1)[:-4]],
    }
    expected = {name: s.count(name, 'malformed')
                + sum(len(v) for (n, _), v in garbage.items() if n == name)
                for name in ('plant', 'controller')}
    outputs = s.output_counts()
    for link, payloads in garbage.items():
        for data in payloads:
            s.pubs[link].publish(data)
    assert s.spin_until(
        lambda: all(s.count(n, 'malformed') >= c for n, c in expected.items()), 10), \
        (s.rejected, s.logs())
    for name in expected:
        assert s.sent_now(name) == s.baseline[name], f'garbage was answered by the {name}'
    assert {n: s.count(n, 'malformed') for n in expected} == expected
    assert s.output_counts() == outputs, 'garbage was answered'
    assert all(s.procs.alive(name) for name in NAMESPACES), s.logs()

    s.pubs[('plant', 'command')].publish(f64([0.4], f'step:{plant_step}'))
    s.pubs[('plant', 'adversarial')].publish(f64([0.1], f'step:{plant_step}'))
    s.pubs[('controller', 'state')].publish(js(state_step))
    assert s.spin_until(lambda: len(s.outputs['/p/joint_states']) > outputs['/p/joint_states']
                        and len(s.outputs['/c/effort_controller/commands']) > state_step), s.logs()
    step, x, _ = messages.parse_joint_state(s.outputs['/p/joint_states'][-1], JOINTS, 2, 0.1)
    sim = PlantSimulator(s.comp.plant, x_last, s.comp.period, s.comp.substeps)
    assert step == plant_step + 1
    assert x.tolist() == sim.advance(np.array([0.4]), np.array([0.1])).tolist()
    clean = build(load_scenario(SCENARIO, OVERRIDES)).controller
    commands = [messages.parse_effort(m, 1) for m in s.outputs['/c/effort_controller/commands']]
    assert [c[0] for c in commands] == list(range(state_step + 1))
    for k, effort in commands:
        assert effort.tolist() == clean.step(k, np.array(X.get(k, X[2]))).effort.tolist()
