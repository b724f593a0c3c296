"""The ``reference`` section of a scenario (SPEC §5): what the plant's state tracks."""
from __future__ import annotations

import numpy as np

from .checks import _choice, _mapping, ScenarioError
from .python_objects import _factory, _probe, PythonReference
from ..references import PaperReference, ZeroReference


REFERENCE_KEYS = {'paper': ('type',), 'zero': ('type',), 'python': ('type', 'factory', 'args')}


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
