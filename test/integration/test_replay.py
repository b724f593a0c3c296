"""
`rl-attack-control replay`: republish a simulated log with its recorded timing (SPEC §4).

The replay runs in a subprocess (the test session's ROS_DOMAIN_ID, localhost discovery); a
listener node in this process, on an rclpy context of its own, checks it receives every message
of two topics, in order, with the recorded types and contents, spaced by about the recorded
spacing divided by --rate. Wall-clock bounds are deliberately loose: the machine is shared.
"""
import signal
import subprocess

import pytest
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.reader import read_messages
from rl_attack_control.io.simulated_run import simulate_to_mcap
from rl_attack_control.nodes.player import load_recording, Player, qos_from_offered
from rl_attack_control.protocol import wire
from suite_helpers import cli, environment, rclpy_test_node, SCENARIOS, spin_until

PERIOD = 0.1
STEPS = 20


@pytest.fixture(scope='module')
def short_log(tmp_path_factory):
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml',
                             [f'timing.duration={STEPS * PERIOD}'])
    path = tmp_path_factory.mktemp('replay') / 'short.mcap'
    simulate_to_mcap(scenario, path)
    return path


# ---------------------------------------------------------------------------- schedule, no ROS

def test_player_schedule_rate_and_loop():
    records = [(k * 100_000_000, '/a' if k % 2 else '/b', bytes([k])) for k in range(5)]
    sent = []
    player = Player(records, lambda topic, data: sent.append((topic, data)), rate=2.0)
    player.start(10.0)
    assert player.next_due() == 10.0
    assert player.publish_due(10.0) and sent == [('/b', b'\x00')]
    assert player.publish_due(10.12) and len(sent) == 3          # due at 10.05 and 10.10
    assert player.next_due() == pytest.approx(10.15)
    assert not player.publish_due(11.0) and len(sent) == 5
    assert player.next_due() is None and player.sent == 5

    sent.clear()
    looping = Player(records, lambda topic, data: sent.append(data), rate=1.0, loop=True)
    looping.start(0.0)
    assert looping.publish_due(0.45) and len(sent) == 5          # first pass: 0 .. 0.4 s
    # the second pass starts one typical spacing (0.1 s) after the last message
    assert looping.next_due() == pytest.approx(0.5)
    assert looping.publish_due(0.61) and sent[5:] == [b'\x00', b'\x01']
    with pytest.raises(ValueError, match='rate'):
        Player(records, print, rate=0.0)


def test_load_recording_and_qos(short_log):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    rec = load_recording(short_log, [wire.JOINT_STATES, wire.WEIGHTS])
    assert rec.topics == sorted([wire.JOINT_STATES, wire.WEIGHTS])
    assert rec.types == {wire.JOINT_STATES: 'sensor_msgs/msg/JointState',
                         wire.WEIGHTS: 'std_msgs/msg/Float64MultiArray'}
    assert len(rec.records) == 2 * (STEPS + 1)
    stamps = [r[0] for r in rec.records]
    assert stamps == sorted(stamps)
    qos = rec.qos(wire.JOINT_STATES)
    assert qos.reliability == ReliabilityPolicy.RELIABLE \
        and qos.durability == DurabilityPolicy.VOLATILE
    latched = qos_from_offered('- reliability: best_effort\n  durability: transient_local\n')
    assert latched.reliability == ReliabilityPolicy.BEST_EFFORT
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL and latched.depth == 1
    with pytest.raises(ValueError, match='/nope'):
        load_recording(short_log, ['/nope'])


def test_a_player_that_cannot_keep_up_still_lets_go_and_an_infinite_rate_is_refused():
    """
    Check that a slow player still lets go and an infinite rate is refused.

    At a rate beyond what the publisher keeps up with, a looping replay stayed inside
    publish_due for ever (SIGTERM went unseen); at rate inf every message was due at once.
    """
    records = [(k * 1_000_000, '/a', b'') for k in range(10)]
    sent = []
    player = Player(records, lambda topic, data: sent.append(data), rate=1e6, loop=True)
    player.start(0.0)
    assert player.publish_due(1e9) and len(sent) == Player.BURST      # returns, more is due
    assert player.next_due() < 1e9
    for rate in (float('inf'), float('nan'), -1.0):
        with pytest.raises(ValueError, match='--rate must be a finite number > 0'):
            Player(records, print, rate=rate)


def _foreign_log(path, with_ok=True):
    """
    Write a log of three topics only one of which replays.

    A log of three topics only one of which replays: JSON on /json, a type no package here
    has on /foo, CDR JointState on /ok (one message each; ``with_ok`` False: without /ok).
    """
    from mcap.writer import Writer
    from rl_attack_control.protocol.serialization import serialize
    from sensor_msgs.msg import JointState

    with open(path, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2')
        json_schema = w.register_schema('std_msgs/msg/Float64', 'jsonschema', b'{}')
        foo = w.register_schema('my_pkg/msg/Foo', 'ros2msg', b'float64 x')
        state = w.register_schema('sensor_msgs/msg/JointState', 'ros2msg', b'')
        topics = [('/json', json_schema, 'json', b'{"data": 1.0}'),
                  ('/foo', foo, 'cdr', b'\x00\x01\x00\x00' + bytes(8))]
        if with_ok:
            topics.append(('/ok', state, 'cdr', serialize(JointState(name=['j'], position=[1.0]))))
        for topic, schema, encoding, data in topics:
            channel = w.register_channel(topic, encoding, schema)
            w.add_message(channel, log_time=1, publish_time=1, data=data)
        w.finish()


def test_topics_that_cannot_be_replayed_as_they_are_are_skipped_and_named(tmp_path):
    """
    Check that topics that cannot be replayed as they are are skipped and named.

    replay published any channel's bytes on a publisher of its topic's last type: JSON as
    CDR, and a type not installed here ended it with a traceback.
    """
    path = tmp_path / 'foreign.mcap'
    _foreign_log(path)
    rec = load_recording(path)
    assert rec.topics == ['/ok'] and len(rec.records) == 1
    assert rec.skipped == {'/foo': 'type my_pkg/msg/Foo is not installed here',
                           '/json': 'message encoding json, not cdr'}
    with pytest.raises(ValueError, match=r'cannot replay /json: message encoding json, not cdr'):
        load_recording(path, ['/json', '/ok'])
    _foreign_log(tmp_path / 'only_foreign.mcap', with_ok=False)
    with pytest.raises(ValueError, match=r'no messages to replay; not replayable: /foo: type'):
        load_recording(tmp_path / 'only_foreign.mcap')


def test_an_offer_of_system_default_reliability_is_replayed_reliable():
    from rclpy.qos import ReliabilityPolicy
    for text in ('- reliability: system_default\n', '- reliability: 0\n', '- {}\n', 'x: ['):
        assert qos_from_offered(text).reliability == ReliabilityPolicy.RELIABLE, text
    assert qos_from_offered('- reliability: 2\n').reliability == ReliabilityPolicy.BEST_EFFORT


# ---------------------------------------------------------------------------- over DDS

@pytest.fixture
def listener():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    with rclpy_test_node('replay_listener') as (node, executor, _):
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        got = {wire.JOINT_STATES: [], wire.WEIGHTS: []}
        for topic, cls in ((wire.JOINT_STATES, JointState), (wire.WEIGHTS, Float64MultiArray)):
            node.create_subscription(
                cls, topic, lambda msg, t=topic: got[t].append((None, msg)), qos)
        yield executor, got


def _start_replay(path, *extra):
    cmd = cli() + ['replay', str(path), '--topics', wire.JOINT_STATES, wire.WEIGHTS,
                   '--wait-for-subscribers', '1', *extra]
    return subprocess.Popen(cmd, env=environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_replay_republishes_every_message_in_order_at_rate(short_log, listener):
    executor, got = listener
    expected = {wire.JOINT_STATES: [], wire.WEIGHTS: []}
    for rec in read_messages(short_log, list(expected)):
        expected[rec.topic].append(rec.msg)
    assert all(len(v) == STEPS + 1 for v in expected.values())

    proc = _start_replay(short_log, '--rate', '2')
    try:
        done = spin_until(executor, lambda: all(len(got[t]) >= len(expected[t]) for t in got),
                          60.0)
        out, err = proc.communicate(timeout=30)
    finally:
        _stop(proc)
    assert done, (f'received {({t: len(v) for t, v in got.items()})}; '
                  f'replay stderr:\n{err if not done else ""}')
    assert proc.returncode == 0, err
    assert f'replayed {2 * (STEPS + 1)} messages' in err

    for topic in got:
        msgs = [m for _, m in got[topic]]
        assert len(msgs) == len(expected[topic]), topic          # nothing lost, nothing doubled
        assert [type(m) for m in msgs] == [type(m) for m in expected[topic]]
        assert msgs == expected[topic], topic                    # same contents, same order
    steps = [int(m.data[0]) for _, m in got[wire.WEIGHTS]]
    assert steps == list(range(STEPS + 1))
    stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
              for _, m in got[wire.JOINT_STATES]]
    assert stamps == [k * 100_000_000 for k in range(STEPS + 1)]

    # the pace: the schedule at 2x is test_player_schedule_rate_and_loop's (a
    # clock of the test's own); here, that the verb plays at the rate it was given
    assert ' at 2x' in err, err


def test_replay_loop_stops_cleanly_on_sigint(short_log, listener):
    executor, got = listener
    proc = _start_replay(short_log, '--rate', '4', '--loop')
    try:
        # more than one pass: the loop starts again after the last message
        looped = spin_until(executor, lambda: len(got[wire.JOINT_STATES]) > STEPS + 5, 60.0)
        assert looped, {t: len(v) for t, v in got.items()}
        assert proc.poll() is None                                # still looping
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        _stop(proc)
    assert proc.returncode == 0, err
    assert 'stopped by SIGINT' in err and 'Traceback' not in err
    steps = [int(m.data[0]) for _, m in got[wire.WEIGHTS]]
    assert steps[:STEPS + 2] == list(range(STEPS + 1)) + [0]


def test_a_looping_replay_faster_than_it_can_publish_stops_on_sigterm(short_log, listener):
    executor, got = listener
    proc = _start_replay(short_log, '--rate', '100000', '--loop')
    try:
        assert spin_until(executor, lambda: len(got[wire.JOINT_STATES]) > 5 * STEPS, 60.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=15)
    finally:
        _stop(proc)
    assert proc.returncode == 0 and 'stopped by SIGTERM' in err, err


def test_the_replay_node_republishes_the_log(short_log, listener):
    """The node (ros2 run rl_attack_control replay) plays what the verb plays."""
    import sys
    executor, got = listener
    wait = f'["{wire.JOINT_STATES}=1", "{wire.WEIGHTS}=1"]'
    cmd = [sys.executable, '-m', 'rl_attack_control.nodes.replay', '--ros-args',
           '-p', f'input:={short_log}', '-p', 'rate:=4.0',
           '-p', f'topics:=["{wire.JOINT_STATES}", "{wire.WEIGHTS}"]',
           '-p', f'wait_for_subscribers:={wait}']
    proc = subprocess.Popen(cmd, env=environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        done = spin_until(executor, lambda: all(len(v) >= STEPS + 1 for v in got.values()), 60.0)
        out, err = proc.communicate(timeout=30)
    finally:
        _stop(proc)
    assert done and proc.returncode == 0, err
    assert [int(m.data[0]) for _, m in got[wire.WEIGHTS]] == list(range(STEPS + 1))
    assert f'done: {2 * (STEPS + 1)} messages' in err
