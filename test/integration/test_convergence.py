"""
Learning that converges from many admissible starts with the default gains.

Learning that converges from many admissible starts with the default gains, and says when it
has not (issue 16; docs/method.md, "Default gains and convergence").
"""
import json
import subprocess
import sys

from hypothesis import assume, given, HealthCheck, Phase, settings, strategies as st
import numpy as np
import pytest
from rl_attack_control.core.bases import GaussianBasis, QuadraticBasis
from rl_attack_control.core.convergence import (basis_domain, is_critic_definite,
                                                minimum_excitation)
from rl_attack_control.core.scenario import DEFAULT_GAINS, load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir
import scipy.linalg

VL2010 = scenario_dir() / 'vl2010_nonlinear.yaml'
VL2010_CRITIC = np.array([0.5, 0.0, 1.0])
TOLERANCE = 0.02


def relative_error(weights, target):
    return float(np.linalg.norm(np.asarray(weights) - target) / np.linalg.norm(target))


def vl2010_linearised(weights):
    """Return the VL2010 closed loop under u = -1/2 g' dS' W, linearised at 0 (cos 0 + 2 = 3)."""
    _, w2, w3 = weights
    return np.array([[-1.0, 1.0], [-0.5 - 4.5 * w2, 4.0 - 9.0 * w3]])


# admissible initial policies u = -(c/2)(w2 x1 + 2 w3 x2); the last three lie on the edge of
# admissibility (the slowest closed-loop eigenvalue's real part in parentheses)
VL2010_STARTS = [
    [1.0, 1.0, 1.0],
    [0.5, 0.0, 0.5],       # a start the default gains must converge from (issue 16)
    [0.0, 1.0, 0.5],
    [3.0, 3.0, 3.0],
    [0.0, 0.0, 0.4],       # (-0.3)
    [0.0, 0.3, 0.36],      # (-0.12)
    [0.0, 0.6, 0.34],      # (-0.03)
]


@pytest.mark.parametrize('start', VL2010_STARTS)
def test_vl2010_converges_from_admissible_starts_with_default_gains(start):
    slowest = max(np.linalg.eigvals(vl2010_linearised(start)).real)
    assert slowest < 0.0, 'the start must be admissible'
    scenario = load_scenario(VL2010, [f'controller.initial_weights={start}',
                                      'timing.duration=120', 'controller.probing.until=100'])
    assert scenario['controller']['gains'] == DEFAULT_GAINS['synchronous']
    metrics, _, _ = simulate(scenario)
    assert relative_error(start, VL2010_CRITIC) > 0.2       # the answer is not the start
    assert relative_error(metrics['weights_final']['critic'], VL2010_CRITIC) < TOLERANCE
    assert relative_error(metrics['weights_final']['actor'], VL2010_CRITIC) < TOLERANCE
    assert metrics['convergence']['critic_definite'] is True
    assert metrics['convergence']['warnings'] == []


def test_the_vl2010_starts_reach_the_edge_of_admissibility():
    """The sweep is not of easy starts only: its last ones have a closed-loop pole near 0."""
    slowest = [max(np.linalg.eigvals(vl2010_linearised(s)).real) for s in VL2010_STARTS]
    assert max(slowest) > -0.05 and sum(v > -0.35 for v in slowest) >= 3


def game_riccati(A, B, K, Q, gamma):
    """Stabilising P of A'P + PA + Q - P B B' P + P K K' P / gamma^2 = 0, or None."""
    try:
        P = scipy.linalg.solve_continuous_are(
            A, np.hstack([B, K]), Q, np.diag([1.0] * B.shape[1] + [-gamma ** 2] * K.shape[1]))
    except (np.linalg.LinAlgError, ValueError):
        return None
    residual = A.T @ P + P @ A + Q - P @ B @ B.T @ P + P @ K @ K.T @ P / gamma ** 2
    closed = A - B @ B.T @ P + K @ K.T @ P / gamma ** 2
    if np.abs(residual).max() > 1e-8 or np.max(np.linalg.eigvals(closed).real) >= 0.0 \
            or np.min(np.linalg.eigvalsh((P + P.T) / 2)) <= 0.0:
        return None
    return P


entries = st.floats(-2.0, 2.0, allow_nan=False).map(lambda v: round(v, 2))


@st.composite
def zero_sum_games(draw):
    """
    Draw random 2-state zero-sum games with an admissible initial policy.

    A random 2-state game with one input and one attack channel that has a stabilising
    game-Riccati solution for the drawn gamma, and an admissible initial policy: the LQR gain
    of another Q0, times a factor in [0.6, 3] (inside LQR's gain margin [1/2, inf)).

    The input drives the second state and the first is reached through |A12| >= 0.5: a mode
    the input barely reaches makes the critic's excitation, and so its convergence, arbitrarily
    slow (docs/results.md gives a drawn example).
    """
    A = np.array([[draw(entries), draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(0.5, 2.0))],
                  [draw(entries), draw(entries)]])
    B = np.array([[0.0], [draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(0.5, 1.5))]])
    K = np.array([[draw(st.floats(-1.0, 1.0))], [draw(st.floats(-1.0, 1.0))]])
    Q = np.diag([draw(st.floats(0.5, 2.0)), draw(st.floats(0.5, 2.0))])
    gamma = draw(st.floats(2.0, 5.0))
    P = game_riccati(A, B, K, Q, gamma)
    assume(P is not None and np.max(np.abs(P)) < 20.0)
    P0 = scipy.linalg.solve_continuous_are(A, B, np.diag([draw(st.floats(0.2, 5.0))] * 2),
                                           np.eye(1))
    P0 = P0 * draw(st.floats(0.6, 3.0))
    assert np.max(np.linalg.eigvals(A - B @ B.T @ P0).real) < 0.0
    return A, B, K, Q, gamma, P, P0


# a handful of fixed examples (derandomized, no database: CI draws the same ones every time),
# not shrunk: a failure prints its game as drawn
@settings(max_examples=4, deadline=None, derandomize=True, database=None,
          phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(zero_sum_games())
def test_random_zero_sum_games_converge_to_the_game_riccati_with_default_gains(game):
    A, B, K, Q, gamma, P, P0 = game
    basis = QuadraticBasis(2)
    start = basis.weights_from_matrix(P0).tolist()
    raw = {
        'plant': {'type': 'linear', 'A': A.tolist(), 'B': B.tolist(), 'beta': K.tolist(),
                  'x0': [1.0, -0.5]},
        'reference': {'type': 'zero'},
        # the initial pair is (u0, v = 0): admissible whatever the adversary could do later
        'controller': {'basis': {'type': 'quadratic'}, 'delta': 0.0, 'gamma': gamma,
                       'Q': Q.tolist(), 'initial_weights': {'critic': start, 'actor': start},
                       'probing': {'amplitude': 2.0, 'until': 160.0}},
        # a start four times the answer needs about 150 s (docs/results.md)
        'timing': {'period': 0.01, 'duration': 200.0, 'substeps': 2},
    }
    metrics, _, _ = simulate(load_scenario(raw))
    target = basis.weights_from_matrix(P)
    assert metrics['finite']
    assert relative_error(metrics['weights_final']['critic'], target) < TOLERANCE
    assert relative_error(metrics['weights_final']['adversary'], target) < TOLERANCE
    assert metrics['convergence']['critic_definite'] is True


# ---------------------------------------------------------------- the diagnostics themselves

def test_critic_definite_follows_the_eigenvalues_of_the_quadratic_critic():
    basis = QuadraticBasis(2)
    assert is_critic_definite(basis, [0.5, 0.0, 1.0], 0.0, None)
    # [0.93, -1.04, 0.10]: the stuck critic, P = [[0.93, -0.52], [-0.52, 0.10]]
    assert not is_critic_definite(basis, [0.93, -1.04, 0.10], 0.0, None)
    # delta adds delta I to P
    assert is_critic_definite(basis, [0.93, -1.04, 0.10], 1.0, None)


def test_critic_definite_on_a_grid_for_the_gaussian_basis():
    basis = GaussianBasis(np.linspace(-4.0, 4.0, 12), 1.0)
    box = (np.array([-4.0]), np.array([4.0]))
    assert is_critic_definite(basis, np.zeros(12), 1.0, box)      # V = e^2
    weights = np.zeros(12)
    weights[6] = -5.0        # a dip at c = 0.36: V < 0 there with delta = 1
    assert not is_critic_definite(basis, weights, 1.0, box)
    assert basis_domain(basis) == (-4.0, 4.0)


def test_excitation_min_is_the_smallest_eigenvalue_of_the_windowed_gram():
    t = np.arange(0, 20.0, 0.01)
    rich = np.stack([np.sin(t), np.cos(t)], axis=1)             # Gram -> I / 2
    assert minimum_excitation(rich, 629) == pytest.approx(0.5, abs=0.01)
    poor = np.stack([np.sin(t), 2 * np.sin(t)], axis=1)         # rank one
    assert minimum_excitation(poor, 629) == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------- simulate says so

def simulate_cli(tmp_path, scenario, *overrides):
    out = tmp_path / 'metrics.json'
    args = [sys.executable, '-m', 'rl_attack_control.cli', 'simulate', str(scenario),
            '--metrics', str(out)]
    for override in overrides:
        args += ['--set', override]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    return done, json.loads(out.read_text())


def test_simulate_of_a_learner_that_has_not_converged_says_so(tmp_path):
    """Gains that leave the critic indefinite from this start (issue 16): simulate says so."""
    done, metrics = simulate_cli(
        tmp_path, VL2010, 'controller.initial_weights=[0.5, 0.0, 0.5]',
        'controller.gains={critic: 20, actor: 2, adversary: 2, coupling: 1}',
        'timing.duration=10', 'controller.probing.until=8')
    block = metrics['convergence']
    assert block['critic_definite'] is False
    assert 'rl-attack-control: warning: the critic is not definite' in done.stderr
    assert block['warnings'] and set(block) >= {'excitation_min', 'critic_definite',
                                                'hji_residual_late', 'outside_basis_domain_s'}


def test_simulate_of_a_converged_learner_does_not_warn(tmp_path):
    done, metrics = simulate_cli(tmp_path, VL2010)
    assert 'warning' not in done.stderr, done.stderr
    block = metrics['convergence']
    assert block['critic_definite'] is True and block['warnings'] == []
    assert block['outside_basis_domain_s'] == 0.0 and block['excitation_min'] > 0.0
    assert block['hji_residual_late'] < 1e-3
    assert relative_error(metrics['weights_final']['critic'], VL2010_CRITIC) < TOLERANCE


def test_the_paper_basis_left_is_a_warning_and_auto_options_cover_the_error(tmp_path):
    """
    The paper's RBFs in [-4, 4] against a filtered error starting at 12.9: said.

    ``extend: auto`` adds centres at the paper's spacing up to +-12.9, ``scale: auto`` stretches
    the twelve: both cover it (docs/results.md gives the figures).
    """
    paper = scenario_dir() / 'paper_manipulator.yaml'
    done, metrics = simulate_cli(tmp_path, paper)
    assert metrics['convergence']['outside_basis_domain_s'] > 0.0
    assert "warning: the learner's error spent" in done.stderr
    assert min(metrics['weights_final']['critic']) < -20.0      # the issue's -43 weight

    extended = load_scenario(paper, ['controller.basis.extend=auto'])
    centres = extended['controller']['basis']['centres']
    assert len(centres) == 38 and centres[-1] >= 12.857 and centres[0] <= -12.857
    assert np.allclose(np.diff(centres), 8.0 / 11.0)
    assert load_scenario(extended) == extended                  # resolved: the same again
    got, _, _ = simulate(extended)
    assert got['convergence']['outside_basis_domain_s'] == 0.0
    assert got['convergence']['critic_definite'] is True
    assert max(abs(w) for w in got['weights_final']['critic']) < 1.0
    # the tracking is unchanged (equal to four digits at T = 0.1 s)
    assert got['rms_error_late'][0] <= 1.001 * metrics['rms_error_late'][0]

    scaled = load_scenario(paper, ['controller.basis.scale=auto'])
    assert scaled['controller']['basis']['scale'] == pytest.approx(12.857142857142858 / 4.0)
    got, _, _ = simulate(scaled)
    assert got['convergence']['outside_basis_domain_s'] == 0.0
    assert max(abs(w) for w in got['weights_final']['critic']) < 5.0
    # its weights settle only after the probing stopped at 4 s: said
    assert got['weights_converged_at'] > 4.0
    assert any(w.startswith('excitation was lost before the weights settled')
               for w in got['convergence']['warnings'])
