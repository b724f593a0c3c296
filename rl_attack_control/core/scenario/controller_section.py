"""
The ``controller`` section of a scenario (SPEC §5): law, error, gains, weights, probing.

Its ``basis`` is :mod:`.basis_section`'s; the default gains of each law are
:func:`default_gains` (docs/method.md, "Default gains and convergence").
"""
from __future__ import annotations

import math

import numpy as np

from .basis_section import _check_basis, basis_scale_for, extended_centres, gaussian_basis
from .checks import _array, _choice, _mapping, _number, _section, ScenarioError
from .python_objects import _probe
from ..baselines import (BASELINE_GAIN_KEYS, BASELINE_LAWS, BaselineError,
                         DEFAULT_BASELINE_GAINS, make_baseline_policy)
from ..formulations import TrackingFormulation
from ..laws import LAWS
from ..safety import check_gamma


CONTROLLER_KEYS = ('law', 'error', 'feedforward', 'filter_gain', 'basis', 'delta', 'gamma', 'Q',
                   'gains', 'initial_weights', 'probing', 'max_weight_norm', 'effort_limit')
GAIN_KEYS = ('critic', 'actor', 'adversary', 'coupling')
# every law's gains are accepted whatever the law, each law resolving only its own: a study's
# grid over controller.law keeps one gains block (the others' are reported, not refused)
ALL_GAIN_KEYS = GAIN_KEYS + BASELINE_GAIN_KEYS['computed_torque']
PROBING_KEYS = ('amplitude', 'until', 'frequencies')

DEFAULT_GAINS = {'synchronous': {'critic': 100.0, 'actor': 0.01, 'adversary': 0.01,
                                 'coupling': 10.0},
                 'paper': {'critic': 1.0, 'actor': 1.0, 'adversary': 1.0, 'coupling': 0.0},
                 **DEFAULT_BASELINE_GAINS}
LAW_NAMES = tuple(LAWS) + BASELINE_LAWS
#: the synchronous critic's default for a Gaussian basis (docs/method.md): with the paper's
#: one-dimensional error its regressor is never persistently exciting, and a faster critic
#: only fits the transient
GAUSSIAN_CRITIC = 20.0
#: the synchronous critic's Euler step moves Wc by at most critic * period / 4 of the residual's
#: gradient ((sigma'sigma)/(sigma'sigma + 1)^2 <= 1/4): its default keeps that at or below 1/4
SYNCHRONOUS_CRITIC_STEP = 1.0


def default_gains(law, period, basis='quadratic'):
    """
    Return the gains a scenario does not give (docs/method.md, "Default gains and convergence").

    Synchronous: a fast critic (a1 = 100, at most 1/period; 20 for a Gaussian basis) and an
    actor and adversary whose coupling rate a2 F2 = 0.1 (F2 = 10) is a thousandth of it: the
    critic evaluates the current policies before they move, so an admissible start stays
    admissible. ``basis`` is the resolved ``controller.basis.type``.
    """
    gains = dict(DEFAULT_GAINS[law])
    if law == 'synchronous':
        critic = GAUSSIAN_CRITIC if basis == 'gaussian' else gains['critic']
        gains['critic'] = min(critic, SYNCHRONOUS_CRITIC_STEP / period)
    return gains


def _check_weights(spec, size):
    key = 'controller.initial_weights'
    names = ('critic', 'actor', 'adversary')

    def one(value, k):
        arr = _array(value, k, ndim=1)
        if arr.size == 1:
            arr = np.full(size, arr[0])
        if arr.size != size:
            raise ScenarioError(k, f'expected 1 or {size} values (the basis size), got {arr.size}')
        return arr.tolist()

    if isinstance(spec, dict):
        _mapping(spec, key, names)
        return {name: one(spec.get(name, 0.0), f'{key}.{name}') for name in names}
    shared = one(0.0 if spec is None else spec, key)
    return {name: list(shared) for name in names}


def _check_gains(gains, defaults, plant):
    """
    Check the law's own gains and write out their defaults.

    The law's own gains (``defaults``: the law's, :func:`default_gains`), defaults written
    out; the other laws' given gains are checked as well (a typo in them is found now, not when
    a study switches law).
    """
    joints = max(plant.n // 2, 1)

    def checked(name, value):
        key = f'controller.gains.{name}'
        if name not in BASELINE_GAIN_KEYS['computed_torque']:
            return _number(value, key, minimum=0.0)
        if not isinstance(value, list):
            return _number(value, key, positive=True)
        arr = _array(value, key, ndim=1, shape=(joints,))
        if np.any(arr <= 0):
            raise ScenarioError(key, f'must be > 0 for every joint, got {arr.tolist()}')
        return arr.tolist()

    for name in gains:
        if name not in defaults:
            checked(name, gains[name])
    return {name: checked(name, gains.get(name, default)) for name, default in defaults.items()}


def _check_baseline(out, plant, formulation):
    """
    Build a baseline law's policy once at validation.

    A baseline law's policy built once at validation: a law that does not apply to this
    plant or formulation is an error naming the key, before any run.
    """
    Q = out['Q'] if isinstance(out['Q'], str) else np.asarray(out['Q'], dtype=float)
    try:
        make_baseline_policy(out['law'], plant, formulation, gains=out['gains'], Q=Q,
                             gamma=out['gamma'])
    except BaselineError as exc:
        raise ScenarioError(exc.key, str(exc)[len(exc.key) + 2:]) from None


def _check_controller(spec, plant_spec, plant, duration, period, reference=None):
    key = 'controller'
    if not isinstance(spec, dict):
        raise ScenarioError(key, "is required and must be a mapping (at least 'basis')")
    _mapping(spec, key, CONTROLLER_KEYS, required=('basis',))
    mechanical = plant_spec['type'] == 'manipulator'
    out = {}
    out['law'] = _choice(spec.get('law', 'synchronous'), 'controller.law', LAW_NAMES)
    out['error'] = _choice(spec.get('error', 'filtered' if mechanical else 'state'),
                           'controller.error',
                           ('state', 'filtered'))
    out['feedforward'] = _choice(spec.get('feedforward', 'model' if mechanical else 'none'),
                                 'controller.feedforward', ('none', 'model'))
    if out['error'] == 'filtered' and plant.n % 2:
        raise ScenarioError('controller.error',
                            f"'filtered' needs x = [q; qd] (even n); the plant has n = {plant.n}")
    fg = spec.get('filter_gain', 1.0)
    out['filter_gain'] = _number(fg, 'controller.filter_gain', positive=True) \
        if not isinstance(fg, list) else \
        _array(fg, 'controller.filter_gain', ndim=1, shape=(plant.n // 2,)).tolist()
    formulation = TrackingFormulation(plant, None, out['error'], out['feedforward'],
                                      out['filter_gain'])
    dimension = formulation.dimension
    out['basis'], basis = _check_basis(spec.get('basis'), dimension)
    if basis is None:        # scale or extend: auto, from the learner's error at t = 0
        b = out['basis']
        learner = TrackingFormulation(plant, reference, out['error'], out['feedforward'],
                                      out['filter_gain'])
        x0 = np.asarray(plant_spec['x0'], dtype=float)
        terms = _probe(lambda x: learner.evaluate(x, 0.0), x0, 'controller.basis',
                       'the initial error')
        if b['extend'] == 'auto':
            b['centres'] = extended_centres(terms.error, b['centres'])
        if b['scale'] == 'auto':
            b['scale'] = basis_scale_for(terms.error, b['centres'])
        basis = gaussian_basis(b)
    out['delta'] = _number(spec.get('delta', 1.0), 'controller.delta', minimum=0.0)
    out['gamma'] = _number(spec.get('gamma', 5.0), 'controller.gamma', positive=True)
    Q = spec.get('Q', 'identity')
    if isinstance(Q, str):
        out['Q'] = _choice(Q, 'controller.Q', ('identity', 'ggT'))
    else:
        Qm = _array(Q, 'controller.Q', ndim=2, shape=(dimension, dimension))
        # an eigenvalue of rounding size below zero (an outer product computed in floats) is
        # zero: the tolerance is 1e-12 of Q's largest eigenvalue, and 1e-12 for a Q below 1
        eigenvalues = np.linalg.eigvalsh(Qm)
        if not np.allclose(Qm, Qm.T) or \
                np.min(eigenvalues) < -1e-12 * max(1.0, float(np.max(np.abs(eigenvalues)))):
            raise ScenarioError('controller.Q', 'must be symmetric positive semi-definite')
        out['Q'] = Qm.tolist()
    gains = _section(spec, 'gains', 'controller.gains')
    _mapping(gains, 'controller.gains', ALL_GAIN_KEYS)
    out['gains'] = _check_gains(gains, default_gains(out['law'], period, out['basis']['type']),
                                plant)
    out['initial_weights'] = _check_weights(spec.get('initial_weights'), basis.size)
    probing = _section(spec, 'probing', 'controller.probing')
    _mapping(probing, 'controller.probing', PROBING_KEYS)
    out['probing'] = {
        'amplitude': _number(probing.get('amplitude', 0.5), 'controller.probing.amplitude',
                             minimum=0.0),
        'until': _number(probing.get('until', 0.5 * duration), 'controller.probing.until',
                         minimum=0.0),
        'frequencies': _array(probing.get('frequencies', [1.0, 2.3, 3.7, 5.9, 8.3, 13.1]),
                              'controller.probing.frequencies', ndim=1).tolist(),
    }
    if out['law'] in BASELINE_LAWS:
        # a fixed policy adds no probing noise: the resolved scenario says what runs
        out['probing']['amplitude'] = 0.0
    out['max_weight_norm'] = _number(spec.get('max_weight_norm', 1.0e3),
                                     'controller.max_weight_norm',
                                     positive=True)
    for name, weights in out['initial_weights'].items():
        # the guard scales an update beyond max_weight_norm back onto the ball, but one whose
        # norm overflows it can only refuse, keeping the old value: initial weights like that
        # would be kept for the whole run, an event counted every step
        with np.errstate(over='ignore'):
            vector = np.asarray(weights)
            norm = float(vector @ vector)
        if not math.isfinite(norm):
            raise ScenarioError('controller.initial_weights', f"the {name} weights' squared norm "
                                f'overflows (not a number the weight guard can scale back)')
    out['effort_limit'] = _number(spec.get('effort_limit'), 'controller.effort_limit',
                                  positive=True,
                                  allow_none=True)
    # SPEC §1.6: where the error dynamics are a linear game, gamma must exceed its H-infinity
    # attenuation bound (else the game Riccati equation has no stabilising solution P >= 0)
    Qm = out['Q'] if isinstance(out['Q'], str) else np.asarray(out['Q'], dtype=float)
    problem = check_gamma(plant, formulation, Qm, out['gamma'])
    if problem is not None:
        raise ScenarioError('controller.gamma', problem)
    if out['law'] in BASELINE_LAWS:
        _check_baseline(out, plant, formulation)
    return out, dimension
