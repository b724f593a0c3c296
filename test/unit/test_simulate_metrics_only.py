"""
Simulate without a trace computes the same metrics as the full trace.

simulate without a trace (studies, simulate --metrics without --out) computes the metrics
from arrays it fills as the run goes: they must equal the full trace's to the bit.

Where the run needs no observer, attack or noise and the scalar kernel applies (the paper
scenario), simulate without a trace steps in floats (core/simulation.py, StepLoop): the cases
below include such runs that saturate, that diverge and that hand over to the general loop.
"""
import json

import pytest
from rl_attack_control.core import simulation
from rl_attack_control.core.controller import ScalarKernel
from rl_attack_control.core.scenario import build, load_scenario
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
    # in floats: the effort clipped, the state diverging (a damping the clipped effort cannot
    # undo), the paper law
    (scenario_dir() / 'paper_manipulator.yaml', ['controller.effort_limit=3.0']),
    (scenario_dir() / 'paper_manipulator.yaml', ['plant.damping=-60.0',
                                                 'controller.effort_limit=1.0']),
    (scenario_dir() / 'paper_manipulator.yaml', ['controller.law=paper']),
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


def in_floats(scenario):
    """Tell whether simulate without a trace steps this scenario in floats."""
    comp = build(scenario)
    sim = simulation.PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps)
    recorder = simulation.MetricsRecorder(scenario, comp.plant, comp.steps, 1)
    loop = simulation.StepLoop(comp, sim, recorder, None, None, None)
    return loop.kernel_in_floats() is not None


def test_the_paper_scenario_steps_in_floats():
    paper = scenario_dir() / 'paper_manipulator.yaml'
    assert in_floats(load_scenario(paper))
    assert in_floats(load_scenario(paper, ['plant.damping=-60.0', 'controller.effort_limit=1.0']))
    assert not in_floats(load_scenario(scenario_dir() / 'sensor_noise.yaml'))


def test_a_step_the_kernel_cannot_take_hands_over_to_the_general_loop(monkeypatch):
    """
    The kernel raising ValueError at a step: the general loop takes over from that step.

    As the controller's step does, the step is then taken with arrays (generic_step), and the
    kernel compiled again for the next: traced and untraced runs the same to the bit.
    """
    advance = ScalarKernel.advance
    calls = []

    def refusing(self, k, xs):
        calls.append(k)
        if k == 37:
            raise ValueError('math domain error')
        return advance(self, k, xs)

    monkeypatch.setattr(ScalarKernel, 'advance', refusing)
    scenario = load_scenario(scenario_dir() / 'paper_manipulator.yaml')
    traced, _, _ = simulate(scenario)
    calls.clear()
    streamed, _, comp = simulate(scenario, trace=False)
    assert canonical(streamed) == canonical(traced)
    # in floats up to 37, which the general loop asked the kernel again and then took over
    assert calls[:39] == list(range(38)) + [37] and calls[39:] == list(range(38, 200))
    assert comp.controller._kernel is not None
