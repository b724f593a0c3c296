"""
Scenario files, SPEC §5: load, override (``--set``), validate, fill defaults, build objects.

One concern, the scenario schema (every key of SPEC §5 and its check), hence its length.

One schema feeds both the in-process simulation and the nodes: ``load_scenario`` returns a
plain, fully resolved dict (every default written out), which ``run`` hands to each node as
YAML, and ``build`` turns such a dict into the core objects. Every error is a
:class:`ScenarioError` whose message starts with the dotted key at fault.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import math
from pathlib import Path
import re

import numpy as np
import yaml

from . import attacks as attacks_mod
from . import detection as detection_mod
from .baselines import (BASELINE_GAIN_KEYS, BASELINE_LAWS, BaselineController, BaselineError,
                        DEFAULT_BASELINE_GAINS, make_baseline_policy)
from .bases import GaussianBasis, QuadraticBasis
from .controller import Controller, WeightGuard
from .formulations import TrackingFormulation
from .laws import LAWS, ProbingNoise
from .noise import PlantNoise
from .plants import default_joint_names, LinearPlant, load_object, Manipulator
from .references import PaperReference, ZeroReference
from .safety import check_gamma


class ScenarioError(ValueError):
    """A scenario is wrong; ``key`` is the dotted path of what is wrong."""

    def __init__(self, key, message):
        self.key = key
        super().__init__(f'{key}: {message}' if key else message)


# ---------------------------------------------------------------- value checks

#: ``1e-3``, ``2E+1``, ``1.5e3``: PyYAML follows YAML 1.1, where a float needs a dot, so the
#: exponent form people write periods and gains in reaches a scenario as a string. Only the
#: number checks below read it as a number; a name or a joint called ``1e3`` stays text.
_EXPONENT_FLOAT = re.compile(r'^[-+]?[0-9][0-9_]*(\.[0-9_]*)?[eE][-+]?[0-9]+$')


def _as_number(value):
    if isinstance(value, str) and _EXPONENT_FLOAT.match(value.strip()):
        return float(value.strip().replace('_', ''))
    return value


def _number(value, key, *, positive=False, minimum=None, maximum=None, allow_none=False):
    if value is None and allow_none:
        return None
    value = _as_number(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(key, f'expected a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(key, f'expected a finite number, got {value!r}')
    if positive and value <= 0:
        raise ScenarioError(key, f'must be > 0, got {value}')
    if minimum is not None and value < minimum:
        raise ScenarioError(key, f'must be >= {minimum}, got {value}')
    if maximum is not None and value > maximum:
        raise ScenarioError(key, f'must be <= {maximum}, got {value}')
    return value


def _integer(value, key, minimum=None):
    value = _as_number(value)
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ScenarioError(key, f'expected an integer, got {value!r}')
    if minimum is not None and value < minimum:
        raise ScenarioError(key, f'must be >= {minimum}, got {value}')
    return int(value)


def _choice(value, key, choices):
    if value not in choices:
        raise ScenarioError(key, f"expected one of {', '.join(map(str, choices))}; got {value!r}")
    return value


def _array(value, key, *, ndim, shape=None):
    """Return a vector (ndim 1) or matrix (ndim 2) of finite numbers; a scalar is a 1-vector."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(key,
                            'expected '
                            f"{'a list of numbers' if ndim == 1 else 'a matrix (list of rows)'}, "
                            f'got {value!r}') from None
    if ndim == 1 and arr.ndim == 0:
        arr = arr.reshape(1)
    if ndim == 2 and arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != ndim:
        raise ScenarioError(key, f'expected {ndim} dimension(s), got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(key, 'contains a non-finite value')
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                raise ScenarioError(key,
                                    'expected shape '
                                    f"{tuple('*' if s is None else s for s in shape)}, "
                                    f'got {arr.shape}')
    return arr


def _mapping(value, key, allowed, required=()):
    if not isinstance(value, dict):
        raise ScenarioError(key, f'expected a mapping, got {value!r}')
    for name in value:
        if name not in allowed:
            raise ScenarioError(f'{key}.{name}' if key else str(name),
                                f"unknown key (known: {', '.join(sorted(allowed))})")
    for name in required:
        if name not in value:
            raise ScenarioError(f'{key}.{name}' if key else name, 'is required')
    return value


def _section(spec, name, key):
    """
    Return an optional sub-mapping, the defaults when absent or empty.

    An optional sub-mapping: absent or empty (``probing:``) means the defaults; anything else
    that is not a mapping (``probing: false``, ``timing: 0``) is an error, never the defaults.
    """
    value = spec.get(name)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ScenarioError(key, f'expected a mapping, got {value!r}'
                                 + (' (to switch it off, set its amplitude to 0)'
                                    if name == 'probing' else ''))
    return value


def _names(value, key, count):
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise ScenarioError(key, f'expected a list of non-empty joint names, got {value!r}')
    if len(value) != count:
        raise ScenarioError(key, f'expected {count} joint name(s), got {len(value)}')
    if len(set(value)) != len(value):
        raise ScenarioError(key, 'joint names must be distinct')
    return list(value)


def _probe(method, argument, key, what):
    """Call a user object's method once at validation, naming ``key`` if it raises."""
    try:
        return method(argument)
    except Exception as exc:   # user code may raise anything
        raise ScenarioError(key, f'{what} failed: {type(exc).__name__}: {exc}') from None


def _factory(spec, key):
    factory = spec.get('factory')
    if not isinstance(factory, str) or ':' not in factory:
        raise ScenarioError(f'{key}.factory', f"expected 'module:function', got {factory!r}")
    args = {} if spec.get('args') is None else spec['args']
    if not isinstance(args, dict):
        raise ScenarioError(f'{key}.args',
                            f'expected a mapping of keyword arguments, got {args!r}')
    try:
        return load_object(factory)(**args)
    except ScenarioError:
        raise
    except Exception as exc:  # a user's factory may raise anything; name where it came from
        raise ScenarioError(f'{key}.factory',
                            f'{factory} failed: {type(exc).__name__}: {exc}') from None


# ---------------------------------------------------------------- the schema

TOP_KEYS = ('name', 'description', 'plant', 'reference', 'controller', 'attack', 'timing', 'seed',
            'detection')
PLANT_KEYS = {
    'manipulator': ('type', 'inertia', 'damping', 'mgl', 'beta', 'x0', 'joints', 'noise'),
    'linear': ('type', 'A', 'B', 'beta', 'x0', 'joints', 'noise'),
    'python': ('type', 'factory', 'args', 'x0', 'joints', 'noise'),
}
REFERENCE_KEYS = {'paper': ('type',), 'zero': ('type',), 'python': ('type', 'factory', 'args')}
BASIS_KEYS = {'gaussian': ('type', 'centres', 'width', 'scale', 'extend'), 'quadratic': ('type',),
              'python': ('type', 'factory', 'args')}
CONTROLLER_KEYS = ('law', 'error', 'feedforward', 'filter_gain', 'basis', 'delta', 'gamma', 'Q',
                   'gains', 'initial_weights', 'probing', 'max_weight_norm', 'effort_limit')
GAIN_KEYS = ('critic', 'actor', 'adversary', 'coupling')
# every law's gains are accepted whatever the law, each law resolving only its own: a study's
# grid over controller.law keeps one gains block (the others' are reported, not refused)
ALL_GAIN_KEYS = GAIN_KEYS + BASELINE_GAIN_KEYS['computed_torque']
PROBING_KEYS = ('amplitude', 'until', 'frequencies')
TIMING_KEYS = ('period', 'duration', 'substeps', 'mode')
ATTACK_COMMON = ('type', 'link', 'start', 'stop', 'components')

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


class PythonPlant:
    """Wraps a user's factory object (SPEC §5) and fixes n, m, p from its arrays at x0."""

    def __init__(self, obj, x0, key):
        self.obj = obj
        for method in ('f', 'g', 'beta'):
            if not callable(getattr(obj, method, None)):
                raise ScenarioError(f'{key}.factory',
                                    f'the plant object has no method {method}(x)')
        n = x0.size
        try:
            f, g, b = (np.asarray(obj.f(x0), float), np.asarray(obj.g(x0), float),
                       np.asarray(obj.beta(x0), float))
        except Exception as exc:
            raise ScenarioError(f'{key}.factory',
                                f'evaluating f/g/beta at x0 failed: {exc}') from None
        if f.shape != (n,):
            raise ScenarioError(f'{key}.factory',
                                f'f(x0) has shape {f.shape}, expected ({n},) from x0')
        if g.ndim != 2 or g.shape[0] != n:
            raise ScenarioError(f'{key}.factory', f'g(x0) has shape {g.shape}, expected ({n}, m)')
        if b.ndim != 2 or b.shape[0] != n:
            raise ScenarioError(f'{key}.factory',
                                f'beta(x0) has shape {b.shape}, expected ({n}, p)')
        self.n, self.m, self.p = n, g.shape[1], b.shape[1]
        self.key = key

    # the shapes are checked at every call, not only at x0: numpy would broadcast an f of the
    # wrong size into the state silently, and a g of another shape fails deep inside xdot
    def f(self, x):
        return _shaped(self.obj.f(x), (self.n,), f'{self.key}.factory: f(x)')

    def g(self, x):
        return _shaped(self.obj.g(x), (self.n, self.m), f'{self.key}.factory: g(x)')

    def beta(self, x):
        return _shaped(self.obj.beta(x), (self.n, self.p), f'{self.key}.factory: beta(x)')


def _counted(values, size, what):
    """
    Return ``values`` if it has ``size`` of them, else raise a ValueError.

    ``values`` (a sequence of floats: the scalar kernel's fast paths) if it has ``size``
    of them; else a ValueError naming ``what``, as :func:`_shaped` for arrays.
    """
    if len(values) != size:
        raise ValueError(f'{what} returned {len(values)} values, expected {size}')
    return values


def _shaped(value, shape, what):
    """
    Return ``value`` as a float array of ``shape``, else raise a ValueError.

    ``value`` as a float array of ``shape``; else a ValueError naming ``what`` (the loop
    reports it with the step, :class:`~.simulation.StepError`).
    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f'{what} returned shape {arr.shape}, expected {shape}')
    return arr


class PythonReference:
    """
    A user's reference object (SPEC §5), checked at every call.

    A user's reference object (SPEC §5), its ``state(t)`` and ``rate(t)`` checked to be (n,)
    at every call.
    """

    def __init__(self, obj, n):
        self.obj, self.n = obj, n
        if callable(getattr(obj, 'sample', None)):
            self.sample = self._sample

    def _sample(self, t):
        # the fast path of references.py (floats, no arrays), when the object offers it
        x_d, xd_dot = self.obj.sample(t)
        return (_counted(x_d, self.n, 'reference.factory: sample(t)[0]'),
                _counted(xd_dot, self.n, 'reference.factory: sample(t)[1]'))

    def state(self, t):
        return _shaped(self.obj.state(t), (self.n,), 'reference.factory: state(t)')

    def rate(self, t):
        return _shaped(self.obj.rate(t), (self.n,), 'reference.factory: rate(t)')


class PythonBasis:
    """
    A user's basis object (SPEC §5), checked at every call.

    A user's basis object (SPEC §5), ``value(e)`` checked to be (L,) and ``jacobian(e)``
    (L, len(e)) at every call; its ``scalar_jacobian``, if it has one, (L,) as well.
    """

    def __init__(self, obj):
        self.obj, self.size = obj, int(obj.size)
        # the scalar kernel's hot paths (bases.py), when the object offers them
        if callable(getattr(obj, 'scalar_jacobian', None)):
            self.scalar_jacobian = self._scalar_jacobian
        if callable(getattr(obj, 'scalar_jacobian_parts', None)):
            self.scalar_jacobian_parts = self._scalar_jacobian_parts

    def _scalar_jacobian_parts(self, *args, **kwargs):
        column, factor = self.obj.scalar_jacobian_parts(*args, **kwargs)

        def checked(e):
            return _counted(column(e), self.size,
                            "controller.basis.factory: scalar_jacobian_parts' column")
        return checked, factor

    def value(self, e):
        return _shaped(self.obj.value(e), (self.size,), 'controller.basis.factory: value(e)')

    def jacobian(self, e):
        return _shaped(self.obj.jacobian(e), (self.size, np.size(e)),
                       'controller.basis.factory: jacobian(e)')

    def _scalar_jacobian(self, e):
        return _counted(self.obj.scalar_jacobian(e), self.size,
                        'controller.basis.factory: scalar_jacobian(e)')


def _check_plant(spec):
    key = 'plant'
    if not isinstance(spec, dict):
        raise ScenarioError(key, 'is required and must be a mapping')
    kind = _choice(spec.get('type'), 'plant.type', tuple(PLANT_KEYS))
    _mapping(spec, key, PLANT_KEYS[kind], required=('x0',) + (('A', 'B',
                                                               'beta') if kind == 'linear' else ())
             + (('factory',) if kind == 'python' else ()))
    out = {'type': kind}
    if kind == 'manipulator':
        out['inertia'] = _number(spec.get('inertia', 1.0), 'plant.inertia', positive=True)
        out['damping'] = _number(spec.get('damping', 2.0), 'plant.damping')
        out['mgl'] = _number(spec.get('mgl', 10.0), 'plant.mgl')
        out['beta'] = _array(spec.get('beta', [1.0, 1.0]), 'plant.beta', ndim=1,
                             shape=(2,)).tolist()
        out['x0'] = _array(spec['x0'], 'plant.x0', ndim=1, shape=(2,)).tolist()
        plant = Manipulator(out['inertia'], out['damping'], out['mgl'], tuple(out['beta']))
    elif kind == 'linear':
        A = _array(spec['A'], 'plant.A', ndim=2)
        if A.shape[0] != A.shape[1]:
            raise ScenarioError('plant.A', f'must be square, got shape {A.shape}')
        n = A.shape[0]
        B = _array(spec['B'], 'plant.B', ndim=2, shape=(n, None))
        K = _array(spec['beta'], 'plant.beta', ndim=2, shape=(n, None))
        out.update(A=A.tolist(), B=B.tolist(), beta=K.tolist(),
                   x0=_array(spec['x0'], 'plant.x0', ndim=1, shape=(n,)).tolist())
        plant = LinearPlant(A, B, K)
    else:
        x0 = _array(spec['x0'], 'plant.x0', ndim=1)
        out.update(factory=spec['factory'], args=dict(spec.get('args') or {}), x0=x0.tolist())
        plant = PythonPlant(_factory(spec, key), x0, key)
    joints = spec.get('joints')
    out['joints'] = list(default_joint_names(plant)) if joints is None else \
        _names(joints, 'plant.joints', len(default_joint_names(plant)))
    plant.joints = tuple(out['joints'])
    if spec.get('noise') is not None:
        out['noise'] = check_noise(spec['noise'], plant.n)
    return out, plant


def _check_reference(spec, plant):
    spec = {'type': 'zero'} if spec is None else spec
    if not isinstance(spec, dict):
        raise ScenarioError('reference', f'expected a mapping, got {spec!r}')
    kind = _choice(spec.get('type', 'zero'), 'reference.type', tuple(REFERENCE_KEYS))
    _mapping(spec, 'reference', REFERENCE_KEYS[kind],
             required=('factory',) if kind == 'python' else ())
    if kind == 'paper':
        if plant.n != 2:
            raise ScenarioError('reference.type',
                                f"'paper' is a 2-state reference; the plant has {plant.n} states")
        return {'type': 'paper'}, PaperReference()
    if kind == 'zero':
        return {'type': 'zero'}, ZeroReference(plant.n)
    ref = _factory(spec, 'reference')
    for method in ('state', 'rate'):
        if not callable(getattr(ref, method, None)):
            raise ScenarioError('reference.factory',
                                f'the reference object has no method {method}(t)')
        value = _probe(getattr(ref, method), 0.0, 'reference.factory', f'{method}(0)')
        if np.shape(value) != (plant.n,):
            raise ScenarioError('reference.factory', f'{method}(0) must have shape ({plant.n},)')
    return ({'type': 'python', 'factory': spec['factory'], 'args': dict(spec.get('args') or {})},
            PythonReference(ref, plant.n))


def _check_basis(spec, dimension):
    key = 'controller.basis'
    if not isinstance(spec, dict):
        raise ScenarioError(key,
                            "is required: a mapping with 'type' (gaussian | quadratic | python)")
    kind = _choice(spec.get('type'), f'{key}.type', tuple(BASIS_KEYS))
    _mapping(spec, key, BASIS_KEYS[kind], required=('factory',) if kind == 'python' else ())
    if kind == 'quadratic':
        return {'type': 'quadratic'}, QuadraticBasis(dimension)
    if kind == 'gaussian':
        centres = spec.get('centres', {'start': -4.0, 'stop': 4.0, 'count': 12})
        if isinstance(centres, dict):
            _mapping(centres, f'{key}.centres', ('start', 'stop', 'count'), required=('start',
                                                                                      'stop',
                                                                                      'count'))
            count = _integer(centres['count'], f'{key}.centres.count', minimum=1)
            centres = np.linspace(_number(centres['start'], f'{key}.centres.start'),
                                  _number(centres['stop'], f'{key}.centres.stop'), count)
        else:
            centres = _array(centres, f'{key}.centres', ndim=1)
            if centres.size == 0:
                raise ScenarioError(f'{key}.centres', 'expected at least one centre, got []')
        width = _number(spec.get('width', 1.0), f'{key}.width', positive=True)
        scale = spec.get('scale', 1.0)
        if scale != 'auto':
            scale = _number(scale, f'{key}.scale', positive=True)
        extend = _choice(spec.get('extend', 'none'), f'{key}.extend', ('none', 'auto'))
        if extend == 'auto' and centres.size < 2:
            raise ScenarioError(f'{key}.extend', 'needs at least two centres (their spacing)')
        out = {'type': 'gaussian', 'centres': centres.tolist(), 'width': width, 'scale': scale,
               'extend': extend}
        return out, None if 'auto' in (scale, extend) else gaussian_basis(out)
    basis = _factory(spec, key)
    for attr in ('size', 'value', 'jacobian'):
        if not hasattr(basis, attr):
            raise ScenarioError(f'{key}.factory', f'the basis object has no {attr!r}')
    if isinstance(basis.size, bool) or not isinstance(basis.size, (int, np.integer)) \
            or basis.size < 1:
        raise ScenarioError(f'{key}.factory', f'the basis size must be a positive integer, '
                                              f'got {basis.size!r}')
    probe = np.zeros(dimension)
    if np.shape(_probe(basis.jacobian, probe, f'{key}.factory', 'jacobian(0)')) \
            != (basis.size, dimension):
        raise ScenarioError(f'{key}.factory',
                            f'jacobian(e) must have shape ({basis.size}, {dimension})')
    return ({'type': 'python', 'factory': spec['factory'], 'args': dict(spec.get('args') or {})},
            PythonBasis(basis))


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


def gaussian_basis(spec):
    """
    Return the Gaussian basis of a resolved ``controller.basis``.

    The Gaussian basis of a resolved ``controller.basis``: its centres and width times its
    ``scale`` (an input scaling s = e / scale of the basis as given).
    """
    scale = spec.get('scale', 1.0)
    return GaussianBasis(np.asarray(spec['centres'], dtype=float) * scale, spec['width'] * scale)


def extended_centres(initial_error, centres):
    """
    Extend the centres for ``extend: auto``.

    ``extend: auto``: the centres with more added at the spacing of the outermost pair on
    each side, until their hull holds [-r, r], r the initial error's largest component (the
    error decays from there, and may overshoot to the other side).
    """
    centres = sorted(float(c) for c in centres)
    error = np.asarray(initial_error, dtype=float)
    if not np.all(np.isfinite(error)):
        return centres
    high = float(np.max(np.abs(error)))
    low = -high
    below = [] if low >= centres[0] else _steps_to(centres[0], centres[1] - centres[0], low)
    above = [] if high <= centres[-1] else _steps_to(centres[-1], centres[-1] - centres[-2], high)
    return below[::-1] + centres + above


def _steps_to(start, spacing, target):
    """``start -/+ k spacing`` for k = 1, 2, ... up to the first one at or past ``target``."""
    count = math.ceil(abs(target - start) / spacing) if spacing > 0.0 else 0
    direction = 1.0 if target > start else -1.0
    return [start + direction * k * spacing for k in range(1, count + 1)]


def basis_scale_for(initial_error, centres):
    """
    Return the basis scale for ``scale: auto``.

    ``scale: auto``: the factor that stretches the centres' span to the initial error's
    largest component (the error an admissible policy starts from and reduces), and 1 when
    the centres already cover it.
    """
    reach = float(np.max(np.abs(centres)))
    largest = float(np.max(np.abs(initial_error)))
    return max(1.0, largest / reach) if reach > 0.0 and math.isfinite(largest) else 1.0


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
        # were kept for the whole run, an event counted every step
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


def _check_attacks(specs, plant, period, duration):
    if specs is None:
        return []
    if not isinstance(specs, list):
        raise ScenarioError('attack', f'expected a list of attacks, got {specs!r}')
    sizes = {'actuator': plant.m, 'sensor': plant.n, 'beta': plant.p}
    out = []
    for i, spec in enumerate(specs):
        key = f'attack.{i}'
        if not isinstance(spec, dict):
            raise ScenarioError(key, f'expected a mapping, got {spec!r}')
        kind = _choice(spec.get('type'), f'{key}.type', tuple(attacks_mod.ATTACKS))
        params = attacks_mod.ATTACK_PARAMETERS[kind]
        _mapping(spec, key, ATTACK_COMMON + params, required=('link',))
        link = _choice(spec['link'], f'{key}.link', attacks_mod.LINKS)
        size = sizes[link]
        item = {'type': kind, 'link': link}
        item['start'] = _number(spec.get('start', 0.0), f'{key}.start', minimum=0.0)
        item['stop'] = _number(spec.get('stop'), f'{key}.stop', allow_none=True)
        if item['stop'] is not None and item['stop'] <= item['start']:
            raise ScenarioError(f'{key}.stop',
                                f"must be after start ({item['start']}), got {item['stop']}")
        if item['stop'] is not None and attacks_mod.first_step_at(item['stop'], period) <= \
                attacks_mod.first_step_at(item['start'], period):
            raise ScenarioError(f'{key}.stop',
                                f"the window [{item['start']:g}, {item['stop']:g}) s "
                                f'holds no control step (period {period:g} s)')
        if size == 0:
            raise ScenarioError(f'{key}.link', f'the plant has no {link} channel (size 0)')
        comps = spec.get('components')
        if comps is not None:
            if not isinstance(comps, list) or not comps:
                raise ScenarioError(f'{key}.components',
                                    f'expected a non-empty list of indices, got {comps!r}')
            item['components'] = [_integer(c, f'{key}.components', minimum=0) for c in comps]
            if max(item['components']) >= size:
                raise ScenarioError(f'{key}.components',
                                    f'index out of range for the {link} link of size {size}')
        else:
            item['components'] = None
        if kind == 'dos' and item['components'] is not None:
            raise ScenarioError(f'{key}.components', 'a dos attack drops whole messages: it '
                                                     'cannot spare some components of one')
        for name in params:
            if name not in spec:
                continue
            value = spec[name]
            if name in ('amplitude', 'slope', 'factor'):
                arr = _array(value, f'{key}.{name}', ndim=1)
                if arr.size not in (1, size):
                    raise ScenarioError(f'{key}.{name}',
                                        f'expected 1 or {size} values for the {link} link, got '
                                        f'{arr.size}')
                if name == 'amplitude' and kind == 'noise' and np.any(arr < 0):
                    raise ScenarioError(f'{key}.{name}', 'a noise standard deviation must be >= 0')
                item[name] = arr.tolist() if arr.size > 1 else float(arr[0])
            elif name == 'probability':
                item[name] = _number(value, f'{key}.{name}', minimum=0.0, maximum=1.0)
            elif name == 'frequency':
                item[name] = _number(value, f'{key}.{name}', minimum=0.0)
            elif name in ('delay', 'burst_on', 'burst_off', 'record_start', 'record_stop'):
                item[name] = _number(value, f'{key}.{name}', minimum=0.0)
            else:
                item[name] = _number(value, f'{key}.{name}')
        if kind == 'delay' and attacks_mod.whole_steps(item.get('delay', 0.0), period) < 1:
            raise ScenarioError(f'{key}.delay', f'must round to at least one control period '
                                                f"({period:g} s), got {item.get('delay', 0.0):g}")
        if kind == 'replay':
            rec_stop = item.get('record_stop', item['start'])
            rec_start = item.get('record_start', 0.0)
            if rec_stop > item['start']:
                raise ScenarioError(f'{key}.record_stop',
                                    'the recording must end before the replay starts')
            if attacks_mod.first_step_at(rec_stop, period) <= \
                    attacks_mod.first_step_at(rec_start, period):
                raise ScenarioError(f'{key}.record_start', f'the recording window [{rec_start:g}, '
                                    f'{rec_stop:g}) s holds no sample (period {period:g} s)')
        if kind == 'dos' and item.get('probability', 0.0) == 0.0 and item.get('burst_on',
                                                                              0.0) == 0.0:
            raise ScenarioError(key, "a dos attack needs 'probability' > 0 or 'burst_on' > 0")
        for name in ('burst_on', 'burst_off') if kind == 'dos' else ():
            # bursts are whole steps (rounded as the attack rounds them): a shorter one would
            # be no burst at all
            if item.get(name, 0.0) > 0.0 and attacks_mod.whole_steps(item[name], period) < 1:
                raise ScenarioError(f'{key}.{name}', f'must be 0 or round to at least one '
                                                     f'control period ({period:g} s), got '
                                                     f'{item[name]:g}')
        if kind == 'worst_case':
            if link == 'sensor' or (link == 'actuator' and plant.m != plant.p):
                raise ScenarioError(f'{key}.link',
                                    'worst_case injects v_hat: use link beta, or actuator when m '
                                    '== p')
        magnitude = ATTACK_MAGNITUDE.get(kind)
        if magnitude is not None and magnitude not in spec:
            # its default (0, or a factor of 1) injects nothing: a run "under attack" that is not
            raise ScenarioError(f'{key}.{magnitude}', f'is required: a {kind} attack without '
                                                      f'it does nothing')
        out.append(item)
    return out


#: the parameter without which an attack of that type is a no-op (its default is neutral)
ATTACK_MAGNITUDE = {'bias': 'amplitude', 'ramp': 'slope', 'sinusoid': 'amplitude',
                    'noise': 'amplitude', 'scaling': 'factor'}


def validate(raw: dict) -> dict:
    """Check a raw scenario dict and return it fully resolved (all defaults written out)."""
    if not isinstance(raw, dict):
        raise ScenarioError('',
                            'a scenario must be a mapping at the top level, got '
                            f'{type(raw).__name__}')
    _mapping(raw, '', TOP_KEYS, required=('plant', 'controller'))
    timing = _section(raw, 'timing', 'timing')
    _mapping(timing, 'timing', TIMING_KEYS)
    period = _number(timing.get('period', 0.01), 'timing.period', positive=True)
    duration = _number(timing.get('duration', 20.0), 'timing.duration', positive=True)
    if duration < period:
        raise ScenarioError('timing.duration', f'must be at least one period ({period} s)')
    steps = duration / period
    # float rounding of duration / period grows with the count (about 1e-16 of it); a tolerance
    # that grew as 1e-6 of it let 10000.005 s at 0.01 s (half a period over) through as 10000 s
    if abs(steps - round(steps)) > 1e-6 + 1e-12 * steps:
        # the loop runs whole periods: 1 s at 0.3 s would silently be 0.9 s
        low, high = math.floor(steps) * period, math.ceil(steps) * period
        raise ScenarioError('timing.duration',
                            f'must be a whole number of periods of {period:g} s '
                            f'({duration:.12g} s is {steps:.10g} periods; use '
                            f'{low:.12g} or {high:.12g})')
    resolved = {
        'name': str(raw.get('name') or 'scenario'),
        'description': str(raw.get('description') or ''),
        'timing': {'period': period, 'duration': duration,
                   'substeps': _integer(timing.get('substeps', 4), 'timing.substeps', minimum=1),
                   'mode': _choice(timing.get('mode', 'lockstep'), 'timing.mode', ('lockstep',
                                                                                   'realtime'))},
        'seed': _integer(raw.get('seed', 0), 'seed', minimum=0),
    }
    resolved['plant'], plant = _check_plant(raw.get('plant'))
    resolved['reference'], reference = _check_reference(raw.get('reference'), plant)
    resolved['controller'], _ = _check_controller(raw.get('controller'), resolved['plant'], plant,
                                                  duration, period, reference)
    resolved['attack'] = _check_attacks(raw.get('attack'), plant, period, duration)
    if raw.get('detection') is not None:
        resolved['detection'] = check_detection(raw['detection'], plant, period, duration,
                                                resolved['controller'])
    return resolved


NOISE_KEYS = ('process', 'measurement')
DETECTION_KEYS = ('calibration', 'covariance', 'detectors', 'watermark', 'on_alarm', 'fallback')
DETECTOR_KEYS = {'chi2': ('type', 'name', 'window', 'false_alarm_rate'),
                 'cusum': ('type', 'name', 'drift', 'threshold'),
                 'watermark': ('type', 'name', 'window', 'false_alarm_rate'),
                 'repeat': ('type', 'name')}
DETECTOR_DEFAULTS = {'chi2': {'window': 1, 'false_alarm_rate': 1.0e-3},
                     'cusum': {'drift': 2.0, 'threshold': 20.0},
                     'watermark': {'window': 20, 'false_alarm_rate': 1.0e-3},
                     'repeat': {}}


def check_noise(spec, n):
    """SPEC §8 ``plant.noise``: ``process`` and ``measurement``, each a std per state (>= 0)."""
    _mapping(spec, 'plant.noise', NOISE_KEYS)
    out = {}
    for name in NOISE_KEYS:
        key = f'plant.noise.{name}'
        if spec.get(name) is None:
            out[name] = None
            continue
        std = _array(spec[name], key, ndim=1)
        if std.size == 1:
            std = np.full(n, std[0])
        if std.size != n:
            raise ScenarioError(key, f'expected 1 or {n} values (one std per state), '
                                     f'got {std.size}')
        if np.any(std < 0):
            raise ScenarioError(key, 'a standard deviation must be >= 0')
        out[name] = std.tolist()
    return out


def _probability(value, key):
    value = _number(value, key)
    if not 0.0 < value < 1.0:
        raise ScenarioError(key, f'a false-alarm probability must lie in (0, 1), got {value:g}')
    return value


def check_detection(spec, plant, period, duration, controller):
    """SPEC §8 ``detection``, resolved (defaults written out)."""
    key = 'detection'
    spec = _mapping(spec, key, DETECTION_KEYS)
    out = {}
    if spec.get('covariance') is not None:
        cov = _array(spec['covariance'], f'{key}.covariance', ndim=2, shape=(plant.n, plant.n))
        if not np.allclose(cov, cov.T) or np.any(np.linalg.eigvalsh(0.5 * (cov + cov.T)) <= 0):
            raise ScenarioError(f'{key}.covariance', 'must be symmetric positive definite')
        out['covariance'] = cov.tolist()
        if spec.get('calibration') is not None:
            raise ScenarioError(f'{key}.calibration', 'give either a calibration or a covariance')
        out['calibration'] = None
    else:
        out['covariance'] = None
        calibration = _section(spec, 'calibration', f'{key}.calibration')
        _mapping(calibration, f'{key}.calibration', ('until',))
        until = _number(calibration.get('until', min(4.0, duration / 2)),
                        f'{key}.calibration.until', positive=True)
        if until >= duration:
            # a run shortened below its calibration: calibrate on its first half, and say so
            # (ineffective_settings)
            until = duration / 2
        samples = attacks_mod.first_step_at(until, period) - 1
        if samples < 2 * plant.n:
            raise ScenarioError(f'{key}.calibration.until', f'must leave at least {2 * plant.n} '
                                f'residuals before the end of the run, got {max(samples, 0)} '
                                f'in {until:g} s at {period:g} s')
        out['calibration'] = {'until': until}
    detectors = spec.get('detectors')
    detectors = [{'type': 'chi2'}] if detectors is None else detectors
    if not isinstance(detectors, list):
        raise ScenarioError(f'{key}.detectors', f'expected a list, got {detectors!r}')
    out['detectors'], names = [], set()
    for index, item in enumerate(detectors):
        k = f'{key}.detectors.{index}'
        if not isinstance(item, dict):
            raise ScenarioError(k, f'expected a mapping, got {item!r}')
        kind = _choice(item.get('type'), f'{k}.type', tuple(DETECTOR_KEYS))
        _mapping(item, k, DETECTOR_KEYS[kind])
        resolved = {'type': kind, 'name': str(item.get('name') or kind)}
        if resolved['name'] in names:
            raise ScenarioError(f'{k}.name', f"{resolved['name']!r} is the name of another "
                                             f'detector (give each a distinct name)')
        names.add(resolved['name'])
        for name, default in DETECTOR_DEFAULTS[kind].items():
            value = item.get(name, default)
            if name == 'window':
                resolved[name] = _integer(value, f'{k}.window', minimum=1)
            elif name == 'false_alarm_rate':
                resolved[name] = _probability(value, f'{k}.false_alarm_rate')
            elif name == 'drift':
                resolved[name] = _number(value, f'{k}.drift', minimum=0.0)
            else:
                resolved[name] = _number(value, f'{k}.{name}', positive=True)
        out['detectors'].append(resolved)
    watermark = _section(spec, 'watermark', f'{key}.watermark')
    _mapping(watermark, f'{key}.watermark', ('std',))
    if watermark.get('std') is not None:
        std = _array(watermark['std'], f'{key}.watermark.std', ndim=1)
        if std.size != plant.m:
            raise ScenarioError(f'{key}.watermark.std', f'expected {plant.m} value(s) (one std '
                                                        f'per input), got {std.size}')
        if np.any(std < 0):
            raise ScenarioError(f'{key}.watermark.std', 'a standard deviation must be >= 0')
        out['watermark'] = {'std': std.tolist()}
    else:
        out['watermark'] = None
    if any(d['type'] == 'watermark' for d in out['detectors']) and out['watermark'] is None:
        raise ScenarioError(f'{key}.watermark.std', 'a watermark detector needs a watermark')
    out['on_alarm'] = _choice(spec.get('on_alarm', 'continue'), f'{key}.on_alarm',
                              detection_mod.RESPONSES)
    fallback = _section(spec, 'fallback', f'{key}.fallback')
    _mapping(fallback, f'{key}.fallback', ('law', 'hold', 'state'))
    out['fallback'] = {
        'law': _choice(fallback.get('law', 'initial_policy'), f'{key}.fallback.law',
                       detection_mod.FALLBACK_LAWS),
        'hold': _number(fallback.get('hold', 1.0), f'{key}.fallback.hold', minimum=0.0),
        'state': _choice(fallback.get('state', 'measured'), f'{key}.fallback.state',
                         ('measured', 'model'))}
    law = out['fallback']['law']
    if out['on_alarm'] == 'fallback' and law == 'initial_policy' \
            and controller['law'] in BASELINE_LAWS:
        raise ScenarioError(f'{key}.fallback.law', f"initial_policy is a learner's, and "
                                                   f"controller.law {controller['law']!r} does "
                                                   f'not learn: use computed_torque or hinf')
    if out['on_alarm'] == 'fallback' and law in BASELINE_LAWS:
        # built once now: a law that does not apply to this plant is named before any run
        formulation = TrackingFormulation(plant, None, controller['error'],
                                          controller['feedforward'], controller['filter_gain'])
        try:
            _fallback_policy(law, plant, formulation, controller)
        except BaselineError as exc:
            raise ScenarioError(f'{key}.fallback.law', str(exc)) from None
    return out


def _fallback_policy(law, plant, formulation, controller):
    """Use a baseline law (SPEC §7) as the fallback: its default gains, controller's Q, gamma."""
    Q = controller['Q'] if isinstance(controller['Q'], str) else \
        np.asarray(controller['Q'], dtype=float)
    return make_baseline_policy(law, plant, formulation, Q=Q, gamma=controller['gamma'])


# ---------------------------------------------------------------- overrides and loading

def apply_override(raw: dict, assignment: str) -> dict:
    """``--set a.b.0.c=VALUE`` (SPEC §4): VALUE is parsed as YAML; list indices are integers."""
    if '=' not in assignment:
        raise ScenarioError(assignment, 'an override must look like key=value')
    path, text = assignment.split('=', 1)
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(path, f'value {text!r} is not valid YAML: {exc}') from None
    return set_key(raw, path, value)


def set_key(raw: dict, path: str, value) -> dict:
    """
    Set the dotted key ``path`` of ``raw`` to ``value``, as ``--set`` does.

    Set the dotted key ``path`` of ``raw`` to ``value`` (a copy of it), as ``--set`` does:
    list indices are integers, the index one past the end appends, missing mappings are made.
    """
    value = copy.deepcopy(value)
    parts = path.strip().split('.')
    if not all(parts):
        raise ScenarioError(path, 'empty key segment')
    node = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = '.'.join(parts[:depth + 1])
        if isinstance(node, list):
            if not part.isdigit():
                raise ScenarioError(here, 'is a list: use an integer index')
            index = int(part)
            if index > len(node) or (index == len(node) and not last):
                raise ScenarioError(here, f'index out of range (the list has {len(node)} items; '
                                          f"{'.'.join(parts[:depth])}.{len(node)}=VALUE appends "
                                          'one)')
            if last:
                if index == len(node):
                    node.append(value)
                else:
                    node[index] = value
            else:
                node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:
                    node[part] = [] if parts[depth + 1].isdigit() else {}
                node = node[part]
        else:
            raise ScenarioError(here, f'cannot set inside a {type(node).__name__}')
    return raw


def _check_unique_keys(node, key='', seen_nodes=None):
    """
    Refuse a key given twice in one mapping of a YAML node tree.

    A key given twice in one mapping of a YAML node tree is an error naming its dotted key
    and both lines (PyYAML keeps the last one without a word: ``delta: 3`` then ``delta: 0``
    ran with 0). Each node is visited once: an alias is the node it names (a self-referencing
    one would recurse for ever, nested ones multiply the walk).
    """
    seen_nodes = set() if seen_nodes is None else seen_nodes
    if id(node) in seen_nodes:
        return
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        seen = {}
        for key_node, value_node in node.value:
            name = str(key_node.value) if isinstance(key_node, yaml.ScalarNode) else '?'
            full = f'{key}.{name}' if key else name
            line = key_node.start_mark.line + 1
            if name in seen:
                raise ScenarioError(full, f'is given twice (lines {seen[name]} and {line})')
            seen[name] = line
            _check_unique_keys(value_node, full, seen_nodes)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            _check_unique_keys(item, f'{key}.{index}' if key else str(index), seen_nodes)


def ineffective_settings(raw, resolved) -> list:
    """
    List the settings the user gave that the resolved scenario does not use.

    ``["key: why", ...]``.

    Not errors (a scenario may keep a key for when it switches law or error), but a run that
    ignored them should say so; a value equal to the default is not reported, so a resolved
    scenario (which writes every default out) fed back in reports nothing.
    """
    notes = []
    detection = raw.get('detection') if isinstance(raw, dict) else None
    calibration = detection.get('calibration') if isinstance(detection, dict) else None
    if isinstance(calibration, dict) and 'until' in calibration and resolved.get('detection'):
        used = resolved['detection']['calibration']['until']
        if _as_number(calibration['until']) != used:
            notes.append(f"detection.calibration.until: {calibration['until']} s is not before "
                         f"the end of the run ({resolved['timing']['duration']:g} s): the "
                         f'covariance is calibrated on the first {used:g} s')
    given = raw.get('controller') if isinstance(raw, dict) else None
    if not isinstance(given, dict):
        return notes
    c = resolved['controller']
    gains = given.get('gains')
    if c['law'] == 'paper' and isinstance(gains, dict) and 'coupling' in gains \
            and c['gains']['coupling'] != DEFAULT_GAINS['paper']['coupling']:
        notes.append(f"controller.gains.coupling: {c['gains']['coupling']:g} has no effect with "
                     f"law 'paper' (its updates have no coupling terms)")
    if isinstance(gains, dict):
        unused = [name for name in gains if name in ALL_GAIN_KEYS and name not in c['gains']]
        if unused:
            notes.append(f"controller.gains: {', '.join(unused)} have no effect with law "
                         f"'{c['law']}' (its gains: {', '.join(c['gains']) or 'none'})")
    probing = given.get('probing')
    if c['law'] in BASELINE_LAWS and isinstance(probing, dict) \
            and _as_number(probing.get('amplitude', 0.0)) != 0.0:
        notes.append(f"controller.probing: has no effect with law '{c['law']}' (a fixed "
                     f'policy adds no probing noise)')
    if c['error'] != 'filtered' and 'filter_gain' in given and c['filter_gain'] != 1.0:
        notes.append(f"controller.filter_gain: has no effect with error '{c['error']}' (it is "
                     f"the Lambda of error 'filtered')")
    return notes


def load_scenario(source, overrides=(), notes=None) -> dict:
    """
    Read a scenario (a path, or an already parsed dict), apply ``--set`` overrides, validate.

    ``notes``, if a list, receives :func:`ineffective_settings`.
    """
    if isinstance(source, dict):
        raw = copy.deepcopy(source)
    elif not isinstance(source, (str, Path)):
        raise ScenarioError('', f'a scenario must be a mapping at the top level, '
                                f'got {type(source).__name__}')
    else:
        raw = read_scenario_file(source)
    if raw is None:
        raise ScenarioError('', 'the scenario is empty')
    for assignment in overrides:
        if not isinstance(raw, dict):
            break
        apply_override(raw, assignment)
    resolved = validate(raw)
    if notes is not None:
        notes.extend(ineffective_settings(raw, resolved))
    return resolved


def read_scenario_file(source):
    """
    Read the raw (unvalidated) scenario of a YAML file.

    The raw (unvalidated) scenario of a YAML file, named after the file unless it names
    itself; a key given twice, a file that cannot be read or is no YAML: ScenarioError.
    """
    path = Path(source)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise ScenarioError('', f'cannot read scenario {path}: {exc.strerror}') from None
    except UnicodeDecodeError as exc:
        raise ScenarioError('', f'{path} is not a YAML text file (not UTF-8 at byte '
                                f'{exc.start})') from None
    try:
        _check_unique_keys(yaml.compose(text, Loader=yaml.SafeLoader))
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError('', f'{path} is not valid YAML: {exc}') from None
    if isinstance(raw, dict) and not raw.get('name'):
        raw['name'] = path.stem
    return raw


# ---------------------------------------------------------------- building objects

@dataclass
class Components:
    """The objects of one run, built from a resolved scenario."""

    scenario: dict
    plant: object
    reference: object
    formulation: TrackingFormulation
    controller: Controller
    attacks: dict          # link -> AttackChain
    x0: np.ndarray
    period: float
    steps: int
    substeps: int
    noise: PlantNoise | None = None     # plant.noise (SPEC §8); None: no noise


def build_plant(spec):
    if spec['type'] == 'manipulator':
        plant = Manipulator(spec['inertia'], spec['damping'], spec['mgl'], tuple(spec['beta']))
    elif spec['type'] == 'linear':
        plant = LinearPlant(spec['A'], spec['B'], spec['beta'])
    else:
        plant = PythonPlant(_factory(spec, 'plant'), np.asarray(spec['x0'], float), 'plant')
    plant.joints = tuple(spec['joints'])
    return plant


def build_reference(spec, plant):
    if spec['type'] == 'paper':
        return PaperReference()
    if spec['type'] == 'zero':
        return ZeroReference(plant.n)
    return PythonReference(_factory(spec, 'reference'), plant.n)


def build_basis(spec, dimension):
    if spec['type'] == 'gaussian':
        return gaussian_basis(spec)
    if spec['type'] == 'quadratic':
        return QuadraticBasis(dimension)
    return PythonBasis(_factory(spec, 'controller.basis'))


def build(scenario: dict) -> Components:
    """Core objects from a resolved scenario (the output of :func:`load_scenario`)."""
    plant = build_plant(scenario['plant'])
    reference = build_reference(scenario['reference'], plant)
    c = scenario['controller']
    formulation = TrackingFormulation(plant, reference, c['error'], c['feedforward'],
                                      c['filter_gain'])
    basis = build_basis(c['basis'], formulation.dimension)
    timing = scenario['timing']
    period = timing['period']
    Q = c['Q'] if isinstance(c['Q'], str) else np.asarray(c['Q'], dtype=float)
    w = c['initial_weights']
    if c['law'] in BASELINE_LAWS:
        policy = make_baseline_policy(c['law'], plant, formulation, gains=c['gains'], Q=Q,
                                      gamma=c['gamma'])
        controller = BaselineController(policy, period, plant.m, c['effort_limit'],
                                        WeightGuard(c['max_weight_norm']))
    else:
        controller = Controller(
            formulation=formulation, basis=basis, law=LAWS[c['law']](**c['gains']),
            delta=c['delta'], gamma=c['gamma'], Q=Q, period=period,
            critic=np.array(w['critic'], float), actor=np.array(w['actor'], float),
            adversary=np.array(w['adversary'], float),
            probing=ProbingNoise(plant.m, **c['probing']),
            guard=WeightGuard(c['max_weight_norm']), effort_limit=c['effort_limit'])
    attacks = attacks_mod.build_attacks(scenario['attack'], period, scenario['seed'])
    steps = int(round(timing['duration'] / period))
    detection = scenario.get('detection')
    fallback = None
    if detection is not None and detection['on_alarm'] == 'fallback':
        law = detection['fallback']['law']
        fallback = detection_mod.InitialPolicy(controller) if law == 'initial_policy' else \
            _fallback_policy(law, plant, formulation, c)
    controller = detection_mod.build_supervision(detection, controller, plant, period,
                                                 timing['substeps'], scenario['seed'], fallback)
    noise = PlantNoise(scenario['plant']['noise'], scenario['seed']) \
        if scenario['plant'].get('noise') else None
    return Components(scenario, plant, reference, formulation, controller, attacks,
                      np.asarray(scenario['plant']['x0'], dtype=float), period, steps,
                      timing['substeps'], noise)
