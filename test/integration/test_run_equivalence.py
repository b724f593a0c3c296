"""
SPEC §2 lockstep: `run` reproduces `simulate` exactly, for every packaged scenario.

SPEC §2 lockstep: `rl-attack-control run` (separate processes, real DDS) reproduces
`rl-attack-control simulate` (one process) exactly, for every packaged scenario.

Every scenario with an attack runs at its full length (20 s at T = 0.1 s: each attack type
acts through its whole window); the scenarios without one at T = 0.1 s run in full too, those at
T = 0.01 s (60 s, clean) for their first 200 steps. Per-step true states and weights from the
run's MCAP and the metrics JSON must be bit for bit simulate's (`==` on float64), and the MCAP
the bytes `simulate --out` writes on every data topic.
"""
import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import McapRunReader, read_messages, read_raw
from rl_attack_control.io.simulated_run import simulate_to_mcap
from rl_attack_control.protocol import messages, wire
from std_msgs.msg import Float64MultiArray
from suite_helpers import (assert_metrics_equal, assert_metrics_identical, child_pid, cli,
                           environment, rclpy_test_node, SCENARIOS, spin_until)


def short_overrides(path):
    """Nothing for an attack scenario or one at T >= 0.05 s (full length); 200 steps else."""
    raw = load_scenario(path)
    period = raw['timing']['period']
    if raw['attack'] or period >= 0.05:
        return []
    return [f'timing.duration={200 * period:.10g}']


def assert_identical(got, expected, what):
    """``got == expected`` element by element, both float64 (no tolerance)."""
    got, expected = np.asarray(got), np.asarray(expected)
    assert got.dtype == expected.dtype == np.float64, (what, got.dtype, expected.dtype)
    assert got.shape == expected.shape, (what, got.shape, expected.shape)
    differ = np.argwhere(got != expected)
    assert differ.size == 0, (f'{what}: {len(differ)} values differ, first at step '
                              f'{differ[0][0]}: {got[tuple(differ[0])]!r} != '
                              f'{expected[tuple(differ[0])]!r}')


CASES = [(p, []) for p in sorted(SCENARIOS.glob('*.yaml'))] + [
    # an actuator attack past the torque limit: the plant clips what it receives
    (SCENARIOS / 'actuator_bias.yaml',
     ['controller.effort_limit=12.0', 'attack.0.amplitude=30.0']),
]


@pytest.mark.parametrize('path, extra', CASES,
                         ids=[p.stem + ('+' + ','.join(e) if e else '') for p, e in CASES])
def test_run_equals_simulate(path, extra, tmp_path):
    overrides = short_overrides(path) + extra
    scenario = load_scenario(path, overrides)
    out, metrics_path = tmp_path / 'run.mcap', tmp_path / 'metrics.json'
    cmd = cli() + ['run', str(path), '--out', str(out), '--metrics', str(metrics_path),
                   '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '90']
    for o in overrides:
        cmd += ['--set', o]
    proc = subprocess.run(cmd, cwd=tmp_path, env=environment(), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, f'{proc.stdout}\n{proc.stderr}'

    expected, trace, comp = simulate(scenario)
    got = json.loads(metrics_path.read_text())
    # metrics: every key simulate writes, the same values bit for bit
    assert_metrics_identical(got, expected)
    timing = got['timing']
    assert timing['steps_per_second'] > 0 and timing['deadline_misses'] >= 0
    assert (0 < timing['latency_ms']['p50'] <= timing['latency_ms']['p99']
            <= timing['latency_ms']['max'])

    # per step: the true state the plant published, the weights the controller used
    joints = scenario['plant']['joints']
    states, weights = {}, {}
    for rec in read_messages(out, [wire.JOINT_STATES, wire.WEIGHTS]):
        if rec.topic == wire.JOINT_STATES:
            step, x, _ = messages.parse_joint_state(rec.msg, joints, comp.plant.n, comp.period)
            states[step] = x
        else:
            s = messages.parse_weights(rec.msg)
            weights[messages.section_step(s)] = np.concatenate(
                [s['critic'], s['actor'], s['adversary']])
    steps = comp.steps
    assert sorted(states) == list(range(steps + 1))       # 0..N-1 and the final state N
    assert sorted(weights) == list(range(steps + 1))      # used at 0..N-1, and the final ones
    assert_identical([states[k] for k in range(steps)], trace.state, 'true state')
    W = np.hstack([np.array(trace.critic), np.array(trace.actor), np.array(trace.adversary)])
    assert_identical([weights[k] for k in range(steps + 1)], W, 'weights')

    # exactly one message per link per step, and the recorder got everything that was sent
    with McapRunReader(out) as reader:
        counts = reader.message_counts()
        record = reader.metadata()['recorder']
    assert record['complete'] == 'true'
    assert counts[wire.COMMANDS] == steps and counts[wire.DIAGNOSTICS] == steps
    assert counts[wire.CLOCK] == steps + 1
    if scenario['attack']:
        for topic in (wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT, wire.INJECTED):
            assert counts[topic] == steps, topic
        assert counts[wire.TAMPERED_JOINT_STATES] == steps + 1
    else:
        assert wire.TAMPERED_JOINT_STATES not in counts and wire.INJECTED not in counts

    # and the log is the one `simulate --out` writes: byte for byte, with the same log times,
    # on every topic both have (simulate writes no node bookkeeping topics)
    sim_out = tmp_path / 'simulate.mcap'
    simulate_to_mcap(scenario, sim_out)

    def by_topic(path):
        out = {}
        for rec in read_raw(path):
            out.setdefault(rec.topic, []).append((rec.log_time_ns, rec.data))
        return {t: sorted(v) for t, v in out.items()}

    ran, simulated = by_topic(out), by_topic(sim_out)
    assert set(simulated) <= set(ran) and wire.JOINT_STATES in simulated
    for topic, records in simulated.items():
        assert len(ran[topic]) == len(records), topic
        differ = [i for i, (a, b) in enumerate(zip(ran[topic], records)) if a != b]
        assert not differ, f'{topic}: {len(differ)} records differ, first {differ[0]}'
    # and the attack acted within the run (not a clean run under its name)
    if scenario['attack']:
        acted = [k for k in range(steps)
                 if np.any(trace.measured[k] != trace.state[k])
                 or np.any(trace.effort[k] != trace.command[k])
                 or np.any(trace.adversarial_input[k] != 0)]
        assert acted, 'the attack changed nothing in this run'


#: s a recorder is kept stopped at the most: inside the DDS lease (20 s, docs/nodes.md)
STOP_LIMIT = 10.0
#: the plant's words for the hang left after a stop inside the lease (docs/nodes.md, "A recorder
#: stopped for longer than the DDS lease"): reported as such; any other failure fails
KNOWN_HANG = 'lockstep stall: the recorder has been at step'


def xfail_on_the_known_hang(proc, output):
    if proc.returncode != 0 and KNOWN_HANG in output:
        pytest.xfail('the hang left after a recorder stop inside the DDS lease (docs/nodes.md)')


def run_and_check_causality(tmp_path, stop_at=()):
    """
    Run paper_manipulator with recorder stalls and check the causality of its log.

    Run paper_manipulator at T = 1 ms for 8000 steps; at each recorder progress report in
    ``stop_at`` stop the recorder (SIGSTOP) until the loop has run 300 steps past it, STOP_LIMIT
    s at the most (the plant holds at its own view of the progress + 500, which can lag this
    test's by more than 200 steps: then the loop stops short of those 300 steps). Then
    every step of the log must show publish(state k) < publish(command k) < publish(state k + 1)
    (the controller answers state k with command k, the plant publishes state k + 1 only once
    command k is in). Returns the stalls as (clock at the stop, clock at the resume).
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    path = SCENARIOS / 'paper_manipulator.yaml'
    out = tmp_path / 'run.mcap'
    steps = 8000
    cmd = cli() + ['run', str(path), '--out', str(out), '--metrics', str(tmp_path / 'm.json'),
                   '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '120',
                   '--set', 'timing.period=0.001', '--set', f'timing.duration={steps / 1000}']
    stalls = []
    with rclpy_test_node('causality_watch') as (node, executor, _):
        seen = {'clock': -1, 'progress': -1}
        node.create_subscription(Clock, wire.CLOCK, lambda m: seen.__setitem__('clock', round(
            (m.clock.sec * 10 ** 9 + m.clock.nanosec) / 1e6)),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        node.create_subscription(
            Float64MultiArray, '/recorder/progress', lambda m: seen.__setitem__(
                'progress', max(seen['progress'], messages.parse_counters(m)[0])),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=environment(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            for at in stop_at:
                assert spin_until(executor, lambda: proc.poll() is not None
                                  or seen['progress'] >= at, 60), seen
                pid = child_pid(proc.pid, 'recorder')
                assert pid is not None and proc.poll() is None, (seen, proc.poll())
                os.kill(pid, signal.SIGSTOP)
                try:
                    stopped_at = seen['clock']
                    spin_until(executor, lambda: seen['clock'] >= stopped_at + 300, STOP_LIMIT)
                finally:
                    os.kill(pid, signal.SIGCONT)
                stalls.append((stopped_at, seen['clock']))
            stdout, stderr = proc.communicate(timeout=150)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    xfail_on_the_known_hang(proc, stdout + stderr)
    assert proc.returncode == 0, stdout + stderr
    published = {wire.JOINT_STATES: {}, wire.COMMANDS: {}}
    for rec in read_raw(out):
        if rec.topic in published:
            step = wire.step_of(rec.log_time_ns, 0.001)      # lockstep: log time = step time
            published[rec.topic][step] = rec.publish_time_ns
    states, commands = published[wire.JOINT_STATES], published[wire.COMMANDS]
    assert sorted(states) == list(range(steps + 1)) and sorted(commands) == list(range(steps))
    broken = [k for k in range(steps) if not states[k] < commands[k] < states[k + 1]]
    assert not broken, f'{len(broken)} steps out of order, first {broken[:5]}'
    assert states[0] > 10 ** 18      # wall-clock times of the run, not the simulated step times
    return stalls


def test_the_log_carries_when_each_message_was_published(tmp_path):
    """
    Check that the log carries the DDS source timestamp as publish time.

    The recorder logs the DDS source timestamp as publish time (its SingleThreadedExecutor
    hands over the MessageInfo), not the time it took the message: so the loop's causality shows
    in the log, publish(state k) < publish(command k) < publish(state k + 1) for every one of
    8000 steps at T = 1 ms (run_and_check_causality).
    """
    assert run_and_check_causality(tmp_path) == []


def test_the_log_carries_the_causality_after_two_recorder_stalls(tmp_path):
    """
    Check the causality in the log after two recorder stalls.

    As above, with the recorder stopped (SIGSTOP) twice, at its progress reports of steps 1000
    and 3000, each time until the loop has run 300 steps past it (STOP_LIMIT s at the most, inside
    the DDS lease): the recorder should then get its backlog writer by writer, with the source
    timestamps of when each message was sent. The
    stalls are sure to happen: a stopped recorder holds the loop 500 steps past its progress
    (recorder_window), so the run cannot end meanwhile.
    """
    assert len(run_and_check_causality(tmp_path, stop_at=(1000, 3000))) == 2


def test_a_stopped_recorder_holds_the_loop_instead_of_losing_messages(tmp_path):
    """
    Check that a stopped recorder holds the loop instead of losing messages.

    Lockstep flow control (nodes/plant.py, nodes/recorder.py): the recorder is stopped
    (SIGSTOP) mid-run. The plant goes on to exactly the recorder's last progress p plus
    recorder_window (500) steps and holds there, where the loop would otherwise have run
    thousands of steps past what the publishers keep for the recorder; after SIGCONT the run
    completes, the log has every message and the metrics equal simulate's and count the hold.
    Where the plant held is read from the log: the last state published before the SIGCONT.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    path = SCENARIOS / 'paper_manipulator.yaml'
    overrides = ['timing.period=0.001', 'timing.duration=8.0']
    metrics_path, out = tmp_path / 'm.json', tmp_path / 'run.mcap'
    cmd = cli() + ['run', str(path), '--out', str(out), '--metrics',
                   str(metrics_path), '--domain-id', os.environ['ROS_DOMAIN_ID'],
                   '--timeout', '90']
    for o in overrides:
        cmd += ['--set', o]
    with rclpy_test_node('flow_watch') as (node, executor, _):
        states, progress = [], []     # steps
        node.create_subscription(
            JointState, wire.JOINT_STATES, lambda m: states.append(wire.step_of(
                m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec, 0.001)),
            QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
        # the progress reports, however late this test takes them: its view of the recorder can
        # lag the plant's (under load it did by 1900 steps), so the hold is checked against the
        # report the plant held on, not the latest this test had seen when it stopped it (the
        # writer keeps its last report only: on this machine's shared-memory transport nothing
        # is lost in between)
        node.create_subscription(Float64MultiArray, '/recorder/progress',
                                 lambda m: progress.append(messages.parse_counters(m)[0]),
                                 QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=environment(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            # 1000 steps of reports seen, so the plant's last report is most likely among them
            assert spin_until(executor, lambda: proc.poll() is not None or (
                progress and progress[-1] >= max(1000, progress[0] + 1000)), 60), \
                'the recorder never reported 1000 steps'
            pid = child_pid(proc.pid, 'recorder')
            assert pid is not None and proc.poll() is None
            os.kill(pid, signal.SIGSTOP)
            try:
                # stopped until the plant has reached the hold of the latest report this test
                # has (the plant may hold on an earlier one it had: then the wait runs out,
                # without failing, and the log says where it held)
                spin_until(executor, lambda: states and max(states) >= max(progress) + 500,
                           STOP_LIMIT)
            finally:
                resumed_ns = time.time_ns()
                os.kill(pid, signal.SIGCONT)
        except BaseException:
            proc.kill()
            raise
        stdout, stderr = proc.communicate(timeout=120)
    xfail_on_the_known_hang(proc, stdout + stderr)
    assert proc.returncode == 0, stdout + stderr
    held = max(wire.step_of(rec.log_time_ns, 0.001) for rec in read_raw(out)
               if rec.topic == wire.JOINT_STATES and rec.publish_time_ns < resumed_ns)
    # held exactly recorder_window steps past a progress the recorder reported, far from the
    # 8000 steps the loop would otherwise have run. Which report the plant had last when the
    # recorder stopped is the transport's business, so no bound on it: the plant's view lagged
    # this test's by 20 steps once (held at 981 + 500 where this test had seen 1001), and this
    # test's lagged the plant's by 1900 under load. A report older than the first this test got
    # (its reader matched late and was given the latest only) cannot be checked against the list
    reported = held - 500
    assert reported in progress or reported < min(progress), (held, sorted(set(progress))[:40])
    assert reported >= 0, held
    assert held < 8000 - 500
    got = json.loads(metrics_path.read_text())
    assert got['recorder']['complete'] is True and not got['recorder']['lost']
    assert got['timing']['recorder_holds'] >= 1 and got['timing']['recorder_hold_s'] > 0
    assert_metrics_equal(got, simulate(load_scenario(path, overrides))[0])
