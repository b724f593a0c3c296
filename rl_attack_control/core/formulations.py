"""
Tracking formulations, SPEC §1.4: which error the learner sees and what feedforward is added.

Every formulation is a linear map of the state error, ``e = C (x - x_d)``, so its dynamics stay
control-affine: ``e_dot = F + G u_hat + K v`` with

    F = C (f(x) - xd_dot) + G u_ff,   G = C g(x),   K = C beta(x).

- ``error: state``: C = I (the paper).
- ``error: filtered``: for x = [q; qd], ``z = e_dot_q + Lambda e_q``, C = [Lambda, I], one
  component per joint; its input gain is C g = M(q)^-1 for a mechanical plant.
- ``feedforward: model`` (Assumption 1, f and g known): ``u_ff = -G^+ C (f - xd_dot)``, which
  cancels the part of the error drift that the input can reach, leaving
  ``F = (I - G G^+) C (f - xd_dot)``. On the manipulator with ``error: state`` that is the double
  integrator ``e_dot = [e2; u_e] + beta v`` of SPEC §1.4.

When the plant advertises ``constant_gains`` (g and beta independent of x), G, K and G^+ are
computed once at construction instead of every step. :meth:`TrackingFormulation.scalar_evaluator`
gives :meth:`~TrackingFormulation.evaluate` in Python floats for a one-dimensional error with one
input and one attack channel (``scalar``), the case of the scalar controller kernel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .references import sample


@dataclass
class ErrorTerms:
    """What the learner needs at one instant."""

    state_error: np.ndarray      # eta = x - x_d, (n,)
    error: np.ndarray            # e = C eta, (ne,)
    drift: np.ndarray            # F, (ne,)
    input_gain: np.ndarray       # G, (ne, m)
    adversary_gain: np.ndarray   # K, (ne, p)
    feedforward: np.ndarray      # u_ff, (m,)
    reference: np.ndarray        # x_d, (n,)


class TrackingFormulation:
    def __init__(self, plant, reference, error: str = 'state', feedforward: str = 'none',
                 filter_gain=1.0):
        self.plant = plant
        self.reference = reference
        self.error_kind = error
        self.feedforward_kind = feedforward
        n = plant.n
        if error == 'state':
            self.error_map = np.eye(n)
        elif error == 'filtered':
            if n % 2:
                raise ValueError("controller.error: 'filtered' needs a mechanical plant with "
                                 f'x = [q; qd] (even state dimension), got n = {n}')
            joints = n // 2
            lam = np.broadcast_to(np.asarray(filter_gain, dtype=float), (joints,))
            self.error_map = np.hstack([np.diag(lam), np.eye(joints)])
        else:
            raise ValueError(f'controller.error: unknown formulation {error!r}')
        if feedforward not in ('none', 'model'):
            raise ValueError(f'controller.feedforward: unknown kind {feedforward!r}')
        self.dimension = self.error_map.shape[0]
        self._identity = error == 'state'
        # (G, K, G^+) once for all steps when g and beta are constant (plants' constant_gains)
        self._gains = None
        if getattr(plant, 'constant_gains', False):
            G, K = self.gains_at(np.zeros(n))
            self._gains = (G, K, left_inverse(G))
        self.scalar = self._gains is not None and self._gains[0].shape == (1, 1) \
            and self._gains[1].shape == (1, 1)

    def evaluate(self, x, t) -> ErrorTerms:
        """SPEC §1.4 at (x, t). With constant gains the returned G and K are shared arrays."""
        plant, C = self.plant, self.error_map
        x_d = self.reference.state(t)
        eta = x - x_d
        raw_drift, e = plant.f(x) - self.reference.rate(t), eta
        if not self._identity:
            raw_drift, e = C @ raw_drift, C @ eta
        if self._gains is not None:
            G, K, G_plus = self._gains
        else:
            G, K = self.gains_at(x)
            G_plus = left_inverse(G) if self.feedforward_kind == 'model' else None
        if self.feedforward_kind == 'model':
            u_ff = -(G_plus @ raw_drift)
            drift = raw_drift + G @ u_ff
        else:
            u_ff = np.zeros(G.shape[1])
            drift = raw_drift
        return ErrorTerms(eta, e, drift, G, K, u_ff, x_d)

    def gains_at(self, x):
        """G = C g(x) and K = C beta(x)."""
        if self._identity:
            return self.plant.g(x), self.plant.beta(x)
        return self.error_map @ self.plant.g(x), self.error_map @ self.plant.beta(x)

    def scalar_gains(self):
        """(G, K, G^+) as floats; only when ``scalar``."""
        G, K, G_plus = self._gains
        return float(G[0, 0]), float(K[0, 0]), float(G_plus[0, 0])

    def scalar_evaluator(self):
        """
        Return :meth:`evaluate` for the ``scalar`` case as a function of Python floats.

        :meth:`evaluate` for the ``scalar`` case, as a function ``(xs, t) -> (eta, x_d, e, F,
        u_ff)`` in Python floats bound once to the plant, the reference and the gains: eta and
        x_d are tuples of n floats, e, F and u_ff the single components of e, F and u_ff, and
        ``xs`` is the state as a sequence of floats. The same arithmetic in the same order as
        :meth:`evaluate`; ``scalar`` leaves two shapes: ``error: state`` with n = 1, and
        ``error: filtered`` of one joint, n = 2 and C = [Lambda, 1].
        """
        plant, reference = self.plant, self.reference
        own_f = getattr(plant, 'f_floats', None)
        f_floats = own_f if own_f is not None else (lambda xs: plant.f(np.array(xs)).tolist())
        own_sample = getattr(reference, 'sample', None)
        sample_floats = own_sample if own_sample is not None else (lambda t: sample(reference, t))
        G, _, G_plus = self.scalar_gains()
        model = self.feedforward_kind == 'model'

        # u_ff = -G^+ C (f - xd_dot) and F = C (f - xd_dot) + G u_ff, as in evaluate()
        if self._identity:                  # n = 1, C = [1]

            def evaluate(xs, t):
                x_d, xd_dot = sample_floats(t)
                e = xs[0] - x_d[0]
                raw_drift = f_floats(xs)[0] - xd_dot[0]
                if model:
                    u_ff = -(G_plus * raw_drift)
                    return (e,), x_d, e, raw_drift + G * u_ff, u_ff
                return (e,), x_d, e, raw_drift, 0.0

        else:                               # one joint, C = [Lambda, 1]: the product by 1 is exact
            lam = float(self.error_map[0, 0])

            def evaluate(xs, t):
                x_d, xd_dot = sample_floats(t)
                f0, f1 = f_floats(xs)
                eta = (xs[0] - x_d[0], xs[1] - x_d[1])
                raw_drift = lam * (f0 - xd_dot[0]) + (f1 - xd_dot[1])
                if model:
                    u_ff = -(G_plus * raw_drift)
                    return eta, x_d, lam * eta[0] + eta[1], raw_drift + G * u_ff, u_ff
                return eta, x_d, lam * eta[0] + eta[1], raw_drift, 0.0

        return evaluate


def left_inverse(G):
    """
    Return G^+ for a full-column-rank G.

    G^+ for a full-column-rank G (the usual case: cheaper than an SVD each step); falls back
    to the SVD pseudo-inverse when G'G is singular.
    """
    if G.shape[1] == 1:
        norm2 = float(G[:, 0] @ G[:, 0])
        if norm2 > 0.0:
            return G.T / norm2
        return np.zeros_like(G.T)
    gram = G.T @ G
    try:
        return np.linalg.solve(gram, G.T)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(G)
