"""
The nodes' ``executor`` parameter (issue 3).

The nodes' ``executor`` parameter (issue 3): 'events' (rclpy.experimental.EventsExecutor, the
default) or 'single_threaded'; `run` passes RL_ATTACK_CONTROL_EXECUTOR to every node.
"""
from pathlib import Path
import subprocess
import sys

import pytest
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.nodes.parameters import DEFAULT_EXECUTOR, EXECUTORS
from rl_attack_control.nodes.process import make_executor
from rl_attack_control.orchestration import params as run_params
from suite_helpers import environment, node_command, SCENARIOS


def test_executor_names_and_default():
    assert set(EXECUTORS) == {'events', 'single_threaded'} and DEFAULT_EXECUTOR in EXECUTORS
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    try:
        assert isinstance(make_executor('single_threaded'), SingleThreadedExecutor)
        events = make_executor('events')
        assert type(events).__name__ == 'EventsExecutor'
        events.shutdown()
    finally:
        rclpy.shutdown()


@pytest.mark.parametrize('executor', [None, 'single_threaded', 'events'])
def test_run_puts_the_executor_in_every_loop_nodes_params_file(executor, tmp_path):
    scenario = load_scenario(SCENARIOS / 'actuator_bias.yaml')
    params = run_params.node_parameters(scenario, True, tmp_path / 'x.mcap', {}, executor)
    assert set(params) == {'plant', 'controller', 'attacker', 'recorder'}
    for node in ('plant', 'controller', 'attacker'):
        values = params[node]
        assert values.get('executor') == executor if executor else 'executor' not in values
    # the recorder keeps its own default (single_threaded: MessageInfo source timestamps)
    assert 'executor' not in params['recorder']


def test_run_rejects_an_unknown_executor(tmp_path):
    env = environment()
    env['RL_ATTACK_CONTROL_EXECUTOR'] = 'multi'
    cli = Path(sys.executable).parent / 'rl-attack-control'
    cmd = [str(cli)] if cli.is_file() else [sys.executable, '-m', 'rl_attack_control.cli']
    proc = subprocess.run(cmd + ['run', str(SCENARIOS / 'paper_manipulator.yaml'), '--out',
                                 str(tmp_path / 'run.mcap')], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and 'RL_ATTACK_CONTROL_EXECUTOR' in proc.stderr, proc.stderr


def test_a_node_rejects_an_unknown_executor():
    scenario = SCENARIOS / 'paper_manipulator.yaml'
    proc = subprocess.run(node_command('plant', '-p', f'scenario_file:={scenario}',
                                       '-p', 'executor:=multi'),
                          env=environment(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'executor' in proc.stderr, proc.stdout + proc.stderr


def stuck_node(hang):
    """Run a node that fails to start (exit 2) and whose rclpy shutdown then runs ``hang``."""
    code = (
        'import ctypes, time, rclpy\n'
        'from rl_attack_control.nodes import parameters, process\n'
        'process.TEARDOWN_TIMEOUT = 1.0\n'
        f'rclpy.try_shutdown = lambda *a, **k: {hang}\n'
        'def factory():\n'
        '    raise parameters.ConfigError("x: a bad parameter")\n'
        'factory.node_name = "stuck"\n'
        'raise SystemExit(process.run_node(factory, []))\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=50)
    assert proc.returncode == 2, proc.stderr
    assert '[ERROR] [stuck]: x: a bad parameter' in proc.stderr
    return proc.stderr


def test_a_shutdown_that_hangs_still_ends_the_process():
    """
    Check that a process whose rclpy shutdown hangs still exits.

    nodes/process.py _teardown: whatever rclpy does when shutting down (a SIGTERMed
    controller was once found spinning in destroy_node for minutes), the process exits
    TEARDOWN_TIMEOUT s after its outputs were closed, with its exit code and a line saying so.
    """
    assert 'shutting down took more than 1 s: exiting' in stuck_node('time.sleep(60)')


def test_a_shutdown_that_hangs_holding_the_gil_still_exits_with_the_nodes_code():
    """
    A hang in C code that holds the GIL stops the Python watchdog too.

    The controller of a finished run once hung so in destroy_node, and faulthandler's exit
    (code 1) turned the run into a failure. A libc timer ends it with the node's own code.
    """
    stderr = stuck_node('ctypes.PyDLL(None).sleep(60)')      # a ctypes.PyDLL call keeps the GIL
    assert 'Timeout (0:00:02)!' in stderr and 'in _teardown' in stderr, stderr
