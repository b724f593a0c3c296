"""
core.safety: the guards the nodes use and the H-infinity check of controller.gamma.

core.safety: the guards the nodes use, and the H-infinity check of controller.gamma, whose
game Riccati solution (numpy only, from the Hamiltonian) is compared with scipy's.
"""
import math

import numpy as np
import pytest
from rl_attack_control.core.safety import (attenuation_bound, error_game, game_riccati,
                                           matrix_sign, saturate, StateBound, Watchdog)
from rl_attack_control.core.scenario import build, load_scenario, ScenarioError
from rl_attack_control.io.scenarios import scenario_dir
import scipy.linalg


# ---------------------------------------------------------------------------- guards

def test_saturate():
    assert saturate([0.5, -3.0], None)[1] is False
    values, hit = saturate([0.5, -3.0, 7.0], 2.0)
    assert values.tolist() == [0.5, -2.0, 2.0] and hit
    values, hit = saturate([0.5, -1.0], 2.0)
    assert values.tolist() == [0.5, -1.0] and not hit


def test_weight_guard():
    from rl_attack_control.core.controller import WeightGuard
    guard = WeightGuard(max_norm=5.0)
    inside = np.array([3.0, 0.0])
    assert guard.apply(inside, np.array([0.0, 4.0])).tolist() == [0.0, 4.0] and guard.events == 0
    assert guard.apply(inside, np.array([0.0, 10.0])).tolist() == [0.0, 5.0]       # scaled back
    assert guard.apply(inside, np.array([math.nan, 1.0])) is inside                 # kept
    # kept, but onto the ball: initial weights of 1e150 would make every update overflow
    outside = np.array([0.0, 1e150])
    assert guard.apply(outside, np.array([math.inf, 0.0])).tolist() == [0.0, 5.0]
    assert guard.events == 3


def test_huge_initial_weights_are_brought_onto_the_ball():
    from rl_attack_control.core.simulation import simulate
    scenario = load_scenario(scenario_dir() / 'paper_literal.yaml',
                             ['controller.initial_weights=1e150', 'timing.duration=1'])
    metrics, _, _ = simulate(scenario)
    bound = scenario['controller']['max_weight_norm']
    for name in ('critic', 'actor', 'adversary'):
        assert np.linalg.norm(metrics['weights_final'][name]) <= bound * (1 + 1e-12), name
    assert metrics['weight_guard_events'] >= 1


def test_state_bound():
    assert StateBound(None).violation([1e300, -1e300]) is None
    assert 'non-finite' in StateBound(None).violation([0.0, math.nan])
    assert 'non-finite' in StateBound(10.0).violation([math.inf, 0.0])
    assert StateBound(10.0).violation([10.0, -10.0]) is None
    text = StateBound(10.0).violation([1.0, -10.5])
    assert 'components [1]' in text and '10' in text


def test_watchdog_one_event_per_silence():
    dog = Watchdog(0.5)
    assert dog.check(100.0) == (False, False)          # not armed, no input yet
    dog.arm(0.0)
    assert dog.check(0.4) == (False, False)
    assert dog.check(0.6) == (True, True)              # silence starts
    assert dog.check(5.0) == (True, False)             # same silence
    assert dog.feed(5.1) is True                       # input ends it
    assert dog.check(5.2) == (False, False)
    assert dog.check(5.7) == (True, True)
    assert dog.events == 2
    assert Watchdog(0.0).check(1e9) == (False, False)  # disabled
    assert Watchdog(None).check(1e9) == (False, False)


# ---------------------------------------------------------------------------- game Riccati

def scipy_game(A, B, K, Q, gamma):
    """
    Return scipy's stabilising solution of the game ARE, or None.

    scipy's stabilising solution of the game ARE, or None (scipy fails, or not stabilising /
    not P >= 0).
    """
    A, B, K, Q = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, K, Q))
    try:
        P = scipy.linalg.solve_continuous_are(
            A, np.hstack([B, K]), Q, np.diag([1.0] * B.shape[1] + [-gamma ** 2] * K.shape[1]))
    except (np.linalg.LinAlgError, ValueError):
        return None
    closed = A - (B @ B.T - K @ K.T / gamma ** 2) @ P
    if not np.all(np.linalg.eigvals(closed).real < 0):
        return None
    if np.min(np.linalg.eigvalsh(0.5 * (P + P.T))) < -1e-9 * max(1.0, np.abs(P).max()):
        return None
    return P


GAMES = {
    # the manipulator with state error + model feedforward: the double integrator (SPEC §1.6)
    'double_integrator': ([[0, 1], [0, 0]], [[0], [1]], [[1], [1]], np.eye(2)),
    # the filtered scalar error of the paper scenarios: z_dot = u + 3 v, Q = 10
    'filtered_scalar': ([[0.0]], [[1.0]], [[3.0]], [[10.0]]),
    # the linear games of test_ground_truth.py
    'unstable': ([[0.0, 1.0], [2.0, -1.0]], [[0.0], [1.0]], [[0.5], [0.2]], np.eye(2)),
    'saddle': ([[-1.0, 2.0], [1.0, -0.5]], [[0.0], [1.0]], [[1.0], [0.3]], np.eye(2)),
    # three states, two inputs, two attack channels, a non-diagonal Q
    'mimo': ([[0.1, 1.0, 0.0], [0.0, -0.2, 1.0], [-1.0, 0.3, -0.5]],
             [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 0.5], [0.2, 0.2]],
             [[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 0.5]]),
}


@pytest.mark.parametrize('name', sorted(GAMES))
def test_game_riccati_matches_scipy_above_the_bound(name):
    A, B, K, Q = GAMES[name]
    bound = attenuation_bound(A, B, K, Q)
    assert bound is not None and bound > 0
    for gamma in (bound * 1.05, bound * 2.0, 10.0 * bound + 1.0):
        ours = game_riccati(A, B, K, Q, gamma)
        theirs = scipy_game(A, B, K, Q, gamma)
        assert ours.ok and theirs is not None, (gamma, ours.reason)
        np.testing.assert_allclose(ours.P, theirs, rtol=1e-7, atol=1e-9)
        assert np.all(ours.closed_loop_eigenvalues.real < 0)


@pytest.mark.parametrize('name', sorted(GAMES))
def test_attenuation_bound_is_where_scipy_stops_solving(name):
    A, B, K, Q = GAMES[name]
    bound = attenuation_bound(A, B, K, Q)
    assert scipy_game(A, B, K, Q, bound * 1.001) is not None
    assert scipy_game(A, B, K, Q, bound * 0.999) is None
    assert not game_riccati(A, B, K, Q, bound * 0.999).ok
    assert not game_riccati(A, B, K, Q, bound * 0.5).ok


def test_known_bounds_and_lq_limit():
    # z_dot = u + k v with A = 0: gamma* = |k| / |b| exactly
    # (H has eigenvalues +-sqrt(Q(b^2 - k^2/g^2)))
    assert attenuation_bound([[0.0]], [[1.0]], [[3.0]], [[10.0]]) == pytest.approx(3.0, rel=1e-5)
    assert attenuation_bound([[0.0]], [[2.0]], [[3.0]], [[1.0]]) == pytest.approx(1.5, rel=1e-5)
    # no attack channel: any gamma; gamma = inf is the LQ problem (scipy's CARE)
    assert attenuation_bound([[0, 1], [0, 0]], [[0], [1]], [[0], [0]], np.eye(2)) == 0.0
    lq = game_riccati([[0, 1], [0, 0]], [[0], [1]], [[1], [1]], np.eye(2), math.inf)
    np.testing.assert_allclose(lq.P, scipy.linalg.solve_continuous_are(
        np.array([[0., 1], [0, 0]]), np.array([[0.], [1]]), np.eye(2), np.eye(1)), rtol=1e-9)
    # (Q, A) not detectable: no LQ solution either, so no bound (not gamma's fault)
    assert attenuation_bound([[0.0, 0.0], [0.0, 0.0]], [[0], [1]], [[1], [1]],
                             [[0.0, 0.0], [0.0, 1.0]]) is None


def test_imaginary_axis_is_reported():
    out = game_riccati([[0.0]], [[1.0]], [[3.0]], [[10.0]], 2.0)
    assert not out.ok and 'imaginary axis' in out.reason


def test_matrix_sign():
    H = np.array([[1.0, 2.0], [0.0, -3.0]])
    S = matrix_sign(H)
    np.testing.assert_allclose(S @ S, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(sorted(np.linalg.eigvals(S).real), [-1.0, 1.0], atol=1e-12)


# ---------------------------------------------------------------------------- scenarios

def test_error_games_of_the_formulations():
    comp = build(load_scenario(scenario_dir() / 'manipulator_game.yaml'))
    game = error_game(comp.plant, comp.formulation, 'identity')
    np.testing.assert_array_equal(game.A, [[0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(game.B, [[0.0], [1.0]])
    np.testing.assert_array_equal(game.K, [[1.0], [1.0]])
    comp = build(load_scenario(scenario_dir() / 'paper_manipulator.yaml'))
    game = error_game(comp.plant, comp.formulation, np.array([[10.0]]))
    np.testing.assert_array_equal(game.A, [[0.0]])
    assert game.B.tolist() == [[1.0]] and game.K.tolist() == [[3.0]]    # C beta = Lambda + 1
    # the paper's literal law (state error, no feedforward): nonlinear, no check
    comp = build(load_scenario(scenario_dir() / 'paper_literal.yaml'))
    assert error_game(comp.plant, comp.formulation, 'ggT') is None


def gamma_error(path_or_raw, overrides):
    with pytest.raises(ScenarioError) as info:
        load_scenario(path_or_raw, overrides)
    assert info.value.key == 'controller.gamma'
    return str(info.value)


def test_gamma_below_the_bound_is_a_scenario_error_naming_it():
    text = gamma_error(scenario_dir() / 'paper_manipulator.yaml', ['controller.gamma=2.5'])
    assert 'gamma* = 3' in text and 'no stabilising solution' in text
    load_scenario(scenario_dir() / 'paper_manipulator.yaml', ['controller.gamma=3.1'])
    bound = attenuation_bound(*GAMES['double_integrator'])
    text = gamma_error(scenario_dir() / 'manipulator_game.yaml',
                       [f'controller.gamma={bound * 0.98}'])
    assert f'{bound:.6g}' in text
    load_scenario(scenario_dir() / 'manipulator_game.yaml', [f'controller.gamma={bound * 1.02}'])
    linear = {'plant': {'type': 'linear', 'A': GAMES['unstable'][0], 'B': [[0.0], [1.0]],
                        'beta': [[0.5], [0.2]], 'x0': [1.0, 0.0]},
              'reference': {'type': 'zero'},
              'controller': {'basis': {'type': 'quadratic'}, 'gamma': 0.3}}
    assert 'gamma*' in gamma_error(linear, [])
    # every shipped scenario passes
    for path in scenario_dir().glob('*.yaml'):
        load_scenario(path)
