"""
SPEC §2: the node suite as separate processes, seen through rclpy's graph API.

- the attacked suite started by hand with the command lines `run` uses: node names, topic
  names and types, publisher/subscriber counts, the controller's remaps; then it runs to the
  end and every node exits 0;
- a params file and a `-p` override change what a node does;
- a remap moves a node's topic.
"""
import pytest
import rclpy
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.reader import McapRunReader
from rl_attack_control.orchestration import executables, params as run_params
from rl_attack_control.protocol import messages
from rl_attack_control.protocol import wire
from rl_attack_control.protocol.qos import CONTROL_QOS
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import node_command, REPO, SCENARIOS, spin_until
import yaml

F64 = 'std_msgs/msg/Float64MultiArray'
JS = 'sensor_msgs/msg/JointState'


TEST_NODE_NAME = 'graph_test'


def test_attacked_suite_graph_then_run_to_the_end(ros, tmp_path):
    node, executor, procs = ros
    scenario = load_scenario(SCENARIOS / 'worst_case.yaml',
                             ['timing.duration=1.0', 'attack.0.start=0.3'])
    out = tmp_path / 'graph.mcap'
    params = run_params.node_parameters(scenario, True, out, {'run': {'command': 'test_graph'}})
    # hold the plant at step 0 until this test subscribes too (a third /joint_states reader)
    params['plant']['wait_for_subscribers'] = ['joint_states=3', '/clock=1']
    for name in ('recorder', 'controller', 'attacker', 'plant'):
        path = tmp_path / f'{name}.yaml'
        path.write_text(yaml.safe_dump({name: {'ros__parameters': params[name]}}))
        procs.start(name, executables.command_line(name, path, attacked=True))

    expected = {  # topic: (type, publishers, subscribers)
        wire.JOINT_STATES: (JS, 1, 2),                  # plant -> attacker, recorder
        wire.TAMPERED_JOINT_STATES: (JS, 1, 2),         # attacker -> controller, recorder
        wire.CONTROLLER_COMMANDS: (F64, 1, 2),          # controller -> attacker, recorder
        wire.COMMANDS: (F64, 1, 2),                     # attacker -> plant, recorder
        wire.ADVERSARIAL_INPUT: (F64, 1, 2),            # attacker -> plant, recorder
        wire.DIAGNOSTICS: (F64, 1, 2),                  # controller -> attacker (v_hat), recorder
        wire.WEIGHTS: (F64, 1, 1), wire.REFERENCE: (JS, 1, 1), wire.INJECTED: (F64, 1, 1),
        wire.CLOCK: ('rosgraph_msgs/msg/Clock', 1, 1),
        '/plant/sent_counts': (F64, 1, 1), '/controller/rejected': (F64, 1, 1),
    }

    def graph_matches():
        types = dict(node.get_topic_names_and_types())
        return all(types.get(t) == [ty] and node.count_publishers(t) == p
                   and node.count_subscribers(t) == s for t, (ty, p, s) in expected.items())

    ok = spin_until(executor, graph_matches, 40)
    if not ok:
        types = dict(node.get_topic_names_and_types())
        state = {t: (types.get(t), node.count_publishers(t), node.count_subscribers(t))
                 for t in expected}
        logs = '\n'.join(procs.log(n) for n in ('plant', 'controller', 'attacker', 'recorder'))
        pytest.fail(f'graph: {state}\n{logs}')
    names = {'plant', 'controller', 'attacker', 'recorder'}
    assert spin_until(executor, lambda: names <= set(node.get_node_names()), 10), \
        node.get_node_names()

    def nodes_of(infos):
        return sorted(i.node_name for i in infos)

    # the attacker sits in the middle by remapping the controller only
    assert nodes_of(node.get_subscriptions_info_by_topic(wire.JOINT_STATES)) \
        == ['attacker', 'recorder']
    assert nodes_of(node.get_subscriptions_info_by_topic(wire.TAMPERED_JOINT_STATES)) \
        == ['controller', 'recorder']
    assert nodes_of(node.get_publishers_info_by_topic(wire.CONTROLLER_COMMANDS)) == ['controller']
    assert nodes_of(node.get_publishers_info_by_topic(wire.COMMANDS)) == ['attacker']
    assert nodes_of(node.get_subscriptions_info_by_topic(wire.COMMANDS)) == ['plant', 'recorder']
    info = node.get_publishers_info_by_topic(wire.COMMANDS)[0].qos_profile
    assert info.reliability == rclpy.qos.ReliabilityPolicy.RELIABLE

    # the third reader releases the plant: the suite runs to the end and every node exits 0
    states = []
    node.create_subscription(JointState, wire.JOINT_STATES, states.append, CONTROL_QOS)
    for name in ('plant', 'controller', 'attacker', 'recorder'):
        deadline = 30 if name == 'plant' else 15
        assert spin_until(executor, lambda: not procs.alive(name), deadline), procs.log(name)
        assert procs.wait(name, 1) == 0, procs.log(name)
    # the nodes may exit before this process has taken every delivered message off its queue
    assert spin_until(executor, lambda: len(states) >= 11, 10), len(states)
    assert len(states) == 11
    with McapRunReader(out) as reader:
        assert reader.metadata()['recorder']['complete'] == 'true'
        assert reader.message_counts()[wire.INJECTED] == 10


def test_params_file_and_override_change_a_node(ros, tmp_path):
    node, executor, procs = ros
    params = tmp_path / 'plant.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'scenario_file': 'config/scenarios/paper_manipulator.yaml',     # relative: found from CWD
        'overrides': ['timing.period=0.05', 'timing.duration=0.5'],
        'joints': ['shoulder'], 'mode': 'realtime',
        'on_stale': 'hold',              # controller parameters, in a file shared by nodes
        'stale_timeout': 0.5}}}))        # (one that resembles the plant's step_timeout)
    seen = {'a': [], 'b': [], 'c': []}
    for key in seen:
        node.create_subscription(JointState, f'/{key}/joint_states', seen[key].append, CONTROL_QOS)
    procs.start('a', node_command('plant', '--params-file', str(params), '-r', '__node:=plant_a',
                                  '-r', 'joint_states:=/a/joint_states', '-r', '/clock:=/a/clock'))
    procs.start('b', node_command('plant', '--params-file', str(params), '-r', '__node:=plant_b',
                                  '-p', 'joints:=[elbow]', '-r', 'joint_states:=/b/joint_states',
                                  '-r', '/clock:=/b/clock'))
    # the packaged params file, with -p overriding two of its values
    # (its wait_for_subscribers counts the recorder too: here there is none)
    procs.start('c', node_command('plant', '--params-file', str(REPO / 'config/params/plant.yaml'),
                                  '-p', 'mode:=realtime', '-p', 'overrides:=[timing.duration=0.3]',
                                  '-p', 'wait_for_subscribers:=[joint_states=1]',
                                  '-r', 'joint_states:=/c/joint_states', '-r', '/clock:=/c/clock'))
    for key in seen:
        assert spin_until(executor, lambda: not procs.alive(key), 30), procs.log(key)
        assert procs.wait(key, 1) == 0, procs.log(key)
    assert spin_until(executor, lambda: all(
        len(seen[k]) >= n for k, n in zip('abc', (11, 11, 4))), 10), \
        {k: len(v) for k, v in seen.items()}
    assert [list(m.name) for m in seen['a']] == [['shoulder']] * 11       # 0.5 s / 0.05 s + final
    assert [messages.stamp_ns(m.header.stamp) for m in seen['a']] \
        == [k * 50_000_000 for k in range(11)]
    assert [list(m.name) for m in seen['b']] == [['elbow']] * 11
    assert [list(m.name) for m in seen['c']] == [['joint1']] * 4          # 0.3 s / 0.1 s + final
    assert 'realtime run: 3 steps of 0.1 s' in procs.log('c')
    for name in ('on_stale', 'stale_timeout'):
        assert f"ignoring parameter '{name}': not a parameter of plant_a" in procs.log('a')


def test_remap_moves_a_topic(ros):
    node, executor, procs = ros
    commands = []
    node.create_subscription(Float64MultiArray, '/elsewhere/commands',
                             lambda m: commands.append(messages.parse_effort(m, 1)), CONTROL_QOS)
    pub = node.create_publisher(JointState, '/elsewhere/joint_states', CONTROL_QOS)
    procs.start('controller', node_command(
        'controller', '-p', f'scenario_file:={SCENARIOS / "paper_manipulator.yaml"}',
        '-r', 'joint_states:=/elsewhere/joint_states',
        '-r', 'effort_controller/commands:=/elsewhere/commands'))
    assert spin_until(executor, lambda: pub.get_subscription_count() == 1
                      and node.count_subscribers('/elsewhere/joint_states') == 1
                      and [i.node_name for i in node.get_subscriptions_info_by_topic(
                          '/elsewhere/joint_states')] == ['controller'], 30), \
        procs.log('controller')  # (the node name arrives after the endpoint, on its own topic)
    assert [i.node_name for i in node.get_subscriptions_info_by_topic('/elsewhere/joint_states')] \
        == ['controller']
    assert node.count_subscribers(wire.JOINT_STATES) == 0
    assert node.count_publishers(wire.COMMANDS) == 0
    assert [i.node_name for i in node.get_publishers_info_by_topic('/elsewhere/commands')] \
        == ['controller']
    assert node.count_publishers('/controller/diagnostics') == 1          # ~/ names stay put
    pub.publish(messages.joint_state(['joint1'], [4.0, 2.0], 0, 0.1))
    assert spin_until(executor, lambda: commands, 10), procs.log('controller')
    assert commands[0][0] == 0


def test_lockstep_plant_waits_for_the_controller_not_just_any_reader(ros):
    """
    Check that the lockstep plant starts once the controller reads joint_states.

    wait_for_peers: an early `ros2 topic echo`-like reader does not start the plant; the run
    starts once the controller reads joint_states, and nothing of step 0 is lost.
    """
    node, executor, procs = ros
    states, commands = [], []
    node.create_subscription(JointState, wire.JOINT_STATES, states.append, CONTROL_QOS)
    node.create_subscription(Float64MultiArray, wire.COMMANDS,
                             lambda m: commands.append(messages.parse_effort(m, 1)[0]),
                             CONTROL_QOS)
    args = ['-p', f'scenario_file:={SCENARIOS / "paper_manipulator.yaml"}',
            '-p', 'overrides:=[timing.duration=0.5]']
    procs.start('plant', node_command('plant', *args))            # default: joint_states=1
    # the plant has matched this test's reader and still waits (it says so after 5 s)
    assert spin_until(executor, lambda: '/joint_states 1/a reader publishing'
                      in procs.log('plant'), 30), procs.log('plant')
    assert states == [] and procs.alive('plant'), procs.log('plant')
    # the controller is started after this test's reader of its commands: it waits for both
    # (the plant's and ours), or it could run all 5 steps before its graph shows our reader
    procs.start('controller', node_command('controller', *args, '-p',
                                           'wait_for_subscribers:=[effort_controller/commands=2]'))
    for name in ('plant', 'controller'):
        assert spin_until(executor, lambda: not procs.alive(name), 30), procs.log(name)
        assert procs.wait(name, 1) == 0, procs.log(name)
    # the nodes may exit before this process has taken every delivered message off its queues
    spin_until(executor, lambda: len(states) >= 6 and len(commands) >= 5, 10.0)
    assert [messages.step_from_stamp(m.header.stamp, 0.1) for m in states] == list(range(6))
    assert commands == list(range(5))


@pytest.mark.parametrize('order', [('recorder', 'plant', 'controller'),
                                   ('controller', 'plant', 'recorder')],
                         ids=['recorder_first', 'recorder_last'])
def test_the_shipped_params_files_started_by_hand_record_every_step(ros, tmp_path, order):
    """
    Check that the shipped params files started by hand record every step.

    README, the node suite: plant, controller and recorder started by hand with
    config/params/*.yaml, in either order. The plant waits for the recorder as well as the
    controller before step 0 (a plant that waited for one reader of joint_states, which the
    recorder alone could be, lost the controller's step 0 or the recorder's first topics), and
    the recorder stops by itself with a complete log.
    """
    _, executor, procs = ros
    out = tmp_path / 'hand.mcap'
    overrides = '-p', 'overrides:=[timing.duration=2.0]'
    extra = {'recorder': ('-p', f'output:={out}')}
    for name in order:
        procs.start(name, node_command(name, '--params-file',
                                       str(REPO / f'config/params/{name}.yaml'),
                                       *overrides, *extra.get(name, ())))
    for name in order:
        assert spin_until(executor, lambda: not procs.alive(name), 60), procs.log(name)
        assert procs.wait(name, 1) == 0, procs.log(name)
    with McapRunReader(out) as reader:
        counts = reader.message_counts()
        record = reader.metadata()['recorder']
    assert record['complete'] == 'true', record
    for topic in (wire.JOINT_STATES, wire.CLOCK):
        assert counts[topic] == 21, counts                       # steps 0..20
    for topic in (wire.COMMANDS, wire.DIAGNOSTICS, wire.REFERENCE):
        assert counts[topic] == 20, counts                       # steps 0..19
    assert counts[wire.WEIGHTS] == 21, counts                    # and the final weights


class _Endpoint:
    def __init__(self, node_name, node_namespace='/'):
        self.node_name, self.node_namespace = node_name, node_namespace


class _Graph:
    """What link_ready asks of its node: the endpoints the graph knows of."""

    def __init__(self, readers, writers, matched):
        self._readers, self._writers, self._matched = readers, writers, matched
        self._links_ok = set()

    def get_subscriptions_info_by_topic(self, topic):
        return self._readers

    def get_publishers_info_by_topic(self, topic):
        return self._writers

    @property
    def publisher(self):
        graph = self

        class _Pub:
            topic_name = '/joint_states'

            def get_subscription_count(self):
                return graph._matched
        return _Pub()


def test_a_reader_whose_node_is_not_known_yet_does_not_close_the_loop():
    """
    Check that a reader whose node is not known yet does not close the loop.

    nodes/common.py, SuiteNode.link_ready: rmw names the node of an endpoint whose node
    information has not arrived _NODE_NAME_UNKNOWN_; an unknown reader (the recorder) and an
    unknown writer of the answer (the controller) must not count as 'the reader that answers'.
    """
    from rl_attack_control.nodes.base import SuiteNode
    from rl_attack_control.nodes.peers import UNKNOWN_NODE_NAME
    unknown = _Endpoint(UNKNOWN_NODE_NAME, '_NODE_NAMESPACE_UNKNOWN_')
    graph = _Graph([unknown], [unknown], 1)
    assert not SuiteNode.link_ready(graph, graph.publisher, wire.COMMANDS)
    graph = _Graph([unknown, _Endpoint('controller')], [_Endpoint('controller')], 2)
    assert SuiteNode.link_ready(graph, graph.publisher, wire.COMMANDS)
    graph = _Graph([_Endpoint('recorder')], [_Endpoint('controller')], 1)
    assert not SuiteNode.link_ready(graph, graph.publisher, wire.COMMANDS)


def test_suite_parameters_lists_every_parameter_a_node_declares():
    """
    Check that SUITE_PARAMETERS is the set of names the nodes declare.

    nodes/parameter_spec.py SUITE_PARAMETERS (what check_unknown_parameters takes for another
    node's parameter rather than a misspelling) is the set of names the nodes declare.
    """
    import re

    from rl_attack_control.nodes.parameters import SUITE_PARAMETERS
    source = '\n'.join(p.read_text() for p in (REPO / 'rl_attack_control' / 'nodes').glob('*.py'))
    declared = set(re.findall(r'self\.declare\(\s*[\'"]([a-z_]+)[\'"]', source))
    assert declared == SUITE_PARAMETERS, (declared ^ SUITE_PARAMETERS)


@pytest.mark.parametrize('param, message', [
    ('finish_timout:=1.0', 'finish_timout: not a parameter of recorder; did you mean '
                           "'finish_timeout'?"),
    # a node name that is none failed with a traceback after truncating the log; a topic name
    # that is none was never recorded, without a word
    ('expect_nodes:=[/plant, /my controller]',
     "expect_nodes: '/my controller' is not a node name"),
    ('topics:=[/joint_states, bad topic]', "topics: 'bad topic' is not a topic name"),
])
def test_a_bad_recorder_parameter_leaves_an_existing_log_alone(tmp_path, param, message):
    """
    Check that a bad recorder parameter leaves an existing log alone.

    A recorder refusing its parameters (exit 2) has not opened its output yet: a typo must
    not truncate the log a previous run wrote there.
    """
    import subprocess
    from suite_helpers import environment
    old = tmp_path / 'old.mcap'
    old.write_bytes(b'a previous run')
    proc = subprocess.run(node_command('recorder', '-p', f'output:={old}', '-p', param),
                          env=environment(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr
    assert old.read_bytes() == b'a previous run'


def test_a_topic_parameter_that_is_no_topic_name_exits_2():
    import subprocess
    from suite_helpers import environment
    proc = subprocess.run(node_command('plant',
                                       '-p', f'scenario_file:={SCENARIOS}/paper_manipulator.yaml',
                                       '-p', 'recorder_progress_topic:=bad topic'),
                          env=environment(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'bad topic' in proc.stderr
