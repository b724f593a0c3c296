"""
Scheduling of the node suite in realtime mode (issue 3: 1 kHz with p99 <= 1 ms).

`run --realtime-priority P` runs every thread of the plant and controller (and attacker) under
SCHED_FIFO P, as ros2_control's controller_manager runs its loop, and the recorder under
SCHED_FIFO P - 10 (issue 14: below the loop, above everything else on the machine, so that the
other processes cannot starve it of the control links); without it, the recorder lowers its own
priority by 10 in realtime so that the loop gets the CPU first. Lockstep ignores both. Checked on
the live processes of a run.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.reader import McapRunReader
from rl_attack_control.orchestration import params as run_params
from rl_attack_control.protocol import messages, wire
from rl_attack_control.protocol.qos import LATCHED_QOS
from std_msgs.msg import Float64MultiArray
from suite_helpers import (child_pid, cli, environment, node_command, rclpy_test_node, SCENARIOS,
                           spin_until)


def fifo_allowed():
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def per_thread(pid, read):
    """Return the set of ``read(tid)`` over the threads of process ``pid`` (ended ones skipped)."""
    out = set()
    for task in os.listdir(f'/proc/{pid}/task'):
        try:
            out.add(read(int(task)))
        except OSError:
            pass
    return out


def policies(pid):
    """SCHED_* policy of every thread of process ``pid``."""
    return per_thread(pid, os.sched_getscheduler)


def fifo_priorities(pid):
    """SCHED_FIFO / SCHED_OTHER priority of every thread of process ``pid``."""
    return per_thread(pid, lambda task: os.sched_getparam(task).sched_priority)


def nice_values(pid):
    """Nice value of every thread of process ``pid`` (Linux keeps one per thread)."""
    return per_thread(pid, lambda task: os.getpriority(os.PRIO_PROCESS, task))


def observe_run(tmp_path, *extra):
    """
    Start a 3 s realtime run at 100 Hz and read its nodes' scheduling.

    Start a 3 s realtime run at 100 Hz, and once its nodes are up read their scheduling:
    {node: (thread policies, thread nice values, thread priorities)}; returns (that, metrics).
    Up: the recorder has published its ~/sent_counts (it sets its scheduling before it spins)
    and the controller has published diagnostics (plant and controller apply their scheduling
    before they spin, and the controller answers the plant's state).
    """
    out, metrics = tmp_path / 'run.mcap', tmp_path / 'metrics.json'
    cmd = cli() + ['run', str(SCENARIOS / 'paper_manipulator.yaml'), '--out', str(out),
                   '--metrics', str(metrics), '--domain-id', os.environ['ROS_DOMAIN_ID'],
                   '--timeout', '90', '--set', 'timing.mode=realtime', '--set',
                   'timing.period=0.01', '--set', 'timing.duration=3', *extra]
    seen = {}
    with rclpy_test_node('scheduling_watch') as (node, executor, _):
        up = {'recorder': False, 'diagnostics': False}
        node.create_subscription(Float64MultiArray, '/recorder/sent_counts',
                                 lambda m: up.__setitem__('recorder', True), LATCHED_QOS)
        node.create_subscription(Float64MultiArray, wire.DIAGNOSTICS,
                                 lambda m: up.__setitem__('diagnostics', True),
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=environment(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            assert spin_until(executor, lambda: proc.poll() is not None or all(up.values()),
                              60), up
            assert proc.poll() is None, 'the run ended before its nodes were seen up'
            pids = {name: child_pid(proc.pid, name) for name in ('plant', 'controller',
                                                                 'recorder')}
            for name, pid in pids.items():
                assert pid is not None, (name, pids)
                seen[name] = (policies(pid), nice_values(pid), fifo_priorities(pid))
            assert proc.poll() is None, 'the run ended while its scheduling was read'
            stdout, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, stdout + stderr
    return seen, json.loads(metrics.read_text())


def test_realtime_priority_puts_every_loop_thread_under_fifo(tmp_path):
    if not fifo_allowed():
        pytest.skip('this machine refuses SCHED_FIFO to this user')
    seen, metrics = observe_run(tmp_path, '--realtime-priority', '20')
    assert set(seen) == {'plant', 'controller', 'recorder'}, seen
    for node in ('plant', 'controller'):
        assert seen[node][0] == {os.SCHED_FIFO}, (node, seen[node])
    # the recorder: SCHED_FIFO too, every thread of it, at 10 (20 - 10), niceness 0
    assert seen['recorder'][0] == {os.SCHED_FIFO} and seen['recorder'][1] == {0}, seen
    assert seen['recorder'][2] == {10} and seen['plant'][2] == {20}, seen
    assert metrics['steps'] == 300


def test_without_it_the_recorder_gives_way_in_realtime(tmp_path):
    seen, metrics = observe_run(tmp_path)
    for node in ('plant', 'controller'):
        assert seen[node][0] == {os.SCHED_OTHER}, (node, seen[node])
    # every thread of it, DDS's and the MCAP writer's included
    assert seen['recorder'][1] == {10}, seen
    assert metrics['steps'] == 300


def test_run_refuses_a_priority_out_of_range(tmp_path):
    proc = subprocess.run(cli() + ['run', str(SCENARIOS / 'paper_manipulator.yaml'),
                                   '--realtime-priority', '120', '--out',
                                   str(tmp_path / 'x.mcap')],
                          env=environment(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and '--realtime-priority' in proc.stderr, proc.stderr


def test_params_files_carry_the_priority_to_the_loop_nodes_and_below_to_the_recorder(tmp_path):
    scenario = load_scenario(SCENARIOS / 'actuator_bias.yaml', ['timing.mode=realtime'])
    params = run_params.node_parameters(scenario, True, tmp_path / 'x.mcap', {}, None, 0, 50)
    for node in ('plant', 'controller', 'attacker'):
        assert params[node]['realtime_priority'] == 50
    assert params['recorder']['realtime_priority'] == 40 and params['recorder']['niceness'] == 0
    assert run_params.recorder_priority(5) == 1 and run_params.recorder_priority(1) == 0
    plain = run_params.node_parameters(scenario, True, tmp_path / 'x.mcap', {})
    assert all('realtime_priority' not in v for v in plain.values())
    assert 'niceness' not in plain['recorder']


def test_lockstep_ignores_the_priority():
    scenario = SCENARIOS / 'paper_manipulator.yaml'
    proc = subprocess.run(node_command('plant', '-p', f'scenario_file:={scenario}', '-p',
                                       'realtime_priority:=20', '-p', 'discovery_timeout:=1.0'),
                          env=environment(), capture_output=True, text=True, timeout=60)
    # no peers: the plant gives up on discovery (exit 3), having said it ignored the priority
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert 'realtime_priority is ignored in lockstep mode' in proc.stdout + proc.stderr


def test_realtime_worst_case_attack_gets_the_controllers_diagnostics(tmp_path):
    """
    The worst_case attacker needs step k's v_hat with step k's command.

    In realtime it acts on each command as it comes, so the controller sends its diagnostics first
    there: the attacker then refuses none of them as duplicates and the attack injects something.
    """
    out = tmp_path / 'run.mcap'
    cmd = cli() + ['run', str(SCENARIOS / 'worst_case.yaml'), '--out', str(out), '--metrics',
                   str(tmp_path / 'm.json'), '--domain-id', os.environ['ROS_DOMAIN_ID'],
                   '--timeout', '90', '--set', 'timing.mode=realtime', '--set',
                   'timing.period=0.01', '--set', 'timing.duration=3', '--set',
                   'attack.0.start=0.5']
    proc = subprocess.run(cmd, cwd=tmp_path, env=environment(), capture_output=True, text=True,
                          timeout=150)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # diagnostics k published before command k, every step the controller answered (the
    # DDS source timestamps of one process' writes, in the order it made them)
    published = {wire.DIAGNOSTICS: {}, wire.CONTROLLER_COMMANDS: {}}
    with McapRunReader(out) as reader:
        for rec in reader.iter_messages(list(published)):
            if rec.topic == wire.DIAGNOSTICS:
                step = messages.section_step(messages.parse_diagnostics(rec.msg))
            else:
                step = messages.parse_effort(rec.msg, 1)[0]
            published[rec.topic].setdefault(step, rec.publish_time_ns)
    diagnostics, commands = published[wire.DIAGNOSTICS], published[wire.CONTROLLER_COMMANDS]
    # the zero effort the realtime controller sends at the end carries no step (SPEC §6)
    assert commands.pop(None, None) is not None, 'no final zero-effort command'
    assert len(commands) > 100 and set(commands) == set(diagnostics)
    late = [k for k in commands if not diagnostics[k] < commands[k]]
    assert not late, f'{len(late)} commands published before their diagnostics: {late[:5]}'
    injected = []
    with McapRunReader(out) as reader:
        for rec in reader.iter_messages([wire.INJECTED]):
            s = messages.parse_injected(rec.msg)
            injected.append(np.abs(s['actuator_out'] - s['actuator_true']).max()
                            + np.abs(s['beta_out']).max())
    assert max(injected) > 0, 'the worst_case attack injected nothing'
    # its v_hat is every step's: the controller does not decimate the diagnostics a worst_case
    # attack reads (at 100 Hz its state_publish_rate of 50 Hz would send every other step): it
    # sent one a step it answered, as many as its tagged commands (a control link: all logged)
    commanded = set()
    with McapRunReader(out) as reader:
        sent = int(reader.metadata()['recorder'][f'sent:/controller:{wire.DIAGNOSTICS}'])
        for rec in reader.iter_messages([wire.CONTROLLER_COMMANDS]):
            commanded.add(messages.parse_effort(rec.msg, 1)[0])
    commanded.discard(None)
    assert commanded and sent == len(commanded), (sent, len(commanded))
