"""
`report`'s (and so `run`'s) reading of a realtime log, where the controller skips steps.

In realtime the nodes take only the newest message of a control link (keep_last 1, as
ros2_control's realtime buffer does), so after a scheduling hiccup the controller skips stale
states: some steps have no /controller/reference, /controller/weights, /controller/diagnostics
and command, while the plant still publishes /joint_states for every step, its effort field
carrying what it really applied over the period that ended there. `load_run` then uses every
step with a true state, holds the controller's latest earlier values over the steps it skipped
(the first one before its first message), takes the applied effort u[k] from the effort field of
/joint_states k + 1 (else the held command) and reports a `realtime` block. A lockstep log
with the same gaps still stops at the first one.

The realtime logs are made synthetically (a `simulate --out` log of a realtime scenario, its
metadata made the recorder's, copied without the controller's messages of some steps), plus one
real `run` in realtime mode.
Plain pytest, no rclpy.init.
"""
import json
import os

import numpy as np
import pytest
from rl_attack_control.analysis.metrics import metrics_from_mcap
from rl_attack_control.analysis.runlog import load_run
from rl_attack_control.core.metrics import compute_metrics, state_weight
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.reader import McapRunReader, read_metadata, read_raw
from rl_attack_control.io.mcap.writer import McapRunWriter
from rl_attack_control.io.simulated_run import simulate_to_mcap
from rl_attack_control.protocol import messages
from rl_attack_control.protocol import wire
from rl_attack_control.protocol.serialization import deserialize, serialize
from rl_attack_control.report.figures import write_plots
from suite_helpers import run_cli, SCENARIOS

N = 20                                           # T = 0.1 s, 2 s
SHORT = ['timing.duration=2']
CASES = {'paper_manipulator': [], 'actuator_bias': []}
SKIPPED = (0, 5, 6, 7, 13)                       # steps the controller did not answer
CLIPPED = 10                                     # a step whose applied effort is not the command
CONTROLLER_TOPICS = (wire.REFERENCE, wire.WEIGHTS, wire.DIAGNOSTICS, wire.COMMANDS,
                     wire.CONTROLLER_COMMANDS)   # with an attacker in between, it forwards nothing


def realtime_scenario(name, mode='realtime'):
    return load_scenario(SCENARIOS / f'{name}.yaml', SHORT + CASES[name] + [f'timing.mode={mode}'])


def step_of(rec, period):
    return int(round(rec.log_time_ns * 1e-9 / period))       # simulate: log time = k T


def copy_log(source, path, period, *, skip=(), topics=CONTROLLER_TOPICS, effort=None,
             metadata=None, extra=()):
    """
    Copy the log ``source`` to ``path`` with the changes the arguments name.

    Copy the log ``source`` to ``path`` without the messages of ``topics`` of the steps
    ``skip`` (the final weights, step N, are kept); ``effort``: None keeps the /joint_states
    effort field, a dict {step: values} replaces it at those steps, 'strip' empties it;
    ``metadata``: {record: {key: value}} merged into the copied records (a value None removes
    the key); ``extra``: (topic, type, CDR bytes, publish time) written after the message of
    the same log time.
    """
    meta = {k: dict(v) for k, v in read_metadata(source).items() if k != 'rosbag2'}
    for record, values in (metadata or {}).items():
        for key, value in values.items():
            if value is None:
                meta.setdefault(record, {}).pop(key, None)
            else:
                meta.setdefault(record, {})[key] = value
    with McapRunWriter(path, metadata=meta) as w:
        for rec in read_raw(source, log_time_order=False):
            k = step_of(rec, period)
            w.add_topic(rec.topic, rec.type_name)
            if rec.topic in topics and k in skip and k < N:
                continue
            data = rec.data
            if rec.topic == wire.JOINT_STATES and effort is not None:
                msg = deserialize(rec.data, rec.type_name)
                if effort == 'strip':
                    msg.effort = []
                elif k in effort:
                    msg.effort = [float(v) for v in effort[k]]
                data = serialize(msg)
            w.write(rec.topic, data, rec.log_time_ns, rec.publish_time_ns)
            for topic, type_name, extra_data, publish_ns in extra:
                if rec.topic == wire.JOINT_STATES and publish_ns - rec.publish_time_ns == 1:
                    w.add_topic(topic, type_name)
                    w.write(topic, extra_data, publish_ns, publish_ns)


def realtime_stand_in(scenario, path):
    """
    Return the log a realtime run of ``scenario`` would write on time.

    The log a realtime run of ``scenario`` would write had every step come in its period:
    ``simulate``'s, its metadata made the recorder's (report reads a log of ``simulate`` as
    lockstep whatever the scenario's mode).
    """
    simulated = path.with_name(path.stem + '.simulated.mcap')
    simulate_to_mcap(scenario, simulated)
    copy_log(simulated, path, scenario['timing']['period'],
             metadata={'rl_attack_control': {'source': None, 'mode': 'realtime'}})


def held_index(k, skip=SKIPPED):
    """
    Return the step whose value a zero-order hold gives step k.

    The step whose value a zero-order hold gives step k: the latest earlier answered step,
    the first answered one before any.
    """
    answered = [j for j in range(N) if j not in skip]
    earlier = [j for j in answered if j <= k]
    return earlier[-1] if earlier else answered[0]


def reported_efforts(path, scenario):
    """{step: effort field} of the /joint_states of a log, read independently of `report`."""
    joints, T = scenario['plant']['joints'], scenario['timing']['period']
    out = {}
    with McapRunReader(path) as reader:
        for rec in reader.iter_messages([wire.JOINT_STATES]):
            step, _, effort = messages.parse_joint_state(rec.msg, joints, 2 * len(joints), T)
            out[step] = effort
    return out


@pytest.fixture(scope='module', params=sorted(CASES))
def realtime_log(request, tmp_path_factory):
    """
    Provide a complete realtime log and the variants derived from it.

    (scenario, complete realtime log, its load_run, log with SKIPPED dropped, the effort
    field written into it) — the plant applied the held command over a skipped period, and
    clipped the command of step CLIPPED to half of it.
    """
    name = request.param
    tmp = tmp_path_factory.mktemp(name)
    scenario = realtime_scenario(name)
    assert scenario['timing']['mode'] == 'realtime'
    full, gaps = tmp / 'full.mcap', tmp / 'gaps.mcap'
    realtime_stand_in(scenario, full)
    clean = load_run(full)
    assert clean.steps == N
    u = clean.effort
    applied = {k + 1: (u[held_index(k - 1)] if k > 0 else np.zeros(1)) for k in SKIPPED}
    applied[CLIPPED + 1] = 0.5 * u[CLIPPED]
    copy_log(full, gaps, scenario['timing']['period'], skip=SKIPPED, effort=applied)
    return scenario, full, clean, gaps, applied


def test_a_complete_realtime_log_gives_the_lockstep_metrics(realtime_log, tmp_path):
    """Nothing skipped: the same metrics as the same run read as lockstep, plus the block."""
    scenario, full, _, _, _ = realtime_log
    lockstep = tmp_path / 'lockstep.mcap'
    written = simulate_to_mcap(realtime_scenario(scenario['name'], 'lockstep'), lockstep)
    got = metrics_from_mcap(full)
    assert got.pop('realtime') == {'controller_steps': N, 'held_steps': 0, 'observer_steps': N,
                                   'applied_effort_from': 'joint_states'}
    assert got == metrics_from_mcap(lockstep) == written
    assert 'realtime' not in written


def test_skipped_steps_are_held(realtime_log):
    scenario, _, clean, gaps, applied = realtime_log
    log = load_run(gaps)
    assert log.steps == N and log.final_state is not None
    assert np.array_equal(log.state, clean.state)                 # every true state is used
    hold = [held_index(k) for k in range(N)]
    assert hold[0] == 1 and hold[5:8] == [4, 4, 4] and hold[13] == 12
    # the reference is not held: x_d(kT) of the scenario, what the controller computes
    assert np.array_equal(log.reference, clean.reference)
    for name in ('critic', 'actor', 'adversary'):
        assert np.array_equal(log.weights[name][:N], clean.weights[name][hold])
        assert np.array_equal(log.weights[name][N], clean.weights[name][N])   # final ones kept
    for label in clean.diagnostics:
        assert np.array_equal(log.diagnostics[label], clean.diagnostics[label][hold]), label
    assert np.array_equal(log.command, clean.command[hold])
    assert log.guard_events == clean.guard_events
    if scenario['attack']:
        assert np.array_equal(log.measured, clean.measured)        # the attacker forwarded all
        assert np.array_equal(log.adversarial_input, clean.adversarial_input)


def test_applied_effort_is_what_the_plant_reported(realtime_log):
    """U[k] is the effort field of /joint_states k + 1, not the command of step k."""
    scenario, _, clean, gaps, applied = realtime_log
    log = load_run(gaps)
    field = reported_efforts(gaps, scenario)
    assert np.array_equal(log.effort, np.array([field[k + 1] for k in range(N)]))
    assert log.effort[CLIPPED] == pytest.approx(0.5 * clean.effort[CLIPPED])
    assert log.effort[0] == 0.0 and clean.effort[0] != 0.0      # nothing applied before the first
    assert np.array_equal(log.effort[5:8], clean.effort[[4, 4, 4]])
    unchanged = [k for k in range(N) if k + 1 not in applied]
    assert np.array_equal(log.effort[unchanged], clean.effort[unchanged])


def test_realtime_metrics_use_the_held_values(realtime_log):
    scenario, _, clean, gaps, applied = realtime_log
    got = metrics_from_mcap(gaps)
    assert got['realtime'] == {'controller_steps': N - len(SKIPPED), 'held_steps': len(SKIPPED),
                               'observer_steps': N - len(SKIPPED),
                               'applied_effort_from': 'joint_states'}
    assert got['steps'] == N and 'incomplete' not in got and got['finite'] is True
    # the metrics of the held arrays, built here from the complete log
    hold = [held_index(k) for k in range(N)]
    u = clean.effort.copy()
    for k1, values in applied.items():
        u[k1 - 1] = values
    W = {w: np.vstack([clean.weights[w][hold], clean.weights[w][N:]])
         for w in ('critic', 'actor', 'adversary')}
    Q = scenario['controller']['Q']
    expected = compute_metrics(
        scenario_name=scenario['name'], period=clean.period,
        state_error=clean.state - clean.reference, effort=u,
        weight_times=clean.weight_time,
        weights=np.hstack([W['critic'], W['actor'], W['adversary']]),
        cost_weights=np.array([state_weight(Q, clean.plant, x) for x in clean.state]),
        critic=W['critic'][-1], actor=W['actor'][-1], adversary=W['adversary'][-1])
    for key, value in expected.items():
        assert got[key] == value, key
    assert got['cost'] != metrics_from_mcap(realtime_log[1])['cost']


OBSERVER_TOPICS = (wire.REFERENCE, wire.WEIGHTS, wire.DIAGNOSTICS)


def test_observer_topics_go_out_at_the_state_publish_rate_or_above():
    """
    Check the stride of the observer topics against state_publish_rate.

    The controller's stride between two publications of its observer topics: the whole
    number of periods that keeps them at or above state_publish_rate; every step in lockstep
    (a lockstep log equals simulate's), at rate 0, or when the period is longer than 1 / rate.
    """
    from rl_attack_control.nodes.controller import observer_stride
    assert observer_stride(50.0, 0.001, False) == 20
    assert observer_stride(50.0, 0.002, False) == 10
    assert observer_stride(30.0, 0.001, False) == 33            # 30.3 Hz, not 29.4
    assert observer_stride(50.0, 0.01, False) == 2
    assert observer_stride(50.0, 0.1, False) == 1
    assert observer_stride(0.0, 0.001, False) == 1
    assert observer_stride(50.0, 0.001, True) == 1


def test_decimated_observer_topics_keep_error_and_cost_exact(realtime_log, tmp_path):
    """
    Check that decimated observer topics keep the error and cost exact.

    The controller's state_publish_rate: reference, weights and diagnostics only every 4th
    step, every command. The error and cost metrics are those of the complete log, bit for
    bit (x_d(kT) comes from the scenario's reference); the weights are held in between, the
    final ones kept.
    """
    scenario, full, clean, _, _ = realtime_log
    decimated = tmp_path / 'decimated.mcap'
    published = [k for k in range(N) if k % 4 == 0]
    copy_log(full, decimated, scenario['timing']['period'],
             skip=[k for k in range(N) if k not in published], topics=OBSERVER_TOPICS)
    log = load_run(decimated)
    assert np.array_equal(log.reference, clean.reference)
    assert np.array_equal(log.command, clean.command) and np.array_equal(log.effort, clean.effort)
    hold = [max(j for j in published if j <= k) for k in range(N)]
    for name in ('critic', 'actor', 'adversary'):
        assert np.array_equal(log.weights[name][:N], clean.weights[name][hold])
        assert np.array_equal(log.weights[name][N], clean.weights[name][N])
    got, complete = metrics_from_mcap(decimated), metrics_from_mcap(full)
    assert got.pop('realtime') == {'controller_steps': N, 'held_steps': 0,
                                   'observer_steps': len(published),
                                   'applied_effort_from': 'joint_states'}
    complete.pop('realtime')
    for key in ('rms_error', 'rms_error_late', 'max_abs_error_late', 'cost', 'weights_final',
                'steps', 'finite', 'weight_guard_events'):
        assert got[key] == complete[key], key


def test_a_realtime_log_without_any_reference_message_still_has_exact_errors(realtime_log,
                                                                             tmp_path):
    """Every /controller/reference lost (an observer topic): x_d(kT) is the scenario's."""
    scenario, full, clean, _, _ = realtime_log
    unreferenced = tmp_path / 'unreferenced.mcap'
    copy_log(full, unreferenced, scenario['timing']['period'], skip=range(N),
             topics=(wire.REFERENCE,))
    assert np.array_equal(load_run(unreferenced).reference, clean.reference)
    got, complete = metrics_from_mcap(unreferenced), metrics_from_mcap(full)
    assert got['realtime']['observer_steps'] == 0
    for key in ('rms_error', 'rms_error_late', 'max_abs_error_late', 'cost'):
        assert got[key] == complete[key], key


def test_the_same_gaps_in_a_lockstep_log_still_end_it(tmp_path):
    """Lockstep: every link carries one message a step, a gap is a loss: the steps end there."""
    scenario = realtime_scenario('paper_manipulator', 'lockstep')
    full, gaps = tmp_path / 'full.mcap', tmp_path / 'gaps.mcap'
    simulate_to_mcap(scenario, full)
    copy_log(full, gaps, scenario['timing']['period'], skip=(5, 6),
             metadata={'rl_attack_control': {'source': None}})       # as the recorder writes it
    got = metrics_from_mcap(gaps)
    assert got['steps'] == 5 and got['incomplete'] == {'steps_logged': 5, 'steps_expected': N}
    assert 'realtime' not in got
    assert load_run(gaps).realtime is None


def test_the_recorders_mode_makes_a_log_realtime(tmp_path):
    """The recorder writes ``mode`` in the ``rl_attack_control`` metadata record: enough."""
    scenario = realtime_scenario('paper_manipulator', 'lockstep')
    full, gaps = tmp_path / 'full.mcap', tmp_path / 'gaps.mcap'
    simulate_to_mcap(scenario, full)
    copy_log(full, gaps, scenario['timing']['period'], skip=(5, 6),
             metadata={'rl_attack_control': {'source': None, 'mode': 'realtime'}})
    got = metrics_from_mcap(gaps)
    assert got['steps'] == N and got['realtime']['held_steps'] == 2


def test_without_the_effort_field_the_held_command_is_applied(tmp_path):
    """
    Check that without the effort field the held command is applied.

    A plant that does not report its effort: u[k] is the held command; an untagged command
    (the controller's zero effort on a stale state) is the plant's input from when it was sent.
    """
    scenario = realtime_scenario('paper_manipulator')
    T = scenario['timing']['period']
    full, gaps = tmp_path / 'full.mcap', tmp_path / 'gaps.mcap'
    realtime_stand_in(scenario, full)
    clean = load_run(full)
    untagged = serialize(messages.effort_array([3.0]))
    copy_log(full, gaps, T, skip=SKIPPED, effort='strip',
             extra=[(wire.COMMANDS, 'std_msgs/msg/Float64MultiArray', untagged,
                     wire.stamp_of(13, T) + 1)])
    log = load_run(gaps)
    expected = clean.effort[[held_index(k) for k in range(N)]]
    expected[13] = 3.0                      # sent after the state of step 13, none tagged 13
    assert np.array_equal(log.effort, expected)
    got = metrics_from_mcap(gaps)
    # step 13 has a command (the untagged one), none of its observer topics
    assert got['realtime'] == {'controller_steps': N - len(SKIPPED) + 1,
                               'held_steps': len(SKIPPED) - 1,
                               'observer_steps': N - len(SKIPPED),
                               'applied_effort_from': 'commands'}


def test_plots_of_a_realtime_log(realtime_log, tmp_path):
    _, _, _, gaps, _ = realtime_log
    log = load_run(gaps)
    metrics = metrics_from_mcap(gaps)
    files = write_plots(log, metrics, tmp_path / 'plots')
    names = {f.name for f in files}
    assert {'states.png', 'errors.png', 'control.png', 'critic_weights.png', 'actor_weights.png',
            'adversary_weights.png', 'residual.png', 'index.html'} <= names
    assert all(f.stat().st_size > 0 for f in files)
    assert 'held_steps' in (tmp_path / 'plots' / 'index.html').read_text()


# ---------------------------------------------------------------------------- a real run

def test_realtime_run_computes_its_metrics(tmp_path):
    """
    Check that a realtime run computes its metrics.

    `run` in realtime at 500 Hz: exit 0, every step has its true state, the steps the
    controller answered are those the log holds its command for, and its observer topics are
    decimated to its state_publish_rate (50 Hz: every 10th step at the most), each the same
    steps, with the final weights (step N); no /clock (wall time).
    """
    path = SCENARIOS / 'paper_manipulator.yaml'
    overrides = ['timing.mode=realtime', 'timing.period=0.002', 'timing.duration=2']
    out, metrics_path = tmp_path / 'run.mcap', tmp_path / 'metrics.json'
    run_cli('run', path, *[a for o in overrides for a in ('--set', o)], '--out', out,
            '--metrics', metrics_path, '--domain-id', os.environ['ROS_DOMAIN_ID'],
            '--timeout', 50, cwd=tmp_path, timeout=60)          # asserts exit 0
    got = json.loads(metrics_path.read_text())
    steps = 1000
    assert got['steps'] == steps and 'incomplete' not in got and got['finite'] is True
    block = got['realtime']
    assert block['controller_steps'] + block['held_steps'] == steps
    assert block['applied_effort_from'] == 'joint_states'

    answered = {}                               # topic -> the steps it has a message for
    untagged = 0                                # the controller's zero efforts on a stale state
    with McapRunReader(out) as reader:
        for rec in reader.iter_messages([wire.REFERENCE, wire.WEIGHTS, wire.DIAGNOSTICS,
                                         wire.COMMANDS]):
            if rec.topic == wire.REFERENCE:
                step = messages.parse_joint_state(rec.msg, ['joint1'], 2, 0.002)[0]
            elif rec.topic == wire.COMMANDS:
                step = messages.parse_effort(rec.msg, 1)[0]    # None: an untagged zero effort
                untagged += step is None
            else:
                step = messages.section_step(messages.parse_sectioned(rec.msg, finite=False))
            answered.setdefault(rec.topic, set()).add(step)
    assert len(answered) == 4
    # an untagged effort counts for the step the plant was at when it was sent
    tagged = len(answered[wire.COMMANDS] & set(range(steps)))
    assert tagged <= block['controller_steps'] <= tagged + untagged
    assert steps in answered[wire.WEIGHTS]                  # the final weights
    answered[wire.WEIGHTS].discard(steps)
    observed = answered[wire.REFERENCE]
    assert observed == answered[wire.WEIGHTS] == answered[wire.DIAGNOSTICS]
    assert block['observer_steps'] == len(observed)
    assert min(observed) <= 10 and np.diff(sorted(observed)).min() >= 10, sorted(observed)
    # at 50 Hz a gap longer than 0.1 s would be a skipped publication, not a stall
    assert len(observed) >= 0.5 * 2 * 50, sorted(observed)
    with McapRunReader(out) as reader:
        assert reader.message_counts().get(wire.CLOCK, 0) == 0
