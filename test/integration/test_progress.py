"""
The progress bars of simulate, and simulate --metrics with and without --out.

The progress bars of simulate (SPEC §4 verbs on a terminal), and simulate --metrics with and
without --out giving the same metrics, through the command line.
"""
import json
import subprocess
import sys

import pytest
from rl_attack_control.io.scenarios import scenario_dir
from suite_helpers import stderr_on_a_terminal


def test_simulate_metrics_equal_simulate_out_metrics(tmp_path):
    path = scenario_dir() / 'actuator_dos.yaml'
    outputs = []
    for extra in ([], ['--out', str(tmp_path / 'run.mcap')]):
        metrics = tmp_path / f'm{len(outputs)}.json'
        subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate', str(path),
                        '--metrics', str(metrics)] + extra, check=True, capture_output=True)
        outputs.append(json.loads(metrics.read_text()))
    assert outputs[0] == outputs[1]


@pytest.mark.parametrize('out', [False, True])
def test_simulate_shows_steps_rate_and_eta_on_a_terminal_only(tmp_path, out):
    command = [sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
               str(scenario_dir() / 'paper_manipulator.yaml'), '--set', 'timing.period=0.001',
               '--metrics', str(tmp_path / 'm.json')] + \
        (['--out', str(tmp_path / 'run.mcap')] if out else [])
    shown = stderr_on_a_terminal(command)
    assert 'step/s' in shown and '/20000' in shown and '<' in shown      # rate and ETA
    quiet = subprocess.run(command, capture_output=True, text=True, check=True)
    assert 'step/s' not in quiet.stderr
