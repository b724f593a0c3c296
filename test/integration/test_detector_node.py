"""
SPEC §8 on ROS: the ``detector`` node computes what the controller and simulate do.

SPEC §8 on ROS: the ``detector`` node, an observer remapped like the controller, computes what
the controller's own detectors compute (its ``~/detection``, recorded by ``run``) and what
``simulate`` computes, bit for bit in lockstep, and says ERROR on ``/diagnostics`` at an alarm.
"""
import json
import os
import subprocess

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rl_attack_control.core.detection import detection_sections
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import read_messages
from rl_attack_control.protocol import messages, wire
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import cli, environment, node_command, rclpy_test_node, SCENARIOS, spin_until
import yaml

REPLAY = SCENARIOS / 'detection_replay.yaml'
# 4 s: calibrated on the first second, a replay of [0.3, 1.0) s played from 1.5 s
OVERRIDES = ['timing.duration=4.0', 'detection.calibration.until=1.0',
             'attack.0.record_start=0.3', 'attack.0.record_stop=1.0', 'attack.0.start=1.5',
             'attack.0.stop=4.0']
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def sections_of(msg):
    s = messages.parse_sectioned(msg, finite=False)
    return {label: values.tolist() for label, values in s.items()}


def test_the_detector_node_equals_the_controller_and_simulate(tmp_path):
    scenario = load_scenario(REPLAY, OVERRIDES)
    params = tmp_path / 'detector.yaml'
    params.write_text(yaml.safe_dump({'detector': {'ros__parameters': {
        'scenario': yaml.safe_dump(scenario, sort_keys=False),
        'wait_for_subscribers': ['~/detection=1']}}}))
    out, metrics_path = tmp_path / 'run.mcap', tmp_path / 'metrics.json'
    run = cli() + ['run', str(REPLAY), '--out', str(out), '--metrics', str(metrics_path),
                   '--domain-id', os.environ['ROS_DOMAIN_ID'], '--timeout', '90',
                   '--observers', '1']       # the detector on the controller's links
    for o in OVERRIDES:
        run += ['--set', o]
    with rclpy_test_node('detection_watch', tmp_path) as (node, executor, procs):
        heard, errors = {}, []
        node.create_subscription(Float64MultiArray, '/detector/detection',
                                 lambda m: heard.setdefault(int(sections_of(m)['step'][0]),
                                                            sections_of(m)), RELIABLE)
        node.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: errors.extend(
                s.message for s in m.status
                if s.name == 'detector: detection' and s.level == DiagnosticStatus.ERROR),
            RELIABLE)
        # the links the detector does not read: this test's, so that --observers 1 holds
        node.create_subscription(JointState, wire.JOINT_STATES, lambda m: None, RELIABLE)
        for topic in (wire.COMMANDS, wire.ADVERSARIAL_INPUT):
            node.create_subscription(Float64MultiArray, topic, lambda m: None, RELIABLE)
        procs.start('detector', node_command(
            'detector', '--params-file', str(params),
            '-r', f'joint_states:={wire.TAMPERED_JOINT_STATES}',
            '-r', f'effort_controller/commands:={wire.CONTROLLER_COMMANDS}'))
        proc = subprocess.Popen(run, cwd=tmp_path, env=environment(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            stdout, stderr = proc.communicate(timeout=150)
        except BaseException:
            proc.kill()
            raise
        assert proc.returncode == 0, stdout + stderr
        assert procs.wait('detector', 30) == 0, procs.log('detector')
        steps = int(round(4.0 / 0.1))
        assert spin_until(executor, lambda: len(heard) == steps, 10), sorted(heard)

    # the controller's own, as run recorded it
    own = {}
    for rec in read_messages(out, [wire.DETECTION]):
        s = sections_of(rec.msg)
        own[int(s['step'][0])] = s
    assert sorted(own) == sorted(heard) == list(range(steps))
    # simulate's monitor
    _, _, comp = simulate(scenario)
    monitor = comp.controller.monitor
    for k in range(steps):
        expected = {label: np.atleast_1d(np.asarray(v, float)).tolist()
                    for label, v in detection_sections(monitor, k)}
        assert own[k] == expected, k
        observed = dict(expected, response=[0.0])     # an observer does not respond
        assert heard[k] == observed, k
    alarms = [k for k in range(steps) if any(v == [1.0] for lab, v in heard[k].items()
                                             if lab.startswith('alarm:'))]
    assert alarms and alarms[0] >= 15, alarms            # not before the replay
    assert errors and errors[0].startswith(f'attack alarm at step {alarms[0]}'), errors
    # the controller says it too, on the /diagnostics run recorded
    own_errors = [s.message for rec in read_messages(out, ['/diagnostics']) for s in rec.msg.status
                  if s.name == 'controller: detection' and s.level == DiagnosticStatus.ERROR]
    assert own_errors and own_errors[0] == errors[0], own_errors
    metrics = json.loads(metrics_path.read_text())
    assert any(d['detected'] for d in metrics['detection'].values())
