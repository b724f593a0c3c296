"""
SPEC §6: the controller (and the attacker) facing a ros2_control robot.

The robot is test/robot_standin.py, a separate process that behaves as joint_state_broadcaster
+ JointGroupEffortController do (ROS-time stamps, more joints than the suite drives and in its
own order, plain-data commands) and integrates the paper's manipulator at the wall-clock rate.
The runs are realtime at T = 0.1 s, the paper scenario (20 s); tracking is judged on the
controller's own ``state_error`` diagnostics (x - x_d of the state it received) over the second
half of the run, and, for the recorded run, on ``report``'s metrics of the log. The robot and
the suite run in the root namespace: ``report`` reads the suite's topic names, and every test
process has a DDS domain of its own (conftest.py).
"""
import json
from pathlib import Path
import signal
import sys

import numpy as np
import pytest
from rl_attack_control.protocol import messages
from rl_attack_control.protocol.qos import LATCHED_QOS
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from suite_helpers import node_command, REPO, run_cli, spin_until

TEST_NODE_NAME = 'robot_test'
STANDIN = Path(__file__).resolve().parents[1] / 'robot_standin.py'
ROBOT_JOINTS = ['wrist', 'joint1', 'elbow']          # the suite drives joint1 (the scenario's)
LATE_RMS = 0.15                                       # rad: the bound on the late error
RUN_TIMEOUT = 120                                     # s, 20 s of run on a loaded machine
REALTIME = ('-p', 'mode:=realtime')


def robot_command(*extra):
    return [sys.executable, str(STANDIN), '--joints', ','.join(ROBOT_JOINTS),
            '--effort-joints', 'joint1', '--period', '0.1', *extra]


class Listener:
    """
    Subscribe the test node to the controller's diagnostics and other topics.

    The test node's subscriptions: the controller's diagnostics (state_error per step) and
    whatever else a test asks for.
    """

    def __init__(self, node):
        self.node = node
        self.errors = {}
        self.origins = set()
        self.got = {}
        self.rejected = []
        node.create_subscription(Float64MultiArray, '/controller/diagnostics', self.on_diag, 1000)
        node.create_subscription(Float64MultiArray, '/controller/rejected',
                                 lambda m: self.rejected.append(messages.parse_counters(m)),
                                 LATCHED_QOS)

    def on_diag(self, msg):
        sections = messages.parse_sectioned(msg, finite=False)
        self.errors[int(sections['step'][0])] = sections['state_error']
        if 'time_origin' in sections:
            self.origins.add(tuple(int(v) for v in sections['time_origin']))

    def listen(self, msg_type, topic):
        self.got[topic] = []
        self.node.create_subscription(msg_type, topic, self.got[topic].append, 1000)

    def late_rms(self, steps=200):
        late = [self.errors[k][0] for k in range(steps // 2, steps) if k in self.errors]
        assert len(late) >= steps // 4, sorted(self.errors)[-5:]
        return float(np.sqrt(np.mean(np.square(late))))


def wait_exit(procs, executor, label, timeout=RUN_TIMEOUT):
    assert spin_until(executor, lambda: not procs.alive(label), timeout), procs.log(label)
    return procs.wait(label, 5)


def last_command(log):
    lines = [line for line in log.splitlines() if line.startswith('command ')]
    assert lines, log
    return json.loads(lines[-1][len('command '):])


@pytest.mark.parametrize('attacker', [False, True], ids=['direct', 'attacker'])
def test_the_paper_scenario_tracks_a_ros_time_robot(ros, attacker):
    """
    Check that the paper scenario tracks a robot stamping in ROS time.

    ROS-time stamps (1.8e9 s since the epoch), three joints of which the suite drives one,
    plain-data commands: realtime, the controller tracks (before: every state refused as
    `future`, then as `unknown joints`).
    """
    node, executor, procs = ros
    listener = Listener(node)
    listener.listen(JointState, '/attacker/joint_states')
    procs.start('robot', robot_command())
    remaps = ()
    if attacker:
        remaps = ('-r', 'joint_states:=/attacker/joint_states',
                  '-r', 'effort_controller/commands:=/controller/commands')
        procs.start('attacker', node_command('attacker', *REALTIME))
    procs.start('controller', node_command('controller', *REALTIME, *remaps))
    assert wait_exit(procs, executor, 'controller') == 0, procs.log('controller')
    log = procs.log('controller')
    assert 'running the shipped default scenario paper_manipulator' in log, log
    assert 'done at step 200' in log, log
    rms = listener.late_rms()
    print(f'late RMS error {rms:.4f} rad')
    assert rms <= LATE_RMS, (rms, log)
    (sec, _), = listener.origins                  # one origin, a ROS-time stamp
    assert sec > 1e9
    assert last_command(procs.log('robot')) == [0.0]      # the run's end: zero effort
    if attacker:
        assert wait_exit(procs, executor, 'attacker', 30) == 0, procs.log('attacker')
        forwarded = listener.got['/attacker/joint_states']
        assert forwarded and all(list(m.name) == ROBOT_JOINTS for m in forwarded)
        # the joints the suite does not drive go through untouched (the stand-in holds them)
        assert {(m.position[0], m.position[2]) for m in forwarded} == {(0.1, 0.30000000000000004)}
        assert min(m.header.stamp.sec for m in forwarded) > 1e9


def test_the_paper_scenario_tracks_a_sim_time_robot(ros):
    """
    Check that the paper scenario tracks a robot on use_sim_time.

    use_sim_time: a /clock publisher (at 5000 s), the robot stamping by it, the controller on
    it (before: refused at start).
    """
    node, executor, procs = ros
    listener = Listener(node)
    procs.start('clock', robot_command('--clock-only', '--clock-start', '5000'))
    procs.start('robot', robot_command('--sim-time'))
    procs.start('controller', node_command('controller', *REALTIME, '-p', 'use_sim_time:=true'))
    assert wait_exit(procs, executor, 'controller') == 0, procs.log('controller')
    log = procs.log('controller')
    assert '(sim time)' in log and 'done at step 200' in log, log
    rms = listener.late_rms()
    print(f'late RMS error {rms:.4f} rad')
    assert rms <= LATE_RMS, (rms, log)
    (sec, _), = listener.origins
    assert 5000 <= sec < 6000


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_stopped_controller_commands_zero_effort(ros, sig):
    """
    Check that a stopped controller leaves the robot a zero effort.

    The robot's JointGroupEffortController holds the last command: the controller's last
    word, stopped mid-run, is a zero effort, as ros2_control's effort controllers write when
    deactivated.
    """
    node, executor, procs = ros
    listener = Listener(node)
    listener.listen(Float64MultiArray, '/effort_controller/commands')
    procs.start('robot', robot_command())
    proc = procs.start('controller', node_command('controller', *REALTIME))
    commands = listener.got['/effort_controller/commands']
    assert spin_until(executor, lambda: len(listener.errors) >= 10, 60), procs.log('controller')
    assert any(abs(m.data[0]) > 0.1 for m in commands)         # it was commanding
    proc.send_signal(sig)
    assert wait_exit(procs, executor, 'controller', 30) == 128 + sig, procs.log('controller')
    assert spin_until(executor, lambda: last_command(procs.log('robot')) == [0.0], 10), \
        procs.log('robot')
    assert list(commands[-1].data) == [0.0] and not commands[-1].layout.dim


def test_the_recorded_robot_run_reports_its_metrics_and_figures(ros, tmp_path):
    """
    Check that a recorded robot run reports its metrics and figures.

    The recorder beside the controller; `report` of the log: the robot's states put on the
    controller's steps by its time origin, the paper's tracking in the metrics, the figures.
    """
    node, executor, procs = ros
    out = tmp_path / 'robot.mcap'
    procs.start('robot', robot_command())
    scenario = REPO / 'config' / 'scenarios' / 'paper_manipulator.yaml'
    procs.start('recorder', node_command(
        'recorder', '-p', f'scenario_file:={scenario}', *REALTIME, '-p', f'output:={out}',
        '-p', 'expect_nodes:=[/controller]'))
    # the recorder on the robot's states before the controller takes its first one
    assert spin_until(executor, lambda: node.count_subscribers('/joint_states') >= 1, 60), \
        procs.log('recorder')
    procs.start('controller', node_command(
        'controller', *REALTIME, '-p', 'wait_for_subscribers:=[effort_controller/commands=2, '
        '~/diagnostics=1, ~/weights=1, ~/reference=1]'))
    assert wait_exit(procs, executor, 'controller') == 0, procs.log('controller')
    assert wait_exit(procs, executor, 'recorder', 60) == 0, procs.log('recorder')
    plots = tmp_path / 'plots'
    metrics_path = tmp_path / 'metrics.json'
    run_cli('report', out, '--metrics', metrics_path, '--plots', plots)
    metrics = json.loads(metrics_path.read_text())
    assert metrics['steps'] == 200 and metrics['finite'], metrics
    assert metrics['rms_error_late'][0] <= LATE_RMS, metrics
    assert metrics['realtime']['time_origin_ns'] > 1e18, metrics['realtime']
    assert sorted(p.suffix for p in plots.iterdir() if p.suffix == '.png'), list(plots.iterdir())


def test_a_robot_without_the_driven_joint_is_refused_and_never_commanded(ros):
    """
    Check that a robot lacking the driven joint is refused and never commanded.

    Every state lacks joint1: each is refused and counted (`joint_names`), and the controller
    commands nothing (no state taken: nothing to answer, nothing gone stale).
    """
    node, executor, procs = ros
    listener = Listener(node)
    listener.listen(Float64MultiArray, '/effort_controller/commands')
    procs.start('robot', [sys.executable, str(STANDIN), '--joints', 'wrist,joint2,elbow',
                          '--effort-joints', 'joint2', '--period', '0.1'])
    procs.start('controller', node_command('controller', *REALTIME, '-p', 'status_period:=0.1'))

    def refused():
        return listener.rejected[-1][1]['joint_names'] if listener.rejected else 0
    assert spin_until(executor, lambda: refused() >= 10, 60), procs.log('controller')
    assert listener.got['/effort_controller/commands'] == []
    assert procs.alive('controller')
    assert "missing ['joint1']" in procs.log('controller'), procs.log('controller')


def test_the_suites_own_plant_runs_realtime_on_an_external_clock(ros):
    """
    Check that the suite's plant runs realtime on a /clock another node publishes.

    use_sim_time for every node: a realtime plant node steps on the /clock another node
    publishes (it publishes none itself), the controller's timers run on it too.
    """
    node, executor, procs = ros
    listener = Listener(node)
    clocks = []
    node.create_subscription(Clock, '/clock', clocks.append, 100)
    procs.start('clock', robot_command('--clock-only', '--clock-start', '700'))
    sim = ('-p', 'use_sim_time:=true')
    procs.start('plant', node_command('plant', *REALTIME, *sim))
    procs.start('controller', node_command('controller', *REALTIME, *sim))
    assert wait_exit(procs, executor, 'controller') == 0, procs.log('controller')
    assert wait_exit(procs, executor, 'plant', 30) == 0, procs.log('plant')
    assert 'does not publish' in procs.log('plant')
    assert 'stamped with the steps of the run' in procs.log('controller')
    rms = listener.late_rms()
    print(f'late RMS error {rms:.4f} rad')
    assert rms <= LATE_RMS, (rms, procs.log('controller'))
    assert clocks and all(c.clock.sec >= 700 for c in clocks)     # only the external clock
