"""
The ``type: python`` parts of a scenario (SPEC §5): a user's plant, reference and basis.

A user's factory is imported and called (:func:`_factory`), and the object it returns is
wrapped so that its arrays are checked to have the right shapes at every call.
"""
from __future__ import annotations

import numpy as np

from .checks import ScenarioError
from ..plants import load_object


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
    reports it with the step, :class:`~..simulation.StepError`).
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
