"""The learning checked against known answers (SPEC §1.6), through the real scenario loader."""
import numpy as np
import pytest
from rl_attack_control.core.bases import QuadraticBasis
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir
import scipy.linalg


def game_riccati(A, B, K, Q, gamma):
    """Stabilising P of A'P + PA + Q - P B B' P + P K K' P / gamma^2 = 0."""
    A, B, K = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, K))
    P = scipy.linalg.solve_continuous_are(A, np.hstack([B, K]), Q,
                                          np.diag([1.0] * B.shape[1] + [-gamma ** 2] * K.shape[1]))
    residual = A.T @ P + P @ A + Q - P @ B @ B.T @ P + P @ K @ K.T @ P / gamma ** 2
    assert np.abs(residual).max() < 1e-9
    closed = A - B @ B.T @ P + K @ K.T @ P / gamma ** 2
    assert np.all(np.linalg.eigvals(closed).real < 0), 'not the stabilising solution'
    return P


def relative_error(weights, target):
    return np.linalg.norm(np.asarray(weights) - target) / np.linalg.norm(target)


def test_vamvoudakis_lewis_2010_critic_converges_to_known_value():
    metrics, trace, _ = simulate(load_scenario(scenario_dir() / 'vl2010_nonlinear.yaml'))
    target = np.array([0.5, 0.0, 1.0])
    assert relative_error(metrics['weights_final']['critic'], target) < 0.02
    assert relative_error(metrics['weights_final']['actor'], target) < 0.02
    # the learned policy is the known optimal one, u* = -(cos 2x1 + 2) x2, on a grid of states
    actor = np.array(metrics['weights_final']['actor'])
    for x1 in (-1.0, 0.3, 0.8):
        for x2 in (-0.5, 0.4):
            c = np.cos(2 * x1) + 2
            u = -0.5 * c * (x1 * actor[1] + 2 * x2 * actor[2])
            assert u == pytest.approx(-c * x2, abs=0.05 * (abs(c * x2) + 0.1))
    # before learning the critic was far from the answer, so the test can fail
    assert relative_error(trace.critic[0], target) > 0.5


def test_manipulator_state_error_with_model_feedforward_solves_the_game_riccati():
    scenario = load_scenario(scenario_dir() / 'manipulator_game.yaml')
    metrics, _, _ = simulate(scenario)
    c = scenario['controller']
    P = game_riccati([[0, 1], [0, 0]], [[0], [1]], [[1], [1]], np.eye(2), c['gamma'])
    target = QuadraticBasis(2).weights_from_matrix(P)
    assert relative_error(metrics['weights_final']['critic'], target) < 0.02
    assert relative_error(metrics['weights_final']['adversary'], target) < 0.02


@pytest.mark.parametrize('A, K, gamma, initial, duration', [
    # open-loop unstable (eigenvalues 1, -2), attack on both states
    ([[0.0, 1.0], [2.0, -1.0]], [[0.5], [0.2]], 4.0, [8.0, 8.0, 3.0], 50.0),
    # the same game from the issue-16 start [5, 5, 5] (closed-loop eigenvalues -0.08, -5.9):
    # with v = 0 the initial pair is admissible, with the adversary at [5, 5, 5] it is not
    ([[0.0, 1.0], [2.0, -1.0]], [[0.5], [0.2]], 4.0,
     {'critic': [5.0, 5.0, 5.0], 'actor': [5.0, 5.0, 5.0]}, 100.0),
    # a saddle with strong cross-coupling, the attack mostly on the unactuated state
    ([[-1.0, 2.0], [1.0, -0.5]], [[1.0], [0.3]], 3.0, [1.0, 1.0, 1.0], 50.0),
])
def test_linear_zero_sum_games_converge_to_riccati(A, K, gamma, initial, duration):
    """Games of our own, with the default gains and admissible initial policies."""
    B = [[0.0], [1.0]]
    raw = {
        'plant': {'type': 'linear', 'A': A, 'B': B, 'beta': K, 'x0': [1.0, -0.5]},
        'reference': {'type': 'zero'},
        'controller': {'basis': {'type': 'quadratic'}, 'delta': 0.0, 'gamma': gamma,
                       'initial_weights': initial,
                       'probing': {'amplitude': 1.0, 'until': 0.8 * duration}},
        'timing': {'period': 0.01, 'duration': duration, 'substeps': 2},
    }
    metrics, _, _ = simulate(load_scenario(raw))
    P = game_riccati(A, B, K, np.eye(2), gamma)
    target = QuadraticBasis(2).weights_from_matrix(P)
    assert relative_error(metrics['weights_final']['critic'], target) < 0.02
    assert relative_error(metrics['weights_final']['adversary'], target) < 0.02
    assert metrics['finite']


def test_f16_zero_sum_game_converges_to_the_game_riccati():
    """
    Check that the F-16 zero-sum game converges to the game Riccati solution.

    The F-16 short-period game of Vamvoudakis & Lewis 2012, with the default gains: the
    slowest of the shipped ground truths (1000 s of simulated time, about 20 s of CPU).
    """
    scenario = load_scenario(scenario_dir() / 'f16_zero_sum.yaml')
    metrics, _, _ = simulate(scenario)
    p = scenario['plant']
    P = game_riccati(p['A'], p['B'], p['beta'], np.eye(3), scenario['controller']['gamma'])
    target = QuadraticBasis(3).weights_from_matrix(P)
    assert relative_error(metrics['weights_final']['critic'], target) < 0.02
    assert relative_error(metrics['weights_final']['adversary'], target) < 0.02
    assert metrics['convergence']['critic_definite'] and not metrics['convergence']['warnings']
