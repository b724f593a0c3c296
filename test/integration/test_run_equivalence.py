"""SPEC §2 lockstep: `rl-attack-control run` (separate processes, real DDS) reproduces
`rl-attack-control simulate` (one process) exactly, for every packaged scenario.

Each scenario is shortened (a few seconds of simulated time) with its attacks moved early so
that they are active for most of the run. We compare per-step true states and weights from the
run's MCAP, and the metrics JSON, against the in-process simulation (1e-9; in practice the
numbers are bit for bit the same).
"""
import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from rl_attack_control.protocol import messages, wire
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import McapRunReader, read_messages, read_raw
from suite_helpers import (assert_metrics_equal, child_pid, cli, environment, rclpy_test_node,
                           spin_until, SCENARIOS)

SHORT_ATTACK = {  # attack type -> overrides of attack.0 (T = 0.1 s, 3 s runs)
    'replay': ['attack.0.record_start=0.3', 'attack.0.record_stop=1.0', 'attack.0.start=1.0',
               'attack.0.stop=2.5'],
}


def short_overrides(path):
    raw = load_scenario(path)
    period = raw['timing']['period']
    if period >= 0.05:
        overrides = ['timing.duration=3.0']
    else:
        overrides = [f'timing.duration={40 * period}']
    if raw.get('detection', {}).get('calibration'):
        overrides.append('detection.calibration.until=1.0')    # the clean start of a 3 s run
    for i, attack in enumerate(raw['attack']):
        extra = SHORT_ATTACK.get(attack['type'], [f'attack.{i}.start=1.0'])
        overrides += [o.replace('attack.0.', f'attack.{i}.') for o in extra]
        if attack.get('stop') is not None and attack['type'] != 'replay':
            overrides.append(f'attack.{i}.stop=2.5')
    return overrides


CASES = [(p, []) for p in sorted(SCENARIOS.glob('*.yaml'))] + [
    # an actuator attack past the torque limit: the plant clips what it receives
    (SCENARIOS / 'actuator_bias.yaml', ['controller.effort_limit=12.0', 'attack.0.amplitude=30.0']),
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
    # metrics: every key simulate writes, same values
    assert_metrics_equal(got, expected)
    timing = got['timing']
    assert timing['steps_per_second'] > 0 and timing['deadline_misses'] >= 0
    assert 0 < timing['latency_ms']['p50'] <= timing['latency_ms']['p99'] <= timing['latency_ms']['max']

    # per step: the true state the plant published, the weights the controller used
    joints = scenario['plant']['joints']
    states, weights = {}, {}
    for rec in read_messages(out, [wire.JOINT_STATES, wire.WEIGHTS]):
        if rec.topic == wire.JOINT_STATES:
            step, x, _ = messages.parse_joint_state(rec.msg, joints, comp.plant.n, comp.period)
            states[step] = x
        else:
            s = messages.parse_weights(rec.msg)
            weights[messages.section_step(s)] = np.concatenate([s['critic'], s['actor'], s['adversary']])
    steps = comp.steps
    assert sorted(states) == list(range(steps + 1))       # 0..N-1 and the final state N
    assert sorted(weights) == list(range(steps + 1))      # used at 0..N-1, and the final ones
    np.testing.assert_allclose(np.array([states[k] for k in range(steps)]), np.array(trace.state),
                               rtol=0, atol=1e-9)
    W = np.hstack([np.array(trace.critic), np.array(trace.actor), np.array(trace.adversary)])
    np.testing.assert_allclose(np.array([weights[k] for k in range(steps + 1)]), W, rtol=0, atol=1e-9)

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
    try:
        from rl_attack_control.io.simulated_run import simulate_to_mcap
    except ImportError:
        return
    sim_out = tmp_path / 'simulate.mcap'
    simulate_to_mcap(scenario, sim_out)

    def by_topic(path):
        out = {}
        for rec in read_raw(path):
            out.setdefault(rec.topic, []).append((rec.log_time_ns, rec.data))
        return {t: sorted(v) for t, v in out.items()}

    ran, simulated = by_topic(out), by_topic(sim_out)
    assert set(simulated) <= set(ran)
    for topic, records in simulated.items():
        assert ran[topic] == records, topic


def test_the_log_carries_when_each_message_was_published(tmp_path):
    """The recorder logs the DDS source timestamp as publish time (its SingleThreadedExecutor
    hands over the MessageInfo), not the time it took the message: so the loop's causality shows
    in the log even after the recorder stalled (stopped with SIGSTOP twice for 0.3 s while the
    loop ran on; it then gets its backlog writer by writer). The controller answers state k with
    command k, the plant publishes state k + 1 only once command k is in: publish(state k) <
    publish(command k) < publish(state k + 1) for every step."""
    path = SCENARIOS / 'paper_manipulator.yaml'
    out = tmp_path / 'run.mcap'
    cmd = cli() + ['run', str(path), '--out', str(out), '--metrics', str(tmp_path / 'm.json'),
                   '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '90',
                   '--set', 'timing.period=0.001', '--set', 'timing.duration=6.0']
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    stalls = 0
    try:
        deadline = time.monotonic() + 30
        pid = None
        while pid is None and time.monotonic() < deadline and proc.poll() is None:
            pid = child_pid(proc.pid, 'recorder')
            time.sleep(0.05)
        for pause in (2.0, 1.0):
            time.sleep(pause)
            if pid is None or proc.poll() is not None:
                break
            os.kill(pid, signal.SIGSTOP)
            time.sleep(0.3)
            os.kill(pid, signal.SIGCONT)
            stalls += 1
        stdout, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stdout + stderr
    assert stalls == 2
    published = {wire.JOINT_STATES: {}, wire.COMMANDS: {}}
    for rec in read_raw(out):
        if rec.topic in published:
            step = wire.step_of(rec.log_time_ns, 0.001)      # lockstep: log time = step time
            published[rec.topic][step] = rec.publish_time_ns
    states, commands = published[wire.JOINT_STATES], published[wire.COMMANDS]
    assert sorted(states) == list(range(6001)) and sorted(commands) == list(range(6000))
    broken = [k for k in range(6000) if not states[k] < commands[k] < states[k + 1]]
    assert not broken, f'{len(broken)} steps out of order, first {broken[:5]}'
    assert states[0] > 10 ** 18      # wall-clock times of the run, not the simulated step times


def test_a_stopped_recorder_holds_the_loop_instead_of_losing_messages(tmp_path):
    """Lockstep flow control (nodes/plant.py, nodes/recorder.py): the recorder is stopped
    (SIGSTOP) for 1.5 s mid-run. The plant goes on to exactly the recorder's last progress p plus
    recorder_window (500) steps and holds there, where the loop would otherwise have run
    thousands of steps past what the publishers keep for the recorder; after SIGCONT the run
    completes, the log has every message and the metrics equal simulate's and count the hold."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    path = SCENARIOS / 'paper_manipulator.yaml'
    overrides = ['timing.period=0.001', 'timing.duration=8.0']
    metrics_path = tmp_path / 'm.json'
    cmd = cli() + ['run', str(path), '--out', str(tmp_path / 'run.mcap'), '--metrics',
                   str(metrics_path), '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '90',
                   '--observers', '1']          # this test's link subscribers, from step 0
    for o in overrides:
        cmd += ['--set', o]
    with rclpy_test_node('flow_watch') as (node, executor, _):
        states, progress = [], []     # steps
        node.create_subscription(
            JointState, wire.JOINT_STATES, lambda m: states.append(wire.step_of(
                m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec, 0.001)),
            QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
        node.create_subscription(Float64MultiArray, wire.COMMANDS, lambda m: None,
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
            assert spin_until(executor, lambda: proc.poll() is not None or (
                progress and progress[-1] >= 1000), 60), 'the recorder never reported step 1000'
            pid = child_pid(proc.pid, 'recorder')
            assert pid is not None and proc.poll() is None
            os.kill(pid, signal.SIGSTOP)
            try:
                spin_until(executor, lambda: False, 1.5)
                # then until this test has taken every state sent so far (none for 0.5 s: the
                # plant is held), so that nothing it reached is still queued here
                quiet = {'n': -1, 'since': time.monotonic()}

                def drained():
                    if len(states) != quiet['n']:
                        quiet['n'], quiet['since'] = len(states), time.monotonic()
                    return time.monotonic() - quiet['since'] > 0.5
                assert spin_until(executor, drained, 30), 'the plant never stopped'
                reached = max(states)
                seen_before = max(progress)     # all sent before the stop: the plant had them
            finally:
                os.kill(pid, signal.SIGCONT)
        except BaseException:
            proc.kill()
            raise
        stdout, stderr = proc.communicate(timeout=120)
        spin_until(executor, lambda: False, 0.5)       # the last progress reports
    assert proc.returncode == 0, stdout + stderr
    # held exactly recorder_window steps past a progress the recorder reported, far from the
    # 8000 steps the loop would otherwise have run. Which report the plant had last when the
    # recorder stopped is the transport's business, so no bound on it: the plant's view lagged
    # this test's by 20 steps once (held at 981 + 500 where this test had seen 1001), and this
    # test's lagged the plant's by 1900 under load
    assert reached - 500 in progress, (reached, seen_before, sorted(set(progress))[:40])
    assert reached < 8000 - 500
    got = json.loads(metrics_path.read_text())
    assert got['recorder']['complete'] is True and not got['recorder']['lost']
    assert got['timing']['recorder_holds'] >= 1 and got['timing']['recorder_hold_s'] > 0.5
    assert_metrics_equal(got, simulate(load_scenario(path, overrides))[0])
