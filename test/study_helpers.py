"""
Helpers of test_study.py: a failing plant and the row comparison with simulate.

Helpers of test_study.py: a plant that fails at a chosen step (a study's run that raises),
and the comparison of a study's rows with ``simulate`` of their resolved scenarios.
"""
import math
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.orchestration.study.results import flatten

HERE = Path(__file__).resolve().parent


class FailingPlant:
    """X_dot = -x + u that raises on its ``after``-th evaluation of f (counted from its making)."""

    def __init__(self, after):
        self.after, self.calls = after, 0

    def f(self, x):
        self.calls += 1
        if self.calls > self.after:
            raise RuntimeError(f'the plant broke after {self.after} evaluations')
        return -np.asarray(x, dtype=float)

    def g(self, x):
        return np.ones((1, 1))

    def beta(self, x):
        return np.ones((1, 1))


def failing_plant(after=10 ** 9):
    return FailingPlant(after)


def environment():
    """Return the test process's environment with this folder importable (the failing plant)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(HERE), env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    return env


def study_command(*args):
    return [sys.executable, '-m', 'rl_attack_control.cli', 'study', *map(str, args)]


def run_study(*args, check=True):
    proc = subprocess.run(study_command(*args), capture_output=True, text=True,
                          env=environment(), timeout=900)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def table(folder):
    return pq.read_table(Path(folder) / 'results.parquet').to_pylist()


def same(a, b) -> bool:
    """Equal to the bit (NaN equals NaN; None equals None)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b and math.copysign(1, a) == math.copysign(1, b) or \
            (math.isnan(a) and math.isnan(b))
    return a == b and type(a) is type(b)


def expected_metrics(folder, row):
    """
    Return the flattened metrics of ``simulate`` of the row's resolved scenario.

    Flattened metrics of ``simulate`` (the full-trace path) of the row's resolved scenario,
    as the summary's command does it: the point's scenario file with ``--set seed=S``.
    """
    path = Path(folder) / 'scenarios' / f'point-{row["point"]:04d}.yaml'
    metrics, _, _ = simulate(load_scenario(path, [f'seed={row["seed"]}']))
    return flatten(metrics)


def assert_rows_equal_simulate(folder):
    rows = table(folder)
    assert rows, 'no rows'
    for row in rows:
        assert row['status'] == 'ok', row
        expected = expected_metrics(folder, row)
        for key, value in expected.items():
            assert key in row, (row['run'], key)
            assert same(row[key], float(value) if isinstance(value, float) else value), \
                (row['run'], key, row[key], value)
    return rows


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class DaskCluster:
    """
    ``dask scheduler`` and ``dask worker`` processes for a test.

    ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (no nanny: a worker is
    one process, which a test can kill).
    """

    def __init__(self, folder, workers=2):
        self.folder = Path(folder)
        self.scheduler_file = self.folder / 'scheduler.json'
        self.processes = {}
        bin_dir = Path(sys.executable).parent
        self.dask = str(bin_dir / 'dask')
        self.log = {}
        try:
            self._launch(workers)
        except BaseException:
            self.close()
            raise

    def _launch(self, workers):
        self._start('scheduler', [self.dask, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                                  '--no-dashboard', '--scheduler-file',
                                  str(self.scheduler_file)])
        deadline = time.monotonic() + 120
        while not self.scheduler_file.exists():
            assert self.processes['scheduler'].poll() is None, self.tail('scheduler')
            assert time.monotonic() < deadline, 'the scheduler wrote no scheduler file'
            time.sleep(0.05)
        for i in range(workers):
            self._start(f'worker{i}', [self.dask, 'worker', '--scheduler-file',
                                       str(self.scheduler_file), '--nthreads', '1',
                                       '--no-nanny', '--host', '127.0.0.1', '--no-dashboard',
                                       '--name', f'worker{i}'])
        self.client().wait_for_workers(workers, timeout=120)

    def _start(self, name, command):
        self.log[name] = open(self.folder / f'{name}.log', 'w')
        self.processes[name] = subprocess.Popen(command, stdout=self.log[name],
                                                stderr=subprocess.STDOUT, env=environment(),
                                                start_new_session=True)

    def client(self):
        from distributed import Client
        if not hasattr(self, '_client'):
            self._client = Client(scheduler_file=str(self.scheduler_file), timeout='60s',
                                  set_as_default=False)
        return self._client

    def worker_address(self, name):
        for address, info in self.client().scheduler_info()['workers'].items():
            if info.get('name') == name:
                return address
        return None

    def kill(self, name):
        self.processes[name].send_signal(signal.SIGKILL)
        self.processes[name].wait(30)

    def tail(self, name):
        return (self.folder / f'{name}.log').read_text()[-3000:]

    def close(self):
        if hasattr(self, '_client'):
            self._client.close()
        for name, process in reversed(list(self.processes.items())):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)      # dask's own clean shutdown
        for name, process in self.processes.items():
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(30)
            self.log[name].close()
