"""
Integration tests of rl-attack-control study (SPEC §7).

rl-attack-control study (SPEC §7): rows equal simulate to the bit on every engine, resume,
faults, and the errors that stop a study before it runs.
"""
import csv
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from study_helpers import (assert_rows_equal_simulate, DaskCluster, environment, free_port,
                           run_study, same, study_command, table)
from suite_helpers import stderr_on_a_terminal
import yaml

SMALL = {
    'name': 'small',
    'scenario': 'paper_manipulator',
    'set': {'timing.duration': 2.0},
    'grid': {'controller.law': ['synchronous', 'hinf'],
             'attack': [[], [{'type': 'noise', 'link': 'sensor', 'amplitude': 0.05,
                              'start': 0.5}]]},
    'seeds': 2,
}


def write(tmp_path, study, name='study.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


@pytest.fixture(scope='module')
def local_one(tmp_path_factory):
    """Run the small study with --jobs 1: the reference the other engines must equal."""
    tmp = tmp_path_factory.mktemp('local1')
    out = tmp / 'out'
    proc = run_study(write(tmp, SMALL), '--out', out, '--jobs', 1)
    return out, proc


def test_every_row_equals_simulate_with_one_job(local_one):
    out, proc = local_one
    rows = assert_rows_equal_simulate(out)
    assert [r['run'] for r in rows] == list(range(8))
    assert [(r['point'], r['seed']) for r in rows] == [(p, s) for p in range(4) for s in (0, 1)]
    assert {r['controller.law'] for r in rows} == {'synchronous', 'hinf'}
    assert rows[2]['attack'] == '[{type: noise, link: sensor, amplitude: 0.05, start: 0.5}]'
    assert rows[0]['attack'] == '[]'
    # the noise attack's runs differ by seed; the clean ones do not
    assert rows[2]['cost'] != rows[3]['cost'] and rows[0]['cost'] == rows[1]['cost']
    assert '%|' not in proc.stderr             # no progress bar off a terminal


def test_columns_are_the_specs_in_order(local_one):
    out, _ = local_one
    with open(out / 'results.csv', newline='') as handle:
        header = next(csv.reader(handle))
    assert header[:8] == ['run', 'point', 'seed', 'controller.law', 'attack', 'status', 'error',
                          'scenario_hash']
    for name in ('rms_error_late.0', 'rms_error_late.1', 'cost', 'weights_converged_at',
                 'finite', 'weights_final.critic.0', 'max_abs_error_late.1', 'steps'):
        assert name in header


def test_csv_holds_the_same_numbers_as_parquet(local_one):
    out, _ = local_one
    parquet = table(out)
    with open(out / 'results.csv', newline='') as handle:
        rows = list(csv.DictReader(handle))
    for got, want in zip(rows, parquet):
        for key in ('cost', 'rms_error_late.0', 'weights_final.actor.11'):
            if want[key] is None:
                assert got[key] == ''
            else:
                assert same(float(got[key]), want[key])


def test_summary_has_every_point_with_its_reproducing_command(local_one):
    out, _ = local_one
    text = (out / 'summary.md').read_text()
    for point in range(4):
        assert f'point-{point:04d}.yaml --set seed=0' in text
    assert '95 % CI' in text and (out / 'summary.html').exists()
    assert (out / 'plots' / 'heat_map.png').exists()
    resolved = yaml.safe_load((out / 'study.yaml').read_text())
    assert resolved['seeds'] == [0, 1] and resolved['runs'] == 8


def test_the_summarys_command_reproduces_its_run(local_one, tmp_path):
    out, _ = local_one
    command = [line for line in (out / 'summary.md').read_text().splitlines()
               if '| 3 |' in line][0].split('`')[1].split()
    assert command[0] == 'rl-attack-control', command
    # the command as printed, run from this interpreter's environment (a user's activated venv)
    command[0] = str(Path(sys.executable).parent / 'rl-attack-control')
    metrics = tmp_path / 'm.json'
    subprocess.run(command + ['--metrics', str(metrics)], check=True, env=environment(),
                   capture_output=True)
    got = json.loads(metrics.read_text())
    row = table(out)[6]
    assert row['point'] == 3 and same(row['cost'], got['cost'])
    assert same(row['rms_error_late.0'], got['rms_error_late'][0])


def test_two_jobs_give_the_same_rows(local_one, tmp_path):
    reference, _ = local_one
    out = tmp_path / 'out'
    run_study(write(tmp_path, SMALL), '--out', out, '--jobs', 2, '--batch', 1)
    assert_equal_tables(table(out), table(reference))


def assert_equal_tables(got, want):
    assert len(got) == len(want)
    for a, b in zip(got, want):
        assert a.keys() == b.keys()
        for key in a:
            assert same(a[key], b[key]), (a['run'], key, a[key], b[key])


@pytest.fixture
def cluster(tmp_path):
    folder = tmp_path / 'dask'
    folder.mkdir()
    dask_cluster = DaskCluster(folder, workers=2)
    try:
        yield dask_cluster
    finally:
        dask_cluster.close()


def test_a_dask_cluster_gives_the_same_rows(local_one, cluster, tmp_path):
    reference, _ = local_one
    out = tmp_path / 'out'
    proc = run_study(write(tmp_path, SMALL), '--out', out, '--scheduler-file',
                     cluster.scheduler_file, '--batch', 1)
    assert 'Dask' in proc.stderr
    assert_equal_tables(table(out), table(reference))


def test_a_worker_killed_mid_study_loses_no_run(cluster, tmp_path):
    study = dict(SMALL, set={'timing.duration': 20.0, 'timing.period': 0.01}, seeds=4)
    out = tmp_path / 'out'
    proc = subprocess.Popen(study_command(write(tmp_path, study), '--out', out,
                                          '--scheduler-file', cluster.scheduler_file,
                                          '--batch', 1),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=environment())
    client = cluster.client()
    victim = cluster.worker_address('worker0')
    deadline = time.monotonic() + 300
    while not client.processing().get(victim):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, 'worker0 never got a task'
        time.sleep(0.02)
    cluster.kill('worker0')
    _, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr
    rows = assert_rows_equal_simulate(out)
    assert sorted(r['run'] for r in rows) == list(range(16))


def test_an_unreachable_scheduler_is_exit_2_before_anything_runs(tmp_path):
    out = tmp_path / 'out'
    proc = run_study(write(tmp_path, SMALL), '--out', out, '--scheduler',
                     f'tcp://127.0.0.1:{free_port()}', check=False)
    assert proc.returncode == 2, proc.stderr
    assert 'cannot reach the Dask scheduler' in proc.stderr
    assert not out.exists()


def test_a_missing_scheduler_file_is_exit_2(tmp_path):
    proc = run_study(write(tmp_path, SMALL), '--out', tmp_path / 'out', '--scheduler-file',
                     tmp_path / 'none.json', check=False)
    assert proc.returncode == 2 and 'none.json' in proc.stderr


def test_resume_does_only_the_missing_runs(local_one, tmp_path):
    reference, _ = local_one
    out = tmp_path / 'out'
    path = write(tmp_path, SMALL)
    run_study(path, '--out', out, '--jobs', 1)
    journal = out / 'runs.jsonl'
    lines = journal.read_text().splitlines()
    kept = [line for line in lines if json.loads(line)['run'] not in (1, 5, 6)]
    journal.write_text('\n'.join(kept) + '\n')
    proc = run_study(path, '--out', out, '--jobs', 1)
    assert '3 of 8 runs to do' in proc.stderr
    redone = [json.loads(line)['run'] for line in journal.read_text().splitlines()[len(kept):]]
    assert sorted(redone) == [1, 5, 6]
    assert_equal_tables(table(out), table(reference))
    proc = run_study(path, '--out', out, '--jobs', 1)
    assert '0 of 8 runs to do' in proc.stderr


def test_a_changed_study_redoes_the_runs_whose_scenario_changed(tmp_path):
    out = tmp_path / 'out'
    run_study(write(tmp_path, SMALL), '--out', out, '--jobs', 1)
    changed = dict(SMALL, grid=dict(SMALL['grid'], **{'controller.law': ['synchronous',
                                                                         'computed_torque']}))
    proc = run_study(write(tmp_path, changed), '--out', out, '--jobs', 1)
    assert '4 of 8 runs to do' in proc.stderr
    rows = assert_rows_equal_simulate(out)
    assert {r['controller.law'] for r in rows} == {'synchronous', 'computed_torque'}


@pytest.mark.parametrize('signum, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_writes_what_is_done_and_exits_128_plus_it_then_resumes(local_one, tmp_path,
                                                                         signum, code):
    reference, _ = local_one
    study = dict(SMALL, set={'timing.duration': 20.0, 'timing.period': 0.01}, seeds=3)
    path, out = write(tmp_path, study), tmp_path / 'out'
    proc = subprocess.Popen(study_command(path, '--out', out, '--jobs', 1, '--batch', 1),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=environment())
    journal = out / 'runs.jsonl'
    deadline = time.monotonic() + 300
    while not (journal.exists() and journal.read_text().count('\n') >= 1):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert f'stopped by {signal.Signals(signum).name}' in stderr and 'Traceback' not in stderr
    done = journal.read_text().count('\n')
    assert 1 <= done < 12
    assert len(table(out)) == done
    proc = run_study(path, '--out', out, '--jobs', 2)
    assert f'{12 - done} of 12 runs to do' in proc.stderr
    assert len(assert_rows_equal_simulate(out)) == 12


def test_failing_and_diverging_runs_are_rows(tmp_path):
    study = {
        'scenario': 'base.yaml',
        'grid': {'plant.args.after': [10 ** 9, 30]},
        'seeds': 1,
    }
    base = {'plant': {'type': 'python', 'factory': 'study_helpers:failing_plant', 'x0': [1.0]},
            'controller': {'basis': {'type': 'quadratic'}},
            'timing': {'period': 0.1, 'duration': 2.0}}
    write(tmp_path, base, 'base.yaml')
    diverging = {'scenario': 'unstable.yaml', 'seeds': 1}
    write(tmp_path, {'plant': {'type': 'linear', 'A': [[60.0]], 'B': [[0.0]],
                               'beta': [[0.0]], 'x0': [1.0]},
                     'controller': {'basis': {'type': 'quadratic'}},
                     'timing': {'period': 0.1, 'duration': 20.0}}, 'unstable.yaml')
    out = tmp_path / 'out'
    run_study(write(tmp_path, study), '--out', out, '--jobs', 1)
    rows = table(out)
    assert [r['status'] for r in rows] == ['ok', 'error']
    assert 'the plant broke after 30 evaluations' in rows[1]['error']
    assert rows[1]['cost'] is None and rows[0]['error'] == ''
    out2 = tmp_path / 'out2'
    run_study(write(tmp_path, diverging, 'd.yaml'), '--out', out2, '--jobs', 1)
    (row,) = table(out2)
    assert row['status'] == 'diverged' and row['finite'] is False
    assert 'failure rate' in (out2 / 'summary.md').read_text()
    assert '| 100% |' in (out2 / 'summary.md').read_text()


@pytest.mark.parametrize('change, words', [
    ({'grid': {'controller.law': ['computed_torque'], 'controller.gains.kp': [5.0, -1.0]}},
     ['point 1', 'controller.gains.kp']),
    ({'grid': {'controller.gainz.kp': [1.0]}}, ['point 0', 'controller.gainz']),
    ({'grid': {'controller.law': ['hinf', 'paper_typo']}}, ['point 1', 'controller.law']),
    ({'zip': {'controller.delta': [1.0, 2.0], 'controller.gamma': [10.0]}},
     ['zip.controller.gamma']),
    ({'seeds': 0}, ['seeds']),
    ({'grid': {'controller.law': []}}, ['grid.controller.law']),
    ({'set': {'timing.period': 'fast'}}, ['timing.period']),
    ({'scenario': 'no_such_scenario'}, ['scenario']),
    ({'grids': {}}, ['grids', 'unknown key']),
])
def test_bad_studies_are_exit_2_before_anything_runs(tmp_path, change, words):
    study = dict(SMALL, **change)
    out = tmp_path / 'out'
    proc = run_study(write(tmp_path, study), '--out', out, check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith('rl-attack-control: study error: ')
    for word in words:
        assert word in proc.stderr
    assert not out.exists()


def test_set_on_the_command_line(tmp_path):
    out = tmp_path / 'out'
    run_study(write(tmp_path, SMALL), '--out', out, '--jobs', 1, '--set', 'seeds=[7]',
              '--set', 'timing.duration=1.0')
    rows = table(out)
    assert {r['seed'] for r in rows} == {7} and {r['steps'] for r in rows} == {10}
    assert len(rows) == 4


def test_progress_bar_on_a_terminal(tmp_path):
    text = stderr_on_a_terminal(study_command(write(tmp_path, SMALL), '--out', tmp_path / 'out',
                                              '--jobs', 1, '--batch', 1), env=environment())
    assert 'run/s' in text and '/8' in text


def test_baseline_study_columns_hold_empty_weights(local_one):
    out, _ = local_one
    rows = table(out)
    hinf = [r for r in rows if r['controller.law'] == 'hinf']
    assert hinf and all(r['weights_final.critic.0'] is None for r in hinf)
    assert all(r['weights_converged_at'] is None for r in hinf)
    assert all(math.isfinite(r['cost']) for r in rows)


def test_shipped_studies_resolve_and_cover_what_they_promise():
    from rl_attack_control.core.attacks import ATTACKS
    from rl_attack_control.orchestration.study.spec import load_study
    from study_helpers import HERE
    folder = HERE.parent / 'config' / 'studies'
    robustness = load_study(folder / 'attack_robustness.yaml')
    assert robustness.run_count == len(robustness.points) * 20
    types = {a['type'] for p in robustness.points for a in p.scenario['attack']}
    assert types == set(ATTACKS)
    assert {p.scenario['controller']['law'] for p in robustness.points} == \
        {'synchronous', 'computed_torque', 'hinf'}
    variance = load_study(folder / 'seed_variance.yaml')
    assert len(variance.seeds) == 100 and variance.scenario_path.name == 'paper_manipulator.yaml'


def children(pid):
    found = []
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat') as handle:
                    fields = handle.read().rsplit(')', 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry))
    return found


def test_a_local_worker_killed_mid_study_loses_no_run(tmp_path):
    study = dict(SMALL, set={'timing.duration': 20.0, 'timing.period': 0.01}, seeds=3)
    out = tmp_path / 'out'
    proc = subprocess.Popen(study_command(write(tmp_path, study), '--out', out, '--jobs', 2,
                                          '--batch', 1),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=environment())
    journal = out / 'runs.jsonl'
    deadline = time.monotonic() + 300
    while not (journal.exists() and journal.read_text().count('\n') >= 1
               and len(children(proc.pid)) >= 2):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    os.kill(children(proc.pid)[0], signal.SIGKILL)
    _, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr
    rows = assert_rows_equal_simulate(out)
    assert sorted(r['run'] for r in rows) == list(range(12))
