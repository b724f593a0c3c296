"""
Test the vectorised convergence block against the per-point loop it replaced.

The convergence block evaluates the basis at many points at once (core/convergence.py): its
numbers must be those of the per-point loop it replaced, to the bit, on the shipped scenarios'
runs and for a user's (``type: python``) basis, which is evaluated point by point.
"""
import numpy as np
import pytest
from rl_attack_control.core.convergence import (basis_domain, learned_value,
                                                normalised_regressors)
from rl_attack_control.core.scenario import load_scenario, PythonBasis
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir

# (scenario, overrides): Gaussian bases of one and two error components, quadratic bases of
# two and three, an attacked run, a baseline-free learner with its own law
CASES = [
    ('paper_manipulator', ['timing.duration=6']),
    ('paper_manipulator', ['timing.duration=1', 'timing.period=0.001']),
    ('paper_literal', ['timing.duration=6']),
    ('sensor_noise', ['timing.duration=6', 'controller.probing.until=6']),
    ('vl2010_nonlinear', ['timing.duration=4']),
    ('manipulator_game', ['timing.duration=4']),
    ('f16_zero_sum', ['timing.duration=4']),
]


def reference_regressors(formulation, basis, time, measured, u_hat, v_hat):
    """Return the rows of the per-step loop the block computed sigma_bar with."""
    rows = []
    for t, x, u, v in zip(time, measured, u_hat, v_hat):
        terms = formulation.evaluate(np.asarray(x, dtype=float), float(t))
        closed = terms.drift + terms.input_gain @ u + terms.adversary_gain @ v
        sigma = basis.jacobian(terms.error) @ closed
        rows.append(sigma / (sigma @ sigma + 1.0))
    return np.array(rows)


def reference_value(basis, critic, delta, grid):
    """Return the per-point V(e) of the definiteness check."""
    origin = basis.value(np.zeros(grid.shape[1]))
    return np.array([delta * (e @ e) + critic @ (basis.value(e) - origin) for e in grid])


def same_bits(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


class SineBasis:
    """A user's basis that is neither Gaussian nor quadratic: ``sin(k . e)`` for a few k."""

    def __init__(self, dimension):
        self.k = np.arange(1.0, 1.0 + 5 * dimension).reshape(5, dimension) / 3.0
        self.size = 5

    def value(self, e):
        return np.sin(self.k @ np.asarray(e, dtype=float))

    def jacobian(self, e):
        return np.cos(self.k @ np.asarray(e, dtype=float))[:, None] * self.k


def simulated(name, overrides):
    scenario = load_scenario(scenario_dir() / f'{name}.yaml', overrides)
    with np.errstate(over='ignore', invalid='ignore'):
        _, trace, comp = simulate(scenario)
    a = trace.arrays()
    steps = len(trace.time)
    parts = (a['time'], a['measured'].reshape(steps, -1), a['u_hat'].reshape(steps, -1),
             a['v_hat'].reshape(steps, -1))
    return scenario, comp, parts, a['error'].reshape(steps, -1), a['critic'][-1]


def grid_of(error, basis):
    """Points for V: the basis' domain (or the errors' box) on a grid, and the errors seen."""
    low, high = basis_domain(basis) or (-np.inf, np.inf)
    low = np.where(np.isfinite(low), low, error.min(axis=0))
    high = np.where(np.isfinite(high), high, error.max(axis=0))
    axes = [np.linspace(lo, hi, 41) for lo, hi in zip(np.broadcast_to(low, error.shape[1]),
                                                      np.broadcast_to(high, error.shape[1]))]
    grid = np.stack(np.meshgrid(*axes[:2], indexing='ij'), axis=-1).reshape(-1, len(axes[:2]))
    if error.shape[1] > 2:
        grid = np.hstack([grid, np.zeros((len(grid), error.shape[1] - 2))])
    return np.vstack([grid, error])


@pytest.mark.parametrize('name, overrides', CASES)
def test_the_batched_block_equals_the_per_point_loop(name, overrides):
    scenario, comp, parts, error, critic = simulated(name, overrides)
    basis, formulation = comp.controller.basis, comp.formulation
    with np.errstate(over='ignore', invalid='ignore'):
        got = normalised_regressors(formulation, basis, *parts)
        want = reference_regressors(formulation, basis, *parts)
    assert got.shape[0] == len(parts[0]) > 0
    assert same_bits(got, want)
    grid = grid_of(error, basis)
    delta = scenario['controller']['delta']
    rng = np.random.default_rng(3)
    for weights in (critic, rng.standard_normal(critic.size) * 5.0):
        assert same_bits(learned_value(basis, weights, delta, grid),
                         reference_value(basis, weights, delta, grid))


@pytest.mark.parametrize('name, overrides', [CASES[0], CASES[2], CASES[4]])
def test_a_python_basis_is_evaluated_point_by_point_to_the_same_numbers(name, overrides):
    scenario, comp, parts, error, _ = simulated(name, overrides)
    basis = PythonBasis(SineBasis(comp.formulation.dimension))
    got = normalised_regressors(comp.formulation, basis, *parts)
    assert same_bits(got, reference_regressors(comp.formulation, basis, *parts))
    assert np.all(np.isfinite(got)) and np.ptp(got) > 0.0
    grid = grid_of(error, comp.controller.basis)
    weights = np.linspace(-1.0, 2.0, basis.size)
    assert same_bits(learned_value(basis, weights, 0.5, grid),
                     reference_value(basis, weights, 0.5, grid))


def test_no_points_give_no_values():
    basis = PythonBasis(SineBasis(2))
    assert learned_value(basis, np.ones(5), 1.0, np.empty((0, 2))).shape == (0,)
