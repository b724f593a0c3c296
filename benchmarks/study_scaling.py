"""
Benchmark the runs per second of one study, in process, with local jobs and with Dask.

Runs per second of one study (issue 18): a plain loop of its runs in this process, then the
study with --jobs 1, --jobs 2 and a Dask cluster of two single-threaded worker processes, with
Dask's default worker settings and with those docs/studies.md gives for studies.
Prints each rate's median and range over the repeats and the ratios the goals are stated in
(2 jobs >= 1.8x one job; Dask within 10 % of the local pool of the same size), each ratio taken
within a repeat (the engines run interleaved, so that a change in the machine's load hits all of
them), as its median and range. The time is the study's execution (first task out to last result
in, as the verb reports it); the summary's plots are not in it.

    python benchmarks/study_scaling.py            # the 200-run study (take figures on a quiet
                                                  # machine with at least two free cores)
    python benchmarks/study_scaling.py --short    # 40 runs, one repeat: checks that it works
"""
from __future__ import annotations

import argparse
import io
import os
from pathlib import Path
import statistics
import tempfile
import time
from unittest.mock import patch

from rl_attack_control.core.simulation import simulate
from rl_attack_control.orchestration.study.engines import DaskEngine, LocalEngine
from rl_attack_control.orchestration.study.runner import run_study
from rl_attack_control.orchestration.study.spec import load_study


def the_study(runs: int):
    """
    Load the study: the paper scenario, learner and H-infinity policy, a noisy sensor.

    Runs / 2 seeds each.
    """
    return load_study({
        'name': 'scaling', 'scenario': 'paper_manipulator',
        'grid': {'controller.law': ['synchronous', 'hinf']},
        'set': {'attack': [{'type': 'noise', 'link': 'sensor', 'amplitude': 0.05,
                            'start': 5.0}]},
        'seeds': runs // 2,
    })


def plain_loop(study) -> float:
    runs = list(study.runs())
    start = time.perf_counter()
    for run in runs:
        simulate(run.scenario, trace=False)
    return len(runs) / (time.perf_counter() - start)


def on_engine(study, engine) -> float:
    with tempfile.TemporaryDirectory() as folder:
        outcome = run_study(study, Path(folder), engine, stream=io.StringIO())
    assert outcome.ran == study.run_count and outcome.counts == {'ok': study.run_count}
    return outcome.ran / outcome.seconds


#: docs/studies.md, "Dask workers for studies": the worker's housekeeping, 5 to 100 times a
#: second by default (event-loop tick, memory monitor, system monitor, profiler), less often
STUDY_WORKER_SETTINGS = {
    'distributed.admin.tick.interval': '1s',
    'distributed.worker.memory.monitor-interval': '1s',
    'distributed.admin.system-monitor.interval': '2s',
    'distributed.worker.profile.enabled': False,
}


def as_environment(settings: dict) -> dict:
    """Return Dask config keys as the ``DASK_...`` environment variables that set them."""
    return {'DASK_' + key.upper().replace('.', '__').replace('-', '_'): str(value)
            for key, value in settings.items()}


def dask_rate(study, settings=None) -> float:
    """
    Run the study on a fresh local cluster with these Dask settings.

    The worker processes get them as environment variables (the nannies spawn them with this
    process's environment), the scheduler in this process as its Dask config.
    """
    import dask.config
    from distributed import LocalCluster
    settings = settings or {}
    with patch.dict(os.environ, as_environment(settings)), dask.config.set(settings), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster:
        return on_engine(study, DaskEngine(cluster.scheduler_address))


def spread(values) -> str:
    """Return ``median (min-max)`` of one figure's repeats."""
    return f'{statistics.median(values):8.2f} ({min(values):.2f}-{max(values):.2f})'


ENGINES = ('plain loop, one process', '--jobs 1', '--jobs 2', 'Dask, 2 workers',
           'Dask, study settings')


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--runs', type=int, default=200)
    parser.add_argument('--short', action='store_true', help='40 runs, one repeat')
    parser.add_argument('--repeats', type=int, default=3,
                        help='rounds of all four, interleaved (default 3)')
    args = parser.parse_args()
    runs, repeats = (40, 1) if args.short else (args.runs, args.repeats)
    study = the_study(runs)
    rates = {name: [] for name in ENGINES}
    for _ in range(repeats):
        rates[ENGINES[0]].append(plain_loop(study))
        rates[ENGINES[1]].append(on_engine(study, LocalEngine(1)))
        rates[ENGINES[2]].append(on_engine(study, LocalEngine(2)))
        rates[ENGINES[3]].append(dask_rate(study))
        rates[ENGINES[4]].append(dask_rate(study, STUDY_WORKER_SETTINGS))
    print(f'{study.run_count} runs of paper_manipulator (200 steps each), median (range) of '
          f'{repeats} round(s)')
    for name, values in rates.items():
        print(f'{name:26s} {spread(values)} runs/s')

    def ratios(a, b):
        return [x / y for x, y in zip(rates[a], rates[b])]

    print(f'{"--jobs 2 / --jobs 1":26s} {spread(ratios(ENGINES[2], ENGINES[1]))}  (goal >= 1.8)')
    print(f'{"Dask / --jobs 2":26s} {spread(ratios(ENGINES[3], ENGINES[2]))}  (goal >= 0.9)')
    print(f'{"Dask, study settings / -j 2":26s} {spread(ratios(ENGINES[4], ENGINES[2]))}'
          '  (goal >= 0.9)')
    print(f'{"--jobs 1 / plain loop":26s} {spread(ratios(ENGINES[1], ENGINES[0]))}')


if __name__ == '__main__':
    main()
