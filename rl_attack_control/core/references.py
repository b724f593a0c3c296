"""
Reference trajectories x_d(t) and their rates xd_dot(t) (SPEC §1.5, §5 ``reference``).

A reference has ``state(t)`` and ``rate(t)``, arrays of shape (n,). It may also offer
``sample(t) -> (x_d, xd_dot)`` as tuples of Python floats, which the scalar controller kernel
uses to avoid two tiny arrays per step; :func:`sample` falls back to state/rate.
"""
from __future__ import annotations

import math

import numpy as np


def sample(reference, t):
    """``(x_d(t), xd_dot(t))`` as tuples of floats, from the reference's own ``sample`` if any."""
    own = getattr(reference, 'sample', None)
    if own is not None:
        return own(t)
    return tuple(reference.state(t).tolist()), tuple(reference.rate(t).tolist())


class PaperReference:
    """
    The paper's reference, SPEC §1.5: ``xd_dot = [x2d, 2 sin(0.7 t)]``.

    The paper gives no x_d(0); we use the zero-mean antiderivative
    ``x_d = [-(2/0.49) sin 0.7t, -(2/0.7) cos 0.7t]``.
    """

    n = 2

    def state(self, t: float) -> np.ndarray:
        return np.array([-(2.0 / 0.49) * np.sin(0.7 * t), -(2.0 / 0.7) * np.cos(0.7 * t)])

    def rate(self, t: float) -> np.ndarray:
        return np.array([-(2.0 / 0.7) * np.cos(0.7 * t), 2.0 * np.sin(0.7 * t)])

    def sample(self, t: float):
        """Return state(t) and rate(t) in floats, sharing one sine and one cosine."""
        s, c = math.sin(0.7 * t), math.cos(0.7 * t)
        return (-(2.0 / 0.49) * s, -(2.0 / 0.7) * c), (-(2.0 / 0.7) * c, 2.0 * s)


class ZeroReference:
    """Regulation to the origin: x_d = 0 (the setting of the ground-truth problems, SPEC §1.6)."""

    def __init__(self, n: int):
        self.n = n
        self._zero = np.zeros(n)

    def state(self, t: float) -> np.ndarray:
        return self._zero.copy()

    def rate(self, t: float) -> np.ndarray:
        return self._zero.copy()

    def sample(self, t: float):
        zero = (0.0,) * self.n
        return zero, zero
