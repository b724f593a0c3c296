"""
Helpers of the node-suite tests: start node processes, talk to them from an rclpy test node.

Every process gets the test session's ROS_DOMAIN_ID (set by conftest.py) and localhost-only
discovery; processes are stopped by their own pid (SIGINT, then SIGKILL).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
import pty
import signal
import struct
import subprocess
import sys
import termios
import time

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / 'config' / 'scenarios'


def node_command(name, *ros_args):
    script = Path(sys.executable).parent / name
    exe = ([str(script)] if script.is_file()
           else [sys.executable, '-m', f'rl_attack_control.nodes.{name}'])
    return exe + ['--ros-args', *ros_args]


def environment():
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = '[{severity}] [{name}]: {message}'
    return env


class Processes:
    """Started node processes, stopped (by pid) at the end of a test."""

    def __init__(self, tmp_path):
        self.tmp_path = Path(tmp_path)
        self.procs = {}

    def start(self, label, cmd, cwd=REPO):
        log = open(self.tmp_path / f'{label}.log', 'wb')
        proc = subprocess.Popen(cmd, cwd=cwd, env=environment(), stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        self.procs[label] = (proc, log)
        return proc

    def log(self, label):
        return (self.tmp_path / f'{label}.log').read_text(errors='replace')

    def wait(self, label, timeout):
        proc, _ = self.procs[label]
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f'{label} still running after {timeout} s; log:\n{self.log(label)}')

    def alive(self, label):
        return self.procs[label][0].poll() is None

    def stop_all(self):
        for proc, _ in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 5.0
        for proc, log in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()


@contextlib.contextmanager
def rclpy_test_node(name, procs_dir=None):
    """
    Yield a test node in an rclpy context of its own.

    (node, executor, processes): a test node in an rclpy context of its own, spun by a
    SingleThreadedExecutor, and (with ``procs_dir``) a process group stopped afterwards, else
    None. Everything is shut down on exit. (Its writers have the suite's Fast DDS profile:
    conftest.py.)
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    procs = Processes(procs_dir) if procs_dir is not None else None
    try:
        yield node, executor, procs
    finally:
        if procs is not None:
            procs.stop_all()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor, predicate, timeout, step=0.02):
    """Spin ``executor`` until ``predicate()`` is true; returns whether it became true."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return bool(predicate())


def assert_metrics_equal(got, expected):
    """Every key ``simulate`` writes is in ``got`` with the same value, to 1e-9."""
    import numpy as np
    import pytest

    for key, value in expected.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=0, abs=1e-9), key
        elif key == 'weights_final':
            for name in value:
                np.testing.assert_allclose(got[key][name], value[name], rtol=0, atol=1e-9,
                                           err_msg=name)
        elif isinstance(value, list):
            np.testing.assert_allclose(got[key], value, rtol=0, atol=1e-9, err_msg=key)
        else:
            assert got[key] == value, key


def assert_metrics_identical(got, expected, path='metrics'):
    """
    Assert that ``got`` has every key ``simulate`` writes, bit for bit.

    Every key ``simulate`` writes is in ``got`` with the same value, bit for bit: floats
    compared with ``==`` (JSON keeps a float64 exactly), lists and blocks key by key.
    """
    if isinstance(expected, dict):
        for key, value in expected.items():
            assert key in got, f'{path}.{key} missing'
            assert_metrics_identical(got[key], value, f'{path}.{key}')
    elif isinstance(expected, (list, tuple)):
        assert isinstance(got, (list, tuple)) and len(got) == len(expected), (path, got, expected)
        for i, (a, b) in enumerate(zip(got, expected)):
            assert_metrics_identical(a, b, f'{path}[{i}]')
    else:
        assert type(got) is type(expected) or {type(got), type(expected)} <= {int, float}, \
            (path, got, expected)
        assert got == expected, f'{path}: {got!r} != {expected!r}'


def cli():
    """
    Return the ``rl-attack-control`` command of this venv.

    Or ``python -m`` when not installed.
    """
    script = Path(sys.executable).parent / 'rl-attack-control'
    return [str(script)] if script.is_file() else [sys.executable, '-m', 'rl_attack_control.cli']


def run_cli(*args, cwd=None, timeout=120):
    """Run ``rl-attack-control ARGS`` in the test environment; asserts exit 0."""
    proc = subprocess.run(cli() + [str(a) for a in args], cwd=cwd, env=environment(),
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f'{args}\n{proc.stdout}\n{proc.stderr}'
    return proc


def stderr_on_a_terminal(command, env=None, timeout=120):
    """Return the stderr of ``command`` as a 120-column terminal shows it; asserts exit 0."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack('HHHH', 30, 120, 0, 0))
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=slave, env=env)
    os.close(slave)
    output = b''
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:          # the terminal's other side closed: the command has exited
            break
        if not chunk:
            break
        output += chunk
    assert proc.wait(timeout) == 0
    os.close(master)
    return output.decode(errors='replace')


def child_pid(parent, node):
    """
    Return the pid of the ``node`` process that ``run`` started, or None.

    The pid of the ``node`` process (plant, controller, recorder, ...) that ``run`` (pid
    ``parent``) started, or None: found by its executable or params file name.
    """
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            cmdline = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        name = node.encode()
        if int(stat.rsplit(')', 1)[1].split()[1]) == parent and any(
                part.endswith(b'/' + name) or part.endswith(b'nodes.' + name)
                or part.endswith(name + b'.yaml') for part in cmdline):
            return int(entry.name)
    return None


def copy_log(source, path, data=lambda rec: [rec.data], type_of=lambda topic, type_name: type_name,
             metadata=None):
    """
    Copy the MCAP ``source`` to ``path`` with messages, types and metadata replaced.

    Copy the MCAP ``source`` to ``path``: each message's bytes replaced by the list
    ``data(rec)``, each topic's channel given the type ``type_of(topic, type)``, and the
    metadata records in ``metadata`` replacing the source's of the same name.
    """
    from rl_attack_control.io.mcap.reader import read_metadata, read_raw
    from rl_attack_control.io.mcap.writer import McapRunWriter
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}
    meta.update(metadata or {})
    with McapRunWriter(path, metadata=meta) as w:
        for rec in read_raw(source, log_time_order=False):
            w.add_topic(rec.topic, type_of(rec.topic, rec.type_name))
            for raw in data(rec):
                w.write(rec.topic, raw, rec.log_time_ns, rec.publish_time_ns)
