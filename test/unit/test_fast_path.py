"""
The fast paths of the core step against the generic ones.

The fast paths of the core step against the generic ones (controller.ScalarKernel,
Manipulator.rk4 and the scalar forms of formulations, bases and laws; SPEC §1.2-§1.5).

The fast paths compute the same formulas in another order, so "the same numbers" means equal to
rounding: every compared quantity agrees to 1e-12 relative (the norm of the difference over the
run, over the norm of the generic value). The generic path is the reference: it is the one the
ground-truth tests (test_ground_truth.py) hold to the known answers.
"""
import copy
import dataclasses
import math

import numpy as np
import pytest
from rl_attack_control.core import simulation
from rl_attack_control.core.bases import GaussianBasis, QuadraticBasis, scalar_jacobian_parts
from rl_attack_control.core.controller import ControlStep, ScalarControlStep
from rl_attack_control.core.formulations import TrackingFormulation
from rl_attack_control.core.laws import PaperLaw, policies, SynchronousLaw
from rl_attack_control.core.plants import LinearPlant, Manipulator, rk4_step
from rl_attack_control.core.references import PaperReference, ZeroReference
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.io.scenarios import scenario_dir

RTOL = 1e-12
SCENARIOS = sorted(scenario_dir().glob('*.yaml'))
STEP_FIELDS = ('effort', 'u_hat', 'v_hat', 'feedforward', 'probing', 'residual', 'error',
               'state_error', 'reference', 'critic', 'actor', 'adversary')


def relative(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = np.linalg.norm(b)
    return np.linalg.norm(a - b) / scale if scale > 0 else np.linalg.norm(a)


def assert_close(a, b, what):
    assert np.shape(a) == np.shape(b), f'{what}: shape {np.shape(a)} != {np.shape(b)}'
    error = relative(a, b)
    assert error <= RTOL, f'{what}: relative difference {error:.2e}'


def generic_simulate(scenario, monkeypatch):
    """Simulate with the controller's generic step and the generic RK4 of f + g u + beta v."""
    real_build, real_sim = simulation.build, simulation.PlantSimulator

    def generic_build(s):
        comp = real_build(s)
        comp.controller.fast_path = False
        return comp

    with monkeypatch.context() as m:
        m.setattr(simulation, 'build', generic_build)
        m.setattr(simulation, 'PlantSimulator',
                  lambda *a, **kw: real_sim(*a, **{**kw, 'fast': False}))
        return simulation.simulate(scenario)


def compare_runs(scenario, monkeypatch, min_steps=30):
    fast_metrics, fast, fast_comp = simulation.simulate(scenario)
    slow_metrics, slow, slow_comp = generic_simulate(scenario, monkeypatch)
    # the kernel ran exactly where it applies, and never on the reference run
    assert (fast_comp.controller._kernel is not None) == fast_comp.formulation.scalar
    assert slow_comp.controller._kernel is None
    fast_rows, slow_rows = fast.arrays(), slow.arrays()
    assert fast_rows.keys() == slow_rows.keys()
    for name in fast_rows:
        assert_close(fast_rows[name], slow_rows[name], f'trace.{name}')
    for key in ('rms_error', 'rms_error_late', 'max_abs_error_late', 'cost'):
        assert_close(fast_metrics[key], slow_metrics[key], key)
    assert fast_metrics['steps'] == slow_metrics['steps'] >= min_steps
    assert fast_metrics['weight_guard_events'] == slow_metrics['weight_guard_events']
    return fast_comp


@pytest.mark.parametrize('path', SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenario_fast_equals_generic(path, monkeypatch):
    compare_runs(load_scenario(path, ['timing.duration=3']), monkeypatch)


def compressed(path, duration=3.0):
    """
    Return the scenario with its whole schedule squeezed into ``duration`` seconds.

    The scenario with its whole schedule (attack windows, delays, bursts, recording, probing)
    squeezed into ``duration`` seconds at a 0.01 s period: a few hundred steps in which every
    attack acts and the probing switches off.
    """
    scenario = load_scenario(path)
    factor = duration / scenario['timing']['duration']
    scenario['timing'].update(duration=duration, period=min(scenario['timing']['period'], 0.01))
    scenario['controller']['probing']['until'] *= factor
    for attack in scenario['attack']:
        for key in ('start', 'stop', 'record_start', 'record_stop', 'delay', 'burst_on',
                    'burst_off'):
            if attack.get(key) is not None:
                attack[key] *= factor
    return load_scenario(scenario)


@pytest.mark.parametrize('path', SCENARIOS, ids=lambda p: p.stem)
def test_compressed_scenario_fast_equals_generic(path, monkeypatch):
    compare_runs(compressed(path), monkeypatch, min_steps=300)


@pytest.mark.parametrize('overrides', [
    ['controller.effort_limit=3.0'],                      # saturates at the start
    ['controller.Q=ggT', 'controller.delta=1.0'],
    ['controller.law=paper', 'controller.gains={critic: 1.0, actor: 0.5, adversary: 0.5}'],
    ['controller.basis.width=1.7'],
    # without the feedforward the weights wander to hundreds and the run turns sensitive: a
    # 1e-15 change of x0 alone moves the generic run by 1e-12 within 3 s, so compare 1 s
    ['controller.feedforward=none', 'timing.duration=1'],
    ['controller.max_weight_norm=0.5', 'controller.initial_weights=0.3'],   # the guard trips
], ids=['effort_limit', 'ggT', 'paper_law', 'width', 'no_feedforward', 'guard'])
def test_kernel_options_fast_equal_generic(overrides, monkeypatch):
    scenario = load_scenario(scenario_dir() / 'paper_manipulator.yaml',
                             ['timing.period=0.01', 'timing.duration=3'] + overrides)
    comp = compare_runs(scenario, monkeypatch, min_steps=100)
    assert comp.controller._kernel is not None
    if overrides[0].startswith('controller.max_weight_norm'):
        assert comp.controller.guard.events > 0


# ------------------------------------------------------------------ one step, random inputs

def controller_pair(overrides=(), base='paper_manipulator.yaml'):
    scenario = load_scenario(scenario_dir() / base, list(overrides))
    fast, slow = build(scenario).controller, build(scenario).controller
    slow.fast_path = False
    return fast, slow


def set_weights(controllers, rng, scale=1.0):
    size = controllers[0].critic.size
    values = [scale * rng.normal(size=size) for _ in range(3)]
    for c in controllers:
        c.critic, c.actor, c.adversary = (v.copy() for v in values)


def assert_steps_equal(a, b):
    assert type(a) is ScalarControlStep and type(b) is ControlStep
    assert a.step == b.step and a.time == b.time
    assert a.saturated == b.saturated and a.guard_events == b.guard_events
    for name in STEP_FIELDS:
        assert_close(getattr(a, name), getattr(b, name), name)


SCALAR_CASES = {
    'recommended': [],
    'paper_law': ['controller.law=paper'],
    'ggT_saturating': ['controller.Q=ggT', 'controller.effort_limit=0.5'],
    'identity_no_feedforward': ['controller.Q=identity', 'controller.feedforward=none',
                                'controller.basis.width=0.6', 'controller.filter_gain=0.7'],
}


@pytest.mark.parametrize('case', SCALAR_CASES, ids=list(SCALAR_CASES))
def test_random_states_and_weights(case):
    """
    Compare the paths with fresh random weights for every step.

    Fresh random weights for every step: a vector the guard has just put on its ball sits
    on the boundary, where rounding alone decides whether the next step trips it again.
    """
    rng = np.random.default_rng(11)
    fast, slow = controller_pair(SCALAR_CASES[case])
    for k in rng.integers(0, 400, size=200):
        set_weights((fast, slow), rng, scale=rng.choice([0.01, 1.0, 5.0, 60.0]))
        x = rng.normal(scale=3.0, size=2)
        assert_steps_equal(fast.step(int(k), x), slow.step(int(k), x))
        for name in ('critic', 'actor', 'adversary'):
            assert_close(getattr(fast, name), getattr(slow, name), f'updated {name}')
    assert fast.guard.events == slow.guard.events


def scalar_linear_scenario(basis):
    return {'plant': {'type': 'linear', 'A': [[-0.5]], 'B': [[2.0]], 'beta': [[0.7]],
                      'x0': [1.5]},
            'reference': {'type': 'zero'},
            'controller': {'basis': basis, 'delta': 0.5, 'gamma': 4.0, 'Q': [[3.0]],
                           'initial_weights': 0.2, 'probing': {'amplitude': 0.3, 'until': 1.0}},
            'timing': {'period': 0.01, 'duration': 2.0}}


@pytest.mark.parametrize('basis', [{'type': 'quadratic'},
                                   {'type': 'gaussian', 'centres': [-1.0, 0.0, 0.4, 2.0],
                                    'width': 0.8}], ids=['quadratic', 'gaussian'])
def test_scalar_linear_plant_state_error(basis, monkeypatch):
    """Ne = n = 1 (``error: state``), a basis without its own scalar forms, unequal centres."""
    scenario = load_scenario(scalar_linear_scenario(basis))
    comp = compare_runs(scenario, monkeypatch)
    assert comp.controller._kernel is not None
    rng = np.random.default_rng(5)
    fast, slow = build(scenario).controller, build(scenario).controller
    slow.fast_path = False
    for k in range(50):
        set_weights((fast, slow), rng)
        x = rng.normal(size=1)
        assert_steps_equal(fast.step(k, x), slow.step(k, x))


@pytest.mark.filterwarnings('ignore::RuntimeWarning')     # numpy's, on the generic path
def test_non_finite_state_gives_the_generic_answer():
    fast, slow = controller_pair()
    for x in ([np.inf, 0.0], [0.3, np.nan], [np.nan, np.inf]):
        a, b = fast.step(7, np.array(x)), slow.step(7, np.array(x))
        for name in STEP_FIELDS:
            np.testing.assert_array_equal(np.isnan(getattr(a, name)), np.isnan(getattr(b, name)))
        assert fast.guard.events == slow.guard.events > 0
        for name in ('critic', 'actor', 'adversary'):
            assert np.all(np.isfinite(getattr(fast, name)))
            assert_close(getattr(fast, name), getattr(slow, name), name)


def test_changing_the_controller_between_steps():
    """
    Check that changing the controller between steps is seen by the kernel.

    Assigning a field drops the kernel; the next step compiles from the new values; weights
    changed in place are the kernel's own; a copy does not share the original's weights.
    """
    rng = np.random.default_rng(2)
    fast, slow = controller_pair(['timing.period=0.01'])
    x = np.array([0.5, -0.2])
    changes = [('delta', 1.5), ('gamma', 7.0), ('Q', 'ggT'), ('period', 0.02),
               ('effort_limit', 0.4), ('critic', rng.normal(size=12)),
               ('law', SynchronousLaw(critic=5.0, actor=1.0, adversary=3.0, coupling=0.5))]
    for k, (name, value) in enumerate(changes):
        assert_steps_equal(fast.step(k, x), slow.step(k, x))
        setattr(fast, name, copy.deepcopy(value))
        setattr(slow, name, copy.deepcopy(value))
        assert fast._kernel is None
    assert_steps_equal(fast.step(50, x), slow.step(50, x))
    fast.law.actor_rate = slow.law.actor_rate = 0.1          # state of an object: read each step
    fast.actor[:3] = slow.actor[:3] = 0.25                   # in place: the kernel's own rows
    assert_steps_equal(fast.step(51, x), slow.step(51, x))
    twin = copy.copy(fast)
    assert twin._kernel is None
    before = fast.critic.copy()
    twin.step(52, x)
    np.testing.assert_array_equal(fast.critic, before)
    assert_steps_equal(fast.step(52, x), slow.step(52, x))
    assert_close(twin.critic, fast.critic, 'copy')


def test_scalar_control_step_fields():
    fast, slow = controller_pair()
    out = fast.step(3, np.array([1.0, 0.5]))
    assert isinstance(out, ControlStep)
    for name in STEP_FIELDS:
        value = getattr(out, name)
        if name != 'residual':
            assert isinstance(value, np.ndarray) and value.dtype == float, name
            assert getattr(out, name) is value                  # built once
    assert out.state_error.shape == out.reference.shape == (2,)
    assert out.effort.shape == out.u_hat.shape == out.error.shape == (1,)
    replaced = dataclasses.replace(out, step=9)
    assert replaced.step == 9 and replaced.effort is out.effort
    names = [f.name for f in dataclasses.fields(ControlStep)]
    assert [f.name for f in dataclasses.fields(out)] == names


# ------------------------------------------------------------------ the pieces

@pytest.mark.filterwarnings('ignore::RuntimeWarning')     # numpy's sin(inf), last line
@pytest.mark.parametrize('substeps', [1, 2, 4])
def test_manipulator_rk4_equals_generic_rk4(substeps):
    rng = np.random.default_rng(substeps)
    for _ in range(200):
        plant = Manipulator(rng.uniform(0.5, 2.0), rng.uniform(0.0, 3.0), rng.uniform(0.0, 20.0),
                            tuple(rng.normal(size=2)))
        x, u, v = rng.normal(scale=3.0, size=2), rng.normal(scale=5.0, size=1), rng.normal(size=1)
        period = rng.choice([0.001, 0.01, 0.1])
        assert_close(plant.rk4(x, u, v, period, substeps),
                     rk4_step(plant, x, u, v, period, substeps, fast=False), 'rk4')
    assert np.all(np.isnan(Manipulator().rk4(np.array([np.inf, 0.0]), np.zeros(1), np.zeros(1),
                                             0.1, 2)))


def test_plant_simulator_paths_agree():
    rng = np.random.default_rng(4)
    plant = Manipulator()
    fast = simulation.PlantSimulator(plant, [4.0, 2.0], 0.05, 3)
    slow = simulation.PlantSimulator(plant, [4.0, 2.0], 0.05, 3, fast=False)
    for _ in range(300):
        u, v = rng.normal(scale=4.0, size=1), rng.normal(size=1)
        assert_close(fast.advance(u, v), slow.advance(u, v), 'state')
    fast.advance([0.5], [0.1]), slow.advance([0.5], [0.1])        # lists are converted
    assert_close(fast.state, slow.state, 'state')


@pytest.mark.parametrize('error, feedforward', [('filtered', 'model'), ('filtered', 'none'),
                                                ('state', 'model')])
def test_scalar_evaluator_equals_evaluate(error, feedforward):
    rng = np.random.default_rng(8)
    if error == 'state':
        plant, reference = LinearPlant([[0.3]], [[1.5]], [[0.4]]), ZeroReference(1)
    else:
        plant, reference = Manipulator(1.3, 0.7, 9.0, (0.5, 1.0)), PaperReference()
    form = TrackingFormulation(plant, reference, error, feedforward, filter_gain=1.7)
    assert form.scalar
    evaluate = form.scalar_evaluator()
    for _ in range(100):
        x, t = rng.normal(scale=2.0, size=plant.n), rng.uniform(0, 30)
        terms = form.evaluate(x, t)
        eta, x_d, e, drift, u_ff = evaluate(x.tolist(), t)
        assert_close(eta, terms.state_error, 'eta')
        assert_close(x_d, terms.reference, 'x_d')
        assert_close([e], terms.error, 'e')
        assert_close([drift], terms.drift, 'F')
        assert_close([u_ff], terms.feedforward, 'u_ff')


@pytest.mark.parametrize('basis', [GaussianBasis(np.linspace(-4, 4, 12)),
                                   GaussianBasis([-2.0, 0.1, 3.0], width=1.9), QuadraticBasis(1)],
                         ids=['paper', 'wide', 'quadratic'])
def test_scalar_jacobians(basis):
    column, factor = scalar_jacobian_parts(basis)
    for e in np.random.default_rng(1).normal(scale=3.0, size=50):
        dS = basis.jacobian(np.array([e]))[:, 0]
        assert_close(factor * np.array(column(float(e))), dS, 'parts')
        if hasattr(basis, 'scalar_jacobian'):
            assert_close(basis.scalar_jacobian(float(e)), dS, 'scalar_jacobian')
    if isinstance(basis, GaussianBasis) and basis.width == 1.0:
        assert factor == -2.0       # a power of two: the kernel's rescaling is exact


@pytest.mark.parametrize('law', [
    SynchronousLaw(critic=20.0, actor=2.0, adversary=3.0, coupling=0.7),
    PaperLaw(critic=1.0, actor=0.5, adversary=2.0),
], ids=['synchronous', 'paper'])
def test_scalar_rates_equal_rates(law):
    """W_dot = c s - k (W - Wc) (laws' scalar form) is the array law's rate."""
    rng = np.random.default_rng(6)
    basis = GaussianBasis(np.linspace(-4, 4, 12))
    form = TrackingFormulation(Manipulator(), PaperReference(), 'filtered', 'model', 2.0)
    delta, gamma, Q = 0.8, 6.0, np.array([[2.5]])
    for _ in range(50):
        terms = form.evaluate(rng.normal(scale=2.0, size=2), rng.uniform(0, 10))
        dS = basis.jacobian(terms.error)
        weights = [rng.normal(size=12) for _ in range(3)]
        pol = policies(terms, dS, weights, delta, gamma, Q)
        s = dS[:, 0]
        dots = (s @ weights[0], s @ weights[1], s @ weights[2], s @ s)
        policy = (pol.u_hat[0], pol.v_hat[0], pol.value_gradient[0], pol.closed_loop_drift[0],
                  pol.residual)
        G, K = terms.input_gain[0, 0], terms.adversary_gain[0, 0]
        c_c, c_a, c_v, k_a, k_v = law.scalar_rates(dots, policy, G, K, gamma)
        expected = law.rates(pol, terms, weights, gamma)
        assert_close(c_c * s, expected[0], 'critic rate')
        assert_close(c_a * s - k_a * (weights[1] - weights[0]), expected[1], 'actor rate')
        assert_close(c_v * s - k_v * (weights[2] - weights[0]), expected[2], 'adversary rate')
    assert math.isfinite(c_c)
