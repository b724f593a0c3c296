"""
Where a study's runs execute: one ``concurrent.futures.Executor`` interface, two engines.

- :class:`LocalEngine`: a process pool on this machine (``--jobs N``, default one per CPU).
  Its workers ignore SIGINT: Ctrl-C is the study's to handle (it writes what is done).
- :class:`DaskEngine`: a Dask distributed cluster (``--scheduler tcp://HOST:PORT`` or
  ``--scheduler-file F``), through ``Client.get_executor()``. The same tasks: Dask re-runs the
  tasks of a worker that dies, so a killed worker loses no run.

Tasks are :func:`run_batch` calls over batches of runs (a Dask task costs about a millisecond
of scheduling; a run of the paper scenario a few). Every run carries its resolved scenario and
its seed, so no result depends on the engine, the worker count or the order.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
import os
import signal

from ...core.simulation import simulate

#: how long connecting to a scheduler may take before the study says it cannot be reached
CONNECT_TIMEOUT = '10s'


class EngineError(RuntimeError):
    """An engine cannot be started (a scheduler that cannot be reached, a bad --jobs)."""


def run_one(scenario: dict) -> tuple:
    """
    Return ``(status, error, metrics)`` of one run.

    ``ok``, ``diverged`` (metrics ``finite`` false) or ``error`` (the run raised: the
    message, no metrics).
    """
    try:
        metrics, _, _ = simulate(scenario, trace=False)
    except Exception as exc:        # a user's plant or basis may raise anything: a row says it
        return 'error', f'{type(exc).__name__}: {exc}', None
    return ('ok' if metrics['finite'] else 'diverged'), '', metrics


def run_batch(batch: list) -> list:
    """
    Run the task of every engine.

    ``[(run, scenario), ...] -> [(run, status, error, metrics)]``.
    """
    return [(run, *run_one(scenario)) for run, scenario in batch]


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalEngine:
    """A process pool of ``jobs`` workers (default: one per CPU this process may use)."""

    lost_errors = (BrokenProcessPool,)

    def __init__(self, jobs=None):
        if jobs is not None and jobs < 1:
            raise EngineError(f'--jobs: expected a number >= 1, got {jobs}')
        self.workers = jobs or len(os.sched_getaffinity(0)) or 1
        self.executor = None
        self.description = f'{self.workers} local process{"es" if self.workers > 1 else ""}'

    def start(self):
        self.executor = ProcessPoolExecutor(self.workers, initializer=_ignore_sigint)
        return self.executor

    def restart(self):
        """Make a new pool after a worker died (the old one is broken for good)."""
        self.stop(cancel=True)
        return self.start()

    def stop(self, cancel=False):
        executor, self.executor = self.executor, None
        if executor is None:
            return
        if cancel:
            # running batches are given up (resume does them): end their processes now
            processes = list(getattr(executor, '_processes', {}).values())
            executor.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                if process.is_alive():
                    process.terminate()
            for process in processes:
                process.join(5)
        else:
            executor.shutdown(wait=True)


class DaskEngine:
    """A Dask distributed cluster by its scheduler's address or scheduler file."""

    def __init__(self, address=None, scheduler_file=None):
        try:
            from distributed import Client
        except ImportError:
            raise EngineError('the Dask engine needs dask and distributed: '
                              'pip install dask distributed') from None
        from distributed.client import FutureCancelledError
        self.lost_errors = (FutureCancelledError,)
        where = address if address else f'the scheduler file {scheduler_file}'
        if scheduler_file is not None and not os.path.isfile(scheduler_file):
            raise EngineError(f'--scheduler-file {scheduler_file}: no such file')
        try:
            self.client = Client(address, scheduler_file=scheduler_file,
                                 timeout=CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise EngineError(f'cannot reach the Dask scheduler at {where}: '
                              f'{type(exc).__name__}: {exc}') from None
        info = self.client.scheduler_info()
        self.workers = max(1, sum(w.get('nthreads', 1) for w in info['workers'].values()))
        self.description = (f'Dask at {info.get("address", where)} '
                            f'({len(info["workers"])} workers, {self.workers} threads)')
        self.executor = None

    def start(self):
        # pure=False: two batches with equal arguments are still two tasks
        self.executor = self.client.get_executor(pure=False)
        return self.executor

    def restart(self):
        return self.executor

    def stop(self, cancel=False):
        executor, self.executor = self.executor, None
        if executor is not None:
            executor.shutdown(wait=not cancel)
        self.client.close()


def open_engine(jobs=None, scheduler=None, scheduler_file=None):
    """
    Open the engine the options ask for.

    Dask with an address or a scheduler file, else local.
    """
    if scheduler is not None or scheduler_file is not None:
        if jobs is not None:
            raise EngineError('--jobs is for the local engine; a Dask cluster has the workers '
                              'it was started with')
        if scheduler is not None and scheduler_file is not None:
            raise EngineError('give --scheduler or --scheduler-file, not both')
        return DaskEngine(scheduler, scheduler_file)
    return LocalEngine(jobs)
