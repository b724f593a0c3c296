"""
Test the live convergence diagnostics against the batch definitions.

The live convergence diagnostics (core.live_convergence) against the batch definitions of
core.convergence, the metrics' ``convergence`` block.
"""
import dataclasses

import numpy as np
import pytest
from rl_attack_control.core.convergence import (critic_matrix, excitation_window,
                                                minimum_excitation, normalised_regressors)
from rl_attack_control.core.live_convergence import ConvergenceMonitor, LIVE_KEYS, UNKNOWN
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.protocol import messages, wire
from suite_helpers import SCENARIOS


def monitored(path, overrides):
    """
    Return ``(scenario, comp, metrics, trace, rows)`` of a monitored simulation.

    ``(scenario, comp, metrics, trace, rows)``: simulate with a monitor watching each step;
    ``rows`` per step ``(values, warnings)``.
    """
    scenario = load_scenario(SCENARIOS / path, overrides)
    comp = build(scenario)
    monitor = ConvergenceMonitor.for_run(scenario, comp)
    rows = []

    def observer(k, x, measured, out, effort, v, dropped):
        rows.append(monitor.update(out, measured))

    metrics, trace, comp = simulate(scenario, observer, components=comp)
    return scenario, comp, metrics, trace, rows, monitor


def column(rows, key):
    return np.array([values[key] for values, _ in rows])


def test_keys_are_the_wire_sections():
    assert LIVE_KEYS == wire.CONVERGENCE_SECTIONS


def test_quadratic_excitation_and_definiteness_match_the_batch():
    scenario, comp, metrics, trace, rows, monitor = monitored(
        'vl2010_nonlinear.yaml', ['timing.duration=30.0', 'controller.probing.until=23.0'])
    a = trace.arrays()
    steps = len(trace.time)
    period = comp.period
    end, window = excitation_window(scenario['controller']['probing'], 30.0, period)
    end_step, W = int(round(end / period)), int(round(window / period))
    assert (monitor.end_step, monitor.window) == (end_step, W) and W < end_step < steps
    regressors = normalised_regressors(
        comp.formulation, comp.controller.basis, a['time'], a['measured'].reshape(steps, -1),
        a['u_hat'].reshape(steps, -1), a['v_hat'].reshape(steps, -1))
    live = column(rows, 'excitation')[:, 0]
    assert np.all(live[:W - 1] == UNKNOWN) and np.all(live[W - 1:] >= 0.0)
    hop = max(1, W // 4)
    grid = sorted(set(range(W, steps + 1, hop)) | {end_step})   # counts at which windows end
    for count in range(W, steps + 1):
        # the held value is the Gram of the latest window of the metrics' grid
        last = max(g for g in grid if g <= count)
        block = regressors[last - W:last]
        expected = max(0.0, float(np.linalg.eigvalsh(block.T @ block / W)[0]))
        assert live[count - 1] == pytest.approx(expected, rel=1e-12, abs=1e-15), count
    minimum = column(rows, 'excitation_min')[:, 0]
    assert np.all(minimum[:W - 1] == UNKNOWN)
    batch = minimum_excitation(regressors[:end_step], W)
    assert metrics['convergence']['excitation_min'] == pytest.approx(batch, rel=1e-12)
    # the running minimum reaches the metrics' value with the probing window, then holds
    assert minimum[end_step - 1] == pytest.approx(batch, rel=1e-12, abs=1e-15)
    assert np.all(minimum[end_step - 1:] == minimum[end_step - 1])
    assert np.all(np.diff(minimum[W - 1:end_step]) <= 0.0)
    # the quadratic basis covers the whole space: never outside
    assert column(rows, 'outside_basis_domain_s')[-1, 0] == metrics['convergence'][
        'outside_basis_domain_s'] == 0.0
    eig = column(rows, 'critic_min_eigenvalue')[:, 0]
    for k in (0, steps // 2, steps - 1):
        P = critic_matrix(comp.controller.basis, a['critic'][k], scenario['controller']['delta'])
        assert eig[k] == np.linalg.eigvalsh(P)[0]
    assert all(not warnings for _, warnings in rows)


def test_gaussian_basis_domain_time_matches_the_batch_and_warns_once():
    scenario, comp, metrics, trace, rows, _ = monitored(
        'paper_manipulator.yaml', ['timing.duration=3.0'])
    flag = column(rows, 'outside_basis_domain')[:, 0]
    seconds = column(rows, 'outside_basis_domain_s')[:, 0]
    assert flag.sum() > 0, 'the paper scenario leaves [-4, 4] early (issue 16)'
    assert seconds[-1] == metrics['convergence']['outside_basis_domain_s']
    assert np.all(np.diff(seconds) >= 0.0)
    assert column(rows, 'critic_min_eigenvalue').shape == (len(rows), 0)     # not cheap: none
    said = [(k, w) for k, (_, warnings) in enumerate(rows) for w in warnings]
    first = int(np.argmax(flag))
    assert len(said) == 1 and said[0][0] == first and "basis' domain" in said[0][1]
    assert f'at step {first} ' in said[0][1]


def test_warns_once_when_the_critic_stops_being_definite():
    scenario = load_scenario(SCENARIOS / 'vl2010_nonlinear.yaml', ['timing.duration=1.0'])
    comp = build(scenario)
    monitor = ConvergenceMonitor.for_run(scenario, comp)
    out = comp.controller.step(0, comp.x0)
    indefinite = np.array([1.0, 3.0, 1.0])       # P = [[1, 1.5], [1.5, 1]]: eigenvalues -0.5, 2.5
    steps = [out, dataclasses.replace(out, step=1, critic=indefinite),
             dataclasses.replace(out, step=2, critic=indefinite),
             dataclasses.replace(out, step=3, critic=np.array([1.0, 1.0, 1.0])),
             dataclasses.replace(out, step=4, critic=indefinite)]
    said = []
    for s in steps:
        values, warnings = monitor.update(s, comp.x0)
        said.append(warnings)
    assert said[0] == [] and len(said[1]) == 1 and 'stopped being definite at step 1' in said[1][0]
    assert said[2:] == [[], [], []]
    assert values['critic_min_eigenvalue'][0] == pytest.approx(-0.5)


def test_a_critic_indefinite_from_the_start_is_left_to_the_metrics():
    scenario = load_scenario(SCENARIOS / 'vl2010_nonlinear.yaml', ['timing.duration=1.0'])
    comp = build(scenario)
    monitor = ConvergenceMonitor.for_run(scenario, comp)
    out = dataclasses.replace(comp.controller.step(0, comp.x0), critic=np.zeros(3))
    assert monitor.update(out, comp.x0)[1] == []


def test_sections_trail_the_diagnostics_and_sizes_stay_fixed():
    scenario, comp, metrics, trace, rows, _ = monitored('paper_manipulator.yaml',
                                                        ['timing.duration=0.5'])
    out = comp.controller.step(0, comp.x0)
    sections = messages.diagnostics_sections(out, convergence=rows[0][0])
    assert [label for label, _ in sections] == list(wire.DIAGNOSTICS_SECTIONS
                                                    + wire.CONVERGENCE_SECTIONS)
    parsed = messages.parse_diagnostics(messages.sectioned_array(sections))
    assert parsed['excitation'].tolist() == [UNKNOWN]
    sizes = {tuple(np.size(values[key]) for key in LIVE_KEYS) for values, _ in rows}
    assert sizes == {(1, 1, 1, 1, 0)}
