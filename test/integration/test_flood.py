"""
Issue 5: a flood of invalid messages on every control link does not change a lockstep run.

While `rl-attack-control run` runs a scenario with an attacker in the middle (actuator DoS) and
one without, a separate process (flood_publisher.py) floods /joint_states,
/attacker/joint_states, /effort_controller/commands, /controller/commands and
/plant/adversarial_input with every invalid kind: NaN/inf, wrong lengths, unknown / missing /
repeated joint names, empty messages, bad stamps and step tags, stale, duplicate and future
steps. The run still finishes, its per-step weights, errors and true states and its metrics equal
the clean in-process `simulate` bit for bit, and the nodes' rejection counters (the run's
metrics, from the MCAP's ~/rejected) count every kind, stale and duplicate steps included (the
controller is stopped for a moment mid-run so that the plant waits at a step while the flood's
copies of the previous one arrive).
"""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys

from flood_publisher import listen_on_flooded_links
import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import McapRunReader
from rl_attack_control.orchestration import suite as run_api
from rl_attack_control.protocol import messages, wire
from rl_attack_control.protocol.qos import LATCHED_QOS
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
from suite_helpers import (assert_metrics_identical, child_pid, cli, environment,
                           rclpy_test_node, SCENARIOS, spin_until)

HERE = Path(__file__).resolve().parents[1]


def first_valid(path, topic, parse):
    """Step -> value of the earliest-published message that ``parse`` accepts (as run does)."""
    best = {}
    with McapRunReader(path) as reader:
        for order, rec in enumerate(reader.iter_messages([topic])):
            try:
                step, value = parse(rec.msg)
            except messages.Rejected:
                continue
            key = (rec.publish_time_ns, order)
            if step not in best or key < best[step][0]:
                best[step] = (key, value)
    return {k: v for k, (_, v) in best.items()}


# 1000 steps: long enough for the flood (a round every 5 ms) to reach every node's links; at
# 100 steps the run could be over first
@pytest.mark.parametrize('name, overrides', [
    ('actuator_dos', ['timing.duration=10', 'timing.period=0.01', 'attack.0.start=1']),
    ('paper_manipulator', ['timing.duration=10', 'timing.period=0.01']),
], ids=['attacked', 'clean'])
def test_flooded_lockstep_run_equals_clean_simulate(name, overrides, tmp_path):
    path = SCENARIOS / f'{name}.yaml'
    scenario = load_scenario(path, overrides)
    expected, trace, comp = simulate(scenario)
    plant = comp.plant
    env = environment()
    counts_path = tmp_path / 'flood.json'
    flooder = subprocess.Popen(
        [sys.executable, str(HERE / 'flood_publisher.py'), '--steps', str(comp.steps),
         '--period', str(comp.period), '--joints', *scenario['plant']['joints'],
         '--n', str(plant.n), '--m', str(plant.m), '--p', str(plant.p), '--out', str(counts_path),
         '--interval', '0.005'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    out, metrics_path = tmp_path / 'run.mcap', tmp_path / 'metrics.json'
    try:
        cmd = cli() + ['run', str(path), '--out', str(out), '--metrics', str(metrics_path),
                       '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '120',
                       '--observers', '2']       # the flooder and this test: see below
        for o in overrides:
            cmd += ['--set', o]
        with rclpy_test_node('flood_watch') as (node, executor, _):
            # as the flooder does: step 0 waits for this test's readers on every link, so by then
            # this process is matched with every node and its /clock reader gets the whole run
            listener = rclpy.create_node('flood_watch_listener', context=node.context)
            listen_on_flooded_links(listener)
            clock, plant_rejected = {'k': -1}, {}
            node.create_subscription(Clock, wire.CLOCK, lambda m: clock.__setitem__('k', round(
                (m.clock.sec * 10 ** 9 + m.clock.nanosec) / (comp.period * 1e9))),
                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
            node.create_subscription(Float64MultiArray, '/plant/rejected',
                                     lambda m: plant_rejected.update(
                                         messages.parse_counters(m)[1]),
                                     LATCHED_QOS)
            proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
            try:
                # a duplicate (step k - 1 while the plant waits for command k) is a race with a
                # loop that runs on; with the controller stopped the plant waits at k for as long
                # as it takes the flood's copies of k - 1 to arrive. Stopped early in the run
                # (the flooder sends copies from step 2 on): this test's view of /clock may lag
                # the loop by hundreds of steps, and the run must not end meanwhile
                found = {}

                def controller_started():
                    found['pid'] = child_pid(proc.pid, 'controller')
                    return found['pid'] is not None or proc.poll() is not None

                assert spin_until(executor, controller_started, 60), 'no controller started'
                assert spin_until(executor, lambda: proc.poll() is not None
                                  or clock['k'] >= 20, 60), 'the run never started'
                assert proc.poll() is None, ('the run ended before the controller was stopped',
                                             clock, proc.communicate())
                controller = found['pid']
                os.kill(controller, signal.SIGSTOP)
                try:
                    # at most 5 s: a recorder gives up on a node gone for finish_timeout (10 s)
                    provoked = spin_until(executor, lambda: plant_rejected.get('duplicate', 0) > 0,
                                          5)
                finally:
                    os.kill(controller, signal.SIGCONT)
                stdout, stderr = proc.communicate(timeout=150)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    finally:
        flooder.send_signal(signal.SIGINT)
        try:
            flooder_out = flooder.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            flooder.kill()
            flooder_out = flooder.communicate()[0]
    assert provoked, ('the plant, held at a step, refused no copy of the previous one as a '
                      f'duplicate: {plant_rejected}')
    assert proc.returncode == 0, f'{stdout}\n{stderr}'

    flood = json.loads(counts_path.read_text())
    assert flood['rounds'] > 10, (flood, flooder_out)

    # the metrics are simulate's
    got = json.loads(metrics_path.read_text())
    assert_metrics_identical(got, expected)

    # per step: weights used, the learner's error and the state error, the true state
    steps = comp.steps
    weights = first_valid(out, wire.WEIGHTS, lambda m: (
        lambda s: (messages.section_step(s),
                   np.concatenate([s['critic'], s['actor'], s['adversary']])))(
            messages.parse_weights(m)))
    diags = first_valid(out, wire.DIAGNOSTICS, lambda m: (
        lambda s: (messages.section_step(s), s))(messages.parse_diagnostics(m)))
    joints = scenario['plant']['joints']
    states = first_valid(out, wire.JOINT_STATES, lambda m: messages.parse_joint_state(
        m, joints, plant.n, comp.period)[:2])
    assert sorted(weights) == list(range(steps + 1))
    W = np.hstack([np.array(trace.critic), np.array(trace.actor), np.array(trace.adversary)])
    np.testing.assert_array_equal(np.array([weights[k] for k in range(steps + 1)]), W)
    assert sorted(diags) == list(range(steps))
    np.testing.assert_array_equal(np.array([diags[k]['error'] for k in range(steps)]),
                                  np.array(trace.error))
    np.testing.assert_array_equal(np.array([diags[k]['state_error'] for k in range(steps)]),
                                  np.array(trace.measured) - np.array(trace.reference))
    np.testing.assert_array_equal(np.array([states[k] for k in range(steps)]),
                                  np.array(trace.state))

    # the nodes refused the flood, and said so (their ~/rejected, recorded in the MCAP)
    counters = run_api.suite_counters(out)
    nodes = ['/plant', '/controller'] + (['/attacker'] if scenario['attack'] else [])
    rejected = counters['rejected']
    for node in nodes:
        assert sum(rejected[node].values()) > 0, (node, rejected)
    total = {}
    for node in nodes:
        for reason, count in rejected[node].items():
            total[reason] = total.get(reason, 0) + count
    for reason in ('non_finite', 'wrong_size', 'joint_names', 'empty', 'malformed', 'future',
                   'stale', 'duplicate'):
        assert total[reason] > 0, (reason, rejected)
    assert 'refused messages' in stderr           # and run said so
    # the recorder wrote whatever of the flood reached it (the log is the wire; its discovery of
    # the flooder is not gated, so that may be nothing) without counting it as the suite's
    assert got['recorder']['complete'] and got['recorder']['lost'] == {}
    for topic, count in counters['foreign'].items():
        assert count <= sum(c for key, c in flood['sent'].items() if key.startswith(topic + ':'))
    print(f"\n{name}: flood {flood['rounds']} rounds, {sum(flood['sent'].values())} messages; "
          f"rejected {rejected}; foreign in the log {counters['foreign']}")
