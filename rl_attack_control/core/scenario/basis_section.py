"""The ``controller.basis`` section of a scenario (SPEC §5), with its ``auto`` options."""
from __future__ import annotations

import math

import numpy as np

from .checks import _array, _choice, _integer, _mapping, _number, ScenarioError
from .python_objects import _factory, _probe, PythonBasis
from ..bases import GaussianBasis, QuadraticBasis


BASIS_KEYS = {'gaussian': ('type', 'centres', 'width', 'scale', 'extend'), 'quadratic': ('type',),
              'python': ('type', 'factory', 'args')}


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
