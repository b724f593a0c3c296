"""The ``plant`` section of a scenario (SPEC §5), with its ``noise`` (SPEC §8)."""
from __future__ import annotations

import numpy as np

from .checks import _array, _choice, _mapping, _names, _number, ScenarioError
from .python_objects import _factory, PythonPlant
from ..plants import default_joint_names, LinearPlant, Manipulator


PLANT_KEYS = {
    'manipulator': ('type', 'inertia', 'damping', 'mgl', 'beta', 'x0', 'joints', 'noise'),
    'linear': ('type', 'A', 'B', 'beta', 'x0', 'joints', 'noise'),
    'python': ('type', 'factory', 'args', 'x0', 'joints', 'noise'),
}
NOISE_KEYS = ('process', 'measurement')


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
