"""
A study's results, SPEC §7: one tidy row per run, written as parquet and CSV.

One tidy row per run, kept as the runs finish and written as ``results.parquet`` (pyarrow)
and ``results.csv``.

Every finished run is appended to ``runs.jsonl`` in the output folder at once (one JSON line:
run, point, seed, status, error, scenario_hash, metrics; floats as Python writes them, which
read back to the same bits). That journal is what a resumed study reads: a run is done when it
holds a line with the run's index and scenario hash (the last such line counts); lines of other
scenarios (the base scenario or the study changed) are not results of this study and are
dropped. The tables are written from it, in run order.

Columns: ``run``, ``point``, ``seed``, one per grid/zip key (scalars as they are, lists and
mappings as compact YAML text), ``status``, ``error``, ``scenario_hash``, then every metric
flattened with dots and indices (``rms_error_late.0``, ``weights_final.critic.3``, ...) in the
order the metrics give them.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .spec import compact

JOURNAL = 'runs.jsonl'
FIXED_COLUMNS = ('run', 'point', 'seed')
RUN_COLUMNS = ('status', 'error', 'scenario_hash')


def flatten(metrics, prefix='') -> dict:
    """SPEC §4 metrics as one level: nested keys joined with dots, list items by index."""
    out = {}
    if isinstance(metrics, dict):
        for key, value in metrics.items():
            out.update(flatten(value, f'{prefix}{key}.'))
    elif isinstance(metrics, list):
        for index, value in enumerate(metrics):
            out.update(flatten(value, f'{prefix}{index}.'))
    else:
        out[prefix[:-1]] = metrics
    return out


class Journal:
    """The append-only record of finished runs (module docstring)."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / JOURNAL
        self.records = {}           # run -> record

    def load(self, runs) -> int:
        """
        Read the journal and keep the records of ``runs``; return how many of them are done.

        Records of ``runs``: index and hash both matching. A torn last line (the study was
        killed while writing it) is ignored.
        """
        wanted = {run.run: run.scenario_hash for run in runs}
        self.records = {}
        if not self.path.exists():
            return 0
        with self.path.open(encoding='utf-8') as handle:
            for line in handle:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if wanted.get(record.get('run')) == record.get('scenario_hash'):
                    self.records[record['run']] = record
        return len(self.records)

    def rewrite(self):
        """Keep only this study's records (a resume that dropped stale ones)."""
        temporary = self.path.with_suffix('.tmp')
        with temporary.open('w', encoding='utf-8') as handle:
            for run in sorted(self.records):
                handle.write(json.dumps(self.records[run]) + '\n')
        os.replace(temporary, self.path)

    def open(self):  # noqa: A003 public Journal method; renaming changes its API
        self._handle = self.path.open('a', encoding='utf-8')

    def add(self, run, status, error, metrics):
        record = {'run': run.run, 'point': run.point, 'seed': run.seed, 'status': status,
                  'error': error, 'scenario_hash': run.scenario_hash, 'metrics': metrics}
        self.records[run.run] = record
        self._handle.write(json.dumps(record) + '\n')
        self._handle.flush()

    def close(self):
        handle = getattr(self, '_handle', None)
        if handle is not None:
            handle.close()
            self._handle = None


def rows(study, records: dict) -> tuple:
    """``(columns, rows)`` of the results table (module docstring), rows in run order."""
    points = {point.index: point for point in study.points}
    metric_columns = {}
    table = []
    for run in sorted(records):
        record = records[run]
        row = {'run': record['run'], 'point': record['point'], 'seed': record['seed']}
        for key, value in points[record['point']].values.items():
            row[key] = compact(value) if isinstance(value, (list, dict)) else value
        row.update(status=record['status'], error=record['error'],
                   scenario_hash=record['scenario_hash'])
        flat = flatten(record['metrics']) if record['metrics'] is not None else {}
        for key in flat:
            metric_columns.setdefault(key, None)
        row.update(flat)
        table.append(row)
    columns = list(FIXED_COLUMNS) + study.keys + list(RUN_COLUMNS) + \
        [key for key in metric_columns if key not in study.keys]
    return columns, table


def _arrow_type(values):
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _as_text(value):
    if value is None or isinstance(value, str):
        return value
    return compact(value) if isinstance(value, (list, dict)) else repr(value)


def write_tables(folder: Path, columns: list, table: list):
    """
    Write ``results.parquet`` and ``results.csv``.

    Written to temporary files, then renamed: an interrupted write leaves the previous tables.
    """
    arrays = {}
    for column in columns:
        values = [row.get(column) for row in table]
        kind = _arrow_type(values)
        if kind == pa.string():
            values = [_as_text(v) for v in values]
        elif kind == pa.float64():
            values = [None if v is None else float(v) for v in values]
        arrays[column] = pa.array(values, type=kind)
    parquet_path, csv_path = Path(folder) / 'results.parquet', Path(folder) / 'results.csv'
    pq.write_table(pa.table(arrays), parquet_path.with_suffix('.tmp'))
    os.replace(parquet_path.with_suffix('.tmp'), parquet_path)
    with csv_path.with_suffix('.tmp').open('w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in table:
            writer.writerow([_csv_cell(row.get(column)) for column in columns])
    os.replace(csv_path.with_suffix('.tmp'), csv_path)


def _csv_cell(value):
    """Floats by repr (they read back to the same bits), None empty, bools lower case."""
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, dict)):
        return compact(value)
    return value
