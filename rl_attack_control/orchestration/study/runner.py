"""
Running a study: its folder, the batches on an engine, the faults, the outputs (SPEC §7).

The folder gets ``study.yaml`` (the resolved study) and ``scenarios/point-NNNN.yaml`` (each
point's resolved scenario, which ``simulate ... --set seed=S`` reproduces a run from) first;
then the runs the journal does not hold yet go out in batches. Each finished batch is in the
journal at once (:class:`~.results.Journal`), so an interrupted or killed study loses at most
the batches that were running, and a second call does only what is missing.

Faults: a run that raises or diverges is a row (``error`` / ``diverged``); a task whose worker
died is submitted again (a local pool is rebuilt; Dask re-runs it itself), up to
:data:`ATTEMPTS` times, after which its runs are ``error`` rows saying so; SIGINT or SIGTERM
stops the engine, writes what is done and returns 128 + the signal.
"""
from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass
from pathlib import Path
import signal
import sys
import time

import yaml

from .engines import run_batch
from .results import Journal, rows, write_tables
from .summary import summarise
from ..progress import Progress
from ..signals import Interrupted, signals_interrupt

#: submissions of one batch before its runs are rows saying their worker kept dying
ATTEMPTS = 3
#: runs per batch at most (a batch is the unit of loss when a worker dies, and of progress)
MAX_BATCH = 50


@dataclass
class Outcome:
    folder: Path
    done: int
    total: int
    counts: dict                # status -> runs
    interrupted: int | None     # the signal that stopped the study, else None
    ran: int = 0                # runs done by this call
    seconds: float = 0.0        # wall clock from the first task out to the last result in


def default_folder(study) -> Path:
    return Path('runs') / f'study-{study.name}'


def batch_size(missing: int, workers: int) -> int:
    """About eight batches per worker (so that the last ones balance), at most MAX_BATCH."""
    return max(1, min(MAX_BATCH, missing // (8 * max(1, workers))))


def prepare_folder(study, folder: Path):
    """``study.yaml`` and ``scenarios/point-NNNN.yaml`` (module docstring)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / 'study.yaml').write_text(yaml.safe_dump(study.resolved(), sort_keys=False),
                                       encoding='utf-8')
    scenarios = folder / 'scenarios'
    scenarios.mkdir(exist_ok=True)
    for point in study.points:
        text = yaml.safe_dump(point.scenario, sort_keys=False)
        path = scenarios / f'point-{point.index:04d}.yaml'
        if not path.exists() or path.read_text(encoding='utf-8') != text:
            path.write_text(text, encoding='utf-8')


def write_outputs(study, journal: Journal, folder: Path):
    columns, table = rows(study, journal.records)
    write_tables(folder, columns, table)
    if journal.records:
        summarise(study, journal.records, folder)


def run_study(study, folder: Path, engine, *, batch=None, stream=None) -> Outcome:
    """
    Do the runs of ``study`` that ``folder`` does not hold yet and write the results.

    The runs go on ``engine`` (started here, stopped before returning); then the results and
    the summary are written.
    """
    stream = sys.stderr if stream is None else stream
    folder = Path(folder)
    prepare_folder(study, folder)
    runs = list(study.runs())
    journal = Journal(folder)
    journal.load(runs)
    journal.rewrite()
    missing = [run for run in runs if run.run not in journal.records]
    total, done_before = len(runs), len(runs) - len(missing)
    print(f'study {study.name}: {len(missing)} of {total} runs to do ({len(study.points)} '
          f'points x {len(study.seeds)} seeds) on {engine.description}; results in {folder}',
          file=stream)
    interrupted, finished, seconds = None, False, 0.0
    journal.open()
    try:
        if missing:
            size = batch or batch_size(len(missing), engine.workers)
            batches = [missing[i:i + size] for i in range(0, len(missing), size)]
            with Progress(total, 'run', study.name, initial=done_before, stream=stream) as bar:
                started = time.monotonic()
                try:
                    with signals_interrupt():
                        _execute(engine, batches, journal, bar)
                except Interrupted as stop:
                    interrupted = stop.signum
                seconds = time.monotonic() - started
        finished = interrupted is None
    finally:
        journal.close()
        # given up (a signal, an error of ours): the running batches are not waited for
        engine.stop(cancel=not finished)
    # a second signal while the outputs are written would leave them half done: ignored
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        write_outputs(study, journal, folder)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    counts = {}
    for record in journal.records.values():
        counts[record['status']] = counts.get(record['status'], 0) + 1
    return Outcome(folder, len(journal.records), total, counts, interrupted,
                   len(journal.records) - done_before, seconds)


def _execute(engine, batches, journal, bar):
    executor = engine.start()
    attempts = {}                       # batch index -> submissions so far
    pending = {}                        # future -> batch index

    def submit(index):
        attempts[index] = attempts.get(index, 0) + 1
        payload = [(run.run, run.scenario) for run in batches[index]]
        pending[executor.submit(run_batch, payload)] = index

    for index in range(len(batches)):
        submit(index)
    by_run = {run.run: run for batch in batches for run in batch}
    while pending:
        finished, _ = wait(list(pending), return_when=FIRST_COMPLETED)
        lost = []
        for future in finished:
            index = pending.pop(future)
            try:
                results = future.result()
            except engine.lost_errors:
                lost.append(index)
                continue
            except Exception as exc:    # the engine could not run the task at all
                message = f'the task failed: {type(exc).__name__}: {exc}'
                results = [(run.run, 'error', message, None) for run in batches[index]]
            for run_index, status, error, metrics in results:
                journal.add(by_run[run_index], status, error, metrics)
            bar.update_to(len(journal.records))
        if lost:
            # a dead local worker breaks the whole pool: every task still out is lost with it
            lost += list(pending.values())
            pending.clear()
            executor = engine.restart()
            for index in sorted(set(lost)):
                if attempts[index] < ATTEMPTS:
                    submit(index)
                else:
                    for run in batches[index]:
                        journal.add(run, 'error', f'its worker died {ATTEMPTS} times', None)
                    bar.update_to(len(journal.records))
