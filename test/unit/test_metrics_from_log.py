"""
`report`'s (and so `run`'s) metrics from a log that holds more than the suite sent.

A `run` log is the wire: the recorder writes every message published on the run's topics, so
besides the suite's own it may hold foreign, duplicate, non-finite, malformed and out-of-range
ones. For each topic and step the metrics must use the earliest published message the suite's
parsers accept, whatever else the log holds and in whatever order: so the metrics of a doctored
copy of a clean log equal the clean log's, and simulate's. Plain pytest, no ROS graph.
"""
import math

import numpy as np
import pytest
from rl_attack_control.analysis.metrics import metrics_from_mcap, recorder_block
from rl_attack_control.analysis.runlog import load_run
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import read_metadata, read_raw
from rl_attack_control.io.mcap.writer import McapRunWriter
from rl_attack_control.io.simulated_run import simulate_to_mcap
from rl_attack_control.protocol import messages
from rl_attack_control.protocol import wire
from rl_attack_control.protocol.serialization import serialize
from sensor_msgs.msg import JointState
from suite_helpers import assert_metrics_equal, copy_log, SCENARIOS

JS, ARR = 'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray'
NAN = float('nan')

CASES = {
    'paper_manipulator': ['timing.duration=2'],
    'actuator_dos': ['timing.duration=2', 'attack.0.start=0.5', 'attack.0.stop=1.5'],
}


def foreign_messages(scenario, attacked):
    """
    Return the foreign messages to add to a clean log.

    (topic, type, message, log/publish time, placement, unreadable) of what to add to a clean
    log: placement 'before' writes it just before the real message of the same topic and log
    time, 'after' just after it, 'end' at the end of the file; ``unreadable``: refused by the
    parsers for more than non-finite values (counted in ``unreadable_messages``).
    """
    T = float(scenario['timing']['period'])
    N = int(round(scenario['timing']['duration'] / T))
    joints = list(scenario['plant']['joints'])
    n = 2 * len(joints)

    def ns(k):
        return wire.stamp_of(k, T)

    def weights(step, fill):
        return lambda log: messages.weights(step, *(np.full(log.weights[w].shape[1], fill)
                                                    for w in ('critic', 'actor', 'adversary')))

    def diagnostics(step, guard_events):
        def make(log):
            d = {lab: log.diagnostics[lab][0].copy() for lab in wire.DIAGNOSTICS_SECTIONS}
            d['step'], d['guard_events'] = np.array([step]), np.array([guard_events])
            return messages.sectioned_array(list(d.items()))
        return make

    def state(k, value, names=joints):
        return lambda log: messages.joint_state(names, np.full(n, value), k, T)

    def effort(k, values):
        return lambda log: messages.effort_array(values, step=k)

    def adversarial(k, value):
        return lambda log: messages.effort_array(
            np.full(log.adversarial_input.shape[1], value), step=k)

    out = [
        # a duplicate of a step with other values, published after the real one (same log time)
        (wire.COMMANDS, ARR, effort(5, [7.0]), ns(5), 'after', False),
        (wire.JOINT_STATES, JS, state(3, 0.25), ns(3), 'after', False),
        (wire.REFERENCE, JS, state(4, -0.5), ns(4), 'after', False),
        (wire.WEIGHTS, ARR, weights(N, 3.0), ns(N), 'after', False),        # fake final weights
        (wire.DIAGNOSTICS, ARR, diagnostics(N - 1, 99.0), ns(N - 1), 'after', False),
        # a copy written at the end of the file, published after the real one
        (wire.COMMANDS, ARR, effort(6, [-4.0]), ns(6) + 1, 'end', False),
        # non-finite copies before the real message: refused, even though earlier
        (wire.COMMANDS, ARR, effort(7, [NAN]), ns(7), 'before', False),
        (wire.COMMANDS, ARR, effort(8, [math.inf]), ns(8) - 1, 'end', False),
        (wire.WEIGHTS, ARR, weights(2, NAN), ns(2), 'before', False),
        (wire.JOINT_STATES, JS, state(9, NAN), ns(9), 'before', True),
        # steps beyond N
        (wire.DIAGNOSTICS, ARR, diagnostics(N + 3, 7.0), ns(N), 'end', False),
        (wire.WEIGHTS, ARR, weights(N + 1, 5.0), ns(N), 'end', False),
        (wire.JOINT_STATES, JS, state(N + 2, 1.0), ns(N), 'end', False),
        (wire.COMMANDS, ARR, effort(N + 4, [2.0]), ns(N), 'end', False),
        # malformed ones: wrong size, wrong joint names, empty
        (wire.COMMANDS, ARR, effort(1, [1.0, 2.0]), ns(1), 'before', True),
        (wire.JOINT_STATES, JS, state(1, 0.0, names=['elbow']), ns(1), 'before', True),
        (wire.REFERENCE, JS, lambda log: JointState(), ns(2), 'before', True),
    ]
    if attacked:
        out += [
            (wire.CONTROLLER_COMMANDS, ARR, effort(5, [9.0]), ns(5), 'after', False),
            (wire.TAMPERED_JOINT_STATES, JS, state(5, 0.75), ns(5), 'after', False),
            (wire.ADVERSARIAL_INPUT, ARR, adversarial(5, NAN), ns(5), 'before', False),
            (wire.ADVERSARIAL_INPUT, ARR, adversarial(6, 0.5), ns(6), 'after', False),
        ]
    return out


def doctor(source, path, extra):
    """
    Copy the log ``source`` to ``path`` with the ``extra`` messages added.

    Copy the log ``source`` to ``path`` with the ``extra`` messages of
    :func:`foreign_messages` placed around the real ones.
    """
    clean = load_run(source)
    placed = {}
    for topic, type_name, make, time_ns, where, _ in extra:
        placed.setdefault((where, topic, time_ns), []).append((type_name, serialize(make(clean))))
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}
    with McapRunWriter(path, metadata=meta) as w:
        def write(where, topic, time_ns):
            for type_name, data in placed.pop((where, topic, time_ns), []):
                w.add_topic(topic, type_name)
                w.write(topic, data, time_ns)
        for rec in read_raw(source, log_time_order=False):
            w.add_topic(rec.topic, rec.type_name)
            write('before', rec.topic, rec.log_time_ns)
            w.write(rec.topic, rec.data, rec.log_time_ns, rec.publish_time_ns)
            write('after', rec.topic, rec.log_time_ns)
        assert all(where == 'end' for where, _, _ in placed), placed    # all others placed
        for where, topic, time_ns in list(placed):
            write(where, topic, time_ns)


@pytest.mark.parametrize('name', sorted(CASES))
def test_foreign_messages_do_not_change_the_metrics(name, tmp_path):
    scenario = load_scenario(SCENARIOS / f'{name}.yaml', CASES[name])
    attacked = bool(scenario['attack'])
    clean, doctored = tmp_path / 'clean.mcap', tmp_path / 'doctored.mcap'
    written = simulate_to_mcap(scenario, clean)
    extra = foreign_messages(scenario, attacked)
    doctor(clean, doctored, extra)

    expected, _, _ = simulate(scenario)
    clean_metrics = metrics_from_mcap(clean)
    got = metrics_from_mcap(doctored)
    unreadable = {}
    for topic, *_, bad in extra:
        if bad:
            unreadable[topic] = unreadable.get(topic, 0) + 1
    assert got.pop('unreadable_messages') == unreadable
    assert got == clean_metrics                               # bit for bit
    assert_metrics_equal(got, written)
    assert_metrics_equal(got, expected)
    assert got['finite'] is True and 'incomplete' not in got

    # every per-step array is the clean log's, not just the metrics
    a, b = load_run(clean), load_run(doctored)
    for field in ('state', 'reference', 'effort', 'command', 'measured', 'adversarial_input',
                  'final_state'):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None) == (y is None) and (x is None or np.array_equal(x, y)), field
    for group in ('weights', 'diagnostics', 'injected'):
        x, y = getattr(a, group), getattr(b, group)
        assert (x is None) == (y is None), group
        for key in (x or {}):
            assert np.array_equal(x[key], y[key]), (group, key)


def test_a_step_known_only_by_a_non_finite_effort_keeps_it(tmp_path):
    """
    Check that a step known only by a non-finite effort keeps it.

    With no accepted message for a step, a non-finite one is used (finite: false), as for a
    diverged simulate log; an accepted one for the same step published later still wins.
    """
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', CASES['paper_manipulator'])
    T = scenario['timing']['period']
    clean, nan, both = tmp_path / 'clean.mcap', tmp_path / 'nan.mcap', tmp_path / 'both.mcap'
    simulate_to_mcap(scenario, clean)
    meta = {k: v for k, v in read_metadata(clean).items() if k != 'rosbag2'}
    nan_msg = serialize(messages.effort_array([NAN], step=5))
    for path, keep_real in ((nan, False), (both, True)):
        with McapRunWriter(path, metadata=meta) as w:
            for rec in read_raw(clean, log_time_order=False):
                w.add_topic(rec.topic, rec.type_name)
                is_step_5 = rec.topic == wire.COMMANDS and rec.log_time_ns == wire.stamp_of(5, T)
                if is_step_5:
                    w.write(rec.topic, nan_msg, rec.log_time_ns)
                if keep_real or not is_step_5:
                    w.write(rec.topic, rec.data, rec.log_time_ns, rec.publish_time_ns)
    got = metrics_from_mcap(nan)
    assert got['steps'] == 20 and got['finite'] is False and 'unreadable_messages' not in got
    assert metrics_from_mcap(both) == metrics_from_mcap(clean)


def test_recorder_block_counts_what_the_recorder_accepted():
    """
    Check that the recorder block counts what the recorder accepted.

    ``lost`` compares the nodes' sent counts with what the recorder counted as theirs
    (``accepted:``), not with everything it wrote (``received:``, foreign messages included).
    """
    record = {'complete': 'true',
              'sent:/plant:/joint_states': '21', 'received:/joint_states': '30',
              'accepted:/joint_states': '20',
              'sent:/controller:/controller/weights': '21', 'received:/controller/weights': '21',
              'accepted:/controller/weights': '21'}
    assert recorder_block(record) == {'complete': True, 'received': 51,
                                      'lost': {'/joint_states': 1},
                                      'control_links_complete': False}
    older = {k: v for k, v in record.items() if not k.startswith('accepted:')}   # older recorder
    assert recorder_block(older) == {'complete': True, 'received': 51, 'lost': {},
                                     'control_links_complete': True}
    assert recorder_block({**record, 'complete': 'false'})['complete'] is False
    # a loss of the observer topics only: the states and commands are whole
    observers = {**record, 'accepted:/joint_states': '21', 'accepted:/controller/weights': '3'}
    assert recorder_block(observers)['lost'] == {'/controller/weights': 18}
    assert recorder_block(observers)['control_links_complete'] is True


GARBAGE = b'\x00\x01\x00\x00\xff\xff\xff\x7f'     # a CDR header, then a sequence length of 2**31


def test_undecodable_messages_are_skipped_and_counted(tmp_path):
    """
    Check that undecodable messages are skipped and counted.

    D4: bytes that are not CDR of the topic's type (anyone may publish them during `run`,
    the recorder writes them) are counted in `unreadable_messages`, nothing else changes.
    """
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', CASES['paper_manipulator'])
    clean, bad = tmp_path / 'clean.mcap', tmp_path / 'bad.mcap'
    simulate_to_mcap(scenario, clean)
    hit = {wire.JOINT_STATES: 3, wire.WEIGHTS: 1, wire.DIAGNOSTICS: 2, wire.COMMANDS: 5}

    def data(rec):
        if rec.topic in hit and rec.log_time_ns == 0:
            return [GARBAGE] * hit[rec.topic] + [rec.data] + [b'']
        return [rec.data]
    copy_log(clean, bad, data)
    got = metrics_from_mcap(bad)
    assert got.pop('unreadable_messages') == {t: c + 1 for t, c in hit.items()}
    assert got == metrics_from_mcap(clean)


@pytest.mark.parametrize('topic, wrong', [(wire.JOINT_STATES, 'rosgraph_msgs/msg/Clock'),
                                          (wire.REFERENCE, ARR), (wire.WEIGHTS, JS),
                                          (wire.COMMANDS, JS)])
def test_a_required_topic_of_the_wrong_type_is_named(tmp_path, capsys, topic, wrong):
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=0.5'])
    clean, bad = tmp_path / 'clean.mcap', tmp_path / 'bad.mcap'
    simulate_to_mcap(scenario, clean)
    copy_log(clean, bad, type_of=lambda t, type_name: wrong if t == topic else type_name)
    with pytest.raises(ValueError) as error:
        metrics_from_mcap(bad)
    text = str(error.value)
    expected = JS if topic in (wire.JOINT_STATES, wire.REFERENCE) else ARR
    assert topic in text and expected in text and wrong in text, text
    from rl_attack_control.cli import main as cli
    assert cli.main(['report', str(bad)]) == 2
    assert topic in capsys.readouterr().err


def test_an_optional_topic_of_the_wrong_type_is_skipped(tmp_path):
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=0.5'])
    clean, bad = tmp_path / 'clean.mcap', tmp_path / 'bad.mcap'
    simulate_to_mcap(scenario, clean)
    copy_log(clean, bad, type_of=lambda t, type_name: JS if t == wire.DIAGNOSTICS else type_name)
    got = metrics_from_mcap(bad)
    assert got.pop('unreadable_messages') == {wire.DIAGNOSTICS: 5}
    # weight_guard_events included: the final weights message carries it, diagnostics or not
    expected = metrics_from_mcap(clean)
    # the convergence keys computed from the diagnostics are null without them, the rest kept
    diagnosed = ('excitation_min', 'hji_residual_late', 'outside_basis_domain_s')
    assert all(got['convergence'].pop(key) is None for key in diagnosed)
    assert all(expected['convergence'].pop(key) is not None for key in diagnosed)
    assert set(got['convergence'].pop('warnings')) <= set(expected['convergence'].pop('warnings'))
    assert got == expected
