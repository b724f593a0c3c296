"""
`simulate --out` logs (SPEC §3) and `report` (SPEC §4): metrics and figures from the log alone.

The logs are opened with third-party readers (rosbags' AnyReader, mcap's reader with the
mcap_ros2 decoder) and our own; `report` must give back the metrics `simulate` wrote (1e-9),
for `simulate` logs and, when the node suite runs here, for a `run` log too.
"""
import json
import os
import subprocess

import numpy as np
import pytest
from rl_attack_control import __version__
from rl_attack_control.analysis.metrics import metrics_from_mcap
from rl_attack_control.analysis.runlog import load_run
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import McapRunReader, read_messages
from rl_attack_control.io.simulated_run import simulate_to_mcap
from rl_attack_control.protocol import messages
from rl_attack_control.protocol import wire
from rl_attack_control.protocol.qos import CONTROL_QOS
from rl_attack_control.protocol.serialization import canonical_cdr
from rl_attack_control.protocol.serialization import deserialize, serialize
from suite_helpers import cli, environment, run_cli, SCENARIOS
import yaml

JS, ARR, CLK = ('sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray',
                'rosgraph_msgs/msg/Clock')

CASES = {
    'paper_manipulator': ['timing.duration=4'],
    'actuator_dos': ['timing.duration=4', 'attack.0.start=1.0', 'attack.0.stop=3.5'],
    'sensor_replay': ['timing.duration=4', 'attack.0.record_start=0.2', 'attack.0.record_stop=1.0',
                      'attack.0.start=1.0', 'attack.0.stop=3.5'],
}


def expected_topics(attacked):
    topics = {wire.CLOCK: CLK, wire.JOINT_STATES: JS, wire.DIAGNOSTICS: ARR, wire.WEIGHTS: ARR,
              wire.REFERENCE: JS, wire.COMMANDS: ARR}
    if attacked:
        topics.update({wire.TAMPERED_JOINT_STATES: JS, wire.CONTROLLER_COMMANDS: ARR,
                       wire.ADVERSARIAL_INPUT: ARR, wire.INJECTED: ARR})
    return topics


def expected_counts(topics, steps):
    final = {wire.CLOCK, wire.JOINT_STATES, wire.WEIGHTS, wire.TAMPERED_JOINT_STATES}
    return {t: steps + 1 if t in final else steps for t in topics}


def assert_metrics_equal(got, expected, skip=()):
    for key, value in expected.items():
        if key in skip:
            continue
        assert key in got, key
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=0, abs=1e-9), key
        elif isinstance(value, dict):
            assert_metrics_equal(got[key], value, skip)
        elif isinstance(value, list) and any(isinstance(v, str) for v in value):
            assert got[key] == value, key                       # convergence warnings
        elif isinstance(value, list):
            np.testing.assert_allclose(got[key], value, rtol=0, atol=1e-9, err_msg=key)
        else:
            assert got[key] == value, key


@pytest.fixture(scope='module', params=sorted(CASES))
def simulated(request, tmp_path_factory):
    """(name, scenario, MCAP path, metrics JSON written by `simulate --out ... --metrics`)."""
    name = request.param
    tmp = tmp_path_factory.mktemp(name)
    path, metrics_path = tmp / f'{name}.mcap', tmp / 'simulate.json'
    args = ['simulate', SCENARIOS / f'{name}.yaml', '--out', path, '--metrics', metrics_path]
    for override in CASES[name]:
        args += ['--set', override]
    run_cli(*args, cwd=tmp)
    scenario = load_scenario(SCENARIOS / f'{name}.yaml', CASES[name])
    return name, scenario, path, json.loads(metrics_path.read_text())


# ---------------------------------------------------------------------------- the log

def test_rosbags_reads_the_simulated_log(simulated):
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability
    from rosbags.typesys import Stores, get_typestore

    name, scenario, path, metrics = simulated
    steps = metrics['steps']
    assert steps == 40
    topics = expected_topics(bool(scenario['attack']))
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {t: i.msgtype for t, i in reader.topics.items()} == topics
        assert {t: i.msgcount for t, i in reader.topics.items()} == expected_counts(topics, steps)
        for conn in reader.connections:
            assert conn.ext.serialization_format == 'cdr'
            (qos,) = conn.ext.offered_qos_profiles
            assert qos.reliability == QosReliability.RELIABLE
            assert qos.durability == QosDurability.VOLATILE
            assert qos.history == QosHistory.KEEP_LAST and qos.depth == CONTROL_QOS.depth
        seen = {}
        for conn, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            k = len(seen.setdefault(conn.topic, []))
            seen[conn.topic].append(msg)
            assert timestamp == k * 100_000_000, conn.topic          # log time = k T
    for k, msg in enumerate(seen[wire.JOINT_STATES]):
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(k * 100_000_000, 10 ** 9)
        assert list(msg.name) == ['joint1'] and len(msg.position) == len(msg.velocity) == 1
        assert len(msg.effort) == 1                              # held effort, plant m == joints
    assert [m.layout.dim[0].label for m in seen[wire.COMMANDS]] \
        == [f'step:{k}' for k in range(steps)]


def test_mcap_ros2_decoder_and_metadata(simulated):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    name, scenario, path, metrics = simulated
    steps = metrics['steps']
    topics = expected_topics(bool(scenario['attack']))
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} == set(topics.values())
        assert all(s.encoding == 'ros2msg' for s in summary.schemas.values())
        js = next(s for s in summary.schemas.values() if s.name == JS).data.decode()
        assert '=' * 80 + '\nMSG: std_msgs/Header' in js and 'MSG: builtin_interfaces/Time' in js
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert 'reliability: reliable' in channel.metadata['offered_qos_profiles']
        counts = {}
        publish_equals_log = True
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            publish_equals_log &= message.publish_time == message.log_time
            if channel.topic == wire.WEIGHTS:
                assert decoded.data[0] == counts[channel.topic] - 1     # step section
        assert counts == expected_counts(topics, steps) and publish_equals_log
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert set(meta) == {'rl_attack_control', 'scenario', 'run', 'rosbag2'}
    info = meta['rl_attack_control']
    assert info['source'] == 'simulate' and info['version'] == __version__
    assert info['mode'] == 'lockstep' and info['time_source'] == 'sim'
    assert meta['scenario']['name'] == name
    assert load_scenario(yaml.safe_load(meta['scenario']['yaml'])) == scenario
    assert meta['run']['command'] == 'simulate'
    command_line = json.loads(meta['run']['command_line'])
    assert 'simulate' in command_line and str(path) in command_line
    bag = yaml.safe_load(meta['rosbag2']['serialized_metadata'])
    assert bag['message_count'] == sum(counts.values())


def test_log_holds_what_simulate_computed(simulated):
    """
    Check that the log holds what simulate computed, per step.

    Per step: the true state, the reference, the applied and the commanded effort, the
    weights and what the attacker did, exactly as the in-process trace has them.
    """
    name, scenario, path, _ = simulated
    _, trace, comp = simulate(scenario)
    log = load_run(path)
    t = trace.arrays()
    for got, want in ((log.state, t['state']), (log.reference, t['reference']),
                      (log.effort, t['effort']), (log.command, t['command']),
                      (log.diagnostics['u_hat'], t['u_hat']),
                      (log.diagnostics['feedforward'], t['feedforward'])):
        assert np.array_equal(got, want)
    for w in ('critic', 'actor', 'adversary'):
        assert np.array_equal(log.weights[w], t[w])
    assert log.final_state is not None and np.all(np.isfinite(log.final_state))
    if scenario['attack']:
        assert np.array_equal(log.measured, t['measured'])
        assert np.array_equal(log.injected['actuator_out'], t['effort'])
        assert np.array_equal(log.adversarial_input, t['adversarial_input'])
        dropped = log.injected['dropped'][-1]
        assert dropped.tolist() == [float(c.dropped) for c in
                                    (comp.attacks['sensor'], comp.attacks['actuator'],
                                     comp.attacks['beta'])]
        if name == 'actuator_dos':
            assert dropped[1] > 0                                    # the DoS did drop commands
    else:
        assert log.measured is None and log.injected is None


def test_same_scenario_same_bytes(tmp_path):
    """
    Check that the same scenario gives the same log bytes.

    CDR padding is zeroed (rclpy's serializer leaves it uninitialised), so a simulated log is
    reproducible byte for byte.
    """
    scenario = load_scenario(SCENARIOS / 'actuator_dos.yaml', CASES['actuator_dos'])
    a, b = tmp_path / 'a' / 'run.mcap', tmp_path / 'b' / 'run.mcap'     # the name is in the file
    simulate_to_mcap(scenario, a, command_line=['x'])
    simulate_to_mcap(scenario, b, command_line=['x'])
    assert a.read_bytes() == b.read_bytes()


def test_canonical_cdr_zeroes_padding_and_keeps_values():
    msg = messages.joint_state(['joint1', 'joint2'], np.array([1.5, -2.0, 0.25, 3.0]), 7, 0.1,
                               effort=[0.5, -0.5])
    raw = canonical_cdr(msg)
    assert deserialize(raw, JS) == msg and canonical_cdr(msg) == raw
    assert len(raw) % 4 == 0
    # header (4), stamp (8), frame_id: length 1 + NUL, then 3 padding bytes before name's length
    assert raw[16:17] == b'\x00' and raw[17:20] == bytes(3)
    arr = messages.diagnostics(type('Step', (), {
        'step': 3, 'residual': 0.5, 'u_hat': [1.0], 'v_hat': [2.0], 'feedforward': [3.0],
        'probing': [0.0], 'error': [0.1], 'state_error': [0.1, 0.2], 'effort': [4.0],
        'guard_events': 0, 'saturated': False})())
    assert deserialize(canonical_cdr(arr), ARR) == arr
    assert deserialize(serialize(arr), ARR) == deserialize(canonical_cdr(arr), ARR)


# ---------------------------------------------------------------------------- report

def test_report_metrics_equal_simulate(simulated, tmp_path):
    name, scenario, path, metrics = simulated
    assert metrics_from_mcap(path) == metrics                       # bit for bit, in practice
    out = tmp_path / 'report.json'
    run_cli('report', path, '--metrics', out)
    got = json.loads(out.read_text())
    assert_metrics_equal(got, metrics)
    assert set(got) == set(metrics)                                 # no timing/recorder: simulate
    printed = json.loads(run_cli('report', path).stdout)            # without --metrics: stdout
    assert_metrics_equal(printed, metrics)


@pytest.mark.parametrize('simulated', ['actuator_dos'], indirect=True)   # one attacked scenario
def test_report_plots(simulated, tmp_path):
    name, scenario, path, metrics = simulated
    plots = tmp_path / 'plots'
    run_cli('report', path, '--plots', plots, '--metrics', tmp_path / 'm.json')
    pngs = ['states.png', 'errors.png', 'actor_weights.png', 'adversary_weights.png',
            'critic_weights.png', 'control.png', 'attack.png', 'residual.png']
    index = (plots / 'index.html').read_text()
    for png in pngs:
        data = (plots / png).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, png
        assert f'src="{png}"' in index, png
    assert name in index and 'dos on the actuator link' in index


def test_report_of_a_doctored_log(tmp_path):
    """
    Check the report of a doctored log.

    A non-finite applied effort makes `finite` false (the step is kept); a truncated log gives
    the metrics of the steps it holds, marked incomplete.
    """
    from rl_attack_control.io.mcap.reader import read_metadata, read_raw
    from rl_attack_control.io.mcap.writer import McapRunWriter

    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=2'])
    source = tmp_path / 'source.mcap'
    simulate_to_mcap(scenario, source)
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}

    def copy(path, keep):
        with McapRunWriter(path, metadata=meta) as w:
            for rec in read_raw(source):
                data = keep(rec)
                if data is not None:
                    w.add_topic(rec.topic, rec.type_name)
                    w.write(rec.topic, data, rec.log_time_ns)

    def nan_command(rec):
        if rec.topic == wire.COMMANDS and rec.log_time_ns == 500_000_000:
            msg = deserialize(rec.data, ARR)
            msg.data = [float('nan')]
            return serialize(msg)
        return rec.data

    copy(tmp_path / 'nan.mcap', nan_command)
    got = metrics_from_mcap(tmp_path / 'nan.mcap')
    assert got['steps'] == 20 and got['finite'] is False and 'incomplete' not in got

    copy(tmp_path / 'cut.mcap', lambda rec: rec.data if rec.log_time_ns < 1_200_000_000 else None)
    got = metrics_from_mcap(tmp_path / 'cut.mcap')
    assert got['steps'] == 12 and got['incomplete'] == {'steps_logged': 12, 'steps_expected': 20}
    assert got['finite'] is True


def test_report_errors_are_clean(tmp_path):
    bad = tmp_path / 'not.mcap'
    bad.write_bytes(b'nope')
    proc = subprocess.run(cli() + ['report', str(bad)], env=environment(), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    proc = subprocess.run(cli() + ['report', str(tmp_path / 'missing.mcap')], env=environment(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'missing.mcap' in proc.stderr


# ---------------------------------------------------------------------------- a `run` log

def test_report_on_a_run_log_equals_its_metrics(tmp_path):
    """
    Check that the report on a run log equals its metrics.

    `rl-attack-control run` writes simulate's metrics (computed in this test by `simulate`,
    not from the run's log), and `report` of its MCAP gives them again, with the run's timing
    and recorder blocks (the wall-clock duration is not in the log).
    """
    overrides = CASES['actuator_dos']
    out, metrics_path = tmp_path / 'run.mcap', tmp_path / 'run.json'
    args = ['run', SCENARIOS / 'actuator_dos.yaml', '--out', out, '--metrics', metrics_path,
            '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '90']
    for override in overrides:
        args += ['--set', override]
    run_cli(*args, cwd=tmp_path, timeout=120)
    ran = json.loads(metrics_path.read_text())
    expected, _, _ = simulate(load_scenario(SCENARIOS / 'actuator_dos.yaml', overrides))
    assert_metrics_equal(ran, expected)
    reported_path = tmp_path / 'report.json'
    run_cli('report', out, '--metrics', reported_path, cwd=tmp_path)
    reported = json.loads(reported_path.read_text())
    assert_metrics_equal(reported, expected)
    assert_metrics_equal(reported, ran, skip=('wall_seconds',))
    assert 'wall_seconds' in ran['timing'] and 'wall_seconds' not in reported['timing']
    # the recorder's own count of what it wrote is what the file holds
    with McapRunReader(out) as reader:
        in_file = sum(reader.message_counts().values())
        assert reader.metadata()['run']['command'] == 'run'
    assert ran['recorder'] == {'complete': True, 'received': in_file, 'lost': {},
                               'control_links_complete': True}
    assert ran['timing']['steps_per_second'] > 0


# ----------------------------------------------------------------------- hostile or broken logs

def report(capsys, *args):
    """``rl-attack-control report ARGS`` in this process -> (exit code, stdout, stderr)."""
    from rl_attack_control.cli import main as cli_module
    capsys.readouterr()
    rc = cli_module.main(['report', *(str(a) for a in args)])
    out, err = capsys.readouterr()
    return rc, out, err


FACTORY_CALLS = []


def counting_plant(**kwargs):
    """Return a Python plant factory recording that it ran (what a log must not make report do)."""
    from rl_attack_control.examples.vamvoudakis_lewis import make
    FACTORY_CALLS.append(kwargs)
    return make()


def python_plant_log(tmp_path):
    scenario = load_scenario(SCENARIOS / 'vl2010_nonlinear.yaml', ['timing.duration=0.3'])
    scenario['plant']['factory'] = f'{__name__}:counting_plant'
    scenario = load_scenario(scenario)
    path = tmp_path / 'python_plant.mcap'
    written = simulate_to_mcap(scenario, path)
    return scenario, path, written


def test_report_does_not_run_code_a_log_names(tmp_path, capsys):
    """D3: a log is data; its scenario's Python factories are refused unless --trust-log."""
    scenario, path, written = python_plant_log(tmp_path)
    FACTORY_CALLS.clear()
    rc, out, err = report(capsys, path)
    assert rc == 2 and 'plant.factory' in err and '--trust-log' in err, err
    assert FACTORY_CALLS == []
    with pytest.raises(ValueError, match='plant.factory'):
        metrics_from_mcap(path)
    assert FACTORY_CALLS == []
    # the reference's and the basis' factories are code too, wherever they are
    from rl_attack_control.analysis.runlog import python_parts
    raw = {'plant': {'type': 'linear'}, 'reference': {'type': 'python', 'factory': 'os:getcwd'},
           'controller': {'basis': {'type': 'python', 'factory': 'os:getcwd'}}}
    assert python_parts(raw) == ['reference.factory', 'controller.basis.factory']

    rc, out, err = report(capsys, path, '--trust-log', '--metrics', tmp_path / 'm.json')
    assert rc == 0 and FACTORY_CALLS, err
    assert json.loads((tmp_path / 'm.json').read_text()) == json.loads(json.dumps(written))
    # run computes its metrics with the scenario it ran: its own factories, trusted
    assert metrics_from_mcap(path, scenario) == written


def test_report_on_corrupted_logs_never_tracebacks(tmp_path, capsys):
    """
    Check that the report on corrupted logs never tracebacks.

    D5: a log with altered bytes (anywhere: records, chunks, summary) gives metrics (of what
    can still be read, the broken chunk skipped) or exit 2 naming the file, never a traceback.
    """
    scenario = load_scenario(SCENARIOS / 'sensor_replay.yaml', CASES['sensor_replay'])
    source = tmp_path / 'source.mcap'
    simulate_to_mcap(scenario, source)
    good = source.read_bytes()
    outcomes = {}
    for offset in range(8, len(good) - 8, len(good) // 40):
        data = bytearray(good)
        data[offset:offset + 8] = bytes(b ^ 0x5A for b in data[offset:offset + 8])
        path = tmp_path / 'flip.mcap'
        path.write_bytes(bytes(data))
        rc, out, err = report(capsys, path)
        assert rc in (0, 2), (offset, rc, err)
        assert rc == 0 or err.startswith(f'rl-attack-control: error: {path}:'), (offset, err)
        outcomes[rc] = outcomes.get(rc, 0) + 1
        if rc == 0 and 'corrupted_log' in json.loads(out):
            assert 'corrupted record(s)' in err, err           # said, not only counted
    assert outcomes.get(0, 0) > 0


def test_report_says_what_a_corrupted_chunk_took(tmp_path, capsys):
    """
    Check that the report says what a corrupted chunk took.

    A chunk that fails its CRC is skipped; the steps after it were read without a word but
    "holds N of the M steps", as if the recorder had stopped there.
    """
    from mcap.reader import make_reader
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=60'])
    source, path = tmp_path / 'source.mcap', tmp_path / 'corrupted.mcap'
    simulate_to_mcap(scenario, source)
    with open(source, 'rb') as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    bad = chunks[len(chunks) // 2]
    data = bytearray(source.read_bytes())
    middle = bad.chunk_start_offset + bad.chunk_length // 2
    data[middle:middle + 8] = bytes(b ^ 0x5A for b in data[middle:middle + 8])
    path.write_bytes(bytes(data))
    rc, out, err = report(capsys, path)
    assert rc == 0, err
    got = json.loads(out)['corrupted_log']
    lost = summary.statistics.message_count - got['messages_read']
    assert got == {'records': 1, 'bytes': bad.chunk_length,
                   'messages_read': got['messages_read'],
                   'messages_in_summary': summary.statistics.message_count} and lost > 0
    assert (f'{path}: 1 corrupted record(s) ({bad.chunk_length} bytes) skipped: {lost} of the '
            f'{summary.statistics.message_count} messages its summary counts are lost') in err


GUARDED = ['controller.max_weight_norm=0.001', 'timing.duration=3']   # the guard acts at the end


def test_weight_guard_events_count_the_last_update(tmp_path):
    """
    Check that weight guard events count the last update.

    D8: the final weights message's guard_events section (after the last update) is what
    `simulate` counts; the diagnostics of the last step count only the updates before it.
    """
    from rl_attack_control.io.mcap.reader import read_metadata, read_raw
    from rl_attack_control.io.mcap.writer import McapRunWriter

    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', GUARDED)
    source = tmp_path / 'source.mcap'
    written = simulate_to_mcap(scenario, source)
    N, events = written['steps'], written['weight_guard_events']
    log = load_run(source)
    assert log.diagnostics['guard_events'][-1, 0] < events          # the guard acts at N - 1
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}
    end = wire.stamp_of(N, scenario['timing']['period'])

    def copy(path, guard_events, diagnostics=True):
        """Return the log whose final weights message carries ``guard_events`` (None: without)."""
        with McapRunWriter(path, metadata=meta) as w:
            for rec in read_raw(source, log_time_order=False):
                if rec.topic == wire.DIAGNOSTICS and not diagnostics:
                    continue
                data = rec.data
                if rec.topic == wire.WEIGHTS and rec.log_time_ns == end:
                    data = messages.sectioned_cdr(messages.weights_sections(
                        N, *(log.weights[w][-1] for w in ('critic', 'actor', 'adversary')),
                        guard_events=guard_events))
                w.add_topic(rec.topic, rec.type_name)
                w.write(rec.topic, data, rec.log_time_ns, rec.publish_time_ns)
        return metrics_from_mcap(path)

    assert copy(tmp_path / 'final.mcap', events) == written
    # a log written before the section existed: the last step's diagnostics, as before
    assert copy(tmp_path / 'old.mcap', None)['weight_guard_events'] == \
        log.diagnostics['guard_events'][-1, 0]
    # without diagnostics the key is still there, null: the log cannot tell
    got = copy(tmp_path / 'bare.mcap', None, diagnostics=False)
    assert 'weight_guard_events' in got and got['weight_guard_events'] is None


def test_report_weight_guard_events_equal_simulate(tmp_path):
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', GUARDED)
    written = simulate_to_mcap(scenario, tmp_path / 'guard.mcap')
    assert metrics_from_mcap(tmp_path / 'guard.mcap')['weight_guard_events'] == \
        written['weight_guard_events']


# an actuator bias the controller cannot cancel inside the torque limit: the plant clips
CLIPPED = ['controller.effort_limit=12', 'attack.0.amplitude=30', 'timing.duration=3.0',
           'attack.0.start=1.0', 'attack.0.stop=2.5']


def test_a_clipped_effort_is_logged_and_costed_as_the_plant_applied_it(tmp_path):
    """
    Check that a clipped effort is logged and costed as the plant applied it.

    The cost is of the effort the plant applied (clipped to effort_limit), from the log as in
    simulate; the plant's JointState effort field reports the clipped value, as the node does.
    """
    scenario = load_scenario(SCENARIOS / 'actuator_bias.yaml', CLIPPED)
    path = tmp_path / 'clipped.mcap'
    written = simulate_to_mcap(scenario, path)
    _, trace, _ = simulate(scenario)
    applied = np.array(trace.effort)
    tampered = {}
    for rec in read_messages(path, [wire.COMMANDS]):
        tampered[rec.msg.layout.dim[0].label] = np.array(rec.msg.data)
    assert max(abs(v[0]) for v in tampered.values()) > 12          # the case clips
    assert np.all(np.abs(applied) <= 12)
    assert metrics_from_mcap(path) == written
    log = load_run(path)
    np.testing.assert_array_equal(log.effort, applied)
    reported = {}
    for rec in read_messages(path, [wire.JOINT_STATES]):
        step, _, effort = messages.parse_joint_state(rec.msg, scenario['plant']['joints'], 2,
                                                     scenario['timing']['period'])
        reported[step] = effort
    np.testing.assert_array_equal(np.array([reported[k + 1] for k in range(len(applied))]),
                                  applied)


def test_a_simulated_log_of_a_realtime_scenario_reports_as_simulate_did(tmp_path):
    """
    Check that a simulated log of a realtime scenario reports as simulate did.

    simulate steps in lockstep whatever timing.mode says, and says so; report of its log
    added a `realtime` block simulate's metrics did not have (SPEC §4: the same keys).
    """
    log, metrics = tmp_path / 'rt.mcap', tmp_path / 'sim.json'
    proc = run_cli('simulate', SCENARIOS / 'actuator_bias.yaml', '--set', 'timing.mode=realtime',
                   '--set', 'timing.duration=2', '--out', log, '--metrics', metrics)
    assert "warning: timing.mode: 'realtime' is for run; simulate steps in lockstep" in proc.stderr
    assert metrics_from_mcap(log) == json.loads(metrics.read_text())


def test_report_refuses_to_write_its_metrics_over_the_log(tmp_path, capsys):
    """D9: `report X.mcap --metrics X.mcap` (any spelling of the same file) exits 2, log intact."""
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=0.5'])
    path = tmp_path / 'run.mcap'
    simulate_to_mcap(scenario, path)
    before = path.read_bytes()
    (tmp_path / 'link.mcap').symlink_to(path)
    for target in (path, tmp_path / '.' / 'run.mcap', tmp_path / 'link.mcap'):
        rc, out, err = report(capsys, path, '--metrics', target)
        assert rc == 2 and '--metrics' in err, err
        assert path.read_bytes() == before


def test_report_warns_about_an_incomplete_log(tmp_path, capsys):
    """
    Check that the report warns about an incomplete log.

    D10: a log cut short gives the metrics of its steps (exit 0, `incomplete`) and one
    warning line on stderr naming the steps logged and expected.
    """
    from rl_attack_control.io.mcap.reader import read_metadata, read_raw
    from rl_attack_control.io.mcap.writer import McapRunWriter

    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=2'])
    source, cut = tmp_path / 'source.mcap', tmp_path / 'cut.mcap'
    simulate_to_mcap(scenario, source)
    rc, out, err = report(capsys, source)
    # the learner's convergence warnings (2 s of the paper scenario has some) and nothing else
    learner = {f'rl-attack-control: warning: {w}'
               for w in json.loads(out)['convergence']['warnings']}
    assert rc == 0 and set(err.splitlines()) == learner
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}
    with McapRunWriter(cut, metadata=meta) as w:          # what a run stopped at 1.2 s leaves
        for rec in read_raw(source):
            if rec.log_time_ns < 1_200_000_000:
                w.add_topic(rec.topic, rec.type_name)
                w.write(rec.topic, rec.data, rec.log_time_ns)
    rc, out, err = report(capsys, cut, '--metrics', tmp_path / 'm.json')
    assert rc == 0, err
    assert json.loads((tmp_path / 'm.json').read_text())['incomplete'] == \
        {'steps_logged': 12, 'steps_expected': 20}
    learner = {f'rl-attack-control: warning: {w}'
               for w in json.loads((tmp_path / 'm.json').read_text())['convergence']['warnings']}
    lines = [line for line in err.strip().splitlines() if line not in learner]
    assert len(lines) == 1 and 'warning' in lines[0] and '12 of the 20 steps' in lines[0], err


def test_errors_of_a_logs_scenario_and_of_missing_steps_say_where(tmp_path, capsys):
    """
    Check that errors of a log's scenario and of missing steps say where.

    D12/D13: a broken embedded scenario is named as the log's 'scenario' metadata record (a
    list or a number included: no traceback); a log without step 0 names the input lacking it
    and what was refused.
    """
    from rl_attack_control.io.mcap.reader import read_metadata, read_raw
    from rl_attack_control.io.mcap.writer import McapRunWriter

    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=0.5'])
    source = tmp_path / 'source.mcap'
    simulate_to_mcap(scenario, source)
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}

    def copy(name, scenario_yaml=None, drop=()):
        path = tmp_path / name
        record = dict(meta, scenario={**meta['scenario'], 'yaml': scenario_yaml}) \
            if scenario_yaml is not None else meta
        with McapRunWriter(path, metadata=record) as w:
            for rec in read_raw(source):
                if rec.topic not in drop:
                    w.add_topic(rec.topic, rec.type_name)
                    w.write(rec.topic, rec.data, rec.log_time_ns)
        return report(capsys, path)

    for text in ('- a\n', '3\n', 'some/scenario.yaml\n'):
        rc, out, err = copy('list.mcap', text)
        assert rc == 2 and "'scenario' metadata record is not a mapping" in err, err
    rc, out, err = copy('newer.mcap', yaml.safe_dump({**scenario, 'newer_key': 1}))
    assert rc == 2 and "'scenario' metadata record: newer_key" in err, err

    rc, out, err = copy('noref.mcap', drop=(wire.REFERENCE,))
    assert rc == 2 and f'step 0 on {wire.REFERENCE}' in err, err
    renamed = {**scenario, 'plant': {**scenario['plant'], 'joints': ['elbow']}}
    rc, out, err = copy('joints.mcap', yaml.safe_dump(renamed))
    assert rc == 2 and f'step 0 on {wire.JOINT_STATES}' in err \
        and f'{wire.JOINT_STATES} 6' in err, err


def test_a_log_scenario_made_of_aliases_is_refused_at_once():
    """
    Check that a log scenario made of aliases is refused at once.

    YAML aliases: nine levels of ten aliases each (10**9 paths through a 500-byte record) and
    a list that contains itself. The walk that looks for Python factories visits each container
    once, so both are refused (the factory found, or the unknown key) instead of hanging or
    overflowing the stack.
    """
    from rl_attack_control.analysis.runlog import scenario_from_metadata
    levels = ['a0: &a0 [x, x, x, x, x, x, x, x, x, x]']
    for i in range(1, 9):
        levels.append(f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 10) + ']')
    bomb = ('\n'.join(levels)
            + "\nplant: {type: python, factory: 'os:system', args: {command: x}}\n")
    with pytest.raises(ValueError,
                       match=r'names Python code to import and call \(plant.factory\)'):
        scenario_from_metadata({'scenario': {'yaml': bomb}}, 'x.mcap')
    with pytest.raises(ValueError, match='a: unknown key'):
        scenario_from_metadata({'scenario': {'yaml': 'a: &r [*r]\nplant: {type: manipulator}\n'}},
                               'x.mcap', trust=True)


def test_report_warns_when_the_recorder_lost_messages(tmp_path, capsys):
    """
    Check that the report warns when the recorder lost messages.

    A log whose steps are all there but whose recorder says it did not get everything the
    nodes sent (a realtime run loses the first states when the recorder matched late) gives
    one warning line naming what was lost; the metrics say so in `recorder`.
    """
    from suite_helpers import copy_log

    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml', ['timing.duration=2'])
    source, lossy = tmp_path / 'source.mcap', tmp_path / 'lossy.mcap'
    simulate_to_mcap(scenario, source)
    copy_log(source, lossy, metadata={'recorder': {
        'complete': 'false', 'sent:/controller:/controller/diagnostics': '25',
        'accepted:/controller/diagnostics': '20'}})
    rc, out, err = report(capsys, lossy, '--metrics', tmp_path / 'm.json')
    assert rc == 0, err
    assert json.loads((tmp_path / 'm.json').read_text())['recorder']['lost'] == \
        {'/controller/diagnostics': 5}
    learner = {f'rl-attack-control: warning: {w}'
               for w in json.loads((tmp_path / 'm.json').read_text())['convergence']['warnings']}
    lines = [line for line in err.strip().splitlines() if line not in learner]
    assert len(lines) == 1 and 'warning: the recorder did not get everything' in lines[0] \
        and '/controller/diagnostics 5' in lines[0], err
