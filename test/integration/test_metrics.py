"""SPEC §4 metrics on hand-made arrays, and the CLI's metrics file."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from rl_attack_control.core.metrics import compute_metrics, weights_converged_at
from rl_attack_control.io.scenarios import scenario_dir

KEYS = {'scenario', 'steps', 'duration', 'rms_error', 'rms_error_late', 'max_abs_error_late',
        'cost', 'weights_final', 'weights_converged_at', 'finite'}


def test_converged_at_is_the_first_time_after_which_weights_stay_in_the_band():
    times = np.arange(6) * 0.5
    weights = np.array([[0.0], [2.0], [0.96], [1.04], [0.99], [1.0]])
    assert weights_converged_at(times, weights) == 1.0
    weights[3] = [1.2]
    assert weights_converged_at(times, weights) == 2.0
    assert weights_converged_at(times, np.array([[1.0], [1.0], [1.0]])) == 0.0
    assert weights_converged_at(times[:3], np.array([[0.0], [5.0], [1.0]])) is None


def test_rms_cost_and_late_window():
    T = 0.1
    err = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 2.0], [0.0, -2.0]])
    effort = np.array([[1.0], [0.0], [0.0], [3.0]])
    Q = np.repeat(np.eye(2)[None], 4, axis=0)
    m = compute_metrics(scenario_name='x', period=T, state_error=err, effort=effort,
                        weight_times=np.arange(5) * T, weights=np.ones((5, 3)), cost_weights=Q,
                        critic=[1.0], actor=[1.0], adversary=[1.0])
    assert set(m) == KEYS
    assert m['rms_error'] == pytest.approx([np.sqrt(0.5), np.sqrt(2.0)])
    assert m['rms_error_late'] == pytest.approx([0.0, 2.0])
    assert m['max_abs_error_late'] == pytest.approx([0.0, 2.0])
    assert m['cost'] == pytest.approx((1 + 1 + 1 + 0 + 4 + 0 + 4 + 9) * T)
    assert m['finite'] and m['steps'] == 4 and m['duration'] == pytest.approx(0.4)


def test_simulate_cli_writes_every_metrics_key(tmp_path):
    out = tmp_path / 'm.json'
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'actuator_bias.yaml'),
                           '--set', 'timing.duration=6',
                           '--set', 'attack.0.amplitude=0.5', '--metrics', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(out.read_text())
    assert KEYS <= set(metrics)
    assert metrics['scenario'] == 'actuator_bias' and metrics['steps'] == 60
    assert set(metrics['weights_final']) == {'critic', 'actor', 'adversary'}
    assert len(metrics['rms_error']) == 2 and len(metrics['weights_final']['critic']) == 12


def test_simulate_cli_names_a_bad_key_and_exits_2(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'paper_manipulator.yaml'),
                           '--set', 'controller.gains.critc=1'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert 'controller.gains.critc' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.parametrize('damping, duration', [(-1000.0, 20.0), (-200.0, 5.0)],
                         ids=['state_overflows_to_inf', 'state_huge_but_finite'])
def test_a_diverged_simulate_is_not_a_success(tmp_path, damping, duration):
    """
    Check that a diverged simulate is not a success.

    A state that blows up (to inf at step 21, or to about 1e278 with every sample finite)
    gives finite false and exit 1, not a run that looks fine with null errors; when the loop
    had to stop, ``incomplete`` says at which step and why. No overflow warnings on stderr.
    """
    out = tmp_path / 'm.json'
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'paper_manipulator.yaml'),
                           '--set', f'plant.damping={damping}',
                           '--set', f'timing.duration={duration}',
                           '--metrics', str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert 'RuntimeWarning' not in proc.stderr
    metrics = json.loads(out.read_text())
    assert metrics['finite'] is False
    if damping == -1000.0:
        steps = metrics['steps']
        assert 0 < steps < 200
        assert metrics['incomplete'] == {
            'steps_logged': steps, 'steps_expected': 200,
            'reason': f'the plant state became non-finite at step {steps} (t = {steps * 0.1:g} s)'}
    else:
        assert metrics['steps'] == 50 and 'incomplete' not in metrics
    # the same from the log of simulate --out, read back by report (the diverged state is not
    # in the log; its stop record is), and no warnings there either
    log = tmp_path / 'run.mcap'
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'paper_manipulator.yaml'),
                           '--set', f'plant.damping={damping}',
                           '--set', f'timing.duration={duration}',
                           '--out', str(log), '--metrics', str(tmp_path / 'sim.json')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and 'RuntimeWarning' not in proc.stderr, proc.stderr
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'report', str(log),
                           '--metrics', str(tmp_path / 'rep.json')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert json.loads((tmp_path / 'rep.json').read_text()) == metrics


def test_simulate_out_works_in_a_venv_that_was_only_activated(tmp_path):
    """
    `.

    .venv/bin/activate` sets no AMENT_PREFIX_PATH: the .msg files of the schemas are then found in
    the interpreter's own prefix (the README's simulate --out example).
    """
    import os
    env = {k: v for k, v in os.environ.items() if k != 'AMENT_PREFIX_PATH'}
    out = tmp_path / 'bias.mcap'
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'actuator_bias.yaml'),
                           '--set', 'timing.duration=1',
                           '--out', str(out), '--metrics', str(tmp_path / 'm.json')],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    from rl_attack_control.io.mcap.reader import McapRunReader
    with McapRunReader(out) as reader:
        assert reader.message_counts()['/joint_states'] == 11      # steps 0..10


def test_simulate_refuses_one_file_for_log_and_metrics_and_keeps_stdout_json(tmp_path):
    same = tmp_path / 'run.x'
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'paper_manipulator.yaml'),
                           '--set', 'timing.duration=1',
                           '--out', str(same), '--metrics', str(same)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and '--out and --metrics are the same file' in proc.stderr
    assert not same.exists()                                  # refused before anything ran
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'paper_manipulator.yaml'),
                           '--set', 'timing.duration=1', '--out', str(tmp_path / 'run.mcap')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)['steps'] == 10             # stdout is the metrics alone
    assert f"wrote {tmp_path / 'run.mcap'}" in proc.stderr


def test_a_metrics_path_that_is_a_directory_is_refused_before_the_run(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', 'simulate',
                           str(scenario_dir() / 'paper_manipulator.yaml'),
                           '--metrics', str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and f'--metrics {tmp_path}: is a directory' in proc.stderr


class _Oscillator:
    """X'' = -x with the input and the adversary on the rate: the test plants below change f."""

    def f(self, x):
        return np.array([x[1], -x[0]])

    def g(self, x):
        return np.array([[0.0], [1.0]])

    def beta(self, x):
        return np.array([[0.0], [1.0]])


class JumpsToNaN(_Oscillator):
    """
    A plant whose state goes from ordinary values to NaN in one step.

    A plant whose state goes from ordinary values to NaN in one step (once |x0| < 0.95):
    the last logged state is small, so only the log's stop record can tell.
    """

    def f(self, x):
        return np.array([x[1], np.nan if abs(x[0]) < 0.95 else -x[0]])


def jumps_to_nan():
    return JumpsToNaN()


def python_plant_cli(tmp_path, factory, duration):
    """(scenario path, run the CLI with this test module importable) for a Python plant."""
    import os
    from pathlib import Path
    scenario = tmp_path / 'python_plant.yaml'
    scenario.write_text(f"plant: {{type: python, factory: 'test_metrics:{factory}', x0: [1, 0]}}\n"
                        'controller: {basis: {type: quadratic}, error: state, feedforward: none}\n'
                        f'timing: {{period: 0.01, duration: {duration}}}\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(Path(__file__).parent), os.environ.get('PYTHONPATH', '')]))

    def cli(*args):
        return subprocess.run([sys.executable, '-m', 'rl_attack_control.cli', *args],
                              capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    return scenario, cli


def test_a_state_that_jumps_to_nan_makes_simulate_and_report_agree(tmp_path):
    scenario, cli = python_plant_cli(tmp_path, 'jumps_to_nan', 1.0)
    log = tmp_path / 'nan.mcap'
    proc = cli('simulate', str(scenario), '--out', str(log), '--metrics', 'sim.json')
    assert proc.returncode == 1, proc.stderr
    sim = json.loads((tmp_path / 'sim.json').read_text())
    assert sim['finite'] is False and 0 < sim['steps'] < 100
    assert sim['max_abs_error_late'][0] < 2.0        # nothing large before the jump
    proc = cli('report', str(log), '--trust-log', '--metrics', 'rep.json')
    assert proc.returncode == 1, proc.stderr
    assert json.loads((tmp_path / 'rep.json').read_text()) == sim


class RaisesLater(_Oscillator):
    """A plant whose f raises once the state has swung below 0.9 (some steps into the run)."""

    def f(self, x):
        if abs(x[0]) < 0.9:
            raise RuntimeError(f'plant model undefined at {x[0]:.3f}')
        return super().f(x)


def raises_later():
    return RaisesLater()


def test_user_code_that_raises_mid_run_is_named_with_its_step(tmp_path):
    scenario, cli = python_plant_cli(tmp_path, 'raises_later', 2.0)
    proc = cli('simulate', str(scenario))
    assert proc.returncode == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'rl-attack-control: error: the loop failed at step ' in proc.stderr
    assert 'RuntimeError: plant model undefined at 0.' in proc.stderr
    assert 'test_metrics.py:' in proc.stderr and 'in f)' in proc.stderr


class ShrinksLater(_Oscillator):
    """
    A dynamics f that shrinks to one value once the state has swung below 0.9.

    f of the right shape at x0, of one value once the state has swung below 0.9: numpy
    broadcast it into the state, and the run ended with exit 0 on the wrong dynamics.
    """

    def f(self, x):
        return np.array([x[1]]) if abs(x[0]) < 0.9 else super().f(x)


class ShortReferenceLater:
    def state(self, t):
        return np.zeros(2) if t == 0 else np.zeros(1)

    def rate(self, t):
        return np.zeros(2)


class JacobianChangesShape:
    """A quadratic basis of e (2 values: 3 terms) whose Jacobian loses a row after step 0."""

    size = 3

    def value(self, e):
        return np.array([e[0] ** 2, e[0] * e[1], e[1] ** 2])

    def jacobian(self, e):
        rows = [[2 * e[0], 0.0], [e[1], e[0]], [0.0, 2 * e[1]]]
        return np.array(rows if not np.any(e) else rows[:2])


def shrinks_later():
    return ShrinksLater()


def short_reference_later():
    return ShortReferenceLater()


def jacobian_changes_shape():
    return JacobianChangesShape()


@pytest.mark.parametrize('section, message', [
    ({'plant': {'type': 'python', 'factory': 'test_metrics:shrinks_later', 'x0': [1, 0]}},
     'plant.factory: f(x) returned shape (1,), expected (2,)'),
    ({'reference': {'type': 'python', 'factory': 'test_metrics:short_reference_later'}},
     'reference.factory: state(t) returned shape (1,), expected (2,)'),
    ({'controller': {'basis': {'type': 'python', 'factory': 'test_metrics:jacobian_changes_shape'},
                     'error': 'state', 'feedforward': 'none'}},
     'controller.basis.factory: jacobian(e) returned shape (2, 2), expected (3, 2)'),
])
def test_user_objects_are_held_to_their_shapes_at_every_step(section, message):
    """
    Check that user objects are held to their shapes at every step.

    Checked at x0 and t = 0 only, a shape that changed later was broadcast silently (f), or
    failed at the end naming no key (the reference), or deep inside our own code (g, the basis).
    """
    from rl_attack_control.core.scenario import load_scenario
    from rl_attack_control.core.simulation import StepError, simulate
    raw = {'plant': {'type': 'python', 'factory': 'test_metrics:_oscillator', 'x0': [1, 0]},
           'controller': {'basis': {'type': 'quadratic'}, 'error': 'state', 'feedforward': 'none'},
           'timing': {'period': 0.01, 'duration': 2.0}, **section}
    with pytest.raises(StepError, match=r'the loop failed at step \d+ .*' + re.escape(message)):
        simulate(load_scenario(raw))


def _oscillator():
    return _Oscillator()


CALLS = {'sample': 0, 'parts': 0}


class CountingPaperReference:
    """The paper's reference as a user's object, its fast ``sample`` counted."""

    def __init__(self):
        from rl_attack_control.core.references import PaperReference
        self.inner = PaperReference()

    def state(self, t):
        return self.inner.state(t)

    def rate(self, t):
        return self.inner.rate(t)

    def sample(self, t):
        CALLS['sample'] += 1
        return self.inner.sample(t)


class CountingGaussianBasis:
    """The paper's RBFs as a user's basis, its scalar kernel hook counted."""

    def __init__(self):
        import numpy
        from rl_attack_control.core.bases import GaussianBasis
        self.inner = GaussianBasis(numpy.linspace(-4.0, 4.0, 12), 1.0)
        self.size = self.inner.size
        self.domain = (-4.0, 4.0)     # the convergence diagnostics' basis domain, as built in

    def value(self, e):
        return self.inner.value(e)

    def jacobian(self, e):
        return self.inner.jacobian(e)

    def scalar_jacobian_parts(self):
        CALLS['parts'] += 1
        return self.inner.scalar_jacobian_parts()


def counting_paper_reference():
    return CountingPaperReference()


def counting_gaussian_basis():
    return CountingGaussianBasis()


def test_the_shape_checks_keep_a_user_objects_fast_paths():
    """
    Check that the shape checks keep a user object's fast paths.

    Wrapped for the shape checks, a user's reference lost its ``sample`` and a basis its
    ``scalar_jacobian_parts`` (the scalar kernel's hooks): both are forwarded, and the run is
    the built-in objects' run bit for bit.
    """
    from rl_attack_control.core.scenario import load_scenario
    from rl_attack_control.core.simulation import simulate
    from suite_helpers import SCENARIOS
    overrides = ['timing.duration=2']
    builtin, _, _ = simulate(load_scenario(SCENARIOS / 'paper_manipulator.yaml', overrides))
    CALLS.update(sample=0, parts=0)
    user = load_scenario(SCENARIOS / 'paper_manipulator.yaml', overrides + [
        'reference={type: python, factory: "test_metrics:counting_paper_reference"}',
        'controller.basis={type: python, factory: "test_metrics:counting_gaussian_basis"}'])
    got, _, _ = simulate(user)
    assert CALLS['sample'] >= 20 and CALLS['parts'] >= 1, CALLS
    assert {k: v for k, v in got.items() if k != 'scenario'} == \
        {k: v for k, v in builtin.items() if k != 'scenario'}


def test_the_output_checks_touch_no_existing_target(tmp_path):
    """
    Check that the output checks touch no existing target.

    check_writable (the --out and --metrics checks before a run) probes with a file of its
    own: a dangling link stays a link, a FIFO is not opened (it blocked, or handed its reader
    an end of file), /dev/stdout passes, a directory where the file system refuses does not.
    """
    import os
    from rl_attack_control.io.files import check_writable
    link = tmp_path / 'link.json'
    link.symlink_to(tmp_path / 'target.json')
    check_writable(link, '--metrics')
    assert link.is_symlink() and not (tmp_path / 'target.json').exists()
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)
    check_writable(fifo, '--metrics')                      # would block if it opened it
    with pytest.raises(OSError, match='--out .*fifo: not a regular file'):
        check_writable(fifo, '--out', regular=True)
    check_writable('/dev/stdout', '--metrics')
    with pytest.raises(OSError, match='--metrics /proc/m.json: '):
        check_writable('/proc/m.json', '--metrics')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['fifo', 'link.json']
