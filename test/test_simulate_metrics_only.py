"""simulate without a trace (studies, simulate --metrics without --out) computes the metrics
from arrays it fills as the run goes: they must equal the full trace's to the bit."""
import json
import subprocess
import sys

import pytest

from rl_attack_control.api.common import scenario_dir
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate

# an input that cannot act on an unstable state: it overflows, and the loop stops early
UNSTABLE = {'plant': {'type': 'linear', 'A': [[60.0]], 'B': [[0.0]], 'beta': [[0.0]],
                      'x0': [1.0]},
            'controller': {'basis': {'type': 'quadratic'}},
            'timing': {'period': 0.1, 'duration': 20.0}}

CASES = [(path, []) for path in sorted(scenario_dir().glob('*.yaml'))] + [
    (scenario_dir() / 'paper_manipulator.yaml', ['controller.law=computed_torque']),
    (scenario_dir() / 'actuator_bias.yaml', ['controller.law=hinf']),
    # g(x) depends on x: the cost weight g g' is kept per step
    (scenario_dir() / 'vl2010_nonlinear.yaml', ['controller.Q=ggT', 'timing.duration=5.0']),
    (UNSTABLE, []),
]


def canonical(metrics):
    return json.dumps(metrics, sort_keys=True)


@pytest.mark.parametrize('source, overrides', CASES)
def test_metrics_without_trace_equal_the_traced_ones(source, overrides):
    scenario = load_scenario(source, overrides)
    traced, trace, _ = simulate(scenario)
    streamed, no_trace, _ = simulate(scenario, trace=False)
    assert no_trace is None and trace is not None
    assert canonical(streamed) == canonical(traced)


def test_a_diverging_case_is_among_them():
    metrics, _, _ = simulate(load_scenario(UNSTABLE), trace=False)
    assert metrics['finite'] is False and 'incomplete' in metrics


def test_progress_is_reported_up_to_the_last_step():
    scenario = load_scenario(scenario_dir() / 'paper_manipulator.yaml')
    seen = []
    simulate(scenario, trace=False, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 200 and len(seen) > 10


def test_simulate_metrics_equal_simulate_out_metrics(tmp_path):
    path = scenario_dir() / 'actuator_dos.yaml'
    outputs = []
    for extra in ([], ['--out', str(tmp_path / 'run.mcap')]):
        metrics = tmp_path / f'm{len(outputs)}.json'
        subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate', str(path),
                        '--metrics', str(metrics)] + extra, check=True, capture_output=True)
        outputs.append(json.loads(metrics.read_text()))
    assert outputs[0] == outputs[1]


def run_on_a_terminal(command):
    """stderr of ``command`` as a 120-column terminal shows it."""
    import fcntl
    import os
    import pty
    import struct
    import termios
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack('HHHH', 30, 120, 0, 0))
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    output = b''
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        output += chunk
    assert proc.wait(120) == 0
    os.close(master)
    return output.decode(errors='replace')


@pytest.mark.parametrize('out', [False, True])
def test_simulate_shows_steps_rate_and_eta_on_a_terminal_only(tmp_path, out):
    command = [sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
               str(scenario_dir() / 'paper_manipulator.yaml'), '--set', 'timing.period=0.001',
               '--metrics', str(tmp_path / 'm.json')] + \
        (['--out', str(tmp_path / 'run.mcap')] if out else [])
    shown = run_on_a_terminal(command)
    assert 'step/s' in shown and '/20000' in shown and '<' in shown      # rate and ETA
    quiet = subprocess.run(command, capture_output=True, text=True, check=True)
    assert 'step/s' not in quiet.stderr
