"""
Simulate without a trace computes the same metrics as the full trace.

simulate without a trace (studies, simulate --metrics without --out) computes the metrics
from arrays it fills as the run goes: they must equal the full trace's to the bit.
"""
import json

import pytest
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir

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
