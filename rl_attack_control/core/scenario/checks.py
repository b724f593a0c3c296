"""
The value checks of the scenario schema, and its error.

:class:`ScenarioError` (its message starts with the dotted key at fault) and the checks every
section uses: numbers, integers, choices, arrays, mappings, optional sections, joint names.
"""
from __future__ import annotations

import math
import re

import numpy as np


class ScenarioError(ValueError):
    """A scenario is wrong; ``key`` is the dotted path of what is wrong."""

    def __init__(self, key, message):
        self.key = key
        super().__init__(f'{key}: {message}' if key else message)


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
