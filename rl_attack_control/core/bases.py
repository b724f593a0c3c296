"""
Critic bases S(e) and their Jacobians dS (SPEC §1.2, §1.5, §1.6; paper eq. (12)).

A basis has ``size`` (L) and ``value(e)`` -> (L,), ``jacobian(e)`` -> (L, len(e)). It may also
offer, for a one-dimensional error given as a float (the scalar controller kernel's hot path):
``scalar_jacobian(e)``, the single column of the Jacobian as a list of floats, and
``scalar_jacobian_parts()``, a pair ``(column, factor)`` with ``dS = factor * column(e)``, so
that a constant factor can be applied to the few numbers computed from dS instead of to each
of its L entries. :func:`scalar_jacobian` and :func:`scalar_jacobian_parts` fall back to
``jacobian``.
"""
from __future__ import annotations

import math

import numpy as np


def scalar_jacobian(basis, e: float) -> list:
    """Return dS for a one-dimensional error e, as a list of L floats."""
    own = getattr(basis, 'scalar_jacobian', None)
    if own is not None:
        return own(e)
    return basis.jacobian(np.array((e,)))[:, 0].tolist()


def scalar_jacobian_parts(basis):
    """``(column, factor)`` with ``dS(e) = factor * column(e)`` for a one-dimensional e."""
    own = getattr(basis, 'scalar_jacobian_parts', None)
    if own is not None:
        return own()
    return (lambda e: scalar_jacobian(basis, e)), 1.0


class GaussianBasis:
    """
    ``s_i(e) = exp(-||e - c_i 1||^2 / width^2)``: the paper's RBFs, SPEC §1.5.

    For a vector argument the scalar centre c_i is taken times the ones vector, as SPEC §1.5 says.
    """

    def __init__(self, centres, width: float = 1.0):
        self.centres = np.asarray(centres, dtype=float).reshape(-1)
        self.width = float(width)
        self.size = self.centres.size
        self._inv_w2 = 1.0 / (self.width * self.width)
        self._centre_list = self.centres.tolist()

    def _offsets(self, e):
        return np.asarray(e, dtype=float)[None, :] - self.centres[:, None]

    def value(self, e):
        d = self._offsets(e)
        return np.exp(-np.sum(d * d, axis=1) * self._inv_w2)

    def jacobian(self, e):
        d = self._offsets(e)
        s = np.exp(-np.sum(d * d, axis=1) * self._inv_w2)
        return (-2.0 * self._inv_w2) * s[:, None] * d

    def scalar_jacobian(self, e: float) -> list:
        """
        :meth:`jacobian` of a one-dimensional e, as floats: ``-2/w^2 (e - c_i) s_i``.

        A plain list comprehension beats six numpy calls on twelve elements.
        """
        inv_w2, scale, exp = self._inv_w2, -2.0 * self._inv_w2, math.exp
        if inv_w2 == 1.0:   # the paper's width: the product by 1.0 is exact, skip it
            return [scale * (d := e - c) * exp(-(d * d)) for c in self._centre_list]
        return [scale * (d := e - c) * exp(-(d * d) * inv_w2) for c in self._centre_list]

    def scalar_jacobian_parts(self):
        """
        ``column(e) = [(e - c_i) s_i]`` and ``factor = -2/w^2``.

        For the paper's width the factor is -2, a power of two: applying it to the dot products
        instead of to each entry changes no bit.
        """
        centres, inv_w2, exp = self._centre_list, self._inv_w2, math.exp
        if inv_w2 == 1.0:

            def column(e):
                return [(d := e - c) * exp(-(d * d)) for c in centres]
        else:

            def column(e):
                return [(d := e - c) * exp(-(d * d) * inv_w2) for c in centres]
        return column, -2.0 * inv_w2


class QuadraticBasis:
    """``e_i e_j`` for i <= j in lexicographic order (SPEC §1.6): x1^2, x1x2, ..., x2^2, ..."""

    def __init__(self, dimension: int):
        self.dimension = int(dimension)
        self.pairs = [(i, j) for i in range(self.dimension) for j in range(i, self.dimension)]
        self.size = len(self.pairs)
        self._rows = np.array([i for i, _ in self.pairs])
        self._cols = np.array([j for _, j in self.pairs])

    def value(self, e):
        e = np.asarray(e, dtype=float)
        return e[self._rows] * e[self._cols]

    def jacobian(self, e):
        e = np.asarray(e, dtype=float)
        jac = np.zeros((self.size, self.dimension))
        idx = np.arange(self.size)
        jac[idx, self._rows] += e[self._cols]
        jac[idx, self._cols] += e[self._rows]
        return jac

    def weights_from_matrix(self, P):
        """
        Return the weights whose ``W' S(e)`` equals ``e' P e``.

        P_ii for squares, 2 P_ij for cross terms.
        """
        P = np.asarray(P, dtype=float)
        return np.array([P[i, j] if i == j else 2.0 * P[i, j] for i, j in self.pairs])
