"""Baseline laws of SPEC §7 (core/baselines.py): computed torque and the H-infinity policy."""
import math

import numpy as np
import pytest
from rl_attack_control.core.baselines import BaselineError, make_baseline_policy
from rl_attack_control.core.formulations import TrackingFormulation
from rl_attack_control.core.plants import Manipulator
from rl_attack_control.core.references import PaperReference
from rl_attack_control.core.safety import game_riccati
from rl_attack_control.core.scenario import build, load_scenario, ScenarioError
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir

PAPER = scenario_dir() / 'paper_manipulator.yaml'


def manipulator_formulation(error='filtered', feedforward='model', lam=2.0):
    plant = Manipulator(1.5, 2.0, 10.0, (1.0, 1.0))
    return plant, TrackingFormulation(plant, PaperReference(), error, feedforward, lam)


def test_computed_torque_makes_the_error_dynamics_the_pd_law():
    plant, formulation = manipulator_formulation()
    policy = make_baseline_policy('computed_torque', plant, formulation,
                                  gains={'kp': 16.0, 'kd': 8.0})
    reference = PaperReference()
    rng = np.random.default_rng(3)
    for _ in range(20):
        t, x = float(rng.uniform(0, 20)), rng.uniform(-4, 4, size=2)
        u = policy(t, x)
        xdot = plant.f(x) + plant.g(x) @ u
        eta = x - reference.state(t)
        eta_dot = xdot - reference.rate(t)
        assert eta_dot[0] == pytest.approx(eta[1], abs=1e-12)
        assert eta_dot[1] == pytest.approx(-16.0 * eta[0] - 8.0 * eta[1], abs=1e-9)


def test_computed_torque_tracks_as_the_closed_form_of_its_error_ode():
    # e'' + 8 e' + 16 e = 0 from e(0), e'(0): e(t) = (e0 + (e0' + 4 e0) t) exp(-4 t); a short
    # period makes the zero-order hold a small perturbation of the continuous law
    scenario = load_scenario(PAPER, ['controller.law=computed_torque',
                                     'controller.gains={kp: 16.0, kd: 8.0}',
                                     'timing.period=0.001', 'timing.duration=2.0'])
    metrics, trace, _ = simulate(scenario)
    arrays = trace.arrays()
    e0, e0_dot = arrays['state_error'][0]
    t = arrays['time']
    expected = (e0 + (e0_dot + 4.0 * e0) * t) * np.exp(-4.0 * t)
    assert np.max(np.abs(arrays['state_error'][:, 0] - expected)) < 2e-2 * abs(e0)
    assert metrics['weights_final'] == {'critic': [], 'actor': [], 'adversary': []}
    assert metrics['weights_converged_at'] is None and metrics['finite']


def test_hinf_policy_is_the_scalar_game_solution_of_the_paper_scenario():
    # z_dot = G u + K v with G = 1/J = 1, K = Lambda beta_1 + beta_2 = 3, Q = 10, gamma = 10:
    # 10 - P^2 (G^2 - K^2 / gamma^2) = 0
    scenario = load_scenario(PAPER, ['controller.law=hinf'])
    policy = build(scenario).controller.policy
    P = math.sqrt(10.0 / (1.0 - 9.0 / 100.0))
    assert policy.P[0, 0] == pytest.approx(P, rel=1e-9)
    x, t = np.array([1.0, -0.5]), 0.3
    action = policy.evaluate(t, x)
    z = action.error[0]
    assert action.feedback[0] == pytest.approx(-P * z, rel=1e-9)
    assert action.v_hat[0] == pytest.approx(3.0 * P * z / 100.0, rel=1e-9)
    assert action.residual == pytest.approx(0.0, abs=1e-9 * (1 + z * z))


def test_hinf_on_the_double_integrator_equals_the_game_riccati_solution():
    plant, formulation = manipulator_formulation('state', 'model')
    policy = make_baseline_policy('hinf', plant, formulation, Q='identity', gamma=4.0)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0 / 1.5]])
    K = np.array([[1.0], [1.0]])
    P = game_riccati(A, B, K, np.eye(2), 4.0).P
    np.testing.assert_allclose(policy.P, P, rtol=1e-9, atol=1e-12)
    action = policy.evaluate(1.0, np.array([0.3, 0.2]))
    np.testing.assert_allclose(action.feedback, -(B.T @ P @ action.error), rtol=1e-12)
    assert abs(action.residual) < 1e-9


def test_learner_converges_to_the_hinf_policy_on_the_paper_scenario():
    learner, _, _ = simulate(load_scenario(PAPER))
    fixed, _, _ = simulate(load_scenario(PAPER, ['controller.law=hinf']))
    np.testing.assert_allclose(learner['rms_error_late'], fixed['rms_error_late'], rtol=0.05)


def test_baselines_respect_the_effort_limit():
    scenario = load_scenario(PAPER, ['controller.law=computed_torque',
                                     'controller.effort_limit=3.0'])
    out = build(scenario).controller.step(0, np.array([4.0, 2.0]))
    assert out.saturated and abs(out.effort[0]) == 3.0
    assert out.critic.size == 0 and out.probing.tolist() == [0.0]


@pytest.mark.parametrize('overrides, key', [
    (['controller.law=computed_torque', 'controller.gains.kp=-1'], 'controller.gains.kp'),
    (['controller.law=computed_torque', 'controller.gains.kd=fast'], 'controller.gains.kd'),
    (['controller.law=computed_torque', 'controller.gains.kp=[1, 2]'], 'controller.gains.kp'),
    (['controller.law=computed_torque', 'controller.gains.kq=1'], 'controller.gains.kq'),
    (['controller.law=hinf', 'controller.gains.critic=oops'], 'controller.gains.critic'),
    (['controller.law=synchronous', 'controller.gains.kp=0'], 'controller.gains.kp'),
    (['controller.law=hinf', 'controller.error=state', 'controller.feedforward=none',
      'controller.Q=identity'],
     'controller.law'),
])
def test_bad_baseline_settings_name_the_key(overrides, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER, overrides)
    assert info.value.key == key
    assert str(info.value).startswith(key + ':')


def test_computed_torque_needs_a_mechanical_plant():
    raw = {'plant': {'type': 'linear', 'A': [[-1.0]], 'B': [[1.0]], 'beta': [[1.0]],
                     'x0': [1.0]},
           'controller': {'law': 'computed_torque', 'basis': {'type': 'quadratic'}}}
    with pytest.raises(ScenarioError) as info:
        load_scenario(raw)
    assert info.value.key == 'controller.law' and 'even n' in str(info.value)
    raw['controller']['law'] = 'hinf'
    metrics, _, _ = simulate(load_scenario(raw))
    assert metrics['finite'] and metrics['weights_final']['critic'] == []


def test_make_baseline_policy_refuses_a_learning_law():
    plant, formulation = manipulator_formulation()
    with pytest.raises(BaselineError) as info:
        make_baseline_policy('synchronous', plant, formulation)
    assert info.value.key == 'controller.law'


def test_resolved_baseline_scenario_keeps_only_its_gains_and_reloads_silently():
    scenario = load_scenario(PAPER, ['controller.law=computed_torque'])
    assert scenario['controller']['gains'] == {'kp': 25.0, 'kd': 10.0}
    notes = []
    again = load_scenario(scenario, notes=notes)
    assert again == scenario and notes == []
