"""
Issue 5: `rl-attack-control run` when things go wrong.

- a node killed mid-run (SIGKILL to the controller): `run` names it and how it died, stops the
  others, the MCAP is still finished (summary, readable by McapRunReader and rosbags), non-zero;
- SIGTERM (and SIGINT, Ctrl-C) to `run` mid-run: the same clean stop, exit 128 + signal, no node
  process left behind, the MCAP has its summary;
- the plant stopping for safety (a diverging plant: non-finite state): named with exit code 5 and
  its last log lines, the recorded /diagnostics say why;
- a wrong scenario (gamma below the attenuation bound) or an unwritable --out: exit 2 naming the
  key or the path, before any process starts.
"""
import os
from pathlib import Path
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticStatus
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rl_attack_control.cli import main as cli_main
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.mcap.reader import McapRunReader
from rl_attack_control.orchestration import suite as suite_module
from rl_attack_control.protocol import messages, wire
from rosgraph_msgs.msg import Clock
from suite_helpers import cli, environment, rclpy_test_node, SCENARIOS
import yaml

SCENARIO = SCENARIOS / 'paper_manipulator.yaml'
# 50 000 lockstep steps: stopped long before the end (5000 took under 4 s once the loop got fast,
# which could be over before the test's own /clock subscriber was even matched)
LONG = ['timing.duration=5000']


def run_command(scenario, out, overrides=(), *extra):
    cmd = cli() + ['run', str(scenario), '--out', str(out), '--domain-id',
                   os.environ['ROS_DOMAIN_ID'], '--timeout', '120', *extra]
    for o in overrides:
        cmd += ['--set', o]
    return cmd


def children(pid):
    """Pids whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(')') + 2:].split()
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def cmdline(pid):
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
    except OSError:
        return ''


def alive(pid):
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


@pytest.fixture
def clock():
    """Spin ``until_step(k)``: wait until /clock of the run's domain reaches step k."""
    with rclpy_test_node('failure_test') as (node, executor, _):
        latest = {'k': -1}
        node.create_subscription(Clock, '/clock', lambda m: latest.__setitem__(
            'k', round((m.clock.sec * 10 ** 9 + m.clock.nanosec) / 1e8)),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

        def until_step(k, proc, timeout=60):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and proc.poll() is None:
                executor.spin_once(timeout_sec=0.02)
                if latest['k'] >= k:
                    return latest['k']
            raise AssertionError(f'the run did not reach step {k} (at {latest["k"]}); '
                                 f'exit {proc.poll()}')

        yield until_step


def suite_pids(run_pid, names=('plant', 'controller', 'recorder')):
    """Node name -> pid, among ``run``'s children (waits until they exist)."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        pids = {}
        for pid in children(run_pid):
            line = cmdline(pid)
            for name in names:
                if f'bin/{name} ' in line or f'nodes.{name} ' in line:
                    pids[name] = pid
        if set(pids) == set(names):
            return pids
        time.sleep(0.05)
    raise AssertionError(f'node processes of run {run_pid} not found: {pids}')


def check_mcap(out, complete):
    with McapRunReader(out) as reader:
        assert reader.has_summary
        counts = reader.message_counts()
        record = reader.metadata()['recorder']
    assert counts[wire.JOINT_STATES] >= 10 and counts[wire.WEIGHTS] >= 10
    assert record['complete'] == ('true' if complete else 'false')
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == wire.JOINT_STATES]
        first = next(reader.messages(connections=conns))
        assert list(reader.deserialize(first[2], first[0].msgtype).name) == ['joint1']
    return counts


def interrupted_run(tmp_path, clock, out, interrupt):
    """
    Start a long run and interrupt it once it reached step 30.

    A long run to ``out``, interrupted by ``interrupt(proc, pids)`` once it reached step 30;
    returns (proc, stdout, stderr, the nodes' pids) after it ended.
    """
    proc = subprocess.Popen(run_command(SCENARIO, out, LONG), cwd=tmp_path, env=environment(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pids = suite_pids(proc.pid)
        clock(30, proc)
        interrupt(proc, pids)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, stdout, stderr, pids


def test_a_node_killed_mid_run_is_named_and_the_mcap_is_finished(tmp_path, clock):
    out = tmp_path / 'killed.mcap'
    proc, stdout, stderr, pids = interrupted_run(
        tmp_path, clock, out, lambda proc, pids: os.kill(pids['controller'], signal.SIGKILL))
    assert proc.returncode == 1, stderr
    assert 'controller killed by SIGKILL (exit code -9)' in stderr
    assert 'controller: killed by SIGKILL' in stderr and 'last log lines' in stderr
    assert 'incomplete run; with its summary' in stdout
    assert not any(alive(p) for p in pids.values()), 'a node outlived run'
    counts = check_mcap(out, complete=False)
    assert counts[wire.JOINT_STATES] < 50001, counts


def logged_states(path):
    """
    Map step to true state for every /joint_states the MCAP holds so far.

    step -> true state of every /joint_states the MCAP at ``path`` holds so far (our reader
    scans a file without summary up to its last complete record).
    """
    states = {}
    with McapRunReader(path) as reader:
        for rec in reader.iter_messages([wire.JOINT_STATES]):
            step, x, _ = messages.parse_joint_state(rec.msg, ['joint1'], 2, 0.1)
            states[step] = x
    return states


def test_the_recorder_killed_mid_run_leaves_every_completed_chunk_readable(tmp_path):
    """
    Check that a recorder killed mid-run leaves every completed chunk readable.

    SIGKILL to the recorder node itself (no chance to close its file) once its MCAP holds
    2000 states: the file has no summary, and every chunk it completed reads back, with our
    reader and with mcap's, as consecutive steps from 0 that are simulate's states bit for bit;
    `run` names the recorder and fails.
    """
    out = tmp_path / 'killed_recorder.mcap'
    proc = subprocess.Popen(run_command(SCENARIO, out, LONG), cwd=tmp_path, env=environment(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pids = suite_pids(proc.pid)
        seen = 0
        deadline = time.monotonic() + 90
        while seen < 2000 and proc.poll() is None and time.monotonic() < deadline:
            try:
                seen = len(logged_states(out)) if out.exists() else 0
            except Exception:            # read while the recorder writes: try again
                seen = 0
            time.sleep(0.1)
        assert seen >= 2000 and proc.poll() is None, (seen, proc.poll())
        os.kill(pids['recorder'], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr
    assert 'recorder killed by SIGKILL' in stderr, stderr
    with McapRunReader(out) as reader:
        assert not reader.has_summary
    states = logged_states(out)
    assert len(states) >= seen and sorted(states) == list(range(len(states)))
    _, trace, _ = simulate(load_scenario(SCENARIO, LONG))
    got = np.array([states[k] for k in range(len(states))])
    assert np.array_equal(got, np.array(trace.state[:len(states)]))
    count = 0
    with open(out, 'rb') as f:
        try:
            for _schema, channel, _message in NonSeekingReader(f).iter_messages(
                    log_time_order=False):
                count += channel.topic == wire.JOINT_STATES
        except EndOfFile:
            pass
    assert count == len(states)


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_a_signal_to_run_stops_everything_cleanly(tmp_path, clock, sig):
    out = tmp_path / 'stopped.mcap'
    proc, stdout, stderr, pids = interrupted_run(tmp_path, clock, out,
                                                 lambda proc, pids: proc.send_signal(sig))
    assert proc.returncode == 128 + sig, stderr
    assert f'stopped by {signal.Signals(sig).name}' in stderr
    assert not any(alive(p) for p in pids.values()), 'a node outlived run'
    counts = check_mcap(out, complete=False)
    assert counts[wire.JOINT_STATES] < 50001, counts


def test_ctrl_c_while_the_metrics_are_computed_says_where_the_complete_log_is(
        tmp_path, capsys, monkeypatch):
    """
    Check that Ctrl-C while the metrics are computed says where the complete log is.

    After the nodes are done `run` reads the log for its metrics (seconds, for a long run);
    Ctrl-C then printed a 40-line KeyboardInterrupt traceback and left the node-log folder.
    `run` runs in this process so that the SIGINT arrives exactly when the metrics start: the
    function that computes them sends it to this process before doing its work (a signal from
    outside could come too early, while the nodes run, or after the metrics on a fast machine).
    """
    computing = []
    real = suite_module.metrics_from_mcap

    def signalled_then_real(*args, **kwargs):
        computing.append(args[0])
        os.kill(os.getpid(), signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(suite_module, 'metrics_from_mcap', signalled_then_real)
    out = tmp_path / 'late.mcap'
    capsys.readouterr()
    rc = cli_main.main(['run', str(SCENARIO), '--out', str(out), '--domain-id',
                        os.environ['ROS_DOMAIN_ID'], '--timeout', '120'])
    _, stderr = capsys.readouterr()
    assert computing == [out], 'run never started computing its metrics'
    assert rc == 130 and 'Traceback' not in stderr, stderr
    assert f'interrupted by SIGINT while computing the metrics; the run is complete in {out}' \
        in stderr
    check_mcap(out, complete=True)


def test_nodes_do_not_outlive_a_killed_run(tmp_path, clock):
    """
    Check that the nodes do not outlive a `run` killed with SIGKILL.

    SIGKILL to `run` itself (no chance to clean up): every node gets SIGTERM from the kernel
    (PR_SET_PDEATHSIG) and shuts down cleanly; the recorder still closes the MCAP.
    """
    out = tmp_path / 'orphan.mcap'
    proc = subprocess.Popen(run_command(SCENARIO, out, LONG), cwd=tmp_path, env=environment(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pids = suite_pids(proc.pid)
    clock(30, proc)
    # the domain stays claimed until the last node is gone, not only while run lives: every
    # node holds the lock file open (api/run.py claim_domain)
    from rl_attack_control.orchestration.domains import claim_domain, domain_lock_path
    lock = str(domain_lock_path(int(os.environ['ROS_DOMAIN_ID'])))
    for name, pid in pids.items():
        fds = Path(f'/proc/{pid}/fd')
        assert lock in {os.path.realpath(fd) for fd in fds.iterdir()}, name
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(alive(p) for p in pids.values()):
        time.sleep(0.1)
    assert not any(alive(p) for p in pids.values()), {
        n: cmdline(p) for n, p in pids.items() if alive(p)}
    check_mcap(out, complete=False)
    _, fd = claim_domain(int(os.environ['ROS_DOMAIN_ID']))       # free again
    os.close(fd)


def test_the_plant_stopping_for_safety_fails_the_run_with_its_reason(tmp_path):
    """
    Check that the plant stopping for safety fails the run with its reason.

    x_dot = 500 x: the state overflows to inf within a few steps; the plant stops (exit 5)
    instead of integrating infinities, the controller never commands a non-finite effort.
    """
    scenario = {'name': 'diverging', 'plant': {'type': 'linear', 'A': [[500.0]], 'B': [[0.0]],
                                               'beta': [[0.0]], 'x0': [1.0]},
                'reference': {'type': 'zero'},
                'controller': {'basis': {'type': 'quadratic'}, 'probing': {'amplitude': 0.0}},
                'timing': {'period': 0.1, 'duration': 5.0, 'substeps': 4}}
    path = tmp_path / 'diverging.yaml'
    path.write_text(yaml.safe_dump(scenario))
    out = tmp_path / 'diverging.mcap'
    proc = subprocess.run(run_command(path, out), cwd=tmp_path, env=environment(),
                          capture_output=True, text=True, timeout=150)
    assert proc.returncode == 1, proc.stderr
    assert 'plant exit code 5' in proc.stderr
    assert 'stopping the run at step' in proc.stderr and 'non-finite' in proc.stderr
    from rl_attack_control.io.mcap.reader import read_messages
    errors = [s for rec in read_messages(out, ['/diagnostics']) for s in rec.msg.status
              if s.level == DiagnosticStatus.ERROR]
    assert any('plant' in s.name and 'non-finite' in s.message for s in errors), errors
    with McapRunReader(out) as reader:
        assert reader.has_summary
    # the non-finite state is never published; the plant's last /plant/timing says where it
    # stopped, so the log's metrics are not those of a run that went well
    from rl_attack_control.analysis.metrics import metrics_from_mcap
    metrics = metrics_from_mcap(out)
    assert metrics['finite'] is False
    step = metrics['incomplete']['steps_logged']
    assert metrics['incomplete']['reason'] == \
        f'the plant state became non-finite at step {step} (t = {step * 0.1:g} s)'


def test_gamma_below_the_bound_and_an_unwritable_out_exit_2_before_anything_runs(tmp_path):
    proc = subprocess.run(run_command(SCENARIO, tmp_path / 'x.mcap', ['controller.gamma=2.5']),
                          cwd=tmp_path, env=environment(), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'controller.gamma' in proc.stderr and 'gamma* = 3' in proc.stderr
    assert 'ROS_DOMAIN_ID' not in proc.stderr                       # nothing was started
    bad = '/proc/rl_attack_control/run.mcap'
    proc = subprocess.run(run_command(SCENARIO, bad), cwd=tmp_path, env=environment(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and bad in proc.stderr, proc.stderr
    proc = subprocess.run(run_command(SCENARIO, tmp_path), cwd=tmp_path, env=environment(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'is a directory' in proc.stderr, proc.stderr
    # found before the run, not after it (the node logs gone), and said without [Errno N]
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    for extra, said in ((['--metrics', f'{a_file}/m.json'], f'--metrics {a_file}/m.json: cannot '
                         f'create the directory {a_file}: File exists'),
                        (['--metrics', '/proc/m.json'], '--metrics /proc/m.json: '),
                        (['--out', '/dev/null'], '--out /dev/null: not a regular file')):
        cmd = run_command(SCENARIO, tmp_path / 'y.mcap') + extra
        proc = subprocess.run(cmd, cwd=tmp_path, env=environment(), capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 2 and said in proc.stderr, proc.stderr
        assert 'ROS_DOMAIN_ID' not in proc.stderr and '[Errno' not in proc.stderr
    for extra in (['--timeout', '0'], ['--timeout', 'nan'], ['--observers', '-5']):
        proc = subprocess.run(run_command(SCENARIO, tmp_path / 'y.mcap') + extra, cwd=tmp_path,
                              env=environment(), capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and f'argument {extra[0]}' in proc.stderr, proc.stderr
